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
//! It holds at most [`MAX_CACHED_POOLS`] pools, the most recently used: a sweep over thread counts
//! (a benchmark of 1 to 59 threads) kept every pool alive before, 1,770 idle threads in all. An
//! evicted pool lives on while a call still holds it and its threads end when that call returns.

use std::sync::{Arc, Mutex};

use rayon::ThreadPool;

use crate::error::RiskError;

/// Environment variable that sets the default thread count.
pub const NUM_THREADS_ENV: &str = "IRPRED_NUM_THREADS";

struct Cache {
    pid: u32,
    pools: Vec<(usize, Arc<ThreadPool>)>,
}

static CACHE: Mutex<Option<Cache>> = Mutex::new(None);

/// How many pools (distinct thread counts) the cache keeps: a default count, a one-thread count
/// and several others in one process, without a sweep's thousands of idle threads.
pub const MAX_CACHED_POOLS: usize = 8;

/// The thread count: `requested` if given (must be >= 1), else `IRPRED_NUM_THREADS` if set to a
/// positive integer, else `std::thread::available_parallelism()` (1 if unknown).
pub fn resolve_threads(requested: Option<usize>) -> Result<usize, RiskError> {
    if let Some(n) = requested {
        if n == 0 {
            return Err(RiskError::OutOfRange {
                arg: "num_threads",
                index: vec![],
                rule: "must be >= 1 (got 0)".to_string(),
            });
        }
        return Ok(n);
    }
    if let Ok(v) = std::env::var(NUM_THREADS_ENV) {
        return match v.trim().parse::<usize>() {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(RiskError::OutOfRange {
                arg: "num_threads",
                index: vec![],
                rule: format!("{NUM_THREADS_ENV} must be a positive integer (got {v:?})"),
            }),
        };
    }
    Ok(std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1))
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
    // A poisoned lock only means another thread panicked while holding it; the cache stays usable.
    let mut guard = CACHE.lock().unwrap_or_else(|e| e.into_inner());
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .thread_name(|i| format!("riskcore-{i}"))
        .build()
        .map_err(|e| RiskError::ThreadPool(e.to_string()))?;
    let pool = Arc::new(pool);
    if cache.pools.len() >= MAX_CACHED_POOLS {
        cache.pools.remove(0); // the least recently used; a call that still holds it keeps it alive
    }
    cache.pools.push((n, Arc::clone(&pool)));
    Ok(pool)
}

/// The thread counts of this process's cached pools, least recently used first.
pub fn cached_thread_counts() -> Vec<usize> {
    let guard = CACHE.lock().unwrap_or_else(|e| e.into_inner());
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
