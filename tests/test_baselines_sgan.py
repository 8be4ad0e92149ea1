"""Social GAN baselines (issue 12): shapes and masks, padding, eval determinism, frame invariance, the
adversarial terms' gradient directions, training through the one trainer and reloading."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest
import torch

from irpred import Predictor
from irpred.baselines import build_model
from irpred.baselines.sgan import ADVERSARIAL_WEIGHT, SocialGAN, SocialGANPooling
from irpred.model.config import ExperimentConfig, ModelConfig, load_config
from irpred.model.net import Prediction
from irpred.training.checkpoint import load_checkpoint, load_model_weights
from irpred.training.synthetic import synthetic_batch
from irpred.training.trainer import train

torch.set_num_threads(1)

TINY = dict(hidden_dim=32, num_modes=4, dropout=0.0)
ARCHS = ["sgan", "sgan-p"]


def tiny(arch: str, **over: object) -> SocialGAN:
    torch.manual_seed(0)
    model = build_model(ModelConfig(arch=arch, **{**TINY, **over}))  # type: ignore[arg-type]
    assert isinstance(model, SocialGAN)
    return model.eval()


@pytest.fixture(scope="module")
def batch() -> dict[str, torch.Tensor]:
    b = synthetic_batch(3, seed=5, num_agents=7, num_polylines=5, polyline_points=8)
    # an agent seen only over the last steps of its history, and one missing in the middle
    mask = b["history_mask"].clone()
    mask[0, 1, :8] = False
    mask[1, 2, 5:9] = False
    b["history_mask"] = mask
    return b


def test_build_model_builds_both() -> None:
    assert type(build_model(ModelConfig(arch="sgan", **TINY))) is SocialGAN  # type: ignore[arg-type]
    model = build_model(ModelConfig(arch="sgan-p", **TINY))  # type: ignore[arg-type]
    assert type(model) is SocialGANPooling
    keys = model.state_dict().keys()
    assert any(k.startswith("discriminator.") for k in keys) and any(k.startswith("pool_mlp.") for k in keys)
    assert not any(k.startswith("pool_") for k in build_model(ModelConfig(arch="sgan", **TINY)).state_dict())  # type: ignore[arg-type]


@pytest.mark.parametrize("arch", ARCHS)
@torch.no_grad()
def test_shapes_masks_and_bounds(batch: dict[str, torch.Tensor], arch: str) -> None:
    model = tiny(arch, min_sigma=0.1, max_rho=0.5)
    calls: list[int] = []
    model.discriminator.register_forward_hook(lambda *_: calls.append(1))
    out = model(batch)
    assert not calls, "inference must not run the discriminator"
    b, n = batch["agent_mask"].shape
    assert out.loc.shape == (b, n, 4, 50, 2) and out.scale.shape == (b, n, 4, 50, 2)
    assert out.rho.shape == (b, n, 4, 50) and out.yaw.shape == (b, n, 4, 50)
    assert out.lateral_logits is None and out.longitudinal_logits is None
    assert torch.equal(out.mode_logits, torch.zeros(b, 4)), "a GAN does not rank its samples"
    assert torch.equal(out.valid, batch["agent_mask"] & batch["history_mask"][..., -1])
    for x in (out.loc, out.scale, out.rho, out.yaw):
        assert bool(torch.isfinite(x).all())
    v = out.valid
    assert bool((out.scale[v] >= 0.1).all()) and bool((out.rho.abs() <= 0.5).all())
    assert bool((out.loc[~v] == 0).all()) and bool((out.rho[~v] == 0).all())
    # the K samples differ (the noise reaches the decoder)
    assert float((out.loc[v][:, 0] - out.loc[v][:, 1]).abs().max()) > 1e-4
    eig = torch.linalg.eigvalsh(out.covariances()[v])
    assert bool((eig > 0).all())


def _pad(batch: dict[str, torch.Tensor], extra: int) -> dict[str, torch.Tensor]:
    """Append garbage-filled padding agents (agent_mask False) and garbage in invalid history steps."""
    g = torch.Generator().manual_seed(1)
    out = dict(batch)
    for key in ("history", "history_mask", "future", "future_mask", "agent_type", "agent_mask", "intention"):
        x = batch[key]
        shape = (x.shape[0], extra, *x.shape[2:])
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


@pytest.mark.parametrize("arch", ARCHS)
@torch.no_grad()
def test_padding_changes_nothing(batch: dict[str, torch.Tensor], arch: str) -> None:
    model = tiny(arch)
    ref = model(batch)
    n = batch["agent_mask"].shape[1]
    out = model(_pad(batch, 3))
    v = ref.valid
    assert not bool(out.valid[:, n:].any())
    torch.testing.assert_close(out.loc[:, :n][v], ref.loc[v], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.scale[:, :n][v], ref.scale[v], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.rho[:, :n][v], ref.rho[v], atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_pooling_sees_the_other_agents(batch: dict[str, torch.Tensor]) -> None:
    """Moving agent 2's history changes agent 0's prediction with pooling, and not without it."""
    moved = dict(batch)
    hist = batch["history"].clone()
    hist[0, 2, :, :2] += torch.tensor([4.0, -3.0])
    moved["history"] = hist
    assert bool(batch["agent_mask"][0, 2]) and bool(batch["history_mask"][0, 2, -1])
    for arch, changes in (("sgan", False), ("sgan-p", True)):
        model = tiny(arch)
        a, b = model(batch).loc[0, 0], model(moved).loc[0, 0]
        if changes:
            assert float((a - b).abs().max()) > 1e-6, arch
        else:
            torch.testing.assert_close(a, b, atol=1e-7, rtol=0.0)


@pytest.mark.parametrize("arch", ARCHS)
@torch.no_grad()
def test_eval_is_deterministic_and_train_is_random(batch: dict[str, torch.Tensor], arch: str) -> None:
    model = tiny(arch)
    a, b = model(batch), model(batch)
    assert torch.equal(a.loc, b.loc) and torch.equal(a.scale, b.scale)
    # the eval noise does not depend on the batch: scene 1 alone gives what it gave inside the batch
    alone = model({k: v[1:2] for k, v in batch.items()})
    torch.testing.assert_close(alone.loc[0], a.loc[1], atol=1e-5, rtol=1e-5)
    model.train()
    torch.manual_seed(3)
    c = model(batch)
    d = model(batch)
    v = a.valid
    assert float((c.loc[v] - d.loc[v]).abs().max()) > 1e-4, "train-mode noise is random"


def _rigid(batch: dict[str, torch.Tensor], angle: float, shift: tuple[float, float]) -> dict[str, torch.Tensor]:
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    t = torch.tensor(shift)
    out = dict(batch)
    for key in ("history", "future"):
        x = batch[key].clone()
        x[..., :2] = x[..., :2] @ rot.T + t
        x[..., 2] = x[..., 2] + angle
        x[..., 3:5] = x[..., 3:5] @ rot.T
        out[key] = x
    pts = batch["map_polylines"].clone()
    pts[..., :2] = pts[..., :2] @ rot.T + t
    pts[..., 2] = pts[..., 2] + angle
    out["map_polylines"] = pts
    return out


@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("angle,shift", [(0.7, (12.0, -5.0)), (-2.5, (-30.0, 40.0))])
@torch.no_grad()
def test_rigid_motion_leaves_agent_frame_outputs_unchanged(batch: dict[str, torch.Tensor], arch: str,
                                                           angle: float, shift: tuple[float, float]) -> None:
    model = tiny(arch)
    ref = model(batch)
    out = model(_rigid(batch, angle, shift))
    v = ref.valid
    torch.testing.assert_close(out.loc[v], ref.loc[v], atol=2e-3, rtol=1e-4)
    torch.testing.assert_close(out.scale[v], ref.scale[v], atol=2e-3, rtol=1e-4)
    torch.testing.assert_close(out.rho[v], ref.rho[v], atol=2e-3, rtol=1e-4)


def _bce(logits: torch.Tensor, label: float) -> torch.Tensor:
    """Binary cross-entropy written out: -(y log sigmoid(s) + (1 - y) log(1 - sigmoid(s)))."""
    p = torch.sigmoid(logits)
    return -(label * torch.log(p) + (1 - label) * torch.log(1 - p)).mean()


@pytest.mark.parametrize("arch", ARCHS)
def test_adversarial_gradients_go_each_sides_way(batch: dict[str, torch.Tensor], arch: str) -> None:
    """The auxiliary loss gives the discriminator the gradient of its own loss (real vs fake) and the
    generator the gradient of its own (fakes scored as real); neither gets the other's."""
    model = tiny(arch).train()
    torch.manual_seed(11)
    pred: Prediction = model(batch)
    disc = [p for n, p in model.named_parameters() if n.startswith("discriminator.")]
    gen = [p for n, p in model.named_parameters() if not n.startswith("discriminator.")]

    torch.manual_seed(5)
    aux = model.auxiliary_loss(pred, batch)
    g_aux_d = torch.autograd.grad(aux, disc, retain_graph=True)
    g_aux_g = torch.autograd.grad(aux, gen, retain_graph=True, allow_unused=True)

    torch.manual_seed(5)
    mode, real_label, gen_label = model.adversarial_draws(pred.loc.shape[0], pred.loc.device)
    assert 0.7 <= real_label <= 1.2 and 0.7 <= gen_label <= 1.2
    real, fake = model.discriminator_features(pred, batch, mode)
    assert real.shape == fake.shape and real.shape[0] > 0 and not real.requires_grad and fake.requires_grad
    # the discriminator's objective, written out with the ordinary (not detached) discriminator
    d_manual = _bce(model.discriminator(real), real_label) + _bce(model.discriminator(fake), 0.0)
    g_manual = _bce(model.discriminator(fake), gen_label)
    g_d = torch.autograd.grad(ADVERSARIAL_WEIGHT * d_manual, disc, retain_graph=True)
    g_g = torch.autograd.grad(ADVERSARIAL_WEIGHT * g_manual, gen, retain_graph=True, allow_unused=True)
    for a, m in zip(g_aux_d, g_d):
        torch.testing.assert_close(a, m, atol=1e-6, rtol=1e-4)
    used = 0
    for a, m in zip(g_aux_g, g_g):
        if m is None:  # e.g. the sigma head: the discriminator sees positions only
            assert a is None or float(a.abs().max()) == 0.0
            continue
        assert a is not None
        torch.testing.assert_close(a, m, atol=1e-6, rtol=1e-4)
        used += int(float(m.abs().max()) > 0)
    assert used > 0, "the generator gets an adversarial gradient"
    # the directions, as each side sees them: a small step down the auxiliary gradient lowers the
    # discriminator's loss (discriminator parameters) and raises the fakes' scores (generator parameters)
    with torch.no_grad():
        for p, g in zip(disc, g_aux_d):
            p.sub_(1e-2 * g / ADVERSARIAL_WEIGHT)
        d_after = _bce(model.discriminator(real), real_label) + _bce(model.discriminator(fake), 0.0)
    assert float(d_after) < float(d_manual.detach())
    score_before = float(model.discriminator(fake).mean().detach())
    with torch.no_grad():
        for p, g in zip(gen, g_aux_g):
            if g is not None:
                p.sub_(1e-2 * g / ADVERSARIAL_WEIGHT)
    torch.manual_seed(11)
    _, fake_after = model.discriminator_features(model(batch), batch, mode)
    assert float(model.discriminator(fake_after).mean().detach()) > score_before


@pytest.mark.parametrize("arch", ARCHS)
def test_trains_with_the_trainer_and_reloads(tmp_path: Path, batch: dict[str, torch.Tensor], arch: str) -> None:
    raw = load_config("smoke").to_dict()
    raw["model"]["arch"] = arch
    raw["train"]["epochs"] = 2
    raw["data"]["num_train"] = 16
    cfg = ExperimentConfig.from_dict(raw)
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs_run == 2
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert len(rows) == 2
    for row in rows:
        for key in ("train_total", "train_reg", "val_ade_5s", "val_min_ade_5s", "val_nll"):
            assert math.isfinite(float(row[key])), (key, row[key])
    ckpt = load_checkpoint(tmp_path / "run" / "last.safetensors")
    assert any(k.startswith("discriminator.") for k in ckpt.model_state)
    model = build_model(ckpt.config.model)
    load_model_weights(model, ckpt)
    model.eval()
    predictor = Predictor.from_checkpoint(tmp_path / "run" / "last.safetensors")
    with torch.no_grad():
        expect = model(batch)
    got = predictor.predict_batch(batch)
    torch.testing.assert_close(got.loc, expect.loc)
    torch.testing.assert_close(got.scale, expect.scale)
    untrained = tiny(arch, **{k: raw["model"][k] for k in ("hidden_dim", "num_modes")})
    with torch.no_grad():
        assert not torch.allclose(untrained(batch).loc, got.loc, atol=1e-3)


@pytest.mark.parametrize("arch", ARCHS)
@pytest.mark.parametrize("history,future", [(3, 12), (1, 4), (20, 50)])
def test_any_history_and_horizon(batch: dict[str, torch.Tensor], arch: str, history: int, future: int) -> None:
    """Histories shorter than the strides and horizons that are not a multiple of them work, with the
    adversarial terms too; a scene without any predicted agent gives neutral outputs."""
    cut = dict(batch)
    for key in ("history", "history_mask"):
        cut[key] = batch[key][:, :, -history:]
    for key in ("future", "future_mask"):
        cut[key] = batch[key][:, :, :future]
    mask = cut["agent_mask"].clone()
    mask[2] = False
    cut["agent_mask"] = mask
    model = tiny(arch, future_steps=future).train()
    out = model(cut)
    assert out.loc.shape[-2] == future and bool(torch.isfinite(out.loc).all())
    assert not bool(out.valid[2].any()) and bool((out.loc[2] == 0).all())
    aux = model.auxiliary_loss(out, cut)
    assert bool(torch.isfinite(aux))
    aux.backward()
    assert all(p.grad is None or bool(torch.isfinite(p.grad).all()) for p in model.parameters())


@pytest.mark.parametrize("arch", ARCHS)
def test_no_predicted_agent(batch: dict[str, torch.Tensor], arch: str) -> None:
    empty = dict(batch)
    empty["agent_mask"] = torch.zeros_like(batch["agent_mask"])
    model = tiny(arch).train()
    out = model(empty)
    assert not bool(out.valid.any()) and bool((out.loc == 0).all()) and bool((out.scale == 1).all())
    assert float(model.auxiliary_loss(out, empty)) == 0.0


@torch.no_grad()
@pytest.mark.parametrize("prior", [True, False])
def test_velocity_prior_units(batch: dict[str, torch.Tensor], prior: bool) -> None:
    """With a zero output layer the decoder continues at the current velocity (prior on) or stands
    still (prior off): the displacement units and the prior are right."""
    model = tiny("sgan", velocity_prior=prior)
    model.output.weight.zero_()
    model.output.bias.zero_()
    out = model(batch)
    v = out.valid
    yaw = out.anchor[..., 2]
    c, s = torch.cos(yaw), torch.sin(yaw)
    vel = batch["history"][:, :, -1, 3:5]
    local_v = torch.stack((c * vel[..., 0] + s * vel[..., 1], -s * vel[..., 0] + c * vel[..., 1]), -1)
    steps = torch.arange(1, 51, dtype=torch.float32) * 0.1
    expect = local_v[:, :, None, None, :] * steps[:, None] if prior else torch.zeros_like(out.loc)
    expect = expect.expand_as(out.loc)
    torch.testing.assert_close(out.loc[v], expect[v], atol=1e-4, rtol=1e-4)
