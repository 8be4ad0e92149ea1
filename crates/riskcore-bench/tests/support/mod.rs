//! Scenes and comparisons shared by the integration tests of the branch and bound and of `select`.
#![allow(dead_code)]

use crate::common::Owned;
use ndarray::{Array2, Array3, Array4, Array5};
use riskcore::{AgentType, RiskScores};

pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

pub fn assert_bit_identical(a: &RiskScores, b: &RiskScores, what: &str) {
    let pairs: [(&str, &Vec<f64>, &Vec<f64>); 10] = [
        ("cost", &a.cost, &b.cost),
        ("risk_loss", &a.risk_loss, &b.risk_loss),
        ("safety", &a.safety, &b.safety),
        ("care", &a.care, &b.care),
        ("responsiveness", &a.responsiveness, &b.responsiveness),
        ("boundary_harm", &a.boundary_harm, &b.boundary_harm),
        ("ego_risk", &a.ego_risk, &b.ego_risk),
        ("agent_risk", &a.agent_risk, &b.agent_risk),
        ("max_prob", &a.max_prob, &b.max_prob),
        ("max_harm", &a.max_harm, &b.max_harm),
    ];
    for (name, x, y) in pairs {
        assert_eq!(bits(x), bits(y), "{what}: {name}");
    }
    assert_eq!(a.max_risk_step, b.max_risk_step, "{what}: max_risk_step");
    assert_eq!(a.validity, b.validity, "{what}: validity");
    assert_eq!(a.boundary_step, b.boundary_step, "{what}: boundary_step");
    assert_eq!(a.best, b.best, "{what}: best");
}

/// A random scene: C candidates near N agents, M modes, T steps, correlated covariances, random
/// sizes, yaws, speeds, types and mode probabilities (some zero).
pub fn random_scene(seed: u64, c: usize, n: usize, m: usize, t: usize) -> Owned {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut o = Owned::simple(c, t, n, m);
    let ego_v: Vec<f64> = (0..c).map(|_| 20.0 * next()).collect();
    let ego_y: Vec<f64> = (0..c).map(|_| 6.0 * next() - 3.0).collect();
    let ego_yaw: Vec<f64> = (0..c).map(|_| 0.6 * next() - 0.3).collect();
    o.ego = Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
        let time = o.dt * (s + 1) as f64;
        let (sn, cs) = ego_yaw[ci].sin_cos();
        let d = ego_v[ci] * time;
        [d * cs, ego_y[ci] + d * sn, ego_yaw[ci], ego_v[ci]][k]
    });
    let start: Vec<[f64; 2]> = (0..n * m)
        .map(|_| [30.0 * next() - 5.0, 10.0 * next() - 5.0])
        .collect();
    let vel: Vec<[f64; 2]> = (0..n * m)
        .map(|_| [24.0 * next() - 12.0, 8.0 * next() - 4.0])
        .collect();
    o.means = Array4::from_shape_fn((n, m, t, 2), |(j, mi, s, k)| {
        let time = o.dt * (s + 1) as f64;
        start[j * m + mi][k] + vel[j * m + mi][k] * time
    });
    let covp: Vec<[f64; 3]> = (0..n * m * t)
        .map(|_| {
            let a = 0.01 + 2.0 * next();
            let b = 0.01 + 2.0 * next();
            let r = 1.98 * next() - 0.99;
            [a, r * (a * b).sqrt(), b]
        })
        .collect();
    o.covs = Array5::from_shape_fn((n, m, t, 2, 2), |(j, mi, s, a, b)| {
        let v = covp[(j * m + mi) * t + s];
        match (a, b) {
            (0, 0) => v[0],
            (1, 1) => v[2],
            _ => v[1],
        }
    });
    o.sizes = Array2::from_shape_fn((n, 2), |(_, k)| [3.0 + 2.0 * next(), 1.5 + 0.5 * next()][k]);
    o.types = (0..n)
        .map(|_| match (next() * 4.0) as u32 {
            0 => AgentType::Pedestrian,
            1 => AgentType::Truck,
            _ => AgentType::Car,
        })
        .collect();
    let yaws: Vec<f64> = (0..n * m).map(|_| 6.4 * next() - 3.2).collect();
    o.yaws = Some(Array3::from_shape_fn((n, m, t), |(j, mi, _)| {
        yaws[j * m + mi]
    }));
    o.speeds = Some(Array3::from_shape_fn((n, m, t), |(j, mi, _)| {
        let v = vel[j * m + mi];
        v[0].hypot(v[1])
    }));
    let mut probs =
        Array2::from_shape_fn((n, m), |_| if next() < 0.2 { 0.0 } else { next() + 0.01 });
    for mut row in probs.rows_mut() {
        let s: f64 = row.sum();
        if s == 0.0 {
            row.fill(1.0 / m as f64);
        } else {
            row.mapv_inplace(|v| v / s);
        }
    }
    o.probs = Some(probs);
    o
}
