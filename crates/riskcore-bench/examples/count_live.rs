//! Counts the (c, j, m, t) that survive the gate on each workload:
//! `cargo run --release -p riskcore-bench --example count_live`.
use riskcore::{RiskConfig, collision_probability};
use riskcore_bench::workloads;

fn main() {
    let config = RiskConfig::default();
    for (name, wl) in [
        ("intersection", workloads::intersection()),
        ("dense", workloads::dense()),
    ] {
        let p = collision_probability(&wl.scene(), &config, None).expect("valid workload");
        let live = p.iter().filter(|v| **v > 0.0).count();
        let above = |g: f64| p.iter().filter(|v| **v >= g).count();
        println!(
            "{name}: {} evaluations, P > 0: {live}, P >= 1e-12: {}, >= 1e-9: {}, >= 1e-6: {}, >= 1e-3: {}",
            p.len(),
            above(1e-12),
            above(1e-9),
            above(1e-6),
            above(1e-3)
        );
    }
}
