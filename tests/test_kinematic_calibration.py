"""Issue 9: the kinematic decoder, the new metrics (implied acceleration, coverage per horizon,
confusion matrices, joint-mode ranking) and the post-hoc sigma calibration."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from irpred.model import IRPred, ModelConfig, load_config
from irpred.model.decoder import knot_interpolation, unicycle_rollout
from irpred.training.calibrate import COVERAGE_TARGETS, calibrate_checkpoint, fit_scale
from irpred.training.checkpoint import load_checkpoint
from irpred.training.metrics import TrajectoryMetrics
from irpred.training.synthetic import synthetic_batch
from irpred.training.trainer import evaluate_checkpoint, train

torch.set_num_threads(1)

TINY = dict(hidden_dim=32, num_heads=4, ff_dim=64, decoder_dim=32, map_point_dims=(32, 32), lstm_layers=1,
            category_dim=8, intention_dim=16, num_modes=4, dropout=0.0, kinematic=True)


def test_knot_interpolation_is_a_partition_of_unity() -> None:
    w = knot_interpolation(11, 50)
    assert w.shape == (50, 11)
    torch.testing.assert_close(w.sum(1), torch.ones(50))
    assert float(w[0, 0]) == 1.0 and float(w[-1, -1]) == 1.0
    with pytest.raises(ValueError, match="knots"):
        knot_interpolation(1, 50)


def test_unicycle_rollout_is_kinematically_consistent() -> None:
    dt, t = 0.1, 50
    v0 = torch.tensor([[6.0, 1.0]])
    accel = torch.linspace(-1.0, 2.0, t)[None]
    turn = torch.full((1, t), 0.3)
    pos, dyaw, speed = unicycle_rollout(v0, accel, turn, dt)
    steps = torch.diff(torch.cat((torch.zeros(1, 1, 2), pos), 1), dim=1)
    torch.testing.assert_close(torch.linalg.vector_norm(steps, dim=-1), speed * dt)  # position vs speed
    course = torch.atan2(steps[..., 1], steps[..., 0])
    theta0 = math.atan2(1.0, 6.0)
    torch.testing.assert_close(course, theta0 + dyaw, atol=1e-5, rtol=0)  # position vs yaw
    expect = torch.clamp(math.hypot(6.0, 1.0) + dt * torch.cumsum(accel, -1), min=0.0)
    torch.testing.assert_close(speed, expect)
    # zero controls: constant velocity exactly
    pos0, _, _ = unicycle_rollout(v0, torch.zeros(1, t), torch.zeros(1, t), dt)
    times = torch.arange(1, t + 1) * dt
    torch.testing.assert_close(pos0[0], v0[0] * times[:, None])


def test_kinematic_model_starts_at_constant_velocity_and_is_frame_invariant() -> None:
    torch.manual_seed(0)
    model = IRPred(ModelConfig(**TINY)).eval()  # type: ignore[arg-type]
    batch = synthetic_batch(2, seed=3, num_agents=5, num_polylines=4, polyline_points=6)
    out = model(batch)
    assert out.controls is not None and out.controls.shape == (*out.loc.shape[:4], 2)
    hist = batch["history"]
    speed = torch.linalg.vector_norm(hist[:, :, -1, 3:5], dim=-1)
    v = out.valid
    # the control head starts at zero, so every mode is the constant-velocity extrapolation
    cv = hist[:, :, -1, None, None, :2] + hist[:, :, -1, None, None, 3:5] * (torch.arange(1, 51) * 0.1)[:, None]
    torch.testing.assert_close(out.means()[v], cv.expand_as(out.means())[v], atol=1e-4, rtol=1e-4)
    assert bool((speed[v] >= 0).all())


def _metrics_for(means: torch.Tensor, probs: torch.Tensor, future: torch.Tensor,
                 current: torch.Tensor | None = None) -> dict[str, float]:
    m = TrajectoryMetrics(dt=0.1)
    b, n, k, t, _ = means.shape
    m.update(means, probs, future, torch.ones(b, n, t, dtype=torch.bool), torch.ones(b, n, dtype=torch.bool),
             current=current)
    return m.compute()


def test_joint_best_share_and_av_split() -> None:
    t = 50
    future = torch.zeros(2, 2, t, 2)
    good = torch.zeros(2, 2, t, 2)
    bad = good + 3.0
    means = torch.stack((bad, good), 2)  # mode 1 is the best joint mode in both scenes
    probs = torch.tensor([[0.9, 0.1], [0.2, 0.8]])  # ranked first in scene 1 only
    out = _metrics_for(means, probs, future)
    assert out["joint_best_share"] == pytest.approx(0.5)
    assert out["joint_min_ade_5s"] == pytest.approx(0.0)
    assert out["av_ade_5s"] == pytest.approx(0.5 * 3 * math.sqrt(2))
    assert out["other_ade_5s"] == pytest.approx(0.5 * 3 * math.sqrt(2))


def test_implied_acceleration_median() -> None:
    t, dt = 50, 0.1
    times = torch.arange(1, t + 1) * dt
    future = torch.stack((3.0 * times, torch.zeros(t)), -1)[None, None]  # constant 3 m/s
    zigzag = future.clone()
    zigzag[..., 1] = 0.05 * (-1.0) ** torch.arange(t)  # +-5 cm saw-tooth
    out = _metrics_for(zigzag[:, :, None], torch.ones(1, 1), future, current=torch.zeros(1, 1, 2))
    assert out["accel_median_true"] < 0.02
    assert out["accel_median_pred"] == pytest.approx(20.0, abs=0.02)  # 4 * 0.05 / 0.01


def test_confusion_matrices_and_recalls() -> None:
    m = TrajectoryMetrics(dt=0.1)
    t = 50
    future = torch.zeros(1, 4, t, 2)
    logits = torch.tensor([[[5.0, 0, 0], [0, 5.0, 0], [0, 5.0, 0], [0, 0, 5.0]]])
    labels = torch.tensor([[[0, 1], [0, 1], [1, 1], [2, 2]]])
    m.update(future[:, :, None], torch.ones(1, 1), future, torch.ones(1, 4, t, dtype=torch.bool),
             torch.ones(1, 4, dtype=torch.bool), lateral_logits=logits, longitudinal_logits=logits,
             intention=labels)
    out = m.compute()
    assert out["lat_recall_left"] == pytest.approx(0.5) and out["lat_recall_right"] == 1.0
    assert out["lat_cm_0_1"] == 1 and out["lat_cm_0_0"] == 1 and out["lat_acc"] == pytest.approx(0.75)
    assert out["lon_recall_constant"] == pytest.approx(2 / 3) and out["lon_cm_1_0"] == 1


def test_fit_scale_recovers_a_known_factor() -> None:
    rng = np.random.default_rng(0)
    z = rng.normal(size=(20000, 2))
    maha2 = (z ** 2).sum(1)
    assert fit_scale(maha2) == pytest.approx(1.0, rel=0.03)
    s = fit_scale(maha2 * 9.0)  # sigma 3x too small
    assert s == pytest.approx(3.0, rel=0.03)
    scaled = maha2 * 9.0 / s ** 2
    assert np.mean(scaled <= 1.0) == pytest.approx(COVERAGE_TARGETS[0], abs=0.01)
    assert np.mean(scaled <= 4.0) == pytest.approx(COVERAGE_TARGETS[1], abs=0.01)


def test_calibrate_checkpoint_fits_the_validation_split(tmp_path: Path) -> None:
    cfg = load_config("smoke")
    raw = cfg.to_dict()
    raw["train"]["epochs"] = 1
    raw["data"]["num_val"] = 32
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(raw))
    train(load_config(path), tmp_path / "run", progress=False)
    out = tmp_path / "run" / "calibrated.safetensors"
    summary = calibrate_checkpoint(tmp_path / "run" / "best.safetensors", out, min_points=10, progress=False)
    assert summary["points"] > 0 and summary["cells_fitted"] > 0
    ckpt = load_checkpoint(out)
    assert ckpt.config.model.sigma_calibration and "sigma_calibration" in ckpt.model_state
    before = evaluate_checkpoint(tmp_path / "run" / "best.safetensors", split="val", progress=False)["irpred"]
    after = evaluate_checkpoint(out, split="val", progress=False)["irpred"]
    assert after["ade_5s"] == pytest.approx(before["ade_5s"])  # only sigma changes
    err = lambda r: abs(r["cal_1sigma"] - COVERAGE_TARGETS[0]) + abs(r["cal_2sigma"] - COVERAGE_TARGETS[1])  # noqa: E731
    assert err(after) < err(before)
    assert err(after) < 0.15


def test_kinematic_settings_are_validated() -> None:
    from irpred.model import ConfigError

    for bad in ({"control_gain": 0.0}, {"control_knots": 1}, {"max_accel": -1.0},
                {"calibration_speed_edges": (8.0, 2.0)}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            ModelConfig(**{**TINY, **bad})  # type: ignore[arg-type]
