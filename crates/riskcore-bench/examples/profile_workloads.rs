//! Quick timing of the workloads without criterion:
//! `cargo run --release -p riskcore-bench --example profile_workloads [threads] [name]` (default: the
//! pool's threads, every workload; `name`: only the workloads whose name contains it, e.g. `stress`).
use std::time::Instant;

use riskcore::{RiskConfig, score};
use riskcore_bench::workloads;

fn main() {
    let mut args = std::env::args().skip(1);
    let threads: Option<usize> = args.next().and_then(|a| a.parse().ok());
    let only = args.next().unwrap_or_default();
    let config = RiskConfig::default();
    for (name, wl) in [
        ("stress (intersection)", workloads::intersection()),
        ("multi_modal", workloads::multi_modal()),
        ("dense", workloads::dense()),
    ] {
        if !name.contains(&only) {
            continue;
        }
        let scene = wl.scene();
        let mut times = Vec::new();
        let mut out = None;
        for _ in 0..7 {
            let t0 = Instant::now();
            out = Some(score(&scene, &config, threads).expect("valid workload"));
            times.push(t0.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let med = times[times.len() / 2];
        let out = out.expect("ran");
        let nonzero = out.max_prob.iter().filter(|p| **p > 0.0).count();
        let valid: Vec<usize> = [0, 1, 2, 3, 10]
            .iter()
            .map(|l| out.validity.iter().filter(|v| *v == l).count())
            .collect();
        println!(
            "{name}: median {:.2} ms, {:.2} M evals/s, (c,j) pairs with P>0: {nonzero}/{}, validity 0/1/2/3/10: {valid:?}, best {}",
            med * 1e3,
            wl.evaluations() as f64 / med / 1e6,
            out.max_prob.len(),
            out.best
        );
    }
}
