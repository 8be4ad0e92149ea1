//! The bivariate normal distribution: CDF, upper-orthant and rectangle probabilities.
//!
//! Entry points:
//! - [`bvn_rectangle`]: P(lower < X < upper) for X ~ N(mean, cov) in 2-D, the integral the collision
//!   probability needs.
//! - [`bvn_cdf`]: the standardised CDF P(X < h, Y < k) with correlation `rho`.
//! - [`StdBvn`]: the same algorithm with everything that depends only on `rho` precomputed, so that the
//!   many corner evaluations of one covariance (3 agent points x 4 corners) share it; the hot path of
//!   [`crate::probability`] uses it through [`StdBvn::rectangle`].
//! - [`tetrachoric_rectangle`]: the rectangle by the tetrachoric (Hermite) series with a proven
//!   remainder bound, the hot path for |rho| < [`RHO_SERIES`].
//! - [`norm_cdf`] and [`norm_upper_quantile`]: the univariate helpers.
//!
//! The algorithm is Drezner & Wesolowsky (1990) as refined by Genz (2004, "Numerical computation of
//! rectangular bivariate and trivariate normal probabilities", the BVNU routine): Gauss–Legendre
//! quadrature of Plackett's integral over asin(rho) for |rho| < 0.925 with 6, 12 or 20 nodes depending
//! on |rho|, and for |rho| >= 0.925 the asymptotic expansion around rho = ±1 plus a quadrature of the
//! remainder (12 nodes here, where Genz uses 20: within 6e-14 of his 20-node result, tested). Its
//! absolute error is about 1e-15 (1e-13 around |rho| = 1). The near-one rectangle runs its four
//! corners side by side as vector lanes. Rectangles with |rho| < [`RHO_SERIES`] use the
//! tetrachoric series instead, truncated where Cramér's inequality proves the rest below
//! [`SERIES_TOLERANCE`] (1e-13). The contract is 1e-9 against SciPy.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

use crate::fastmath::{erfc, exp, exp4, normal_tail4, sin_small};

/// Standard normal CDF Φ(x) = erfc(-x/√2)/2 (accurate in both tails).
///
/// # Example
/// ```
/// assert!((riskcore::bvn::norm_cdf(0.0) - 0.5).abs() < 1e-16);
/// ```
#[inline]
pub fn norm_cdf(x: f64) -> f64 {
    0.5 * erfc(-x * FRAC_1_SQRT_2)
}

/// The z >= 0 with Φ(-z) = p, for 0 < p <= 0.5 (bisection; used once per scoring call for the gate).
pub fn norm_upper_quantile(p: f64) -> f64 {
    if p >= 0.5 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0_f64, 40.0_f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if norm_cdf(-mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo < 1e-15 {
            break;
        }
    }
    hi
}

// Gauss–Legendre half-rules (negative nodes and their weights) with 6, 12 and 20 points, computed
// with `numpy.polynomial.legendre.leggauss(n)`.
const GL6_X: [f64; 3] = [
    -0.9324695142031519,
    -0.6612093864662645,
    -0.2386191860831969,
];
const GL6_W: [f64; 3] = [0.17132449237917027, 0.3607615730481387, 0.46791393457269104];
const GL12_X: [f64; 6] = [
    -0.9815606342467192,
    -0.9041172563704748,
    -0.7699026741943047,
    -0.5873179542866175,
    -0.3678314989981802,
    -0.1252334085114689,
];
const GL12_W: [f64; 6] = [
    0.04717533638651141,
    0.10693932599531907,
    0.16007832854334642,
    0.20316742672306573,
    0.2334925365383546,
    0.2491470458134027,
];
const GL20_X: [f64; 10] = [
    -0.993128599185095,
    -0.9639719272779138,
    -0.912234428251326,
    -0.8391169718222188,
    -0.7463319064601508,
    -0.636053680726515,
    -0.5108670019508271,
    -0.37370608871541955,
    -0.22778585114164507,
    -0.07652652113349734,
];
const GL20_W: [f64; 10] = [
    0.017614007139150893,
    0.040601429800386446,
    0.06267204833410879,
    0.08327674157670471,
    0.1019301198172407,
    0.1181945319615186,
    0.1316886384491769,
    0.1420961093183824,
    0.14917298647260424,
    0.15275338713072628,
];

/// Largest number of quadrature nodes of either branch (20-point rule, both halves).
const MAX_NODES: usize = 20;

/// Below this |rho| the correlation term is dropped: its size is at most |rho|/(2π) < 2e-14.
pub const RHO_ZERO: f64 = 1e-13;

/// Below this |rho| the rectangle is integrated by the tetrachoric series ([`tetrachoric_rectangle`]),
/// from it up to 0.925 (`RHO_NEAR_ONE`) by Plackett's integral (Gauss–Legendre). At 0.5 the series needs at
/// most 38 terms (22 at 0.3, 12 at 0.1; far fewer where the rectangle is far from the mean), each a
/// few multiplications over lanes: cheaper than the 48 or 80 exponentials of the quadrature
/// (measured: 12 % fewer instructions on the dense workload than with the series stopped at 0.3).
pub const RHO_SERIES: f64 = 0.5;

/// Cramér's inequality: |He_n(x)| e^(-x²/4) <= K √(n!) for every x and n (K = 1.086435, Abramowitz
/// & Stegun 22.14.17 in the probabilists' normalisation), rounded up.
const CRAMER_K: f64 = 1.0865;

/// The truncation error the tetrachoric series is allowed per rectangle.
pub const SERIES_TOLERANCE: f64 = 1e-13;

/// The |rho| at which Genz switches from Plackett's integral to the expansion around |rho| = 1.
const RHO_NEAR_ONE: f64 = 0.925;

/// Standardised limits beyond ±this are infinite for every kernel here, and the kernels clamp them to
/// it (the identity, so the same bits, within it): Φ(-1e4) underflows, and the series' φ(x) He_n(x)
/// (whose exponential is clamped at e^-708, not 0) stays below 1e-150 over the <= 40 terms a rectangle
/// takes. Further out the kernels went wrong (session 39): the series from about 1e8 standard
/// deviations (e^-708 He_n(x) no longer negligible: 1 for 0.61 at 1e16), the near-one expansion from
/// 1e38 (its polynomial, about x^8, overflowed: NaN, which the scorer counted as P = 0). A covariance
/// of 1e-78 m² puts a 1 m offset at 1e39 standard deviations.
pub const STD_LIMIT_FAR: f64 = 1e4;

/// Four standardised limits clamped into ±[`STD_LIMIT_FAR`] (NaN stays NaN).
#[inline(always)]
fn far_clamp4(x: [f64; 4]) -> [f64; 4] {
    let mut out = [0.0; 4];
    for l in 0..4 {
        out[l] = x[l].clamp(-STD_LIMIT_FAR, STD_LIMIT_FAR);
    }
    out
}

/// Precomputed pieces of the Drezner–Wesolowsky–Genz algorithm for one correlation `rho`.
// The variants are plain arrays kept inline on purpose: a box would cost an allocation per (c, j, m, t).
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
enum Kernel {
    /// |rho| < [`RHO_SERIES`]: rectangles by the tetrachoric series; orthants (infinite limits,
    /// rare) by a Plackett kernel built on demand.
    Series,
    /// |rho| < 0.925: bvnu = Φ(-h)Φ(-k) + scale Σ_i w_i exp(v_i hk - u_i (h²+k²)/2).
    Plackett {
        n: usize,
        scale: f64,
        w: [f64; MAX_NODES],
        u: [f64; MAX_NODES],
        v: [f64; MAX_NODES],
    },
    /// 0.925 <= |rho| < 1: Genz's expansion around |rho| = 1.
    NearOne {
        n: usize,
        /// sign of rho (+1 or -1)
        sign: f64,
        /// 1 - rho²
        as_: f64,
        /// sqrt(1 - rho²)
        a: f64,
        /// node weights times a/2
        wa: [f64; MAX_NODES],
        /// 1/xs_i
        inv_xs: [f64; MAX_NODES],
        /// xs_i
        xs: [f64; MAX_NODES],
        /// 1/rs_i
        inv_rs: [f64; MAX_NODES],
        /// xs_i / (2 (1 + rs_i)²)
        q: [f64; MAX_NODES],
    },
    /// |rho| = 1 (within rounding): X = ±Y.
    Perfect { sign: f64 },
}

/// The standardised bivariate normal with correlation `rho`, with its quadrature prepared.
///
/// # Example
/// ```
/// use riskcore::bvn::StdBvn;
/// let b = StdBvn::new(0.5);
/// // P(X > 0, Y > 0) = 1/4 + asin(rho)/(2π)
/// let exact = 0.25 + (0.5f64).asin() / (2.0 * std::f64::consts::PI);
/// assert!((b.upper(0.0, 0.0) - exact).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct StdBvn {
    rho: f64,
    kernel: Kernel,
}

impl StdBvn {
    /// Prepare the quadrature for correlation `rho` (clamped into [-1, 1]; NaN is treated as 0).
    pub fn new(rho: f64) -> Self {
        Self::build(rho, false)
    }

    fn build(rho: f64, force_plackett: bool) -> Self {
        let ar = if rho.is_nan() { 0.0 } else { rho.abs() };
        // Genz's node counts, except around |rho| = 1: there the expansion leaves a smooth remainder
        // that 12 nodes integrate to within 6e-14 of Genz's 20 (measured over 200k random rectangles,
        // 1 - |rho| from 0.075 down to 1e-13; the 20-node kernel is kept as the test reference), far
        // inside the core's 1e-9 contract, for 40 % fewer exponentials.
        let (xs_half, ws_half): (&[f64], &[f64]) = if ar < 0.3 {
            (&GL6_X, &GL6_W)
        } else if !(0.75..RHO_NEAR_ONE).contains(&ar) {
            (&GL12_X, &GL12_W)
        } else {
            (&GL20_X, &GL20_W)
        };
        Self::build_with_nodes(rho, force_plackett, xs_half, ws_half)
    }

    fn build_with_nodes(rho: f64, force_plackett: bool, xs_half: &[f64], ws_half: &[f64]) -> Self {
        let rho = if rho.is_nan() {
            0.0
        } else {
            rho.clamp(-1.0, 1.0)
        };
        let ar = rho.abs();
        // The kernel is built in place in the one returned value (no moves of its ~850 bytes).
        let mut out = StdBvn {
            rho,
            kernel: if ar < RHO_SERIES && !force_plackett {
                Kernel::Series
            } else if ar < RHO_NEAR_ONE {
                Kernel::Plackett {
                    n: 0,
                    scale: 0.0,
                    w: [0.0; MAX_NODES],
                    u: [0.0; MAX_NODES],
                    v: [0.0; MAX_NODES],
                }
            } else if ar < 1.0 {
                Kernel::NearOne {
                    n: 0,
                    sign: rho.signum(),
                    as_: 0.0,
                    a: 0.0,
                    wa: [0.0; MAX_NODES],
                    inv_xs: [0.0; MAX_NODES],
                    xs: [0.0; MAX_NODES],
                    inv_rs: [0.0; MAX_NODES],
                    q: [0.0; MAX_NODES],
                }
            } else {
                Kernel::Perfect { sign: rho.signum() }
            },
        };
        match &mut out.kernel {
            Kernel::Plackett { n, scale, w, u, v } => {
                let asr = rho.asin();
                let mut k = 0;
                for (&x, &wt) in xs_half.iter().zip(ws_half) {
                    for s in [1.0 + x, 1.0 - x] {
                        let sn = sin_small(asr * s * 0.5); // |arg| <= asin(0.925) < 1.2
                        let inv = 1.0 / (1.0 - sn * sn);
                        w[k] = wt;
                        u[k] = inv;
                        v[k] = sn * inv;
                        k += 1;
                    }
                }
                *n = k;
                *scale = asr / (4.0 * PI);
            }
            Kernel::NearOne {
                n,
                as_: as_out,
                a: a_out,
                wa,
                inv_xs,
                xs: xsv,
                inv_rs,
                q,
                ..
            } => {
                let as_ = (1.0 - rho) * (1.0 + rho);
                let a = as_.sqrt();
                let half_a = 0.5 * a;
                let mut k = 0;
                for (&x, &wt) in xs_half.iter().zip(ws_half) {
                    for is in [-1.0, 1.0] {
                        let t = half_a * (is * x + 1.0);
                        let xs = t * t;
                        let rs = (1.0 - xs).sqrt();
                        wa[k] = half_a * wt;
                        inv_xs[k] = 1.0 / xs;
                        xsv[k] = xs;
                        inv_rs[k] = 1.0 / rs;
                        q[k] = xs / (2.0 * (1.0 + rs) * (1.0 + rs));
                        k += 1;
                    }
                }
                *n = k;
                *as_out = as_;
                *a_out = a;
            }
            Kernel::Series | Kernel::Perfect { .. } => {}
        }
        out
    }

    /// A kernel on Plackett's integral whatever |rho| < [`RHO_NEAR_ONE`] (the orthants of the series
    /// range).
    fn plackett(rho: f64) -> Self {
        Self::build(rho, true)
    }

    /// The correlation this kernel was built for (after clamping).
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// Upper orthant P(X > h, Y > k) (Genz's BVNU). Infinite limits are allowed, NaN is not.
    pub fn upper(&self, h: f64, k: f64) -> f64 {
        if h == f64::INFINITY || k == f64::INFINITY {
            return 0.0;
        }
        if h == f64::NEG_INFINITY {
            return if k == f64::NEG_INFINITY {
                1.0
            } else {
                norm_cdf(-k)
            };
        }
        if k == f64::NEG_INFINITY {
            return norm_cdf(-h);
        }
        self.upper_finite(h, k)
    }

    /// [`StdBvn::upper`] for finite h, k.
    #[inline]
    fn upper_finite(&self, h: f64, k: f64) -> f64 {
        let (h, k) = (
            h.clamp(-STD_LIMIT_FAR, STD_LIMIT_FAR),
            k.clamp(-STD_LIMIT_FAR, STD_LIMIT_FAR),
        );
        match &self.kernel {
            Kernel::Series => {
                if self.rho.abs() < RHO_ZERO {
                    norm_cdf(-h) * norm_cdf(-k)
                } else {
                    StdBvn::plackett(self.rho).upper_finite(h, k)
                }
            }
            Kernel::Plackett { n, scale, w, u, v } => {
                let hk = h * k;
                let hs = 0.5 * (h * h + k * k);
                let mut sum = 0.0;
                for i in 0..*n {
                    sum += w[i] * exp(v[i] * hk - u[i] * hs);
                }
                (sum * scale + norm_cdf(-h) * norm_cdf(-k)).clamp(0.0, 1.0)
            }
            Kernel::NearOne {
                n,
                sign,
                as_,
                a,
                wa,
                inv_xs,
                xs,
                inv_rs,
                q,
            } => {
                let (as_, a, sign) = (*as_, *a, *sign);
                let k2 = k * sign;
                let hk = h * k2;
                let bs = (h - k2) * (h - k2);
                let c = (4.0 - hk) / 8.0;
                let d = (12.0 - hk) / 16.0;
                let mut bvn = a
                    * exp(-(bs / as_ + hk) / 2.0)
                    * (1.0 - c * (bs - as_) * (1.0 - d * bs / 5.0) / 3.0 + c * d * as_ * as_ / 5.0);
                if hk > -160.0 {
                    let b = bs.sqrt();
                    bvn -= exp(-hk / 2.0)
                        * (2.0 * PI).sqrt()
                        * norm_cdf(-b / a)
                        * b
                        * (1.0 - c * bs * (1.0 - d * bs / 5.0) / 3.0);
                }
                for i in 0..*n {
                    let asr = -(bs * inv_xs[i] + hk) / 2.0;
                    if asr > -100.0 {
                        bvn += wa[i]
                            * exp(asr)
                            * (exp(-hk * q[i]) * inv_rs[i] - (1.0 + c * xs[i] * (1.0 + d * xs[i])));
                    }
                }
                bvn = -bvn / (2.0 * PI);
                let p = if sign > 0.0 {
                    bvn + norm_cdf(-h.max(k2))
                } else {
                    let mut p = -bvn;
                    if k2 > h {
                        p += if h < 0.0 {
                            norm_cdf(k2) - norm_cdf(h)
                        } else {
                            norm_cdf(-h) - norm_cdf(-k2)
                        };
                    }
                    p
                };
                p.clamp(0.0, 1.0)
            }
            Kernel::Perfect { sign } => {
                if *sign > 0.0 {
                    norm_cdf(-h.max(k))
                } else {
                    // X = -Y: X > h and -X > k, i.e. h < X < -k.
                    (norm_cdf(-k) - norm_cdf(h)).max(0.0)
                }
            }
        }
    }

    /// P(a1 < X < b1, a2 < Y < b2) for the standardised pair (finite or infinite limits, a <= b).
    pub fn rectangle(&self, a1: f64, b1: f64, a2: f64, b2: f64) -> f64 {
        if !(a1 < b1 && a2 < b2) {
            return 0.0;
        }
        if a1.is_finite() && b1.is_finite() && a2.is_finite() && b2.is_finite() {
            return self.rectangle_finite(a1, b1, a2, b2);
        }
        let p = self.upper(a1, a2) - self.upper(b1, a2) - self.upper(a1, b2) + self.upper(b1, b2);
        p.clamp(0.0, 1.0)
    }

    /// [`StdBvn::rectangle`] for finite limits (the hot path). In Plackett's branch the four corner
    /// integrals share one quadrature loop and the product term is formed from 1-D differences.
    #[inline(always)]
    pub fn rectangle_finite(&self, a1: f64, b1: f64, a2: f64, b2: f64) -> f64 {
        // Each kernel clamps the limits at STD_LIMIT_FAR once: the series and `upper_finite` do it
        // themselves, the two quadratures here.
        match &self.kernel {
            Kernel::Series => tetrachoric_rectangle(a1, b1, a2, b2, self.rho),
            Kernel::Plackett { n, scale, w, u, v } => {
                let [a1, b1, a2, b2] = far_clamp4([a1, b1, a2, b2]);
                // The four corners side by side, so each node's four exponentials vectorise.
                let hk = [a1 * a2, b1 * a2, a1 * b2, b1 * b2];
                let hs = [
                    0.5 * (a1 * a1 + a2 * a2),
                    0.5 * (b1 * b1 + a2 * a2),
                    0.5 * (a1 * a1 + b2 * b2),
                    0.5 * (b1 * b1 + b2 * b2),
                ];
                let acc = plackett_corners(&w[..*n], &u[..*n], &v[..*n], hk, hs);
                let sum = (acc[0] - acc[1]) - (acc[2] - acc[3]);
                let (q, _) = normal_tail4([a1, b1, a2, b2]);
                let base = interval_from_tails(a1, b1, q[0], q[1])
                    * interval_from_tails(a2, b2, q[2], q[3]);
                (base + scale * sum).clamp(0.0, 1.0)
            }
            Kernel::NearOne {
                n,
                sign,
                as_,
                a,
                wa,
                inv_xs,
                xs,
                inv_rs,
                q,
            } => {
                let nodes = NearOneNodes {
                    wa: &wa[..*n],
                    inv_xs: &inv_xs[..*n],
                    xs: &xs[..*n],
                    inv_rs: &inv_rs[..*n],
                    q: &q[..*n],
                };
                near_one_rectangle(&nodes, *sign, *as_, *a, far_clamp4([a1, b1, a2, b2]))
            }
            _ => {
                let p = self.upper_finite(a1, a2)
                    - self.upper_finite(b1, a2)
                    - self.upper_finite(a1, b2)
                    + self.upper_finite(b1, b2);
                p.clamp(0.0, 1.0)
            }
        }
    }
}

/// P(a1 < X < b1, a2 < Y < b2) for the standardised pair with correlation `rho` (|rho| < 1, finite
/// limits) by the tetrachoric series
///
/// P = I1 I2 + Σ_{n>=1} rho^n / n! D_n(a1, b1) D_n(a2, b2),  D_n(a, b) = φ(a) He_{n-1}(a) - φ(b) He_{n-1}(b),
///
/// (the expansion of the bivariate density in Hermite polynomials, integrated term by term), with
/// I = Φ(b) - Φ(a) and He the probabilists' Hermite polynomials, run as φ He by their recurrence.
/// The terms stop when the rest is proven below [`SERIES_TOLERANCE`]: by Cramér's inequality
/// |φ(x) He_{n-1}(x)| <= K √((n-1)!) e^(-x²/4) / √(2π), so term n is at most
/// K² E1 E2 |rho|^n / (2π n) with E = e^(-a²/4) + e^(-b²/4), and the terms after the N-th sum to at
/// most K² E1 E2 |rho|^(N+1) / (2π (N+1) (1 - |rho|)). Meant for small |rho| (below [`RHO_SERIES`] it
/// needs at most 22 terms); correct for any |rho| < 1 but slow near 1.
///
/// # Example
/// ```
/// use riskcore::bvn::{StdBvn, tetrachoric_rectangle};
/// let (a1, b1, a2, b2, rho) = (-1.2, 0.7, -0.3, 2.1, 0.25);
/// // Against Plackett's quadrature, by inclusion-exclusion of four orthants.
/// let k = StdBvn::new(rho);
/// let q = k.upper(a1, a2) - k.upper(b1, a2) - k.upper(a1, b2) + k.upper(b1, b2);
/// assert!((tetrachoric_rectangle(a1, b1, a2, b2, rho) - q).abs() < 1e-13);
/// ```
#[inline(always)]
pub fn tetrachoric_rectangle(a1: f64, b1: f64, a2: f64, b2: f64, rho: f64) -> f64 {
    // One series for one and for three rectangles (the unused slots cost lanes, not terms): the
    // single form is the `etp` mode's and the public API's, not the paper mode's hot path.
    tetrachoric_rectangles(&[[a1, b1, a2, b2], [0.0; 4], [0.0; 4]], 1, rho)[0]
}

/// Up to three standardised rectangles with the same correlation (|rho| < 1, finite limits) at
/// once by the tetrachoric series of [`tetrachoric_rectangle`]: each rectangle's four limits run side
/// by side in every step (one four-lane pass per rectangle for the tails, densities and Hermite
/// recurrences), and the terms stop when every rectangle's rest is proven below
/// [`SERIES_TOLERANCE`]. `rects[r]` = [a1, b1, a2, b2];
/// only the first `n` (1..=3) are integrated, the others return 0. The paper mode's three agent
/// points share one covariance, so their three rectangles share rho.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane-indexed loops are what the vectoriser packs
pub fn tetrachoric_rectangles(rects: &[[f64; 4]; 3], n: usize, rho: f64) -> [f64; 3] {
    // Only the first n rectangles, each one four-lane pass (one kept point in five on the stress
    // workload, so a fixed three would be a fifth of the lanes wasted). An unused slot of the
    // twelve-lane version (limits 40: tails clamped at e^-708) could not raise `scale`, whose
    // every rectangle has e1, e2 >= that clamp's, so the results are the same bits.
    // One compiled loop per rectangle count (fixed sizes: the rectangle loops unrolled).
    match n {
        0 => [0.0; 3],
        1 => rectangles_series::<1>(rects, rho),
        2 => rectangles_series::<2>(rects, rho),
        _ => rectangles_series::<3>(rects, rho),
    }
}

/// [`tetrachoric_rectangles`] of the first `R` rectangles (the others return 0).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane-indexed loops are what the vectoriser packs
fn rectangles_series<const R: usize>(rects: &[[f64; 4]; 3], rho: f64) -> [f64; 3] {
    let mut clamped = [[0.0; 4]; 3];
    for r in 0..R {
        clamped[r] = far_clamp4(rects[r]);
    }
    let rects = &clamped;
    let mut q = [[0.0; 4]; 3];
    let mut g = [[0.0; 4]; 3];
    for r in 0..R {
        (q[r], g[r]) = normal_tail4(rects[r]);
    }
    let ar = rho.abs();
    let mut base = [0.0; 3];
    let mut scale = 0.0f64;
    for r in 0..R {
        let (x, q) = (&rects[r], &q[r]);
        base[r] = interval_from_tails(x[0], x[1], q[0], q[1])
            * interval_from_tails(x[2], x[3], q[2], q[3]);
        let e1 = g[r][0].sqrt() + g[r][1].sqrt();
        let e2 = g[r][2].sqrt() + g[r][3].sqrt();
        scale = scale.max(CRAMER_K * CRAMER_K * e1 * e2 / (2.0 * PI * (1.0 - ar)));
    }
    let mut sum = [0.0; 3];
    if ar >= RHO_ZERO {
        let mut g_prev = [[0.0; 4]; 3];
        let mut coef = 1.0;
        let mut arn1 = ar;
        let mut k = 0usize;
        while scale * arn1 / (k + 1) as f64 > SERIES_TOLERANCE {
            if k > 0 {
                let km1 = (k - 1) as f64;
                // Four lanes per loop (one rectangle's limits): what the vectoriser reliably packs.
                for r in 0..R {
                    for l in 0..4 {
                        let next = rects[r][l] * g[r][l] - km1 * g_prev[r][l];
                        g_prev[r][l] = g[r][l];
                        g[r][l] = next;
                    }
                }
            }
            k += 1;
            coef *= rho / k as f64;
            for r in 0..R {
                let g = &g[r];
                sum[r] += coef * (g[0] - g[1]) * (g[2] - g[3]);
            }
            arn1 *= ar;
        }
    }
    let mut out = [0.0; 3];
    for r in 0..R {
        out[r] = (base[r] + sum[r] / (2.0 * PI)).clamp(0.0, 1.0);
    }
    out
}

/// Elements per batch of [`tetrachoric_batch`]: eight f64 lanes fill one AVX-512 register (two AVX2
/// ones).
pub const SERIES_LANES: usize = 8;

/// One element of a [`tetrachoric_batch`]: up to three standardised rectangles [a1, b1, a2, b2] that
/// share the correlation `rho`, as for [`tetrachoric_rectangles`] (only the first `n` count).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SeriesElement {
    /// The rectangles (slots past `n` are ignored).
    pub rects: [[f64; 4]; 3],
    /// How many rectangles count (1..=3; 0 for an empty lane).
    pub n: usize,
    /// The correlation (|rho| < 1).
    pub rho: f64,
}

/// [`tetrachoric_rectangles`] of [`SERIES_LANES`] independent elements at once, structure of
/// arrays: lane l holds element l, so every step of the series (the tails, the Hermite recurrences,
/// the term sums) is one pass over full vector registers instead of three quarter-filled ones per
/// element, and the loop control is paid once per batch. Each lane runs exactly the operations of
/// the one-element code in the same order, and a lane whose proven rest is below
/// [`SERIES_TOLERANCE`] stops adding terms (a blend, not a branch) while others go on: every lane's
/// result is bit for bit [`tetrachoric_rectangles`] of its element (tested). Empty lanes (`n` = 0)
/// return zeros.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane-indexed loops are what the vectoriser packs
pub fn tetrachoric_batch(elements: &[SeriesElement; SERIES_LANES]) -> [[f64; 3]; SERIES_LANES] {
    const L: usize = SERIES_LANES;
    // x[i][l]: limit i (rectangle i / 4, limit i % 4) of element l; unused slots 40 sigma out, as in
    // the one-element code.
    let mut x = [[40.0; L]; 12];
    let mut rho = [0.0; L];
    for (l, e) in elements.iter().enumerate() {
        for r in 0..e.n.min(3) {
            for i in 0..4 {
                x[4 * r + i][l] = e.rects[r][i].clamp(-STD_LIMIT_FAR, STD_LIMIT_FAR);
            }
        }
        rho[l] = e.rho;
    }
    // Rectangles no lane uses are skipped altogether: their slots' tails (40 sigma out, clamped
    // at e^-708) could not raise any lane's `scale` (see `tetrachoric_rectangles`), and their
    // results are zeroed below.
    let used = elements.iter().map(|e| e.n.min(3)).max().unwrap_or(0);
    let mut q = [[0.0; L]; 12];
    let mut g = [[0.0; L]; 12];
    for i in 0..4 * used {
        (q[i], g[i]) = crate::fastmath::normal_tail_lanes(x[i]);
    }
    let mut ar = [0.0; L];
    for l in 0..L {
        ar[l] = rho[l].abs();
    }
    let mut base = [[0.0; L]; 3];
    let mut scale = [0.0f64; L];
    for r in 0..used {
        let i = 4 * r;
        for l in 0..L {
            base[r][l] = interval_from_tails(x[i][l], x[i + 1][l], q[i][l], q[i + 1][l])
                * interval_from_tails(x[i + 2][l], x[i + 3][l], q[i + 2][l], q[i + 3][l]);
            let e1 = g[i][l].sqrt() + g[i + 1][l].sqrt();
            let e2 = g[i + 2][l].sqrt() + g[i + 3][l].sqrt();
            scale[l] = scale[l].max(CRAMER_K * CRAMER_K * e1 * e2 / (2.0 * PI * (1.0 - ar[l])));
        }
    }
    let mut active = [false; L];
    for l in 0..L {
        active[l] = ar[l] >= RHO_ZERO && elements[l].n > 0;
    }
    // The terms over the used rectangles only, each count its own compiled loop (fixed sizes keep
    // the recurrences in registers).
    let sum = match used {
        1 => series_sums::<1>(&x, g, &rho, &ar, &scale, active),
        2 => series_sums::<2>(&x, g, &rho, &ar, &scale, active),
        3 => series_sums::<3>(&x, g, &rho, &ar, &scale, active),
        _ => [[0.0; L]; 3],
    };
    // The results in lanes first (full-width divisions), then transposed with the unused slots
    // zeroed by a select: finishing element by element over its `n` rectangles compiled to two
    // gathers per element.
    let mut p = [[0.0; L]; 3];
    for r in 0..3 {
        for l in 0..L {
            p[r][l] = (base[r][l] + sum[r][l] / (2.0 * PI)).clamp(0.0, 1.0);
        }
    }
    let mut out = [[0.0; 3]; L];
    for (l, e) in elements.iter().enumerate() {
        let n = e.n.min(3);
        for r in 0..3 {
            out[l][r] = if r < n { p[r][l] } else { 0.0 };
        }
    }
    out
}

/// The correlation terms of [`tetrachoric_batch`] for its first `R` rectangles (slots 0..4R of `x`
/// and `g`, the tails' e^(-x²/2)): each lane adds terms while its proven rest exceeds
/// [`SERIES_TOLERANCE`], with the one-element code's operations in its order.
#[inline(always)]
#[allow(clippy::needless_range_loop)] // lane-indexed loops are what the vectoriser packs
fn series_sums<const R: usize>(
    x: &[[f64; SERIES_LANES]; 12],
    mut g: [[f64; SERIES_LANES]; 12],
    rho: &[f64; SERIES_LANES],
    ar: &[f64; SERIES_LANES],
    scale: &[f64; SERIES_LANES],
    mut active: [bool; SERIES_LANES],
) -> [[f64; SERIES_LANES]; 3] {
    const L: usize = SERIES_LANES;
    let mut sum = [[0.0; L]; 3];
    let mut g_prev = [[0.0; L]; 12];
    let mut coef = [1.0; L];
    let mut arn1 = *ar;
    let mut k = 0usize;
    loop {
        let kp1 = (k + 1) as f64;
        let mut any = false;
        for l in 0..L {
            active[l] = active[l] && scale[l] * arn1[l] / kp1 > SERIES_TOLERANCE;
            any |= active[l];
        }
        if !any {
            break;
        }
        if k > 0 {
            let km1 = (k - 1) as f64;
            for i in 0..4 * R {
                for l in 0..L {
                    let next = x[i][l] * g[i][l] - km1 * g_prev[i][l];
                    g_prev[i][l] = g[i][l];
                    g[i][l] = next;
                }
            }
        }
        k += 1;
        let kf = k as f64;
        for l in 0..L {
            coef[l] *= rho[l] / kf;
        }
        for r in 0..R {
            let i = 4 * r;
            for l in 0..L {
                let term = coef[l] * (g[i][l] - g[i + 1][l]) * (g[i + 2][l] - g[i + 3][l]);
                let next = sum[r][l] + term;
                sum[r][l] = if active[l] { next } else { sum[r][l] };
            }
        }
        for l in 0..L {
            arn1[l] *= ar[l];
        }
    }
    sum
}

/// [`tetrachoric_batch`] compiled for AVX-512 (eight lanes per register), for callers compiled for a
/// lower level: the branch and bound runs faster as an AVX2 build on the Xeon we measured (a 512-bit
/// build of it was 7-19 % slower), while this kernel gains from the full width.
///
/// # Safety
/// The CPU must have AVX-512 F/VL/DQ, AVX2 and FMA ([`crate::isa::Isa::Avx512`] available).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
pub unsafe fn tetrachoric_batch_avx512(
    elements: &[SeriesElement; SERIES_LANES],
) -> [[f64; 3]; SERIES_LANES] {
    tetrachoric_batch(elements)
}

/// Σ_i w_i exp(v_i hk_c - u_i hs_c) for the four corners c (the quadrature of Plackett's integral).
#[inline(always)]
fn plackett_corners_generic(
    w: &[f64],
    u: &[f64],
    v: &[f64],
    hk: [f64; 4],
    hs: [f64; 4],
) -> [f64; 4] {
    let mut acc = [0.0; 4];
    for ((&wi, &ui), &vi) in w.iter().zip(u).zip(v) {
        let e = exp4([
            vi * hk[0] - ui * hs[0],
            vi * hk[1] - ui * hs[1],
            vi * hk[2] - ui * hs[2],
            vi * hk[3] - ui * hs[3],
        ]);
        for c in 0..4 {
            acc[c] += wi * e[c];
        }
    }
    acc
}

/// [`plackett_corners_generic`] compiled for AVX2 + FMA (4 lanes). Its normal tails' `mul_add`
/// steps are one FMA instruction here and libm's correctly rounded `fma` in the generic build, and
/// Rust never contracts a plain `a * b + c`, so the result is bit-identical to the generic build.
/// (With AVX2 alone every `mul_add` was a libm call: the closed loop's score p99 grew by 10-27 %
/// until FMA was enabled here too.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn plackett_corners_avx2(w: &[f64], u: &[f64], v: &[f64], hk: [f64; 4], hs: [f64; 4]) -> [f64; 4] {
    plackett_corners_generic(w, u, v, hk, hs)
}

/// Runtime dispatch to the widest vector unit available.
#[inline]
fn plackett_corners(w: &[f64], u: &[f64], v: &[f64], hk: [f64; 4], hs: [f64; 4]) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { plackett_corners_avx2(w, u, v, hk, hs) };
        }
    }
    plackett_corners_generic(w, u, v, hk, hs)
}

/// The quadrature nodes of Genz's expansion around |rho| = 1 (see [`Kernel::NearOne`]).
struct NearOneNodes<'a> {
    wa: &'a [f64],
    inv_xs: &'a [f64],
    xs: &'a [f64],
    inv_rs: &'a [f64],
    q: &'a [f64],
}

/// The rectangle [a1, b1] x [a2, b2] for 0.925 <= |rho| < 1: the four corner orthants of Genz's
/// expansion around |rho| = 1 side by side, lane by lane with the branches as selects, so that every
/// node's two exponentials run as one vector instruction each for all four corners (the scalar
/// corner-by-corner form, [`StdBvn::upper_finite`], spent about 170 scalar exponentials per
/// rectangle; near-one covariances are common in planning: elongated predictions at 45 degrees to
/// the AV). The 1-D normal terms come from tails of |x| ([`normal_tail4`]), one call for the four
/// limits.
#[inline(always)]
fn near_one_rectangle(nodes: &NearOneNodes<'_>, sign: f64, as_: f64, a: f64, lim: [f64; 4]) -> f64 {
    let [a1, b1, a2, b2] = lim;
    let h = [a1, b1, a1, b1];
    let k = [a2, a2, b2, b2];
    let mut k2 = [0.0; 4];
    let mut hk = [0.0; 4];
    let mut bs = [0.0; 4];
    let mut c = [0.0; 4];
    let mut d = [0.0; 4];
    let mut e_arg = [0.0; 4];
    let mut tail_arg = [0.0; 4];
    let mut half_hk = [0.0; 4];
    let mut b = [0.0; 4];
    for l in 0..4 {
        k2[l] = k[l] * sign;
        hk[l] = h[l] * k2[l];
        bs[l] = (h[l] - k2[l]) * (h[l] - k2[l]);
        c[l] = (4.0 - hk[l]) / 8.0;
        d[l] = (12.0 - hk[l]) / 16.0;
        e_arg[l] = -(bs[l] / as_ + hk[l]) / 2.0;
        b[l] = bs[l].sqrt();
        tail_arg[l] = b[l] / a;
        // Selected away below (hk <= -160); clamped so that no lane computes an infinity.
        half_hk[l] = (-hk[l] / 2.0).min(80.0);
    }
    let e0 = exp4(e_arg);
    let e1 = exp4(half_hk);
    let (tail_b, _) = normal_tail4(tail_arg); // Φ(-b/a), b >= 0
    let mut bvn = [0.0; 4];
    for l in 0..4 {
        bvn[l] = a
            * e0[l]
            * (1.0 - c[l] * (bs[l] - as_) * (1.0 - d[l] * bs[l] / 5.0) / 3.0
                + c[l] * d[l] * as_ * as_ / 5.0);
        let far = e1[l]
            * (2.0 * PI).sqrt()
            * tail_b[l]
            * b[l]
            * (1.0 - c[l] * bs[l] * (1.0 - d[l] * bs[l] / 5.0) / 3.0);
        if hk[l] > -160.0 {
            bvn[l] -= far;
        }
    }
    for i in 0..nodes.wa.len() {
        let mut asr = [0.0; 4];
        let mut qarg = [0.0; 4];
        for l in 0..4 {
            asr[l] = -(bs[l] * nodes.inv_xs[i] + hk[l]) / 2.0;
            qarg[l] = -hk[l] * nodes.q[i];
        }
        let ea = exp4(asr);
        let eq = exp4(qarg);
        for l in 0..4 {
            let term = nodes.wa[i]
                * ea[l]
                * (eq[l] * nodes.inv_rs[i]
                    - (1.0 + c[l] * nodes.xs[i] * (1.0 + d[l] * nodes.xs[i])));
            if asr[l] > -100.0 {
                bvn[l] += term;
            }
        }
    }
    // Tails Q(|x|) of the four limits; k2 = ±k has the same |k|.
    let (tails, _) = normal_tail4(lim);
    let tail_h = [tails[0], tails[1], tails[0], tails[1]];
    let tail_k = [tails[2], tails[2], tails[3], tails[3]];
    let mut corner = [0.0; 4];
    for l in 0..4 {
        let v = -bvn[l] / (2.0 * PI);
        corner[l] = if sign > 0.0 {
            // Φ(-max(h, k2)) from the tail of the larger limit
            let (m, t) = if h[l] >= k2[l] {
                (h[l], tail_h[l])
            } else {
                (k2[l], tail_k[l])
            };
            v + if m >= 0.0 { t } else { 1.0 - t }
        } else {
            let mut p = -v;
            if k2[l] > h[l] {
                p += interval_from_tails(h[l], k2[l], tail_h[l], tail_k[l]);
            }
            p
        };
        corner[l] = corner[l].clamp(0.0, 1.0);
    }
    ((corner[0] - corner[1]) - corner[2] + corner[3]).clamp(0.0, 1.0)
}

/// Φ(b) - Φ(a) for a < b from the tails qa = Φ(-|a|), qb = Φ(-|b|) ([`normal_tail4`]): a difference
/// of tails on one side (no cancellation), or one minus both tails across 0.
#[inline(always)]
fn interval_from_tails(a: f64, b: f64, qa: f64, qb: f64) -> f64 {
    let d = if a >= 0.0 {
        qa - qb
    } else if b <= 0.0 {
        qb - qa
    } else {
        1.0 - qa - qb
    };
    d.max(0.0)
}

/// Φ(b) - Φ(a) for a < b, computed on the side of the tail where it does not cancel.
#[inline(always)]
fn interval(a: f64, b: f64) -> f64 {
    if a > 0.0 {
        norm_cdf(-a) - norm_cdf(-b)
    } else {
        norm_cdf(b) - norm_cdf(a)
    }
}

/// Standardised bivariate normal CDF P(X < h, Y < k) with correlation `rho` (clamped into [-1, 1]).
///
/// # Example
/// ```
/// use riskcore::bvn::bvn_cdf;
/// assert!((bvn_cdf(0.0, 0.0, 0.0) - 0.25).abs() < 1e-15);
/// assert!((bvn_cdf(1.0, f64::INFINITY, 0.3) - riskcore::bvn::norm_cdf(1.0)).abs() < 1e-15);
/// ```
pub fn bvn_cdf(h: f64, k: f64, rho: f64) -> f64 {
    StdBvn::new(rho).upper(-h, -k)
}

/// P(lower < X < upper) for X ~ N(mean, cov) in 2-D (a rectangle aligned with the coordinate axes).
///
/// `cov` must be symmetric positive semi-definite (the off-diagonal used is the mean of the two
/// entries). A zero variance makes that coordinate deterministic: the result is the other coordinate's
/// interval probability when the mean lies inside the closed interval, else 0. Empty rectangles give 0.
///
/// # Example
/// ```
/// use riskcore::bvn::bvn_rectangle;
/// // The unit-variance mass of the box [-1, 1]², independent coordinates: (Φ(1) - Φ(-1))².
/// let p = bvn_rectangle([-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]]);
/// assert!((p - 0.682689492137086_f64.powi(2)).abs() < 1e-12);
/// ```
pub fn bvn_rectangle(lower: [f64; 2], upper: [f64; 2], mean: [f64; 2], cov: [[f64; 2]; 2]) -> f64 {
    if !(lower[0] < upper[0] && lower[1] < upper[1]) {
        return 0.0;
    }
    let vx = cov[0][0].max(0.0);
    let vy = cov[1][1].max(0.0);
    let sx = vx.sqrt();
    let sy = vy.sqrt();
    let inside = |i: usize| lower[i] <= mean[i] && mean[i] <= upper[i];
    let std_interval = |i: usize, s: f64| {
        let a = (lower[i] - mean[i]) / s;
        let b = (upper[i] - mean[i]) / s;
        interval(a, b)
    };
    match (sx > 0.0, sy > 0.0) {
        (false, false) => f64::from(u8::from(inside(0) && inside(1))),
        (false, true) => {
            if inside(0) {
                std_interval(1, sy)
            } else {
                0.0
            }
        }
        (true, false) => {
            if inside(1) {
                std_interval(0, sx)
            } else {
                0.0
            }
        }
        (true, true) => {
            let rho = 0.5 * (cov[0][1] + cov[1][0]) / (sx * sy);
            let kernel = StdBvn::new(rho);
            kernel.rectangle(
                (lower[0] - mean[0]) / sx,
                (upper[0] - mean[0]) / sx,
                (lower[1] - mean[1]) / sy,
                (upper[1] - mean[1]) / sy,
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::Xorshift;

    #[test]
    fn regression_huge_standardised_limits_gave_nan() {
        // Session 39: a covariance of about 1e-78 m² (the repro: [[2, -1.6], [-1.6, 1.4]] * 1e-78, rho
        // -0.956) standardises a 1 m offset to ~1e39, where the near-one expansion's polynomial
        // (~h^8) overflowed and 0 * inf gave NaN; `score_candidates` then counted P as 0 though the
        // mean boxes overlapped. Every kernel, every scale of limit: finite, in [0, 1], and equal
        // (within the kernels' 1e-13) to the same rectangle with its far limits made infinite.
        let rhos = [
            0.0,
            0.3,
            -0.45,
            0.6,
            -0.8,
            0.92,
            -0.93,
            0.956,
            -0.999,
            1.0 - 1e-12,
            -1.0,
        ];
        let inner = [-0.7, 0.4, -1.3, 2.1];
        let mut bad = Vec::new();
        for &rho in &rhos {
            let k = StdBvn::new(rho);
            for e in [1, 2, 4, 8, 16, 38, 39, 60, 100, 154, 160, 200, 300, 307] {
                let far = 10f64.powi(e);
                for mask in 1u32..16 {
                    // Each limit in `mask` is far (towards its own side), the others near.
                    let mut lim = inner;
                    let mut inf = inner;
                    for (i, (l, f)) in lim.iter_mut().zip(inf.iter_mut()).enumerate() {
                        if mask & (1 << i) != 0 {
                            let side = if i % 2 == 0 { -1.0 } else { 1.0 };
                            *l = side * far;
                            *f = side * f64::INFINITY;
                        }
                    }
                    let p = k.rectangle_finite(lim[0], lim[1], lim[2], lim[3]);
                    let want = k.rectangle(inf[0], inf[1], inf[2], inf[3]);
                    if !((0.0..=1.0).contains(&p) && (p - want).abs() <= 2e-13) {
                        bad.push(format!("rho {rho}, limits {lim:?}: {p} against {want}"));
                    }
                    let cdf = bvn_cdf(lim[1], lim[3], rho);
                    if !(0.0..=1.0).contains(&cdf) {
                        bad.push(format!("rho {rho}, cdf at {lim:?}: {cdf}"));
                    }
                }
            }
        }
        assert!(
            bad.is_empty(),
            "{} failures:\n{}",
            bad.len(),
            bad.join("\n")
        );
    }

    #[test]
    fn orthant_at_zero_matches_sheppard() {
        for &r in &[
            -0.999, -0.95, -0.9, -0.5, -0.2, 0.0, 0.1, 0.4, 0.8, 0.93, 0.99, 1.0, -1.0,
        ] {
            let exact = 0.25 + f64::asin(r) / (2.0 * PI);
            assert!((bvn_cdf(0.0, 0.0, r) - exact).abs() < 1e-14, "rho {r}");
        }
    }

    /// The random rectangles and correlations of the sweeps below.
    impl Xorshift {
        /// Centres in [-span/2, span/2) and half-widths in [0.01, 0.01 + width): (c1, c2, w1, w2).
        fn random_box(&mut self, span: f64, width: f64) -> (f64, f64, f64, f64) {
            let c1 = span * self.uniform() - 0.5 * span;
            let c2 = span * self.uniform() - 0.5 * span;
            let w1 = 0.01 + width * self.uniform();
            let w2 = 0.01 + width * self.uniform();
            (c1, c2, w1, w2)
        }

        /// A correlation of the near-one kernel: 1 - |rho| log-uniform in [0.075^12, 0.075).
        fn near_one_rho(&mut self, positive: bool) -> f64 {
            let ar = 1.0 - (0.075f64).powf(1.0 + 11.0 * self.uniform());
            if positive { ar } else { -ar }
        }
    }

    /// The rectangle from its four corner orthants, one [`StdBvn::upper_finite`] each.
    fn corner_orthants(k: &StdBvn, a1: f64, b1: f64, a2: f64, b2: f64) -> f64 {
        (k.upper_finite(a1, a2) - k.upper_finite(b1, a2) - k.upper_finite(a1, b2)
            + k.upper_finite(b1, b2))
        .clamp(0.0, 1.0)
    }

    #[test]
    fn tetrachoric_series_matches_the_quadrature() {
        // Rectangles near and far, wide and narrow, every |rho| of the series range and beyond it.
        let mut worst = 0.0f64;
        let mut rng = Xorshift(0x9e37_79b9_7f4a_7c15);
        for _ in 0..20_000 {
            let (c1, c2, w1, w2) = rng.random_box(16.0, 6.0);
            let rho = 1.2 * rng.uniform() - 0.6;
            let (a1, b1, a2, b2) = (c1 - w1, c1 + w1, c2 - w2, c2 + w2);
            let quad = corner_orthants(&StdBvn::plackett(rho), a1, b1, a2, b2);
            let series = tetrachoric_rectangle(a1, b1, a2, b2, rho);
            worst = worst.max((series - quad).abs());
            // The three-at-once version, in every slot and beside other rectangles.
            let other = [c2 - w2, c2 + w2, c1 - 0.3 * w1, c1 + w1];
            let three = tetrachoric_rectangles(&[other, [a1, b1, a2, b2], other], 3, rho);
            worst = worst.max((three[1] - quad).abs());
            assert_eq!(
                tetrachoric_rectangles(&[[a1, b1, a2, b2], other, other], 1, rho)[1..],
                [0.0, 0.0]
            );
        }
        // The truncation bound is 1e-13; the quadrature's own error is about 1e-15.
        assert!(worst < 1e-13, "worst difference {worst:e}");
    }

    #[test]
    fn series_batch_is_the_one_element_series_bit_for_bit() {
        // Lanes with different rho (some below RHO_ZERO, so no terms), 1 to 3 rectangles, empty
        // lanes, and rectangles near and far, so that lanes stop after different numbers of terms.
        // Batches whose lanes use at most 1, 2 or 3 rectangles (the kernel skips the slots no lane
        // uses), and some with empty lanes only.
        let mut rng = Xorshift(0x51ed_2701_f00d_beef);
        for round in 0..6_000 {
            let most = round % 4; // the batch's largest rectangle count
            let mut batch = [SeriesElement::default(); SERIES_LANES];
            for (l, e) in batch.iter_mut().enumerate() {
                let n = (round + l) % (most + 1); // 0 = an empty lane
                let rho = match (round + 3 * l) % 5 {
                    0 => 1e-14 * rng.uniform(),
                    1 => 0.999 * (2.0 * rng.uniform() - 1.0),
                    _ => RHO_SERIES * (2.0 * rng.uniform() - 1.0),
                };
                let mut rects = [[0.0; 4]; 3];
                for r in rects.iter_mut().take(n) {
                    let (c1, c2, w1, w2) = rng.random_box(16.0, 6.0);
                    *r = [c1 - w1, c1 + w1, c2 - w2, c2 + w2];
                }
                *e = SeriesElement { rects, n, rho };
            }
            let out = tetrachoric_batch(&batch);
            for (e, got) in batch.iter().zip(out) {
                let want = if e.n == 0 {
                    [0.0; 3]
                } else {
                    tetrachoric_rectangles(&e.rects, e.n, e.rho)
                };
                assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits), "{e:?}");
            }
        }
    }

    #[test]
    fn near_one_rectangle_matches_the_corner_orthants() {
        // The four corners side by side against the corner-by-corner orthants, both signs, rho up to
        // 1 - 1e-12, limits near and far (some with hk below the -160 cut-off).
        let mut worst = 0.0f64;
        let mut rng = Xorshift(0x2545_f491_4f6c_dd1d);
        for i in 0..20_000 {
            let (c1, c2, w1, w2) = rng.random_box(30.0, 8.0);
            let rho = rng.near_one_rho(i % 2 == 0);
            let k = StdBvn::new(rho);
            assert!(matches!(k.kernel, Kernel::NearOne { .. }), "rho {rho}");
            let (a1, b1, a2, b2) = (c1 - w1, c1 + w1, c2 - w2, c2 + w2);
            let corners = corner_orthants(&k, a1, b1, a2, b2);
            let p = k.rectangle_finite(a1, b1, a2, b2);
            assert!((0.0..=1.0).contains(&p));
            worst = worst.max((p - corners).abs());
        }
        assert!(worst < 1e-14, "worst difference {worst:e}");
    }

    #[test]
    fn near_one_twelve_nodes_match_genz_twenty() {
        // Regression guard for the node count of the near-one kernel: 12 nodes against Genz's 20.
        let mut worst = 0.0f64;
        let mut rng = Xorshift(0x8c1b_3f27_d4a6_0e55);
        for i in 0..50_000 {
            let (c1, c2, w1, w2) = rng.random_box(16.0, 6.0);
            let rho = rng.near_one_rho(i % 2 == 0);
            let (a1, b1, a2, b2) = (c1 - w1, c1 + w1, c2 - w2, c2 + w2);
            let genz = StdBvn::build_with_nodes(rho, false, &GL20_X, &GL20_W);
            let p20 = genz.rectangle_finite(a1, b1, a2, b2);
            let p12 = StdBvn::new(rho).rectangle_finite(a1, b1, a2, b2);
            worst = worst.max((p12 - p20).abs());
        }
        assert!(worst < 1e-13, "worst difference {worst:e}");
    }

    #[test]
    fn quantile_inverts_cdf() {
        for &p in &[1e-12, 1e-6, 0.01, 0.3] {
            let z = norm_upper_quantile(p);
            assert!((norm_cdf(-z) / p - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn degenerate_variance_uses_one_dimension() {
        let p = bvn_rectangle(
            [-1.0, -1.0],
            [1.0, 1.0],
            [0.5, 0.0],
            [[0.0, 0.0], [0.0, 1.0]],
        );
        assert!((p - (norm_cdf(1.0) - norm_cdf(-1.0))).abs() < 1e-15);
        let p = bvn_rectangle(
            [-1.0, -1.0],
            [1.0, 1.0],
            [1.5, 0.0],
            [[0.0, 0.0], [0.0, 1.0]],
        );
        assert_eq!(p, 0.0);
        assert_eq!(
            bvn_rectangle([-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [[0.0; 2]; 2]),
            1.0
        );
    }
}
