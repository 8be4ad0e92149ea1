//! Scores the dense workload a few times on one thread (for `perf record`).
fn main() {
    let wl = riskcore_bench::workloads::dense();
    let scene = wl.scene();
    let config = riskcore::RiskConfig::default();
    let t0 = std::time::Instant::now();
    for _ in 0..3 {
        std::hint::black_box(riskcore::score(&scene, &config, Some(1)).expect("valid workload"));
    }
    let per = t0.elapsed().as_secs_f64() / 3.0;
    println!(
        "dense, 1 thread: {:.1} ms per call, {:.2} M evals/s",
        per * 1e3,
        wl.evaluations() as f64 / per / 1e6
    );
}
