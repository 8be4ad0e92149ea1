//! Score every recorded planning cycle (for callgrind / perf, and the planner's select path):
//! `cargo run --release -p riskcore-bench --example planning_once [repeats] [threads] [name] [--select]`
//! (`name`: only the fixtures whose name contains it; `--select`: time `select`, the call the
//! planner makes, beside `score`, interleaved, and print how many candidates it scored;
//! `--select-only`: `select` alone, for profiles).
use std::time::Instant;

use riskcore::{score, select};
use riskcore_bench::fixtures::planning_fixtures;

fn median(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[0])
}

fn main() {
    let all: Vec<String> = std::env::args().skip(1).collect();
    let select_only = all.iter().any(|a| a == "--select-only");
    let with_select = select_only || all.iter().any(|a| a == "--select");
    let mut args = all.into_iter().filter(|a| !a.starts_with("--select"));
    let repeats: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let threads: Option<usize> = args.next().and_then(|a| a.parse().ok());
    let only = args.next().unwrap_or_default();
    for fx in planning_fixtures().expect("fixtures") {
        if !fx.name.contains(&only) {
            continue;
        }
        let scene = fx.scene();
        let (mut full, mut sel) = (Vec::new(), Vec::new());
        let (mut best, mut scored) = (0, 0);
        for _ in 0..repeats {
            if !select_only || full.is_empty() {
                let t0 = Instant::now();
                best = score(&scene, &fx.config, threads)
                    .expect("valid fixture")
                    .best;
                full.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            if with_select {
                let t0 = Instant::now();
                let s = select(&scene, &fx.config, threads).expect("valid fixture");
                sel.push(t0.elapsed().as_secs_f64() * 1e3);
                assert_eq!(s.scores.best, best, "select chose another candidate");
                scored = s.scored.iter().filter(|&&b| b).count();
            }
        }
        let s = fx.agent_means.shape();
        let (med, min) = median(full);
        print!(
            "{}: {} x {} x {} x {}: median {med:.2} ms, min {min:.2} ms, best {best}",
            fx.name,
            fx.ego_states.shape()[0],
            s[0],
            s[1],
            s[2],
        );
        if with_select {
            let (smed, smin) = median(sel);
            print!(
                "; select: median {smed:.2} ms, min {smin:.2} ms ({scored} candidates scored, \
                 {:.1}x)",
                med / smed
            );
        }
        println!();
    }
}
