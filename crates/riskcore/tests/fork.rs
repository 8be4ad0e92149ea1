//! The pool cache is fork-safe: a child process builds its own pool instead of reusing the parent's
//! (whose worker threads do not exist in the child, so using it would hang forever), and a fork
//! while another thread is inside the cache does not leave the child waiting for its lock.

mod common;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use rayon::prelude::*;

/// Waits for `pid`; true when it exited with status 0 (a child killed by its alarm is a hang).
fn exited_cleanly(pid: libc::pid_t) -> bool {
    let mut status = 0;
    let waited = unsafe { libc::waitpid(pid, &mut status, 0) };
    waited == pid && libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0
}

#[test]
fn child_after_fork_scores_with_its_own_pool() {
    let pool = riskcore::pool::thread_pool(Some(2)).unwrap();
    let sum: u64 = pool.install(|| (0..1000u64).into_par_iter().sum());
    assert_eq!(sum, 499_500);
    // SAFETY: fork/alarm/_exit/waitpid are plain libc calls; the child only runs Rust code that the
    // test controls and leaves with _exit, never returning into the test harness.
    let pid = unsafe { libc::fork() };
    assert!(pid >= 0, "fork failed");
    if pid == 0 {
        unsafe { libc::alarm(20) }; // a hang kills the child with SIGALRM
        let ok = std::panic::catch_unwind(|| {
            let child_pool = riskcore::pool::thread_pool(Some(2)).unwrap();
            let s: u64 = child_pool.install(|| (0..1000u64).into_par_iter().sum());
            let owned = common::Owned::simple(8, 20, 4, 2);
            let scene = owned.scene();
            let out = riskcore::score(&scene, &riskcore::RiskConfig::default(), Some(2)).unwrap();
            s == 499_500 && out.n_candidates == 8
        })
        .unwrap_or(false);
        unsafe { libc::_exit(if ok { 0 } else { 1 }) };
    }
    assert!(exited_cleanly(pid), "the child did not exit with status 0");
}

/// Regression (session 37): a fork while another thread built a pool, holding the cache's lock,
/// copied the held lock into the child, whose first scoring call then waited for it forever (2 of
/// 13 children of a Python reproducer hung). The fork handlers take the lock around the fork.
/// Session 39: 1 child in 40 still hung in about one run in seven, every thread it started blocked in
/// std's `stack_overflow::thread_info::set_current_info` (gdb), a process-wide lock of std's that a
/// pool thread starting or exiting held at the fork; pools are now built and torn down under the
/// cache's lock (40 runs of this test passed after, 4 of 27 had failed before).
#[test]
fn fork_while_another_thread_builds_a_pool_does_not_hang() {
    let stop = Arc::new(AtomicBool::new(false));
    let churn = {
        let stop = Arc::clone(&stop);
        // more thread counts than the cache keeps, so that most calls build a pool
        std::thread::spawn(move || {
            let mut k = 0usize;
            while !stop.load(Ordering::Relaxed) {
                let pool = riskcore::pool::thread_pool(Some(1 + k % 12)).unwrap();
                drop(pool);
                k += 1;
            }
        })
    };
    let mut hung = 0;
    for _ in 0..40 {
        // SAFETY: as above; the child only takes a pool, sums on it and leaves with _exit.
        let pid = unsafe { libc::fork() };
        assert!(pid >= 0, "fork failed");
        if pid == 0 {
            unsafe { libc::alarm(10) };
            let ok = std::panic::catch_unwind(|| {
                let pool = riskcore::pool::thread_pool(Some(2)).unwrap();
                pool.install(|| (0..1000u64).into_par_iter().sum::<u64>()) == 499_500
            })
            .unwrap_or(false);
            unsafe { libc::_exit(if ok { 0 } else { 1 }) };
        }
        if !exited_cleanly(pid) {
            hung += 1;
        }
    }
    stop.store(true, Ordering::Relaxed);
    churn.join().unwrap();
    assert_eq!(hung, 0, "{hung} of 40 children did not finish");
}
