"""Differentiable bivariate-normal rectangle probabilities in torch (Genz's BVNU algorithm).

The collision probability of the risk model (spec section 2) is the integral of a bivariate normal
over the ego rectangle. This module computes it with torch operations only, so that gradients flow to
the predicted means and covariances. The method is Drezner & Wesolowsky (1989) with Genz's double
precision modifications (Statistics and Computing 14, 2004):

- |r| < 0.925: Phi(-h) Phi(-k) + (1/2pi) int_0^asin(r) exp(-(h^2 + k^2 - 2hk sin t) / (2 cos^2 t)) dt
  by Gauss-Legendre (6, 12 or 20 nodes for |r| < 0.3, < 0.75, < 0.925);
- |r| >= 0.925: Genz's expansion that removes the singularity at |r| = 1, 20 nodes.

It is piecewise smooth in (h, k, r): the branch switches and the max() of the |r| >= 0.925 branch
are kinks where torch returns a subgradient. Accuracy is about 1e-15 absolute in float64.
The NumPy twin of this code is :mod:`irpred.testing.bvn_numpy` (both are tested against SciPy).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import torch
from torch import Tensor

from irpred import _riskcore
from irpred.risk.errors import named_error

# Genz's correlation thresholds and the Gauss-Legendre order used below each of them.
_ORDER_BY_ABS_R: tuple[tuple[float, int], ...] = ((0.3, 6), (0.75, 12), (0.925, 20))
# Above this |r| the singularity-removing expansion is used.
_LARGE_R = 0.925
# exp() arguments below this contribute nothing in double precision (Genz's underflow guard).
_EXP_FLOOR = -100.0
# Standardised limits beyond +-this are infinite here and are clamped to it, as in the core
# (riskcore::bvn::STD_LIMIT_FAR; the identity within it): further out the expansion around |r| = 1
# overflowed (its polynomial is about h^8) and 0 * inf gave NaN, which the risk counted as P = 0
# (a 1e-78 m^2 covariance puts a 1 m offset at 1e39 standard deviations; session 39).
_STD_LIMIT_FAR = 1e4
_TWO_PI = 2.0 * math.pi
_SQRT_TWO_PI = math.sqrt(_TWO_PI)
_SQRT_HALF = math.sqrt(0.5)


@cache
def _gauss_legendre_np(order: int) -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(order)


def _gauss_legendre(order: int, like: Tensor) -> tuple[Tensor, Tensor]:
    x, w = _gauss_legendre_np(order)
    return (
        torch.as_tensor(x, dtype=like.dtype, device=like.device),
        torch.as_tensor(w, dtype=like.dtype, device=like.device),
    )


def normal_cdf(z: Tensor) -> Tensor:
    """Standard normal CDF via erfc (accurate in the lower tail, differentiable)."""
    return 0.5 * torch.erfc(-z * _SQRT_HALF)


def _upper_small_r(h: Tensor, k: Tensor, r: Tensor, order: int) -> Tensor:
    """P(X > h, Y > k) for |r| < 0.925."""
    x, w = _gauss_legendre(order, h)
    asr = torch.asin(r)
    hk = (h * k).unsqueeze(-1)
    hs = (0.5 * (h * h + k * k)).unsqueeze(-1)
    sn = torch.sin(asr.unsqueeze(-1) * (0.5 * (1.0 + x)))  # nodes mapped onto [0, asin r]
    integral = torch.exp((sn * hk - hs) / (1.0 - sn * sn)) @ w
    return integral * asr / (2.0 * _TWO_PI) + normal_cdf(-h) * normal_cdf(-k)


def _upper_large_r(h: Tensor, k: Tensor, r: Tensor) -> Tensor:
    """P(X > h, Y > k) for |r| >= 0.925 (0.925 <= |r| < 1; |r| == 1 handled by the caller)."""
    x, w = _gauss_legendre(20, h)
    negative = r < 0.0
    k = torch.where(negative, -k, k)
    hk = h * k
    as_ = (1.0 - r) * (1.0 + r)
    a = torch.sqrt(as_)
    bs = (h - k) ** 2
    c = (4.0 - hk) / 8.0
    d = (12.0 - hk) / 16.0
    asr = -0.5 * (bs / as_ + hk)
    part = torch.where(
        asr > _EXP_FLOOR,
        a
        * torch.exp(torch.clamp(asr, min=_EXP_FLOOR))
        * (1.0 - c * (bs - as_) * (1.0 - d * bs / 5.0) / 3.0 + c * d * as_ * as_ / 5.0),
        torch.zeros_like(h),
    )
    # sqrt(bs) = |h - k| has an infinite derivative at h == k, where its factor below vanishes anyway:
    # take the square root of a value kept away from 0 and mask the result.
    b_pos = bs > 0.0
    b = torch.where(b_pos, torch.sqrt(torch.where(b_pos, bs, torch.ones_like(bs))), torch.zeros_like(bs))
    tail = _SQRT_TWO_PI * normal_cdf(-b / a)
    part = part - torch.where(
        hk > _EXP_FLOOR,
        torch.exp(-0.5 * torch.clamp(hk, min=_EXP_FLOOR)) * tail * b * (1.0 - c * bs * (1.0 - d * bs / 5.0) / 3.0),
        torch.zeros_like(h),
    )
    half_a = (0.5 * a).unsqueeze(-1)
    xs = (half_a * (1.0 + x)) ** 2  # nodes on [0, sqrt(1 - r^2)], squared
    rs = torch.sqrt(1.0 - xs)
    hk_n = hk.unsqueeze(-1)
    asr_n = -0.5 * (bs.unsqueeze(-1) / xs + hk_n)
    sp = 1.0 + c.unsqueeze(-1) * xs * (1.0 + d.unsqueeze(-1) * xs)
    # exp(asr) exp(-hk (1 - rs) / (2 (1 + rs))) / rs as one exponent (always <= 0): the second factor
    # alone overflows for very negative hk.
    ep_exponent = asr_n - hk_n * (1.0 - rs) / (2.0 * (1.0 + rs))
    terms = torch.where(
        asr_n > _EXP_FLOOR,
        torch.exp(torch.clamp(ep_exponent, min=2.0 * _EXP_FLOOR)) / rs
        - torch.exp(torch.clamp(asr_n, min=_EXP_FLOOR)) * sp,
        torch.zeros_like(asr_n),
    )
    part = part + half_a.squeeze(-1) * (terms @ w)
    bvn = -part / _TWO_PI
    return torch.where(
        negative,
        -bvn + torch.clamp(normal_cdf(-h) - normal_cdf(-k), min=0.0),
        bvn + normal_cdf(-torch.maximum(h, k)),
    )


def _upper_perfect(h: Tensor, k: Tensor, r: Tensor) -> Tensor:
    """P(X > h, Y > k) for |r| == 1 (Y = +-X)."""
    return torch.where(
        r > 0.0,
        normal_cdf(-torch.maximum(h, k)),
        torch.clamp(normal_cdf(-h) - normal_cdf(k), min=0.0),
    )


def bvn_upper(h: Tensor, k: Tensor, r: Tensor) -> Tensor:
    """P(X > h, Y > k) for a standard bivariate normal with correlation r; any common shape."""
    h, k, r = torch.broadcast_tensors(h, k, r)
    h = torch.clamp(h, -_STD_LIMIT_FAR, _STD_LIMIT_FAR)
    k = torch.clamp(k, -_STD_LIMIT_FAR, _STD_LIMIT_FAR)
    shape = h.shape
    h, k, r = h.reshape(-1), k.reshape(-1), r.reshape(-1)
    out = torch.zeros_like(h)
    abs_r = r.abs()
    groups: list[tuple[Tensor, Tensor]] = []
    lower = 0.0
    for upper, order in _ORDER_BY_ABS_R:
        idx = torch.nonzero((abs_r >= lower) & (abs_r < upper)).squeeze(-1)
        if idx.numel():
            groups.append((idx, _upper_small_r(h[idx], k[idx], r[idx], order)))
        lower = upper
    idx = torch.nonzero((abs_r >= _LARGE_R) & (abs_r < 1.0)).squeeze(-1)
    if idx.numel():
        groups.append((idx, _upper_large_r(h[idx], k[idx], r[idx])))
    idx = torch.nonzero(abs_r >= 1.0).squeeze(-1)
    if idx.numel():
        groups.append((idx, _upper_perfect(h[idx], k[idx], r[idx])))
    for idx, values in groups:
        out = out.index_put((idx,), values)
    return torch.clamp(out, 0.0, 1.0).reshape(shape)


def bvn_rectangle_std(a1: Tensor, b1: Tensor, a2: Tensor, b2: Tensor, r: Tensor) -> Tensor:
    """P(a1 < X < b1, a2 < Y < b2) for a standard bivariate normal with correlation r (a <= b)."""
    a1, b1, a2, b2, r = torch.broadcast_tensors(a1, b1, a2, b2, r)
    # Reflect each axis so that the rectangle's centre is <= 0: the corner CDFs are then the small
    # ones and inclusion-exclusion keeps its relative accuracy in the far tail.
    flip1 = a1 + b1 > 0.0
    flip2 = a2 + b2 > 0.0
    a1, b1 = torch.where(flip1, -b1, a1), torch.where(flip1, -a1, b1)
    a2, b2 = torch.where(flip2, -b2, a2), torch.where(flip2, -a2, b2)
    r = torch.where(flip1 ^ flip2, -r, r)
    # lower CDF L(x, y) = P(-X > -x, -Y > -y); the four corners in one call
    h = -torch.stack([b1, a1, b1, a1])
    k = -torch.stack([b2, b2, a2, a2])
    cdf = bvn_upper(h, k, r.unsqueeze(0).expand_as(h))
    return torch.clamp(cdf[0] - cdf[1] - cdf[2] + cdf[3], 0.0, 1.0)


def bvn_rectangle(lower: Tensor, upper: Tensor, cov: Tensor) -> Tensor:
    """P(lower < Z < upper) for Z ~ N(0, cov); lower, upper (..., 2), cov (..., 2, 2) with positive
    variances (a correlation of exactly +-1 is allowed)."""
    s1 = torch.sqrt(cov[..., 0, 0])
    s2 = torch.sqrt(cov[..., 1, 1])
    if not (bool(torch.all(s1 > 0.0)) and bool(torch.all(s2 > 0.0))):
        raise named_error(_riskcore.CovarianceError,
                          "cov: both variances must be > 0 (got a zero or negative variance)")
    r = torch.clamp(cov[..., 0, 1] / (s1 * s2), -1.0, 1.0)
    return bvn_rectangle_std(lower[..., 0] / s1, upper[..., 0] / s1, lower[..., 1] / s2, upper[..., 1] / s2, r)
