//! The inputs of one scoring call (spec section 1) and their validation (spec section 8).
//!
//! Arrays are `ndarray` views with any strides, so the binding hands NumPy memory over without a copy.

use ndarray::{ArrayView1, ArrayView2, ArrayView3, ArrayView4, ArrayView5};

use crate::agent::AgentType;

/// The ego vehicle's own parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoParams {
    /// Length in metres (> 0).
    pub length: f64,
    /// Width in metres (> 0).
    pub width: f64,
    /// The ego's road-user type (default car).
    pub agent_type: AgentType,
    /// Mass override in kg; `None` uses the type rule.
    pub mass: Option<f64>,
}

impl Default for EgoParams {
    fn default() -> Self {
        EgoParams { length: 4.5, width: 1.8, agent_type: AgentType::Car, mass: None }
    }
}

/// One scoring call's scene. Shapes are checked by [`Scene::validate`].
#[derive(Debug, Clone)]
pub struct Scene<'a> {
    /// (C, T, 4): x, y, yaw, speed; or (C, T, 3): x, y, yaw with speed derived from positions and `dt`.
    pub ego_states: ArrayView3<'a, f64>,
    /// The ego's size, type and mass.
    pub ego: EgoParams,
    /// (N, M, T, 2) predicted agent centres, world frame.
    pub agent_means: ArrayView4<'a, f64>,
    /// (N, M, T, 2, 2) position covariances (symmetric PSD; exactly zero is replaced by the fallback).
    pub agent_covs: ArrayView5<'a, f64>,
    /// (N, 2) agent length and width (> 0).
    pub agent_sizes: ArrayView2<'a, f64>,
    /// (N,) agent types.
    pub agent_types: Vec<AgentType>,
    /// (N, M, T) agent yaw; derived from the means when `None`.
    pub agent_yaws: Option<ArrayView3<'a, f64>>,
    /// (N, M, T) agent speed; derived from the means when `None`.
    pub agent_speeds: Option<ArrayView3<'a, f64>>,
    /// (N, M) mode probabilities, rows summing to 1 (1e-6); uniform when `None`.
    pub mode_probs: Option<ArrayView2<'a, f64>>,
    /// (N,) mass overrides in kg; the type rule when `None`.
    pub agent_masses: Option<ArrayView1<'a, f64>>,
    /// Step length in seconds (> 0).
    pub dt: f64,
    /// Road-boundary polylines, each (K_i, 2) with K_i >= 2; may be empty.
    pub road_boundary: Vec<ArrayView2<'a, f64>>,
    /// Optional (K, 2) reference path for the lateral-offset planner term.
    pub reference_path: Option<ArrayView2<'a, f64>>,
}
