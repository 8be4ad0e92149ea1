//! Branch-free `exp` and `sin` written so that the compiler vectorises them over small fixed arrays
//! (the 4 corners of a rectangle, the quadrature nodes). std's versions are opaque libm calls.
//!
//! Entry points: [`exp`], [`exp4`], [`exp4_exact`] (four lanes, bit-identical to [`exp`]),
//! [`sin_small`], [`erfc`], [`normal_tail4`] (four normal tails and densities at once, branch-free),
//! [`max_num`] and [`min_num`] (max and min of operands that are never NaN). Accuracy (checked in the
//! tests against std):
//! `exp` within 4e-16 relative on [-708, 0] (and 0 below -708, where std gives < 3.4e-308);
//! `sin_small` within 2e-16 absolute on [-1.2, 1.2].
//!
//! The Horner steps are `mul_add` (fused, correctly rounded on every instruction set: an FMA
//! instruction in the vector builds of [`crate::isa`], libm's `fma` in the baseline one), which halves
//! the polynomials' dependency chains where FMA exists.

use std::f64::consts::LOG2_E;

/// 1.5 * 2^52: adding it rounds a double of magnitude < 2^51 to an integer held in the low mantissa bits.
const ROUND_MAGIC: f64 = 6755399441055744.0;
/// ln 2 split (fdlibm) into a head with 32 trailing zero bits (so k * LN2_HI is exact) and the rest.
const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Below this exp underflows to (sub)normals that no probability here can use.
const EXP_MIN_ARG: f64 = -708.0;

/// The Taylor polynomial of e^r of degree 13, highest coefficient first (remainder < 5e-18 on
/// |r| <= 0.347, the reduced range of [`exp`] and [`exp_dd`]); one table for the scalar and the lane
/// versions, so that they take the same Horner steps.
const EXP_TAYLOR: [f64; 14] = [
    1.0 / 6227020800.0,
    1.0 / 479001600.0,
    1.0 / 39916800.0,
    1.0 / 3628800.0,
    1.0 / 362880.0,
    1.0 / 40320.0,
    1.0 / 5040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// [`EXP_TAYLOR`] at `r` by Horner's rule with fused steps.
#[inline(always)]
fn exp_taylor(r: f64) -> f64 {
    let mut p = EXP_TAYLOR[0];
    for &c in &EXP_TAYLOR[1..] {
        p = p.mul_add(r, c);
    }
    p
}

/// max(a, b) of operands that are never NaN, in one `maxsd`: [`f64::max`] must return the other
/// operand when one is NaN, which costs a compare and a blend beside the `maxsd` on x86 (209 such
/// pairs in the AVX2 build of the branch and bound before the gates used this). For operands that are
/// not NaN both give the same value; of two zeros this returns `a` (`f64::max` may return either).
#[inline(always)]
pub fn max_num(a: f64, b: f64) -> f64 {
    if b > a { b } else { a }
}

/// min(a, b) of operands that are never NaN, in one `minsd` (see [`max_num`]).
#[inline(always)]
pub fn min_num(a: f64, b: f64) -> f64 {
    if b < a { b } else { a }
}

/// e^x for x <= 709 (exact 0 for x < -708).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.max(EXP_MIN_ARG);
    let t = xc * LOG2_E + ROUND_MAGIC;
    let k = t - ROUND_MAGIC;
    let r = (xc - k * LN2_HI) - k * LN2_LO; // |r| <= ln2 / 2
    let p = exp_taylor(r);
    // 2^k from the integer in t's low bits.
    let ki = t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits()) as i64;
    let scale = f64::from_bits(((ki + 1023) as u64) << 52);
    if x < EXP_MIN_ARG { 0.0 } else { p * scale }
}

/// e^x of four values, lane by lane with no branch so that the compiler vectorises it. Arguments
/// below -708 are clamped there (e^-708 < 3.4e-308, harmless in any sum of probabilities).
#[inline(always)]
pub fn exp4(x: [f64; 4]) -> [f64; 4] {
    expn(x)
}

/// [`exp4`] for any number of lanes.
#[inline(always)]
pub fn expn<const N: usize>(x: [f64; N]) -> [f64; N] {
    let mut t = [0.0; N];
    let mut r = [0.0; N];
    for l in 0..N {
        let xc = x[l].max(EXP_MIN_ARG);
        t[l] = xc * LOG2_E + ROUND_MAGIC;
        let k = t[l] - ROUND_MAGIC;
        r[l] = (xc - k * LN2_HI) - k * LN2_LO;
    }
    let mut p = [EXP_TAYLOR[0]; N];
    for &c in &EXP_TAYLOR[1..] {
        for l in 0..N {
            p[l] = p[l].mul_add(r[l], c);
        }
    }
    let mut out = [0.0; N];
    for l in 0..N {
        let ki = t[l].to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
        out[l] = p[l] * f64::from_bits(ki.wrapping_add(1023) << 52);
    }
    out
}

/// [`exp`] of four values, lane by lane with no branch: the same operations as [`exp`] (exact 0 for
/// arguments below -708), so the same bits, four at a time.
#[inline(always)]
pub fn exp4_exact(x: [f64; 4]) -> [f64; 4] {
    let e = expn(x);
    let mut out = [0.0; 4];
    for l in 0..4 {
        out[l] = if x[l] < EXP_MIN_ARG { 0.0 } else { e[l] };
    }
    out
}

/// [`exp4_exact`] in 256-bit registers, for the AVX2 build of the hot loops ([`crate::isa::Lanes`]):
/// the same operations in the same order (separate multiplies and adds, the Horner steps fused as
/// `mul_add` is), so the same bits. Written with intrinsics because the compiler split
/// [`exp4_exact`]'s lanes into two 128-bit halves (and kept the coefficients on the stack), which
/// cost 5-6 % of the workloads.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
pub(crate) unsafe fn exp4_exact_avx2(x: [f64; 4]) -> [f64; 4] {
    use std::arch::x86_64::*;
    let min = _mm256_set1_pd(EXP_MIN_ARG);
    let magic = _mm256_set1_pd(ROUND_MAGIC);
    // SAFETY: `x` and `out` are four f64s; the unaligned load and store read and write only them.
    let xv = unsafe { _mm256_loadu_pd(x.as_ptr()) };
    // f64::max returns the other operand for a NaN, as maxpd returns its second one.
    let xc = _mm256_max_pd(xv, min);
    let t = _mm256_add_pd(_mm256_mul_pd(xc, _mm256_set1_pd(LOG2_E)), magic);
    let k = _mm256_sub_pd(t, magic);
    let r = _mm256_sub_pd(
        _mm256_sub_pd(xc, _mm256_mul_pd(k, _mm256_set1_pd(LN2_HI))),
        _mm256_mul_pd(k, _mm256_set1_pd(LN2_LO)),
    );
    let mut p = _mm256_set1_pd(EXP_TAYLOR[0]);
    for &c in &EXP_TAYLOR[1..] {
        p = _mm256_fmadd_pd(p, r, _mm256_set1_pd(c));
    }
    // 2^k from the integer in t's low bits, as in `exp` (wrapping 64-bit integer arithmetic).
    let ki = _mm256_sub_epi64(
        _mm256_castpd_si256(t),
        _mm256_set1_epi64x(ROUND_MAGIC.to_bits() as i64),
    );
    let scale = _mm256_slli_epi64::<52>(_mm256_add_epi64(ki, _mm256_set1_epi64x(1023)));
    let e = _mm256_mul_pd(p, _mm256_castsi256_pd(scale));
    let below = _mm256_cmp_pd::<_CMP_LT_OQ>(xv, min);
    let mut out = [0.0; 4];
    // SAFETY: as above.
    unsafe {
        _mm256_storeu_pd(
            out.as_mut_ptr(),
            _mm256_blendv_pd(e, _mm256_setzero_pd(), below),
        )
    };
    out
}

/// erfcx(u) = e^(u²) erfc(u) on u >= 0 as a polynomial of degree 22 in t = (u - 3) / (u + 3), which
/// maps [0, ∞) onto [-1, 1) (after Schonfelder, 1978): the Chebyshev interpolant at 23 points,
/// computed with mpmath at 40 digits and converted to monomials for Horner's rule. Relative error
/// below 2.5e-15 on [0, 27] (checked against mpmath there, and against libm's erfc in the tests);
/// beyond 27 erfc underflows and the error no longer matters. Coefficients from t^0 up.
const ERFCX_POLY: [f64; 23] = [
    0.17900115118138996,
    -0.3262335600430364,
    0.2456038017123303,
    -0.1501159365008511,
    0.07166583719803157,
    -0.024392499316729776,
    0.0042691363314405,
    0.0007077464151822949,
    -0.0005970619315389003,
    4.5255461134799744e-05,
    6.405644028865662e-05,
    -1.2861184539677584e-05,
    -7.977655029951705e-06,
    2.1218911240388415e-06,
    1.2512325557646266e-06,
    -2.973225010850484e-07,
    -2.3246335201231704e-07,
    3.2418860184110574e-08,
    4.442600546121827e-08,
    -1.7379245019542433e-09,
    -7.1367216364428376e-09,
    -8.07188332772664e-11,
    6.646003368689025e-10,
];
/// The centre of the map t = (u - ERFCX_K) / (u + ERFCX_K).
const ERFCX_K: f64 = 3.0;

/// For four values x, lane by lane with no branch (so that it vectorises): the upper tail
/// Q(|x|) = Φ(-|x|) = erfc(|x|/√2) / 2 and the unnormalised density e^(-x²/2) = √(2π) φ(x), which
/// share one exponential. Q is within (1 + x²/2) 1e-14 relative of the exact tail (the rounding of
/// x²/2 in the exponent dominates far out; 3e-15 relative near 0) for |x| <= 38, where it
/// underflows (e^(-x²/2) is clamped at e^-708 like [`exp4`]).
#[inline(always)]
pub fn normal_tail4(x: [f64; 4]) -> ([f64; 4], [f64; 4]) {
    normal_tail_lanes(x)
}

/// [`normal_tail4`] in one pass over `N` lanes (the same operations per lane, so the same bits):
/// for 8 lanes, one AVX-512 register per step (the series batch's tails: with four-lane chunks
/// there the batch made the dense workload 6 % faster, with this 13 %). For the one-element series
/// one four-lane pass per rectangle is what vectorised (a twelve-lane one stayed scalar).
#[inline(always)]
pub fn normal_tail_lanes<const N: usize>(x: [f64; N]) -> ([f64; N], [f64; N]) {
    let mut arg = [0.0; N];
    let mut t = [0.0; N];
    for l in 0..N {
        let u = x[l].abs() * std::f64::consts::FRAC_1_SQRT_2;
        arg[l] = -0.5 * x[l] * x[l];
        t[l] = (u - ERFCX_K) / (u + ERFCX_K);
    }
    let e = expn(arg);
    let mut p = [ERFCX_POLY[22]; N];
    for &c in ERFCX_POLY[..22].iter().rev() {
        for l in 0..N {
            p[l] = p[l].mul_add(t[l], c);
        }
    }
    let mut q = [0.0; N];
    for l in 0..N {
        q[l] = 0.5 * e[l] * p[l];
    }
    (q, e)
}

/// sin(x) for |x| <= 1.2 (odd Taylor polynomial to degree 21).
#[inline(always)]
pub fn sin_small(x: f64) -> f64 {
    let x2 = x * x;
    let mut p = -1.0 / 51090942171709440000.0;
    p = p * x2 + 1.0 / 121645100408832000.0;
    p = p * x2 - 1.0 / 355687428096000.0;
    p = p * x2 + 1.0 / 1307674368000.0;
    p = p * x2 - 1.0 / 6227020800.0;
    p = p * x2 + 1.0 / 39916800.0;
    p = p * x2 - 1.0 / 362880.0;
    p = p * x2 + 1.0 / 5040.0;
    p = p * x2 - 1.0 / 120.0;
    p = p * x2 + 1.0 / 6.0;
    x - x * x2 * p
}

/// Below this e^x is 0 in double precision (e^-745.2 < 2^-1075, half the smallest subnormal).
const EXP_DD_MIN_ARG: f64 = -745.2;

/// e^(hi + lo) for a head `hi` and a small tail `lo` (|lo| < 0.01), more accurate than `exp(hi + lo)`
/// when hi + lo is not representable (the tail enters the reduced argument directly), for
/// hi + lo <= 709, with gradual underflow to subnormals (one rounding) down to -745.2 and exact 0
/// below. Used by [`erfc`] for e^(-x²) with x² split exactly.
#[inline(always)]
pub fn exp_dd(hi: f64, lo: f64) -> f64 {
    let x = hi + lo;
    let t = x.max(EXP_DD_MIN_ARG) * LOG2_E + ROUND_MAGIC;
    let k = t - ROUND_MAGIC;
    // |r| <= ln2 / 2 + 1 ulp of x (hi - k ln2_hi is exact).
    let r = ((hi - k * LN2_HI) - k * LN2_LO) + lo;
    let p = exp_taylor(r);
    // 2^k as 2^k1 2^k2 with k1 = k/2 rounded, both factors normal (k >= -1075): p 2^k1 is exact,
    // so the product is rounded once, also when it is subnormal. Float-domain integer tricks only
    // (no 64-bit arithmetic shift), so that a 4-lane version would vectorise the same steps.
    let t1 = k * 0.5 + ROUND_MAGIC;
    let k1 = t1 - ROUND_MAGIC;
    let t2 = (k - k1) + ROUND_MAGIC;
    let s1 = f64::from_bits(
        t1.to_bits()
            .wrapping_sub(ROUND_MAGIC.to_bits())
            .wrapping_add(1023)
            << 52,
    );
    let s2 = f64::from_bits(
        t2.to_bits()
            .wrapping_sub(ROUND_MAGIC.to_bits())
            .wrapping_add(1023)
            << 52,
    );
    if x < EXP_DD_MIN_ARG { 0.0 } else { p * s1 * s2 }
}

// fdlibm's (FreeBSD s_erf.c, Sun Microsystems 1993) rational approximations of erfc on
// [0, 0.84375), [0.84375, 1.25), [1.25, 1/0.35) and [1/0.35, 28), padded with leading zeros to a
// common degree (7 over 8) so that one Horner evaluation with coefficients picked by interval serves
// all four (leading zeros leave Horner's result bit for bit unchanged).
#[allow(clippy::excessive_precision)] // fdlibm's digits, kept verbatim
const ERFC_NUM: [[f64; 8]; 4] = [
    [
        1.28379167095512558561e-01,
        -3.25042107247001499370e-01,
        -2.84817495755985104766e-02,
        -5.77027029648944159157e-03,
        -2.37630166566501626084e-05,
        0.0,
        0.0,
        0.0,
    ],
    [
        -2.36211856075265944077e-03,
        4.14856118683748331666e-01,
        -3.72207876035701323847e-01,
        3.18346619901161753674e-01,
        -1.10894694282396677476e-01,
        3.54783043256182359371e-02,
        -2.16637559486879084300e-03,
        0.0,
    ],
    [
        -9.86494403484714822705e-03,
        -6.93858572707181764372e-01,
        -1.05586262253232909814e+01,
        -6.23753324503260060396e+01,
        -1.62396669462573470355e+02,
        -1.84605092906711035994e+02,
        -8.12874355063065934246e+01,
        -9.81432934416914548592e+00,
    ],
    [
        -9.86494292470009928597e-03,
        -7.99283237680523006574e-01,
        -1.77579549177547519889e+01,
        -1.60636384855821916062e+02,
        -6.37566443368389627722e+02,
        -1.02509513161107724954e+03,
        -4.83519191608651397019e+02,
        0.0,
    ],
];
#[allow(clippy::excessive_precision)]
const ERFC_DEN: [[f64; 8]; 4] = [
    [
        3.97917223959155352819e-01,
        6.50222499887672944485e-02,
        5.08130628187576562776e-03,
        1.32494738004321644526e-04,
        -3.96022827877536812320e-06,
        0.0,
        0.0,
        0.0,
    ],
    [
        1.06420880400844228286e-01,
        5.40397917702171048937e-01,
        7.18286544141962662868e-02,
        1.26171219808761642112e-01,
        1.36370839120290507362e-02,
        1.19844998467991074170e-02,
        0.0,
        0.0,
    ],
    [
        1.96512716674392571292e+01,
        1.37657754143519042600e+02,
        4.34565877475229228821e+02,
        6.45387271733267880336e+02,
        4.29008140027567833386e+02,
        1.08635005541779435134e+02,
        6.57024977031928170135e+00,
        -6.04244152148580987438e-02,
    ],
    [
        3.03380607434824582924e+01,
        3.25792512996573918826e+02,
        1.53672958608443695994e+03,
        3.19985821950859553908e+03,
        2.55305040643316442583e+03,
        4.74528541206955367215e+02,
        -2.24409524465858183362e+01,
        0.0,
    ],
];
/// erf(1) rounded to single precision (fdlibm's erx).
#[allow(clippy::excessive_precision)]
const ERX: f64 = 8.45062911510467529297e-01;

/// The complementary error function erfc(x) = 1 - erf(x), to within a few ulp of libm's in both
/// tails (subnormal down to x = 27.3, 0 beyond), with one [`exp_dd`] and no libm call: fdlibm's
/// four rational approximations (coefficients chosen by interval, one Horner evaluation) and, for
/// |x| >= 1.25, erfc(|x|) = e^(-z² - 0.5625) e^((z - |x|)(z + |x|) + R/S) / |x| with z = |x| cut
/// to 21 significant bits (so z² is exact), both exponentials merged into one `exp_dd`.
/// erfc(±∞) = 0 / 2, erfc(NaN) = NaN.
#[inline(always)]
pub fn erfc(x: f64) -> f64 {
    let ax = x.abs().min(28.0);
    // 1/0.35 as fdlibm compares it (high word 0x4006db6d).
    let cut3 = f64::from_bits(0x4006_db6d_0000_0000);
    let idx = usize::from(ax >= 0.84375) + usize::from(ax >= 1.25) + usize::from(ax >= cut3);
    let s = match idx {
        0 => x * x,
        1 => ax - 1.0,
        _ => 1.0 / (ax * ax),
    };
    let (num, den) = (&ERFC_NUM[idx], &ERFC_DEN[idx]);
    let mut p = num[7];
    let mut q = den[7];
    for i in (0..7).rev() {
        p = p * s + num[i];
        q = q * s + den[i];
    }
    let q = q * s + 1.0;
    let ratio = p / q;
    let v = if idx == 0 {
        if x < 0.25 {
            1.0 - (x + x * ratio)
        } else {
            0.5 - (x - 0.5 + x * ratio)
        }
    } else {
        let pos = if idx == 1 {
            1.0 - ERX - ratio
        } else {
            let z = f64::from_bits(ax.to_bits() & 0xffff_ffff_0000_0000);
            exp_dd(-z * z - 0.5625, (z - ax) * (z + ax) + ratio) / ax
        };
        if x < 0.0 { 2.0 - pos } else { pos }
    };
    if x.is_nan() { x } else { v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn max_num_and_min_num_are_std_without_nans() {
        // Every pair of these (zeros of one sign: the gates never see a negative zero), bit for
        // bit against f64::max / f64::min; a NaN second operand is dropped as std drops it.
        let v = [
            f64::NEG_INFINITY,
            -1e300,
            -1.5,
            -f64::MIN_POSITIVE,
            0.0,
            f64::MIN_POSITIVE,
            5e-324,
            1.0,
            1.0 + f64::EPSILON,
            1e300,
            f64::INFINITY,
        ];
        for &a in &v {
            for &b in &v {
                assert_eq!(max_num(a, b).to_bits(), a.max(b).to_bits(), "max {a} {b}");
                assert_eq!(min_num(a, b).to_bits(), a.min(b).to_bits(), "min {a} {b}");
            }
            assert_eq!(max_num(a, f64::NAN).to_bits(), a.to_bits());
            assert_eq!(min_num(a, f64::NAN).to_bits(), a.to_bits());
        }
    }

    #[test]
    fn exp4_exact_is_exp_bit_for_bit() {
        // Every lane version: the portable one and, where the CPU has it, the AVX2 one.
        type Lanes4 = fn([f64; 4]) -> [f64; 4];
        let mut versions: Vec<(&str, Lanes4)> = vec![("portable", exp4_exact)];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA.
            versions.push(("avx2", |v| unsafe { exp4_exact_avx2(v) }));
        }
        for (name, f) in versions {
            let mut x: f64 = -760.0;
            while x < 710.0 {
                let v = [x, x * 0.37 - 1e-3, -x.abs() * 1e-9, x + 0.5];
                let got = f(v);
                for l in 0..4 {
                    assert_eq!(got[l].to_bits(), exp(v[l]).to_bits(), "{name}: {}", v[l]);
                }
                x += 0.0137;
            }
            let got = f([f64::NAN, -708.0, -708.0000001, f64::NEG_INFINITY]);
            assert_eq!(got[0].to_bits(), exp(f64::NAN).to_bits(), "{name}");
            assert_eq!(got[1].to_bits(), exp(-708.0).to_bits(), "{name}");
            assert_eq!((got[2], got[3]), (0.0, 0.0), "{name}");
        }
    }

    #[test]
    fn normal_tail4_matches_libm_erfc() {
        let mut worst = 0.0f64;
        let mut worst_density = 0.0f64;
        for i in 0..100_000 {
            let x = -38.0 + 76.0 * i as f64 / 99_999.0;
            let (q, e) = normal_tail4([x, -x, 0.5 * x, 0.0]);
            let exact = 0.5 * libm::erfc(x.abs() * std::f64::consts::FRAC_1_SQRT_2);
            // Relative to the tail, scaled by the exponent: the rounding of x²/2 (up to 722 here)
            // alone is worth 1.1e-16 x²/2 relative.
            if exact > 1e-300 {
                let scale = 1.0 + 0.5 * x * x;
                worst = worst.max((q[0] / exact - 1.0).abs() / scale);
                worst = worst.max((q[1] / exact - 1.0).abs() / scale);
            }
            let d = (-0.5 * x * x).exp();
            if d > 1e-300 {
                worst_density = worst_density.max((e[0] / d - 1.0).abs());
            }
            assert_eq!(q[3], 0.5);
        }
        // Far below the 1e-9 of the probability contract (the rounding of x² alone is 1e-14 at 38).
        assert!(
            worst < 1e-14,
            "tail: worst relative error / (1 + x²/2) {worst:e}"
        );
        assert!(
            worst_density < 1e-13,
            "density: worst relative error {worst_density:e}"
        );
    }

    #[test]
    fn exp_matches_std() {
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -708.0 + 708.0 * i as f64 / 199_999.0;
            let rel = (exp(x) / x.exp() - 1.0).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 4e-16, "worst relative error {worst}");
        assert_eq!(exp(-800.0), 0.0);
        assert_eq!(exp(0.0), 1.0);
        assert!((exp(1.0) / std::f64::consts::E - 1.0).abs() < 4e-16);
        for i in 0..50_000 {
            let x = -700.0 + 0.014 * i as f64;
            let v = exp4([x, x * 0.5, x * 0.1, -x * 0.001]);
            assert_eq!(v, [exp(x), exp(x * 0.5), exp(x * 0.1), exp(-x * 0.001)]);
        }
        assert!(exp4([-900.0; 4])[0] < 3.4e-308);
    }

    #[test]
    fn sin_matches_std() {
        for i in 0..100_001 {
            let x = -1.2 + 2.4 * i as f64 / 100_000.0;
            assert!((sin_small(x) - x.sin()).abs() < 2e-16, "{x}");
        }
    }
    #[test]
    fn erfc_matches_libm() {
        let mut worst = 0.0f64;
        let mut at = 0.0;
        let n = 2_000_000;
        for i in 0..=n {
            let x = -6.0 + 32.5 * i as f64 / n as f64;
            let (a, b) = (erfc(x), libm::erfc(x));
            let rel = if b > 1e-300 {
                (a / b - 1.0).abs()
            } else {
                (a - b).abs() / 1e-300
            };
            if rel > worst {
                worst = rel;
                at = x;
            }
        }
        assert!(
            worst < 1.2e-15,
            "worst relative error {worst} at {x}",
            x = at
        );
        // Every interval boundary and the special values.
        for x in [
            0.0,
            -0.0,
            0.25,
            0.84375,
            1.25,
            2.857142857142857,
            6.0,
            26.0,
            27.0,
            28.0,
            40.0,
        ] {
            for v in [x, -x] {
                let (a, b) = (erfc(v), libm::erfc(v));
                assert!(
                    (a - b).abs() <= 1.2e-15 * b || (b < 1e-300 && a < 1e-300),
                    "{v}: {a} {b}"
                );
            }
        }
        // Gradual underflow like libm's.
        for i in 0..=10_000 {
            let x = 26.4 + 1.0 * i as f64 / 10_000.0;
            let (a, b) = (erfc(x), libm::erfc(x));
            assert!((a - b).abs() <= 1e-15 * b + 1e-323, "{x}: {a:e} {b:e}");
        }
        assert_eq!(erfc(f64::INFINITY), 0.0);
        assert_eq!(erfc(f64::NEG_INFINITY), 2.0);
        assert!(erfc(f64::NAN).is_nan());
        assert_eq!(erfc(0.0), 1.0);
    }
}
