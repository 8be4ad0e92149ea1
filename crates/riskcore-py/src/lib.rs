//! `irpred._riskcore`: the thin pyo3 binding of `riskcore` (and of `frenet`, the planner's
//! candidate builder: `frenet_build`, and its projection onto the route: `frenet_project`).
//!
//! The binding only converts: NumPy arrays become stride-aware `ndarray` views (no copy), the config
//! dict becomes a `riskcore::RiskConfig`, the result becomes NumPy arrays. All maths and all input
//! validation live in the core; its `RiskError` is mapped once to the Python exceptions declared
//! here (`errors.rs`). Heavy work runs detached from the interpreter (`py.detach`), and a panic in the
//! core is caught and reported as `InternalError` instead of crossing into Python.
//!
//! The public, documented API is the Python layer `irpred.risk` (shape normalisation, dtype policy,
//! names): call this module only through it.

mod convert;
mod errors;

use std::panic::{AssertUnwindSafe, catch_unwind};

use ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyReadonlyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use riskcore::{AgentType, HarmModel, RiskConfig, RiskError};

use crate::convert::{SceneArgs, config_from_dict, config_to_dict};
use crate::errors::{InternalError, to_py_err};

/// Run the core's `f` detached from the interpreter, its `RiskError` mapped to the Python
/// exceptions, a panic turned into `InternalError`.
fn run_detached<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> Result<T, RiskError> + Send,
) -> PyResult<T> {
    run_detached_with(py, "riskcore", f, |py, err| to_py_err(py, &err))
}

/// [`run_detached`] for any crate's error type `E`, mapped by `to_err`; `crate_name` names the crate
/// in the `InternalError` of a panic.
fn run_detached_with<T: Send, E: Send>(
    py: Python<'_>,
    crate_name: &str,
    f: impl FnOnce() -> Result<T, E> + Send,
    to_err: impl FnOnce(Python<'_>, E) -> PyErr,
) -> PyResult<T> {
    let outcome = py.detach(move || catch_unwind(AssertUnwindSafe(f)));
    match outcome {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(err)) => Err(to_err(py, err)),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(InternalError::new_err(format!(
                "internal error in {crate_name} (please report it): {msg}"
            )))
        }
    }
}

/// The thread count of a call (the argument, else `IRPRED_NUM_THREADS`, else the CPU count), refused
/// above `riskcore::pool::MAX_NUM_THREADS` by the core (one limit; the binding kept a copy of it
/// until session 39).
fn checked_threads(py: Python<'_>, requested: Option<usize>) -> PyResult<Option<usize>> {
    let n = riskcore::pool::resolve_threads(requested).map_err(|e| to_py_err(py, &e))?;
    Ok(Some(n))
}

/// Score candidate ego trajectories. Arguments as in `irpred.risk.score_candidates`, already
/// normalised to float64 arrays of the full rank by the Python layer. `only_best`: the core's
/// `select` (the same best candidate, only the candidates that could have been it scored; the dict
/// then also holds `scored`, a (C,) bool array) instead of `score`.
#[pyfunction]
#[pyo3(signature = (
    ego_states, agent_means, agent_covs, agent_sizes, agent_types, *,
    agent_yaws=None, agent_speeds=None, mode_probs=None, agent_masses=None,
    ego_length=4.5, ego_width=1.8, ego_type="car", ego_mass=None, dt=0.1,
    road_boundary=None, reference_path=None, config=None, num_threads=None, only_best=false
))]
#[allow(clippy::too_many_arguments)]
fn score<'py>(
    py: Python<'py>,
    ego_states: PyReadonlyArrayDyn<'py, f64>,
    agent_means: PyReadonlyArrayDyn<'py, f64>,
    agent_covs: PyReadonlyArrayDyn<'py, f64>,
    agent_sizes: PyReadonlyArrayDyn<'py, f64>,
    agent_types: Vec<i64>,
    agent_yaws: Option<PyReadonlyArrayDyn<'py, f64>>,
    agent_speeds: Option<PyReadonlyArrayDyn<'py, f64>>,
    mode_probs: Option<PyReadonlyArrayDyn<'py, f64>>,
    agent_masses: Option<PyReadonlyArrayDyn<'py, f64>>,
    ego_length: f64,
    ego_width: f64,
    ego_type: &str,
    ego_mass: Option<f64>,
    dt: f64,
    road_boundary: Option<Vec<PyReadonlyArrayDyn<'py, f64>>>,
    reference_path: Option<PyReadonlyArrayDyn<'py, f64>>,
    config: Option<&Bound<'py, PyDict>>,
    num_threads: Option<usize>,
    only_best: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let args = SceneArgs {
        ego_states: &ego_states,
        agent_means: &agent_means,
        agent_covs: &agent_covs,
        agent_sizes: &agent_sizes,
        agent_types: &agent_types,
        agent_yaws: agent_yaws.as_ref(),
        agent_speeds: agent_speeds.as_ref(),
        mode_probs: mode_probs.as_ref(),
        agent_masses: agent_masses.as_ref(),
        ego_length,
        ego_width,
        ego_type,
        ego_mass,
        dt,
        road_boundary: road_boundary.as_deref().unwrap_or(&[]),
        reference_path: reference_path.as_ref(),
    };
    let scene = args.to_scene().map_err(|e| to_py_err(py, &e))?;
    let cfg = match config {
        Some(d) => config_from_dict(d)?,
        None => RiskConfig::default(),
    };
    let num_threads = checked_threads(py, num_threads)?;
    let (scores, scored) = if only_best {
        let s = run_detached(py, || riskcore::select(&scene, &cfg, num_threads))?;
        (s.scores, Some(s.scored))
    } else {
        (
            run_detached(py, || riskcore::score(&scene, &cfg, num_threads))?,
            None,
        )
    };

    let (c, n) = (scores.n_candidates, scores.n_agents);
    let out = PyDict::new(py);
    let per_candidate = |v: Vec<f64>| Array1::from_vec(v).into_pyarray(py);
    let per_pair = |v: Vec<f64>| -> PyResult<_> {
        Ok(Array2::from_shape_vec((c, n), v)
            .map_err(|e| InternalError::new_err(format!("result shape: {e}")))?
            .into_pyarray(py))
    };
    out.set_item("cost", per_candidate(scores.cost))?;
    out.set_item("risk_loss", per_candidate(scores.risk_loss))?;
    out.set_item("safety", per_candidate(scores.safety))?;
    out.set_item("care", per_candidate(scores.care))?;
    out.set_item("responsiveness", per_candidate(scores.responsiveness))?;
    out.set_item("boundary_harm", per_candidate(scores.boundary_harm))?;
    out.set_item(
        "boundary_step",
        Array1::from_vec(scores.boundary_step).into_pyarray(py),
    )?;
    out.set_item(
        "validity",
        Array1::from_vec(scores.validity).into_pyarray(py),
    )?;
    out.set_item("ego_risk", per_pair(scores.ego_risk)?)?;
    out.set_item("agent_risk", per_pair(scores.agent_risk)?)?;
    out.set_item("max_prob", per_pair(scores.max_prob)?)?;
    out.set_item("max_harm", per_pair(scores.max_harm)?)?;
    out.set_item(
        "max_risk_step",
        Array2::from_shape_vec((c, n), scores.max_risk_step)
            .map_err(|e| InternalError::new_err(format!("result shape: {e}")))?
            .into_pyarray(py),
    )?;
    out.set_item("best", scores.best)?;
    if let Some(scored) = scored {
        out.set_item("scored", Array1::from_vec(scored).into_pyarray(py))?;
    }
    Ok(out)
}

/// The (C, N, M, T) collision probabilities of the configured probability mode.
#[pyfunction]
#[pyo3(signature = (
    ego_states, agent_means, agent_covs, agent_sizes, agent_types, *,
    agent_yaws=None, agent_speeds=None, mode_probs=None, agent_masses=None,
    ego_length=4.5, ego_width=1.8, ego_type="car", ego_mass=None, dt=0.1,
    config=None, num_threads=None
))]
#[allow(clippy::too_many_arguments)]
fn collision_probability<'py>(
    py: Python<'py>,
    ego_states: PyReadonlyArrayDyn<'py, f64>,
    agent_means: PyReadonlyArrayDyn<'py, f64>,
    agent_covs: PyReadonlyArrayDyn<'py, f64>,
    agent_sizes: PyReadonlyArrayDyn<'py, f64>,
    agent_types: Vec<i64>,
    agent_yaws: Option<PyReadonlyArrayDyn<'py, f64>>,
    agent_speeds: Option<PyReadonlyArrayDyn<'py, f64>>,
    mode_probs: Option<PyReadonlyArrayDyn<'py, f64>>,
    agent_masses: Option<PyReadonlyArrayDyn<'py, f64>>,
    ego_length: f64,
    ego_width: f64,
    ego_type: &str,
    ego_mass: Option<f64>,
    dt: f64,
    config: Option<&Bound<'py, PyDict>>,
    num_threads: Option<usize>,
) -> PyResult<Bound<'py, numpy::PyArray4<f64>>> {
    let args = SceneArgs {
        ego_states: &ego_states,
        agent_means: &agent_means,
        agent_covs: &agent_covs,
        agent_sizes: &agent_sizes,
        agent_types: &agent_types,
        agent_yaws: agent_yaws.as_ref(),
        agent_speeds: agent_speeds.as_ref(),
        mode_probs: mode_probs.as_ref(),
        agent_masses: agent_masses.as_ref(),
        ego_length,
        ego_width,
        ego_type,
        ego_mass,
        dt,
        road_boundary: &[],
        reference_path: None,
    };
    let scene = args.to_scene().map_err(|e| to_py_err(py, &e))?;
    let cfg = match config {
        Some(d) => config_from_dict(d)?,
        None => RiskConfig::default(),
    };
    let num_threads = checked_threads(py, num_threads)?;
    let p = run_detached(py, || {
        riskcore::collision_probability(&scene, &cfg, num_threads)
    })?;
    Ok(p.into_pyarray(py))
}

/// The row-major values of a float64 array, or a `ValueError` naming the argument unless it is
/// C-contiguous. `as_slice` alone also hands out a Fortran-ordered array's buffer, whose values
/// would then be read in the wrong order (regression: `frenet_project` projected the wrong points
/// for `np.asfortranarray` input).
fn contiguous<'a, D: ndarray::Dimension>(
    arg: &str,
    a: &'a PyReadonlyArray<'_, f64, D>,
) -> PyResult<&'a [f64]> {
    let refuse = || {
        pyo3::exceptions::PyValueError::new_err(format!(
            "{arg}: must be a C-contiguous float64 array"
        ))
    };
    if !a.is_c_contiguous() {
        return Err(refuse());
    }
    a.as_slice().map_err(|_| refuse())
}

/// `frenet_build`'s (states (C, T, 4), max |jerk| (C,)).
type FrenetArrays<'py> = (
    Bound<'py, numpy::PyArray3<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
);

/// The Frenet lattice's states (C, T, 4) and max |jerk| (C,): `frenet::build` (the hot loop of
/// `irpred.planning.lattice`, which prepares every argument). Bad input raises `ValueError` naming
/// the argument; the work runs detached from the interpreter, on `num_threads` threads (the
/// argument, else `IRPRED_NUM_THREADS`, else the CPU count, as for scoring).
#[pyfunction]
#[pyo3(signature = (
    s, x, y, heading, curvature, end_speed, end_offset, duration, *,
    s0, d0, speed, acceleration, slope, blend, steps, dt, substeps=4, num_threads=None
))]
#[allow(clippy::too_many_arguments)]
fn frenet_build<'py>(
    py: Python<'py>,
    s: PyReadonlyArray1<'py, f64>,
    x: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    heading: PyReadonlyArray1<'py, f64>,
    curvature: PyReadonlyArray1<'py, f64>,
    end_speed: PyReadonlyArray1<'py, f64>,
    end_offset: PyReadonlyArray1<'py, f64>,
    duration: PyReadonlyArray1<'py, f64>,
    s0: f64,
    d0: f64,
    speed: f64,
    acceleration: f64,
    slope: f64,
    blend: f64,
    steps: usize,
    dt: f64,
    substeps: usize,
    num_threads: Option<usize>,
) -> PyResult<FrenetArrays<'py>> {
    let threads = checked_threads(py, num_threads)?.unwrap_or(1);
    let reference = frenet::Reference {
        s: contiguous("s", &s)?,
        x: contiguous("x", &x)?,
        y: contiguous("y", &y)?,
        heading: contiguous("heading", &heading)?,
        curvature: contiguous("curvature", &curvature)?,
    };
    let (v, d, t) = (
        contiguous("end_speed", &end_speed)?,
        contiguous("end_offset", &end_offset)?,
        contiguous("duration", &duration)?,
    );
    let start = frenet::Start {
        s0,
        d0,
        speed,
        acceleration,
        slope,
        blend,
    };
    let grid = frenet::Grid {
        steps,
        dt,
        substeps,
    };
    let built = run_detached_with(
        py,
        "frenet",
        || frenet::build(&reference, &start, v, d, t, &grid, threads),
        |_, err| pyo3::exceptions::PyValueError::new_err(err.to_string()),
    )?;
    let n = v.len();
    let states = Array3::from_shape_vec((n, steps, 4), built.states)
        .map_err(|e| InternalError::new_err(format!("internal error in frenet: {e}")))?;
    Ok((
        states.into_pyarray(py),
        Array1::from(built.max_jerk).into_pyarray(py),
    ))
}

/// `frenet_project`'s (arc length (P,), signed offset (P,)).
type ProjectedArrays<'py> = (
    Bound<'py, numpy::PyArray1<f64>>,
    Bound<'py, numpy::PyArray1<f64>>,
);

/// Arc length and signed lateral offset (left positive) of the P points `points` ((P, 2)
/// C-contiguous float64) on the reference polyline (`s`, `x`, `y`): `frenet::project` (what
/// `irpred.planning.ReferencePath.project` calls). Bad input raises `ValueError` naming the
/// argument; the work runs detached from the interpreter.
#[pyfunction]
fn frenet_project<'py>(
    py: Python<'py>,
    s: PyReadonlyArray1<'py, f64>,
    x: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    points: PyReadonlyArray2<'py, f64>,
) -> PyResult<ProjectedArrays<'py>> {
    let (rows, cols) = points.as_array().dim();
    if cols != 2 {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "points: expected shape (P, 2), got ({rows}, {cols})"
        )));
    }
    let (s, x, y) = (
        contiguous("s", &s)?,
        contiguous("x", &x)?,
        contiguous("y", &y)?,
    );
    let flat = contiguous("points", &points)?;
    let out = run_detached_with(
        py,
        "frenet",
        || frenet::project(s, x, y, flat),
        |_, err| pyo3::exceptions::PyValueError::new_err(err.to_string()),
    )?;
    Ok((
        Array1::from(out.s).into_pyarray(py),
        Array1::from(out.d).into_pyarray(py),
    ))
}

/// Headings that change only as the agent moves: `riskcore::kinematics::feasible_yaw` over the R
/// rows of `wanted` and `bound` ((R, T) C-contiguous float64 each; what
/// `irpred.predictor.feasible_yaw` calls). Bad input raises `ValueError` naming the argument.
#[pyfunction]
fn feasible_yaw<'py>(
    py: Python<'py>,
    wanted: PyReadonlyArray2<'py, f64>,
    bound: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    let (rows, steps) = wanted.as_array().dim();
    let shape = bound.as_array().dim();
    if shape != (rows, steps) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "bound: expected the shape of wanted ({rows}, {steps}), got ({}, {})",
            shape.0, shape.1
        )));
    }
    let w = contiguous("wanted", &wanted)?;
    let b = contiguous("bound", &bound)?;
    let out = run_detached_with(
        py,
        "riskcore",
        || Ok::<_, std::convert::Infallible>(riskcore::kinematics::feasible_yaw(w, b, rows, steps)),
        |_, never| match never {},
    )?;
    let array = Array2::from_shape_vec((rows, steps), out)
        .map_err(|e| InternalError::new_err(format!("internal error in riskcore: {e}")))?;
    Ok(array.into_pyarray(py))
}

/// The standardised-free bivariate normal rectangle integral (for tests and small uses). The inputs are
/// checked as `score` checks its own: bounds not NaN (infinite ones are allowed), mean and covariance
/// finite, the covariance symmetric positive semi-definite (until session 33 none was checked: a
/// matrix with |rho| = 2 or a negative variance gave a "probability", a NaN bound gave 0).
#[pyfunction]
fn bvn_rectangle(
    py: Python<'_>,
    lower: [f64; 2],
    upper: [f64; 2],
    mean: [f64; 2],
    cov: [[f64; 2]; 2],
) -> PyResult<f64> {
    check_bvn_inputs(lower, upper, mean, cov).map_err(|e| to_py_err(py, &e))?;
    Ok(riskcore::bvn::bvn_rectangle(lower, upper, mean, cov))
}

fn check_bvn_inputs(
    lower: [f64; 2],
    upper: [f64; 2],
    mean: [f64; 2],
    cov: [[f64; 2]; 2],
) -> Result<(), RiskError> {
    for (arg, bound) in [("lower", lower), ("upper", upper)] {
        if let Some(i) = bound.iter().position(|v| v.is_nan()) {
            return Err(RiskError::OutOfRange {
                arg,
                index: vec![i],
                rule: "must not be NaN (infinite bounds are allowed)".to_string(),
            });
        }
    }
    if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
        return Err(RiskError::NonFinite {
            arg: "mean",
            index: vec![i],
        });
    }
    for (i, row) in cov.iter().enumerate() {
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            return Err(RiskError::NonFinite {
                arg: "cov",
                index: vec![i, k],
            });
        }
    }
    riskcore::input::check_covariance(cov).map_err(|detail| RiskError::NotPsd {
        arg: "cov",
        index: vec![],
        detail,
    })
}

/// Every default of `RiskConfig`, as a dict (the Python dataclass reads its defaults from here).
#[pyfunction]
fn default_config(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    config_to_dict(py, &RiskConfig::default())
}

/// Check a config dict against the core's rules; raises `ConfigError` on the first broken rule.
#[pyfunction]
fn validate_config(py: Python<'_>, config: &Bound<'_, PyDict>) -> PyResult<()> {
    let cfg = config_from_dict(config)?;
    cfg.validate().map_err(|e| to_py_err(py, &e))
}

/// The harm-model coefficient tables, `{name: {...}}` (the torch twin reads them from here).
#[pyfunction]
fn harm_models(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    convert::harm_models_to_dict(py)
}

/// The mass in kg of a road user of this type and size (the core's type rule). The size is checked as
/// `score` checks `agent_sizes` (finite, > 0): until session 39 a NaN, zero or negative size gave the
/// 100 kg floor of the regression and an infinite one an infinite mass.
#[pyfunction]
fn agent_mass(py: Python<'_>, agent_type: &str, length: f64, width: f64) -> PyResult<f64> {
    let t =
        AgentType::from_name(agent_type, "agent_type", vec![]).map_err(|e| to_py_err(py, &e))?;
    riskcore::input::positive_scalar("length", length)
        .and_then(|()| riskcore::input::positive_scalar("width", width))
        .map_err(|e| to_py_err(py, &e))?;
    Ok(t.mass(length, width))
}

/// The core's agent rules as data: fixed masses (kg) by type name, the vehicle mass regression
/// (a, b, e) and its floor, and the unprotected types (one source for the Python side).
#[pyfunction]
fn agent_tables(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use riskcore::agent::{FIXED_MASS_KG, MIN_VEHICLE_MASS_KG, VEHICLE_MASS_REGRESSION};
    let d = PyDict::new(py);
    let fixed = PyDict::new(py);
    for (t, m) in FIXED_MASS_KG {
        fixed.set_item(t.name(), m)?;
    }
    d.set_item("fixed_mass_kg", fixed)?;
    d.set_item("vehicle_mass_regression", VEHICLE_MASS_REGRESSION.to_vec())?;
    d.set_item("min_vehicle_mass_kg", MIN_VEHICLE_MASS_KG)?;
    let unprotected: Vec<&str> = riskcore::AgentType::ALL
        .iter()
        .filter(|t| !t.is_protected())
        .map(|t| t.name())
        .collect();
    d.set_item("unprotected_types", unprotected)?;
    Ok(d)
}

/// The number of threads a call with `num_threads=None` uses in this process.
#[pyfunction]
fn default_num_threads(py: Python<'_>) -> PyResult<usize> {
    riskcore::pool::resolve_threads(None).map_err(|e| to_py_err(py, &e))
}

/// The instruction-set level the scoring calls of this process use (`used`: `baseline`, `avx2`,
/// `avx512-auto` or `avx512`, chosen once per process, `IRPRED_ISA` caps it) and every level this
/// CPU can run (`available`). Every level gives the same bits.
#[pyfunction]
fn instruction_sets(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("used", riskcore::isa::Isa::detected().name())?;
    let available: Vec<&str> = riskcore::isa::Isa::available()
        .into_iter()
        .map(|i| i.name())
        .collect();
    out.set_item("available", available)?;
    Ok(out)
}

#[pymodule]
fn _riskcore(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_function(wrap_pyfunction!(score, m)?)?;
    m.add_function(wrap_pyfunction!(collision_probability, m)?)?;
    m.add_function(wrap_pyfunction!(bvn_rectangle, m)?)?;
    m.add_function(wrap_pyfunction!(frenet_build, m)?)?;
    m.add_function(wrap_pyfunction!(frenet_project, m)?)?;
    m.add_function(wrap_pyfunction!(feasible_yaw, m)?)?;
    m.add_function(wrap_pyfunction!(default_config, m)?)?;
    m.add_function(wrap_pyfunction!(validate_config, m)?)?;
    m.add_function(wrap_pyfunction!(harm_models, m)?)?;
    m.add_function(wrap_pyfunction!(agent_mass, m)?)?;
    m.add_function(wrap_pyfunction!(agent_tables, m)?)?;
    m.add_function(wrap_pyfunction!(default_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(instruction_sets, m)?)?;
    m.add("MAX_NUM_THREADS", riskcore::pool::MAX_NUM_THREADS)?;
    m.add("AGENT_TYPES", AgentType::NAMES.to_vec())?;
    m.add("HARM_MODELS", HarmModel::NAMES.to_vec())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    errors::register(py, m)?;
    Ok(())
}
