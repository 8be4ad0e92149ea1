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


@pytest.mark.parametrize(
    ("lower", "upper", "mean", "cov", "error", "words"),
    [
        ((0, 0), (1, 1), (0, 0), ((1.0, 2.0), (2.0, 1.0)), "CovarianceError", "cov: covariance must be symmetric"),
        ((0, 0), (1, 1), (0, 0), ((-1.0, 0.0), (0.0, 1.0)), "CovarianceError", "negative variance"),
        ((0, 0), (1, 1), (0, 0), ((1.0, 0.5), (0.3, 1.0)), "CovarianceError", "not symmetric"),
        ((0, 0), (1, 1), (0, 0), ((1.0, float("nan")), (0.0, 1.0)), "NonFiniteError", "cov[0, 1]"),
        ((0, 0), (1, 1), (float("inf"), 0), ((1.0, 0.0), (0.0, 1.0)), "NonFiniteError", "mean[0]"),
        ((float("nan"), 0), (1, 1), (0, 0), ((1.0, 0.0), (0.0, 1.0)), "RangeError", "lower[0]: must not be NaN"),
        ((0, 0), (1, float("nan")), (0, 0), ((1.0, 0.0), (0.0, 1.0)), "RangeError", "upper[1]: must not be NaN"),
    ],
)
def test_bvn_rectangle_refuses_what_is_no_normal(lower: tuple, upper: tuple, mean: tuple, cov: tuple, error: str,
                                                 words: str) -> None:
    """Regression (session 33): bvn_rectangle checked only the covariance's shape: |rho| = 2 gave 0.34, a
    negative variance 0.34, an asymmetric matrix 0.13 and a NaN bound 0.0, where score_candidates
    refuses the same inputs."""
    import irpred

    with pytest.raises(getattr(irpred, error), match=words.replace("[", r"\[")):
        bvn_rectangle(lower, upper, mean, cov)


def test_bvn_rectangle_takes_infinite_bounds_and_a_zero_matrix() -> None:
    assert bvn_rectangle((-np.inf, -np.inf), (0.0, np.inf), (0.0, 0.0), ((1.0, 0.3), (0.3, 2.0))) == pytest.approx(0.5)
    assert bvn_rectangle((-1.0, -1.0), (1.0, 1.0), (0.0, 0.0), ((0.0, 0.0), (0.0, 0.0))) == 1.0


@pytest.mark.parametrize(("lower", "error", "words", "arg", "index"), [
    ((-1.0, -1.0, 5.0), "ShapeError", r"^lower: expected two numbers \(x, y\), got 3 entries$", "lower", ()),
    ((-1.0,), "ShapeError", r"^lower: expected two numbers \(x, y\), got 1 entries$", "lower", ()),
    ("12", "RiskTypeError", r"^lower: expected two numbers \(x, y\), got '12'$", "lower", ()),
    (None, "RiskTypeError", r"^lower: expected two numbers \(x, y\), got NoneType$", "lower", ()),
    ((True, -1.0), "RiskTypeError", r"^lower\[0\]: expected a number, got bool$", "lower", (0,)),
    ((-1.0, "a"), "RiskTypeError", r"^lower\[1\]: expected a number, got str$", "lower", (1,)),
])
def test_session_39_bvn_rectangle_refuses_points_that_are_not_two_numbers(
        lower: object, error: str, words: str, arg: str, index: tuple) -> None:
    """Session 39: ``irpred.risk.bvn_rectangle`` read ``lower[0]`` and ``lower[1]`` (so the mean's and the
    upper bound's too): a third entry was ignored silently, one entry raised a bare IndexError, None a
    TypeError and a string ValueError naming no argument, and True was the number 1."""
    import irpred

    with pytest.raises(getattr(irpred, error), match=words) as info:
        bvn_rectangle(lower, (1.0, 1.0), (0.0, 0.0), np.eye(2))
    assert (info.value.arg, tuple(info.value.index)) == (arg, index)
    with pytest.raises(irpred.ShapeError, match=r"^mean: expected two numbers"):
        bvn_rectangle((-1.0, -1.0), (1.0, 1.0), (0.0, 0.0, 0.0), np.eye(2))
    with pytest.raises(irpred.RiskTypeError, match=r"^cov: expected real numbers, got dtype"):
        bvn_rectangle((-1.0, -1.0), (1.0, 1.0), (0.0, 0.0), [[1.0, "a"], [0.0, 1.0]])
    with pytest.raises(irpred.RiskTypeError, match=r"^cov: expected real numbers, got dtype bool"):
        bvn_rectangle((-1.0, -1.0), (1.0, 1.0), (0.0, 0.0), np.eye(2, dtype=bool))
    # what was accepted still is: lists, tuples, arrays (float32 too), integer entries, infinite bounds
    want = bvn_rectangle((-1.0, -1.0), (1.0, 1.0), (0.0, 0.0), ((1.0, 0.0), (0.0, 1.0)))
    assert bvn_rectangle([-1, -1], np.array([1.0, 1.0], np.float32), np.zeros(2), [[1, 0], [0, 1]]) == want
    assert bvn_rectangle((-np.inf, -np.inf), (np.inf, np.inf), (0, 0), np.eye(2)) == 1.0
