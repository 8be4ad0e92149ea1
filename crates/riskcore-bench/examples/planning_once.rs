//! Score every recorded planning cycle once (for callgrind / perf):
//! `cargo run --release -p riskcore-bench --example planning_once [repeats] [threads] [name]`
//! (`name`: only the fixtures whose name contains it).
use std::time::Instant;

use riskcore::score;
use riskcore_bench::fixtures::planning_fixtures;

fn main() {
    let mut args = std::env::args().skip(1);
    let repeats: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let threads: Option<usize> = args.next().and_then(|a| a.parse().ok());
    let only = args.next().unwrap_or_default();
    for fx in planning_fixtures().expect("fixtures") {
        if !fx.name.contains(&only) {
            continue;
        }
        let scene = fx.scene();
        let mut times = Vec::new();
        let mut best = 0;
        for _ in 0..repeats {
            let t0 = Instant::now();
            best = score(&scene, &fx.config, threads)
                .expect("valid fixture")
                .best;
            times.push(t0.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        let s = fx.agent_means.shape();
        println!(
            "{}: {} x {} x {} x {}: median {:.2} ms, min {:.2} ms, best {best}",
            fx.name,
            fx.ego_states.shape()[0],
            s[0],
            s[1],
            s[2],
            times[times.len() / 2],
            times[0]
        );
    }
}
