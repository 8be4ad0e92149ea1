//! Conversions between Python values and the core's plain data: arrays to views (no copy), the
//! config dict to `RiskConfig` and back, the harm tables to a dict.

use ndarray::{ArrayView2, Dimension, Ix1, Ix2, Ix3, Ix4, Ix5};
use numpy::{PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use riskcore::config::FieldValue;
use riskcore::{AgentType, EgoParams, RiskConfig, RiskError, Scene};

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

/// A `ConfigError` for `field` with the attributes every `RiskInputError` carries (`arg`, `index`,
/// `rule`), as [`crate::errors::to_py_err`] sets them on the core's errors.
fn config_err(py: Python<'_>, field: &str, rule: String) -> PyErr {
    let err = ConfigError::new_err(if field == "config" {
        format!("config: {rule}")
    } else {
        format!("config.{field}: {rule}")
    });
    let value = err.value(py);
    let _ = value.setattr("arg", field);
    let _ = value.setattr("index", pyo3::types::PyTuple::empty(py));
    let _ = value.setattr("rule", rule);
    err
}

/// A NumPy bool (`numpy.bool_`, named `bool` in NumPy 2): not a Python `bool`, and it would read
/// as the number 0 or 1.
fn is_numpy_bool(value: &Bound<'_, PyAny>) -> bool {
    let ty = value.get_type();
    let module = ty.module().map(|m| m.to_string()).unwrap_or_default();
    let name = ty.name().map(|n| n.to_string()).unwrap_or_default();
    module == "numpy" && (name == "bool" || name == "bool_")
}

/// Build a `RiskConfig` from a dict of field -> value. Missing keys keep their defaults; unknown
/// keys are an error (a typo must not be ignored silently). The field names and kinds are the
/// core's ([`RiskConfig::set_field`]); this only turns Python values into [`FieldValue`]s.
pub fn config_from_dict(d: &Bound<'_, PyDict>) -> PyResult<RiskConfig> {
    let py = d.py();
    let mut c = RiskConfig::default();
    for (key, value) in d.iter() {
        let key: String = key
            .extract()
            .map_err(|_| config_err(py, "config", "keys must be strings".to_string()))?;
        if !RiskConfig::FIELDS.contains(&key.as_str()) {
            return Err(config_err(
                py,
                "config",
                format!(
                    "unknown field {key:?} (the fields: {})",
                    RiskConfig::FIELDS.join(", ")
                ),
            ));
        }
        let name: String;
        let field_value = if value.is_none() {
            FieldValue::Null
        } else if value.is_instance_of::<pyo3::types::PyBool>() || is_numpy_bool(&value) {
            FieldValue::Bool(value.is_truthy()?)
        } else if let Ok(n) = value.extract::<String>() {
            name = n;
            FieldValue::Name(&name)
        } else if let Ok(x) = value.extract::<f64>() {
            FieldValue::Number(x)
        } else {
            return Err(config_err(
                py,
                &key,
                format!("must be a number, a name, a bool or None (got {value})"),
            ));
        };
        c.set_field(&key, field_value).map_err(|e| match e {
            RiskError::Config { field, rule } => config_err(py, field, rule),
            other => {
                // the core's message starts with the argument's name, which config_err prefixes
                let msg = other.to_string();
                let prefix = format!("{}: ", other.arg());
                let rule = msg.strip_prefix(&prefix).unwrap_or(&msg).to_string();
                config_err(py, other.arg(), rule)
            }
        })?;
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
    d.set_item("harm_floor", c.harm_floor)?;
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
