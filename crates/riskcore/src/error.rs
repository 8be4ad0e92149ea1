//! The core's one error type. The binding maps each variant once to a Python exception
//! (`ShapeError`/`DTypeError`-style `ValueError`/`TypeError` subclasses); no panic crosses into Python.
//!
//! Entry points: [`RiskError`] (every variant names the argument, the index and the rule; its
//! `Display` is the message the Python exceptions carry) and [`RiskError::arg`].

use std::fmt;

/// Everything that can go wrong in a scoring call. Every variant names the argument, and where it
/// applies the offending index and the rule that was broken.
#[derive(Debug, Clone, PartialEq)]
pub enum RiskError {
    /// An array has the wrong number of dimensions or the wrong extent along one of them.
    Shape {
        /// The argument's name, as the Python API spells it (e.g. `agent_covs`).
        arg: &'static str,
        /// The expected shape in words, e.g. `(N, M, T, 2, 2) with N = 3, M = 1, T = 50`.
        expected: String,
        /// The shape that was given.
        got: Vec<usize>,
    },
    /// A NaN or infinite value.
    NonFinite {
        /// The argument's name.
        arg: &'static str,
        /// The multi-index of the first offending element.
        index: Vec<usize>,
    },
    /// A covariance matrix that is not symmetric positive semi-definite (and not exactly zero).
    NotPsd {
        /// The argument's name.
        arg: &'static str,
        /// The (agent, mode, step) index of the matrix.
        index: Vec<usize>,
        /// What was wrong (asymmetry, negative eigenvalue, ...).
        detail: String,
    },
    /// A value outside its allowed range (negative size, probability outside [0, 1], dt <= 0, ...).
    OutOfRange {
        /// The argument's name.
        arg: &'static str,
        /// The multi-index of the first offending element (empty for scalars).
        index: Vec<usize>,
        /// The rule that was broken, in words.
        rule: String,
    },
    /// A string that names no known agent type, harm model or mode.
    UnknownName {
        /// The argument's name.
        arg: &'static str,
        /// The index of the offending element (empty for scalars).
        index: Vec<usize>,
        /// The name that was given.
        got: String,
        /// The accepted names.
        allowed: Vec<&'static str>,
    },
    /// An empty input where at least one element is needed (C = 0, T = 0, M = 0).
    Empty {
        /// The argument's name.
        arg: &'static str,
        /// Which extent was zero.
        what: String,
    },
    /// An invalid configuration value.
    Config {
        /// The field of `RiskConfig`.
        field: &'static str,
        /// The rule that was broken.
        rule: String,
    },
    /// The thread pool could not be built.
    ThreadPool(String),
    /// A buffer too large to allocate (or whose size overflows), refused before any work starts.
    Memory {
        /// The call whose buffer could not be allocated (e.g. `collision_probability`).
        arg: &'static str,
        /// What was being allocated, in words (e.g. `the result (C, N, M, T)`, `the agent table's
        /// per-(agent, mode, step) entries`): until session 39 every message said "for the result",
        /// also when the agent table's allocation had failed.
        what: &'static str,
        /// Its size in bytes (`usize::MAX` when the size itself overflows).
        bytes: usize,
    },
}

impl RiskError {
    /// The argument (or config field) the error is about.
    pub fn arg(&self) -> &str {
        match self {
            RiskError::Shape { arg, .. }
            | RiskError::NonFinite { arg, .. }
            | RiskError::NotPsd { arg, .. }
            | RiskError::OutOfRange { arg, .. }
            | RiskError::UnknownName { arg, .. }
            | RiskError::Empty { arg, .. }
            | RiskError::Memory { arg, .. } => arg,
            RiskError::Config { field, .. } => field,
            RiskError::ThreadPool(_) => "num_threads",
        }
    }
}

/// `[i, j, ...]`, or nothing for a scalar argument (an empty index): `dt: ...`, not `dt[]: ...`.
fn fmt_index(index: &[usize]) -> String {
    if index.is_empty() {
        return String::new();
    }
    let parts: Vec<String> = index.iter().map(|i| i.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

impl fmt::Display for RiskError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RiskError::Shape { arg, expected, got } => {
                write!(f, "{arg}: expected shape {expected}, got {got:?}")
            }
            RiskError::NonFinite { arg, index } => {
                write!(
                    f,
                    "{arg}{}: value is NaN or infinite (all values must be finite)",
                    fmt_index(index)
                )
            }
            RiskError::NotPsd { arg, index, detail } => write!(
                f,
                "{arg}{}: covariance must be symmetric positive semi-definite ({detail})",
                fmt_index(index)
            ),
            RiskError::OutOfRange { arg, index, rule } => {
                write!(f, "{arg}{}: {rule}", fmt_index(index))
            }
            RiskError::UnknownName {
                arg,
                index,
                got,
                allowed,
            } => {
                write!(
                    f,
                    "{arg}{}: unknown name {got:?} (allowed: {})",
                    fmt_index(index),
                    allowed.join(", ")
                )
            }
            RiskError::Empty { arg, what } => write!(f, "{arg}: must not be empty ({what} is 0)"),
            RiskError::Config { field, rule } => write!(f, "config.{field}: {rule}"),
            RiskError::ThreadPool(msg) => {
                write!(f, "num_threads: could not build the thread pool: {msg}")
            }
            RiskError::Memory { arg, what, bytes } => {
                if *bytes == usize::MAX {
                    write!(f, "{arg}: the size of {what} overflows the address space")
                } else {
                    write!(
                        f,
                        "{arg}: could not allocate {:.2} GB ({bytes} bytes) for {what} (score fewer candidates, agents, modes or steps per call)",
                        *bytes as f64 / 1e9
                    )
                }
            }
        }
    }
}

impl std::error::Error for RiskError {}

/// A float as the messages print it: the shortest decimal that reads back to it, in exponent form
/// (`1e300`, `-2.5e-7`) where `{:?}` uses one (|v| >= 1e16 or below 1e-4, as the covariance check
/// prints its entries), else as `{}` does (`2`, `-0.5`, unchanged). Until session 39 the range
/// checks printed 1e300 with 301 digits and 1e-300 with 300 decimals.
#[derive(Debug, Clone, Copy)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && !(1e-4..1e16).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// An empty vector with room for the product of `dims` elements, and that product, allocated
/// fallibly: [`RiskError::Memory`] naming `arg` (the call) and `what` (the buffer) (never an abort)
/// when the size overflows or the allocator refuses it. The one fallible allocation of the crate's
/// large buffers.
pub(crate) fn try_vec_with_capacity<T>(
    arg: &'static str,
    what: &'static str,
    dims: &[usize],
) -> Result<(Vec<T>, usize), RiskError> {
    let len = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let bytes = len.and_then(|n| n.checked_mul(std::mem::size_of::<T>()));
    let (Some(len), Some(bytes)) = (len, bytes) else {
        return Err(RiskError::Memory {
            arg,
            what,
            bytes: usize::MAX,
        });
    };
    let mut v = Vec::new();
    v.try_reserve_exact(len)
        .map_err(|_| RiskError::Memory { arg, what, bytes })?;
    Ok((v, len))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression (session 39): the message said "for the result" whatever failed, also the agent
    /// table's allocation; it names the buffer and its size now.
    #[test]
    fn regression_session_39_a_failed_allocation_names_its_buffer_and_size() {
        let what = "the agent table's per-(agent, mode, step) entries";
        // 2^63 bytes, more than isize::MAX: the capacity check refuses it without asking the allocator
        let err = try_vec_with_capacity::<f64>("score", what, &[1 << 30, 1 << 30]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "score: could not allocate 9223372036.85 GB (9223372036854775808 bytes) for the agent \
             table's per-(agent, mode, step) entries (score fewer candidates, agents, modes or steps \
             per call)"
        );
        let err = try_vec_with_capacity::<f64>("score", what, &[usize::MAX, 2]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "score: the size of the agent table's per-(agent, mode, step) entries overflows the \
             address space"
        );
        assert_eq!(err.arg(), "score");
    }

    /// Regression (session 39): the range checks printed extreme floats as long decimals (1e300
    /// with 301 digits); [`Num`] writes the exponent form there and `{}`'s form elsewhere.
    #[test]
    fn regression_session_39_messages_print_extreme_floats_compactly() {
        let cases = [
            (1e300, "1e300"),
            (-1e-300, "-1e-300"),
            (-2.5e-7, "-2.5e-7"),
            (1e16, "1e16"),
            (9.5e15, "9500000000000000"),
            (1e-4, "0.0001"),
            (2.0, "2"),
            (-0.5, "-0.5"),
            (0.0, "0"),
            (f64::INFINITY, "inf"),
            (f64::NAN, "NaN"),
            (5e-324, "5e-324"),
        ];
        for (v, text) in cases {
            assert_eq!(Num(v).to_string(), text);
            assert_eq!(
                Num(v).to_string().parse::<f64>().map(f64::to_bits),
                text.parse().map(f64::to_bits)
            );
        }
    }
}
