"""The core's bivariate-normal rectangle integral against SciPy over random rectangles and correlations."""

from __future__ import annotations

import numpy as np
import pytest

from irpred.risk import bvn_rectangle

stats = pytest.importorskip("scipy.stats")


def test_rectangles_match_scipy_to_1e_7() -> None:
    rng = np.random.default_rng(12)
    worst = 0.0
    for _ in range(300):
        rho = rng.uniform(-0.995, 0.995)
        sd = rng.uniform(0.05, 4.0, 2)
        cov = np.array([[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]])
        mean = rng.uniform(-3.0, 3.0, 2)
        lower = rng.uniform(-6.0, 4.0, 2)
        upper = lower + rng.uniform(0.05, 8.0, 2)
        ref = stats.multivariate_normal.cdf(upper, mean, cov, lower_limit=lower, abseps=1e-12, releps=1e-12)
        got = bvn_rectangle(lower, upper, mean, cov)
        assert 0.0 <= got <= 1.0
        worst = max(worst, abs(got - float(ref)))
    assert worst <= 1e-7, worst
