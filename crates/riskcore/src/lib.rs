//! # riskcore — batched ethical-risk scoring of candidate trajectories
//!
//! Pure Rust (no Python): given C candidate ego trajectories and multi-modal, uncertain predictions of
//! N other road users (M modes, T steps), compute for every (candidate, agent, mode, step) the collision
//! probability, the harm, the risk, and per candidate the ethical costs (safety, care, responsiveness),
//! the boundary harm, the validity level and the total cost. The maths is specified in
//! `shared/spec/risk-model.md`.
//!
//! Entry points:
//! - [`score()`]: the whole pipeline, returns [`RiskScores`].
//! - [`select()`]: the best candidate (the same one [`score()`] picks) and the scores of the
//!   candidates that could have been it, without the risks of the others (what a planner's cycle needs).
//! - [`collision_probability`]: the (C, N, M, T) probabilities alone.
//! - [`bvn::bvn_rectangle`]: the bivariate-normal rectangle integral.
//! - [`harm::HarmModel`]: the injury models, selectable by name.
//!
//! Modules, one concern each: [`error`] (the error enum), [`config`] (every default), [`input`]
//! (the scene and its validation), [`agent`] (types, masses, protection), [`bvn`], [`probability`],
//! [`harm`], [`geometry`] (the only module that touches parry), [`kinematics`] (derived speeds and
//! yaws), [`fastmath`] (vectorisable exp/sin), [`isa`] (the run-time choice of AVX-512 / AVX2 / baseline), [`risk`], [`costs`], [`validity`], [`pool`] (the
//! fork-safe thread pool), [`mod@score`], [`mod@select`]. The benchmark workloads live in the dev-only crate
//! `riskcore-bench`.
//! - [`harm::coefficient_table`]: every harm coefficient as plain data (one source of truth).
#![deny(missing_docs)]

pub mod agent;
pub mod bvn;
pub mod config;
pub mod costs;
pub mod error;
pub mod fastmath;
pub mod geometry;
pub mod harm;
pub mod input;
pub mod isa;
pub mod kinematics;
pub mod pool;
pub mod probability;
pub mod risk;
pub mod score;
pub mod select;
#[cfg(test)]
mod test_support;
pub mod validity;

pub use agent::AgentType;
pub use config::{CareMode, Combine, ModeAggregation, ProbabilityMode, RiskConfig};
pub use error::RiskError;
pub use harm::HarmModel;
pub use input::{EgoParams, Scene};
pub use score::{RiskScores, collision_probability, score};
pub use select::{Selection, select};
