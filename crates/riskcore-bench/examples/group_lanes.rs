//! How full would the lanes of a structure-of-arrays branch and bound be? For every group of `W`
//! consecutive candidates (the scoring call's groups are consecutive indices) and every agent step
//! (j, m, t), the number of the group's candidates that the gates keep there (`Prepared::new` is
//! `Some`: the per-element work a candidate-lane build of `prepare_track` would do side by side).
//! Prints, per workload and for W = 4 (AVX2) and 8 (AVX-512), the live elements, the (group, j, m,
//! t) with at least one live lane and the mean lane fill among those, and the share of live
//! elements in steps whose lanes are at least half full.
//! `cargo run --release -p riskcore-bench --example group_lanes`.
use riskcore::probability::Prepared;
use riskcore::risk::{AgentTable, ego_steps};
use riskcore::{RiskConfig, Scene};
use riskcore_bench::{fixtures::planning_fixtures, workloads};

fn report(name: &str, scene: &Scene<'_>, config: &RiskConfig) {
    let dims = scene.validate().expect("valid scene");
    let table = AgentTable::new(scene, &dims, config);
    let egos: Vec<_> = (0..dims.n_candidates)
        .map(|c| ego_steps(scene, &dims, c))
        .collect();
    // live[c][(j M + m) T + t]
    let n_tracks = dims.n_agents * dims.n_modes * dims.n_steps;
    let live: Vec<Vec<bool>> = egos
        .iter()
        .map(|ego| {
            let mut row = vec![false; n_tracks];
            for j in 0..dims.n_agents {
                for m in 0..dims.n_modes {
                    for (t, e) in ego.iter().enumerate() {
                        let a = table.step(j, m, t);
                        row[(j * dims.n_modes + m) * dims.n_steps + t] =
                            Prepared::new(e, &table.footprint, a, &table.gate).is_some();
                    }
                }
            }
            row
        })
        .collect();
    let total_live: usize = live.iter().map(|r| r.iter().filter(|&&v| v).count()).sum();
    let mut line = format!("{name}: live {total_live}");
    for width in [4usize, 8] {
        let (mut steps, mut lanes, mut in_half_full) = (0usize, 0usize, 0usize);
        for group in live.chunks(width) {
            for k in 0..n_tracks {
                let n = group.iter().filter(|r| r[k]).count();
                if n > 0 {
                    steps += 1;
                    lanes += n;
                    if 2 * n >= width {
                        in_half_full += n;
                    }
                }
            }
        }
        line += &format!(
            "; W={width}: steps with a live lane {steps}, mean fill {:.2} of {width}, live in half-full steps {:.0} %",
            lanes as f64 / steps.max(1) as f64,
            100.0 * in_half_full as f64 / total_live.max(1) as f64
        );
    }
    println!("{line}");
}

fn main() {
    for (name, wl) in [
        ("stress", workloads::intersection()),
        ("dense", workloads::dense()),
    ] {
        report(name, &wl.scene(), &RiskConfig::default());
    }
    for fx in planning_fixtures().expect("fixtures") {
        report(&fx.name, &fx.scene(), &fx.config);
    }
}
