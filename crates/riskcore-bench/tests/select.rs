//! `select` against `score`: the same best candidate, and for every candidate it scores the same
//! bits; the candidates it skips could not have been the best; the same selection on any thread
//! count.

#[path = "../../riskcore/tests/common/mod.rs"]
mod common;
mod support;

use ndarray::{Array2, Axis};
use proptest::prelude::*;
use riskcore::isa::Isa;
use riskcore::select::{FIRST_BATCH, select_on};
use riskcore::validity::{LEVEL_NOT_SCORED, LEVEL_RISK, LEVEL_VALID};
use riskcore::{
    ModeAggregation, ProbabilityMode, RiskConfig, RiskScores, Scene, Selection, score, select,
};
use riskcore_bench::fixtures::planning_fixtures;
use riskcore_bench::workloads;
use support::random_scene;

/// Every per-candidate and per-(candidate, agent) value of candidate `c`, as bits.
fn row(s: &RiskScores, c: usize) -> Vec<u64> {
    let n = s.n_agents;
    let mut v: Vec<u64> = [
        s.cost[c],
        s.risk_loss[c],
        s.safety[c],
        s.care[c],
        s.responsiveness[c],
        s.boundary_harm[c],
    ]
    .iter()
    .map(|x| x.to_bits())
    .collect();
    for p in [&s.ego_risk, &s.agent_risk, &s.max_prob, &s.max_harm] {
        v.extend(p[c * n..(c + 1) * n].iter().map(|x| x.to_bits()));
    }
    v.extend(
        s.max_risk_step[c * n..(c + 1) * n]
            .iter()
            .map(|&k| k as u64),
    );
    v.push(s.boundary_step[c] as u64);
    v.push(s.validity[c] as u64);
    v
}

/// `sel` agrees with the full scores `full`: the same best; every scored candidate bit for bit;
/// every skipped one laid out as documented, and provably no better than the best (its cost is at
/// least the best cost, or its level lower). Returns the number of candidates scored.
fn assert_agrees(sel: &Selection, full: &RiskScores, what: &str) -> usize {
    let s = &sel.scores;
    assert_eq!(s.best, full.best, "{what}: best");
    assert_eq!(s.n_candidates, full.n_candidates, "{what}: C");
    assert!(sel.scored[s.best], "{what}: the best is scored");
    let (top, best_cost) = (full.validity[full.best], full.cost[full.best]);
    for c in 0..s.n_candidates {
        if sel.scored[c] {
            assert!(row(s, c) == row(full, c), "{what}: candidate {c}");
            continue;
        }
        assert_eq!(
            s.validity[c], LEVEL_NOT_SCORED,
            "{what}: candidate {c} level"
        );
        assert!(
            s.cost[c].is_nan() && s.risk_loss[c].is_nan(),
            "{what}: {c} NaN cost"
        );
        assert!(
            s.boundary_harm[c].is_nan() && s.boundary_step[c] == -1,
            "{what}: {c} boundary"
        );
        let n = s.n_agents;
        assert!(s.ego_risk[c * n..(c + 1) * n].iter().all(|x| x.is_nan()));
        assert!(s.max_risk_step[c * n..(c + 1) * n].iter().all(|&k| k == -1));
        // Skipped only when it cannot win.
        let v = full.validity[c];
        assert!(
            v < top || (v == top && (full.cost[c], c) > (best_cost, full.best)),
            "{what}: candidate {c} skipped (level {v}, cost {}) but could win",
            full.cost[c]
        );
    }
    sel.scored.iter().filter(|&&b| b).count()
}

/// `select` on one and two threads (the same selection) against `score`.
fn check(scene: &Scene<'_>, cfg: &RiskConfig, what: &str) -> usize {
    let full = score(scene, cfg, Some(2)).unwrap();
    let one = select(scene, cfg, Some(1)).unwrap();
    let two = select(scene, cfg, Some(2)).unwrap();
    assert_same(&one, &two, &format!("{what}: thread count"));
    let best_isa = select_on(scene, cfg, Some(2), Isa::best()).unwrap();
    assert_same(&best_isa, &one, &format!("{what}: instruction set"));
    assert_agrees(&one, &full, what)
}

/// Two selections are the same, bit for bit (NaN included).
fn assert_same(a: &Selection, b: &Selection, what: &str) {
    assert_eq!(a.scored, b.scored, "{what}: scored");
    assert_eq!(a.work, b.work, "{what}: work");
    assert_eq!(a.scores.best, b.scores.best, "{what}: best");
    for c in 0..a.scores.n_candidates {
        assert!(
            row(&a.scores, c) == row(&b.scores, c),
            "{what}: candidate {c}"
        );
    }
}

/// The recorded planning cycles (the exact calls of the planner). In `cycle_*` the best candidate is
/// among the cheapest by planner terms, so almost nothing beyond the first batch is scored; `select_*`
/// are the cycles picked for the opposite (`record_planning.py --pick select`): the best's cost is
/// mostly risk, the planner terms exclude few candidates, and most are scored.
#[test]
fn select_agrees_with_score_on_planning_cycles() {
    for fx in planning_fixtures().unwrap() {
        let scene = fx.scene();
        let scored = check(&scene, &fx.config, &fx.name);
        let c = scene.ego_states.shape()[0];
        if fx.name.starts_with("select_") {
            assert!(scored * 2 > c, "{}: {scored} of {c} scored", fx.name);
        } else {
            assert!(
                scored <= 2 * FIRST_BATCH && scored * 10 < c,
                "{}: {scored} of {c} scored",
                fx.name
            );
        }
    }
}

/// The synthetic workloads, with a desired speed so that the planner terms differ: `stress` (every
/// candidate overlaps a mean agent box: the search is among level 1), multi-modal, dense.
#[test]
fn select_agrees_with_score_on_workloads() {
    let cfg = RiskConfig {
        desired_speed: Some(12.0),
        w_speed: 1.0,
        ..RiskConfig::default()
    };
    for (name, wl, stride) in [
        ("stress", workloads::intersection(), 5),
        ("multi_modal", workloads::multi_modal(), 9),
        ("dense", workloads::dense_with(true), 1),
    ] {
        let keep: Vec<usize> = (0..wl.ego_states.shape()[0]).step_by(stride).collect();
        let mut wl = wl;
        wl.ego_states = wl.ego_states.select(Axis(0), &keep);
        check(&wl.scene(), &cfg, name);
    }
}

/// No candidate reaches level 10 (every risk above an acceptable maximum of 0): every candidate
/// that passes the risk-free checks must be scored, and the best is the cheapest level-3 one.
#[test]
fn select_scores_every_open_candidate_when_none_is_valid() {
    let o = random_scene(7, 40, 3, 2, 20);
    let cfg = RiskConfig {
        desired_speed: Some(10.0),
        w_speed: 1.0,
        max_acceptable_risk: 0.0,
        ..RiskConfig::default()
    };
    let full = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert!(full.validity.iter().all(|&v| v != LEVEL_VALID));
    assert!(full.validity.contains(&LEVEL_RISK));
    let sel = select(&o.scene(), &cfg, Some(1)).unwrap();
    assert_agrees(&sel, &full, "none valid");
    for c in 0..full.n_candidates {
        assert_eq!(
            sel.scored[c],
            full.validity[c] == LEVEL_RISK,
            "candidate {c}"
        );
    }
}

/// Regression guard for the tie rule: duplicated candidates (equal costs) resolve to the lowest
/// index, as in `score`, even when the duplicate with the lower index comes later in a batch.
#[test]
fn select_breaks_ties_by_lowest_index() {
    let base = random_scene(11, 6, 2, 2, 15);
    let mut o = base.clone();
    // 80 candidates: the six of `base` repeated, so every cost appears many times, across batches.
    let idx: Vec<usize> = (0..80).map(|i| (i * 5) % 6).collect();
    o.ego = base.ego.select(Axis(0), &idx);
    let cfg = RiskConfig {
        desired_speed: Some(8.0),
        w_speed: 1.0,
        ..RiskConfig::default()
    };
    check(&o.scene(), &cfg, "ties");
}

/// One car standing at `at` for `t` steps with a wide isotropic covariance (4 m² per axis).
fn standing_car(o: &mut common::Owned, at: [f64; 2], t: usize) {
    o.means = ndarray::Array4::from_shape_fn((1, 1, t, 2), |(_, _, _, k)| at[k]);
    o.covs = ndarray::Array5::from_shape_fn(
        (1, 1, t, 2, 2),
        |(_, _, _, a, b)| {
            if a == b { 4.0 } else { 0.0 }
        },
    );
}

/// Regression guard for the stopping level: the candidates cheapest by planner terms are all level 3
/// (they pass a standing car under a wide covariance, with a negligible risk weight, so their
/// costs stay the cheapest), the level-10 ones (far to the side) come after the first batch: a
/// level-3 cost must not stop the search, or a level-3 candidate would be chosen.
#[test]
fn select_keeps_searching_past_level_three_for_a_valid_candidate() {
    let (t, dt) = (20, 0.1);
    let mut o = common::Owned::simple(1, t, 1, 1);
    let n_risky = 3 * FIRST_BATCH;
    let c = n_risky + 16;
    o.ego = ndarray::Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
        let (y, v) = if ci < n_risky {
            (0.0, 10.0 + 0.01 * ci as f64)
        } else {
            (30.0, 13.0 + 0.01 * ci as f64)
        };
        [v * dt * (s + 1) as f64, y, 0.0, v][k]
    });
    standing_car(&mut o, [10.0, 2.5], t);
    let cfg = RiskConfig {
        desired_speed: Some(10.0),
        w_speed: 1.0,
        w_risk: 1e-9,
        max_acceptable_risk: 1e-6,
        ..RiskConfig::default()
    };
    let full = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert!(full.validity[..n_risky].iter().all(|&v| v == LEVEL_RISK));
    assert!(full.validity[n_risky..].iter().all(|&v| v == LEVEL_VALID));
    assert_eq!(full.best, n_risky);
    check(&o.scene(), &cfg, "level 3 first");
}

/// The best candidate deep in the bound's order: candidates further from a standing car (less
/// risk) drive further from the desired speed (larger planner terms), and the risk weight is high,
/// so the cost falls over several batches before it rises. Every candidate whose bound is below the
/// best cost must be scored.
#[test]
fn select_searches_past_the_first_batches_when_risk_dominates() {
    let (t, dt, c) = (20, 0.1, 240);
    let mut o = common::Owned::simple(1, t, 1, 1);
    o.ego = ndarray::Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
        let (y, v) = (0.03 * ci as f64, 10.0 + 0.005 * ci as f64);
        [v * dt * (s + 1) as f64, y, 0.0, v][k]
    });
    standing_car(&mut o, [10.0, -2.5], t);
    let cfg = RiskConfig {
        desired_speed: Some(10.0),
        w_speed: 1.0,
        w_risk: 100.0,
        max_acceptable_risk: 100.0,
        ..RiskConfig::default()
    };
    let full = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert!(full.best > 3 * FIRST_BATCH, "best {}", full.best);
    let scored = check(&o.scene(), &cfg, "deep");
    assert!(scored < c, "{scored} of {c} scored");
}

/// Regression guard for the jerk term in the speed bound: the best candidate is a jerky one far from
/// a standing car (no risk; its cost is its jerk term), found only in the second batch, after 32
/// smooth candidates that pass the car (their cost is their risk, above the jerky one's). A speed
/// bound that overstated the jerk term (three times it) would stop before the jerky candidate.
#[test]
fn select_bounds_the_jerk_term_exactly() {
    let (t, dt, n_smooth) = (20, 0.1, FIRST_BATCH);
    let mut o = common::Owned::simple(1, t, 1, 1);
    o.ego = ndarray::Array3::from_shape_fn((n_smooth + 1, t, 4), |(ci, s, k)| {
        if ci < n_smooth {
            [10.0 * dt * (s + 1) as f64, 0.05 * ci as f64, 0.0, 10.0][k]
        } else {
            // 10 m/s +- 0.5 alternating: |acceleration| 10 m/s², jerk 200 m/s³
            let v = |q: usize| 10.0 + if q.is_multiple_of(2) { 0.5 } else { -0.5 };
            let x: f64 = (0..=s).map(|q| v(q) * dt).sum();
            [x, 40.0, 0.0, v(s)][k]
        }
    });
    standing_car(&mut o, [10.0, 2.5], t);
    let base = RiskConfig {
        desired_speed: Some(10.0),
        w_speed: 1.0,
        max_acceptable_risk: 100.0,
        ..RiskConfig::default()
    };
    let smooth = score(&o.scene(), &base, Some(1)).unwrap();
    let least_risky = smooth.cost[..n_smooth]
        .iter()
        .fold(f64::INFINITY, |a, &b| a.min(b));
    assert!(least_risky > 0.0, "the smooth candidates carry risk");
    // The jerky candidate's mean squared jerk, then a weight that puts its cost at 0.6 of the
    // least risky smooth one's.
    let jerk_only = RiskConfig {
        w_jerk: 1.0,
        w_risk: 0.0,
        w_speed: 0.0,
        ..base
    };
    let msj = score(&o.scene(), &jerk_only, Some(1)).unwrap().cost[n_smooth];
    let cfg = RiskConfig {
        w_jerk: 0.6 * least_risky / msj,
        ..base
    };
    let full = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert_eq!(full.best, n_smooth, "the jerky candidate wins");
    check(&o.scene(), &cfg, "jerk");
}

/// A road boundary across some candidates' paths (level 2) and a lateral term along a reference.
fn with_boundary_and_reference(o: &mut common::Owned, y: f64) {
    o.boundary = vec![Array2::from_shape_vec((2, 2), vec![-50.0, y, 80.0, y]).unwrap()];
    o.reference = Some(Array2::from_shape_vec((2, 2), vec![-50.0, 0.0, 80.0, 0.0]).unwrap());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]

    #[test]
    fn select_agrees_with_score_on_random_scenes(seed in any::<u64>(), c in 1usize..120,
            n in 0usize..4, m in 1usize..3, t in 3usize..25, v_des in 0.0f64..20.0,
            w_lat in 0.0f64..2.0, w_speed in 0.0f64..2.0, w_jerk in 0.0f64..0.01, w_risk in 0.0f64..50.0,
            accept_exp in -3i32..3, boundary in proptest::option::of(-3.0f64..3.0),
            accel in -3.0f64..3.0, no_speed in any::<bool>(), etp in any::<bool>(),
            top in any::<bool>()) {
        let mut o = random_scene(seed, c, n.max(1), m, t);
        // Speeds that change along the candidate (the jerk term; every `accel` apart from 0 makes some
        // candidates brake or speed up differently), given or derived from the positions.
        let dt = o.dt;
        let ego = o.ego.clone();
        o.ego = ndarray::Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
            let time = dt * (s + 1) as f64;
            let a = accel * ((ci % 7) as f64 - 3.0) / 3.0;
            let (v0, yaw) = (ego[[ci, 0, 3]], ego[[ci, 0, 2]]);
            let d = v0 * time + 0.5 * a * time * time * time;
            let (sn, cs) = yaw.sin_cos();
            [d * cs, ego[[ci, 0, 1]] - v0 * dt * sn + d * sn, yaw, v0 + 1.5 * a * time * time][k]
        });
        if no_speed {
            o.ego = o.ego.slice_move(ndarray::s![.., .., 0..3]);
        }
        if n == 0 {
            // No agents: only the planner terms and the boundary count.
            o.means = o.means.slice_move(ndarray::s![0..0, .., .., ..]);
            o.covs = o.covs.slice_move(ndarray::s![0..0, .., .., .., ..]);
            o.sizes = o.sizes.slice_move(ndarray::s![0..0, ..]);
            o.types.clear();
            o.yaws = o.yaws.map(|a| a.slice_move(ndarray::s![0..0, .., ..]));
            o.speeds = o.speeds.map(|a| a.slice_move(ndarray::s![0..0, .., ..]));
            o.probs = o.probs.map(|a| a.slice_move(ndarray::s![0..0, ..]));
        }
        if let Some(y) = boundary {
            with_boundary_and_reference(&mut o, y);
        }
        let cfg = RiskConfig {
            desired_speed: Some(v_des),
            w_speed,
            w_lateral: if o.reference.is_some() { w_lat } else { 0.0 },
            w_jerk,
            w_risk,
            max_acceptable_risk: 10f64.powi(accept_exp),
            probability_mode: if etp { ProbabilityMode::Etp } else { ProbabilityMode::Paper },
            modes: if top { ModeAggregation::Top } else { ModeAggregation::Expected },
            ..RiskConfig::default()
        };
        check(&o.scene(), &cfg, "random");
    }
}
