//! Criterion benches of the whole scoring call on the deterministic workloads of
//! `riskcore_bench::workloads` (release profile): `cargo bench -p riskcore-bench --bench scoring`.
//!
//! - `score/stress`: 4096 candidates x 16 agents x 1 mode x 50 steps (the junction crash scene).
//! - `score/multi_modal`: the same with 6 modes.
//! - `score/dense`: 1024 x 16 x 1 x 50, every agent within 3 m; throughput in (c, j, m, t) evaluations.
//! - `planning/cycle_*`, `planning/select_*`: the recorded planning cycles of
//!   `benches/fixtures/planning` (`select_*`: the cycles where the planner's call scores the most).
//! - `select/cycle_*`, `select/select_*`: the planner's call on the same cycles, `select` (only the
//!   candidates that can be chosen are scored).
//! - `probability/dense`: `collision_probability` alone on the dense workload.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use riskcore::{RiskConfig, collision_probability, score, select};
use riskcore_bench::workloads;

fn threads() -> Option<usize> {
    std::env::var("IRPRED_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
}

fn bench_scoring(c: &mut Criterion) {
    let config = RiskConfig::default();
    let mut group = c.benchmark_group("score");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(5));
    for (name, wl) in [
        ("stress", workloads::intersection()),
        ("multi_modal", workloads::multi_modal()),
        ("dense", workloads::dense()),
    ] {
        let scene = wl.scene();
        group.throughput(Throughput::Elements(wl.evaluations() as u64));
        group.bench_function(name, |b| {
            b.iter(|| score(&scene, &config, threads()).expect("valid workload"))
        });
    }
    group.finish();
    // The recorded planning cycles (benches/fixtures/planning, the same files bench_scoring.py reads).
    let mut group = c.benchmark_group("planning");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(5));
    let fixtures = riskcore_bench::fixtures::planning_fixtures().expect("planning fixtures");
    for fx in &fixtures {
        let scene = fx.scene();
        group.throughput(Throughput::Elements(fx.evaluations() as u64));
        group.bench_function(fx.name.as_str(), |b| {
            b.iter(|| score(&scene, &fx.config, threads()).expect("valid fixture"))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("select");
    group.sample_size(20);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(3));
    for fx in &fixtures {
        let scene = fx.scene();
        group.bench_function(fx.name.as_str(), |b| {
            b.iter(|| select(&scene, &fx.config, threads()).expect("valid fixture"))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("probability");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(5));
    let wl = workloads::dense();
    let scene = wl.scene();
    group.throughput(Throughput::Elements(wl.evaluations() as u64));
    group.bench_function("dense", |b| {
        b.iter(|| collision_probability(&scene, &config, threads()).expect("valid workload"))
    });
    group.finish();
}

criterion_group!(benches, bench_scoring);
criterion_main!(benches);
