//! Branch-free `exp` and `sin` written so that the compiler vectorises them over small fixed arrays
//! (the 4 corners of a rectangle, the quadrature nodes). std's versions are opaque libm calls.
//!
//! Entry points: [`exp`], [`exp4`], [`sin_small`]. Accuracy (checked in the tests against std):
//! `exp` within 4e-16 relative on [-708, 0] (and 0 below -708, where std gives < 3.4e-308);
//! `sin_small` within 2e-16 absolute on [-1.2, 1.2].

use std::f64::consts::LOG2_E;

/// 1.5 * 2^52: adding it rounds a double of magnitude < 2^51 to an integer held in the low mantissa bits.
const ROUND_MAGIC: f64 = 6755399441055744.0;
/// ln 2 split (fdlibm) into a head with 32 trailing zero bits (so k * LN2_HI is exact) and the rest.
const LN2_HI: f64 = 0.693_147_180_369_123_8;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Below this exp underflows to (sub)normals that no probability here can use.
const EXP_MIN_ARG: f64 = -708.0;

/// e^x for x <= 709 (exact 0 for x < -708).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    let xc = x.max(EXP_MIN_ARG);
    let t = xc * LOG2_E + ROUND_MAGIC;
    let k = t - ROUND_MAGIC;
    let r = (xc - k * LN2_HI) - k * LN2_LO; // |r| <= ln2 / 2
    // Taylor polynomial of degree 13 in Horner form (remainder < 5e-18 on |r| <= 0.347).
    let mut p = 1.0 / 6227020800.0;
    p = p * r + 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    // 2^k from the integer in t's low bits.
    let ki = t.to_bits().wrapping_sub(ROUND_MAGIC.to_bits()) as i64;
    let scale = f64::from_bits(((ki + 1023) as u64) << 52);
    if x < EXP_MIN_ARG { 0.0 } else { p * scale }
}

/// e^x of four values, lane by lane with no branch so that the compiler vectorises it. Arguments
/// below -708 are clamped there (e^-708 < 3.4e-308, harmless in any sum of probabilities).
#[inline(always)]
pub fn exp4(x: [f64; 4]) -> [f64; 4] {
    let mut t = [0.0; 4];
    let mut r = [0.0; 4];
    for l in 0..4 {
        let xc = x[l].max(EXP_MIN_ARG);
        t[l] = xc * LOG2_E + ROUND_MAGIC;
        let k = t[l] - ROUND_MAGIC;
        r[l] = (xc - k * LN2_HI) - k * LN2_LO;
    }
    let mut p = [1.0 / 6227020800.0; 4];
    for c in [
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
    ] {
        for l in 0..4 {
            p[l] = p[l] * r[l] + c;
        }
    }
    let mut out = [0.0; 4];
    for l in 0..4 {
        let ki = t[l].to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
        out[l] = p[l] * f64::from_bits(ki.wrapping_add(1023) << 52);
    }
    out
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
