//! Every tunable of the risk model, with the defaults of the spec. This is the one source of truth:
//! the Python `irpred.RiskConfig` reads its defaults from [`RiskConfig::default`] through the binding.
//!
//! Entry points: [`RiskConfig`] (build it with `RiskConfig { field: value, ..RiskConfig::default() }`,
//! check it with [`RiskConfig::validate`]), [`RiskConfig::set_field`] with a [`FieldValue`] (a field
//! by name, as a config file or a Python dict gives it) and the enums of its named fields
//! ([`ProbabilityMode`], [`Combine`], [`ModeAggregation`], [`CareMode`]; each with `NAMES`, `name`
//! and `from_name`).

use crate::error::{Num, RiskError};
use crate::harm::HarmModel;

/// How the collision probability is computed (spec section 2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbabilityMode {
    /// The seed paper's scheme, geometrically corrected: three agent points, the oriented ego rectangle,
    /// exact BVN rectangle integral in the ego frame, exact gating.
    Paper,
    /// Compatibility with the public reference implementation (three world-axis-aligned ego boxes,
    /// 5 m gate, inflated obstacle size).
    ///
    /// What still differs from the reference code (TUMFTM/EthicalTrajectoryPlanning v1.1.0):
    /// - time: ego step t is paired with prediction step t for P *and* harm (the reference pairs ego
    ///   step k with mean k-1 but heading k, and its harm is one ego step away from its P);
    /// - impact angles are wrapped into (-π, π] before the area classification;
    /// - masses come from the true size; the length/width margins only place the agent points and
    ///   size the validity-level-1 boxes;
    /// - the stationary test uses |dx|, |dy|; a stationary track gets yaw 0, not the scenario's
    ///   initial orientation (which the core does not receive);
    /// - the maximin indicator is the corrected one unless `etp_maximin_as_coded`; even then the max
    ///   harms only cover steps with P >= `gate_probability` (the reference uses every step);
    /// - the exact gate additionally drops terms provably below `gate_probability`;
    /// - the rectangle integrals use Drezner–Wesolowsky–Genz BVN instead of Genz's `mvnun` (same
    ///   integral, differences around 1e-15);
    /// - with no agents the safety cost is R_b, not 0; P is still not capped at 1 (as the reference).
    Etp,
}

/// How the three agent-point probabilities are combined in `Paper` mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combine {
    /// Mean of the three (default; always in [0, 1]).
    Mean,
    /// Sum of the three, capped at 1 (the paper's wording).
    Sum,
}

/// How the modes of a multi-modal prediction enter the risk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeAggregation {
    /// R = sum_m p_m R^m (default).
    Expected,
    /// Only the most probable mode (the paper's choice).
    Top,
}

/// The care (equality) cost variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CareMode {
    /// (1/n) sum over ordered pairs of participants |r_i - r_k| (the paper, default).
    AllPairs,
    /// (1/n) sum_j |R_ego,j - R_obs,j| (the reference implementation).
    EgoPairs,
}

macro_rules! named_enum {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The accepted names, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($name),+];
            /// The variant's name.
            pub fn name(self) -> &'static str {
                match self { $($ty::$variant => $name),+ }
            }
            /// Parse a name.
            pub fn from_name(name: &str, field: &'static str) -> Result<Self, RiskError> {
                match name {
                    $($name => Ok($ty::$variant),)+
                    _ => Err(RiskError::UnknownName {
                        arg: field,
                        index: vec![],
                        got: name.to_string(),
                        allowed: Self::NAMES.to_vec(),
                    }),
                }
            }
        }
    };
}

named_enum!(ProbabilityMode { Paper => "paper", Etp => "etp" });
named_enum!(Combine { Mean => "mean", Sum => "sum" });
named_enum!(ModeAggregation { Expected => "expected", Top => "top" });
named_enum!(CareMode { AllPairs => "paper", EgoPairs => "ego_pairs" });

/// The configuration of one scoring call. Build it with `RiskConfig::default()` and struct update
/// syntax, then [`RiskConfig::validate`] (the scoring entry points validate too).
#[derive(Debug, Clone, PartialEq)]
pub struct RiskConfig {
    // --- collision probability (section 2)
    /// `paper` (default) or `etp`.
    pub probability_mode: ProbabilityMode,
    /// `mean` (default) or `sum` (capped at 1).
    pub combine: Combine,
    /// Variance (m^2) of the isotropic covariance that replaces an exactly-zero covariance (0.1).
    pub zero_cov_fallback: f64,
    /// A (c, j, m, t) whose probability is provably below this is skipped (1e-10, the spec's
    /// certified-gating bound). A skipped P counts as 0, so the contract that every P is within
    /// 1e-9 of the exact integral holds for gates up to 1e-9; a larger gate trades an error of up to
    /// the gate for speed, and a P right at the gate may fall on either side of it (its steps then
    /// count or not in `max_harm` and `max_risk_step`).
    pub gate_probability: f64,
    /// `etp` mode: centre gate in metres (5.0).
    pub etp_gate_m: f64,
    /// `etp` mode: obstacle length margin in metres (+1.0).
    pub etp_length_margin_m: f64,
    /// `etp` mode: obstacle width margin in metres (+0.5).
    pub etp_width_margin_m: f64,
    /// `etp` mode: reproduce the reference's inverted maximin indicator (false).
    pub etp_maximin_as_coded: bool,
    /// Derived agent yaw: an agent whose |dx| and |dy| stay below this (m per step) is stationary (1e-4).
    pub stationary_threshold_m: f64,
    // --- modes, harm, risk (sections 2-4)
    /// `expected` (default) or `top`.
    pub modes: ModeAggregation,
    /// The protected-road-user harm model (default `lr4s`).
    pub harm_model: HarmModel,
    /// The least harm a crash with an agent is rated, for each party (0.0: the harm model as it
    /// is). Every H_ego and H_obs becomes max(H, `harm_floor`) before it weights P, so no conflict
    /// costs less than `harm_floor` x P: the logistic models rate a 1-5 m/s bump at 0.01-0.02,
    /// which let a planner accept a likely low-speed rear-end to keep its pace. The road
    /// boundary's harm is not floored. In [0, 1].
    pub harm_floor: f64,
    // --- costs (section 5)
    /// `paper` (all ordered pairs, default) or `ego_pairs`.
    pub care: CareMode,
    /// Exponent k of the responsiveness (maximin) cost (10).
    pub responsiveness_exponent: f64,
    /// A participant counts for responsiveness when its risk is >= this (1e-9).
    pub responsiveness_eps: f64,
    /// Weight of the safety (Bayes) cost (33.3).
    pub w_safety: f64,
    /// Weight of the care (equality) cost (33.3).
    pub w_care: f64,
    /// Weight of the responsiveness (maximin) cost (33.3).
    pub w_responsiveness: f64,
    // --- validity and selection (section 6)
    /// Validity level 3 when sum_j R_ego,j or max_j R_obs,j exceeds this (1.0).
    pub max_acceptable_risk: f64,
    /// Kinematic limit: speed in m/s (50.8, the reference's BMW 320i).
    pub max_speed: f64,
    /// Kinematic limit: |acceleration| in m/s^2 (11.5).
    pub max_acceleration: f64,
    /// Kinematic limit: |curvature| in 1/m (0.2, a 5 m turning radius).
    pub max_curvature: f64,
    /// Weight of L_risk in the total cost J (1.0).
    pub w_risk: f64,
    /// Planner term: weight of |desired_speed - mean speed| (0.0).
    pub w_speed: f64,
    /// Planner term: the desired speed in m/s; `None` disables the speed term.
    pub desired_speed: Option<f64>,
    /// Planner term: weight of the mean lateral offset to the reference path (0.0).
    pub w_lateral: f64,
    /// Planner term: weight of the mean squared jerk (0.0).
    pub w_jerk: f64,
}

impl Default for RiskConfig {
    fn default() -> Self {
        RiskConfig {
            probability_mode: ProbabilityMode::Paper,
            combine: Combine::Mean,
            zero_cov_fallback: 0.1,
            gate_probability: 1e-10,
            etp_gate_m: 5.0,
            etp_length_margin_m: 1.0,
            etp_width_margin_m: 0.5,
            etp_maximin_as_coded: false,
            stationary_threshold_m: 1e-4,
            modes: ModeAggregation::Expected,
            harm_model: HarmModel::Lr4s,
            harm_floor: 0.0,
            care: CareMode::AllPairs,
            responsiveness_exponent: 10.0,
            responsiveness_eps: 1e-9,
            w_safety: 33.3,
            w_care: 33.3,
            w_responsiveness: 33.3,
            max_acceptable_risk: 1.0,
            max_speed: 50.8,
            max_acceleration: 11.5,
            max_curvature: 0.2,
            w_risk: 1.0,
            w_speed: 0.0,
            desired_speed: None,
            w_lateral: 0.0,
            w_jerk: 0.0,
        }
    }
}

/// The value of one config field set by name ([`RiskConfig::set_field`]): what a config file or a
/// Python dict holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FieldValue<'a> {
    /// A number.
    Number(f64),
    /// A name (the enum-valued fields).
    Name(&'a str),
    /// A flag.
    Bool(bool),
    /// No value (`desired_speed` only).
    Null,
}

impl std::fmt::Display for FieldValue<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FieldValue::Number(x) => write!(f, "{}", Num(*x)),
            FieldValue::Name(n) => write!(f, "{n:?}"),
            FieldValue::Bool(b) => write!(f, "{b}"),
            FieldValue::Null => f.write_str("None"),
        }
    }
}

impl RiskConfig {
    /// Set one field by its name (the names of the struct's fields). The value's kind must match the
    /// field's; the value's range is checked by [`RiskConfig::validate`], not here.
    ///
    /// # Errors
    /// `Config` for an unknown field or a value of the wrong kind; `UnknownName` for an unknown
    /// enum name.
    ///
    /// # Example
    /// ```
    /// use riskcore::{RiskConfig, config::FieldValue};
    /// let mut c = RiskConfig::default();
    /// c.set_field("w_risk", FieldValue::Number(3.0)).unwrap();
    /// c.set_field("modes", FieldValue::Name("top")).unwrap();
    /// assert!(c.set_field("w_rsk", FieldValue::Number(1.0)).is_err());
    /// ```
    pub fn set_field(&mut self, field: &str, value: FieldValue<'_>) -> Result<(), RiskError> {
        let key = Self::FIELDS
            .iter()
            .copied()
            .find(|f| *f == field)
            .ok_or_else(|| RiskError::Config {
                field: "config",
                rule: format!("unknown field {field:?}"),
            })?;
        let wrong = |kind: &str| RiskError::Config {
            field: key,
            rule: format!("must be {kind} (got {value})"),
        };
        let number = || match value {
            FieldValue::Number(x) => Ok(x),
            _ => Err(wrong("a number")),
        };
        let name = || match value {
            FieldValue::Name(n) => Ok(n),
            _ => Err(wrong("a string")),
        };
        match key {
            "probability_mode" => self.probability_mode = ProbabilityMode::from_name(name()?, key)?,
            "combine" => self.combine = Combine::from_name(name()?, key)?,
            "modes" => self.modes = ModeAggregation::from_name(name()?, key)?,
            "care" => self.care = CareMode::from_name(name()?, key)?,
            "harm_model" => self.harm_model = HarmModel::from_name(name()?, key)?,
            "etp_maximin_as_coded" => {
                self.etp_maximin_as_coded = match value {
                    FieldValue::Bool(b) => b,
                    _ => return Err(wrong("a bool")),
                }
            }
            "desired_speed" => {
                self.desired_speed = match value {
                    FieldValue::Null => None,
                    _ => Some(number()?),
                }
            }
            "zero_cov_fallback" => self.zero_cov_fallback = number()?,
            "harm_floor" => self.harm_floor = number()?,
            "gate_probability" => self.gate_probability = number()?,
            "etp_gate_m" => self.etp_gate_m = number()?,
            "etp_length_margin_m" => self.etp_length_margin_m = number()?,
            "etp_width_margin_m" => self.etp_width_margin_m = number()?,
            "stationary_threshold_m" => self.stationary_threshold_m = number()?,
            "responsiveness_exponent" => self.responsiveness_exponent = number()?,
            "responsiveness_eps" => self.responsiveness_eps = number()?,
            "w_safety" => self.w_safety = number()?,
            "w_care" => self.w_care = number()?,
            "w_responsiveness" => self.w_responsiveness = number()?,
            "max_acceptable_risk" => self.max_acceptable_risk = number()?,
            "max_speed" => self.max_speed = number()?,
            "max_acceleration" => self.max_acceleration = number()?,
            "max_curvature" => self.max_curvature = number()?,
            "w_risk" => self.w_risk = number()?,
            "w_speed" => self.w_speed = number()?,
            "w_lateral" => self.w_lateral = number()?,
            "w_jerk" => self.w_jerk = number()?,
            _ => unreachable!("every name of FIELDS has an arm"),
        }
        Ok(())
    }

    /// The field names, in declaration order.
    pub const FIELDS: &'static [&'static str] = &[
        "probability_mode",
        "combine",
        "zero_cov_fallback",
        "gate_probability",
        "etp_gate_m",
        "etp_length_margin_m",
        "etp_width_margin_m",
        "etp_maximin_as_coded",
        "stationary_threshold_m",
        "modes",
        "harm_model",
        "harm_floor",
        "care",
        "responsiveness_exponent",
        "responsiveness_eps",
        "w_safety",
        "w_care",
        "w_responsiveness",
        "max_acceptable_risk",
        "max_speed",
        "max_acceleration",
        "max_curvature",
        "w_risk",
        "w_speed",
        "desired_speed",
        "w_lateral",
        "w_jerk",
    ];

    /// Check every field's rule; the first broken one is returned.
    pub fn validate(&self) -> Result<(), RiskError> {
        let positive = [
            ("zero_cov_fallback", self.zero_cov_fallback),
            ("gate_probability", self.gate_probability),
            ("etp_gate_m", self.etp_gate_m),
            ("stationary_threshold_m", self.stationary_threshold_m),
            ("responsiveness_exponent", self.responsiveness_exponent),
            ("responsiveness_eps", self.responsiveness_eps),
            ("max_speed", self.max_speed),
            ("max_acceleration", self.max_acceleration),
            ("max_curvature", self.max_curvature),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RiskError::Config {
                    field,
                    rule: format!("must be finite and > 0 (got {})", Num(v)),
                });
            }
        }
        let non_negative = [
            ("etp_length_margin_m", self.etp_length_margin_m),
            ("etp_width_margin_m", self.etp_width_margin_m),
            ("w_safety", self.w_safety),
            ("w_care", self.w_care),
            ("w_responsiveness", self.w_responsiveness),
            ("max_acceptable_risk", self.max_acceptable_risk),
            ("w_risk", self.w_risk),
            ("w_speed", self.w_speed),
            ("w_lateral", self.w_lateral),
            ("w_jerk", self.w_jerk),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RiskError::Config {
                    field,
                    rule: format!("must be finite and >= 0 (got {})", Num(v)),
                });
            }
        }
        if !(self.harm_floor.is_finite() && (0.0..=1.0).contains(&self.harm_floor)) {
            return Err(RiskError::Config {
                field: "harm_floor",
                rule: format!("must be in [0, 1] (got {})", Num(self.harm_floor)),
            });
        }
        if self.gate_probability >= 1e-3 {
            return Err(RiskError::Config {
                field: "gate_probability",
                rule: format!(
                    "must be < 1e-3 so that gating stays negligible (got {})",
                    Num(self.gate_probability)
                ),
            });
        }
        if let Some(v) = self.desired_speed
            && !(v.is_finite() && v >= 0.0)
        {
            return Err(RiskError::Config {
                field: "desired_speed",
                rule: format!("must be finite and >= 0 (got {})", Num(v)),
            });
        }
        Ok(())
    }
}
