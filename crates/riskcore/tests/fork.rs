//! The pool cache is fork-safe: a child process builds its own pool instead of reusing the parent's
//! (whose worker threads do not exist in the child, so using it would hang forever).

mod common;

use rayon::prelude::*;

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
    let mut status = 0;
    let waited = unsafe { libc::waitpid(pid, &mut status, 0) };
    assert_eq!(waited, pid);
    assert!(
        libc::WIFEXITED(status),
        "child did not exit normally (status {status})"
    );
    assert_eq!(libc::WEXITSTATUS(status), 0);
}
