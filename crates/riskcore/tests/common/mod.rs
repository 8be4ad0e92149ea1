//! Small owned scenes for the integration tests.
#![allow(dead_code)]

use ndarray::{Array1, Array2, Array3, Array4, Array5};
use riskcore::{AgentType, EgoParams, Scene};

/// An owned scene whose fields the tests mutate.
#[derive(Debug, Clone, PartialEq)]
pub struct Owned {
    pub ego: Array3<f64>,
    pub ego_params: EgoParams,
    pub means: Array4<f64>,
    pub covs: Array5<f64>,
    pub sizes: Array2<f64>,
    pub types: Vec<AgentType>,
    pub yaws: Option<Array3<f64>>,
    pub speeds: Option<Array3<f64>>,
    pub probs: Option<Array2<f64>>,
    pub masses: Option<Array1<f64>>,
    pub dt: f64,
    pub boundary: Vec<Array2<f64>>,
    pub reference: Option<Array2<f64>>,
}

impl Owned {
    /// C candidates driving along +x at 10 m/s with lateral offsets 0, 0.5, ...; N agents 6 m ahead
    /// and 1.5 m to alternating sides driving at 8 m/s; M modes with small speed differences;
    /// isotropic covariances growing with t.
    pub fn simple(c: usize, t: usize, n: usize, m: usize) -> Self {
        let dt = 0.1;
        let ego = Array3::from_shape_fn((c, t, 4), |(ci, s, k)| {
            let time = dt * (s + 1) as f64;
            [10.0 * time, 0.5 * ci as f64, 0.0, 10.0][k]
        });
        let means = Array4::from_shape_fn((n, m, t, 2), |(j, mi, s, k)| {
            let time = dt * (s + 1) as f64;
            let side = if j % 2 == 0 { 1.5 } else { -1.5 };
            [6.0 + j as f64 + (8.0 + mi as f64) * time, side][k]
        });
        let covs = Array5::from_shape_fn((n, m, t, 2, 2), |(_, _, s, a, b)| {
            if a == b { 0.3 + 0.1 * s as f64 } else { 0.0 }
        });
        Owned {
            ego,
            ego_params: EgoParams::default(),
            means,
            covs,
            sizes: Array2::from_shape_fn((n, 2), |(_, k)| [4.5, 1.8][k]),
            types: vec![AgentType::Car; n],
            yaws: None,
            speeds: None,
            probs: if m > 0 {
                Some(Array2::from_elem((n, m), 1.0 / m as f64))
            } else {
                None
            },
            masses: None,
            dt,
            boundary: vec![],
            reference: None,
        }
    }

    pub fn scene(&self) -> Scene<'_> {
        Scene {
            ego_states: self.ego.view(),
            ego: self.ego_params,
            agent_means: self.means.view(),
            agent_covs: self.covs.view(),
            agent_sizes: self.sizes.view(),
            agent_types: self.types.clone(),
            agent_yaws: self.yaws.as_ref().map(|a| a.view()),
            agent_speeds: self.speeds.as_ref().map(|a| a.view()),
            mode_probs: self.probs.as_ref().map(|a| a.view()),
            agent_masses: self.masses.as_ref().map(|a| a.view()),
            dt: self.dt,
            road_boundary: self.boundary.iter().map(|b| b.view()).collect(),
            reference_path: self.reference.as_ref().map(|a| a.view()),
        }
    }
}
