"""Vectorised bivariate-normal rectangle probabilities in NumPy (Genz's BVNU algorithm).

This is the numerical kernel of the "vectorised NumPy" reference (:mod:`irpred.testing.reference_numpy`). The method is
Drezner & Wesolowsky (1989) as modified by Genz for double precision ("Numerical computation of
rectangular bivariate and trivariate normal and t probabilities", Statistics and Computing 14, 2004):

- |r| < 0.925: P(X > h, Y > k) = Phi(-h) Phi(-k) + (1/2pi) int_0^asin(r) exp(-(h^2 + k^2 - 2hk sin t)
  / (2 cos^2 t)) dt, by Gauss-Legendre with 6, 12 or 20 nodes for |r| < 0.3, < 0.75, < 0.925;
- |r| >= 0.925: the integral over the remaining correlation 1 - |r| after a series expansion that
  removes the singularity at |r| = 1, with 20 nodes.

Absolute accuracy is about 1e-15 per orthant. Rectangles are reflected into the lower-left quadrant
before inclusion-exclusion so that far-tail rectangles do not lose their relative accuracy to
cancellation against values near 1.

Everything works on flat arrays with boolean masks: no Python loop over elements.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

FloatArray = NDArray[np.float64]

# Correlation thresholds of Genz's method and the Gauss-Legendre order used below each of them.
_ORDER_BY_ABS_R: tuple[tuple[float, int], ...] = ((0.3, 6), (0.75, 12), (0.925, 20))
# Above this |r| the singularity-removing expansion is used.
_LARGE_R = 0.925
# exp() arguments below this contribute nothing in double precision (Genz's underflow guard).
_EXP_FLOOR = -100.0
_TWO_PI = 2.0 * math.pi
_GAUSS_LEGENDRE: dict[int, tuple[FloatArray, FloatArray]] = {
    n: np.polynomial.legendre.leggauss(n) for n in (6, 12, 20)
}


def _upper_small_r(h: FloatArray, k: FloatArray, r: FloatArray, order: int) -> FloatArray:
    """P(X > h, Y > k) for |r| < 0.925 (Plackett's identity integrated over asin r)."""
    x, w = _GAUSS_LEGENDRE[order]
    asr = np.arcsin(r)
    hk = (h * k)[:, None]
    hs = (0.5 * (h * h + k * k))[:, None]
    sn = np.sin(asr[:, None] * 0.5 * (1.0 + x))  # nodes mapped from [-1, 1] onto [0, asin r]
    integral = np.exp((sn * hk - hs) / (1.0 - sn * sn)) @ w
    return integral * asr / (2.0 * _TWO_PI) + ndtr(-h) * ndtr(-k)


def _upper_large_r(h: FloatArray, k: FloatArray, r: FloatArray) -> FloatArray:
    """P(X > h, Y > k) for |r| >= 0.925 (Genz's expansion around |r| = 1)."""
    x, w = _GAUSS_LEGENDRE[20]
    negative = r < 0.0
    k = np.where(negative, -k, k)
    hk = h * k
    one_minus_r2 = (1.0 - r) * (1.0 + r)
    bvn = np.zeros_like(h)
    live = one_minus_r2 > 0.0  # |r| == 1 exactly: only the Phi term below remains
    if np.any(live):
        hl, hkl, as_ = h[live], hk[live], one_minus_r2[live]
        a = np.sqrt(as_)
        bs = (hl - k[live]) ** 2
        c = (4.0 - hkl) / 8.0
        d = (12.0 - hkl) / 16.0
        asr = -0.5 * (bs / as_ + hkl)
        part = np.where(
            asr > _EXP_FLOOR,
            a * np.exp(np.maximum(asr, _EXP_FLOOR))
            * (1.0 - c * (bs - as_) * (1.0 - d * bs / 5.0) / 3.0 + c * d * as_ * as_ / 5.0),
            0.0,
        )
        b = np.sqrt(bs)
        tail = np.sqrt(_TWO_PI) * ndtr(-b / a)
        part -= np.where(
            hkl > _EXP_FLOOR,
            np.exp(-0.5 * np.maximum(hkl, _EXP_FLOOR)) * tail * b * (1.0 - c * bs * (1.0 - d * bs / 5.0) / 3.0),
            0.0,
        )
        half_a = 0.5 * a
        xs = (half_a[:, None] * (1.0 + x)) ** 2  # nodes on [0, sqrt(1 - r^2)], squared
        rs = np.sqrt(1.0 - xs)
        asr_n = -0.5 * (bs[:, None] / xs + hkl[:, None])
        sp = 1.0 + c[:, None] * xs * (1.0 + d[:, None] * xs)
        # exp(asr) * exp(-hk (1 - rs) / (2 (1 + rs))) / rs in one exponent: the second factor alone
        # overflows for very negative hk while the product is tiny (its exponent is always <= 0).
        ep_exponent = asr_n - hkl[:, None] * (1.0 - rs) / (2.0 * (1.0 + rs))
        safe = np.maximum(asr_n, _EXP_FLOOR)
        terms = np.where(
            asr_n > _EXP_FLOOR,
            np.exp(np.maximum(ep_exponent, 2.0 * _EXP_FLOOR)) / rs - np.exp(safe) * sp,
            0.0,
        )
        part += half_a * (terms @ w)
        bvn[live] = -part / _TWO_PI
    return np.where(
        negative,
        -bvn + np.maximum(0.0, ndtr(-h) - ndtr(-k)),
        bvn + ndtr(-np.maximum(h, k)),
    )


def bvn_upper(h: FloatArray, k: FloatArray, r: FloatArray) -> FloatArray:
    """P(X > h, Y > k) for a standard bivariate normal with correlation r; flat arrays of one shape."""
    h, k, r = np.broadcast_arrays(np.asarray(h, float), np.asarray(k, float), np.asarray(r, float))
    shape = h.shape
    h, k, r = h.ravel(), k.ravel(), r.ravel()
    out = np.empty_like(h)
    abs_r = np.abs(r)
    lower = 0.0
    for upper, order in _ORDER_BY_ABS_R:
        sel = (abs_r >= lower) & (abs_r < upper)
        if np.any(sel):
            out[sel] = _upper_small_r(h[sel], k[sel], r[sel], order)
        lower = upper
    sel = abs_r >= _LARGE_R
    if np.any(sel):
        out[sel] = _upper_large_r(h[sel], k[sel], r[sel])
    return np.clip(out, 0.0, 1.0).reshape(shape)


def bvn_rectangle_std(
    a1: FloatArray, b1: FloatArray, a2: FloatArray, b2: FloatArray, r: FloatArray
) -> FloatArray:
    """P(a1 < X < b1, a2 < Y < b2) for a standard bivariate normal with correlation r (a <= b)."""
    a1, b1, a2, b2, r = np.broadcast_arrays(*(np.asarray(v, float) for v in (a1, b1, a2, b2, r)))
    # Reflect each axis so that the rectangle's centre is <= 0: the four corner CDFs are then the
    # small ones and inclusion-exclusion keeps its relative accuracy in the far tail.
    flip1 = a1 + b1 > 0.0
    flip2 = a2 + b2 > 0.0
    a1, b1 = np.where(flip1, -b1, a1), np.where(flip1, -a1, b1)
    a2, b2 = np.where(flip2, -b2, a2), np.where(flip2, -a2, b2)
    r = np.where(flip1 ^ flip2, -r, r)
    # lower CDF L(x, y) = P(X < x, Y < y) = P(-X > -x, -Y > -y), all four corners in one call
    h = -np.stack([b1, a1, b1, a1])
    k = -np.stack([b2, b2, a2, a2])
    cdf = bvn_upper(h, k, np.broadcast_to(r, h.shape))
    p = cdf[0] - cdf[1] - cdf[2] + cdf[3]
    return np.clip(p, 0.0, 1.0)


def bvn_rectangle(lower: FloatArray, upper: FloatArray, cov: FloatArray) -> FloatArray:
    """P(lower < Z < upper) for Z ~ N(0, cov); lower, upper (..., 2), cov (..., 2, 2) positive definite."""
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    cov = np.asarray(cov, float)
    s1 = np.sqrt(cov[..., 0, 0])
    s2 = np.sqrt(cov[..., 1, 1])
    if np.any(~(s1 > 0.0)) or np.any(~(s2 > 0.0)):
        raise ValueError("cov: both variances must be > 0 (positive definite covariance required)")
    r = np.clip(cov[..., 0, 1] / (s1 * s2), -1.0, 1.0)
    return bvn_rectangle_std(lower[..., 0] / s1, upper[..., 0] / s1, lower[..., 1] / s2, upper[..., 1] / s2, r)
