//! Properties of the scoring call checked on the benchmark workloads (too big for the core's own tests).

use riskcore::{RiskConfig, collision_probability, score};
use riskcore_bench::workloads;

#[test]
fn bit_identical_for_any_thread_count() {
    let wl = workloads::multi_modal();
    // A slice of the candidates keeps the test quick in the dev profile.
    let ego = wl.ego_states.slice(ndarray::s![..256;3, .., ..]).to_owned();
    let mut scene = wl.scene();
    scene.ego_states = ego.view();
    let cfg = RiskConfig::default();
    let one = score(&scene, &cfg, Some(1)).unwrap();
    for n in [2, 4] {
        assert_eq!(score(&scene, &cfg, Some(n)).unwrap(), one, "{n} threads");
    }
    let p1 = collision_probability(&scene, &cfg, Some(1)).unwrap();
    assert_eq!(collision_probability(&scene, &cfg, Some(4)).unwrap(), p1);
}

#[test]
fn gated_and_ungated_agree_within_the_gate() {
    let wl = workloads::intersection();
    let ego = wl.ego_states.slice(ndarray::s![..;97, .., ..]).to_owned();
    let mut scene = wl.scene();
    scene.ego_states = ego.view();
    let gated = collision_probability(&scene, &RiskConfig::default(), Some(2)).unwrap();
    // gate_probability = 1e-300 puts the gate beyond 37 sigma: nothing representable is dropped.
    let ungated_cfg = RiskConfig {
        gate_probability: 1e-300,
        ..RiskConfig::default()
    };
    let ungated = collision_probability(&scene, &ungated_cfg, Some(2)).unwrap();
    let mut dropped = 0;
    for (g, u) in gated.iter().zip(ungated.iter()) {
        // A gated P is below the gate (1e-10), and computed P agree to rounding.
        assert!((g - u).abs() < 1e-10, "{g} vs {u}");
        if *g == 0.0 && *u > 0.0 {
            dropped += 1;
        }
    }
    assert!(dropped > 0, "the gate must skip something on this scene");
}

#[test]
fn every_instruction_set_gives_the_same_bits() {
    use riskcore::isa::Isa;
    use riskcore::score::score_on;
    let cfg = RiskConfig::default();
    for (name, wl, stride) in [
        ("stress", workloads::intersection(), 41),
        ("multi_modal", workloads::multi_modal(), 97),
        ("dense", workloads::dense(), 17),
    ] {
        let ego = wl
            .ego_states
            .slice(ndarray::s![..;stride, .., ..])
            .to_owned();
        let mut scene = wl.scene();
        scene.ego_states = ego.view();
        let base = score_on(&scene, &cfg, Some(2), Isa::Baseline).unwrap();
        for isa in Isa::available() {
            assert_eq!(
                score_on(&scene, &cfg, Some(2), isa).unwrap(),
                base,
                "{name} on {isa:?}"
            );
        }
    }
    for fx in riskcore_bench::fixtures::planning_fixtures().unwrap() {
        let ego = fx.ego_states.slice(ndarray::s![..;13, .., ..]).to_owned();
        let mut scene = fx.scene();
        scene.ego_states = ego.view();
        let base = score_on(&scene, &fx.config, Some(2), Isa::Baseline).unwrap();
        for isa in Isa::available() {
            assert_eq!(
                score_on(&scene, &fx.config, Some(2), isa).unwrap(),
                base,
                "{} on {isa:?}",
                fx.name
            );
        }
    }
}

#[test]
fn rust_dense_quick_equals_the_pinned_scene() {
    // One definition of the dense workload: benches/workloads.py wrote this file; the Rust builder
    // must give the same scene (rounding aside).
    use ndarray::{Array1, Array2, Array3, Array4, Array5};
    use ndarray_npy::NpzReader;
    let path = riskcore_bench::fixtures::planning_dir().join("../dense_quick.npz");
    let mut z = NpzReader::new(std::fs::File::open(&path).unwrap()).unwrap();
    let wl = workloads::dense_with(true);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
    let ego: Array3<f64> = z.by_name("ego_states.npy").unwrap();
    assert_eq!(ego.shape(), wl.ego_states.shape());
    for (a, b) in wl.ego_states.iter().zip(ego.iter()) {
        assert!(close(*a, *b), "ego_states {a} vs {b}");
    }
    let means: Array4<f64> = z.by_name("agent_means.npy").unwrap();
    for (a, b) in wl.agent_means.iter().zip(means.iter()) {
        assert!(close(*a, *b), "agent_means {a} vs {b}");
    }
    let covs: Array5<f64> = z.by_name("agent_covs.npy").unwrap();
    for (a, b) in wl.agent_covs.iter().zip(covs.iter()) {
        assert!(close(*a, *b), "agent_covs {a} vs {b}");
    }
    let yaws: Array3<f64> = z.by_name("agent_yaws.npy").unwrap();
    for (a, b) in wl.agent_yaws.iter().zip(yaws.iter()) {
        assert!(close(*a, *b), "agent_yaws {a} vs {b}");
    }
    let sizes: Array2<f64> = z.by_name("agent_sizes.npy").unwrap();
    assert_eq!(wl.agent_sizes, sizes);
    let types: Array1<i64> = z.by_name("agent_types.npy").unwrap();
    let codes: Vec<i64> = wl.agent_types.iter().map(|t| *t as i64).collect();
    assert_eq!(codes, types.to_vec());
}

#[test]
fn the_auto_level_batches_after_a_dense_group_and_not_after_a_sparse_one() {
    use riskcore::Scene;
    use riskcore::isa::Isa;
    use riskcore::risk::{AgentRisk, AgentTable, GROUP, GroupScratch, ego_steps, group_risk_on};
    if Isa::best() < Isa::Avx512Auto {
        return; // no AVX-512 on this CPU: the level does not exist
    }
    let group = |scene: &Scene<'_>, cfg: &RiskConfig, scratch: &mut GroupScratch| {
        let dims = scene.validate().unwrap();
        let table = AgentTable::new(scene, &dims, cfg);
        let egos: Vec<_> = (0..GROUP).map(|c| ego_steps(scene, &dims, c)).collect();
        let mut outs: Vec<Vec<AgentRisk>> = vec![Vec::new(); GROUP];
        group_risk_on(
            Isa::Avx512Auto,
            &egos,
            &table,
            cfg,
            false,
            scratch,
            &mut outs,
        );
    };
    let mut scratch = GroupScratch::default();
    assert!(!scratch.side_by_side_next()); // a task starts one at a time
    // dense: every agent within 3 m of every candidate, about 750 exact integrals per candidate
    group(
        &workloads::dense().scene(),
        &RiskConfig::default(),
        &mut scratch,
    );
    assert!(scratch.side_by_side_next());
    // a recorded planning cycle: about 11 per candidate
    let fixtures = riskcore_bench::fixtures::planning_fixtures().unwrap();
    let cycle = fixtures.iter().find(|f| f.name == "cycle_01").unwrap();
    group(&cycle.scene(), &cycle.config, &mut scratch);
    assert!(!scratch.side_by_side_next());
}
