//! Property tests of the invariants of `shared/spec/risk-model.md` at the level of the public entry
//! points (session 39): probabilities in [0, 1], mirror symmetry, P non-increasing as the agent moves
//! away along the line through the ego centre and as its covariance is scaled up (Anderson's
//! theorem: the footprint is centrally symmetric and convex, the Gaussian symmetric and unimodal),
//! harm non-decreasing in delta-v for every model and impact area, and results that do not depend on
//! the thread count or on the memory layout of the inputs.

mod common;

use common::Owned;
use ndarray::{Array3, Array4, Array5, ShapeBuilder};
use proptest::prelude::*;
use riskcore::harm::{HarmModel, boundary_harm, delta_v};
use riskcore::{Combine, ModeAggregation, RiskConfig, collision_probability, score, select};

/// A random scene: C candidates, N agents, M modes, T steps, drawn from `seed`.
fn random_scene(seed: u64, c: usize, n: usize, m: usize, t: usize) -> Owned {
    let mut state = seed | 1;
    let mut next = move || {
        // xorshift64*
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    };
    let dt = 0.1;
    let mut o = Owned::simple(c, t, n, m);
    let ego_v: Vec<f64> = (0..c).map(|_| 2.0 + 10.0 * next()).collect();
    let ego_y: Vec<f64> = (0..c).map(|_| 4.0 * next() - 2.0).collect();
    let ego_yaw: Vec<f64> = (0..c).map(|_| 0.4 * next() - 0.2).collect();
    o.ego = Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
        let d = ego_v[ci] * dt * (s + 1) as f64;
        let (sn, cs) = ego_yaw[ci].sin_cos();
        [d * cs, ego_y[ci] + d * sn, ego_yaw[ci], ego_v[ci]][k]
    });
    let start: Vec<[f64; 2]> = (0..n * m)
        .map(|_| [-5.0 + 25.0 * next(), -6.0 + 12.0 * next()])
        .collect();
    let vel: Vec<[f64; 2]> = (0..n * m)
        .map(|_| [-8.0 + 16.0 * next(), -3.0 + 6.0 * next()])
        .collect();
    o.means = Array4::from_shape_fn((n, m, t, 2), |(j, k, s, q)| {
        start[j * m + k][q] + vel[j * m + k][q] * dt * (s + 1) as f64
    });
    let cov: Vec<[f64; 3]> = (0..n * m)
        .map(|_| {
            let (a, b, r) = (0.05 + 2.0 * next(), 0.05 + 2.0 * next(), 1.8 * next() - 0.9);
            [a, r * (a * b).sqrt(), b]
        })
        .collect();
    o.covs = Array5::from_shape_fn((n, m, t, 2, 2), |(j, k, s, a, b)| {
        let [xx, xy, yy] = cov[j * m + k];
        let grow = 1.0 + 0.1 * s as f64;
        grow * [[xx, xy], [xy, yy]][a][b]
    });
    o.sizes = ndarray::Array2::from_shape_fn((n, 2), |(_, q)| {
        [2.0 + 4.0 * next(), 0.8 + 1.5 * next()][q]
    });
    let types = riskcore::AgentType::ALL;
    o.types = (0..n)
        .map(|_| types[(next() * types.len() as f64) as usize % types.len()])
        .collect();
    if m > 0 && n > 0 {
        let raw: Vec<f64> = (0..n * m).map(|_| 0.05 + next()).collect();
        o.probs = Some(ndarray::Array2::from_shape_fn((n, m), |(j, k)| {
            raw[j * m + k] / raw[j * m..(j + 1) * m].iter().sum::<f64>()
        }));
    }
    o
}

/// The scene mirrored in the world x axis: y -> -y, yaw -> -yaw, the covariances' off-diagonal negated.
fn mirrored(o: &Owned) -> Owned {
    let mut r = o.clone();
    r.ego.indexed_iter_mut().for_each(|((_, _, k), v)| {
        if k == 1 || k == 2 {
            *v = -*v;
        }
    });
    r.means.indexed_iter_mut().for_each(|((_, _, _, k), v)| {
        if k == 1 {
            *v = -*v;
        }
    });
    r.covs.indexed_iter_mut().for_each(|((_, _, _, a, b), v)| {
        if a != b {
            *v = -*v;
        }
    });
    if let Some(y) = r.yaws.as_mut() {
        y.mapv_inplace(|v| -v);
    }
    r
}

/// The same logical array in column-major memory (every stride differs from the row-major one).
fn fortran<D: ndarray::Dimension>(a: &ndarray::Array<f64, D>) -> ndarray::Array<f64, D> {
    let mut f = ndarray::Array::zeros(a.raw_dim().f());
    f.assign(a);
    f
}

/// One agent on the line through the ego centre at angle `dir` and distance `r`, heading along
/// that line, with covariance `cov` scaled by `k`; the ego stands at the origin with yaw `ego_yaw`.
fn on_a_ray(ego_yaw: f64, dir: f64, r: f64, cov: [f64; 3], k: f64, length: f64) -> Owned {
    let mut o = Owned::simple(1, 1, 1, 1);
    o.ego = Array3::from_shape_vec((1, 1, 4), vec![0.0, 0.0, ego_yaw, 5.0]).unwrap();
    o.means = Array4::from_shape_vec((1, 1, 1, 2), vec![r * dir.cos(), r * dir.sin()]).unwrap();
    o.covs = Array5::from_shape_vec(
        (1, 1, 1, 2, 2),
        vec![k * cov[0], k * cov[1], k * cov[1], k * cov[2]],
    )
    .unwrap();
    o.sizes = ndarray::Array2::from_shape_vec((1, 2), vec![length, 1.0]).unwrap();
    o.yaws = Some(Array3::from_elem((1, 1, 1), dir));
    o.speeds = Some(Array3::from_elem((1, 1, 1), 3.0));
    o
}

fn cov_strategy() -> impl Strategy<Value = [f64; 3]> {
    (0.02f64..4.0, 0.02f64..4.0, -0.95f64..0.95).prop_map(|(a, b, r)| [a, r * (a * b).sqrt(), b])
}

/// P(r, k) of [`on_a_ray`] under `config`.
fn p_on_ray(config: &RiskConfig, args: (f64, f64, f64, [f64; 3], f64, f64)) -> f64 {
    let (ego_yaw, dir, r, cov, k, length) = args;
    let o = on_a_ray(ego_yaw, dir, r, cov, k, length);
    collision_probability(&o.scene(), config, Some(1)).unwrap()[[0, 0, 0, 0]]
}

/// What the comparisons of P allow: the gate (a P below `gate_probability` may be reported as 0)
/// and the rectangle integrals' accuracy (the tetrachoric series' 1e-13 per rectangle, far inside
/// the spec's 1e-9).
const P_SLACK: f64 = 1e-10 + 1e-12;

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Session 39: every P and every max P of a random scene lies in [0, 1] (paper mode, both
    /// combine rules), and the risks and harms in [0, 1] too.
    #[test]
    fn session_39_probabilities_risks_and_harms_lie_in_the_unit_interval(
        seed in any::<u64>(), c in 1usize..6, n in 1usize..4, m in 1usize..3, t in 1usize..12,
        sum in any::<bool>(),
    ) {
        let o = random_scene(seed, c, n, m, t);
        let cfg = RiskConfig { combine: if sum { Combine::Sum } else { Combine::Mean }, ..RiskConfig::default() };
        let p = collision_probability(&o.scene(), &cfg, Some(1)).unwrap();
        prop_assert!(p.iter().all(|v| (0.0..=1.0).contains(v)), "{:?}", p);
        let s = score(&o.scene(), &cfg, Some(1)).unwrap();
        for v in [&s.max_prob, &s.max_harm, &s.ego_risk, &s.agent_risk] {
            prop_assert!(v.iter().all(|x| (0.0..=1.0).contains(x)), "{:?}", v);
        }
        // The reported max P is the max of collision_probability over modes and steps.
        for ci in 0..c {
            for j in 0..n {
                let want = p.slice(ndarray::s![ci, j, .., ..]).iter().copied().fold(0.0, f64::max);
                prop_assert_eq!(s.max_prob[ci * n + j], want);
            }
        }
    }

    /// Session 39: mirroring the scene in the x axis changes no probability, risk or cost beyond
    /// rounding.
    #[test]
    fn session_39_mirror_symmetry(seed in any::<u64>(), c in 1usize..5, n in 1usize..4, m in 1usize..3, t in 1usize..10) {
        let o = random_scene(seed, c, n, m, t);
        let r = mirrored(&o);
        let cfg = RiskConfig::default();
        let (a, b) = (collision_probability(&o.scene(), &cfg, Some(1)).unwrap(),
                      collision_probability(&r.scene(), &cfg, Some(1)).unwrap());
        for (x, y) in a.iter().zip(b.iter()) {
            prop_assert!((x - y).abs() <= P_SLACK, "{} vs {}", x, y);
        }
        let (sa, sb) = (score(&o.scene(), &cfg, Some(1)).unwrap(), score(&r.scene(), &cfg, Some(1)).unwrap());
        for (x, y) in sa.ego_risk.iter().zip(&sb.ego_risk).chain(sa.agent_risk.iter().zip(&sb.agent_risk)) {
            prop_assert!((x - y).abs() <= P_SLACK, "{} vs {}", x, y);
        }
        prop_assert_eq!(sa.validity, sb.validity);
    }

    /// Session 39: an agent heading along the line through the ego centre, farther than half its
    /// length, has a P that does not grow as it moves away (each of its three points moves away
    /// along that line).
    #[test]
    fn session_39_probability_does_not_grow_with_distance(
        ego_yaw in -3.2f64..3.2, dir in -3.2f64..3.2, length in 0.5f64..6.0, cov in cov_strategy(),
        extra in 0.0f64..8.0, step in 0.01f64..3.0, sum in any::<bool>(),
    ) {
        let cfg = RiskConfig { combine: if sum { Combine::Sum } else { Combine::Mean }, ..RiskConfig::default() };
        let near = p_on_ray(&cfg, (ego_yaw, dir, 0.5 * length + extra, cov, 1.0, length));
        let far = p_on_ray(&cfg, (ego_yaw, dir, 0.5 * length + extra + step, cov, 1.0, length));
        prop_assert!(far <= near + P_SLACK, "{} at +{} > {}", far, step, near);
    }

    /// Session 39: with every agent point inside the ego footprint, scaling the covariance up never
    /// raises P (the shrinking set (footprint - point) / sqrt(k) holds the origin and is convex).
    #[test]
    fn session_39_probability_does_not_grow_with_the_covariance(
        ego_yaw in -3.2f64..3.2, frac in 0.0f64..0.9, length in 0.2f64..3.0, cov in cov_strategy(),
        k in 1.0f64..20.0, sum in any::<bool>(),
    ) {
        // The agent heads along the ego, centred on it, shorter than it: its points at 0 and
        // +-length/2 along the ego axis lie inside the 4.5 m x 1.8 m footprint; `frac` moves it along.
        let cfg = RiskConfig { combine: if sum { Combine::Sum } else { Combine::Mean }, ..RiskConfig::default() };
        let shift = frac * (2.25 - 0.5 * length).max(0.0);
        let base = p_on_ray(&cfg, (ego_yaw, ego_yaw, shift, cov, 1.0, length));
        let wider = p_on_ray(&cfg, (ego_yaw, ego_yaw, shift, cov, k, length));
        prop_assert!(wider <= base + 1e-12, "{} with {} x the covariance > {}", wider, k, base);
    }

    /// Session 39: every harm model's harm is non-decreasing in delta-v, for every impact angle,
    /// for protected and unprotected parties and for the boundary.
    #[test]
    fn session_39_harm_is_monotone_in_delta_v(dv in 0.0f64..80.0, step in 0.0f64..20.0, angle in -3.2f64..3.2) {
        for model in HarmModel::ALL {
            let (lo, hi) = (dv, dv + step);
            prop_assert!(model.protected_harm(lo, angle) <= model.protected_harm(hi, angle), "{:?} at {}", model, angle);
            prop_assert!(model.unprotected_harm(lo) <= model.unprotected_harm(hi), "{:?}", model);
            prop_assert!(model.protected_vs_unprotected_harm(lo) <= model.protected_vs_unprotected_harm(hi), "{:?}", model);
            for h in [model.protected_harm(lo, angle), model.unprotected_harm(lo), model.protected_vs_unprotected_harm(lo)] {
                prop_assert!((0.0..=1.0).contains(&h));
            }
        }
        prop_assert!(boundary_harm(dv) <= boundary_harm(dv + step));
    }

    /// Session 39: delta-v grows with the closing speed and splits it by the mass ratio.
    #[test]
    fn session_39_delta_v_grows_with_the_closing_speed(v in 0.0f64..40.0, more in 0.0f64..20.0,
                                                       ma in 50.0f64..30000.0, mb in 50.0f64..30000.0) {
        let (a1, b1) = delta_v([v, 0.0], ma, [0.0, 0.0], mb);
        let (a2, b2) = delta_v([v + more, 0.0], ma, [0.0, 0.0], mb);
        prop_assert!(a1 <= a2 && b1 <= b2);
        prop_assert!(((a1 + b1) - v).abs() <= 1e-12 * v.max(1.0));
        prop_assert!((a1 * ma - b1 * mb).abs() <= 1e-9 * (a1 * ma).max(1.0));
    }

    /// Session 39: any thread count and any memory layout of the inputs give the same bits, for
    /// `score`, `select` and `collision_probability`.
    #[test]
    fn session_39_threads_and_strides_change_no_bit(seed in any::<u64>(), c in 1usize..40, n in 0usize..4,
                                                    m in 1usize..3, t in 1usize..10, top in any::<bool>()) {
        let o = random_scene(seed, c, n, m, t);
        let mut f = o.clone();
        f.ego = fortran(&o.ego);
        f.means = fortran(&o.means);
        f.covs = fortran(&o.covs);
        f.sizes = fortran(&o.sizes);
        f.probs = o.probs.as_ref().map(fortran);
        let cfg = RiskConfig {
            modes: if top { ModeAggregation::Top } else { ModeAggregation::Expected },
            desired_speed: Some(7.0),
            w_speed: 0.5,
            w_jerk: 0.1,
            ..RiskConfig::default()
        };
        let s1 = score(&o.scene(), &cfg, Some(1)).unwrap();
        let p1 = collision_probability(&o.scene(), &cfg, Some(1)).unwrap();
        let q1 = select(&o.scene(), &cfg, Some(1)).unwrap();
        for (scene, threads) in [(&o, 3), (&o, 8), (&f, 1), (&f, 5)] {
            prop_assert_eq!(&score(&scene.scene(), &cfg, Some(threads)).unwrap(), &s1);
            prop_assert_eq!(&collision_probability(&scene.scene(), &cfg, Some(threads)).unwrap(), &p1);
            let q = select(&scene.scene(), &cfg, Some(threads)).unwrap();
            prop_assert_eq!(&q.scored, &q1.scored);
            prop_assert_eq!(q.scores.best, s1.best);
            // NaN (not scored) compared by bits.
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&q.scores.cost), bits(&q1.scores.cost));
        }
    }
}
