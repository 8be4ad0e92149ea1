//! The bivariate normal against high-precision reference values and its invariants.

use proptest::prelude::*;
use riskcore::bvn::{bvn_cdf, bvn_rectangle};

// Computed once with /tmp/bvnref.py (scipy 1.17.1): each value is an adaptive 1-D quadrature
// (scipy.integrate.quad, epsabs 1e-15) of φ(x)[Φ((b2-ρx)/s) - Φ((a2-ρx)/s)], checked against
//   scipy.stats.multivariate_normal(mean=mu, cov=cov).cdf(upper, lower_limit=lower)
// (the two agree to <= 3.3e-16 on every case).
/// (lower, upper, mean, covariance, probability).
type RectangleCase = ([f64; 2], [f64; 2], [f64; 2], [[f64; 2]; 2], f64);

#[rustfmt::skip]
const RECTANGLES: &[RectangleCase] = &[
    ([-2.25, -0.9], [2.25, 0.9], [0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]], 0.6164309558731338),
    ([-2.25, -0.9], [2.25, 0.9], [1.0, 0.5], [[0.8, 0.3], [0.3, 0.6]], 0.6312676631197852),
    ([-2.25, -0.9], [2.25, 0.9], [3.0, -1.0], [[2.0, -1.2], [-1.2, 1.0]], 0.24297228459308493),
    ([-2.25, -0.9], [2.25, 0.9], [0.5, 0.2], [[1.0, 0.95], [0.95, 1.0]], 0.6223633114403241),
    ([-2.25, -0.9], [2.25, 0.9], [0.5, 0.2], [[1.0, -0.97], [-0.97, 1.0]], 0.6223269374486554),
    ([-2.25, -0.9], [2.25, 0.9], [-1.0, 2.0], [[3.0, 2.9], [2.9, 3.0]], 0.04822701777499023),
    ([-2.25, -0.9], [2.25, 0.9], [6.0, 0.0], [[1.0, 0.5], [0.5, 1.0]], 9.254444802764037e-06),
    ([-2.25, -0.9], [2.25, 0.9], [0.0, 4.0], [[0.3, 0.1], [0.1, 0.5]], 5.816960577748724e-06),
    ([-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [[0.01, 0.0], [0.0, 4.0]], 0.3829249225480262),
    ([-0.5, -3.0], [4.0, 0.1], [1.2, -0.7], [[0.5, 0.49], [0.49, 0.5]], 0.8629457082929368),
    ([-0.5, -3.0], [4.0, 0.1], [1.2, -0.7], [[0.5, -0.2], [-0.2, 0.5]], 0.866258945092126),
    ([-0.5, -3.0], [4.0, 0.1], [1.2, -0.7], [[0.5, 0.4], [0.4, 0.5]], 0.862797714535284),
    ([-3.0, -3.0], [-1.0, 2.0], [0.0, 0.0], [[1.0, 0.6], [0.6, 2.0]], 0.1467210236211682),
    ([-2.25, -0.9], [2.25, 0.9], [2.0, 1.5], [[0.2, 0.0], [0.0, 0.2]], 0.06397087490937677),
    ([0.0, 0.0], [10.0, 10.0], [0.0, 0.0], [[1.0, 0.9999], [0.9999, 1.0]], 0.4977491904525957),
];

// Standardised CDF P(X < h, Y < k; rho), same script: quad of φ(x)Φ((k-ρx)/s) over (-inf, h],
// checked against multivariate_normal(cov=[[1, r], [r, 1]]).cdf([h, k]) (<= 2.2e-16 apart).
#[rustfmt::skip]
const CDFS: &[(f64, f64, f64, f64)] = &[
    (0.3, -0.4, 0.2, 0.24080801509764485),
    (1.5, 2.0, -0.6, 0.9104466401096455),
    (-1.0, -2.0, 0.8, 0.020859583932255545),
    (2.0, 1.0, 0.95, 0.8413361470328712),
    (-0.5, 0.5, -0.99, 0.019875592915440925),
    (0.0, 3.0, 0.5, 0.49995905516908395),
    (-3.0, -3.0, 0.999, 0.0012708810536105272),
];

/// The contract is 1e-7; the algorithm does far better, and this catches any regression.
const TOL: f64 = 1e-12;

#[test]
fn rectangles_match_scipy() {
    for (i, (lo, hi, mu, cov, want)) in RECTANGLES.iter().enumerate() {
        let got = bvn_rectangle(*lo, *hi, *mu, *cov);
        assert!((got - want).abs() < TOL, "case {i}: {got} vs {want}");
    }
}

#[test]
fn cdf_matches_scipy() {
    for (h, k, r, want) in CDFS {
        let got = bvn_cdf(*h, *k, *r);
        assert!((got - want).abs() < TOL, "({h}, {k}, {r}): {got} vs {want}");
    }
}

fn cov_strategy() -> impl Strategy<Value = [[f64; 2]; 2]> {
    (0.01f64..5.0, 0.01f64..5.0, -0.999f64..0.999).prop_map(|(a, b, r)| {
        let off = r * (a * b).sqrt();
        [[a, off], [off, b]]
    })
}

proptest! {
    #[test]
    fn probability_is_in_unit_interval(lo in prop::array::uniform2(-6.0f64..0.0), w in prop::array::uniform2(0.01f64..8.0),
                                      mu in prop::array::uniform2(-5.0f64..5.0), cov in cov_strategy()) {
        let p = bvn_rectangle(lo, [lo[0] + w[0], lo[1] + w[1]], mu, cov);
        prop_assert!((0.0..=1.0).contains(&p));
    }

    #[test]
    fn swapping_the_axes_changes_nothing(lo in prop::array::uniform2(-4.0f64..0.0), w in prop::array::uniform2(0.01f64..5.0),
                                        mu in prop::array::uniform2(-3.0f64..3.0), cov in cov_strategy()) {
        let hi = [lo[0] + w[0], lo[1] + w[1]];
        let a = bvn_rectangle(lo, hi, mu, cov);
        let b = bvn_rectangle([lo[1], lo[0]], [hi[1], hi[0]], [mu[1], mu[0]], [[cov[1][1], cov[1][0]], [cov[0][1], cov[0][0]]]);
        prop_assert!((a - b).abs() < 1e-13);
        // Point reflection x -> -x keeps the covariance.
        let c = bvn_rectangle([-hi[0], -hi[1]], [-lo[0], -lo[1]], [-mu[0], -mu[1]], cov);
        prop_assert!((a - c).abs() < 1e-13);
    }

    #[test]
    fn splitting_a_rectangle_adds_up(lo in prop::array::uniform2(-4.0f64..0.0), w in prop::array::uniform2(0.02f64..5.0),
                                    f in 0.05f64..0.95, mu in prop::array::uniform2(-3.0f64..3.0), cov in cov_strategy()) {
        let hi = [lo[0] + w[0], lo[1] + w[1]];
        let mid = lo[0] + f * w[0];
        let whole = bvn_rectangle(lo, hi, mu, cov);
        let parts = bvn_rectangle(lo, [mid, hi[1]], mu, cov) + bvn_rectangle([mid, lo[1]], hi, mu, cov);
        prop_assert!((whole - parts).abs() < 1e-12, "{} vs {}", whole, parts);
    }

    #[test]
    fn moving_the_mean_away_decreases_the_probability(cov in cov_strategy(), dir in 0.0f64..std::f64::consts::TAU,
                                                     start in 0.0f64..6.0, step in 0.1f64..2.0) {
        // The rectangle is centrally symmetric and the Gaussian log-concave, so p(mu) is even and
        // log-concave along every line through the centre: non-increasing as |mu| grows.
        let (lo, hi) = ([-1.0, -0.5], [1.0, 0.5]);
        let at = |r: f64| bvn_rectangle(lo, hi, [r * dir.cos(), r * dir.sin()], cov);
        // Up to the tetrachoric series' truncation allowance (1e-13 per rectangle), far in the tails.
        let slack = 2.0 * riskcore::bvn::SERIES_TOLERANCE;
        prop_assert!(at(start + step) <= at(start) + slack, "{} > {}", at(start + step), at(start));
    }
}
