"""Physics baselines (CV, CA, CTRV) and the DIPP row: exact on the motion each one assumes, covariances
grown from the history's residuals, the trainer's refusal to train what has no parameters."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from irpred.baselines import ARCHITECTURES, build_model, is_trainable
from irpred.baselines.dipp import DIPP_OVERRIDES
from irpred.model.config import ARCHITECTURE_NAMES, ConfigError, ExperimentConfig, ModelConfig, load_config
from irpred.training.synthetic import synthetic_batch

torch.set_num_threads(1)
DT, H = 0.1, 20


def _batch(xy: torch.Tensor, yaw: torch.Tensor, vel: torch.Tensor) -> dict[str, torch.Tensor]:
    """One scene of N agents from histories ``xy`` (N, H, 2), ``yaw`` (N, H), ``vel`` (N, H, 2)."""
    n = xy.shape[0]
    hist = torch.zeros(1, n, H, 7)
    hist[0, :, :, :2] = xy
    hist[0, :, :, 2] = yaw
    hist[0, :, :, 3:5] = vel
    hist[0, :, :, 5] = 4.5
    hist[0, :, :, 6] = 1.8
    return {"history": hist, "history_mask": torch.ones(1, n, H, dtype=torch.bool),
            "agent_type": torch.zeros(1, n, dtype=torch.long), "agent_mask": torch.ones(1, n, dtype=torch.bool),
            "map_polylines": torch.zeros(1, 1, 2, 3), "map_type": torch.zeros(1, 1, dtype=torch.long),
            "map_mask": torch.zeros(1, 1, 2, dtype=torch.bool)}


def _times(steps: int) -> torch.Tensor:
    return torch.arange(steps, dtype=torch.float64) * DT


def test_constant_velocity_is_exact_on_straight_motion_at_any_heading() -> None:
    heading = 0.7
    v = 8.0 * torch.tensor([math.cos(heading), math.sin(heading)])
    t = _times(H) - (H - 1) * DT  # the current step at t = 0
    xy = (torch.tensor([3.0, -2.0]) + t[:, None] * v).float()[None]
    model = build_model(ModelConfig(arch="cv"))
    pred = model(_batch(xy, torch.full((1, H), heading), v.float().expand(1, H, 2)))
    future = torch.arange(1, 51) * DT
    expect = torch.tensor([3.0, -2.0]) + future[:, None] * v
    torch.testing.assert_close(pred.means()[0, 0, 0].double(), expect.double(), atol=1e-4, rtol=0)
    assert pred.mode_logits.shape == (1, 1)


def test_constant_acceleration_is_exact_and_stops_instead_of_reversing() -> None:
    # agent 0 accelerates at 1.5 m/s^2 from 5 m/s; agent 1 brakes at -3 m/s^2 from 6 m/s (stops after 2 s)
    t = _times(H) - (H - 1) * DT
    rows = []
    for v0, a in ((5.0, 1.5), (6.0, -3.0)):
        speed = v0 + a * t
        x = v0 * t + 0.5 * a * t * t
        rows.append((torch.stack((x, torch.zeros_like(x)), -1), torch.stack((speed, torch.zeros_like(speed)), -1)))
    xy = torch.stack([r[0] for r in rows]).float()
    vel = torch.stack([r[1] for r in rows]).float()
    model = build_model(ModelConfig(arch="ca"))
    pred = model(_batch(xy, torch.zeros(2, H), vel))
    future = (torch.arange(1, 51) * DT).double()
    torch.testing.assert_close(pred.means()[0, 0, 0, :, 0].double(), 5.0 * future + 0.75 * future**2,
                               atol=2e-3, rtol=0)
    stop = 6.0 * 2.0 - 1.5 * 4.0  # distance to the stop: v0^2 / 2|a| = 6 m
    x1 = pred.means()[0, 1, 0, :, 0].double()
    assert float(x1.max()) == pytest.approx(stop, abs=2e-3)
    assert bool((x1[1:] >= x1[:-1] - 1e-6).all()), "a braking agent must not reverse"


def test_ctrv_follows_the_circle_of_a_constant_turn() -> None:
    speed, rate = 7.0, 0.3  # [m/s], [rad/s], within the 0.5 rad/s clip
    radius = speed / rate
    t = _times(H) - (H - 1) * DT
    theta = rate * t  # yaw; the current pose at the origin heading along +x
    xy = torch.stack((radius * torch.sin(theta), radius * (1 - torch.cos(theta))), -1)
    vel = speed * torch.stack((torch.cos(theta), torch.sin(theta)), -1)
    model = build_model(ModelConfig(arch="ctrv"))
    pred = model(_batch(xy.float()[None], theta.float()[None], vel.float()[None]))
    future = (torch.arange(1, 51) * DT).double()
    expect = torch.stack((radius * torch.sin(rate * future), radius * (1 - torch.cos(rate * future))), -1)
    torch.testing.assert_close(pred.means()[0, 0, 0].double(), expect, atol=5e-3, rtol=0)


def test_covariances_grow_with_the_horizon_and_with_a_restless_history() -> None:
    t = _times(H) - (H - 1) * DT
    calm = torch.stack((10.0 * t, torch.zeros_like(t)), -1)
    calm_v = torch.tensor([10.0, 0.0]).expand(H, 2)
    wobble = 0.8 * torch.sin(torch.arange(H, dtype=torch.float64) * 1.3)  # m/s lateral velocity swings
    restless_v = torch.stack((torch.full_like(t, 10.0), wobble), -1)
    restless = torch.cumsum(restless_v * DT, 0) - (restless_v * DT).sum(0)
    xy = torch.stack((calm, restless)).float()
    vel = torch.stack((calm_v.double(), restless_v)).float()
    for arch in ("cv", "ca", "ctrv"):
        pred = build_model(ModelConfig(arch=arch))(_batch(xy, torch.zeros(2, H), vel))
        sig = pred.scale[0, :, 0]  # (N, T, 2)
        assert bool((sig[:, 1:] >= sig[:, :-1]).all()), arch
        assert bool((sig[1, :, 1] > 2.0 * sig[0, :, 1]).all()), f"{arch}: the swinging agent must be wider across"
        cov = pred.covariances()[0, :, 0]
        torch.testing.assert_close(cov, cov.transpose(-1, -2))
        assert bool((torch.linalg.eigvalsh(cov) > 0).all())


def test_physics_rows_have_nothing_to_train_and_the_trainer_says_so(tmp_path: object) -> None:
    from irpred.training.trainer import train

    for arch in ("cv", "ca", "ctrv"):
        assert not is_trainable(build_model(ModelConfig(arch=arch)))
    cfg = load_config("smoke")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, arch="cv"))
    with pytest.raises(ValueError, match="model.arch 'cv' has nothing to train"):
        train(cfg, tmp_path, progress=False)  # type: ignore[arg-type]


def test_physics_outputs_are_neutral_on_padding_and_finite() -> None:
    batch = synthetic_batch(3, seed=2, num_agents=6, num_polylines=3, polyline_points=5)
    for arch in ("cv", "ca", "ctrv"):
        pred = build_model(ModelConfig(arch=arch))(batch)
        assert bool(torch.isfinite(pred.loc).all() and torch.isfinite(pred.scale).all())
        off = ~pred.valid
        assert bool((pred.loc[off] == 0).all()) and bool((pred.scale[off] == 1).all())


def test_registry_and_config_agree_and_unknown_arch_is_refused() -> None:
    assert tuple(ARCHITECTURES) == ARCHITECTURE_NAMES
    with pytest.raises(ConfigError, match="model.arch must be one of"):
        ModelConfig(arch="transformer-xl")
    with pytest.raises(ConfigError, match="model.arch"):
        ExperimentConfig.from_dict({"model": {"arch": 3}})


def test_dipp_is_irpred_without_relative_encoding_intention_and_kinematics() -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig(arch="dipp", hidden_dim=32, num_heads=4, ff_dim=64, decoder_dim=32,
                                    map_point_dims=(32,), lstm_layers=1, category_dim=4, intention_dim=8,
                                    num_modes=3))
    for key, value in DIPP_OVERRIDES.items():
        assert getattr(model.config, key) == value  # type: ignore[union-attr]
    batch = synthetic_batch(2, seed=1, num_agents=5, num_polylines=3, polyline_points=5)
    pred = model(batch)
    assert pred.lateral_logits is None and pred.mode_logits.shape == (2, 3)
