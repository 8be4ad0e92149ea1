//! The Python exception hierarchy and the one mapping from `riskcore::RiskError` to it.
//!
//! ```text
//! ValueError
//! └── RiskInputError            (every bad-input error; .arg, .index, .rule attributes)
//!     ├── ShapeError
//!     ├── NonFiniteError
//!     ├── CovarianceError       (not symmetric positive semi-definite)
//!     ├── RangeError            (sizes, probabilities, dt, masses, type codes)
//!     ├── UnknownNameError      (agent types, harm models, modes)
//!     ├── EmptyInputError
//!     └── ConfigError           (a RiskConfig field)
//! TypeError
//! └── RiskTypeError             (wrong dtype or Python type; raised by the Python layer)
//! RuntimeError
//! └── InternalError             (a bug in riskcore: a caught panic, never bad input)
//! ```

use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use riskcore::RiskError;

pyo3::create_exception!(
    irpred._riskcore,
    RiskInputError,
    PyValueError,
    "Bad input to the risk core."
);
pyo3::create_exception!(
    irpred._riskcore,
    ShapeError,
    RiskInputError,
    "An array has the wrong shape."
);
pyo3::create_exception!(
    irpred._riskcore,
    NonFiniteError,
    RiskInputError,
    "A NaN or infinite value."
);
pyo3::create_exception!(
    irpred._riskcore,
    CovarianceError,
    RiskInputError,
    "A covariance that is not symmetric positive semi-definite."
);
pyo3::create_exception!(
    irpred._riskcore,
    RangeError,
    RiskInputError,
    "A value outside its allowed range."
);
pyo3::create_exception!(
    irpred._riskcore,
    UnknownNameError,
    RiskInputError,
    "An unknown name."
);
pyo3::create_exception!(
    irpred._riskcore,
    EmptyInputError,
    RiskInputError,
    "An empty input."
);
pyo3::create_exception!(
    irpred._riskcore,
    ConfigError,
    RiskInputError,
    "An invalid RiskConfig field."
);
pyo3::create_exception!(
    irpred._riskcore,
    RiskTypeError,
    PyTypeError,
    "A wrong dtype or Python type."
);
pyo3::create_exception!(
    irpred._riskcore,
    InternalError,
    PyRuntimeError,
    "A bug in riskcore."
);

/// Map a core error to its exception, with `arg`, `index` and `rule` attributes set.
pub fn to_py_err(py: Python<'_>, err: &RiskError) -> PyErr {
    let msg = err.to_string();
    let (pyerr, index, rule): (PyErr, Vec<usize>, String) = match err {
        RiskError::Shape { expected, .. } => (
            ShapeError::new_err(msg),
            vec![],
            format!("shape {expected}"),
        ),
        RiskError::NonFinite { index, .. } => (
            NonFiniteError::new_err(msg),
            index.clone(),
            "finite".to_string(),
        ),
        RiskError::NotPsd { index, detail, .. } => {
            (CovarianceError::new_err(msg), index.clone(), detail.clone())
        }
        RiskError::OutOfRange { index, rule, .. } => {
            (RangeError::new_err(msg), index.clone(), rule.clone())
        }
        RiskError::UnknownName { index, allowed, .. } => (
            UnknownNameError::new_err(msg),
            index.clone(),
            format!("one of {}", allowed.join(", ")),
        ),
        RiskError::Empty { what, .. } => {
            (EmptyInputError::new_err(msg), vec![], format!("{what} > 0"))
        }
        RiskError::Config { rule, .. } => (ConfigError::new_err(msg), vec![], rule.clone()),
        RiskError::ThreadPool(m) => (PyRuntimeError::new_err(msg), vec![], m.clone()),
        RiskError::Memory { bytes, .. } => (
            pyo3::exceptions::PyMemoryError::new_err(msg),
            vec![],
            format!("{bytes} bytes must be allocatable"),
        ),
    };
    let value = pyerr.value(py);
    // Attributes are a convenience for programs; the message already says everything.
    let _ = value.setattr("arg", err.arg());
    let _ = value.setattr("index", PyTuple::new(py, index).ok());
    let _ = value.setattr("rule", rule);
    pyerr
}

pub fn register(py: Python<'_>, m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("RiskInputError", py.get_type::<RiskInputError>())?;
    m.add("ShapeError", py.get_type::<ShapeError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("CovarianceError", py.get_type::<CovarianceError>())?;
    m.add("RangeError", py.get_type::<RangeError>())?;
    m.add("UnknownNameError", py.get_type::<UnknownNameError>())?;
    m.add("EmptyInputError", py.get_type::<EmptyInputError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("RiskTypeError", py.get_type::<RiskTypeError>())?;
    m.add("InternalError", py.get_type::<InternalError>())?;
    Ok(())
}
