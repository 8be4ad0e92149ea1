//! Derived kinematics: the ego speed when `ego_states` has no speed column, and the agent yaw and
//! speed when the prediction carries none. The Python twin must use exactly these formulas.
//!
//! Entry points: [`gradient`], [`derive_speed`], [`derive_yaw_speed`], and [`feasible_yaw`] (the
//! predictor's headings clipped to what an agent can turn in the distance it moves).
//!
//! Formulas (positions p_t, t = 0..T-1, step `dt`):
//! - the difference g_t is `np.gradient` along t: (p_{t+1} - p_{t-1}) / 2 inside,
//!   p_1 - p_0 at t = 0 and p_{T-1} - p_{T-2} at t = T-1, 0 when T = 1 (metres per step);
//! - speed v_t = |g_t| / dt (never negative);
//! - yaw ψ_t = atan2(g_t,y, g_t,x).
//!
//! Stationary agents (the reference tests `dx < 1e-4` with the sign, so an agent moving towards -x
//! and -y counted as stationary; we test |g_x| and |g_y|): a step is *still* when
//! |g_t,x| < threshold and |g_t,y| < threshold. A still step takes the yaw of the nearest earlier
//! moving step, or, before the first moving step, the yaw of the first moving step; a track that is
//! still throughout has yaw 0 (the world x axis: without a heading input there is no better choice,
//! so pass `agent_yaws` for parked cars). The stationary test concerns the heading only: the speed is
//! |g_t| / dt at every step, still or not (until session 33 a track still throughout got speed 0,
//! while a still step of a moving track kept |g_t| / dt, and the references always kept it).

use crate::error::RiskError;

/// `np.gradient` of `x` (unit spacing) into `out` (same length).
///
/// # Errors
/// `Shape { arg: "out" }` when `out` is not as long as `x`.
///
/// # Example
/// ```
/// let mut g = [0.0; 3];
/// riskcore::kinematics::gradient(&[0.0, 1.0, 4.0], &mut g).unwrap();
/// assert_eq!(g, [1.0, 2.0, 3.0]);
/// ```
pub fn gradient(x: &[f64], out: &mut [f64]) -> Result<(), RiskError> {
    if out.len() != x.len() {
        return Err(RiskError::Shape {
            arg: "out",
            expected: format!("(T,) with T = {} (the length of x)", x.len()),
            got: vec![out.len()],
        });
    }
    gradient_into(x, out);
    Ok(())
}

/// [`gradient`] on slices of the same length (the scoring path's, whose scene is validated).
fn gradient_into(x: &[f64], out: &mut [f64]) {
    let n = x.len();
    match n {
        0 => {}
        1 => out[0] = 0.0,
        _ => {
            out[0] = x[1] - x[0];
            out[n - 1] = x[n - 1] - x[n - 2];
            for t in 1..n - 1 {
                out[t] = 0.5 * (x[t + 1] - x[t - 1]);
            }
        }
    }
}

/// The checks of [`derive_speed`] and [`derive_yaw_speed`]: `ys` as long as `xs`, both finite, `dt`
/// finite and > 0.
fn check_track(xs: &[f64], ys: &[f64], dt: f64) -> Result<(), RiskError> {
    if ys.len() != xs.len() {
        return Err(RiskError::Shape {
            arg: "ys",
            expected: format!("(T,) with T = {} (the length of xs)", xs.len()),
            got: vec![ys.len()],
        });
    }
    for (arg, v) in [("xs", xs), ("ys", ys)] {
        if let Some(i) = v.iter().position(|x| !x.is_finite()) {
            return Err(RiskError::NonFinite {
                arg,
                index: vec![i],
            });
        }
    }
    if !dt.is_finite() {
        return Err(RiskError::NonFinite {
            arg: "dt",
            index: vec![],
        });
    }
    if dt <= 0.0 {
        return Err(RiskError::OutOfRange {
            arg: "dt",
            index: vec![],
            rule: format!("must be > 0 (got {dt})"),
        });
    }
    Ok(())
}

/// Speeds |g_t| / dt from positions `xs`, `ys` (see the module docs).
///
/// # Errors
/// `Shape` when `ys` is not as long as `xs`, `NonFinite` for a NaN or infinite position or `dt`,
/// `OutOfRange` for `dt <= 0`.
///
/// Regression (session 39): tracks of different lengths were cut to the shorter one without a word,
/// and `dt = 0` gave infinite speeds.
///
/// # Example
/// ```
/// let v = riskcore::kinematics::derive_speed(&[0.0, 1.0, 2.0], &[0.0, 0.0, 0.0], 0.1).unwrap();
/// assert!(v.iter().all(|s| (s - 10.0).abs() < 1e-12));
/// ```
pub fn derive_speed(xs: &[f64], ys: &[f64], dt: f64) -> Result<Vec<f64>, RiskError> {
    check_track(xs, ys, dt)?;
    Ok(derive_speed_unchecked(xs, ys, dt))
}

/// [`derive_speed`] of a validated track (the scoring path's).
pub(crate) fn derive_speed_unchecked(xs: &[f64], ys: &[f64], dt: f64) -> Vec<f64> {
    let mut gx = vec![0.0; xs.len()];
    let mut gy = vec![0.0; ys.len()];
    gradient_into(xs, &mut gx);
    gradient_into(ys, &mut gy);
    gx.iter().zip(&gy).map(|(a, b)| a.hypot(*b) / dt).collect()
}

/// Yaw and speed of one agent track (see the module docs for the stationary rule).
///
/// # Errors
/// As [`derive_speed`], and `OutOfRange { arg: "threshold" }` unless `threshold` is finite and >= 0.
///
/// Regression (session 39): a `ys` longer than `xs` panicked (an index out of bounds), a shorter one
/// left the missing steps' y difference at 0 without a word.
///
/// # Example
/// ```
/// // Moving towards -x and -y: not stationary (the reference's signed test said it was).
/// let (yaw, _) = riskcore::kinematics::derive_yaw_speed(&[0.0, -1.0, -2.0], &[0.0, -1.0, -2.0], 0.1, 1e-4).unwrap();
/// assert!((yaw[1] + 3.0 * std::f64::consts::FRAC_PI_4).abs() < 1e-12);
/// ```
pub fn derive_yaw_speed(
    xs: &[f64],
    ys: &[f64],
    dt: f64,
    threshold: f64,
) -> Result<(Vec<f64>, Vec<f64>), RiskError> {
    check_track(xs, ys, dt)?;
    if !(threshold.is_finite() && threshold >= 0.0) {
        return Err(RiskError::OutOfRange {
            arg: "threshold",
            index: vec![],
            rule: format!("must be finite and >= 0 (got {threshold})"),
        });
    }
    Ok(derive_yaw_speed_unchecked(xs, ys, dt, threshold))
}

/// [`derive_yaw_speed`] of a validated track (the scoring path's).
pub(crate) fn derive_yaw_speed_unchecked(
    xs: &[f64],
    ys: &[f64],
    dt: f64,
    threshold: f64,
) -> (Vec<f64>, Vec<f64>) {
    let n = xs.len();
    let mut gx = vec![0.0; n];
    let mut gy = vec![0.0; n];
    gradient_into(xs, &mut gx);
    gradient_into(ys, &mut gy);
    let speed = gx.iter().zip(&gy).map(|(a, b)| a.hypot(*b) / dt).collect();
    let still = |t: usize| gx[t].abs() < threshold && gy[t].abs() < threshold;
    let Some(first_moving) = (0..n).find(|&t| !still(t)) else {
        return (vec![0.0; n], speed);
    };
    let mut yaw = vec![0.0; n];
    let mut last = gy[first_moving].atan2(gx[first_moving]);
    for t in 0..n {
        if !still(t) {
            last = gy[t].atan2(gx[t]);
        }
        yaw[t] = last;
    }
    (yaw, speed)
}

/// NumPy's `np.remainder(a, b)` for floats: `fmod` moved into the sign of `b`, `+0` with the sign
/// of `b` for an exact multiple, NaN for infinite `a` or NaN input (`npy_divmod`).
fn np_remainder(a: f64, b: f64) -> f64 {
    let m = a % b; // Rust's `%` on floats is C's fmod (exact)
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) { m + b } else { m }
    } else {
        0.0f64.copysign(b)
    }
}

/// NumPy's `np.minimum` / `np.maximum`: NaN when either argument is NaN.
fn np_minimum(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if a <= b {
        a
    } else {
        b
    }
}

fn np_maximum(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else if a >= b {
        a
    } else {
        b
    }
}

/// Headings that change only as the agent moves, for `rows` tracks of `steps` steps each (row-major
/// `wanted` and `bound`, the result likewise): from a start heading of 0, each step turns towards
/// `wanted[t]` by the wrapped difference, clipped to `±bound[t]` (the agent type's largest
/// curvature times the distance moved in the step; infinity for agents that may turn on the spot).
///
/// The operations and their order are those of the NumPy recursion of
/// `irpred.predictor.feasible_yaw` (kept there as the test oracle), so the results agree bit for
/// bit: `turn = remainder(wanted - prev + pi, 2 pi) - pi`, `prev += maximum(minimum(turn, bound),
/// -bound)`, NaN carried on as NumPy carries it. `prev` starts at +0 and a sum of two doubles is
/// -0 only when both are, so it is never -0 and the choice between equal zeros cannot show.
///
/// # Example
/// ```
/// use riskcore::kinematics::feasible_yaw;
/// // one track: asked to point at 90 degrees, allowed 0.1 rad per step
/// let out = feasible_yaw(&[std::f64::consts::FRAC_PI_2; 3], &[0.1; 3], 1, 3);
/// assert!((out[2] - 0.3).abs() < 1e-15);
/// ```
///
/// # Panics
/// When `wanted` or `bound` does not hold `rows * steps` values.
pub fn feasible_yaw(wanted: &[f64], bound: &[f64], rows: usize, steps: usize) -> Vec<f64> {
    let n = rows
        .checked_mul(steps)
        .expect("feasible_yaw: rows * steps overflows");
    assert!(
        wanted.len() == n && bound.len() == n,
        "feasible_yaw: wanted and bound must hold rows * steps values"
    );
    use std::f64::consts::PI;
    let mut out = vec![0.0; n];
    for r in 0..rows {
        let row = r * steps..(r + 1) * steps;
        let mut prev = 0.0f64;
        for ((o, &w), &b) in out[row.clone()]
            .iter_mut()
            .zip(&wanted[row.clone()])
            .zip(&bound[row])
        {
            let turn = np_remainder(w - prev + PI, 2.0 * PI) - PI;
            prev += np_maximum(np_minimum(turn, b), -b);
            *o = prev;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remainder_follows_numpy() {
        // np.remainder(-1.0, 3.0) = 2.0, (1.0, -3.0) = -2.0, (6.0, 3.0) = 0.0, (-6.0, 3.0) = +0.0
        assert_eq!(np_remainder(-1.0, 3.0), 2.0);
        assert_eq!(np_remainder(1.0, -3.0), -2.0);
        assert_eq!(np_remainder(-6.0, 3.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(np_remainder(6.0, -3.0).to_bits(), (-0.0f64).to_bits());
        assert!(np_remainder(f64::INFINITY, 3.0).is_nan() && np_remainder(f64::NAN, 3.0).is_nan());
    }

    #[test]
    fn feasible_yaw_turns_at_most_the_bound_and_wraps() {
        use std::f64::consts::PI;
        // wanted just across the +-pi seam: the short way round, not a full turn
        let out = feasible_yaw(&[PI - 0.01, -PI + 0.01], &[f64::INFINITY; 2], 1, 2);
        assert!((out[1] - (PI + 0.01)).abs() < 1e-12);
        // a still agent (bound 0) keeps its heading; an unbounded one follows at once
        let out = feasible_yaw(&[1.0, 1.0, 1.0, 1.0], &[0.0, 0.0, f64::INFINITY, 0.0], 2, 2);
        assert_eq!(out, vec![0.0, 0.0, 1.0, 1.0]);
        // NaN in, NaN on (the NumPy recursion carries it)
        let out = feasible_yaw(&[f64::NAN, 0.0], &[1.0, 1.0], 1, 2);
        assert!(out.iter().all(|v| v.is_nan()));
    }

    #[test]
    fn gradient_matches_numpy() {
        // np.gradient([1, 2, 4, 7, 11]) = [1, 1.5, 2.5, 3.5, 4]
        let mut out = [0.0; 5];
        gradient(&[1.0, 2.0, 4.0, 7.0, 11.0], &mut out).unwrap();
        assert_eq!(out, [1.0, 1.5, 2.5, 3.5, 4.0]);
    }

    #[test]
    fn still_steps_keep_the_previous_heading() {
        let xs = [0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 2.0];
        let ys = [0.0; 8];
        let (yaw, speed) = derive_yaw_speed(&xs, &ys, 0.1, 1e-4).unwrap();
        assert!(yaw.iter().all(|y| *y == 0.0));
        assert_eq!(speed[0], 0.0);
        let ys2: Vec<f64> = xs.to_vec();
        let (yaw, _) = derive_yaw_speed(&[0.0; 8], &ys2, 0.1, 1e-4).unwrap();
        assert!(
            yaw.iter()
                .all(|y| (*y - std::f64::consts::FRAC_PI_2).abs() < 1e-15)
        );
    }

    #[test]
    fn creeping_track_keeps_its_speed() {
        // Regression (session 33): a track still at every step (|g| < threshold) got speed 0 while the
        // NumPy reference and the torch twin keep |g| / dt (the stationary test is the heading's); with
        // a threshold of 0.5 m an agent at 4.5 m/s was rated standing in the core only (harm 48 % off)
        let xs: Vec<f64> = (0..6).map(|t| 6.0 + 0.45 * t as f64).collect();
        let (yaw, speed) = derive_yaw_speed(&xs, &[1.0; 6], 0.1, 0.5).unwrap();
        assert_eq!(yaw, vec![0.0; 6]);
        assert!(speed.iter().all(|v| (v - 4.5).abs() < 1e-12), "{speed:?}");
        let xs: Vec<f64> = (0..6).map(|t| 6.0 + 8e-5 * t as f64).collect();
        let (_, speed) = derive_yaw_speed(&xs, &[1.0; 6], 0.1, 1e-4).unwrap();
        assert!(speed.iter().all(|v| (v - 8e-4).abs() < 1e-12), "{speed:?}");
    }

    #[test]
    fn fully_stationary_track_has_zero_yaw_and_speed() {
        let (yaw, speed) = derive_yaw_speed(&[3.0; 5], &[4.0; 5], 0.1, 1e-4).unwrap();
        assert_eq!(yaw, vec![0.0; 5]);
        assert_eq!(speed, vec![0.0; 5]);
    }

    /// Regression (session 39): tracks of different lengths panicked (`ys` longer) or were cut or
    /// padded without a word (`ys` shorter), `dt = 0` gave infinite speeds; each is now an error
    /// naming the argument.
    #[test]
    fn session_39_bad_tracks_are_errors() {
        let xs = [0.0, 1.0, 2.0];
        let arg = |e: RiskError| e.arg().to_string();
        assert_eq!(arg(derive_speed(&xs, &[0.0; 2], 0.1).unwrap_err()), "ys");
        assert_eq!(
            arg(derive_yaw_speed(&xs, &[0.0; 4], 0.1, 1e-4).unwrap_err()),
            "ys"
        );
        assert_eq!(
            arg(derive_yaw_speed(&xs, &[0.0; 2], 0.1, 1e-4).unwrap_err()),
            "ys"
        );
        assert_eq!(arg(derive_speed(&xs, &[0.0; 3], 0.0).unwrap_err()), "dt");
        assert_eq!(
            arg(derive_speed(&xs, &[0.0; 3], f64::NAN).unwrap_err()),
            "dt"
        );
        assert_eq!(
            arg(derive_speed(&[0.0, f64::NAN, 1.0], &[0.0; 3], 0.1).unwrap_err()),
            "xs"
        );
        assert_eq!(
            arg(derive_yaw_speed(&xs, &[0.0; 3], 0.1, f64::NAN).unwrap_err()),
            "threshold"
        );
        let mut out = [0.0; 2];
        let err = gradient(&xs, &mut out).unwrap_err();
        assert_eq!(err.arg(), "out");
        assert!(err.to_string().contains("T = 3"), "{err}");
        // The checked functions give the unchecked ones' bits.
        let ys = [0.5, -0.25, 2.0];
        assert_eq!(
            derive_speed(&xs, &ys, 0.1).unwrap(),
            derive_speed_unchecked(&xs, &ys, 0.1)
        );
        assert_eq!(
            derive_yaw_speed(&xs, &ys, 0.1, 1e-4).unwrap(),
            derive_yaw_speed_unchecked(&xs, &ys, 0.1, 1e-4)
        );
    }
}
