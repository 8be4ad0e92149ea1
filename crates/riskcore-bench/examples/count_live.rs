//! Counts the (c, j, m, t) that survive the gate on each workload and recorded planning cycle:
//! `cargo run --release -p riskcore-bench --example count_live`.
use riskcore::{RiskConfig, Scene, collision_probability};
use riskcore_bench::{fixtures::planning_fixtures, workloads};

fn count(name: &str, scene: &Scene<'_>, config: &RiskConfig) {
    let p = collision_probability(scene, config, None).expect("valid scene");
    let live = p.iter().filter(|v| **v > 0.0).count();
    let above = |g: f64| p.iter().filter(|v| **v >= g).count();
    println!(
        "{name}: {} evaluations, P > 0: {live}, P >= 1e-12: {}, >= 1e-10: {}, >= 1e-6: {}, >= 1e-3: {}",
        p.len(),
        above(1e-12),
        above(1e-10),
        above(1e-6),
        above(1e-3)
    );
}

fn main() {
    let config = RiskConfig::default();
    for (name, wl) in [
        ("intersection", workloads::intersection()),
        ("dense", workloads::dense()),
    ] {
        count(name, &wl.scene(), &config);
    }
    for fx in planning_fixtures().expect("fixtures") {
        count(&fx.name, &fx.scene(), &fx.config);
    }
}
