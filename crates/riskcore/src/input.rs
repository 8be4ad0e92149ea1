//! The inputs of one scoring call (spec section 1) and their validation (spec section 8).
//!
//! Arrays are `ndarray` views with any strides, so the binding hands NumPy memory over without a copy.
//!
//! Entry points: [`Scene`] (one call's arrays; [`Scene::validate`] checks every rule and returns
//! its [`Dims`]), [`EgoParams`], [`check_covariance`] (the PSD rule of one 2 x 2 matrix), and the
//! rules' tolerances and limits ([`COV_SYMMETRY_RTOL`], [`COV_PSD_RTOL`], [`MODE_PROB_SUM_TOL`],
//! [`MIN_DT`], [`MAX_MASS_KG`]).

use ndarray::{ArrayView1, ArrayView2, ArrayView3, ArrayView4, ArrayView5};

use ndarray::IntoDimension;

use crate::agent::AgentType;
use crate::error::{Num, RiskError};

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
        EgoParams {
            length: 4.5,
            width: 1.8,
            agent_type: AgentType::Car,
            mass: None,
        }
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
    /// Step length in seconds (>= [`MIN_DT`], about 1.49e-154).
    pub dt: f64,
    /// Road-boundary polylines, each (K_i, 2) with K_i >= 2; may be empty.
    pub road_boundary: Vec<ArrayView2<'a, f64>>,
    /// Optional (K, 2) reference path for the lateral-offset planner term.
    pub reference_path: Option<ArrayView2<'a, f64>>,
}

/// The extents of a validated scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// C, the number of candidates (>= 1).
    pub n_candidates: usize,
    /// T, the number of steps (>= 1).
    pub n_steps: usize,
    /// N, the number of agents (0 allowed).
    pub n_agents: usize,
    /// M, the number of modes (>= 1 when N >= 1).
    pub n_modes: usize,
    /// Whether `ego_states` carries a speed column (4 columns) or the speed is derived (3).
    pub ego_has_speed: bool,
}

/// Relative tolerance of the covariance symmetry test: |a01 - a10| <= tol max(|a00|, |a11|).
pub const COV_SYMMETRY_RTOL: f64 = 1e-9;
/// Relative tolerance of the PSD test: a00, a11 >= -tol s and det >= -tol s² with s = max(|a00|, |a11|).
pub const COV_PSD_RTOL: f64 = 1e-9;
/// Tolerance on the sum of each row of mode probabilities.
pub const MODE_PROB_SUM_TOL: f64 = 1e-6;
/// The largest mass (kg) a scene may give the ego or an agent: half the largest finite number, so
/// that the two masses of a crash add up to a finite number (delta-v divides by their sum). Far
/// above any road user; the type rule's masses stay below 1e250 for every finite footprint.
pub const MAX_MASS_KG: f64 = f64::MAX / 2.0;
/// The shortest step length (s) a scene may have: the square root of the smallest normal number
/// (about 1.49e-154), so that the jerk term's dt² is a normal number. Below it dt² underflowed to 0
/// and a candidate of constant speed had a jerk of 0 / 0: every cost NaN (session 39).
pub const MIN_DT: f64 = 1.4916681462400413e-154;

fn shape_err(arg: &'static str, expected: String, got: &[usize]) -> RiskError {
    RiskError::Shape {
        arg,
        expected,
        got: got.to_vec(),
    }
}

fn first_non_finite<D: ndarray::Dimension>(
    arg: &'static str,
    a: &ndarray::ArrayView<'_, f64, D>,
) -> Result<(), RiskError> {
    // The common case first, in one pass the compiler vectorises (no index bookkeeping: on a
    // 4,000-candidate planning cycle `indexed_iter` over the ego states was a third of a
    // `select` call); the index is looked for only when there is something to report.
    let all_finite = match a.as_slice_memory_order() {
        Some(s) => s.iter().fold(true, |ok, v| ok & v.is_finite()),
        None => a.iter().all(|v| v.is_finite()),
    };
    if all_finite {
        return Ok(());
    }
    for (idx, v) in a.indexed_iter() {
        if !v.is_finite() {
            return Err(RiskError::NonFinite {
                arg,
                index: idx.into_dimension().slice().to_vec(),
            });
        }
    }
    Ok(())
}

/// A polyline's rules (spec section 8): (K, 2), K >= 2, every coordinate finite; `index` is its
/// position in a list of polylines (`road_boundary`), `None` for a lone one (`reference_path`).
pub(crate) fn check_polyline(
    arg: &'static str,
    index: Option<usize>,
    p: &ArrayView2<'_, f64>,
) -> Result<(), RiskError> {
    let prefix: Vec<usize> = index.into_iter().collect();
    if p.ncols() != 2 {
        let name = match index {
            Some(i) => format!("(K, 2) for polyline {i}"),
            None => "(K, 2)".to_string(),
        };
        return Err(shape_err(arg, name, p.shape()));
    }
    if p.nrows() < 2 {
        return Err(RiskError::OutOfRange {
            arg,
            index: prefix,
            rule: format!("a polyline needs at least 2 points (got {})", p.nrows()),
        });
    }
    for ((r, c), v) in p.indexed_iter() {
        if !v.is_finite() {
            let mut index = prefix.clone();
            index.extend([r, c]);
            return Err(RiskError::NonFinite { arg, index });
        }
    }
    Ok(())
}

/// `v` finite and > 0, else the error naming `arg` (a scalar argument: dt, the ego's size and mass;
/// the binding's `agent_mass` checks its size with it).
pub fn positive_scalar(arg: &'static str, v: f64) -> Result<(), RiskError> {
    if !v.is_finite() {
        return Err(RiskError::NonFinite { arg, index: vec![] });
    }
    if v <= 0.0 {
        return Err(RiskError::OutOfRange {
            arg,
            index: vec![],
            rule: format!("must be > 0 (got {})", Num(v)),
        });
    }
    Ok(())
}

/// Beyond these magnitudes of the largest entry, the products of [`check_covariance`] (a d, b², the
/// tolerance's s²) can underflow or overflow: the entries are then divided by the largest one
/// first. Inside, the test runs on the entries as given (the verdicts there are those of before).
const COV_UNSCALED_RANGE: std::ops::RangeInclusive<f64> = 1e-100..=1e100;

/// Check one covariance (spec section 8): symmetric to a relative tolerance, diagonal and
/// determinant >= -tolerance; the exactly-zero matrix is allowed (it gets the fallback).
///
/// The rule is scale-free, and so is its evaluation: until session 38 a d and b² were formed from
/// the entries as given, so [[1e200, 1.01e200], [1.01e200, 1e200]] (indefinite) passed with a NaN
/// determinant (a d overflowed), [[1e-200, 1e-200], [1e-200, 0]] passed with a determinant that
/// underflowed to 0, and [[0, 1e-200], [1e-200, 0]] was refused as "negative determinant 0".
/// The detail names the negative eigenvalue (its values in [`Num`]'s compact form).
///
/// # Example
/// ```
/// use riskcore::input::check_covariance;
/// assert!(check_covariance([[2.0, 1.0], [1.0, 2.0]]).is_ok());
/// assert!(check_covariance([[0.0; 2]; 2]).is_ok()); // replaced by the fallback
/// assert!(check_covariance([[1.0, 2.0], [2.0, 1.0]]).unwrap_err().contains("negative eigenvalue -1"));
/// ```
pub fn check_covariance(c: [[f64; 2]; 2]) -> Result<(), String> {
    let [[a, b], [b2, d]] = c;
    if a == 0.0 && b == 0.0 && b2 == 0.0 && d == 0.0 {
        return Ok(());
    }
    let largest = a.abs().max(d.abs()).max(b.abs()).max(b2.abs());
    let unit = if COV_UNSCALED_RANGE.contains(&largest) {
        1.0
    } else {
        largest
    };
    let (a, b, b2, d) = (a / unit, b / unit, b2 / unit, d / unit);
    let s = a.abs().max(d.abs());
    if (b - b2).abs() > COV_SYMMETRY_RTOL * s.max(b.abs()).max(b2.abs()) || (s == 0.0 && b != b2) {
        return Err(format!(
            "not symmetric: [0][1] = {} but [1][0] = {}",
            Num(b * unit),
            Num(b2 * unit)
        ));
    }
    let tol = COV_PSD_RTOL * s;
    if a < -tol || d < -tol {
        return Err(format!(
            "negative variance on the diagonal ({}, {})",
            Num(a * unit),
            Num(d * unit)
        ));
    }
    let off = 0.5 * (b + b2);
    let det = a * d - off * off;
    if det < -COV_PSD_RTOL * s * s || (s == 0.0 && off != 0.0) {
        // The eigenvalues are m ± r; the smaller one as det / (m + r), free of m - r's cancellation.
        let (m, r) = (0.5 * (a + d), (0.5 * (a - d)).hypot(off));
        let smallest = det / (m + r) * unit;
        return Err(format!("negative eigenvalue {}", Num(smallest)));
    }
    Ok(())
}

impl Scene<'_> {
    /// Check the scene against spec section 8 and return its extents. Rules are checked in this
    /// order: shapes and empty extents, NaN/inf (first offending multi-index, row-major), ranges
    /// (sizes, masses, dt, mode probabilities), covariances. Inputs are never modified.
    ///
    /// # Example
    /// ```
    /// use ndarray::{Array2, Array3, Array4, Array5};
    /// use riskcore::{AgentType, EgoParams, RiskError, Scene};
    ///
    /// // Two candidates of 5 steps, one agent whose covariance at step 3 is not PSD.
    /// let ego = Array3::<f64>::zeros((2, 5, 4));
    /// let means = Array4::<f64>::zeros((1, 1, 5, 2));
    /// let mut covs = Array5::from_shape_fn((1, 1, 5, 2, 2), |(.., a, b)| if a == b { 1.0 } else { 0.0 });
    /// covs[[0, 0, 3, 0, 1]] = 2.0;
    /// covs[[0, 0, 3, 1, 0]] = 2.0;
    /// let sizes = Array2::from_elem((1, 2), 2.0);
    /// let scene = Scene {
    ///     ego_states: ego.view(),
    ///     ego: EgoParams::default(),
    ///     agent_means: means.view(),
    ///     agent_covs: covs.view(),
    ///     agent_sizes: sizes.view(),
    ///     agent_types: vec![AgentType::Car],
    ///     agent_yaws: None,
    ///     agent_speeds: None,
    ///     mode_probs: None,
    ///     agent_masses: None,
    ///     dt: 0.1,
    ///     road_boundary: vec![],
    ///     reference_path: None,
    /// };
    /// let err = scene.validate().unwrap_err();
    /// assert!(matches!(err, RiskError::NotPsd { arg: "agent_covs", ref index, .. } if *index == vec![0, 0, 3]));
    /// assert!(err.to_string().starts_with("agent_covs[0, 0, 3]: covariance must be symmetric positive semi-definite"));
    /// ```
    pub fn validate(&self) -> Result<Dims, RiskError> {
        let dims = self.check_shapes()?;
        self.check_finite()?;
        self.check_ranges()?;
        self.check_covariances(&dims)?;
        Ok(dims)
    }

    /// Every array's shape against C, T (from `ego_states`), N and M (from `agent_means`).
    /// The shape checks of [`Scene::validate`] alone (no value is read): the extents, so that a call
    /// can ask for its memory before it reads every value (see `score::with_call`).
    pub(crate) fn check_shapes(&self) -> Result<Dims, RiskError> {
        // --- shapes
        let es = self.ego_states.shape();
        if es[2] != 3 && es[2] != 4 {
            return Err(shape_err("ego_states", "(C, T, 4) or (C, T, 3)".into(), es));
        }
        let (c, t) = (es[0], es[1]);
        if c == 0 {
            return Err(RiskError::Empty {
                arg: "ego_states",
                what: "C (number of candidates)".into(),
            });
        }
        if t == 0 {
            return Err(RiskError::Empty {
                arg: "ego_states",
                what: "T (number of steps)".into(),
            });
        }
        let ms = self.agent_means.shape();
        let (n, m) = (ms[0], ms[1]);
        if ms[2] != t || ms[3] != 2 {
            return Err(shape_err(
                "agent_means",
                format!("(N, M, T, 2) with T = {t}"),
                ms,
            ));
        }
        if n > 0 && m == 0 {
            return Err(RiskError::Empty {
                arg: "agent_means",
                what: "M (number of modes)".into(),
            });
        }
        let cs = self.agent_covs.shape();
        if cs != [n, m, t, 2, 2] {
            return Err(shape_err(
                "agent_covs",
                format!("(N, M, T, 2, 2) with N = {n}, M = {m}, T = {t}"),
                cs,
            ));
        }
        let ss = self.agent_sizes.shape();
        if ss != [n, 2] {
            return Err(shape_err("agent_sizes", format!("(N, 2) with N = {n}"), ss));
        }
        if self.agent_types.len() != n {
            return Err(shape_err(
                "agent_types",
                format!("(N,) with N = {n}"),
                &[self.agent_types.len()],
            ));
        }
        for (arg, a) in [
            ("agent_yaws", &self.agent_yaws),
            ("agent_speeds", &self.agent_speeds),
        ] {
            if let Some(a) = a
                && a.shape() != [n, m, t]
            {
                return Err(shape_err(
                    arg,
                    format!("(N, M, T) with N = {n}, M = {m}, T = {t}"),
                    a.shape(),
                ));
            }
        }
        if let Some(p) = &self.mode_probs
            && p.shape() != [n, m]
        {
            return Err(shape_err(
                "mode_probs",
                format!("(N, M) with N = {n}, M = {m}"),
                p.shape(),
            ));
        }
        if let Some(ma) = &self.agent_masses
            && ma.shape() != [n]
        {
            return Err(shape_err(
                "agent_masses",
                format!("(N,) with N = {n}"),
                ma.shape(),
            ));
        }
        Ok(Dims {
            n_candidates: c,
            n_steps: t,
            n_agents: n,
            n_modes: m,
            ego_has_speed: es[2] == 4,
        })
    }

    /// No NaN or infinity anywhere (arrays and polylines).
    fn check_finite(&self) -> Result<(), RiskError> {
        // --- NaN / inf
        first_non_finite("ego_states", &self.ego_states)?;
        first_non_finite("agent_means", &self.agent_means)?;
        first_non_finite("agent_covs", &self.agent_covs)?;
        first_non_finite("agent_sizes", &self.agent_sizes)?;
        if let Some(a) = &self.agent_yaws {
            first_non_finite("agent_yaws", a)?;
        }
        if let Some(a) = &self.agent_speeds {
            first_non_finite("agent_speeds", a)?;
        }
        if let Some(a) = &self.mode_probs {
            first_non_finite("mode_probs", a)?;
        }
        if let Some(a) = &self.agent_masses {
            first_non_finite("agent_masses", a)?;
        }
        for (i, p) in self.road_boundary.iter().enumerate() {
            check_polyline("road_boundary", Some(i), p)?;
        }
        if let Some(p) = &self.reference_path {
            check_polyline("reference_path", None, p)?;
        }
        Ok(())
    }

    /// Positive step length (at least [`MIN_DT`]), sizes and masses; mode probabilities in [0, 1]
    /// summing to 1.
    fn check_ranges(&self) -> Result<(), RiskError> {
        // --- ranges
        positive_scalar("dt", self.dt)?;
        if self.dt < MIN_DT {
            return Err(RiskError::OutOfRange {
                arg: "dt",
                index: vec![],
                rule: format!(
                    "must be at least {MIN_DT:e} s, so that dt² is a normal number (got {:e})",
                    self.dt
                ),
            });
        }
        positive_scalar("ego_length", self.ego.length)?;
        positive_scalar("ego_width", self.ego.width)?;
        if let Some(mass) = self.ego.mass {
            positive_scalar("ego_mass", mass)?;
        }
        for ((j, k), v) in self.agent_sizes.indexed_iter() {
            if *v <= 0.0 {
                let what = if k == 0 { "length" } else { "width" };
                return Err(RiskError::OutOfRange {
                    arg: "agent_sizes",
                    index: vec![j, k],
                    rule: format!("agent {what} must be > 0 (got {})", Num(*v)),
                });
            }
        }
        if let Some(ma) = &self.agent_masses {
            for (j, v) in ma.indexed_iter() {
                if *v <= 0.0 {
                    return Err(RiskError::OutOfRange {
                        arg: "agent_masses",
                        index: vec![j],
                        rule: format!("mass must be > 0 (got {})", Num(*v)),
                    });
                }
            }
        }
        self.check_masses()?;
        if let Some(p) = &self.mode_probs {
            for ((j, k), v) in p.indexed_iter() {
                if !(0.0..=1.0).contains(v) {
                    return Err(RiskError::OutOfRange {
                        arg: "mode_probs",
                        index: vec![j, k],
                        rule: format!("probability must be in [0, 1] (got {})", Num(*v)),
                    });
                }
            }
            for (j, row) in p.rows().into_iter().enumerate() {
                let s: f64 = row.sum();
                if (s - 1.0).abs() > MODE_PROB_SUM_TOL {
                    return Err(RiskError::OutOfRange {
                        arg: "mode_probs",
                        index: vec![j],
                        rule: format!(
                            "each row must sum to 1 within {} (got {})",
                            Num(MODE_PROB_SUM_TOL),
                            Num(s)
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Every mass the harm model uses is finite and at most [`MAX_MASS_KG`], so that the two masses of
    /// a crash add up to a finite number: a mass override, and the type rule's mass from a footprint
    /// (length x width) that must itself be finite.
    ///
    /// Regression (session 39): agent sizes of 1e200 m made the type rule's mass infinite and
    /// delta-v inf / inf = NaN, which rated the ego's harm 1 (a risk of P instead of about P / 70 at
    /// 2 m/s), and an ego and an agent of 1e308 kg each made their sum infinite and both delta-v 0,
    /// all without an error.
    fn check_masses(&self) -> Result<(), RiskError> {
        let too_heavy = |arg: &'static str, index: Vec<usize>, v: f64| RiskError::OutOfRange {
            arg,
            index,
            rule: format!(
                "mass must be at most {MAX_MASS_KG:e} kg, so that two masses add up to a finite \
                 number (got {v:e})"
            ),
        };
        let footprint = |arg: &'static str, index: Vec<usize>, l: f64, w: f64| {
            let area = l * w;
            if area.is_finite() {
                Ok(())
            } else {
                Err(RiskError::OutOfRange {
                    arg,
                    index,
                    rule: format!(
                        "length x width ({l:e} x {w:e}) must be a finite area: the type rule's \
                         mass would be infinite"
                    ),
                })
            }
        };
        match self.ego.mass {
            Some(m) if m > MAX_MASS_KG => return Err(too_heavy("ego_mass", vec![], m)),
            Some(_) => {}
            None if self.ego.agent_type.fixed_mass().is_none() => {
                footprint("ego_length", vec![], self.ego.length, self.ego.width)?;
            }
            None => {}
        }
        match &self.agent_masses {
            Some(ma) => {
                for (j, &v) in ma.indexed_iter() {
                    if v > MAX_MASS_KG {
                        return Err(too_heavy("agent_masses", vec![j], v));
                    }
                }
            }
            None => {
                for (j, ty) in self.agent_types.iter().enumerate() {
                    if ty.fixed_mass().is_none() {
                        let (l, w) = (self.agent_sizes[[j, 0]], self.agent_sizes[[j, 1]]);
                        footprint("agent_sizes", vec![j], l, w)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Every covariance symmetric positive semi-definite (or exactly zero).
    fn check_covariances(&self, dims: &Dims) -> Result<(), RiskError> {
        let (n, m, t) = (dims.n_agents, dims.n_modes, dims.n_steps);
        // --- covariances
        for j in 0..n {
            for k in 0..m {
                for s in 0..t {
                    let cv = self.agent_covs.slice(ndarray::s![j, k, s, .., ..]);
                    let mat = [[cv[[0, 0]], cv[[0, 1]]], [cv[[1, 0]], cv[[1, 1]]]];
                    if let Err(detail) = check_covariance(mat) {
                        return Err(RiskError::NotPsd {
                            arg: "agent_covs",
                            index: vec![j, k, s],
                            detail,
                        });
                    }
                }
            }
        }
        Ok(())
    }
}
