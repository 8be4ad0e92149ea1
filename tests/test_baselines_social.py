"""The learned social baselines (issue 12): Social LSTM and Pishgu — shapes, masks, padding, frame
invariance, interaction, gradients, training through the one trainer and reloading."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import torch
from torch import nn
from torch.utils.data import DataLoader

from irpred import Predictor
from irpred.baselines import build_model
from irpred.model import ModelConfig, load_config
from irpred.model.config import packaged_config_path
from irpred.model.net import Prediction
from irpred.scene import collate_scenes
from irpred.training.losses import compute_loss
from irpred.training.synthetic import synthetic_batch
from irpred.training.trainer import build_datasets, evaluate, train

torch.set_num_threads(1)

ARCHS = ["s-lstm", "pishgu"]
TINY = dict(hidden_dim=16, dropout=0.0)


def tiny_model(arch: str, **over: object) -> nn.Module:
    torch.manual_seed(0)
    return build_model(ModelConfig(arch=arch, **{**TINY, **over})).eval()  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def batch() -> dict[str, torch.Tensor]:
    b = synthetic_batch(3, seed=5, num_agents=7, num_polylines=5, polyline_points=8)
    # some real agents miss their first history steps (entering the scene)
    mask = b["history_mask"].clone()
    mask[0, 1, :7] = False
    mask[1, 2, :12] = False
    b["history_mask"] = mask
    return b


def _pad(batch: dict[str, torch.Tensor], extra_agents: int) -> dict[str, torch.Tensor]:
    """Append garbage-filled agent slots whose agent_mask is False (history_mask True inside them), and
    put garbage into the invalid history steps of the real agents."""
    g = torch.Generator().manual_seed(1)
    out = dict(batch)
    for key in ("history", "history_mask", "future", "future_mask", "agent_type", "agent_mask", "intention",
                "intention_rule"):
        if key not in batch:
            continue
        x = batch[key]
        shape = (x.shape[0], extra_agents, *x.shape[2:])
        if x.dtype == torch.bool:
            pad = torch.full(shape, key in ("history_mask", "future_mask"), dtype=torch.bool)
        elif x.is_floating_point():
            pad = torch.randn(shape, generator=g) * 100
        else:
            pad = torch.randint(0, 3, shape, generator=g)
        out[key] = torch.cat((x, pad), 1)
    hist = out["history"].clone()
    hist[~out["history_mask"]] = 1e6
    out["history"] = hist
    return out


def _transform(batch: dict[str, torch.Tensor], angle: float, shift: tuple[float, float]) -> dict[str, torch.Tensor]:
    """The scene rotated by ``angle`` and translated by ``shift`` (history, future and map)."""
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    t = torch.tensor(shift)
    out = dict(batch)
    hist = batch["history"].clone()
    hist[..., :2] = hist[..., :2] @ rot.T + t
    hist[..., 2] = torch.remainder(hist[..., 2] + angle + math.pi, 2 * math.pi) - math.pi
    hist[..., 3:5] = hist[..., 3:5] @ rot.T
    out["history"] = hist
    fut = batch["future"].clone()
    fut[..., :2] = fut[..., :2] @ rot.T + t
    out["future"] = fut
    pts = batch["map_polylines"].clone()
    pts[..., :2] = pts[..., :2] @ rot.T + t
    pts[..., 2] = pts[..., 2] + angle
    out["map_polylines"] = pts
    return out


def _check_prediction(out: Prediction, batch: dict[str, torch.Tensor], cfg: ModelConfig) -> None:
    b, n = batch["agent_mask"].shape
    t = cfg.future_steps
    assert out.loc.shape == (b, n, 1, t, 2) and out.scale.shape == (b, n, 1, t, 2)
    assert out.rho.shape == (b, n, 1, t) and out.yaw.shape == (b, n, 1, t)
    assert out.mode_logits.shape == (b, 1)
    assert out.lateral_logits is None and out.longitudinal_logits is None
    assert torch.equal(out.valid, batch["agent_mask"] & batch["history_mask"][..., -1])
    for x in (out.loc, out.scale, out.rho, out.yaw, out.mode_logits):
        assert bool(torch.isfinite(x).all())
    v = out.valid
    assert bool((out.scale[v] >= cfg.min_sigma).all())
    assert bool((out.rho.abs() <= cfg.max_rho).all())
    # unpredicted agents: the neutral outputs
    assert bool((out.loc[~v] == 0).all()) and bool((out.scale[~v] == 1).all()) and bool((out.rho[~v] == 0).all())
    eig = torch.linalg.eigvalsh(out.covariances()[v])
    assert bool((eig > 0).all())
    torch.testing.assert_close(out.mode_probs(), torch.ones(b, 1))


@pytest.mark.parametrize("arch", ARCHS)
def test_build_model_from_arch(arch: str) -> None:
    cls = {"s-lstm": "SocialLSTM", "pishgu": "Pishgu"}[arch]
    assert type(tiny_model(arch)).__name__ == cls


@pytest.mark.parametrize("arch", ARCHS)
def test_shapes_masks_and_bounds(arch: str, batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model(arch)
    with torch.no_grad():
        out = model(batch)
    _check_prediction(out, batch, model.config)
    # an agent that is not valid at the current step is not predicted
    assert not bool(out.valid[0, 1]) or bool(batch["history_mask"][0, 1, -1])


@pytest.mark.parametrize("arch", ARCHS)
def test_other_lengths(arch: str) -> None:
    """Any N, H and T: one agent, a short and an odd-length history, an odd future."""
    model = tiny_model(arch, future_steps=7)
    for n, h in ((1, 20), (4, 5), (3, 11), (2, 1)):
        b = synthetic_batch(2, seed=2, num_agents=n, num_polylines=3, polyline_points=4)
        b["history"] = b["history"][:, :, -h:]
        b["history_mask"] = b["history_mask"][:, :, -h:]
        b["future"] = b["future"][:, :, :7]
        b["future_mask"] = b["future_mask"][:, :, :7]
        with torch.no_grad():
            out = model(b)
        _check_prediction(out, b, model.config)


@pytest.mark.parametrize("arch", ARCHS)
def test_padding_changes_nothing(arch: str, batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model(arch)
    with torch.no_grad():
        ref = model(batch)
        out = model(_pad(batch, 3))
    n = batch["agent_mask"].shape[1]
    v = ref.valid
    assert torch.equal(out.valid[:, :n], v) and not bool(out.valid[:, n:].any())
    for a, r in ((out.loc, ref.loc), (out.scale, ref.scale), (out.rho, ref.rho)):
        torch.testing.assert_close(a[:, :n][v], r[v], atol=1e-5, rtol=1e-5)


def _with_close_neighbour(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Agent 1 of scene 0 moved to drive 6 m ahead of agent 0, 1 m to its left, for its whole history."""
    out = dict(batch)
    hist = batch["history"].clone()
    mask = batch["history_mask"].clone()
    ego = hist[0, 0]
    c, s = torch.cos(ego[:, 2]), torch.sin(ego[:, 2])
    hist[0, 1] = ego
    hist[0, 1, :, 0] = ego[:, 0] + 6.0 * c - 1.0 * s
    hist[0, 1, :, 1] = ego[:, 1] + 6.0 * s + 1.0 * c
    mask[0, 1] = mask[0, 0]
    out["history"], out["history_mask"] = hist, mask
    am = batch["agent_mask"].clone()
    am[0, 1] = True
    out["agent_mask"] = am
    return out


@pytest.mark.parametrize("arch", ARCHS)
def test_neighbours_change_the_prediction(arch: str, batch: dict[str, torch.Tensor]) -> None:
    """The interaction is live: removing a close neighbour changes agent 0's prediction, and the
    padding comparison above would see it."""
    model = tiny_model(arch)
    near = _with_close_neighbour(batch)
    alone = dict(near)
    am = near["agent_mask"].clone()
    am[0, 1] = False
    alone["agent_mask"] = am
    with torch.no_grad():
        a, b = model(near), model(alone)
    assert bool(a.valid[0, 0]) and bool(b.valid[0, 0])
    assert not torch.allclose(a.loc[0, 0], b.loc[0, 0], atol=1e-4)


@pytest.mark.parametrize("arch", ARCHS)
def test_rigid_motion_leaves_agent_frame_outputs(arch: str, batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model(arch)
    near = _with_close_neighbour(batch)
    with torch.no_grad():
        ref = model(near)
        out = model(_transform(near, 0.9, (40.0, -25.0)))
    v = ref.valid
    assert torch.equal(out.valid, v)
    for a, r in ((out.loc, ref.loc), (out.scale, ref.scale), (out.rho, ref.rho)):
        torch.testing.assert_close(a[v], r[v], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize("arch", ARCHS)
def test_gradients_reach_every_parameter(arch: str, batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model(arch).train()
    near = _with_close_neighbour(batch)
    cfg = load_config(packaged_config_path("smoke"))
    terms = compute_loss(model(near), near, cfg.loss, stage=1, dt=model.config.dt)
    assert bool(torch.isfinite(terms.total))
    terms.total.backward()
    for name, p in model.named_parameters():
        assert p.grad is not None, name
        assert bool(torch.isfinite(p.grad).all()), name
        assert float(p.grad.abs().sum()) > 0, name


@pytest.mark.parametrize("arch", ARCHS)
def test_trains_with_the_trainer_and_reloads(arch: str, tmp_path: Path) -> None:
    base = load_config(packaged_config_path("smoke"))
    cfg = dataclasses.replace(base, model=dataclasses.replace(base.model, arch=arch),
                              train=dataclasses.replace(base.train, epochs=2))
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs_run == 2
    totals = [row["train_total"] for row in result.history]
    assert all(math.isfinite(x) for x in totals)
    assert totals[-1] < totals[0], totals
    # the checkpoint reloads through the Predictor into the same network: its validation metrics match
    # the ones the trainer logged for the last epoch
    pred = Predictor.from_checkpoint(tmp_path / "run" / "last.safetensors")
    assert type(pred.model).__name__ == type(build_model(cfg.model)).__name__
    val = build_datasets(cfg, splits=("val",), progress=False)["val"]
    loader = DataLoader(val, batch_size=cfg.train.batch_size, shuffle=False, collate_fn=collate_scenes)
    again = evaluate(pred.model, loader, cfg, torch.device("cpu"))
    last = result.history[-1]
    for key in ("ade_5s", "fde_5s", "loss"):
        assert key in again, sorted(again)
        assert again[key] == pytest.approx(last[f"val_{key}"], rel=1e-5, abs=1e-6)
