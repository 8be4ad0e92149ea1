//! The branch and bound's work on every workload and recorded planning cycle (one thread): elements
//! not gated ("live") and exact probabilities computed.
//! `cargo run --release -p riskcore-bench --example count_exact`.
use riskcore::score::score_with_counts;
use riskcore::{RiskConfig, Scene};
use riskcore_bench::{fixtures::planning_fixtures, workloads};

fn report(name: &str, scene: &Scene<'_>, config: &RiskConfig) {
    let (_, w) = score_with_counts(scene, config, Some(1)).expect("valid scene");
    let dims = scene.validate().expect("valid scene");
    let total = dims.n_candidates * dims.n_agents * dims.n_modes * dims.n_steps;
    println!(
        "{name}: {total} elements, live {} ({:.1} %), exact {} ({:.1} % of live), proven >= gate {}",
        w.live,
        100.0 * w.live as f64 / total as f64,
        w.exact,
        100.0 * w.exact as f64 / w.live.max(1) as f64,
        w.proven
    );
}

fn main() {
    for (name, wl) in [
        ("stress", workloads::intersection()),
        ("multi_modal", workloads::multi_modal()),
        ("dense", workloads::dense()),
    ] {
        report(name, &wl.scene(), &RiskConfig::default());
    }
    for fx in planning_fixtures().expect("fixtures") {
        report(&fx.name, &fx.scene(), &fx.config);
    }
}
