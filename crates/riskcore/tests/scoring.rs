//! End-to-end scoring: hand-worked scenes, invariances, determinism, gating, and regression tests
//! named after the reference defects we avoid.

mod common;

use common::Owned;
use ndarray::{Array2, Array3, Array4, Array5};
use proptest::prelude::*;
use riskcore::harm::{HarmModel, sigmoid};
use riskcore::probability::{EgoStep, Footprint, point_bound};
use riskcore::{AgentType, ProbabilityMode, RiskConfig, collision_probability, score};

fn one_agent(
    ego_xy: [f64; 2],
    ego_yaw: f64,
    ego_v: f64,
    agent_xy: [f64; 2],
    agent_yaw: f64,
    agent_v: f64,
    var: f64,
) -> Owned {
    let mut o = Owned::simple(1, 1, 1, 1);
    o.ego = Array3::from_shape_vec((1, 1, 4), vec![ego_xy[0], ego_xy[1], ego_yaw, ego_v]).unwrap();
    o.means = Array4::from_shape_vec((1, 1, 1, 2), agent_xy.to_vec()).unwrap();
    o.covs = Array5::from_shape_fn(
        (1, 1, 1, 2, 2),
        |(_, _, _, a, b)| if a == b { var } else { 0.0 },
    );
    o.yaws = Some(Array3::from_elem((1, 1, 1), agent_yaw));
    o.speeds = Some(Array3::from_elem((1, 1, 1), agent_v));
    o
}

#[test]
fn no_agents_costs_are_the_boundary_harm() {
    let mut o = Owned::simple(2, 10, 0, 1);
    // A boundary line at y = 1.2 that candidate 1 (y = 0.5, half width 0.9) touches from step 0.
    o.boundary = vec![ndarray::arr2(&[[-10.0, 1.2], [100.0, 1.2]])];
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert_eq!(out.boundary_step, vec![-1, 0]);
    let hb = sigmoid(-4.591 + 0.185 * 10.0);
    assert_eq!(out.boundary_harm[1], hb);
    assert_eq!(out.safety, vec![0.0, hb]);
    assert_eq!(out.care, vec![0.0, 0.0]);
    assert!((out.responsiveness[1] / hb.powi(10) - 1.0).abs() < 1e-12);
    assert_eq!(out.validity, vec![10, 2]);
    assert_eq!(out.best, 0);
}

#[test]
fn one_agent_hand_worked() {
    // Ego at the origin heading +x at 10 m/s; a car 1 m ahead, standing, isotropic variance 0.2.
    let o = one_agent([0.0, 0.0], 0.0, 10.0, [1.0, 0.0], 0.0, 0.0, 0.2);
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    // P: mean over centre (1, 0), front (3.25, 0), rear (-1.25, 0) of the box [-2.25, 2.25] x [-0.9, 0.9].
    let s = 0.2f64.sqrt();
    let phi = riskcore::bvn::norm_cdf;
    let box1 =
        |c: f64| (phi((2.25 - c) / s) - phi((-2.25 - c) / s)) * (phi(0.9 / s) - phi(-0.9 / s));
    let p = (box1(1.0) + box1(3.25) + box1(-1.25)) / 3.0;
    assert!((out.max_prob[0] - p).abs() < 1e-12);
    // Harm: equal masses (both 4.5 x 1.8 -> 1475 kg): dv = 5 each; ego hit in front, agent in the rear.
    let m = AgentType::Car.mass(4.5, 1.8);
    assert!((m - 1474.6).abs() < 1.0);
    let h_ego = HarmModel::Lr4s.protected_harm(5.0, 0.0);
    let h_obs = HarmModel::Lr4s.protected_harm(5.0, std::f64::consts::PI);
    assert!((out.ego_risk[0] - h_ego * p).abs() < 1e-12);
    assert!((out.agent_risk[0] - h_obs * p).abs() < 1e-12);
    assert!((out.max_harm[0] - h_obs).abs() < 1e-15);
    let safety = (h_ego * p + h_obs * p) / 2.0;
    let care = 2.0 * (h_ego * p - h_obs * p).abs();
    let resp = h_ego.max(h_obs).powi(10);
    assert!((out.safety[0] - safety).abs() < 1e-14);
    assert!((out.care[0] - care).abs() < 1e-14);
    assert!((out.responsiveness[0] / resp - 1.0).abs() < 1e-12);
    assert!((out.cost[0] - 33.3 * (safety + care + resp)).abs() < 1e-12);
    assert_eq!(out.validity[0], 1); // the boxes overlap
}

#[test]
fn harm_floor_raises_low_speed_harms_and_nothing_else() {
    // The hand-worked scene at 2 m/s: dv = 1 each, harms 0.013 / 0.009, both below a 0.05 floor;
    // at 20 m/s (dv 10: 0.064 front) the ego's harm is above it and keeps its value.
    let floor = 0.05;
    let cfg = RiskConfig {
        harm_floor: floor,
        ..RiskConfig::default()
    };
    let slow = one_agent([0.0, 0.0], 0.0, 2.0, [1.0, 0.0], 0.0, 0.0, 0.2);
    let plain = score(&slow.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let floored = score(&slow.scene(), &cfg, Some(1)).unwrap();
    let p = plain.max_prob[0];
    assert_eq!(floored.max_prob[0], p);
    assert!(HarmModel::Lr4s.protected_harm(1.0, 0.0) < floor);
    assert!(plain.ego_risk[0] < floor * p && plain.agent_risk[0] < floor * p);
    assert_eq!(floored.ego_risk[0], floor * p);
    assert_eq!(floored.agent_risk[0], floor * p);
    assert_eq!(floored.max_harm[0], floor);
    let fast = one_agent([0.0, 0.0], 0.0, 20.0, [1.0, 0.0], 0.0, 0.0, 0.2);
    let plain = score(&fast.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let floored = score(&fast.scene(), &cfg, Some(1)).unwrap();
    let h_ego = HarmModel::Lr4s.protected_harm(10.0, 0.0);
    assert!(h_ego > floor);
    assert_eq!(floored.ego_risk[0], plain.ego_risk[0]);
    // the boundary's harm is not floored
    let mut o = Owned::simple(2, 1, 0, 1);
    o.boundary = vec![ndarray::arr2(&[[-10.0, 1.2], [100.0, 1.2]])];
    let out = score(
        &o.scene(),
        &RiskConfig {
            harm_floor: 0.5,
            ..RiskConfig::default()
        },
        Some(1),
    )
    .unwrap();
    assert_eq!(out.boundary_harm[1], sigmoid(-4.591 + 0.185 * 10.0));
}

#[test]
fn harm_floor_outside_zero_one_is_a_config_error() {
    for bad in [-0.1, 1.5, f64::NAN] {
        let cfg = RiskConfig {
            harm_floor: bad,
            ..RiskConfig::default()
        };
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("harm_floor"), "{err}");
    }
}

#[test]
fn unprotected_agent_uses_the_vulnerable_road_user_models() {
    let mut o = one_agent([0.0, 0.0], 0.0, 10.0, [1.5, 0.0], 0.0, 0.0, 0.2);
    o.types = vec![AgentType::Pedestrian];
    o.sizes = ndarray::arr2(&[[0.5, 0.5]]);
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let m_ego = AgentType::Car.mass(4.5, 1.8);
    let dv_ped = m_ego / (m_ego + 75.0) * 10.0;
    let dv_ego = 75.0 / (m_ego + 75.0) * 10.0;
    assert!((out.max_harm[0] - sigmoid(-3.164 + 0.288 * dv_ped)).abs() < 1e-15);
    let p = out.max_prob[0];
    assert!((out.ego_risk[0] - sigmoid(-4.591 + 0.185 * dv_ego) * p).abs() < 1e-15);
}

#[test]
fn probability_combine_sum_is_capped() {
    let o = one_agent([0.0, 0.0], 0.0, 10.0, [0.0, 0.0], 0.0, 0.0, 0.01);
    let cfg = RiskConfig {
        combine: riskcore::Combine::Sum,
        ..RiskConfig::default()
    };
    let p = collision_probability(&o.scene(), &cfg, Some(1)).unwrap();
    assert_eq!(p[[0, 0, 0, 0]], 1.0);
    let mean = collision_probability(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert!(mean[[0, 0, 0, 0]] < 1.0 && mean[[0, 0, 0, 0]] > 0.5);
}

fn rigid(o: &Owned, angle: f64, shift: [f64; 2]) -> Owned {
    let (s, c) = angle.sin_cos();
    let mut r = o.clone();
    let rot = |x: f64, y: f64| [c * x - s * y + shift[0], s * x + c * y + shift[1]];
    for mut row in r.ego.rows_mut() {
        let p = rot(row[0], row[1]);
        row[0] = p[0];
        row[1] = p[1];
        row[2] += angle;
    }
    for mut row in r.means.rows_mut() {
        let p = rot(row[0], row[1]);
        row[0] = p[0];
        row[1] = p[1];
    }
    for j in 0..r.covs.shape()[0] {
        for m in 0..r.covs.shape()[1] {
            for t in 0..r.covs.shape()[2] {
                let a = o.covs.slice(ndarray::s![j, m, t, .., ..]);
                let (xx, xy, yy) = (a[[0, 0]], a[[0, 1]], a[[1, 1]]);
                let nxx = c * c * xx - 2.0 * c * s * xy + s * s * yy;
                let nyy = s * s * xx + 2.0 * c * s * xy + c * c * yy;
                let nxy = c * s * (xx - yy) + (c * c - s * s) * xy;
                r.covs[[j, m, t, 0, 0]] = nxx;
                r.covs[[j, m, t, 1, 1]] = nyy;
                r.covs[[j, m, t, 0, 1]] = nxy;
                r.covs[[j, m, t, 1, 0]] = nxy;
            }
        }
    }
    if let Some(y) = r.yaws.as_mut() {
        y.mapv_inplace(|v| v + angle);
    }
    for b in r.boundary.iter_mut() {
        for mut row in b.rows_mut() {
            let p = rot(row[0], row[1]);
            row[0] = p[0];
            row[1] = p[1];
        }
    }
    r
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + x.abs()),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

/// Regression: the reference's ego boxes are world-axis-aligned, so rotating the scene changed P.
#[test]
fn regression_world_aligned_boxes_rigid_motion_invariance() {
    let mut o = Owned::simple(4, 12, 3, 2);
    o.covs.mapv_inplace(|v| v * 1.5);
    o.covs[[0, 0, 3, 0, 1]] = 0.1;
    o.covs[[0, 0, 3, 1, 0]] = 0.1;
    o.boundary = vec![ndarray::arr2(&[[-10.0, 2.2], [50.0, 2.6]])];
    let cfg = RiskConfig::default();
    let base = score(&o.scene(), &cfg, Some(1)).unwrap();
    for angle in [0.3, std::f64::consts::FRAC_PI_2, 2.5, -2.0] {
        let r = rigid(&o, angle, [100.0, -40.0]);
        let out = score(&r.scene(), &cfg, Some(1)).unwrap();
        assert_close(&base.max_prob, &out.max_prob, 1e-9, "max_prob");
        assert_close(&base.ego_risk, &out.ego_risk, 1e-9, "ego_risk");
        assert_close(&base.agent_risk, &out.agent_risk, 1e-9, "agent_risk");
        assert_close(&base.cost, &out.cost, 1e-9, "cost");
        assert_eq!(base.validity, out.validity);
        assert_eq!(base.boundary_step, out.boundary_step);
    }
    // The etp mode keeps the reference's world-aligned boxes: not invariant.
    let etp = RiskConfig {
        probability_mode: ProbabilityMode::Etp,
        ..cfg
    };
    let a = collision_probability(&o.scene(), &etp, Some(1)).unwrap();
    let b = collision_probability(&rigid(&o, 0.7, [0.0, 0.0]).scene(), &etp, Some(1)).unwrap();
    assert!(a.iter().zip(b.iter()).any(|(x, y)| (x - y).abs() > 1e-6));
}

#[test]
fn agent_permutation_permutes_the_results() {
    let o = Owned::simple(3, 10, 3, 1);
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let perm = [2usize, 0, 1];
    let mut p = o.clone();
    for (new, &old) in perm.iter().enumerate() {
        p.means
            .slice_mut(ndarray::s![new, .., .., ..])
            .assign(&o.means.slice(ndarray::s![old, .., .., ..]));
        p.covs
            .slice_mut(ndarray::s![new, .., .., .., ..])
            .assign(&o.covs.slice(ndarray::s![old, .., .., .., ..]));
    }
    let outp = score(&p.scene(), &RiskConfig::default(), Some(1)).unwrap();
    for c in 0..3 {
        for (new, &old) in perm.iter().enumerate() {
            assert_eq!(outp.ego_risk[c * 3 + new], out.ego_risk[c * 3 + old]);
            assert_eq!(outp.max_prob[c * 3 + new], out.max_prob[c * 3 + old]);
        }
    }
    assert_close(&out.cost, &outp.cost, 1e-14, "cost");
    assert_close(&out.care, &outp.care, 1e-14, "care");
}

proptest! {
    /// The half-plane bound is an upper bound of every point's exact probability.
    #[test]
    fn gate_bound_dominates_the_exact_probability(ex in -8.0f64..8.0, ey in -8.0f64..8.0, yaw in -3.2f64..3.2,
                                                  a in 0.05f64..3.0, b in 0.05f64..3.0, r in -0.95f64..0.95,
                                                  l in 1.0f64..6.0, w in 0.5f64..2.5) {
        let ego = EgoStep::new(ex, ey, yaw, 0.0);
        let fp = Footprint::new(l, w, ProbabilityMode::Paper);
        let off = r * (a * b).sqrt();
        let cov = [a, off, b];
        // Exact: the point (origin) in the ego frame, Σ rotated.
        let (s, c) = yaw.sin_cos();
        let (wx, wy) = (-ex, -ey);
        let d = [c * wx + s * wy, -s * wx + c * wy];
        let sx = c * c * a + 2.0 * c * s * off + s * s * b;
        let sy = s * s * a - 2.0 * c * s * off + c * c * b;
        let sxy = c * s * (b - a) + (c * c - s * s) * off;
        let exact = riskcore::bvn::bvn_rectangle([-l / 2.0 - d[0], -w / 2.0 - d[1]], [l / 2.0 - d[0], w / 2.0 - d[1]], [0.0, 0.0], [[sx, sxy], [sxy, sy]]);
        let bound = point_bound(&ego, &fp, [0.0, 0.0], cov);
        // The computed "exact" value may exceed the true integral by the series' truncation allowance.
        prop_assert!(exact <= bound + riskcore::bvn::SERIES_TOLERANCE, "exact {} > bound {}", exact, bound);
    }
}

/// Regression: the reference pairs ego step k with prediction k-1 (off by one). Here P at step t uses
/// the agent at step t: an agent that meets the ego exactly at step 4 peaks at step 4.
#[test]
fn regression_off_by_one_time() {
    let t = 9;
    let mut o = Owned::simple(1, t, 1, 1);
    o.ego = Array3::from_shape_fn((1, t, 4), |(_, s, k)| [s as f64 * 1.0, 0.0, 0.0, 10.0][k]);
    // The agent crosses the ego's path (moving along +y) and is at the ego's position at step 4.
    o.means = Array4::from_shape_fn((1, 1, t, 2), |(_, _, s, k)| {
        [4.0, (s as f64 - 4.0) * 1.5][k]
    });
    o.covs = Array5::from_shape_fn(
        (1, 1, t, 2, 2),
        |(_, _, _, a, b)| if a == b { 0.1 } else { 0.0 },
    );
    let p = collision_probability(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let argmax = (0..t)
        .max_by(|&a, &b| p[[0, 0, 0, a]].total_cmp(&p[[0, 0, 0, b]]))
        .unwrap();
    assert_eq!(argmax, 4);
    let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert_eq!(out.max_risk_step[0], 4);
}

/// Regression: the reference leaves the impact angles unwrapped, so an angle past ±π fell into "rear".
/// A car dead ahead of an ego heading at yaw 3.0 (relative angle atan2 - yaw = -6.28 + ...) is a
/// front impact for the ego.
#[test]
fn regression_unwrapped_angles() {
    let yaw = 3.0f64;
    let ahead = [2.0 * yaw.cos(), 2.0 * yaw.sin()];
    // atan2 of `ahead` is -3.28 + 2π = 3.0; with the agent slightly below the heading, atan2 returns
    // about -3.1 and the raw difference -3.1 - 3.0 = -6.1 is < -π.
    let below = [2.0 * (yaw + 0.2).cos(), 2.0 * (yaw + 0.2).sin()];
    for agent in [ahead, below] {
        let o = one_agent([0.0, 0.0], yaw, 10.0, agent, yaw, 0.0, 0.2);
        let out = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
        let m = AgentType::Car.mass(4.5, 1.8);
        let dv = 0.5 * 10.0 * (m / m);
        let front = HarmModel::Lr4s.protected_harm(dv, 0.0);
        assert!((out.ego_risk[0] / out.max_prob[0] - front).abs() < 1e-12);
    }
}

/// Regression: the reference feeds the margin-inflated size (L + 1, W + 0.5) to the mass regression,
/// turning a 1475 kg car into about 2679 kg.
#[test]
fn regression_inflated_mass() {
    for mode in [ProbabilityMode::Paper, ProbabilityMode::Etp] {
        let o = one_agent([0.0, 0.0], 0.0, 10.0, [1.0, 0.0], 0.0, 0.0, 0.2);
        let cfg = RiskConfig {
            probability_mode: mode,
            ..RiskConfig::default()
        };
        let out = score(&o.scene(), &cfg, Some(1)).unwrap();
        // Equal true sizes -> equal masses -> dv = 5 for both.
        let h_ego = HarmModel::Lr4s.protected_harm(5.0, 0.0);
        assert!(
            (out.ego_risk[0] / out.max_prob[0] - h_ego).abs() < 1e-12,
            "{mode:?}"
        );
    }
}

/// Regression: the reference tests `dx < 1e-4 and dy < 1e-4` with the sign, so an agent moving towards
/// -x and -y was "stationary" and got a stale heading.
#[test]
fn regression_signed_stationary_test() {
    let t = 6;
    let mut o = Owned::simple(1, t, 1, 1);
    o.means = Array4::from_shape_fn((1, 1, t, 2), |(_, _, s, _)| 5.0 - 0.5 * s as f64);
    o.yaws = None;
    o.speeds = None;
    let table = riskcore::risk::AgentTable::new(
        &o.scene(),
        &o.scene().validate().unwrap(),
        &RiskConfig::default(),
    );
    let step = table.step(0, 0, 2);
    assert!((step.yaw + 3.0 * std::f64::consts::FRAC_PI_4).abs() < 1e-12);
    let v = 0.5f64.hypot(0.5) / 0.1;
    assert!((step.velocity[0] + v / 2f64.sqrt()).abs() < 1e-9);
}

#[test]
fn top_mode_uses_only_the_most_probable_mode() {
    let mut o = Owned::simple(1, 10, 1, 2);
    o.probs = Some(ndarray::arr2(&[[0.3, 0.7]]));
    // Mode 0 collides, mode 1 is far away.
    o.means.slice_mut(ndarray::s![0, 1, .., 1]).fill(40.0);
    let expected = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let top = score(
        &o.scene(),
        &RiskConfig {
            modes: riskcore::ModeAggregation::Top,
            ..RiskConfig::default()
        },
        Some(1),
    )
    .unwrap();
    assert_eq!(top.ego_risk[0], 0.0);
    assert!(expected.ego_risk[0] > 0.0);
    assert_eq!(top.max_risk_step[0], -1);
}

#[test]
fn derived_ego_speed_matches_the_given_one() {
    let o = Owned::simple(2, 8, 2, 1);
    let mut o3 = o.clone();
    o3.ego = o.ego.slice(ndarray::s![.., .., ..3]).to_owned();
    let a = score(&o.scene(), &RiskConfig::default(), Some(1)).unwrap();
    let b = score(&o3.scene(), &RiskConfig::default(), Some(1)).unwrap();
    assert_close(&a.ego_risk, &b.ego_risk, 1e-9, "ego_risk");
}

#[test]
fn planner_terms_enter_the_cost() {
    let mut o = Owned::simple(2, 8, 0, 1);
    o.reference = Some(Array2::from_shape_vec((2, 2), vec![0.0, 0.0, 100.0, 0.0]).unwrap());
    let cfg = RiskConfig {
        w_lateral: 2.0,
        w_speed: 1.0,
        desired_speed: Some(12.0),
        ..RiskConfig::default()
    };
    let out = score(&o.scene(), &cfg, Some(1)).unwrap();
    assert!((out.cost[0] - 2.0).abs() < 1e-12); // |12 - 10|
    assert!((out.cost[1] - (2.0 + 2.0 * 0.5)).abs() < 1e-12); // + 2 * mean offset 0.5
}
