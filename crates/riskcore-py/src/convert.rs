//! Conversions between Python values and the core's plain data: arrays to views (no copy), the
//! config dict to `RiskConfig` and back, the harm tables to a dict.

use ndarray::{ArrayView2, Dimension, Ix1, Ix2, Ix3, Ix4, Ix5};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use riskcore::config::{CareMode, Combine, ModeAggregation, ProbabilityMode};
use riskcore::{AgentType, EgoParams, HarmModel, RiskConfig, RiskError, Scene};

use crate::errors::ConfigError;

/// Borrowed arguments of a scoring call, as the binding received them.
pub struct SceneArgs<'a, 'py> {
    pub ego_states: &'a PyReadonlyArrayDyn<'py, f64>,
    pub agent_means: &'a PyReadonlyArrayDyn<'py, f64>,
    pub agent_covs: &'a PyReadonlyArrayDyn<'py, f64>,
    pub agent_sizes: &'a PyReadonlyArrayDyn<'py, f64>,
    pub agent_types: &'a [i64],
    pub agent_yaws: Option<&'a PyReadonlyArrayDyn<'py, f64>>,
    pub agent_speeds: Option<&'a PyReadonlyArrayDyn<'py, f64>>,
    pub mode_probs: Option<&'a PyReadonlyArrayDyn<'py, f64>>,
    pub agent_masses: Option<&'a PyReadonlyArrayDyn<'py, f64>>,
    pub ego_length: f64,
    pub ego_width: f64,
    pub ego_type: &'a str,
    pub ego_mass: Option<f64>,
    pub dt: f64,
    pub road_boundary: &'a [PyReadonlyArrayDyn<'py, f64>],
    pub reference_path: Option<&'a PyReadonlyArrayDyn<'py, f64>>,
}

fn view<'a, D: Dimension>(
    arr: &'a PyReadonlyArrayDyn<'_, f64>,
    arg: &'static str,
    expected: &str,
) -> Result<ndarray::ArrayView<'a, f64, D>, RiskError> {
    arr.as_array()
        .into_dimensionality::<D>()
        .map_err(|_| RiskError::Shape {
            arg,
            expected: expected.to_string(),
            got: arr.shape().to_vec(),
        })
}

impl<'a, 'py> SceneArgs<'a, 'py> {
    /// Views of every array (stride-aware, no copy) and the parsed names; shapes of the right rank.
    pub fn to_scene(&self) -> Result<Scene<'a>, RiskError> {
        let agent_types = self
            .agent_types
            .iter()
            .enumerate()
            .map(|(i, &code)| AgentType::from_code(code, "agent_types", vec![i]))
            .collect::<Result<Vec<_>, _>>()?;
        let road_boundary = self
            .road_boundary
            .iter()
            .map(|a| view::<Ix2>(a, "road_boundary", "(K, 2) per polyline"))
            .collect::<Result<Vec<ArrayView2<'a, f64>>, _>>()?;
        Ok(Scene {
            ego_states: view::<Ix3>(self.ego_states, "ego_states", "(C, T, 4) or (C, T, 3)")?,
            ego: EgoParams {
                length: self.ego_length,
                width: self.ego_width,
                agent_type: AgentType::from_name(self.ego_type, "ego_type", vec![])?,
                mass: self.ego_mass,
            },
            agent_means: view::<Ix4>(self.agent_means, "agent_means", "(N, M, T, 2)")?,
            agent_covs: view::<Ix5>(self.agent_covs, "agent_covs", "(N, M, T, 2, 2)")?,
            agent_sizes: view::<Ix2>(self.agent_sizes, "agent_sizes", "(N, 2)")?,
            agent_types,
            agent_yaws: self
                .agent_yaws
                .map(|a| view::<Ix3>(a, "agent_yaws", "(N, M, T)"))
                .transpose()?,
            agent_speeds: self
                .agent_speeds
                .map(|a| view::<Ix3>(a, "agent_speeds", "(N, M, T)"))
                .transpose()?,
            mode_probs: self
                .mode_probs
                .map(|a| view::<Ix2>(a, "mode_probs", "(N, M)"))
                .transpose()?,
            agent_masses: self
                .agent_masses
                .map(|a| view::<Ix1>(a, "agent_masses", "(N,)"))
                .transpose()?,
            dt: self.dt,
            road_boundary,
            reference_path: self
                .reference_path
                .map(|a| view::<Ix2>(a, "reference_path", "(K, 2)"))
                .transpose()?,
        })
    }
}

fn config_err(field: &str, rule: String) -> PyErr {
    ConfigError::new_err(format!("config.{field}: {rule}"))
}

fn get_f64(value: &Bound<'_, PyAny>, field: &str) -> PyResult<f64> {
    if value.is_instance_of::<pyo3::types::PyBool>() {
        return Err(config_err(field, "must be a number, not a bool".into()));
    }
    value
        .extract::<f64>()
        .map_err(|_| config_err(field, format!("must be a number (got {value})")))
}

fn get_name(value: &Bound<'_, PyAny>, field: &str) -> PyResult<String> {
    value
        .extract::<String>()
        .map_err(|_| config_err(field, format!("must be a string (got {value})")))
}

fn named<T>(
    value: &Bound<'_, PyAny>,
    field: &'static str,
    parse: fn(&str, &'static str) -> Result<T, RiskError>,
) -> PyResult<T> {
    let name = get_name(value, field)?;
    parse(&name, field).map_err(|e| config_err(field, e.to_string()))
}

/// Build a `RiskConfig` from a dict of field -> value. Missing keys keep their defaults; unknown
/// keys are an error (a typo must not be ignored silently).
pub fn config_from_dict(d: &Bound<'_, PyDict>) -> PyResult<RiskConfig> {
    let mut c = RiskConfig::default();
    for (key, value) in d.iter() {
        let key: String = key
            .extract()
            .map_err(|_| ConfigError::new_err("config keys must be strings"))?;
        let v = &value;
        match key.as_str() {
            "probability_mode" => {
                c.probability_mode = named(v, "probability_mode", ProbabilityMode::from_name)?
            }
            "combine" => c.combine = named(v, "combine", Combine::from_name)?,
            "modes" => c.modes = named(v, "modes", ModeAggregation::from_name)?,
            "care" => c.care = named(v, "care", CareMode::from_name)?,
            "harm_model" => c.harm_model = named(v, "harm_model", HarmModel::from_name)?,
            "etp_maximin_as_coded" => {
                c.etp_maximin_as_coded = v
                    .extract::<bool>()
                    .map_err(|_| config_err(&key, "must be a bool".into()))?
            }
            "desired_speed" => {
                c.desired_speed = if v.is_none() {
                    None
                } else {
                    Some(get_f64(v, &key)?)
                }
            }
            "zero_cov_fallback" => c.zero_cov_fallback = get_f64(v, &key)?,
            "gate_probability" => c.gate_probability = get_f64(v, &key)?,
            "etp_gate_m" => c.etp_gate_m = get_f64(v, &key)?,
            "etp_length_margin_m" => c.etp_length_margin_m = get_f64(v, &key)?,
            "etp_width_margin_m" => c.etp_width_margin_m = get_f64(v, &key)?,
            "stationary_threshold_m" => c.stationary_threshold_m = get_f64(v, &key)?,
            "responsiveness_exponent" => c.responsiveness_exponent = get_f64(v, &key)?,
            "responsiveness_eps" => c.responsiveness_eps = get_f64(v, &key)?,
            "w_safety" => c.w_safety = get_f64(v, &key)?,
            "w_care" => c.w_care = get_f64(v, &key)?,
            "w_responsiveness" => c.w_responsiveness = get_f64(v, &key)?,
            "max_acceptable_risk" => c.max_acceptable_risk = get_f64(v, &key)?,
            "max_speed" => c.max_speed = get_f64(v, &key)?,
            "max_acceleration" => c.max_acceleration = get_f64(v, &key)?,
            "max_curvature" => c.max_curvature = get_f64(v, &key)?,
            "w_risk" => c.w_risk = get_f64(v, &key)?,
            "w_speed" => c.w_speed = get_f64(v, &key)?,
            "w_lateral" => c.w_lateral = get_f64(v, &key)?,
            "w_jerk" => c.w_jerk = get_f64(v, &key)?,
            other => {
                return Err(ConfigError::new_err(format!(
                    "config: unknown field {other:?}"
                )));
            }
        }
    }
    Ok(c)
}

/// Every field of a `RiskConfig`, as a dict in declaration order.
pub fn config_to_dict<'py>(py: Python<'py>, c: &RiskConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("probability_mode", c.probability_mode.name())?;
    d.set_item("combine", c.combine.name())?;
    d.set_item("zero_cov_fallback", c.zero_cov_fallback)?;
    d.set_item("gate_probability", c.gate_probability)?;
    d.set_item("etp_gate_m", c.etp_gate_m)?;
    d.set_item("etp_length_margin_m", c.etp_length_margin_m)?;
    d.set_item("etp_width_margin_m", c.etp_width_margin_m)?;
    d.set_item("etp_maximin_as_coded", c.etp_maximin_as_coded)?;
    d.set_item("stationary_threshold_m", c.stationary_threshold_m)?;
    d.set_item("modes", c.modes.name())?;
    d.set_item("harm_model", c.harm_model.name())?;
    d.set_item("care", c.care.name())?;
    d.set_item("responsiveness_exponent", c.responsiveness_exponent)?;
    d.set_item("responsiveness_eps", c.responsiveness_eps)?;
    d.set_item("w_safety", c.w_safety)?;
    d.set_item("w_care", c.w_care)?;
    d.set_item("w_responsiveness", c.w_responsiveness)?;
    d.set_item("max_acceptable_risk", c.max_acceptable_risk)?;
    d.set_item("max_speed", c.max_speed)?;
    d.set_item("max_acceleration", c.max_acceleration)?;
    d.set_item("max_curvature", c.max_curvature)?;
    d.set_item("w_risk", c.w_risk)?;
    d.set_item("w_speed", c.w_speed)?;
    d.set_item("desired_speed", c.desired_speed)?;
    d.set_item("w_lateral", c.w_lateral)?;
    d.set_item("w_jerk", c.w_jerk)?;
    Ok(d)
}

/// The harm tables as `{table name: {coefficient name: value}}` (`riskcore::harm::coefficient_table`).
pub fn harm_models_to_dict(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for (name, coeffs) in riskcore::harm::coefficient_table() {
        let inner = PyDict::new(py);
        for (key, value) in coeffs {
            inner.set_item(*key, *value)?;
        }
        d.set_item(name, inner)?;
    }
    Ok(d)
}
