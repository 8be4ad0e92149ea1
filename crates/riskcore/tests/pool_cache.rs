//! The pool cache keeps only the most recently used pools (a binary of its own: the cache is
//! process-wide, and the library's unit tests share theirs).
use riskcore::pool::{MAX_CACHED_POOLS, cached_thread_counts, thread_pool};

#[test]
fn a_sweep_over_thread_counts_keeps_only_the_recent_pools() {
    // Regression (session 31): every distinct count's pool was kept with all its threads (a sweep
    // over 1..=59 threads left 1,770 idle threads in the process).
    let held = thread_pool(Some(3)).unwrap();
    for n in 4..4 + MAX_CACHED_POOLS {
        assert_eq!(thread_pool(Some(n)).unwrap().current_num_threads(), n);
    }
    let counts = cached_thread_counts();
    assert_eq!(counts, (4..4 + MAX_CACHED_POOLS).collect::<Vec<_>>());
    // the evicted pool still works for whoever holds it
    assert_eq!(held.install(rayon::current_num_threads), 3);
    // a hit is no rebuild and makes its pool the most recent
    let again = thread_pool(Some(4)).unwrap();
    assert!(std::sync::Arc::ptr_eq(
        &again,
        &thread_pool(Some(4)).unwrap()
    ));
    assert_eq!(cached_thread_counts().last(), Some(&4));
    assert_eq!(cached_thread_counts().first(), Some(&5));
    // so the next new count evicts 5, not 4
    let _ = thread_pool(Some(2)).unwrap();
    let counts = cached_thread_counts();
    assert!(counts.contains(&4) && !counts.contains(&5), "{counts:?}");
}
