//! Validity levels and the selection of the best candidate (spec section 6).
//!
//! Entry points: [`kinematic_valid`] (level 0), [`overlaps_mean_agent`] (level 1), [`validity_level`]
//! (all levels; [`risk_free_level`] and [`risk_level`] its two halves), [`best_candidate`].
//!
//! Levels, the first failing check wins: 0 kinematically invalid (speed < 0 or > `max_speed`, the
//! speed the positions imply |p_{t+1} - p_t| / dt > `max_speed` (the speed column alone cannot vouch
//! for positions that jump), |acceleration| = |v_{t+1} - v_t| / dt > `max_acceleration`, or |curvature| =
//! |wrap(yaw_{t+1} - yaw_t)| / |p_{t+1} - p_t| > `max_curvature`, curvature skipped where the ego moves
//! less than 1e-9 m); 1 the ego box overlaps the box of an agent's most probable mode (mean position,
//! yaw; true size, margin-inflated in `etp` mode) at the same step; 2 the ego box hits the road
//! boundary; 3 Σ_j R_ego,j or max_j R_obs,j above `max_acceptable_risk`; 10 valid.

use crate::config::RiskConfig;
use crate::geometry::{Obb, obb_overlap};
use crate::harm::wrap_angle;
use crate::probability::EgoStep;
use crate::risk::{AgentRisk, AgentTable};

/// Level 0: kinematically invalid.
pub const LEVEL_KINEMATICS: i32 = 0;
/// Level 1: overlaps a mean agent box.
pub const LEVEL_COLLISION: i32 = 1;
/// Level 2: hits the road boundary.
pub const LEVEL_BOUNDARY: i32 = 2;
/// Level 3: risk above the acceptable maximum.
pub const LEVEL_RISK: i32 = 3;
/// Valid.
pub const LEVEL_VALID: i32 = 10;
/// Not scored: [`crate::select::select`] proved, without computing its risks, that the candidate
/// cannot be the best (below every other level, so never chosen).
pub const LEVEL_NOT_SCORED: i32 = -1;

/// Relative slack of the speed the positions imply against `max_speed`: float rounding only, so a
/// candidate driven at exactly `max_speed` stays valid.
const POSITION_SPEED_ROUNDING: f64 = 1e-9;

/// Below this step length (m) the curvature is not evaluated (a standing ego has no curvature).
const MIN_STEP_FOR_CURVATURE_M: f64 = 1e-9;

/// Whether the candidate respects the speed, acceleration and curvature limits, checked on both the
/// speed column and the positions.
pub fn kinematic_valid(ego: &[EgoStep], dt: f64, config: &RiskConfig) -> bool {
    // The ego is never modelled reversing: a negative speed is a broken candidate, not a slow one.
    if ego
        .iter()
        .any(|e| !(0.0..=config.max_speed).contains(&e.speed))
    {
        return false;
    }
    for w in ego.windows(2) {
        if ((w[1].speed - w[0].speed) / dt).abs() > config.max_acceleration {
            return false;
        }
        let ds = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        if ds > config.max_speed * dt * (1.0 + POSITION_SPEED_ROUNDING) {
            return false;
        }
        if ds > MIN_STEP_FOR_CURVATURE_M
            && wrap_angle(w[1].yaw - w[0].yaw).abs() / ds > config.max_curvature
        {
            return false;
        }
    }
    true
}

/// Whether the ego box overlaps the most probable mode's mean box of any agent at the same step.
pub fn overlaps_mean_agent(ego: &[EgoStep], length: f64, width: f64, table: &AgentTable) -> bool {
    let ego_radius = 0.5 * length.hypot(width);
    (0..table.n_agents).any(|j| {
        let info = &table.agents[j];
        let agent_radius = 0.5 * info.box_size[0].hypot(info.box_size[1]);
        let reach = ego_radius + agent_radius;
        table.track(j, info.top_mode).iter().zip(ego).any(|(a, e)| {
            let (dx, dy) = (a.mean[0] - e.x, a.mean[1] - e.y);
            if dx * dx + dy * dy > reach * reach {
                return false;
            }
            let ego_box = Obb {
                centre: [e.x, e.y],
                cos: e.cos,
                sin: e.sin,
                half_extents: [0.5 * length, 0.5 * width],
            };
            let agent_box = Obb::new(a.mean, a.yaw, info.box_size[0], info.box_size[1]);
            obb_overlap(&ego_box, &agent_box)
        })
    })
}

/// The validity level of one candidate given its checks.
pub fn validity_level(
    kinematic_ok: bool,
    overlaps: bool,
    boundary_hit: bool,
    risks: &[AgentRisk],
    config: &RiskConfig,
) -> i32 {
    risk_free_level(kinematic_ok, overlaps, boundary_hit)
        .unwrap_or_else(|| risk_level(risks, config))
}

/// The level the checks that need no risk decide (0, 1 or 2), `None` when the candidate passes them
/// and its level ([`LEVEL_RISK`] or [`LEVEL_VALID`]) depends on its risks ([`risk_level`]).
pub fn risk_free_level(kinematic_ok: bool, overlaps: bool, boundary_hit: bool) -> Option<i32> {
    if !kinematic_ok {
        Some(LEVEL_KINEMATICS)
    } else if overlaps {
        Some(LEVEL_COLLISION)
    } else if boundary_hit {
        Some(LEVEL_BOUNDARY)
    } else {
        None
    }
}

/// The level of a candidate that passed the risk-free checks: [`LEVEL_RISK`] when Σ_j R_ego,j or
/// max_j R_obs,j exceeds `max_acceptable_risk`, else [`LEVEL_VALID`].
pub fn risk_level(risks: &[AgentRisk], config: &RiskConfig) -> i32 {
    let sum_ego: f64 = risks.iter().map(|r| r.ego_risk).sum();
    let max_obs = risks.iter().map(|r| r.agent_risk).fold(0.0, f64::max);
    if sum_ego > config.max_acceptable_risk || max_obs > config.max_acceptable_risk {
        LEVEL_RISK
    } else {
        LEVEL_VALID
    }
}

/// The minimum cost among the candidates of the highest level present (lowest index on ties).
/// `None` for empty input and for slices of different lengths (regression, session 39: a level
/// past the end of `cost` could set the highest level, so `best_candidate(&[3, 10], &[1.0])` was
/// `None` with candidate 0 there, and a cost past the end of `validity` was ignored).
///
/// # Example
/// ```
/// use riskcore::validity::best_candidate;
/// assert_eq!(best_candidate(&[10, 3, 10], &[5.0, 0.0, 1.0]), Some(2));
/// assert_eq!(best_candidate(&[10, 3], &[5.0]), None);
/// ```
pub fn best_candidate(validity: &[i32], cost: &[f64]) -> Option<usize> {
    if validity.len() != cost.len() {
        return None;
    }
    let top = *validity.iter().max()?;
    let mut best: Option<usize> = None;
    for (i, (&v, &c)) in validity.iter().zip(cost).enumerate() {
        if v == top && best.is_none_or(|b| c.total_cmp(&cost[b]).is_lt()) {
            best = Some(i);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_acceleration_and_curvature_limits() {
        let cfg = RiskConfig::default();
        let straight: Vec<EgoStep> = (0..5)
            .map(|k| EgoStep::new(k as f64, 0.0, 0.0, 10.0))
            .collect();
        assert!(kinematic_valid(&straight, 0.1, &cfg));
        let fast: Vec<EgoStep> = (0..5)
            .map(|k| EgoStep::new(k as f64, 0.0, 0.0, 60.0))
            .collect();
        assert!(!kinematic_valid(&fast, 0.1, &cfg));
        // Regression: the reference never checks the acceleration (it calls the speed check twice).
        let jump = [
            EgoStep::new(0.0, 0.0, 0.0, 10.0),
            EgoStep::new(1.0, 0.0, 0.0, 12.0),
        ];
        assert!(!kinematic_valid(&jump, 0.1, &cfg));
        let sharp = [
            EgoStep::new(0.0, 0.0, 0.0, 10.0),
            EgoStep::new(1.0, 0.0, 0.5, 10.0),
        ];
        assert!(!kinematic_valid(&sharp, 0.1, &cfg));
    }

    #[test]
    fn candidate_that_jumps_500_m_in_one_step_is_kinematically_invalid() {
        // Regression (issue 11, row 10): the speed column said 10 m/s while the positions jumped.
        let cfg = RiskConfig::default();
        let mut jump: Vec<EgoStep> = (0..5)
            .map(|k| EgoStep::new(k as f64, 0.0, 0.0, 10.0))
            .collect();
        jump[3] = EgoStep::new(503.0, 0.0, 0.0, 10.0);
        assert!(!kinematic_valid(&jump, 0.1, &cfg));
        // at exactly max_speed, positions and speed column agree up to rounding: valid
        let v = cfg.max_speed;
        let at_limit: Vec<EgoStep> = (0..50)
            .map(|k| EgoStep::new(1.0e4 + v * 0.1 * k as f64, 0.0, 0.0, v))
            .collect();
        assert!(kinematic_valid(&at_limit, 0.1, &cfg));
    }

    #[test]
    fn negative_speed_column_is_kinematically_invalid() {
        let cfg = RiskConfig::default();
        let reversing: Vec<EgoStep> = (0..5)
            .map(|k| EgoStep::new(-0.5 * k as f64, 0.0, 0.0, -5.0))
            .collect();
        assert!(!kinematic_valid(&reversing, 0.1, &cfg));
        let standing: Vec<EgoStep> = (0..5).map(|_| EgoStep::new(0.0, 0.0, 0.0, 0.0)).collect();
        assert!(kinematic_valid(&standing, 0.1, &cfg));
    }

    /// Regression (session 39): slices of different lengths gave an answer read from the shorter one.
    #[test]
    fn session_39_best_candidate_of_mismatched_slices_is_none() {
        assert_eq!(best_candidate(&[3, 10], &[1.0]), None);
        assert_eq!(best_candidate(&[10], &[1.0, 0.5]), None);
        assert_eq!(best_candidate(&[], &[]), None);
    }

    #[test]
    fn best_prefers_the_highest_level_then_the_cost_then_the_index() {
        assert_eq!(best_candidate(&[3, 3, 2], &[1.0, 1.0, 0.0]), Some(0));
        assert_eq!(best_candidate(&[0, 1, 1], &[0.0, 2.0, 1.0]), Some(2));
        assert_eq!(best_candidate(&[], &[]), None);
    }
}
