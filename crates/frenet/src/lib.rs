//! # frenet — candidate ego trajectories on a Frenet lattice along a reference route
//!
//! Pure Rust, no dependencies. The planner's candidate builder: given the AV's reference route (a
//! densely resampled polyline with arc length, heading and curvature), its current Frenet state and
//! C candidate parameter triples (end speed, end lateral offset, duration), it emits the (C, T, 4)
//! world states (x, y, yaw, speed) and each candidate's largest |jerk|. The Python layer
//! (`irpred.planning.lattice`) owns the reference path, the projection of the ego onto it, the
//! parameter grids and the families; this crate is its hot loop.
//!
//! Entry points:
//! - [`build`]: the states and max |jerk| of C candidates;
//! - [`project()`]: arc length and signed lateral offset of world points on the reference (module
//!   [`mod@project`]);
//! - [`Reference`], [`Start`], [`Grid`]: its plain-data inputs; [`FrenetError`]: bad input, naming the
//!   argument and the rule.
//!
//! The profiles (the same as `irpred.planning.lattice`'s module docs):
//! - longitudinal: a quartic in time from (v0, a0) to (v_end, 0) over the candidate's duration, then
//!   constant speed, never below zero; the arc length is its integral on a grid `substeps` times finer
//!   than `dt` (trapezoidal, exact enough for a cubic speed);
//! - lateral: a quintic in **arc length** from the current offset and slope (zero curvature) to the
//!   end offset with zero slope and curvature over the blend distance, then held.
//!
//! Everything along the reference depends on the (end speed, duration) pair only: it is computed
//! once per distinct pair (the `default` lattice has 200 pairs for 1,000 candidates) and each
//! candidate adds its end offset. The operations and their order are those of the NumPy code this
//! replaced, so the results agree with it to the last bits of `atan2`/`pow` (tested from Python).
//!
//! ```
//! use frenet::{Grid, Reference, Start, build};
//! // a straight reference along x, sampled every metre
//! let s: Vec<f64> = (0..200).map(|i| i as f64).collect();
//! let zeros = vec![0.0; s.len()];
//! let reference = Reference { s: &s, x: &s, y: &zeros, heading: &zeros, curvature: &zeros };
//! let start = Start { s0: 0.0, d0: 0.0, speed: 5.0, acceleration: 0.0, slope: 0.0, blend: 7.5 };
//! let grid = Grid { steps: 30, dt: 0.1, substeps: 4 };
//! // one candidate: keep 5 m/s, move 1 m to the left within 2 s
//! let out = build(&reference, &start, &[5.0], &[1.0], &[2.0], &grid, 1).unwrap();
//! let last = &out.states[(30 - 1) * 4..30 * 4];
//! assert!((last[0] - 15.0).abs() < 1e-9 && (last[1] - 1.0).abs() < 1e-12);
//! assert!((last[3] - 5.0).abs() < 1e-12);
//! ```
#![deny(missing_docs)]

pub mod project;
pub use project::{Projection, project};

use std::cmp::Ordering;
use std::f64::consts::PI;
use std::fmt;

/// Bad input: the argument and the rule it broke.
#[derive(Debug, Clone, PartialEq)]
pub struct FrenetError {
    /// The argument's name.
    pub arg: &'static str,
    /// The rule, in words.
    pub rule: String,
}

impl fmt::Display for FrenetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.arg, self.rule)
    }
}

impl std::error::Error for FrenetError {}

fn fail<T>(arg: &'static str, rule: impl Into<String>) -> Result<T, FrenetError> {
    Err(FrenetError {
        arg,
        rule: rule.into(),
    })
}

/// The reference route as tables over its K samples (K >= 2): arc length `s` (strictly increasing),
/// world point (`x`, `y`), `heading` (unwrapped) and `curvature`, linearly interpolated between samples.
#[derive(Debug, Clone, Copy)]
pub struct Reference<'a> {
    /// Arc length \[m\] of each sample.
    pub s: &'a [f64],
    /// World x \[m\].
    pub x: &'a [f64],
    /// World y \[m\].
    pub y: &'a [f64],
    /// Heading \[rad\].
    pub heading: &'a [f64],
    /// Curvature \[1/m\].
    pub curvature: &'a [f64],
}

/// The AV's current Frenet state and the lateral blend.
#[derive(Debug, Clone, Copy)]
pub struct Start {
    /// Arc length of the AV's projection onto the reference \[m\].
    pub s0: f64,
    /// Signed lateral offset, left positive \[m\].
    pub d0: f64,
    /// Progress rate along the reference ds/dt \[m/s\] (the speed times cos(heading error) over the
    /// path's along-track scale): the longitudinal profile's start speed.
    pub speed: f64,
    /// Longitudinal acceleration \[m/s^2\]: the profile's start acceleration.
    pub acceleration: f64,
    /// The lateral quintic's start slope in its own parameter, dd/du = dd/ds x `blend` \[m\].
    pub slope: f64,
    /// Arc length \[m\] over which the lateral quintic reaches its end offset (> 0 and not
    /// subnormal: at least `f64::MIN_POSITIVE`).
    pub blend: f64,
}

/// The time grid: step t of a candidate is the state at (t + 1) `dt`.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    /// T (>= 1).
    pub steps: usize,
    /// Step \[s\] (> 0).
    pub dt: f64,
    /// Integration substeps per step (1 ..= [`MAX_SUBSTEPS`]).
    pub substeps: usize,
}

/// What [`build`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Built {
    /// (C, T, 4) row-major world x, y, yaw (wrapped into [-pi, pi)), speed.
    pub states: Vec<f64>,
    /// (C,) the largest |jerk| [m/s^3] of each candidate's longitudinal profile.
    pub max_jerk: Vec<f64>,
}

/// One step of one (end speed, duration) pair: everything that does not depend on the end offset.
#[derive(Debug, Clone, Copy, Default)]
struct PairStep {
    /// The reference point, sin/cos of its heading, heading and curvature at the pair's arc length.
    px: f64,
    py: f64,
    sin_h: f64,
    cos_h: f64,
    h: f64,
    k: f64,
    /// The progress rate ds/dt.
    sdot: f64,
    /// The lateral quintic's basis at the pair's progress (see [`quintic_basis`]).
    base: f64,
    dbase: f64,
    shape: f64,
    dshape: f64,
    /// Past the blend: the offset is held.
    beyond: bool,
}

/// A float as the messages print it, by riskcore's rule (`riskcore::error::Num`): exponent form
/// where `{:?}` uses one (|v| >= 1e16 or below 1e-4), else `{}`'s. Until session 39 a blend of
/// 1e-320 was printed with 320 decimals.
fn num(v: f64) -> String {
    if v.is_finite() && v != 0.0 && !(1e-4..1e16).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn check_finite(arg: &'static str, values: &[f64]) -> Result<(), FrenetError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(i) => fail(
            arg,
            format!("must be finite (element {i} is {})", num(values[i])),
        ),
        None => Ok(()),
    }
}

/// The reference's tables: at least 2 samples, every table as long as `s` and finite, `s` strictly
/// increasing (what [`build`] and [`project`] both need).
fn check_reference(s: &[f64], tables: &[(&'static str, &[f64])]) -> Result<(), FrenetError> {
    let k = s.len();
    if k < 2 {
        return fail("reference.s", format!("needs at least 2 samples, got {k}"));
    }
    for &(arg, table) in tables {
        if table.len() != k {
            return fail(
                arg,
                format!(
                    "must have the length of reference.s ({k}), got {}",
                    table.len()
                ),
            );
        }
        check_finite(arg, table)?;
    }
    check_finite("reference.s", s)?;
    if let Some(i) = s.windows(2).position(|w| w[1] <= w[0]) {
        return fail(
            "reference.s",
            format!("must be strictly increasing (samples {i} and {})", i + 1),
        );
    }
    Ok(())
}

fn validate(
    reference: &Reference<'_>,
    start: &Start,
    end_speed: &[f64],
    end_offset: &[f64],
    duration: &[f64],
    grid: &Grid,
) -> Result<(), FrenetError> {
    check_reference(
        reference.s,
        &[
            ("reference.x", reference.x),
            ("reference.y", reference.y),
            ("reference.heading", reference.heading),
            ("reference.curvature", reference.curvature),
        ],
    )?;
    let c = end_speed.len();
    for (arg, values) in [("end_offset", end_offset), ("duration", duration)] {
        if values.len() != c {
            return fail(
                arg,
                format!(
                    "must have the length of end_speed ({c}), got {}",
                    values.len()
                ),
            );
        }
    }
    check_finite("end_speed", end_speed)?;
    check_finite("end_offset", end_offset)?;
    check_finite("duration", duration)?;
    if let Some(i) = end_speed.iter().position(|&v| v < 0.0) {
        return fail(
            "end_speed",
            format!("must be >= 0 (element {i} is {})", num(end_speed[i])),
        );
    }
    if let Some(i) = duration.iter().position(|&v| v <= 0.0) {
        return fail(
            "duration",
            format!("must be > 0 (element {i} is {})", num(duration[i])),
        );
    }
    for (arg, v) in [
        ("s0", start.s0),
        ("d0", start.d0),
        ("speed", start.speed),
        ("acceleration", start.acceleration),
        ("slope", start.slope),
    ] {
        if !v.is_finite() {
            return fail(arg, format!("must be finite, got {}", num(v)));
        }
    }
    // Regression (session 38): a subnormal blend (1e-320) passed, 1 / blend was infinite and a standing
    // AV's lateral slope 0 x inf made its states NaN
    if !(start.blend.is_finite() && start.blend >= f64::MIN_POSITIVE) {
        return fail(
            "blend",
            format!(
                "must be a positive finite distance of at least {:e} m, got {}",
                f64::MIN_POSITIVE,
                num(start.blend)
            ),
        );
    }
    if grid.steps == 0 {
        return fail("steps", "must be >= 1");
    }
    if grid.substeps == 0 || grid.substeps > MAX_SUBSTEPS {
        return fail(
            "substeps",
            format!("must lie in 1..={MAX_SUBSTEPS}, got {}", grid.substeps),
        );
    }
    if !(grid.dt.is_finite() && grid.dt > 0.0) {
        return fail(
            "dt",
            format!("must be a positive finite step, got {}", num(grid.dt)),
        );
    }
    // Regression (session 38): a duration of 1e-110 s or 1e160 s overflowed the quartic's coefficients
    // to NaN, the speed's `max(0.0)` turned NaN into 0 and the jerk's `max` ignored it: a candidate
    // keeping 5 m/s was built standing still with max |jerk| 0, without an error
    for (i, (&v_end, &tm)) in end_speed.iter().zip(duration).enumerate() {
        let (c3, c4) = quartic(start.speed, start.acceleration, v_end, tm);
        if !(c3.is_finite() && c4.is_finite()) {
            return fail(
                "duration",
                format!(
                    "element {i} ({tm:?} s, end_speed {v_end:?} m/s from {:?} m/s) gives a speed \
                     profile whose coefficients are not finite numbers",
                    start.speed
                ),
            );
        }
    }
    Ok(())
}

/// The most integration substeps per step [`build`] takes (4 in the planner): the work grows with
/// them, and a count of 10^12 ran for hours, detached from the interpreter.
pub const MAX_SUBSTEPS: usize = 1_024;

/// The cubic and quartic coefficients (c3, c4) of the velocity-keeping profile from (v0, a0) to
/// (v_end, 0) over `tm`: speed(t) = v0 + t (a0 + t (3 c3 + t 4 c4)).
#[inline]
fn quartic(v0: f64, a0: f64, v_end: f64, tm: f64) -> (f64, f64) {
    let delta = v_end - v0 - a0 * tm;
    let c4 = -(delta + a0 * tm / 2.0) / (2.0 * tm.powf(3.0));
    let c3 = (-a0 - 12.0 * c4 * (tm * tm)) / (6.0 * tm);
    (c3, c4)
}

/// A zeroed vector of `n` values, or an error naming `arg` where the allocation fails (a huge
/// candidate count must not abort the process).
fn try_zeroed<T: Clone + Default>(arg: &'static str, n: usize) -> Result<Vec<T>, FrenetError> {
    let mut v = Vec::new();
    if v.try_reserve_exact(n).is_err() {
        return fail(arg, format!("cannot allocate {n} values"));
    }
    v.resize(n, T::default());
    Ok(v)
}

/// The distinct (end speed, duration) pairs sorted by end speed then duration, and each
/// candidate's pair index.
fn unique_pairs(end_speed: &[f64], duration: &[f64]) -> (Vec<(f64, f64)>, Vec<usize>) {
    let key = |i: usize| (end_speed[i], duration[i]);
    let mut order: Vec<usize> = (0..end_speed.len()).collect();
    // finite values (validated): partial_cmp never fails; equal keys keep their order
    order.sort_by(|&a, &b| {
        let (ka, kb) = (key(a), key(b));
        ka.0.partial_cmp(&kb.0)
            .unwrap_or(Ordering::Equal)
            .then(ka.1.partial_cmp(&kb.1).unwrap_or(Ordering::Equal))
    });
    let mut pairs: Vec<(f64, f64)> = Vec::new();
    let mut inverse = vec![0; end_speed.len()];
    for &i in &order {
        if pairs.last() != Some(&key(i)) {
            pairs.push(key(i));
        }
        inverse[i] = pairs.len() - 1;
    }
    (pairs, inverse)
}

/// The lateral quintic on u in [0, 1] with d(0) = d0, d'(0) = slope, d''(0) = 0, d(1) = d1,
/// d'(1) = d''(1) = 0, split as d(u) = base(u) + (d1 - d0 - slope) shape(u) (and the same for
/// dd/du): base = d0 + slope (u + u³ (4 - 7u + 3u²)), shape = u³ (10 - 15u + 6u²), u clipped to
/// [0, 1]. Returns (base, dbase, shape, dshape).
#[inline]
fn quintic_basis(d0: f64, slope: f64, u: f64) -> (f64, f64, f64, f64) {
    let uc = u.clamp(0.0, 1.0);
    let u2 = uc * uc;
    let u3 = u2 * uc;
    let shape = u3 * (10.0 + uc * (-15.0 + uc * 6.0));
    let dshape = u2 * (30.0 + uc * (-60.0 + uc * 30.0));
    let base = d0 + slope * (uc + u3 * (4.0 + uc * (-7.0 + uc * 3.0)));
    let dbase = slope * (1.0 + u2 * (12.0 + uc * (-28.0 + uc * 15.0)));
    (base, dbase, shape, dshape)
}

/// The reference's x, y, heading and curvature at arc length `s`: linear between the samples i and
/// i + 1 around it, as `lo + w (hi - lo)`; before the first sample the first one, and past the last
/// one straight on along its heading (curvature 0).
///
/// Regression (session 32): `s` was clipped at the last sample, so a candidate that outran the
/// reference stood still at its end while its speed column kept the profile's speed (and the risk
/// core rated it valid); merge-v0's 25 m/s candidates ran past the 100 m extension near an episode's
/// end. Within the table nothing changed: at the last sample the extra term is 0.
#[inline]
fn lerp(reference: &Reference<'_>, s: f64) -> [f64; 4] {
    let table = reference.s;
    let k = table.len();
    let end = table[k - 1];
    let past = s - end;
    let s = s.clamp(table[0], end);
    // the last sample at or before s (searchsorted right, minus one), kept off the last sample
    let i = table
        .partition_point(|&v| v <= s)
        .saturating_sub(1)
        .min(k - 2);
    let w = (s - table[i]) / (table[i + 1] - table[i]);
    let at = |v: &[f64]| v[i] + w * (v[i + 1] - v[i]);
    let (x, y, h) = (at(reference.x), at(reference.y), at(reference.heading));
    if past > 0.0 {
        let (sin_h, cos_h) = h.sin_cos();
        return [x + past * cos_h, y + past * sin_h, h, 0.0];
    }
    [x, y, h, at(reference.curvature)]
}

/// The (T,) steps of one pair into `out`; returns the pair's largest |jerk|.
fn fill_pair(
    reference: &Reference<'_>,
    start: &Start,
    (v_end, tm): (f64, f64),
    grid: &Grid,
    out: &mut [PairStep],
) -> f64 {
    let sub = grid.substeps;
    let (v0, a0) = (start.speed, start.acceleration);
    let h_sub = grid.dt / sub as f64;
    // the quartic velocity-keeping profile from (v0, a0) to (v_end, 0) over tm
    let (c3, c4) = quartic(v0, a0, v_end, tm);
    let mut v_prev = v0.max(0.0);
    let mut ds = 0.0;
    let mut max_jerk: f64 = 0.0;
    for (step, row) in out.iter_mut().enumerate() {
        let mut v = 0.0;
        for q in 0..sub {
            let time = ((step * sub + q) as f64 + 1.0) * grid.dt / sub as f64;
            let t = time.min(tm);
            let speed = v0 + t * (a0 + t * (3.0 * c3 + t * (4.0 * c4)));
            // the jerk is 0 past the duration and once the profile has stopped
            let jerk = if time > tm || speed <= 0.0 {
                0.0
            } else {
                6.0 * c3 + 24.0 * c4 * t
            };
            max_jerk = max_jerk.max(jerk.abs());
            v = speed.max(0.0);
            ds += 0.5 * (v + v_prev) * h_sub;
            v_prev = v;
        }
        let [x, y, h, k] = lerp(reference, start.s0 + ds);
        let u = ds / start.blend;
        let (base, dbase, shape, dshape) = quintic_basis(start.d0, start.slope, u);
        let (sin_h, cos_h) = h.sin_cos();
        *row = PairStep {
            px: x,
            py: y,
            sin_h,
            cos_h,
            h,
            k,
            sdot: v,
            base,
            dbase,
            shape,
            dshape,
            beyond: u >= 1.0,
        };
    }
    max_jerk
}

/// `work(first, chunk)` over `items` split into at most `threads` contiguous runs of whole
/// `stride`-sized records (`first`: the run's first record), on scoped OS threads joined before the
/// return (one run on the calling thread when `threads` is 1); the runs' results in order. Each
/// record depends on its index only, so the split changes no bit.
fn split_runs<T: Send, R: Send>(
    items: &mut [T],
    stride: usize,
    threads: usize,
    work: impl Fn(usize, &mut [T]) -> R + Sync,
) -> Vec<R> {
    let n = items.len() / stride.max(1);
    let per = n.div_ceil(threads.max(1)).max(1);
    if threads <= 1 || n <= per {
        return vec![work(0, items)];
    }
    std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> = items
            .chunks_mut(per * stride)
            .enumerate()
            .map(|(run, chunk)| scope.spawn(move || work(run * per, chunk)))
            .collect();
        // a panic in a run is re-raised here (and caught by the binding)
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// The fewest candidates per thread of [`build`]: 1,130 candidates take 2.2-2.3 ms on one core
/// (`examples/build_once.rs`), a second thread gained at most 0.7 ms of that on an idle 2-core
/// machine and made the build slower while both cores were busy (the spawned thread waits for a
/// time slice), so the planner's 1,000-candidate lattice stays on the calling thread and only the
/// 4,000-candidate one splits.
pub const MIN_PER_THREAD: usize = 2_048;

/// `yaw` wrapped into [-pi, pi): by arithmetic (one floor instead of sin, cos and atan2), and where
/// that rounds outside the range (until session 39 the double just below pi came out as
/// -(pi + 1 ulp), 3e16 as -4 and 1.7e308 as -2e292), by fmod's exact remainder shifted once. Every
/// result the floor puts inside the range is kept, bit for bit.
#[inline]
fn wrap_yaw(yaw: f64) -> f64 {
    let w = yaw - (2.0 * PI) * ((yaw + PI) * (0.5 / PI)).floor();
    if (-PI..PI).contains(&w) {
        return w;
    }
    let r = yaw % (2.0 * PI); // exact, in (-2 pi, 2 pi); the shifts below are exact too (Sterbenz)
    if r >= PI {
        r - 2.0 * PI
    } else if r < -PI {
        r + 2.0 * PI
    } else {
        r
    }
}

/// One candidate's (T, 4) states from its pair's steps and its end offset; whether they are all
/// finite (read as they are written, so the check costs no pass of its own).
#[inline]
fn candidate_states(steps: &[PairStep], start: &Start, d_end: f64, out: &mut [f64]) -> bool {
    let r0 = d_end - start.d0 - start.slope;
    let inv_blend = 1.0 / start.blend;
    let mut finite = true;
    for (row, state) in steps.iter().zip(out.chunks_exact_mut(4)) {
        let (d, dd_ds) = if row.beyond {
            (d_end, 0.0)
        } else {
            (
                row.shape * r0 + row.base,
                (row.dshape * r0 + row.dbase) * inv_blend,
            )
        };
        let along = 1.0 - row.k * d;
        let yaw = row.h + dd_ds.atan2(along);
        state[0] = row.px - d * row.sin_h;
        state[1] = row.py + d * row.cos_h;
        state[2] = wrap_yaw(yaw);
        state[3] = row.sdot * along.hypot(dd_ds);
        finite &= state[0].is_finite()
            & state[1].is_finite()
            & state[2].is_finite()
            & state[3].is_finite();
    }
    finite
}

/// The states (C, T, 4) and max |jerk| (C,) of the candidates with these parameters
/// (`end_speed`, `end_offset`, `duration`: C each) from `start` along `reference`.
///
/// Step t is the state at (t + 1) `grid.dt`. The point lies `d` to the left of the reference at the
/// profile's arc length, the yaw is the reference heading plus atan2(dd/ds, 1 - kappa d), the speed
/// the progress rate times hypot(1 - kappa d, dd/ds). `threads` (>= 1) OS threads share the
/// candidates (scoped, joined before the return); the result does not depend on it.
///
/// # Errors
/// [`FrenetError`] naming the argument: tables of different lengths, non-finite values, a negative end
/// speed, a duration that is not positive or whose speed profile has coefficients that are not finite
/// numbers (about 1e-100 s or 1e150 s), a blend that is not a positive normal number, no steps, a
/// substep count outside 1 ..= [`MAX_SUBSTEPS`], `threads` = 0, or more states than the address
/// space holds;
/// `candidates` where finite inputs of extreme magnitude (a `dt` or an end offset near 1e308, a
/// curvature of 1e308, ...) overflow to a state or a max |jerk| that is not finite, naming the first
/// such candidate and its parameters (regression, session 39: such states came back as inf and NaN
/// without an error).
pub fn build(
    reference: &Reference<'_>,
    start: &Start,
    end_speed: &[f64],
    end_offset: &[f64],
    duration: &[f64],
    grid: &Grid,
    threads: usize,
) -> Result<Built, FrenetError> {
    validate(reference, start, end_speed, end_offset, duration, grid)?;
    // Regression (session 39): 0 was taken as 1 without a word, although documented as >= 1 (and
    // riskcore's pools refuse 0 threads)
    if threads == 0 {
        return fail("threads", "must be >= 1 (got 0)");
    }
    let n_steps = grid.steps;
    let too_many = |arg: &'static str| FrenetError {
        arg,
        rule: "too many candidate states for this machine's address space".into(),
    };
    let per_candidate = n_steps.checked_mul(4).ok_or_else(|| too_many("steps"))?;
    let n_values = end_speed
        .len()
        .checked_mul(per_candidate)
        .ok_or_else(|| too_many("end_speed"))?;
    let (pairs, inverse) = unique_pairs(end_speed, duration);
    let threads = threads.clamp(1, end_speed.len().div_ceil(MIN_PER_THREAD).max(1));
    let table_len = pairs
        .len()
        .checked_mul(n_steps)
        .ok_or_else(|| too_many("steps"))?;
    let mut table = try_zeroed::<PairStep>("end_speed", table_len)?;
    let pair_jerk: Vec<f64> = split_runs(&mut table, n_steps, threads, |first, rows| {
        let runs = rows.chunks_exact_mut(n_steps).enumerate();
        runs.map(|(k, row)| fill_pair(reference, start, pairs[first + k], grid, row))
            .collect::<Vec<f64>>()
    })
    .concat();
    let mut states = try_zeroed::<f64>("end_speed", n_values)?;
    let not_finite: Option<usize> = split_runs(&mut states, n_steps * 4, threads, |first, out| {
        let mut bad = None;
        for (k, cand) in out.chunks_exact_mut(n_steps * 4).enumerate() {
            let c = first + k;
            let p = inverse[c];
            let finite = candidate_states(
                &table[p * n_steps..(p + 1) * n_steps],
                start,
                end_offset[c],
                cand,
            );
            if !(finite && pair_jerk[p].is_finite()) && bad.is_none() {
                bad = Some(c);
            }
        }
        bad
    })
    .into_iter()
    .flatten()
    .next();
    if let Some(c) = not_finite {
        return fail(
            "candidates",
            format!(
                "candidate {c} (end_speed {:?} m/s, end_offset {:?} m, duration {:?} s) overflows \
                 to a state or max |jerk| that is not finite: the magnitudes of the start, the \
                 reference, the grid or these parameters are too large",
                end_speed[c], end_offset[c], duration[c]
            ),
        );
    }
    let max_jerk = inverse.iter().map(|&p| pair_jerk[p]).collect();
    Ok(Built { states, max_jerk })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize) -> (Vec<f64>, Vec<f64>) {
        ((0..n).map(|i| i as f64 * 0.5).collect(), vec![0.0; n])
    }

    /// The straight reference along the x axis of [`straight`]'s arc lengths and zeros.
    fn along_x<'a>(s: &'a [f64], z: &'a [f64]) -> Reference<'a> {
        Reference {
            s,
            x: s,
            y: z,
            heading: z,
            curvature: z,
        }
    }

    fn start(speed: f64) -> Start {
        Start {
            s0: 0.0,
            d0: 0.0,
            speed,
            acceleration: 0.0,
            slope: 0.0,
            blend: 5.0,
        }
    }

    const GRID: Grid = Grid {
        steps: 50,
        dt: 0.1,
        substeps: 4,
    };

    #[test]
    fn end_speed_and_offset_are_reached_and_held() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        let out = build(
            &r,
            &start(6.0),
            &[2.0, 10.0],
            &[-1.0, 0.5],
            &[2.0, 3.0],
            &GRID,
            1,
        )
        .unwrap();
        for (c, (v, d)) in [(2.0, -1.0), (10.0, 0.5)].into_iter().enumerate() {
            let last = &out.states[(c * 50 + 49) * 4..(c * 50 + 50) * 4];
            assert!((last[3] - v).abs() < 1e-9, "speed {} vs {v}", last[3]);
            assert!((last[1] - d).abs() < 1e-12, "offset {} vs {d}", last[1]);
            assert!(last[2].abs() < 1e-12);
        }
        // the longitudinal position integrates the speed: x increases monotonically
        for c in 0..2 {
            for t in 1..50 {
                assert!(out.states[(c * 50 + t) * 4] >= out.states[(c * 50 + t - 1) * 4]);
            }
        }
    }

    #[test]
    fn regression_a_candidate_past_the_reference_end_keeps_moving() {
        // Session 32: lerp clipped s at the last sample, so this candidate stood still at x = 19.5
        // for its last 3 s while its speed column said 10 m/s
        let (s_short, z_short) = straight(40); // 19.5 m
        let (s_long, z_long) = straight(400);
        let short = along_x(&s_short, &z_short);
        let long = along_x(&s_long, &z_long);
        let args = (&[10.0][..], &[0.5][..], &[3.0][..]);
        let a = build(&short, &start(10.0), args.0, args.1, args.2, &GRID, 1).unwrap();
        let b = build(&long, &start(10.0), args.0, args.1, args.2, &GRID, 1).unwrap();
        for t in 0..50 {
            let (p, q) = (&a.states[t * 4..t * 4 + 4], &b.states[t * 4..t * 4 + 4]);
            for i in 0..4 {
                assert!(
                    (p[i] - q[i]).abs() < 1e-9,
                    "step {t} column {i}: {} vs {}",
                    p[i],
                    q[i]
                );
            }
        }
        assert!((a.states[49 * 4] - 50.0).abs() < 1e-9);
    }

    #[test]
    fn a_braking_candidate_stops_and_stays_stopped_with_zero_jerk_after() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        let out = build(&r, &start(8.0), &[0.0], &[0.0], &[1.0], &GRID, 1).unwrap();
        let speeds: Vec<f64> = out.states.chunks_exact(4).map(|st| st[3]).collect();
        assert!(speeds.iter().all(|&v| v >= 0.0));
        assert!(speeds[20..].iter().all(|&v| v == 0.0));
        // quartic from (8, 0) to (0, 0) in 1 s: jerk = -48 + 96 t, largest in magnitude at the
        // first sample of the fine grid (t = 0.025 s)
        assert!((out.max_jerk[0] - 45.6).abs() < 1e-9, "{}", out.max_jerk[0]);
    }

    #[test]
    fn candidates_sharing_a_pair_differ_only_laterally() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        let out = build(
            &r,
            &start(5.0),
            &[5.0, 5.0],
            &[1.0, -1.0],
            &[2.0, 2.0],
            &GRID,
            1,
        )
        .unwrap();
        assert_eq!(out.max_jerk[0], out.max_jerk[1]);
        for t in 0..50 {
            let (a, b) = (
                &out.states[t * 4..t * 4 + 4],
                &out.states[(50 + t) * 4..(50 + t) * 4 + 4],
            );
            assert_eq!(a[0], b[0]);
            assert_eq!(a[1], -b[1]);
            assert_eq!(a[2], -b[2]);
        }
    }

    #[test]
    fn a_circle_is_followed_at_its_radius() {
        // a left circle of radius 20 m, the candidate 1 m inside it: every point 19 m from the centre
        let n = 600;
        let s: Vec<f64> = (0..n).map(|i| i as f64 * 0.2).collect();
        let x: Vec<f64> = s.iter().map(|&v| 20.0 * (v / 20.0).sin()).collect();
        let y: Vec<f64> = s.iter().map(|&v| 20.0 - 20.0 * (v / 20.0).cos()).collect();
        let h: Vec<f64> = s.iter().map(|&v| v / 20.0).collect();
        let k = vec![0.05; n];
        let r = Reference {
            s: &s,
            x: &x,
            y: &y,
            heading: &h,
            curvature: &k,
        };
        let st = Start {
            s0: 0.0,
            d0: 1.0,
            speed: 5.0,
            acceleration: 0.0,
            slope: 0.0,
            blend: 5.0,
        };
        let out = build(&r, &st, &[5.0], &[1.0], &[1.0], &GRID, 1).unwrap();
        for p in out.states.chunks_exact(4) {
            assert!((p[0].hypot(p[1] - 20.0) - 19.0).abs() < 1e-3);
            // inside the curve the speed is the progress rate times (1 - kappa d) = 0.95
            assert!((p[3] - 5.0 * 0.95).abs() < 1e-3, "{}", p[3]);
        }
    }

    #[test]
    fn bad_input_names_the_argument() {
        let (s, z) = straight(10);
        let r = along_x(&s, &z);
        let err = |e: Result<Built, FrenetError>| e.unwrap_err().arg;
        assert_eq!(
            err(build(
                &r,
                &start(1.0),
                &[1.0],
                &[0.0, 1.0],
                &[1.0],
                &GRID,
                1
            )),
            "end_offset"
        );
        assert_eq!(
            err(build(&r, &start(1.0), &[-1.0], &[0.0], &[1.0], &GRID, 1)),
            "end_speed"
        );
        assert_eq!(
            err(build(&r, &start(1.0), &[1.0], &[0.0], &[0.0], &GRID, 1)),
            "duration"
        );
        assert_eq!(
            err(build(
                &r,
                &start(f64::NAN),
                &[1.0],
                &[0.0],
                &[1.0],
                &GRID,
                1
            )),
            "speed"
        );
        let st = Start {
            blend: 0.0,
            ..start(1.0)
        };
        assert_eq!(
            err(build(&r, &st, &[1.0], &[0.0], &[1.0], &GRID, 1)),
            "blend"
        );
        let back: Vec<f64> = s.iter().rev().copied().collect();
        let rb = Reference { s: &back, ..r };
        assert_eq!(
            err(build(&rb, &start(1.0), &[1.0], &[0.0], &[1.0], &GRID, 1)),
            "reference.s"
        );
        let short = Reference { x: &s[..5], ..r };
        assert_eq!(
            err(build(&short, &start(1.0), &[1.0], &[0.0], &[1.0], &GRID, 1)),
            "reference.x"
        );
        let g = Grid { steps: 0, ..GRID };
        assert_eq!(
            err(build(&r, &start(1.0), &[1.0], &[0.0], &[1.0], &g, 1)),
            "steps"
        );
    }

    /// Regression (session 39): `threads = 0` was taken as 1 without a word, although documented as
    /// >= 1; now an error naming the argument.
    #[test]
    fn session_39_zero_threads_is_an_error() {
        let (s, z) = straight(10);
        let r = along_x(&s, &z);
        let e = build(&r, &start(1.0), &[1.0], &[0.0], &[1.0], &GRID, 0).unwrap_err();
        assert_eq!(
            (e.arg, e.rule.as_str()),
            ("threads", "must be >= 1 (got 0)")
        );
    }

    #[test]
    fn the_thread_count_never_changes_a_bit() {
        let (s, z) = straight(400);
        let k: Vec<f64> = s.iter().map(|v| 0.01 * (v / 30.0).sin()).collect();
        let r = Reference {
            s: &s,
            x: &s,
            y: &z,
            heading: &z,
            curvature: &k,
        };
        let n = 3 * MIN_PER_THREAD + 17; // up to four runs
        let v: Vec<f64> = (0..n).map(|i| (i % 25) as f64 * 0.5).collect();
        let d: Vec<f64> = (0..n).map(|i| (i % 7) as f64 * 0.3 - 0.9).collect();
        let t: Vec<f64> = (0..n).map(|i| 1.0 + (i % 8) as f64 * 0.5).collect();
        let st = Start {
            d0: 0.4,
            slope: 0.3,
            ..start(7.0)
        };
        let one = build(&r, &st, &v, &d, &t, &GRID, 1).unwrap();
        for threads in [2, 3, 8, 64] {
            assert_eq!(build(&r, &st, &v, &d, &t, &GRID, threads).unwrap(), one);
        }
    }

    #[test]
    fn no_candidates_give_empty_outputs() {
        let (s, z) = straight(10);
        let r = along_x(&s, &z);
        let out = build(&r, &start(1.0), &[], &[], &[], &GRID, 1).unwrap();
        assert!(out.states.is_empty() && out.max_jerk.is_empty());
    }

    /// Regression (session 38): durations of 1e-110 s and 1e160 s overflowed the profile's
    /// coefficients to NaN, which `max(0.0)` made a standing candidate with max |jerk| 0 (a car
    /// keeping 5 m/s stood still); a subnormal blend made a standing AV's states NaN; a substep count
    /// of 10^12 ran for hours. Each is now an error naming the argument, and the limits themselves
    /// still build.
    #[test]
    fn regression_session_38_inputs_whose_profile_is_not_finite_are_errors() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        for tm in [1e-110, 1e-300, 1e160, 1e300] {
            let err = build(
                &r,
                &start(5.0),
                &[5.0, 5.0],
                &[0.0; 2],
                &[1.0, tm],
                &GRID,
                1,
            )
            .unwrap_err();
            assert_eq!(err.arg, "duration", "{tm}: {err}");
            assert!(err.rule.contains("element 1"), "{err}");
        }
        for tm in [1e-3, 1e3] {
            let out = build(&r, &start(5.0), &[5.0], &[0.0], &[tm], &GRID, 1).unwrap();
            assert!(out.states.iter().all(|v| v.is_finite()), "{tm}");
            assert!((out.states[49 * 4 + 3] - 5.0).abs() < 1e-9, "{tm}");
        }
        let tiny = Start {
            blend: 1e-320,
            ..start(0.0)
        };
        let err = build(&r, &tiny, &[0.0], &[1.0], &[2.0], &GRID, 1).unwrap_err();
        assert_eq!(err.arg, "blend", "{err}");
        let smallest = Start {
            blend: f64::MIN_POSITIVE,
            ..start(0.0)
        };
        let out = build(&r, &smallest, &[0.0], &[1.0], &[2.0], &GRID, 1).unwrap();
        assert!(out.states.iter().all(|v| v.is_finite()));
        for substeps in [MAX_SUBSTEPS + 1, 1_000_000_000_000] {
            let grid = Grid { substeps, ..GRID };
            let err = build(&r, &start(5.0), &[5.0], &[0.0], &[2.0], &grid, 1).unwrap_err();
            assert_eq!(err.arg, "substeps", "{err}");
        }
        let grid = Grid {
            substeps: MAX_SUBSTEPS,
            steps: 2,
            ..GRID
        };
        assert!(build(&r, &start(5.0), &[5.0], &[0.0], &[2.0], &grid, 1).is_ok());
    }

    /// Regression (session 39): finite inputs of extreme magnitude overflowed inside the build and
    /// came back as inf and NaN states (a dt of 1e308 s: x inf and y NaN at every step; an end
    /// offset of 1e308 m: an infinite speed) without an error. Each is now an error naming the
    /// first such candidate; the other candidates of the same call do not hide it, and the thread
    /// count does not change which one is named.
    #[test]
    fn session_39_states_that_overflow_are_an_error() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        let huge_k = vec![1e308; s.len()];
        let curved = Reference {
            curvature: &huge_k,
            ..r
        };
        let n = 3 * MIN_PER_THREAD;
        let mut offsets = vec![0.5; n];
        offsets[n - 7] = 1e308;
        let (v, t) = (vec![5.0; n], vec![2.0; n]);
        for threads in [1, 4] {
            let err = build(&r, &start(5.0), &v, &offsets, &t, &GRID, threads).unwrap_err();
            assert_eq!(err.arg, "candidates", "{err}");
            assert!(err.rule.contains(&format!("candidate {}", n - 7)), "{err}");
        }
        let cases: [(&Reference<'_>, Start, Grid); 3] = [
            (&r, start(5.0), Grid { dt: 1e308, ..GRID }),
            (&curved, start(5.0), GRID),
            (
                &r,
                Start {
                    d0: 1e308,
                    ..start(5.0)
                },
                GRID,
            ),
        ];
        for (reference, st, grid) in cases {
            let err = build(reference, &st, &[5.0], &[1.0], &[2.0], &grid, 1).unwrap_err();
            assert_eq!(err.arg, "candidates", "{err}");
            assert!(err.rule.contains("candidate 0"), "{err}");
        }
    }

    /// Regression (session 37): `steps` near 2^62 wrapped `steps * 4` around, and the build
    /// panicked inside a chunking call instead of refusing the size.
    #[test]
    fn regression_a_step_count_beyond_the_address_space_is_an_error() {
        let (s, z) = straight(400);
        let r = along_x(&s, &z);
        for steps in [1usize << 62, (1 << 62) + 1, usize::MAX] {
            let grid = Grid { steps, ..GRID };
            let err = build(&r, &start(1.0), &[2.0], &[0.0], &[2.0], &grid, 1).unwrap_err();
            assert!(err.arg == "steps" || err.arg == "end_speed", "{err:?}");
        }
    }

    /// The old arithmetic wrap, kept to check that the new one changes only its out-of-range results.
    fn floor_wrap(yaw: f64) -> f64 {
        yaw - (2.0 * PI) * ((yaw + PI) * (0.5 / PI)).floor()
    }

    /// Regression (session 39): the floor wrap mapped the double just below pi to -(pi + 1 ulp) and
    /// large yaws (3e16, 1.7e308) far outside [-pi, pi); every finite yaw now lands inside, and every
    /// result the floor put inside is unchanged, bit for bit (a million random yaws of every scale).
    #[test]
    fn regression_session_39_the_yaw_wrap_stays_in_its_half_open_range() {
        let below_pi = f64::from_bits(PI.to_bits() - 1);
        assert_eq!(floor_wrap(below_pi), -f64::from_bits(PI.to_bits() + 1));
        assert_eq!(wrap_yaw(below_pi), below_pi);
        assert_eq!(wrap_yaw(PI), -PI);
        assert_eq!(wrap_yaw(-PI), -PI);
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            state
        };
        let (mut changed, mut total) = (0usize, 0usize);
        let mut check = |yaw: f64| {
            let (old, new) = (floor_wrap(yaw), wrap_yaw(yaw));
            assert!((-PI..PI).contains(&new), "{yaw:e} -> {new:e}");
            if (-PI..PI).contains(&old) {
                assert_eq!(new.to_bits(), old.to_bits(), "{yaw:e}");
            } else {
                changed += 1;
            }
            total += 1;
        };
        for i in 0..1_000_000u64 {
            let u = (next() >> 11) as f64 / (1u64 << 53) as f64;
            let sign = if next() & 1 == 0 { 1.0 } else { -1.0 };
            // uniform in [-20, 20] (the yaws a build makes) and log-uniform up to f64::MAX
            let yaw = if i % 2 == 0 {
                40.0 * u - 20.0
            } else {
                sign * 10f64.powf(-300.0 + 608.0 * u).min(f64::MAX)
            };
            check(yaw);
        }
        for k in -50..=50 {
            let edge = f64::from(2 * k + 1) * PI;
            for bits in [edge.to_bits() - 1, edge.to_bits(), edge.to_bits() + 1] {
                check(f64::from_bits(bits));
            }
        }
        for v in [
            f64::MAX,
            -f64::MAX,
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            0.0,
            -0.0,
        ] {
            check(v);
        }
        assert!(changed > 0 && changed < total / 10, "{changed} of {total}");
    }
}
