//! The scoring entry points: [`score`] (everything) and [`collision_probability`] (P alone).

use ndarray::Array4;

use crate::config::RiskConfig;
use crate::error::RiskError;
use crate::input::Scene;

/// The result of [`score`]. Per-candidate vectors have length C; per-(candidate, agent) vectors are
/// row-major (C, N): element `c * n_agents + j`.
#[derive(Debug, Clone, PartialEq)]
pub struct RiskScores {
    /// C.
    pub n_candidates: usize,
    /// N.
    pub n_agents: usize,
    /// Total cost J = w_risk L_risk + planner terms.
    pub cost: Vec<f64>,
    /// L_risk = w_s c_s + w_c c_c + w_r c_r.
    pub risk_loss: Vec<f64>,
    /// Safety (Bayes) cost c_s.
    pub safety: Vec<f64>,
    /// Care (equality) cost c_c.
    pub care: Vec<f64>,
    /// Responsiveness (maximin) cost c_r.
    pub responsiveness: Vec<f64>,
    /// Boundary harm R_b (0 when the candidate never touches the road boundary).
    pub boundary_harm: Vec<f64>,
    /// First step at which the ego box hits the road boundary, -1 when never.
    pub boundary_step: Vec<i64>,
    /// Validity level: 0 kinematically invalid, 1 overlaps a mean agent box, 2 hits the boundary,
    /// 3 risk above `max_acceptable_risk`, 10 valid.
    pub validity: Vec<i32>,
    /// (C, N) R_ego,j (mode expectation or top mode).
    pub ego_risk: Vec<f64>,
    /// (C, N) R_obs,j.
    pub agent_risk: Vec<f64>,
    /// (C, N) step index t (0-based) of the maximum risk H*P (of the most probable mode), -1 when P is 0 throughout.
    pub max_risk_step: Vec<i64>,
    /// (C, N) max over modes and steps of P.
    pub max_prob: Vec<f64>,
    /// (C, N) max over modes and steps of the agent's harm H_obs.
    pub max_harm: Vec<f64>,
    /// Index of the best candidate: minimum J among the highest validity level present.
    pub best: usize,
}
