//! The branch and bound over t of `score` against the exhaustive reference, bit for bit, and the
//! bound it relies on against the computed probability.

#[path = "../../riskcore/tests/common/mod.rs"]
mod common;
mod support;

use ndarray::Axis;
use proptest::prelude::*;
use riskcore::bvn::norm_cdf;
use riskcore::isa::Isa;
use riskcore::probability::{
    AgentStep, EgoStep, Footprint, Gate, paper_bound, paper_proves_gate, probability, tail_bound,
};
use riskcore::score::{score_exhaustive, score_on};
use riskcore::{CareMode, Combine, HarmModel, ModeAggregation, ProbabilityMode, RiskConfig, score};
use riskcore_bench::fixtures::planning_fixtures;
use riskcore_bench::workloads::{self, Workload};
use support::{assert_bit_identical, random_scene};

/// Every `stride`-th candidate of a workload (the exhaustive reference is slow in debug builds).
fn subsample(wl: &Workload, stride: usize) -> Workload {
    let keep: Vec<usize> = (0..wl.ego_states.shape()[0]).step_by(stride).collect();
    let mut out = wl.clone();
    out.ego_states = wl.ego_states.select(Axis(0), &keep);
    out
}

fn check_workload(wl: &Workload, stride: usize, what: &str) {
    let wl = subsample(wl, stride);
    let scene = wl.scene();
    for cfg in [
        RiskConfig::default(),
        RiskConfig {
            modes: ModeAggregation::Top,
            combine: Combine::Sum,
            ..RiskConfig::default()
        },
    ] {
        let fast = score(&scene, &cfg, Some(2)).unwrap();
        let reference = score_exhaustive(&scene, &cfg, Some(1)).unwrap();
        assert_bit_identical(&fast, &reference, what);
    }
}

#[test]
fn bnb_is_bit_identical_on_intersection() {
    check_workload(&workloads::intersection(), 7, "intersection");
}

#[test]
fn bnb_is_bit_identical_on_multi_modal() {
    check_workload(&workloads::multi_modal(), 29, "multi_modal");
}

#[test]
fn bnb_is_bit_identical_on_dense() {
    check_workload(&workloads::dense(), 13, "dense");
}

/// The recorded planning cycles (IR-Pred's wide early covariances: most exact integrals there were
/// only for "P >= gate" at a higher-harm step, which `paper_proves_gate` now settles).
#[test]
fn bnb_is_bit_identical_on_planning_cycles() {
    for fx in planning_fixtures().unwrap() {
        let keep: Vec<usize> = (0..fx.ego_states.shape()[0]).step_by(11).collect();
        let mut fx = fx;
        fx.ego_states = fx.ego_states.select(Axis(0), &keep);
        let scene = fx.scene();
        let fast = score(&scene, &fx.config, Some(2)).unwrap();
        let reference = score_exhaustive(&scene, &fx.config, Some(1)).unwrap();
        assert_bit_identical(&fast, &reference, &fx.name);
    }
}

/// A sweep of ego positions past an agent: every proof holds, and the proof settles most steps whose
/// P is far above the gate (its purpose), so a proof that never fires fails here too.
#[test]
fn gate_proofs_are_sound_and_settle_most_clear_cases() {
    let cfg = RiskConfig::default();
    let gate = Gate::new(&cfg);
    let fp = Footprint::new(5.0, 2.0, ProbabilityMode::Paper);
    let (mut clear, mut proven_clear, mut proven) = (0, 0, 0);
    for (sx, sy, r) in [
        (0.3, 0.2, 0.0),
        (1.0, 0.4, 0.6),
        (0.15, 0.6, -0.9),
        (2.0, 2.0, 0.3),
    ] {
        let c = r * sx * sy;
        let a = AgentStep::new(
            [0.0, 0.0],
            0.4,
            5.0,
            [[sx * sx, c], [c, sy * sy]],
            4.5,
            0.1,
            &fp,
            &gate,
            None,
        );
        for i in -60..=60 {
            for j in -30..=30 {
                let e = EgoStep::new(0.2 * i as f64, 0.2 * j as f64, 0.1 * (i + j) as f64, 8.0);
                let p = probability(&e, &fp, &a, &gate, &cfg);
                let ok = paper_proves_gate(&e, &fp, &a, &gate);
                if ok {
                    assert!(p >= cfg.gate_probability, "proof at ({i}, {j}) but P = {p}");
                    proven += 1;
                }
                if p >= 1e4 * cfg.gate_probability {
                    clear += 1;
                    proven_clear += ok as usize;
                }
            }
        }
    }
    assert!(proven > 0);
    assert!(
        proven_clear as f64 >= 0.75 * clear as f64,
        "{proven_clear} of {clear} proven"
    );
}

#[test]
fn tail_bound_dominates_the_normal_tail() {
    for i in 1..400_000 {
        let x = i as f64 * 1e-4;
        let exact = norm_cdf(-x);
        let b = tail_bound(x);
        assert!(b >= exact, "x {x}: {b} < {exact}");
        assert!(b <= 1.01 * exact || x > 37.0, "x {x}: {b} loose vs {exact}");
    }
}

/// The default config with the points combined by `Sum` or `Mean` and a gate of 10^-`gate_exp`, and
/// its gate.
fn gated_config(sum: bool, gate_exp: i32) -> (RiskConfig, Gate) {
    let cfg = RiskConfig {
        combine: if sum { Combine::Sum } else { Combine::Mean },
        gate_probability: 10f64.powi(-gate_exp),
        ..RiskConfig::default()
    };
    let gate = Gate::new(&cfg);
    (cfg, gate)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn bnb_is_bit_identical_on_random_scenes(seed in any::<u64>(), n in 1usize..5, m in 1usize..4,
            t in 1usize..30, sum in any::<bool>(), top in any::<bool>(), model in 0usize..8,
            gate_exp in 4i32..13, care in any::<bool>(), floor in 0u8..3) {
        // 11 candidates: one full group of the side-by-side walk (`Isa::Avx512`) and a partial one.
        let o = random_scene(seed, 11, n, m, t);
        let cfg = RiskConfig {
            combine: if sum { Combine::Sum } else { Combine::Mean },
            modes: if top { ModeAggregation::Top } else { ModeAggregation::Expected },
            harm_model: HarmModel::ALL[model],
            gate_probability: 10f64.powi(-gate_exp),
            care: if care { CareMode::AllPairs } else { CareMode::EgoPairs },
            // no floor, the planner's, and one above most of the scenes' harms (ties between steps)
            harm_floor: [0.0, 0.05, 0.5][floor as usize],
            ..RiskConfig::default()
        };
        let fast = score(&o.scene(), &cfg, Some(1)).unwrap();
        let reference = score_exhaustive(&o.scene(), &cfg, Some(1)).unwrap();
        assert_bit_identical(&fast, &reference, "random");
        let best = score_on(&o.scene(), &cfg, Some(1), Isa::best()).unwrap();
        assert_bit_identical(&best, &reference, "random, best instruction set");
        let etp = RiskConfig { probability_mode: ProbabilityMode::Etp, ..cfg };
        let fast = score(&o.scene(), &etp, Some(1)).unwrap();
        let reference = score_exhaustive(&o.scene(), &etp, Some(1)).unwrap();
        assert_bit_identical(&fast, &reference, "random etp");
    }

    #[test]
    fn paper_bound_dominates_the_computed_probability(ex in -10.0f64..10.0, ey in -10.0f64..10.0,
            yaw in -3.2f64..3.2, ayaw in -3.2f64..3.2, sx in 0.001f64..3.0, sy in 0.001f64..3.0,
            r in -1.0f64..1.0, length in 0.5f64..6.0, sum in any::<bool>(), zero in 0u8..4,
            gate_exp in 3i32..14) {
        let (cfg, gate) = gated_config(sum, gate_exp);
        let fp = Footprint::new(4.5, 1.8, ProbabilityMode::Paper);
        let e = EgoStep::new(ex, ey, yaw, 10.0);
        // Degenerate covariances too: a zero variance, or a perfectly correlated pair.
        let (vx, vy, cxy) = match zero {
            0 => (0.0, sy * sy, 0.0),
            1 => (sx * sx, sy * sy, sx * sy),
            _ => (sx * sx, sy * sy, r * sx * sy),
        };
        let a = AgentStep::new([0.0, 0.0], ayaw, 5.0, [[vx, cxy], [cxy, vy]], length, 0.1, &fp,
            &gate, None);
        let p = probability(&e, &fp, &a, &gate, &cfg);
        let ub = paper_bound(&e, &fp, &a, &gate, cfg.combine);
        prop_assert!(ub >= p, "bound {} < P {}", ub, p);
        prop_assert_eq!(ub == 0.0, p == 0.0 && ub == 0.0);
        if ub == 0.0 {
            prop_assert_eq!(p, 0.0);
        }
        if paper_proves_gate(&e, &fp, &a, &gate) {
            prop_assert!(p >= cfg.gate_probability, "proof of P >= {} but P = {}",
                cfg.gate_probability, p);
        }
    }

    /// The proof near its threshold: agents a few metres off with small variances, where P spans the
    /// gate (1e-3 .. 1e-14) and the grid cells' least densities sit close to the need.
    #[test]
    fn gate_proofs_hold_near_the_gate(ex in -8.0f64..8.0, ey in -4.0f64..4.0, yaw in -3.2f64..3.2,
            ayaw in -3.2f64..3.2, sx in 0.05f64..1.0, sy in 0.05f64..1.0, r in -0.99f64..0.99,
            sum in any::<bool>(), gate_exp in 6i32..13) {
        let (cfg, gate) = gated_config(sum, gate_exp);
        let fp = Footprint::new(5.0, 2.0, ProbabilityMode::Paper);
        let e = EgoStep::new(ex, ey, yaw, 8.0);
        let c = r * sx * sy;
        let a = AgentStep::new([0.0, 0.0], ayaw, 5.0, [[sx * sx, c], [c, sy * sy]], 4.5, 0.1, &fp,
            &gate, None);
        let p = probability(&e, &fp, &a, &gate, &cfg);
        if paper_proves_gate(&e, &fp, &a, &gate) {
            prop_assert!(p >= cfg.gate_probability, "proof of P >= {} but P = {}",
                cfg.gate_probability, p);
        }
    }
}
