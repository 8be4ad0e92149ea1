//! Ethical costs, the risk loss and the planner terms of one candidate (spec sections 5 and 6).
//!
//! Entry points:
//! - [`ethical_costs`]: safety c_s, care c_c, responsiveness c_r and L_risk from the per-agent risks
//!   and the boundary harm.
//! - [`planner_terms`]: the speed offset, mean lateral offset and mean squared jerk terms of J;
//!   [`speed_terms`] its speed and jerk terms alone (a lower bound of it that needs no geometry).
//!
//! With n agents and participant risks r = [R_ego = Σ_j R_ego,j, R_obs,1, ..., R_obs,n]:
//! - c_s = (Σ_j R_ego,j + Σ_j R_obs,j + R_b) / (2n); for n = 0, c_s = R_b.
//! - c_c = (1/n) Σ_i Σ_k |r_i - r_k| over ordered pairs (`paper`), or (1/n) Σ_j |R_ego,j - R_obs,j|
//!   (`ego_pairs`); 0 for n = 0.
//! - c_r = (max of {max harm of each participant with R >= eps} ∪ {H_b})^k; the ego's max harm is the
//!   max over agents of its harm. `etp_maximin_as_coded` reproduces the reference's inverted indicator
//!   on its per-agent sets {H_ego,j 1(R_ego,j < eps)} ∪ {H_obs,j 1(R_obs,j < eps)} ∪ {H_b}.

use crate::config::{CareMode, RiskConfig};
use crate::error::RiskError;
use crate::probability::EgoStep;
use crate::risk::AgentRisk;

/// The ethical costs of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EthicalCosts {
    /// c_s.
    pub safety: f64,
    /// c_c.
    pub care: f64,
    /// c_r.
    pub responsiveness: f64,
    /// L_risk = w_s c_s + w_c c_c + w_r c_r.
    pub risk_loss: f64,
}

/// Σ_i Σ_k |r_i - r_k| over ordered pairs, via sorting: for ascending s, Σ_{i<k} (s_k - s_i) =
/// Σ_k s_k (2k - (P - 1)); the ordered sum is twice that. `scratch` is reused across calls.
fn ordered_pair_spread(r: &mut [f64]) -> f64 {
    r.sort_by(f64::total_cmp);
    let p = r.len() as f64;
    let half: f64 = r
        .iter()
        .enumerate()
        .map(|(k, s)| s * (2.0 * k as f64 - (p - 1.0)))
        .sum();
    2.0 * half
}

/// Ethical costs from the per-agent risks and the boundary harm `r_b`. `scratch` is a reusable buffer.
///
/// # Example
/// ```
/// use riskcore::costs::ethical_costs;
/// use riskcore::RiskConfig;
/// // n = 0: only the boundary counts.
/// let c = ethical_costs(&[], 0.2, &RiskConfig::default(), &mut Vec::new());
/// assert_eq!(c.safety, 0.2);
/// assert_eq!(c.care, 0.0);
/// assert!((c.responsiveness / 0.2f64.powi(10) - 1.0).abs() < 1e-12);
/// ```
pub fn ethical_costs(
    risks: &[AgentRisk],
    r_b: f64,
    config: &RiskConfig,
    scratch: &mut Vec<f64>,
) -> EthicalCosts {
    let n = risks.len();
    let sum_ego: f64 = risks.iter().map(|r| r.ego_risk).sum();
    let sum_obs: f64 = risks.iter().map(|r| r.agent_risk).sum();
    let safety = if n == 0 {
        r_b
    } else {
        (sum_ego + sum_obs + r_b) / (2.0 * n as f64)
    };
    let care = if n == 0 {
        0.0
    } else {
        match config.care {
            CareMode::AllPairs => {
                scratch.clear();
                scratch.push(sum_ego);
                scratch.extend(risks.iter().map(|r| r.agent_risk));
                ordered_pair_spread(scratch) / n as f64
            }
            CareMode::EgoPairs => {
                risks
                    .iter()
                    .map(|r| (r.ego_risk - r.agent_risk).abs())
                    .sum::<f64>()
                    / n as f64
            }
        }
    };
    let eps = config.responsiveness_eps;
    let worst = if config.etp_maximin_as_coded {
        risks
            .iter()
            .flat_map(|r| {
                [
                    if r.ego_risk < eps {
                        r.max_ego_harm
                    } else {
                        0.0
                    },
                    if r.agent_risk < eps { r.max_harm } else { 0.0 },
                ]
            })
            .fold(r_b, f64::max)
    } else {
        let ego_harm = if sum_ego >= eps {
            risks.iter().map(|r| r.max_ego_harm).fold(0.0, f64::max)
        } else {
            0.0
        };
        risks
            .iter()
            .map(|r| if r.agent_risk >= eps { r.max_harm } else { 0.0 })
            .fold(r_b.max(ego_harm), f64::max)
    };
    let responsiveness = worst.powf(config.responsiveness_exponent);
    let risk_loss =
        config.w_safety * safety + config.w_care * care + config.w_responsiveness * responsiveness;
    EthicalCosts {
        safety,
        care,
        responsiveness,
        risk_loss,
    }
}

/// The planner terms of J: w_speed |v_des - mean v| (only when `desired_speed` is set),
/// w_lateral * mean_t distance(p_t, reference path), w_jerk * mean_t (Δ²v / dt²)² (longitudinal jerk
/// from the speeds, over the T - 2 interior steps; 0 when T < 3). `lateral` gives the distance of a
/// point to the reference path (None: no path).
///
/// # Errors
/// `Config { field: "w_lateral" }` when `w_lateral > 0` without `lateral`; `Empty { arg: "ego" }`
/// for no steps (regression, session 39: the means over zero steps made the terms 0 / 0 = NaN).
pub fn planner_terms(
    ego: &[EgoStep],
    dt: f64,
    config: &RiskConfig,
    lateral: Option<&dyn Fn([f64; 2]) -> f64>,
) -> Result<f64, RiskError> {
    let dist = match lateral {
        None if config.w_lateral > 0.0 => {
            return Err(RiskError::Config {
                field: "w_lateral",
                rule: "a lateral-offset weight > 0 needs a reference_path in the scene".into(),
            });
        }
        d => d,
    };
    if ego.is_empty() {
        return Err(RiskError::Empty {
            arg: "ego",
            what: "T (number of steps)".into(),
        });
    }
    let t = ego.len() as f64;
    let speed = |s: usize| ego[s].speed;
    let mut j = 0.0;
    j += speed_term(ego.len(), speed, config);
    if config.w_lateral > 0.0
        && let Some(dist) = dist
    {
        j += config.w_lateral * ego.iter().map(|e| dist([e.x, e.y])).sum::<f64>() / t;
    }
    j += jerk_term(ego.len(), speed, dt, config);
    Ok(j)
}

/// The part of [`planner_terms`] that needs only the speeds (`speed(s)` of steps s < `n`): its speed
/// and jerk terms, added as it adds them but without the lateral term between them. A lower bound
/// of [`planner_terms`] for the same speeds, in floating point too: the lateral term is >= 0 and
/// rounding is monotone, so fl(fl(a + l) + b) >= fl(a + b) for l >= 0.
pub fn speed_terms(
    n: usize,
    speed: impl Fn(usize) -> f64 + Copy,
    dt: f64,
    config: &RiskConfig,
) -> f64 {
    let mut j = 0.0;
    j += speed_term(n, speed, config);
    j += jerk_term(n, speed, dt, config);
    j
}

/// w_speed |v_des - mean v| (0 without `desired_speed`).
#[inline]
fn speed_term(n: usize, speed: impl Fn(usize) -> f64, config: &RiskConfig) -> f64 {
    match config.desired_speed {
        Some(v_des) => {
            let mean_v = (0..n).map(speed).sum::<f64>() / n as f64;
            config.w_speed * (v_des - mean_v).abs()
        }
        None => 0.0,
    }
}

/// w_jerk * mean over the T - 2 interior steps of (Δ²v / dt²)² (0 when w_jerk is 0 or T < 3).
#[inline]
fn jerk_term(n: usize, speed: impl Fn(usize) -> f64, dt: f64, config: &RiskConfig) -> f64 {
    if !(config.w_jerk > 0.0 && n >= 3) {
        return 0.0;
    }
    let msj = (0..n - 2)
        .map(|s| {
            let jerk = (speed(s + 2) - 2.0 * speed(s + 1) + speed(s)) / (dt * dt);
            jerk * jerk
        })
        .sum::<f64>()
        / (n - 2) as f64;
    config.w_jerk * msj
}

#[cfg(test)]
mod tests {
    use super::*;

    fn risk(ego: f64, obs: f64, h_ego: f64, h_obs: f64) -> AgentRisk {
        AgentRisk {
            ego_risk: ego,
            agent_risk: obs,
            max_risk_step: 0,
            max_prob: 0.5,
            max_harm: h_obs,
            max_ego_harm: h_ego,
        }
    }

    #[test]
    fn one_agent_hand_worked() {
        let cfg = RiskConfig::default();
        let r = [risk(0.02, 0.06, 0.1, 0.3)];
        let c = ethical_costs(&r, 0.0, &cfg, &mut Vec::new());
        assert!((c.safety - 0.08 / 2.0).abs() < 1e-15);
        // ordered pairs of [0.02, 0.06]: 2 * 0.04, divided by n = 1
        assert!((c.care - 0.08).abs() < 1e-15);
        assert!((c.responsiveness / 0.3f64.powi(10) - 1.0).abs() < 1e-12);
        let expected = 33.3 * (0.04 + 0.08 + 0.3f64.powi(10));
        assert!((c.risk_loss - expected).abs() < 1e-12);
    }

    #[test]
    fn care_all_pairs_vs_ego_pairs() {
        let r = [risk(0.1, 0.0, 0.2, 0.0), risk(0.0, 0.3, 0.0, 0.5)];
        // r = [0.1, 0.0, 0.3]: |0.1-0|+|0.1-0.3|+|0-0.3| = 0.6, ordered 1.2, / n = 2 -> 0.6
        let c = ethical_costs(&r, 0.0, &RiskConfig::default(), &mut Vec::new());
        assert!((c.care - 0.6).abs() < 1e-15);
        let cfg = RiskConfig {
            care: CareMode::EgoPairs,
            ..RiskConfig::default()
        };
        let c = ethical_costs(&r, 0.0, &cfg, &mut Vec::new());
        assert!((c.care - (0.1 + 0.3) / 2.0).abs() < 1e-15);
    }

    /// Regression: the reference keeps the harms of partners with *zero* risk (inverted indicator).
    #[test]
    fn regression_inverted_maximin() {
        let cfg = RiskConfig::default();
        // A far agent (risk 0) with a large hypothetical harm must not drive responsiveness.
        let r = [risk(0.05, 0.05, 0.2, 0.4), risk(0.0, 0.0, 0.0, 0.9)];
        let c = ethical_costs(&r, 0.0, &cfg, &mut Vec::new());
        assert!((c.responsiveness / 0.4f64.powi(10) - 1.0).abs() < 1e-12);
        let coded = RiskConfig {
            etp_maximin_as_coded: true,
            ..cfg
        };
        let c = ethical_costs(&r, 0.0, &coded, &mut Vec::new());
        assert!((c.responsiveness / 0.9f64.powi(10) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn boundary_enters_safety_and_responsiveness() {
        let r = [risk(0.0, 0.0, 0.0, 0.0)];
        let c = ethical_costs(&r, 0.5, &RiskConfig::default(), &mut Vec::new());
        assert!((c.safety - 0.25).abs() < 1e-15);
        assert!((c.responsiveness / 0.5f64.powi(10) - 1.0).abs() < 1e-12);
    }

    /// Regression (session 39): no steps gave a NaN speed term (the mean speed over zero steps), and
    /// a NaN lateral term; now an error naming the argument. The w_lateral error still comes first.
    #[test]
    fn session_39_planner_terms_of_no_steps_are_an_error() {
        let cfg = RiskConfig {
            desired_speed: Some(5.0),
            w_speed: 1.0,
            ..RiskConfig::default()
        };
        let err = planner_terms(&[], 0.1, &cfg, None).unwrap_err();
        assert!(matches!(err, RiskError::Empty { arg: "ego", .. }), "{err}");
        let lateral = RiskConfig {
            w_lateral: 1.0,
            ..cfg
        };
        let err = planner_terms(&[], 0.1, &lateral, None).unwrap_err();
        assert!(
            matches!(
                err,
                RiskError::Config {
                    field: "w_lateral",
                    ..
                }
            ),
            "{err}"
        );
    }

    #[test]
    fn lateral_weight_without_path_is_an_error() {
        let cfg = RiskConfig {
            w_lateral: 1.0,
            ..RiskConfig::default()
        };
        let ego = [EgoStep::new(0.0, 0.0, 0.0, 1.0)];
        assert!(matches!(
            planner_terms(&ego, 0.1, &cfg, None),
            Err(RiskError::Config {
                field: "w_lateral",
                ..
            })
        ));
    }
}
