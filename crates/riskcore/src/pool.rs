//! A fork-safe cache of rayon thread pools.
//!
//! Entry points: [`thread_pool`] (the pool for a thread count) and [`resolve_threads`] (the count:
//! the argument, else the environment variable [`NUM_THREADS_ENV`], else the available parallelism).
//!
//! rayon's global pool cannot be rebuilt, and a pool created before `fork()` has no threads in the
//! child, so the first parallel call there would block forever (PyTorch `DataLoader` workers fork).
//! The cache is therefore keyed by (process id, thread count): a child sees a different pid, leaks
//! the parent's pools (dropping them would talk to threads that do not exist) and builds its own.
//!
//! A `fork()` while another thread holds the cache's lock (building a pool takes milliseconds)
//! would copy the lock held into a child that has no thread to release it, and the child's first
//! call would wait forever. The first [`thread_pool`] call therefore registers fork handlers
//! (`pthread_atfork`, as tokenizers does): the forking thread takes the lock before the fork, so
//! no other thread is inside the cache when the process is copied, and releases it in both
//! processes after ([`before_fork`], [`after_fork`]).
//!
//! A thread starting or exiting holds a process-wide lock of std's (its stack-overflow bookkeeping)
//! that the fork handlers cannot take: pools are therefore built under the cache's lock until
//! every thread has started, and an exiting pool thread holds the lock until its teardown is done.
//!
//! It holds at most [`MAX_CACHED_POOLS`] pools, the most recently used: a sweep over thread counts
//! (a benchmark of 1 to 59 threads) kept every pool alive before, 1,770 idle threads in all. An
//! evicted pool lives on while a call still holds it and its threads end when that call returns.

use std::cell::RefCell;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use rayon::ThreadPool;

use crate::error::RiskError;

/// Environment variable that sets the default thread count.
pub const NUM_THREADS_ENV: &str = "IRPRED_NUM_THREADS";

struct Cache {
    pid: u32,
    pools: Vec<(usize, Arc<ThreadPool>)>,
}

static CACHE: Mutex<Option<Cache>> = Mutex::new(None);

thread_local! {
    /// The cache's lock, held by the forking thread from [`before_fork`] to [`after_fork`].
    static HELD_ACROSS_FORK: RefCell<Option<MutexGuard<'static, Option<Cache>>>> =
        const { RefCell::new(None) };
}

/// Takes the cache's lock in the calling thread, waiting for any thread inside the cache (a pool
/// being built) to leave it, and keeps it until [`after_fork`]: call it right before `fork()`.
/// The first [`thread_pool`] call registers it (with [`after_fork`]) as a `pthread_atfork`
/// handler, so callers of `fork()` need not; it is public for code that forks without running
/// those handlers.
pub fn before_fork() {
    let guard = lock_cache();
    HELD_ACROSS_FORK.with(|held| *held.borrow_mut() = Some(guard));
}

/// Releases the lock [`before_fork`] took in this thread (a no-op without one): call it right
/// after `fork()`, in the parent and in the child. In the child the lock is the copy the fork
/// made, and the forking thread is the one that exists there, so it can release it.
pub fn after_fork() {
    HELD_ACROSS_FORK.with(|held| drop(held.borrow_mut().take()));
}

thread_local! {
    /// The cache's lock, held by an exiting pool thread from its last rayon code to the end of its
    /// teardown (see [`hold_cache_until_exit`]).
    static HELD_UNTIL_EXIT: RefCell<Option<MutexGuard<'static, Option<Cache>>>> =
        const { RefCell::new(None) };
}

/// A pool thread's exit handler: takes the cache's lock and keeps it in a thread-local that is
/// dropped last, after std's teardown of the thread (which takes std's stack-overflow lock), so
/// that no fork (see [`before_fork`]) copies that lock held. Without it a fork while an evicted
/// pool's thread exited left the child unable to start threads (session 39).
fn hold_cache_until_exit() {
    let guard = lock_cache();
    HELD_UNTIL_EXIT.with(|held| *held.borrow_mut() = Some(guard));
}

fn lock_cache() -> MutexGuard<'static, Option<Cache>> {
    // A poisoned lock only means another thread panicked while holding it; the cache stays usable.
    CACHE.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(unix)]
fn register_fork_handlers() {
    extern "C" fn prepare() {
        before_fork();
    }
    extern "C" fn release() {
        after_fork();
    }
    // SAFETY: plain handler registration; the handlers only lock and unlock CACHE, and neither can
    // unwind (locking recovers from poisoning, the RefCell is only borrowed by these two).
    // Registration fails only without memory (ENOMEM); the cache's pid key still covers a child
    // then, except for a fork during a pool build.
    let _ = unsafe { libc::pthread_atfork(Some(prepare), Some(release), Some(release)) };
}

#[cfg(not(unix))]
fn register_fork_handlers() {}

/// How many pools (distinct thread counts) the cache keeps: a default count, a one-thread count
/// and several others in one process, without a sweep's thousands of idle threads.
pub const MAX_CACHED_POOLS: usize = 8;

/// The largest thread count [`resolve_threads`] accepts (argument or [`NUM_THREADS_ENV`]): far above
/// any machine this runs on, low enough that a typo (`Some(100_000)`) is refused instead of spawning
/// rayon's maximum of 65,535 OS threads (the Python binding refuses the same counts).
pub const MAX_NUM_THREADS: usize = 256;

/// The thread count: `requested` if given (1 ..= [`MAX_NUM_THREADS`]), else `IRPRED_NUM_THREADS` if
/// set to an integer in that range, else `std::thread::available_parallelism()` (1 if unknown) capped
/// at [`MAX_NUM_THREADS`].
///
/// # Errors
/// `OutOfRange { arg: "num_threads" }` for 0, a count above [`MAX_NUM_THREADS`], or an environment
/// variable that is not such an integer.
///
/// Regression (session 39): a count above the limit was passed to rayon, which silently capped it at
/// 65,535 and spawned that many threads (`score(.., Some(100_000))`), cached with the pool.
pub fn resolve_threads(requested: Option<usize>) -> Result<usize, RiskError> {
    let too_many = |n: usize, what: &str| RiskError::OutOfRange {
        arg: "num_threads",
        index: vec![],
        rule: format!("{what}must be <= {MAX_NUM_THREADS} (got {n})"),
    };
    if let Some(n) = requested {
        if n == 0 {
            return Err(RiskError::OutOfRange {
                arg: "num_threads",
                index: vec![],
                rule: "must be >= 1 (got 0)".to_string(),
            });
        }
        if n > MAX_NUM_THREADS {
            return Err(too_many(n, ""));
        }
        return Ok(n);
    }
    if let Ok(v) = std::env::var(NUM_THREADS_ENV) {
        return match v.trim().parse::<usize>() {
            Ok(n) if n > MAX_NUM_THREADS => Err(too_many(n, &format!("{NUM_THREADS_ENV} "))),
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(RiskError::OutOfRange {
                arg: "num_threads",
                index: vec![],
                rule: format!("{NUM_THREADS_ENV} must be a positive integer (got {v:?})"),
            }),
        };
    }
    // Capped, so that the default works on a machine with more CPUs than the limit (the binding
    // refused it there, naming an IRPRED_NUM_THREADS nobody had set, until session 39).
    Ok(std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .min(MAX_NUM_THREADS))
}

/// The pool of this process for `resolve_threads(requested)` threads, built on first use.
///
/// # Example
/// ```
/// let pool = riskcore::pool::thread_pool(Some(2)).unwrap();
/// assert_eq!(pool.current_num_threads(), 2);
/// ```
pub fn thread_pool(requested: Option<usize>) -> Result<Arc<ThreadPool>, RiskError> {
    let n = resolve_threads(requested)?;
    let pid = std::process::id();
    let mut guard = lock_cache();
    if guard.is_none() {
        // Once per process image: a child inherits the parent's handlers (and its `Some` cache).
        register_fork_handlers();
    }
    if guard.as_ref().is_some_and(|c| c.pid != pid)
        && let Some(stale) = guard.take()
    {
        // The parent's pools have no threads in this process: never drop them here.
        std::mem::forget(stale);
    }
    let cache = guard.get_or_insert_with(|| Cache {
        pid,
        pools: Vec::new(),
    });
    // Most recently used last.
    if let Some(i) = cache.pools.iter().position(|(k, _)| *k == n) {
        let entry = cache.pools.remove(i);
        let pool = Arc::clone(&entry.1);
        cache.pools.push(entry);
        return Ok(pool);
    }
    // Still holding the cache's lock (so no fork can happen meanwhile, see `before_fork`), wait
    // until every new thread has passed std's start-up, whose stack-overflow bookkeeping takes a
    // process-wide lock of std's: a fork while a thread held it left every thread the child started
    // blocked in `set_current_info` for good (1 child in 40 of the fork test hung, session 39).
    let started = Arc::new((Mutex::new(0usize), Condvar::new()));
    let pool = {
        let started = Arc::clone(&started);
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("riskcore-{i}"))
            .start_handler(move |_| {
                let (count, cv) = &*started;
                *count.lock().unwrap_or_else(|e| e.into_inner()) += 1;
                cv.notify_all();
            })
            .exit_handler(|_| hold_cache_until_exit())
            .build()
            .map_err(|e| RiskError::ThreadPool(e.to_string()))?
    };
    {
        let (count, cv) = &*started;
        let mut c = count.lock().unwrap_or_else(|e| e.into_inner());
        while *c < n {
            c = cv.wait(c).unwrap_or_else(|e| e.into_inner());
        }
    }
    let pool = Arc::new(pool);
    if cache.pools.len() >= MAX_CACHED_POOLS {
        cache.pools.remove(0); // the least recently used; a call that still holds it keeps it alive
    }
    cache.pools.push((n, Arc::clone(&pool)));
    Ok(pool)
}

/// The thread counts of this process's cached pools, least recently used first.
pub fn cached_thread_counts() -> Vec<usize> {
    let guard = lock_cache();
    match guard.as_ref() {
        Some(c) if c.pid == std::process::id() => c.pools.iter().map(|(k, _)| *k).collect(),
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_count_reuses_the_pool() {
        let a = thread_pool(Some(3)).unwrap();
        let b = thread_pool(Some(3)).unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        assert_eq!(a.current_num_threads(), 3);
    }

    /// Regression (session 39): `Some(100_000)` went to rayon, which capped it silently at 65,535
    /// threads and spawned them; a count above [`MAX_NUM_THREADS`] is now refused, naming the
    /// argument and the limit, and the limit itself is accepted.
    #[test]
    fn session_39_a_thread_count_above_the_limit_is_an_error() {
        for n in [MAX_NUM_THREADS + 1, 100_000, usize::MAX] {
            let err = thread_pool(Some(n)).unwrap_err();
            assert_eq!(err.arg(), "num_threads");
            assert!(err.to_string().contains("must be <= 256"), "{err}");
        }
        assert_eq!(
            resolve_threads(Some(MAX_NUM_THREADS)).unwrap(),
            MAX_NUM_THREADS
        );
    }

    #[test]
    fn zero_threads_is_an_error() {
        assert!(matches!(
            resolve_threads(Some(0)),
            Err(RiskError::OutOfRange {
                arg: "num_threads",
                ..
            })
        ));
    }
}
