//! Deterministic benchmark workloads (not part of the API; used by the criterion benches and tests).
//!
//! Entry points: [`intersection`], [`multi_modal`], [`dense`]; each returns an owned [`Workload`] whose
//! [`Workload::scene`] borrows it as a [`Scene`]. `benches/workloads.py` builds scenes of the same
//! names, but only **dense** is one definition on both sides (pinned by
//! `benches/fixtures/dense_quick.npz`, `tests/workloads.rs` and `tests/test_dense_workload.py`).
//! The Rust **intersection** and **multi_modal** below are scenes of their own (session 38's review;
//! kept as they are because the Rust timings of the README were measured on them), so their timings
//! are not comparable with `bench_scoring.py`'s `stress` and `multimodal` rows:
//! - intersection: a road boundary (Python's `stress` has none); candidate yaw and speed without
//!   the path's curvature correction (Python: along = s' (1 - kappa d)); the crossing agents placed
//!   with the path's point and normal at the junction plus their along-path offset (Python: the
//!   junction's point plus the offset along its tangent);
//! - multi_modal: other modes (speed factors and one lane change below; Python: accelerations and
//!   drifts) and other probabilities.
//!
//! **intersection** (after `shared/reference/frenetix-anchor`, workload (b)): a reference path along
//! +x that is straight and bends gently left (curvature (1/300) (1 + tanh((s - 90)/20)) / 2, heading
//! and position integrated with the trapezoidal rule on a 0.5 m grid, linear interpolation in s).
//! The ego starts at s = 30 m, d = 0, 10 m/s, length 4.5, width 1.8, dt = 0.1, T = 50 steps at
//! t = 0.1 .. 5.0 s. Candidates: t1 in linspace(1.5, 5, 8) x v1 in linspace(0, 22, 32) x d1 in
//! linspace(-5, 5, 16) (C = 4096, that order, row-major); s(t) is the quartic from (s0, 10, 0) to
//! (v1, 0) at t1, d(t) the quintic from (0, 0, 0) to (d1, 0, 0) at t1, both held (constant speed v1,
//! constant d1) after t1; x, y = p(s) + d n(s); yaw = path heading(s) + atan2(d', s'); speed =
//! hypot(s', d'). Agents: the 16 cars (4.5 x 1.8) of the Frenetix junction 22 m ahead (lead, alongside,
//! behind, follower, three oncoming, crossing and waiting cars, parked, passed, far ahead, slow in the
//! right lane; [`JUNCTION_AGENTS`]) with constant-velocity means at t = (k+1) dt, yaw given, speed given,
//! covariance R diag(0.5 + 0.5 t, 0.5 + 0.1 t) Rᵀ along the agent heading. Road boundary: two polylines
//! (1 m spacing, s in [0, 200]) at d = +5.5 and d = -7.5.
//!
//! **multi_modal**: intersection with M = 6 modes per agent: speed factors [1.0, 0.7, 0.4, 1.2, 0.0,
//! 0.85] and lateral drifts [0, 0, 0, 0, 0, +1.5 m reached linearly over the horizon (lane change to
//! the agent's left)], probabilities [0.4, 0.2, 0.15, 0.1, 0.1, 0.05].
//!
//! **dense** (the same scene as `benches/workloads.py::dense`): every agent within 3 m of every
//! candidate at every step. Candidates: the Frenet grid of [`frenet_grid_candidates`] along the
//! intersection's path from s = 30 m at 10 m/s, t1 in {2, 3, 4, 5} x v1 in linspace(9.8, 10.2, 16) x
//! d1 in linspace(-0.5, 0.5, 16) (C = 1024; [`dense_with`]`(true)`: t1 in {2, 5} x 4 x 4 = 32), T = 50.
//! Agents: j = 0..16 of the eight road-user types twice ([`AgentType`] order car, van, truck, bus,
//! motorcycle, cyclist, pedestrian, unknown), each at the nominal ego point p(30 + 10 t) plus
//! 0.5 + (j mod 4) / 3 m at the angle 2π j / 16 in the path's frame, 10 m/s, yaw the path heading
//! plus j π / 8 (so the covariance correlation in the ego frame varies), covariance
//! R(yaw) diag(0.5 + 0.5 t, 0.5 + 0.1 t) R(yaw)ᵀ; no road boundary.

use std::f64::consts::PI;

use ndarray::{Array2, Array3, Array4, Array5};

use riskcore::AgentType;
use riskcore::{EgoParams, Scene};

/// Step length (s).
pub const DT: f64 = 0.1;
/// Steps of the intersection workloads (5 s).
pub const N_STEPS: usize = 50;
/// Ego start arc length (m) and speed (m/s).
pub const EGO_S: f64 = 30.0;
/// Ego start speed.
pub const EGO_V: f64 = 10.0;
/// Junction distance ahead of the ego (m).
pub const S_JUNCTION: f64 = 22.0;

/// An owned scene.
#[derive(Debug, Clone)]
pub struct Workload {
    /// (C, T, 4).
    pub ego_states: Array3<f64>,
    /// (N, M, T, 2).
    pub agent_means: Array4<f64>,
    /// (N, M, T, 2, 2).
    pub agent_covs: Array5<f64>,
    /// (N, 2).
    pub agent_sizes: Array2<f64>,
    /// (N,).
    pub agent_types: Vec<AgentType>,
    /// (N, M, T).
    pub agent_yaws: Array3<f64>,
    /// (N, M, T).
    pub agent_speeds: Array3<f64>,
    /// (N, M).
    pub mode_probs: Array2<f64>,
    /// Road-boundary polylines.
    pub road_boundary: Vec<Array2<f64>>,
}

impl Workload {
    /// Borrow as a scene.
    pub fn scene(&self) -> Scene<'_> {
        Scene {
            ego_states: self.ego_states.view(),
            ego: EgoParams::default(),
            agent_means: self.agent_means.view(),
            agent_covs: self.agent_covs.view(),
            agent_sizes: self.agent_sizes.view(),
            agent_types: self.agent_types.clone(),
            agent_yaws: Some(self.agent_yaws.view()),
            agent_speeds: Some(self.agent_speeds.view()),
            mode_probs: Some(self.mode_probs.view()),
            agent_masses: None,
            dt: DT,
            road_boundary: self.road_boundary.iter().map(|b| b.view()).collect(),
            reference_path: None,
        }
    }

    /// C N M T.
    pub fn evaluations(&self) -> usize {
        let s = self.agent_means.shape();
        self.ego_states.shape()[0] * s[0] * s[1] * s[2]
    }
}

/// The gently bending reference path (see the module docs).
#[derive(Debug, Clone)]
pub struct RefPath {
    s: Vec<f64>,
    kappa: Vec<f64>,
    theta: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
}

impl RefPath {
    /// 320 m at 0.5 m spacing.
    pub fn new() -> Self {
        let n = 641;
        let s: Vec<f64> = (0..n).map(|i| 0.5 * i as f64).collect();
        let kappa: Vec<f64> = s
            .iter()
            .map(|&si| (1.0 / 300.0) * 0.5 * (1.0 + ((si - 90.0) / 20.0).tanh()))
            .collect();
        let (mut theta, mut x, mut y) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        for i in 1..n {
            theta[i] = theta[i - 1] + 0.5 * (kappa[i] + kappa[i - 1]) * 0.5;
            x[i] = x[i - 1] + 0.5 * (theta[i].cos() + theta[i - 1].cos()) * 0.5;
            y[i] = y[i - 1] + 0.5 * (theta[i].sin() + theta[i - 1].sin()) * 0.5;
        }
        RefPath {
            s,
            kappa,
            theta,
            x,
            y,
        }
    }

    fn interp(&self, v: &[f64], s: f64) -> f64 {
        let last = self.s.len() - 1;
        let f = (s / 0.5).clamp(0.0, last as f64);
        let i = (f.floor() as usize).min(last - 1);
        let w = f - i as f64;
        v[i] * (1.0 - w) + v[i + 1] * w
    }

    /// Curvature at arc length s (linear interpolation, as `benches/workloads.py`).
    pub fn curvature(&self, s: f64) -> f64 {
        self.interp(&self.kappa, s)
    }

    /// Position and heading at arc length s, lateral offset d.
    pub fn to_xy(&self, s: f64, d: f64) -> ([f64; 2], f64) {
        let th = self.interp(&self.theta, s);
        let (x, y) = (self.interp(&self.x, s), self.interp(&self.y, s));
        ([x - d * th.sin(), y + d * th.cos()], th)
    }
}

impl Default for RefPath {
    fn default() -> Self {
        Self::new()
    }
}

/// One junction agent: kind `Lane { s, d, dir }` moves along the path at offset d, `Cross { off, d }`
/// moves across it at the junction (along the normal), both at speed v.
#[derive(Debug, Clone, Copy)]
pub enum JunctionAgent {
    /// Along the path: start arc length relative to the ego, offset, speed, direction (+1/-1).
    Lane(f64, f64, f64, f64),
    /// Across the path at the junction: along-path offset, start normal offset, speed, direction.
    Cross(f64, f64, f64, f64),
}

/// The 16 agents of the Frenetix junction.
pub const JUNCTION_AGENTS: [JunctionAgent; 16] = [
    JunctionAgent::Lane(15.0, 0.0, 8.0, 1.0),
    JunctionAgent::Lane(5.0, -3.5, 10.0, 1.0),
    JunctionAgent::Lane(-8.0, -3.5, 12.0, 1.0),
    JunctionAgent::Lane(-12.0, 0.0, 10.0, 1.0),
    JunctionAgent::Lane(35.0, 3.5, 10.0, -1.0),
    JunctionAgent::Lane(60.0, 3.5, 10.0, -1.0),
    JunctionAgent::Lane(28.0, 3.5, 0.0, -1.0),
    JunctionAgent::Cross(-1.75, -12.0, 6.0, 1.0),
    JunctionAgent::Cross(1.75, 15.0, 7.0, -1.0),
    JunctionAgent::Cross(-1.75, -9.0, 0.0, 1.0),
    JunctionAgent::Cross(1.75, 9.0, 0.0, -1.0),
    JunctionAgent::Cross(-1.75, -25.0, 8.0, 1.0),
    JunctionAgent::Lane(22.0, -6.0, 0.0, 1.0),
    JunctionAgent::Lane(-15.0, 3.5, 10.0, -1.0),
    JunctionAgent::Lane(45.0, 0.0, 10.0, 1.0),
    JunctionAgent::Lane(28.0, -3.5, 6.0, 1.0),
];

fn cov_along(yaw: f64, t: f64) -> [[f64; 2]; 2] {
    let (lon, lat) = (0.5 + 0.5 * t, 0.5 + 0.1 * t);
    let (s, c) = yaw.sin_cos();
    let xy = c * s * (lon - lat);
    [
        [c * c * lon + s * s * lat, xy],
        [xy, s * s * lon + c * c * lat],
    ]
}

/// The Frenet candidate grid of the intersection workload (C = 4096, T = 50).
pub fn frenet_candidates(path: &RefPath) -> Array3<f64> {
    let lin =
        |a: f64, b: f64, n: usize| (0..n).map(move |i| a + (b - a) * i as f64 / (n - 1) as f64);
    let mut rows = Vec::with_capacity(4096 * N_STEPS * 4);
    for t1 in lin(1.5, 5.0, 8) {
        for v1 in lin(0.0, 22.0, 32) {
            for d1 in lin(-5.0, 5.0, 16) {
                let (v0, a0) = (EGO_V, 0.0);
                let a_ = v1 - v0 - a0 * t1;
                let b_ = -a0;
                let a4 = (b_ - 2.0 * a_ / t1) / (4.0 * t1 * t1);
                let a3 = (a_ - 4.0 * a4 * t1 * t1 * t1) / (3.0 * t1 * t1);
                let s_at =
                    |t: f64| EGO_S + v0 * t + 0.5 * a0 * t * t + a3 * t.powi(3) + a4 * t.powi(4);
                let ds_at = |t: f64| v0 + a0 * t + 3.0 * a3 * t * t + 4.0 * a4 * t.powi(3);
                for k in 0..N_STEPS {
                    let t = DT * (k + 1) as f64;
                    let (s, ds) = if t <= t1 {
                        (s_at(t), ds_at(t))
                    } else {
                        (s_at(t1) + v1 * (t - t1), v1)
                    };
                    let tau = (t / t1).min(1.0);
                    let d = d1 * (10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5));
                    let dd = if t <= t1 {
                        d1 * (30.0 * tau.powi(2) - 60.0 * tau.powi(3) + 30.0 * tau.powi(4)) / t1
                    } else {
                        0.0
                    };
                    let (p, th) = path.to_xy(s, d);
                    rows.extend([p[0], p[1], th + dd.atan2(ds.max(1e-9)), ds.hypot(dd)]);
                }
            }
        }
    }
    Array3::from_shape_vec((4096, N_STEPS, 4), rows)
        .unwrap_or_else(|_| Array3::zeros((4096, N_STEPS, 4)))
}

fn junction(modes: &[(f64, f64, f64)]) -> Workload {
    let path = RefPath::new();
    let ego_states = frenet_candidates(&path);
    let (n, m, t) = (JUNCTION_AGENTS.len(), modes.len(), N_STEPS);
    let mut means = Array4::zeros((n, m, t, 2));
    let mut covs = Array5::zeros((n, m, t, 2, 2));
    let mut yaws = Array3::zeros((n, m, t));
    let mut speeds = Array3::zeros((n, m, t));
    let mut probs = Array2::zeros((n, m));
    for (j, ag) in JUNCTION_AGENTS.iter().enumerate() {
        for (k, &(factor, drift, p)) in modes.iter().enumerate() {
            probs[[j, k]] = p;
            for s in 0..t {
                let time = DT * (s + 1) as f64;
                let lateral = drift * time / (DT * t as f64);
                let (pos, yaw, v) = match *ag {
                    JunctionAgent::Lane(s0, d, v, dir) => {
                        let v = v * factor;
                        let (pos, th) = path.to_xy(EGO_S + s0 + dir * v * time, d + dir * lateral);
                        (pos, th + if dir > 0.0 { 0.0 } else { PI }, v)
                    }
                    JunctionAgent::Cross(off, d0, v, dir) => {
                        let v = v * factor;
                        let (p0, th) = path.to_xy(
                            EGO_S + S_JUNCTION + off - dir * lateral,
                            d0 + dir * v * time,
                        );
                        (p0, th + dir * PI / 2.0, v)
                    }
                };
                means[[j, k, s, 0]] = pos[0];
                means[[j, k, s, 1]] = pos[1];
                yaws[[j, k, s]] = yaw;
                speeds[[j, k, s]] = v;
                let c = cov_along(yaw, time);
                for a in 0..2 {
                    for b in 0..2 {
                        covs[[j, k, s, a, b]] = c[a][b];
                    }
                }
            }
        }
    }
    let boundary = |d: f64| {
        let pts: Vec<f64> = (0..=200).flat_map(|i| path.to_xy(i as f64, d).0).collect();
        Array2::from_shape_vec((201, 2), pts).unwrap_or_else(|_| Array2::zeros((201, 2)))
    };
    Workload {
        ego_states,
        agent_means: means,
        agent_covs: covs,
        agent_sizes: Array2::from_shape_fn((n, 2), |(_, k)| [4.5, 1.8][k]),
        agent_types: vec![AgentType::Car; n],
        agent_yaws: yaws,
        agent_speeds: speeds,
        mode_probs: probs,
        road_boundary: vec![boundary(5.5), boundary(-7.5)],
    }
}

/// The intersection workload: 4096 candidates x 16 agents x 1 mode x 50 steps.
pub fn intersection() -> Workload {
    junction(&[(1.0, 0.0, 1.0)])
}

/// The intersection workload with 6 modes per agent.
pub fn multi_modal() -> Workload {
    junction(&[
        (1.0, 0.0, 0.4),
        (0.7, 0.0, 0.2),
        (0.4, 0.0, 0.15),
        (1.2, 0.0, 0.1),
        (0.0, 0.0, 0.1),
        (0.85, 1.5, 0.05),
    ])
}

/// The dense workload's road-user types (all of them, twice) and their sizes.
const DENSE_TYPES: [(AgentType, [f64; 2]); 8] = [
    (AgentType::Car, [4.5, 1.8]),
    (AgentType::Van, [5.2, 2.0]),
    (AgentType::Truck, [9.0, 2.5]),
    (AgentType::Bus, [12.0, 2.55]),
    (AgentType::Motorcycle, [2.2, 0.8]),
    (AgentType::Cyclist, [1.8, 0.6]),
    (AgentType::Pedestrian, [0.5, 0.5]),
    (AgentType::Unknown, [4.0, 1.8]),
];

/// The candidates of a Frenet grid (t1, v1, d1 in that nesting order) along `path`, exactly as
/// `benches/workloads.py::frenet_candidates` (curvature-corrected yaw and speed).
pub fn frenet_grid_candidates(
    path: &RefPath,
    t1s: &[f64],
    v1s: &[f64],
    d1s: &[f64],
) -> Array3<f64> {
    let c = t1s.len() * v1s.len() * d1s.len();
    let mut rows = Vec::with_capacity(c * N_STEPS * 4);
    for &t1 in t1s {
        for &v1 in v1s {
            for &d1 in d1s {
                let dv = v1 - EGO_V;
                for k in 0..N_STEPS {
                    let t = DT * (k + 1) as f64;
                    let tau = (t / t1).min(1.0);
                    let s_ramp =
                        EGO_S + EGO_V * t1 * tau + dv * t1 * (tau.powi(3) - 0.5 * tau.powi(4));
                    let s = s_ramp + v1 * (t - t1).max(0.0);
                    let ds = EGO_V + dv * (3.0 * tau * tau - 2.0 * tau.powi(3));
                    let d = d1 * (10.0 * tau.powi(3) - 15.0 * tau.powi(4) + 6.0 * tau.powi(5));
                    let dd = d1 * (30.0 * tau * tau - 60.0 * tau.powi(3) + 30.0 * tau.powi(4)) / t1;
                    let (p, th) = path.to_xy(s, d);
                    let along = ds * (1.0 - path.curvature(s) * d);
                    rows.extend([p[0], p[1], th + dd.atan2(along), along.hypot(dd)]);
                }
            }
        }
    }
    Array3::from_shape_vec((c, N_STEPS, 4), rows).unwrap_or_else(|_| Array3::zeros((c, N_STEPS, 4)))
}

/// `n` values from a to b inclusive (NumPy's linspace).
fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| a + (b - a) * i as f64 / (n - 1) as f64)
        .collect()
}

/// The dense workload: 1024 candidates x 16 agents x 1 mode x 50 steps, every agent within 3 m of
/// every candidate at every step (see the module docs).
pub fn dense() -> Workload {
    dense_with(false)
}

/// [`dense`], or its quick variant (32 candidates) that `benches/fixtures/dense_quick.npz` pins.
pub fn dense_with(quick: bool) -> Workload {
    let path = RefPath::new();
    let ego_states = if quick {
        frenet_grid_candidates(
            &path,
            &[2.0, 5.0],
            &linspace(9.8, 10.2, 4),
            &linspace(-0.5, 0.5, 4),
        )
    } else {
        frenet_grid_candidates(
            &path,
            &[2.0, 3.0, 4.0, 5.0],
            &linspace(9.8, 10.2, 16),
            &linspace(-0.5, 0.5, 16),
        )
    };
    let (n, t) = (2 * DENSE_TYPES.len(), N_STEPS);
    let mut means = Array4::zeros((n, 1, t, 2));
    let mut covs = Array5::zeros((n, 1, t, 2, 2));
    let mut yaws = Array3::zeros((n, 1, t));
    for j in 0..n {
        let angle = 2.0 * PI * j as f64 / n as f64;
        let radius = 0.5 + 1.0 * (j % 4) as f64 / 3.0;
        let (off_lon, off_lat) = (radius * angle.cos(), radius * angle.sin());
        for s in 0..t {
            let time = DT * (s + 1) as f64;
            let (p, th) = path.to_xy(EGO_S + EGO_V * time, 0.0);
            let (tan, nor) = ([th.cos(), th.sin()], [-th.sin(), th.cos()]);
            means[[j, 0, s, 0]] = p[0] + off_lon * tan[0] + off_lat * nor[0];
            means[[j, 0, s, 1]] = p[1] + off_lon * tan[1] + off_lat * nor[1];
            let yaw = th + (PI / 8.0) * j as f64;
            yaws[[j, 0, s]] = yaw;
            let cv = cov_along(yaw, time);
            for a in 0..2 {
                for b in 0..2 {
                    covs[[j, 0, s, a, b]] = cv[a][b];
                }
            }
        }
    }
    Workload {
        ego_states,
        agent_means: means,
        agent_covs: covs,
        agent_sizes: Array2::from_shape_fn((n, 2), |(j, k)| DENSE_TYPES[j % 8].1[k]),
        agent_types: (0..n).map(|j| DENSE_TYPES[j % 8].0).collect(),
        agent_yaws: yaws,
        agent_speeds: Array3::from_elem((n, 1, t), EGO_V),
        mode_probs: Array2::ones((n, 1)),
        road_boundary: vec![],
    }
}
