//! Collision probability P(c, j, m, t) of the ego footprint and one agent (spec section 2).
//!
//! Entry points:
//! - [`AgentStep::new`]: everything about one agent at one (mode, step) that does not depend on the
//!   candidate (the three agent points, the covariance after the zero fallback, its largest
//!   eigenvalue, the coarse gate radius). Built once per scoring call.
//! - [`EgoStep`] and [`Footprint`]: the ego at one step.
//! - [`Gate`]: the exact-gating thresholds of one call.
//! - [`probability`]: P for one (ego step, agent step) in the configured mode.
//! - [`point_bound`]: the centre-line gating bound, public so that it can be property-tested.
//! - [`paper_bound`]: the branch and bound's upper bound on P (half-plane and density bounds).
//! - [`paper_proves_gate`]: the branch and bound's proof that P >= `gate_probability` (a lower
//!   bound from one grid cell's least density, no integral).
//! - [`Prepared`]: one (ego step, agent step) after the gates, from which the bound, the proof
//!   and the exact P are computed (the branch and bound prepares each live step once).
//! - [`BoundInputs`] and [`PointBound`]: the bound per kept point before its exponentials, so that
//!   the branch and bound can finish a whole track's points in full vector lanes
//!   ([`Prepared::bound`] finishes one step's with the same rule and the same bits).
//!
//! # Exact gating
//! For an agent point p with covariance Σ and the ego rectangle centred at e, let w = e - p,
//! D = |w| and u = w / D. Every point x of the rectangle satisfies u·(x - p) >= D - h(u), where
//! h(u) = (l/2)|u·a| + (w/2)|u·b| is the rectangle's support in direction u (a, b its axes). So the
//! rectangle lies in a half-plane whose Gaussian mass is Φ(-(D - h(u)) / σ_u) with σ_u² = uᵀΣu:
//!
//! P_point <= Φ(-(D - h(u)) / σ_u)   when D > h(u).
//!
//! The same holds for any unit direction u with |u·w| in place of D; the gate takes the best of five
//! (the centre line, the ego's two axes, the covariance's two principal axes; `fine_gate`). A point
//! is skipped when the bound is below the per-point threshold (compared as squared separations, no
//! square root). The combined error of the skipped points is below `gate_probability` (see [`Gate`]). A coarse test on the agent centre,
//! |mu - e| > r + L/2 + z sqrt(λ_max) with r the footprint's circumradius, skips all three points at
//! once (it implies the fine test for each point because h(u) <= r and σ_u² <= λ_max).

use std::f64::consts::PI;

use crate::bvn::{
    RHO_SERIES, SERIES_TOLERANCE, SeriesElement, StdBvn, bvn_rectangle, norm_upper_quantile,
    tetrachoric_rectangles,
};
use crate::config::{Combine, ProbabilityMode, RiskConfig};
use crate::fastmath::{max_num, min_num};

/// The ego at one step of one candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoStep {
    /// Centre x (m).
    pub x: f64,
    /// Centre y (m).
    pub y: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// cos(yaw).
    pub cos: f64,
    /// sin(yaw).
    pub sin: f64,
    /// Speed along the heading (m/s).
    pub speed: f64,
}

impl EgoStep {
    /// An ego state.
    pub fn new(x: f64, y: f64, yaw: f64, speed: f64) -> Self {
        let (sin, cos) = yaw.sin_cos();
        EgoStep {
            x,
            y,
            yaw,
            cos,
            sin,
            speed,
        }
    }

    /// The velocity vector.
    pub fn velocity(&self) -> [f64; 2] {
        [self.speed * self.cos, self.speed * self.sin]
    }
}

/// The ego rectangle's half extents and circumradius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    /// Half length (m).
    pub half_length: f64,
    /// Half width (m).
    pub half_width: f64,
    /// Radius of the smallest disc around the centre containing the footprint (m).
    pub radius: f64,
}

impl Footprint {
    /// The footprint of a `length` x `width` ego in the given probability mode: the full rectangle in
    /// `Paper` mode; in `Etp` mode the radius covers the union of the three (l/3) x w boxes at 0 and
    /// ±l/3 along the heading, whatever their world-axis orientation.
    pub fn new(length: f64, width: f64, mode: ProbabilityMode) -> Self {
        let (hl, hw) = (0.5 * length, 0.5 * width);
        let radius = match mode {
            ProbabilityMode::Paper => hl.hypot(hw),
            ProbabilityMode::Etp => length / 3.0 + (length / 6.0).hypot(hw),
        };
        Footprint {
            half_length: hl,
            half_width: hw,
            radius,
        }
    }
}

/// The exact-gating thresholds of one scoring call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    /// z with Φ(-z) = the per-point threshold.
    pub z: f64,
    /// z².
    pub z2: f64,
    /// The total probability that gating may drop for one (c, j, m, t).
    pub gate_probability: f64,
    /// ln of what one kept point's rectangle must hold to prove P >= `gate_probability` on its own
    /// ([`paper_proves_gate`]): 3 g for `Mean` (P is the mean of three points), g for `Sum`, then
    /// raised by an absolute 1e-12 and a relative 1e-6 so that the proof survives the kernels'
    /// truncation and every rounding.
    pub log_proof_need: f64,
}

impl Gate {
    /// The per-point threshold that keeps the total error of one P below `gate_probability`:
    /// `gate_probability` for `Paper`+`Mean` (P is the mean of three points), a third of it for
    /// `Paper`+`Sum`, and a third for `Etp` (each point's term is the sum of three boxes, each bounded
    /// by the bound of the boxes' union, averaged over three points).
    pub fn new(config: &RiskConfig) -> Self {
        let g = config.gate_probability;
        let per_point = match (config.probability_mode, config.combine) {
            (ProbabilityMode::Paper, Combine::Mean) => g,
            (ProbabilityMode::Paper, Combine::Sum) => g / 3.0,
            (ProbabilityMode::Etp, _) => g / 3.0,
        };
        let z = norm_upper_quantile(per_point);
        let need = match config.combine {
            Combine::Mean => 3.0 * g,
            Combine::Sum => g,
        };
        Gate {
            z,
            z2: z * z,
            gate_probability: g,
            log_proof_need: ((need + 1e-12) / (1.0 - 1e-6)).ln(),
        }
    }
}

/// One agent at one (mode, step): everything the candidate loop needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentStep {
    /// Predicted centre (m).
    pub mean: [f64; 2],
    /// Centre, front and rear points: mu, mu ± (L/2)(cos ψ, sin ψ).
    pub points: [[f64; 2]; 3],
    /// Covariance [xx, xy, yy] after the zero fallback (xy symmetrised).
    pub cov: [f64; 3],
    /// Heading ψ (rad).
    pub yaw: f64,
    /// (cos ψ, sin ψ).
    pub heading: [f64; 2],
    /// Velocity vector (m/s).
    pub velocity: [f64; 2],
    /// Squared coarse gate radius: beyond it every point is gated.
    pub gate_radius2: f64,
    /// The footprint's area over 2π √det Σ (+inf for a singular Σ): times
    /// e^(-d²/(2 λ_max)) it bounds a point's probability (see [`paper_bound`]).
    pub density_scale: f64,
    /// ln `density_scale` (NaN for a singular Σ: no lower bound is proven then).
    pub log_density_scale: f64,
    /// 1 / (2 λ_max) (+inf when λ_max = 0).
    pub inv_two_lambda_max: f64,
    /// The covariance's principal axes (unit vectors, world frame) ...
    pub axes: [[f64; 2]; 2],
    /// ... and the variances along them ...
    pub axis_var: [f64; 2],
    /// ... and their reciprocals (+inf for a zero variance).
    pub inv_axis_var: [f64; 2],
    /// Coarse slabs along the principal axes, [v x, v y, half width]: an ego centre e with
    /// |v·(e - mu)| > half width has every point gated (`Paper` mode; +inf in `Etp` mode).
    pub slabs: [[f64; 3]; 2],
}

impl AgentStep {
    /// Build the step. `cov` is the validated (symmetric PSD) covariance; an exactly zero one is
    /// replaced by `fallback` I. `length` is the length that places the front/rear points (the true
    /// length in `Paper` mode, the margin-inflated one in `Etp` mode).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        mean: [f64; 2],
        yaw: f64,
        speed: f64,
        cov: [[f64; 2]; 2],
        length: f64,
        fallback: f64,
        footprint: &Footprint,
        gate: &Gate,
        etp_gate_m: Option<f64>,
    ) -> Self {
        let is_zero = cov[0][0] == 0.0 && cov[1][1] == 0.0 && cov[0][1] == 0.0 && cov[1][0] == 0.0;
        let c = if is_zero {
            [fallback, 0.0, fallback]
        } else {
            [
                cov[0][0].max(0.0),
                0.5 * (cov[0][1] + cov[1][0]),
                cov[1][1].max(0.0),
            ]
        };
        let (s, co) = yaw.sin_cos();
        let half = 0.5 * length;
        let points = [
            mean,
            [mean[0] + half * co, mean[1] + half * s],
            [mean[0] - half * co, mean[1] - half * s],
        ];
        let lambda_max = largest_eigenvalue(c);
        let mut radius = footprint.radius + half + gate.z * lambda_max.sqrt();
        if let Some(g) = etp_gate_m {
            // The 5 m centre gate: all points farther than g from the ego centre.
            radius = radius.min(g + half);
        }
        // Principal axes: θ = atan2(2 xy, xx - yy) / 2 (any pair for an isotropic Σ).
        let (st, ct) = (0.5 * (2.0 * c[1]).atan2(c[0] - c[2])).sin_cos();
        let axes = [[ct, st], [-st, ct]];
        let along = |v: [f64; 2]| {
            (c[0] * v[0] * v[0] + 2.0 * c[1] * v[0] * v[1] + c[2] * v[1] * v[1]).max(0.0)
        };
        let axis_var = [along(axes[0]), along(axes[1])];
        // Each point p = mu ± (L/2) heading lies within (L/2)|v·heading| of mu along v, and the
        // ego footprint within its circumradius of e: a gap beyond z σ_v gates all three.
        let slabs = [0, 1].map(|k| {
            let v = axes[k];
            let width = if etp_gate_m.is_some() {
                f64::INFINITY
            } else {
                footprint.radius + half * (v[0] * co + v[1] * s).abs() + gate.z * axis_var[k].sqrt()
            };
            [v[0], v[1], width]
        });
        let det = c[0] * c[2] - c[1] * c[1];
        let area = 4.0 * footprint.half_length * footprint.half_width;
        let density_scale = if det > 0.0 {
            area / (2.0 * PI * det.sqrt())
        } else {
            f64::INFINITY
        };
        let log_density_scale = if density_scale.is_finite() {
            density_scale.ln()
        } else {
            f64::NAN
        };
        let inv_two_lambda_max = if lambda_max > 0.0 {
            0.5 / lambda_max
        } else {
            f64::INFINITY
        };
        AgentStep {
            mean,
            points,
            cov: c,
            yaw,
            heading: [co, s],
            velocity: [speed * co, speed * s],
            gate_radius2: radius * radius,
            density_scale,
            log_density_scale,
            inv_two_lambda_max,
            axes,
            axis_var,
            inv_axis_var: axis_var.map(reciprocal),
            slabs,
        }
    }

    /// Whether the coarse tests already prove P below the gate for an ego centred at (x, y): the disc
    /// of the module docs, and the two slabs along the covariance's principal axes.
    #[inline(always)]
    pub fn coarse_gated(&self, x: f64, y: f64) -> bool {
        let dx = self.mean[0] - x;
        let dy = self.mean[1] - y;
        let beyond = |sl: &[f64; 3]| (sl[0] * dx + sl[1] * dy).abs() > sl[2];
        dx * dx + dy * dy > self.gate_radius2 || beyond(&self.slabs[0]) || beyond(&self.slabs[1])
    }
}

/// Largest eigenvalue of the symmetric 2x2 [xx, xy, yy].
#[inline]
pub fn largest_eigenvalue(c: [f64; 3]) -> f64 {
    let half_tr = 0.5 * (c[0] + c[2]);
    let half_diff = 0.5 * (c[0] - c[2]);
    half_tr + half_diff.hypot(c[1])
}

/// The half-plane bound Φ(-(D - h)/σ_u) on one point's probability (1 when D <= h), for the ego
/// rectangle of `footprint` at `ego` and an agent point `p` with covariance `cov` ([xx, xy, yy]).
/// Exposed for tests; the hot path uses the square-root-free threshold form of [`probability`].
pub fn point_bound(ego: &EgoStep, footprint: &Footprint, p: [f64; 2], cov: [f64; 3]) -> f64 {
    let w = [ego.x - p[0], ego.y - p[1]];
    let d2 = w[0] * w[0] + w[1] * w[1];
    let along = (w[0] * ego.cos + w[1] * ego.sin).abs();
    let across = (-w[0] * ego.sin + w[1] * ego.cos).abs();
    let hd = footprint.half_length * along + footprint.half_width * across; // h(u) D
    let margin = d2 - hd; // D (D - h)
    if margin <= 0.0 {
        return 1.0;
    }
    let q = cov[0] * w[0] * w[0] + 2.0 * cov[1] * w[0] * w[1] + cov[2] * w[1] * w[1]; // σ_u² D²
    if q <= 0.0 {
        return 0.0;
    }
    crate::bvn::norm_cdf(-margin / q.sqrt())
}

/// 1/√(2π).
const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;

/// A cheap upper bound on Φ(-x) for x >= 0 (no erfc): φ(x) times Boyd's (1959) upper bound on
/// Mills' ratio, R(x) < π / (√((π-2)² x² + 2π) + 2x) (at most 0.92 % above R, exact at 0),
/// inflated by 1e-9 relative to absorb the rounding of this formula and of the quadrature it
/// bounds (both below 1e-14 relative); never below `f64::MIN_POSITIVE`.
#[inline(always)]
pub fn tail_bound(x: f64) -> f64 {
    tail_bound_from(x, crate::fastmath::exp(-0.5 * x * x))
}

/// [`tail_bound`] given its exponential e = e^(-x²/2).
#[inline(always)]
pub(crate) fn tail_bound_from(x: f64, e: f64) -> f64 {
    let r = PI / (((PI - 2.0) * (PI - 2.0) * x * x + 2.0 * PI).sqrt() + 2.0 * x);
    // exp underflows to 0 beyond x = 37.6, where Φ(-x) < 4e-310 < f64::MIN_POSITIVE.
    (e * INV_SQRT_2PI * r * (1.0 + 1e-9)).max(f64::MIN_POSITIVE)
}

/// [`tail_bound`] of four values, lane by lane (the exponentials by [`crate::fastmath::exp4_exact`],
/// [`crate::fastmath::exp`]'s bits): the same operations, so the same bits.
#[inline(always)]
fn tail_bound4(x: [f64; 4]) -> [f64; 4] {
    let mut arg = [0.0; 4];
    for l in 0..4 {
        arg[l] = -0.5 * x[l] * x[l];
    }
    let e = crate::fastmath::exp4_exact(arg);
    let mut out = [0.0; 4];
    for l in 0..4 {
        out[l] = tail_bound_from(x[l], e[l]);
    }
    out
}

/// The agent covariance [xx, xy, yy] rotated into the ego frame (R^T Sigma R with R the ego heading):
/// (var along the ego heading, var across it, their covariance). One place, so every bound and the
/// exact integral see bit-identical numbers.
#[inline(always)]
fn cov_in_ego_frame(ego: &EgoStep, cov: [f64; 3]) -> (f64, f64, f64) {
    let (c, s) = (ego.cos, ego.sin);
    let [xx, xy, yy] = cov;
    let ex = c * c * xx + 2.0 * c * s * xy + s * s * yy;
    let ey = s * s * xx - 2.0 * c * s * xy + c * c * yy;
    let exy = c * s * (yy - xx) + (c * c - s * s) * xy;
    (ex, ey, exy)
}

/// z² = m² / σ² of one half-plane bound (m the gap between the rectangle and the point along the
/// direction, σ² the point's variance along it, given as `inv_var` = 1 / σ², +inf for σ² = 0), 0 when
/// the half-plane does not separate them. Reciprocals, not divisions: the variances along the ego's
/// and the covariance's axes are shared by the three points and by every candidate.
#[inline(always)]
fn separation2(m: f64, inv_var: f64) -> f64 {
    if m <= 0.0 { 0.0 } else { m * m * inv_var }
}

/// 1 / v, +inf for v <= 0 (a zero variance separates any positive gap by infinitely many σ).
#[inline(always)]
fn reciprocal(v: f64) -> f64 {
    if v > 0.0 { 1.0 / v } else { f64::INFINITY }
}

/// The fine gate, in one place so that the exact integral and every bound keep exactly the same
/// points: `None` when the point is provably below the gate, else its offset (dx, dy) from the ego
/// centre in the ego frame and the largest standardised separation z² of the half-plane bounds (0
/// when no half-plane separates the point from the rectangle). For any unit direction u the
/// rectangle lies in the half-plane u·x >= u·w - h(u) (w the point's offset, h the support), whose
/// mass is Φ(-(|u·w| - h(u)) / σ_u): the module docs' bound for u along w, here also for u along
/// the ego's two axes (the marginal intervals) and the covariance's two principal axes, keeping the
/// largest separation (the least bound). An anisotropic Σ beside the ego is separated along its
/// minor axis by many more standard deviations than along the centre line.
#[inline(always)]
fn fine_gate(
    ego: &EgoStep,
    fp: &Footprint,
    gate: &Gate,
    frame: &EgoFrame,
    a: &AgentStep,
    p: &[f64; 2],
) -> Option<(f64, f64, f64)> {
    let (c, s) = (ego.cos, ego.sin);
    let (ex, ey, exy) = frame.cov;
    let wx = p[0] - ego.x;
    let wy = p[1] - ego.y;
    let dx = c * wx + s * wy;
    let dy = -s * wx + c * wy;
    let (hl, hw) = (fp.half_length, fp.half_width);
    // The five separations in order of cost, leaving as soon as one gates the point: the ego's axes
    // first (two products; of the points the coarse gate lets through and the fine gate gates on the
    // recorded planning cycles, they alone gate 81-98 %), then the covariance's principal axes,
    // then the centre line (a division). A kept point gets the maximum of all five, as before
    // (max is exact, so the order does not change its bits). The maxima are `max_num` from 0, a
    // compare and a blend fewer each than `f64::max`: a separation is >= 0 or NaN (0 · inf for a
    // zero variance and a gap whose square underflows, or overflowing coordinates), and
    // `max_num(z2, NaN)` keeps z2 as `f64::max` does, so the result is the same unless all five
    // are NaN (then 0, where it was NaN).
    let mut z2 = max_num(
        max_num(0.0, separation2(dx.abs() - hl, frame.inv_ex)),
        separation2(dy.abs() - hw, frame.inv_ey),
    );
    if z2 > gate.z2 {
        return None;
    }
    // The covariance's principal axes (world frame).
    for ((v, &inv_var), &support) in a.axes.iter().zip(&a.inv_axis_var).zip(&frame.axis_support) {
        let along_w = (v[0] * wx + v[1] * wy).abs();
        z2 = max_num(z2, separation2(along_w - support, inv_var));
    }
    if z2 > gate.z2 {
        return None;
    }
    // Centre line: margin = D (D - h(u)), q = D² σ_u².
    let margin = dx * dx + dy * dy - hl * dx.abs() - hw * dy.abs();
    if margin > 0.0 {
        let q = ex * dx * dx + 2.0 * exy * dx * dy + ey * dy * dy;
        z2 = max_num(z2, separation2(margin, reciprocal(q)));
    }
    if z2 > gate.z2 {
        return None;
    }
    Some((dx, dy, z2))
}

/// The agent covariance in the ego frame and what the gates derive from it, once per
/// (ego step, agent step).
#[derive(Debug, Clone, Copy, Default)]
struct EgoFrame {
    /// (var along the ego heading, var across it, their covariance).
    cov: (f64, f64, f64),
    inv_ex: f64,
    inv_ey: f64,
    /// The ego rectangle's support h(v) along each of the covariance's principal axes v (the same
    /// for the three agent points).
    axis_support: [f64; 2],
}

impl EgoFrame {
    #[inline(always)]
    fn new(ego: &EgoStep, fp: &Footprint, a: &AgentStep) -> Self {
        let cov = cov_in_ego_frame(ego, a.cov);
        let (c, s) = (ego.cos, ego.sin);
        let (hl, hw) = (fp.half_length, fp.half_width);
        // A plain loop, not `array::map` (whose closure may be left out of line, outside the AVX2
        // build of the loop that calls it).
        let mut axis_support = [0.0; 2];
        for (h, v) in axis_support.iter_mut().zip(&a.axes) {
            *h = hl * (v[0] * c + v[1] * s).abs() + hw * (-v[0] * s + v[1] * c).abs();
        }
        EgoFrame {
            cov,
            inv_ex: reciprocal(cov.0),
            inv_ey: reciprocal(cov.1),
            axis_support,
        }
    }
}

/// The agent covariance's quadratic form in the ego frame, x ↦ xᵀ Σ⁻¹ x = qa x² + qb x y + qc y²,
/// when Σ is well enough conditioned there (det >= 1e-6 ex ey, i.e. |rho| < 0.9999995) for the
/// rounding of the form to stay below 1e-9 relative; `None` otherwise (the bounds then fall back to
/// λ_max, the proofs to the exact integral).
#[derive(Debug, Clone, Copy, Default)]
struct QuadForm {
    qa: f64,
    qb: f64,
    qc: f64,
    /// The form's minimiser in y at a given x is x exy / ex (in x at a given y: y exy / ey).
    slope_y: f64,
    slope_x: f64,
}

impl QuadForm {
    #[inline(always)]
    fn new(frame: &EgoFrame) -> Option<Self> {
        let (ex, ey, exy) = frame.cov;
        let det = ex * ey - exy * exy;
        if !(ex > 0.0 && ey > 0.0 && det >= 1e-6 * ex * ey) {
            return None;
        }
        let inv = 1.0 / det;
        Some(QuadForm {
            qa: ey * inv,
            qb: -2.0 * exy * inv,
            qc: ex * inv,
            slope_y: exy * frame.inv_ex,
            slope_x: exy * frame.inv_ey,
        })
    }

    #[inline(always)]
    fn at(&self, x: f64, y: f64) -> f64 {
        self.qa * x * x + self.qb * x * y + self.qc * y * y
    }

    /// The least value of the form on the rectangle [x0, x1] x [y0, y1]: 0 when it holds the
    /// origin, else the least of the four edges' minima (each a clamped 1-D quadratic). Written
    /// with selects, not branches, so that [`QuadForm::min_on4`] runs it in vector lanes.
    #[inline(always)]
    fn min_on(&self, [x0, x1, y0, y1]: [f64; 4]) -> f64 {
        // f64::clamp's operations without its assertion (a branch): NaN passes through like it
        let clamp = |v: f64, lo: f64, hi: f64| {
            if v < lo {
                lo
            } else if v > hi {
                hi
            } else {
                v
            }
        };
        // Each edge's least value is at the clamped minimiser of its 1-D convex quadratic (a rounded
        // minimiser is still a point of the edge, its value above the true minimum by O(ulp²)).
        let on_x = |x: f64| self.at(x, clamp(self.slope_y * x, y0, y1));
        let on_y = |y: f64| self.at(clamp(self.slope_x * y, x0, x1), y);
        // `min_num` from +inf and `max_num` (a compare and a blend fewer each than `f64::min` /
        // `max`): `min_num(m, NaN)` keeps m as `f64::min` does, so the result is the same unless all
        // four edge values are NaN (possible only for coordinates beyond 1e150: the form's
        // coefficients are finite by `QuadForm::new`'s conditioning rule), and that +inf becomes 0,
        // the conservative value the NaNs gave before.
        let mut m = f64::INFINITY;
        for v in [on_x(x0), on_x(x1), on_y(y0), on_y(y1)] {
            m = min_num(m, v);
        }
        // `&` and `|` on the comparisons, not `&&` / `||`, which may compile to a branch per
        // comparison: whether a rectangle holds the origin depends on the data (a line profile of
        // session 28 had 6 % of the prepare stage's samples on the short-circuit form).
        let inside = (x0 <= 0.0) & (0.0 <= x1) & (y0 <= 0.0) & (0.0 <= y1);
        if inside | (m == f64::INFINITY) {
            0.0
        } else {
            max_num(m, 0.0)
        }
    }

    /// [`QuadForm::min_on`] of four rectangles (the bound's points in vector lanes).
    #[inline(always)]
    fn min_on4(&self, rects: &[[f64; 4]; 4]) -> [f64; 4] {
        let mut out = [0.0; 4];
        for l in 0..4 {
            out[l] = self.min_on(rects[l]);
        }
        out
    }
}

/// Rounding allowance on a computed value q of the quadratic form: the exact value lies in
/// [q (1 - 1e-8) - 1e-9, q (1 + 1e-8) + 1e-9] (see [`QuadForm`]'s conditioning rule).
const QUAD_REL: f64 = 1e-8;
const QUAD_ABS: f64 = 1e-9;

/// The rectangle of the ego footprint relative to an agent point at (dx, dy) in the ego frame:
/// [x0, x1, y0, y1].
#[inline(always)]
fn point_rect(fp: &Footprint, dx: f64, dy: f64) -> [f64; 4] {
    [
        -fp.half_length - dx,
        fp.half_length - dx,
        -fp.half_width - dy,
        fp.half_width - dy,
    ]
}

/// The exponent of the density bound of one kept point's rectangle: its area times the largest
/// density over it, P_point <= area e^(-q_min / 2) / (2π √det Σ) = `density_scale` e^(returned),
/// with q_min the least value of xᵀ Σ⁻¹ x on the rectangle ([`QuadForm::min_on`]); for an
/// ill-conditioned Σ the weaker q_min >= d² / λ_max (d the distance from the point to the
/// rectangle). Far tighter than the half-plane bound when Σ is wide against the footprint
/// (predicted agents seconds ahead). NaN when there is no information (a zero λ_max inside the
/// box); the caller inflates the bound by 1e-9 relative for its own rounding.
#[inline(always)]
fn density_exponent(a: &AgentStep, form: Option<&QuadForm>, rect: &[f64; 4]) -> f64 {
    match form {
        Some(q) => -0.5 * (q.min_on(*rect) * (1.0 - QUAD_REL) - QUAD_ABS).max(0.0),
        None => {
            // The gaps between the point and the rectangle along the ego's axes (rect is relative
            // to the point: x0 = -hl - dx, x1 = hl - dx); inf * 0 is NaN.
            let gx = (rect[0].max(-rect[1])).max(0.0);
            let gy = (rect[2].max(-rect[3])).max(0.0);
            -(gx * gx + gy * gy) * a.inv_two_lambda_max
        }
    }
}

/// ln k² for the grids of [`Prepared::proves_gate`].
const PROOF_GRIDS: [(usize, f64); 3] = [
    (1, 0.0),
    (2, 1.386_294_361_119_890_6),
    (4, 2.772_588_722_239_781),
];

/// [`Prepared::bound_inputs`]: per kept point (four lanes, see there) ...
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BoundInputs {
    /// ... the half-plane separation z² (0: no half-plane separates the point) ...
    pub z2: [f64; 4],
    /// ... and the density bound's exponent ln(P / `density_scale`) (NaN: no information).
    pub density_arg: [f64; 4],
}

/// Which of its two bounds one kept point takes, and what they need: the half-plane bound
/// Φ(-z) <= [`tail_bound`] (z = √z², one exp of -z²/2) and the density bound
/// `density_scale` e^(`density_arg`) (one exp). Their exponents, the half-plane's about -z²/2 - ln 2
/// (Φ(-z) <= e^(-z²/2) / 2) and the density's ln(scale) + arg, usually differ by far more than the
/// neglected factors: the smaller one is taken then, the least of both when they are within 3 of
/// each other. [`PointBound::value`] finishes it from the exponentials it asks for, so a caller may
/// compute only those ([`PointBound::needs_half_plane`], [`PointBound::needs_density`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointBound {
    /// z².
    pub z2: f64,
    /// The density bound's exponent.
    pub density_arg: f64,
    /// The agent step's `density_scale`.
    pub density_scale: f64,
    choice: BoundChoice,
}

/// The bound a point takes: the half-plane one (1 when z² is not > 0), the density one, or the least
/// of both.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BoundChoice {
    HalfPlane,
    Density,
    Both,
}

impl PointBound {
    /// The choice for a point with separation `z2` and density exponent `density_arg` against agent
    /// step `a`.
    #[inline(always)]
    pub fn new(z2: f64, density_arg: f64, a: &AgentStep) -> Self {
        let choice = if density_arg.is_nan() || a.density_scale == f64::INFINITY {
            BoundChoice::HalfPlane
        } else if z2 <= 0.0 {
            BoundChoice::Density
        } else {
            let gap = (-0.5 * z2 - std::f64::consts::LN_2) - (a.log_density_scale + density_arg);
            if gap < -3.0 {
                BoundChoice::HalfPlane
            } else if gap > 3.0 {
                BoundChoice::Density
            } else {
                BoundChoice::Both
            }
        };
        PointBound {
            z2,
            density_arg,
            density_scale: a.density_scale,
            choice,
        }
    }

    /// Whether [`PointBound::value`] reads its `half_plane` argument.
    #[inline(always)]
    pub fn needs_half_plane(&self) -> bool {
        self.z2 > 0.0 && matches!(self.choice, BoundChoice::HalfPlane | BoundChoice::Both)
    }

    /// Whether [`PointBound::value`] reads its `density_exp` argument.
    #[inline(always)]
    pub fn needs_density(&self) -> bool {
        matches!(self.choice, BoundChoice::Density | BoundChoice::Both)
    }

    /// The point's term of the bound, min(1, bound + twice the series' truncation allowance), from
    /// `half_plane` = [`tail_bound`](√z²) and `density_exp` = e^(`density_arg`) (each read only when
    /// needed). The allowance: the bound must dominate the computed P, which may exceed the exact
    /// one by that much far out in the tails.
    #[inline(always)]
    pub fn value(&self, half_plane: f64, density_exp: f64) -> f64 {
        let half_plane = if self.z2 > 0.0 { half_plane } else { 1.0 };
        let density = || self.density_scale * density_exp * (1.0 + 1e-9);
        let bound = match self.choice {
            BoundChoice::HalfPlane => half_plane,
            BoundChoice::Density => density(),
            // `min_num`s (see `QuadForm::min_on`). Neither operand here is NaN for finite
            // separations (the density bound is chosen only with a finite `density_scale`), and
            // the cap at 1 comes first, so that a NaN bound would still give 1 as before.
            BoundChoice::Both => min_num(half_plane, density()),
        };
        min_num(1.0, bound + 2.0 * SERIES_TOLERANCE)
    }
}

/// One (ego step, agent step) in `Paper` mode after the gates: the covariance in the ego frame and
/// the offsets of the agent points the fine gate keeps (their rectangles follow from the footprint).
/// The bound ([`Prepared::bound`]), the proof ([`Prepared::proves_gate`]) and the exact integral
/// ([`Prepared::probability`]) all start from it, so they see the same points and the same
/// arithmetic, and the branch and bound computes it once per live step.
#[derive(Debug, Clone, Copy, Default)]
pub struct Prepared {
    frame: EgoFrame,
    /// The kept points' offsets (dx, dy) from the ego centre in the ego frame (their rectangles are
    /// [`point_rect`]; offsets, not rectangles, keep the struct small: one per live step is stored) ...
    offsets: [[f64; 2]; 3],
    /// ... and their half-plane separations z².
    z2: [f64; 3],
    kept: usize,
}

impl Prepared {
    /// `None` when the coarse or the fine gate proves P = 0 (every point gated).
    #[inline(always)]
    pub fn new(ego: &EgoStep, fp: &Footprint, a: &AgentStep, gate: &Gate) -> Option<Self> {
        if a.coarse_gated(ego.x, ego.y) {
            return None;
        }
        Prepared::past_coarse(ego, fp, a, gate)
    }

    /// [`Prepared::new`] of a step the coarse gate lets through: the frame and the fine gates.
    #[inline(always)]
    pub(crate) fn past_coarse(
        ego: &EgoStep,
        fp: &Footprint,
        a: &AgentStep,
        gate: &Gate,
    ) -> Option<Self> {
        let frame = EgoFrame::new(ego, fp, a);
        let mut out = Prepared {
            frame,
            ..Prepared::default()
        };
        for p in &a.points {
            if let Some((dx, dy, z2)) = fine_gate(ego, fp, gate, &frame, a, p) {
                out.offsets[out.kept] = [dx, dy];
                out.z2[out.kept] = z2;
                out.kept += 1;
            }
        }
        if out.kept == 0 {
            return None;
        }
        Some(out)
    }

    /// How many of the three agent points the fine gate kept (1-3).
    #[inline(always)]
    pub fn kept(&self) -> usize {
        self.kept
    }

    /// The inputs of [`Prepared::bound`] per kept point, in the lanes of four-lane loops (the fourth
    /// repeats the first; lanes past `kept` are computed and ignored): the half-plane separation z²
    /// and the density bound's exponent (`density_exponent`). The branch and bound gathers them
    /// over a whole track and finishes the bounds in full lanes ([`PointBound`]); [`Prepared::bound`]
    /// finishes them one step at a time. Both run the same operations per point, so the same bits.
    #[inline(always)]
    pub fn bound_inputs(&self, fp: &Footprint, a: &AgentStep) -> BoundInputs {
        let mut rects = [[0.0f64; 4]; 4];
        let mut z2 = [0.0f64; 4];
        for l in 0..4 {
            let k = if l < 3 { l } else { 0 };
            let d = self.offsets[k];
            rects[l] = point_rect(fp, d[0], d[1]);
            z2[l] = self.z2[k];
        }
        // Plain lane loops, not `array::map`: a closure's `try_map` was left out of line (outside the
        // AVX2 build of the loop that calls it) and cost 5-6 % of a planning cycle.
        let mut density_arg = [0.0; 4];
        match QuadForm::new(&self.frame) {
            Some(q) => {
                let m = q.min_on4(&rects);
                for l in 0..4 {
                    density_arg[l] = -0.5 * (m[l] * (1.0 - QUAD_REL) - QUAD_ABS).max(0.0);
                }
            }
            None => {
                for l in 0..4 {
                    density_arg[l] = density_exponent(a, None, &rects[l]);
                }
            }
        }
        BoundInputs { z2, density_arg }
    }

    /// An upper bound on [`Prepared::probability`]: the kept points each contribute min(1, the
    /// half-plane bound of the module docs via [`tail_bound`] or the density bound of
    /// `density_exponent`, whichever has the smaller exponent; [`PointBound`]), combined like the
    /// points' probabilities (floating-point sums and the division are monotone, so the bound
    /// survives the rounding). Positive.
    #[inline(always)]
    pub fn bound(&self, fp: &Footprint, a: &AgentStep, combine: Combine) -> f64 {
        let BoundInputs { z2, density_arg } = self.bound_inputs(fp, a);
        let mut z = [0.0; 4];
        for l in 0..4 {
            z[l] = z2[l].sqrt();
        }
        let half_plane = tail_bound4(z);
        let density = crate::fastmath::exp4_exact(density_arg);
        let mut total = 0.0;
        for l in 0..self.kept {
            let point = PointBound::new(z2[l], density_arg[l], a);
            total += point.value(half_plane[l], density[l]);
        }
        combine_points(total, combine)
    }

    /// Whether [`Prepared::probability`] is provably >= `gate_probability`, without the integral
    /// (no exponential either): for some kept point and some k in {1, 2, 4}, one cell of the k x k
    /// grid over the point's rectangle holds enough mass on its own. A cell's mass is at least its
    /// area times the least density on it, and the density is log-concave, so its least value on a
    /// cell is at a corner: the test is max over the corners of xᵀ Σ⁻¹ x <= 2 (ln(area / k²) -
    /// ln(2π √det Σ) - ln need), with `need` from [`Gate::log_proof_need`]. False proves nothing.
    ///
    /// The branch and bound uses it where the only result an exact P could change is whether a step
    /// counts for the harm maxima (P >= gate): most such steps hold far more than the gate.
    #[inline(always)]
    pub fn proves_gate(&self, fp: &Footprint, a: &AgentStep, gate: &Gate) -> bool {
        let Some(form) = QuadForm::new(&self.frame) else {
            return false;
        };
        if !a.log_density_scale.is_finite() {
            return false;
        }
        let base = 2.0 * (a.log_density_scale - gate.log_proof_need);
        let mut q = [0.0f64; 25];
        for d in &self.offsets[..self.kept] {
            let rect = &point_rect(fp, d[0], d[1]);
            // No cell holds more than area / k² times the largest density.
            let q_min = form.min_on(*rect) * (1.0 - QUAD_REL) - QUAD_ABS;
            for (k, log_k2) in PROOF_GRIDS {
                let threshold = base - 2.0 * log_k2;
                if q_min > threshold {
                    break; // the thresholds fall with k
                }
                let (hx, hy) = (
                    (rect[1] - rect[0]) / k as f64,
                    (rect[3] - rect[2]) / k as f64,
                );
                let n = k + 1;
                for i in 0..n {
                    let x = rect[0] + hx * i as f64;
                    for j in 0..n {
                        q[i * n + j] = form.at(x, rect[2] + hy * j as f64);
                    }
                }
                for i in 0..k {
                    for j in 0..k {
                        // `max_num`, not `f64::max` (see `QuadForm::min_on`): the form's values
                        // are finite, and a NaN could only make the test fail (proving nothing).
                        let corner_max = max_num(
                            max_num(q[i * n + j], q[i * n + j + 1]),
                            max_num(q[(i + 1) * n + j], q[(i + 1) * n + j + 1]),
                        );
                        if corner_max * (1.0 + QUAD_REL) + QUAD_ABS <= threshold {
                            return true;
                        }
                    }
                }
            }
        }
        false
    }

    /// The exact P (`Paper` mode): the kept points' BVN rectangles in the ego frame, one kernel
    /// for all of them (the tetrachoric series for |rho| < [`RHO_SERIES`], Genz/Drezner-Wesolowsky
    /// above, the degenerate integral for a zero variance), combined over the three points.
    #[inline(always)]
    pub fn probability(&self, fp: &Footprint, combine: Combine) -> f64 {
        let (ex, ey, exy) = self.frame.cov;
        let mut all = [[0.0f64; 4]; 3];
        for (r, d) in all.iter_mut().zip(&self.offsets[..self.kept]) {
            *r = point_rect(fp, d[0], d[1]);
        }
        let rects = &all[..self.kept];
        let mut total = 0.0;
        if ex > 0.0 && ey > 0.0 {
            let (sx, sy) = (ex.sqrt(), ey.sqrt());
            let rho = (exy / (sx * sy)).clamp(-1.0, 1.0);
            if rho.abs() < RHO_SERIES {
                // The kept points' rectangles at once (they share the covariance, hence rho);
                // the same rectangles as `series_element`, written out again on purpose: calling
                // it here (the Option and the 112-byte element through the hot path) made dense
                // 15 % and the planning cycles 3-4 % slower (dense_once, planning_once, A/B).
                let (ix, iy) = (1.0 / sx, 1.0 / sy);
                let mut std_rects = [[0.0; 4]; 3];
                for (s, r) in std_rects.iter_mut().zip(rects) {
                    *s = [r[0] * ix, r[1] * ix, r[2] * iy, r[3] * iy];
                }
                let values = tetrachoric_rectangles(&std_rects, self.kept, rho);
                return self.from_series(&values, combine);
            }
            let k = StdBvn::new(rho);
            for r in rects {
                total += k.rectangle_finite(r[0] / sx, r[1] / sx, r[2] / sy, r[3] / sy);
            }
        } else {
            for r in rects {
                total += bvn_rectangle(
                    [r[0], r[2]],
                    [r[1], r[3]],
                    [0.0, 0.0],
                    [[ex.max(0.0), exy], [exy, ey.max(0.0)]],
                );
            }
        }
        combine_points(total, combine)
    }

    /// The standardised rectangles and rho of [`Prepared::probability`] when it integrates them by
    /// the tetrachoric series (both variances positive, |rho| < [`RHO_SERIES`]), else `None`. The
    /// branch and bound of several candidates batches these ([`crate::bvn::tetrachoric_batch`]).
    #[inline(always)]
    pub fn series_element(&self, fp: &Footprint) -> Option<SeriesElement> {
        let (ex, ey, exy) = self.frame.cov;
        if !(ex > 0.0 && ey > 0.0) {
            return None;
        }
        let (sx, sy) = (ex.sqrt(), ey.sqrt());
        let rho = (exy / (sx * sy)).clamp(-1.0, 1.0);
        // Written as `probability` tests it (a NaN would go to the quadrature there too).
        let series = rho.abs() < RHO_SERIES;
        if !series {
            return None;
        }
        let (ix, iy) = (1.0 / sx, 1.0 / sy);
        let mut rects = [[0.0; 4]; 3];
        for (s, d) in rects.iter_mut().zip(&self.offsets[..self.kept]) {
            let r = point_rect(fp, d[0], d[1]);
            *s = [r[0] * ix, r[1] * ix, r[2] * iy, r[3] * iy];
        }
        Some(SeriesElement {
            rects,
            n: self.kept,
            rho,
        })
    }

    /// P from the series' per-rectangle values of [`Prepared::series_element`] (the same sum and
    /// combination as [`Prepared::probability`]).
    #[inline(always)]
    pub fn from_series(&self, values: &[f64; 3], combine: Combine) -> f64 {
        let mut total = 0.0;
        for p in &values[..self.kept] {
            total += p;
        }
        combine_points(total, combine)
    }
}

/// The three points' sum into P: their mean (`Mean`) or the sum capped at 1 (`Sum`).
#[inline(always)]
pub(crate) fn combine_points(total: f64, combine: Combine) -> f64 {
    match combine {
        Combine::Mean => total / 3.0,
        Combine::Sum => total.min(1.0),
    }
}

/// Whether the value [`probability`] computes in `Paper` mode is provably >= `gate_probability`
/// ([`Prepared::proves_gate`]; false when every point is gated).
#[inline(always)]
pub fn paper_proves_gate(ego: &EgoStep, fp: &Footprint, a: &AgentStep, gate: &Gate) -> bool {
    Prepared::new(ego, fp, a, gate).is_some_and(|p| p.proves_gate(fp, a, gate))
}

/// An upper bound on the value [`probability`] computes in `Paper` mode, from the gates alone (no
/// quadrature; [`Prepared::bound`]). Exactly 0 if and only if [`probability`] returns exactly 0
/// because every point is gated. Not for `Etp` mode.
#[inline(always)]
pub fn paper_bound(
    ego: &EgoStep,
    fp: &Footprint,
    a: &AgentStep,
    gate: &Gate,
    combine: Combine,
) -> f64 {
    Prepared::new(ego, fp, a, gate).map_or(0.0, |p| p.bound(fp, a, combine))
}

/// P for one (ego step, agent step) in the configured mode; 0 when gated.
#[inline(always)]
pub fn probability(
    ego: &EgoStep,
    footprint: &Footprint,
    agent: &AgentStep,
    gate: &Gate,
    config: &RiskConfig,
) -> f64 {
    match config.probability_mode {
        ProbabilityMode::Paper => Prepared::new(ego, footprint, agent, gate)
            .map_or(0.0, |p| p.probability(footprint, config.combine)),
        ProbabilityMode::Etp => {
            if agent.coarse_gated(ego.x, ego.y) {
                return 0.0;
            }
            etp(ego, footprint, agent, gate, config.etp_gate_m)
        }
    }
}

/// Etp mode: three world-axis-aligned (l/3) x w boxes at the ego centre and ±l/3 along the heading,
/// summed over boxes, averaged over the three points, 0 when every point is farther than the
/// centre gate. No cap at 1 (as in the reference). The remaining differences from the reference are
/// listed on [`crate::config::ProbabilityMode::Etp`].
#[inline]
fn etp(ego: &EgoStep, fp: &Footprint, a: &AgentStep, gate: &Gate, etp_gate_m: f64) -> f64 {
    let gate2 = etp_gate_m * etp_gate_m;
    let within = a.points.iter().any(|p| {
        let (dx, dy) = (p[0] - ego.x, p[1] - ego.y);
        dx * dx + dy * dy <= gate2
    });
    if !within {
        return 0.0;
    }
    let length = 2.0 * fp.half_length;
    let (bx, by) = (length / 6.0, fp.half_width); // world-aligned half extents of each box
    let off = [length / 3.0 * ego.cos, length / 3.0 * ego.sin];
    let centres = [
        [ego.x, ego.y],
        [ego.x + off[0], ego.y + off[1]],
        [ego.x - off[0], ego.y - off[1]],
    ];
    let [xx, xy, yy] = a.cov;
    let mut kernel: Option<(StdBvn, f64, f64)> = None;
    let mut total = 0.0;
    for p in &a.points {
        let (wx, wy) = (ego.x - p[0], ego.y - p[1]);
        let d2 = wx * wx + wy * wy;
        let d = d2.sqrt();
        if d > fp.radius {
            let margin = d2 - fp.radius * d; // D (D - r)
            if margin * margin > gate.z2 * (xx * wx * wx + 2.0 * xy * wx * wy + yy * wy * wy) {
                continue;
            }
        }
        for e in &centres {
            let lo = [e[0] - bx - p[0], e[1] - by - p[1]];
            let hi = [e[0] + bx - p[0], e[1] + by - p[1]];
            if xx > 0.0 && yy > 0.0 {
                let (k, sx, sy) = kernel.get_or_insert_with(|| {
                    let (sx, sy) = (xx.sqrt(), yy.sqrt());
                    (StdBvn::new(xy / (sx * sy)), sx, sy)
                });
                total += k.rectangle_finite(lo[0] / *sx, hi[0] / *sx, lo[1] / *sy, hi[1] / *sy);
            } else {
                total += bvn_rectangle(lo, hi, [0.0, 0.0], [[xx, xy], [xy, yy]]);
            }
        }
    }
    total / 3.0
}

/// [`Prepared::past_coarse`] of four steps at once in 256-bit lanes (lane l: `ego[l]` against
/// `agent[l]`), for the AVX2 build of the branch and bound ([`crate::isa::Lanes`]): every lane runs
/// the scalar code's operations in the same order (separate multiplies and adds, `max_num` as
/// `vmaxpd` with the operands in `max_num`'s order, the reciprocals' and separations' selects as
/// blends), so the same bits. The fine gate's early exits become one test of the final z² (z²
/// only grows along the five separations, so a point is gated at some exit exactly when its final
/// z² is past the gate), and the centre line's separation is computed for every point (it is 0
/// where the scalar code skips it, and `max_num(z2, 0)` is z2). Each step that keeps a point is
/// pushed onto `prepared_out`, its index from `t` onto `steps_out`, in lane order: LLVM keeps this
/// function out of line, and returning the four `Option<Prepared>`s (576 bytes) cost 1-4 % of a
/// call (benches/README "Session 27"; forcing it inline was slower still).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn past_coarse4_avx2(
    ego: [&EgoStep; 4],
    agent: [&AgentStep; 4],
    t: [u32; 4],
    fp: &Footprint,
    gate: &Gate,
    (prepared_out, steps_out): (&mut Vec<Prepared>, &mut Vec<u32>),
) {
    use std::arch::x86_64::*;
    // Macros, not closures, so that every intrinsic is compiled inside this AVX2 function.
    macro_rules! lanes {
        (|$l:ident| $e:expr) => {{
            let f = |$l: usize| -> f64 { $e };
            _mm256_setr_pd(f(0), f(1), f(2), f(3))
        }};
    }
    let zero = _mm256_setzero_pd();
    let one = _mm256_set1_pd(1.0);
    let two = _mm256_set1_pd(2.0);
    let inf = _mm256_set1_pd(f64::INFINITY);
    let sign = _mm256_set1_pd(-0.0);
    macro_rules! abs {
        ($x:expr) => {
            _mm256_andnot_pd(sign, $x)
        };
    }
    macro_rules! neg {
        ($x:expr) => {
            _mm256_xor_pd(sign, $x)
        };
    }
    macro_rules! mul {
        ($a:expr, $b:expr $(,)?) => {
            _mm256_mul_pd($a, $b)
        };
    }
    macro_rules! add {
        ($a:expr, $b:expr $(,)?) => {
            _mm256_add_pd($a, $b)
        };
    }
    macro_rules! sub {
        ($a:expr, $b:expr $(,)?) => {
            _mm256_sub_pd($a, $b)
        };
    }
    // max_num(a, b) = if b > a { b } else { a }: vmaxpd(b, a) returns b where b > a, else a.
    macro_rules! max_num4 {
        ($a:expr, $b:expr $(,)?) => {
            _mm256_max_pd($b, $a)
        };
    }
    macro_rules! reciprocal4 {
        ($v:expr) => {{
            let v = $v;
            let positive = _mm256_cmp_pd::<_CMP_GT_OQ>(v, zero);
            _mm256_blendv_pd(inf, _mm256_div_pd(one, v), positive)
        }};
    }
    macro_rules! separation2_4 {
        ($m:expr, $inv:expr $(,)?) => {{
            let m = $m;
            let not_positive = _mm256_cmp_pd::<_CMP_LE_OQ>(m, zero);
            _mm256_blendv_pd(mul!(mul!(m, m), $inv), zero, not_positive)
        }};
    }
    let (hl, hw) = (
        _mm256_set1_pd(fp.half_length),
        _mm256_set1_pd(fp.half_width),
    );
    let c = lanes!(|l| ego[l].cos);
    let s = lanes!(|l| ego[l].sin);
    let (ex0, ey0) = (lanes!(|l| ego[l].x), lanes!(|l| ego[l].y));
    // The frame (`EgoFrame::new`, `cov_in_ego_frame`).
    let xx = lanes!(|l| agent[l].cov[0]);
    let xy = lanes!(|l| agent[l].cov[1]);
    let yy = lanes!(|l| agent[l].cov[2]);
    let (cc, ss) = (mul!(c, c), mul!(s, s));
    let two_cs = mul!(mul!(two, c), s);
    let ex = add!(add!(mul!(cc, xx), mul!(two_cs, xy)), mul!(ss, yy));
    let ey = add!(sub!(mul!(ss, xx), mul!(two_cs, xy)), mul!(cc, yy));
    let exy = add!(mul!(mul!(c, s), sub!(yy, xx)), mul!(sub!(cc, ss), xy));
    let inv_ex = reciprocal4!(ex);
    let inv_ey = reciprocal4!(ey);
    let mut axis = [[zero; 2]; 2];
    let mut inv_axis_var = [zero; 2];
    let mut support = [zero; 2];
    for k in 0..2 {
        let v0 = lanes!(|l| agent[l].axes[k][0]);
        let v1 = lanes!(|l| agent[l].axes[k][1]);
        support[k] = add!(
            mul!(hl, abs!(add!(mul!(v0, c), mul!(v1, s)))),
            mul!(hw, abs!(add!(mul!(neg!(v0), s), mul!(v1, c)))),
        );
        axis[k] = [v0, v1];
        inv_axis_var[k] = lanes!(|l| agent[l].inv_axis_var[k]);
    }
    let gate_z2 = _mm256_set1_pd(gate.z2);
    // Row 3 stays zero: the value of a `Prepared`'s unused point slots (see the scatter below).
    let mut dx_out = [[0.0f64; 4]; 4];
    let mut dy_out = [[0.0f64; 4]; 4];
    let mut z2_out = [[0.0f64; 4]; 4];
    let mut gated = [0i32; 3];
    for p in 0..3 {
        let wx = sub!(lanes!(|l| agent[l].points[p][0]), ex0);
        let wy = sub!(lanes!(|l| agent[l].points[p][1]), ey0);
        let dx = add!(mul!(c, wx), mul!(s, wy));
        let dy = add!(mul!(neg!(s), wx), mul!(c, wy));
        let mut z2 = max_num4!(
            max_num4!(zero, separation2_4!(sub!(abs!(dx), hl), inv_ex)),
            separation2_4!(sub!(abs!(dy), hw), inv_ey),
        );
        for k in 0..2 {
            let along = abs!(add!(mul!(axis[k][0], wx), mul!(axis[k][1], wy)));
            z2 = max_num4!(z2, separation2_4!(sub!(along, support[k]), inv_axis_var[k]));
        }
        let margin = sub!(
            sub!(add!(mul!(dx, dx), mul!(dy, dy)), mul!(hl, abs!(dx))),
            mul!(hw, abs!(dy)),
        );
        let q = add!(
            add!(mul!(mul!(ex, dx), dx), mul!(mul!(mul!(two, exy), dx), dy)),
            mul!(mul!(ey, dy), dy),
        );
        z2 = max_num4!(z2, separation2_4!(margin, reciprocal4!(q)));
        gated[p] = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(z2, gate_z2));
        // SAFETY: each destination is four f64s; the unaligned stores write only them.
        unsafe {
            _mm256_storeu_pd(dx_out[p].as_mut_ptr(), dx);
            _mm256_storeu_pd(dy_out[p].as_mut_ptr(), dy);
            _mm256_storeu_pd(z2_out[p].as_mut_ptr(), z2);
        }
    }
    let mut f = [[0.0f64; 4]; 7];
    for (o, v) in f
        .iter_mut()
        .zip([ex, ey, exy, inv_ex, inv_ey, support[0], support[1]])
    {
        // SAFETY: as above.
        unsafe { _mm256_storeu_pd(o.as_mut_ptr(), v) };
    }
    // The kept points of a lane, in order, from its 3-bit mask (bit p: point p kept); the unused
    // slots read row 3 (zeros), as `Prepared::default()` leaves them. A table instead of writes at
    // a running index into a `Prepared` that is then copied into the vector (a line profile of
    // session 28 had 9 % of the prepare stage's samples at that push; likely the copy's wide loads
    // waiting on the narrow stores just made).
    const COMPACT: [([usize; 3], usize); 8] = [
        ([3, 3, 3], 0),
        ([0, 3, 3], 1),
        ([1, 3, 3], 1),
        ([0, 1, 3], 2),
        ([2, 3, 3], 1),
        ([0, 2, 3], 2),
        ([1, 2, 3], 2),
        ([0, 1, 2], 3),
    ];
    for l in 0..4 {
        let mut mask = 0;
        for (p, g) in gated.iter().enumerate() {
            mask |= (((g >> l) & 1) ^ 1) << p;
        }
        let (idx, kept) = COMPACT[mask as usize];
        if kept == 0 {
            continue;
        }
        prepared_out.push(Prepared {
            frame: EgoFrame {
                cov: (f[0][l], f[1][l], f[2][l]),
                inv_ex: f[3][l],
                inv_ey: f[4][l],
                axis_support: [f[5][l], f[6][l]],
            },
            offsets: idx.map(|i| [dx_out[i][l], dy_out[i][l]]),
            z2: idx.map(|i| z2_out[i][l]),
            kept,
        });
        steps_out.push(t[l]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::Xorshift;

    /// Every field of a [`Prepared`] as bits, for bit-for-bit comparisons.
    fn prepared_bits(p: &Option<Prepared>) -> Option<Vec<u64>> {
        p.as_ref().map(|p| {
            let f = &p.frame;
            let mut v = vec![f.cov.0, f.cov.1, f.cov.2, f.inv_ex, f.inv_ey];
            v.extend(f.axis_support);
            v.extend(p.offsets.iter().flatten());
            v.extend(p.z2);
            let mut bits: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
            bits.push(p.kept as u64);
            bits
        })
    }

    #[test]
    fn four_step_gates_are_the_one_step_gates_bit_for_bit() {
        // Random agent steps near, beside and far from the ego, wide, thin, tilted, singular and
        // zero covariances, four at a time through the lane version of the frame and the fine gates
        // (`Lanes::past_coarse4`: the portable one and, where the CPU has it, the AVX2 one) against
        // `Prepared::past_coarse` one at a time.
        type Four = fn(
            [&EgoStep; 4],
            [&AgentStep; 4],
            [u32; 4],
            &Footprint,
            &Gate,
            (&mut Vec<Prepared>, &mut Vec<u32>),
        );
        let mut versions: Vec<(&str, Four)> =
            vec![("portable", crate::isa::Portable::past_coarse4)];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA.
            versions.push(("avx2", |e, a, t, fp, g, out| unsafe {
                past_coarse4_avx2(e, a, t, fp, g, out)
            }));
        }
        use crate::isa::Lanes;
        let mut rng = Xorshift(29);
        let gate = Gate::new(&RiskConfig::default());
        let fp = Footprint::new(4.5, 1.8, ProbabilityMode::Paper);
        let mut pairs = Vec::new();
        for i in 0..40_000 {
            let (ego, a) = crate::test_support::random_step_pair(&mut rng, i, &fp, &gate);
            if !a.coarse_gated(ego.x, ego.y) {
                pairs.push((ego, a));
            }
        }
        assert!(
            pairs.len() > 8_000,
            "{} pairs past the coarse gate",
            pairs.len()
        );
        let mut kept = [0usize; 2];
        for (name, four) in versions {
            let (mut got, mut got_steps) = (Vec::new(), Vec::new());
            let (mut want, mut want_steps) = (Vec::new(), Vec::new());
            for (c, chunk) in pairs.chunks_exact(4).enumerate() {
                let e = [&chunk[0].0, &chunk[1].0, &chunk[2].0, &chunk[3].0];
                let a = [&chunk[0].1, &chunk[1].1, &chunk[2].1, &chunk[3].1];
                let t = [0, 1, 2, 3].map(|l| (4 * c + l) as u32);
                four(e, a, t, &fp, &gate, (&mut got, &mut got_steps));
                for l in 0..4 {
                    let one = Prepared::past_coarse(e[l], &fp, a[l], &gate);
                    kept[one.is_some() as usize] += 1;
                    if let Some(p) = one {
                        want.push(p);
                        want_steps.push(t[l]);
                    }
                }
            }
            assert_eq!(got_steps, want_steps, "{name}: the kept steps");
            for (g, w) in got.iter().zip(&want) {
                assert_eq!(prepared_bits(&Some(*g)), prepared_bits(&Some(*w)), "{name}");
            }
        }
        // both outcomes are exercised
        assert!(kept[0] > 1_000 && kept[1] > 1_000, "{kept:?}");
    }

    #[test]
    fn lane_bounds_are_the_one_point_bounds_bit_for_bit() {
        // numbers in [-1, 1)
        let mut rng = Xorshift(43);
        let mut next = || 2.0 * rng.uniform() - 1.0;
        for _ in 0..20_000 {
            // tail bounds from 0 to far past the underflow of the exponential
            let x = [0.0, 3.0, 20.0, 40.0].map(|s: f64| (s + 4.0 * next()).abs());
            let got = tail_bound4(x);
            for l in 0..4 {
                assert_eq!(got[l].to_bits(), tail_bound(x[l]).to_bits(), "{}", x[l]);
            }
            // the form's minimum on rectangles around, beside and far from the origin, for
            // correlations up to the conditioning limit
            let (ex, ey) = (0.01 + 4.0 * next().abs(), 0.01 + 4.0 * next().abs());
            let exy = 0.99999 * next() * (ex * ey).sqrt();
            let frame = EgoFrame {
                cov: (ex, ey, exy),
                inv_ex: 1.0 / ex,
                inv_ey: 1.0 / ey,
                axis_support: [0.0; 2], // not read by the quadratic form
            };
            let Some(form) = QuadForm::new(&frame) else {
                continue;
            };
            let mut rects = [[0.0; 4]; 4];
            for r in rects.iter_mut() {
                let (cx, cy) = (10.0 * next(), 10.0 * next());
                let (hl, hw) = (0.1 + 3.0 * next().abs(), 0.1 + 1.0 * next().abs());
                *r = [cx - hl, cx + hl, cy - hw, cy + hw];
            }
            let got = form.min_on4(&rects);
            for l in 0..4 {
                assert_eq!(
                    got[l].to_bits(),
                    form.min_on(rects[l]).to_bits(),
                    "{:?}",
                    rects[l]
                );
                // the branch-free form against the branching one it replaced (f64::clamp, an
                // early return at the origin)
                let [x0, x1, y0, y1] = rects[l];
                let branching = if x0 <= 0.0 && 0.0 <= x1 && y0 <= 0.0 && 0.0 <= y1 {
                    0.0
                } else {
                    let on_x = |x: f64| form.at(x, (form.slope_y * x).clamp(y0, y1));
                    let on_y = |y: f64| form.at((form.slope_x * y).clamp(x0, x1), y);
                    on_x(x0).min(on_x(x1)).min(on_y(y0)).min(on_y(y1)).max(0.0)
                };
                assert_eq!(got[l].to_bits(), branching.to_bits(), "{:?}", rects[l]);
            }
        }
    }
}
