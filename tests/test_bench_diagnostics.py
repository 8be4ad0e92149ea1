"""The predictor diagnostics of benches/ (calibration_shape.py, intention_prior.py, restart_errors.py): their statistics
on constructed data, and one pass over the small highway cache with the shipped checkpoint."""

from __future__ import annotations

from pathlib import Path

import calibration_shape  # (benches/, on pytest's pythonpath)
import intention_prior
import numpy as np
import pytest
import restart_errors

from irpred.predictor import Predictor
from irpred.training.calibrate import COVERAGE_TARGETS


def _gaussian_errors(n: int, rho: float, along: float, across: float, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, rho): errors of a Gaussian with correlation ``rho`` whose true sigmas are ``along`` and
    ``across`` times the predicted ones, divided by the predicted sigmas."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, 2))
    u = z[:, 0]
    v = rho * z[:, 0] + np.sqrt(1 - rho * rho) * z[:, 1]
    return along * u, across * v, np.full(n, rho)


def test_coverage_of_a_calibrated_gaussian_is_the_chi_square_value() -> None:
    u, v, rho = _gaussian_errors(200_000, 0.6, 1.0, 1.0)
    c1, c2 = calibration_shape.coverage(u, v, rho, 1.0, 1.0)
    assert c1 == pytest.approx(COVERAGE_TARGETS[0], abs=0.005)
    assert c2 == pytest.approx(COVERAGE_TARGETS[1], abs=0.005)


def test_two_axis_fit_recovers_an_anisotropic_miscalibration_that_one_factor_cannot() -> None:
    u, v, rho = _gaussian_errors(40_000, 0.0, 1.6, 0.6)
    one, (along, across) = calibration_shape.fit_factors(u, v, rho)
    assert along == pytest.approx(1.6, rel=0.08) and across == pytest.approx(0.6, rel=0.08)
    two_cov = calibration_shape.coverage(u, v, rho, along, across)
    one_cov = calibration_shape.coverage(u, v, rho, one, one)
    assert abs(two_cov[0] - COVERAGE_TARGETS[0]) < 0.01 and abs(two_cov[1] - COVERAGE_TARGETS[1]) < 0.01
    assert calibration_shape._miss(one_cov) > 10 * calibration_shape._miss(two_cov)


def test_best_bias_undoes_a_prior_shift() -> None:
    rng = np.random.default_rng(1)
    labels = rng.integers(0, 3, 3000)
    logp = np.log(np.full((3000, 3), 0.1))
    logp[np.arange(3000), labels] = np.log(0.8)
    logp[:, 1] += 2.5  # a prior that says "constant" for everyone
    assert np.mean(logp.argmax(1) == labels) < 0.4
    acc, b0, b2 = intention_prior.best_bias(logp, labels)
    assert acc == 1.0 and b0 > 0.0 and b2 > 0.0


def test_diagnostics_read_a_benchmark_cache(small_highway_cache: Path, tmp_path: Path) -> None:
    bench = tmp_path / "bench"
    bench.mkdir()
    (bench / "intersection-v0").symlink_to(small_highway_cache, target_is_directory=True)
    predictor = Predictor.from_checkpoint("reference")
    err = calibration_shape.agent_frame_errors(predictor, bench / "intersection-v0", "val")
    assert err.shape[1] == 4 and len(err) > 100
    assert np.all(np.isfinite(err)) and np.all(np.abs(err[:, 2]) < 1) and set(np.unique(err[:, 3])) <= set(range(50))
    logp, labels = intention_prior.collect(predictor.model.eval(), bench, "val")
    assert logp.shape == (len(labels), 3) and set(np.unique(labels)) <= {0, 1, 2}
    assert np.allclose(np.exp(logp).sum(1), 1.0, atol=1e-5)
    rows = restart_errors.collect(predictor.model.eval(), bench / "intersection-v0", "val", 2.0)
    n = len(rows["group"])
    assert n > 50 and all(len(v) == n for v in rows.values()) and set(np.unique(rows["group"])) <= {0, 1, 2}
    assert np.all(rows["min_fde"] <= rows["fde"] + 1e-4) and np.all(rows["ade"] >= 0)
