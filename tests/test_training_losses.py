"""Losses and metrics on hand-made cases (issue 4, checks 5)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from irpred.model import LossConfig
from irpred.model.config import ConfigError
from irpred.model.net import Prediction
from irpred.training.losses import (
    bivariate_nll,
    compute_loss,
    intention_loss,
    joint_winner,
    restarting_agents,
    risk_term,
)
from irpred.training.metrics import TrajectoryMetrics, constant_velocity

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad")


def make_pred(loc: torch.Tensor, *, scale: float = 1.0, logits: torch.Tensor | None = None,
              anchor: torch.Tensor | None = None) -> Prediction:
    """A Prediction from hand-made means (B, N, K, T, 2) in the agent frames (identity anchors)."""
    b, n, k, t, _ = loc.shape
    return Prediction(
        loc=loc.clone().requires_grad_(True), scale=torch.full((b, n, k, t, 2), scale),
        rho=torch.zeros(b, n, k, t), yaw=torch.zeros(b, n, k, t),
        mode_logits=torch.zeros(b, k) if logits is None else logits,
        lateral_logits=None, longitudinal_logits=None,
        anchor=torch.zeros(b, n, 3) if anchor is None else anchor, valid=torch.ones(b, n, dtype=torch.bool))


def make_batch(future_xy: torch.Tensor) -> dict[str, torch.Tensor]:
    b, n, t, _ = future_xy.shape
    future = torch.zeros(b, n, t, 5)
    future[..., :2] = future_xy
    hist = torch.zeros(b, n, 20, 7)
    hist[..., 5] = 4.5
    hist[..., 6] = 1.8
    return {"future": future, "future_mask": torch.ones(b, n, t, dtype=torch.bool),
            "intention": torch.full((b, n, 2), -1, dtype=torch.long), "history": hist,
            "agent_type": torch.zeros(b, n, dtype=torch.long)}


def test_joint_winner_picks_the_best_scene_mode_not_per_agent() -> None:
    t = 4
    target = torch.zeros(1, 2, t, 2)
    loc = torch.zeros(1, 2, 3, t, 2)
    # mode 0: perfect for agent 0, 10 m off for agent 1; mode 1: 2 m off for both; mode 2: 20 m off
    loc[0, 1, 0, :, 0] = 10.0
    loc[0, :, 1, :, 0] = 2.0
    loc[0, :, 2, :, 1] = 20.0
    mask = torch.ones(1, 2, t, dtype=torch.bool)
    assert joint_winner(loc, target, mask).tolist() == [1]
    # masking agent 1 out makes mode 0 the winner
    mask[0, 1] = False
    assert joint_winner(loc, target, mask).tolist() == [0]


def test_bivariate_nll_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        sx, sy = rng.uniform(0.2, 3.0, 2)
        rho = rng.uniform(-0.9, 0.9)
        diff = rng.normal(size=2) * 2
        cov = np.array([[sx * sx, rho * sx * sy], [rho * sx * sy, sy * sy]])
        expect = -multivariate_normal(mean=np.zeros(2), cov=cov).logpdf(diff)
        got = bivariate_nll(torch.tensor(diff), torch.tensor([sx, sy]), torch.tensor(rho, dtype=torch.float64))
        assert float(got) == pytest.approx(expect, rel=1e-9)


def test_regression_terms_on_a_hand_made_case() -> None:
    t = 5
    target = torch.zeros(1, 1, t, 2)
    target[0, 0, :, 0] = torch.arange(1, t + 1, dtype=torch.float32)
    loc = torch.zeros(1, 1, 2, t, 2)
    loc[0, 0, 0] = target[0, 0]
    loc[0, 0, 0, :, 1] = 0.5  # winner: 0.5 m lateral error at every step
    loc[0, 0, 1, :, 1] = 5.0
    cfg = LossConfig(reg_weight=1.0, final_weight=1.0, yaw_weight=0.0, nll_weight=0.0, score_weight=0.0, tau=0.0)
    terms = compute_loss(make_pred(loc), make_batch(target), cfg, stage=1, dt=0.1)
    assert terms.winner.tolist() == [0]
    # smooth-L1 (beta 1) of 0.5 is 0.5 * 0.5^2 = 0.125 per step, summed over x, y
    assert float(terms.reg) == pytest.approx(0.125)
    assert float(terms.final) == pytest.approx(0.125)
    assert float(terms.total) == pytest.approx(0.25)
    # mode CE with uniform logits = log K
    assert float(terms.cls) == pytest.approx(math.log(2))
    # the final-step term uses the last *valid* step
    batch = make_batch(target)
    batch["future_mask"][0, 0, 3:] = False
    loc2 = loc.clone()
    loc2[0, 0, 0, 2, 1] = 2.5  # the last valid step (index 2) is 2.5 m off: smooth-L1 = 2.0
    terms = compute_loss(make_pred(loc2), batch, cfg, stage=1, dt=0.1)
    assert float(terms.final) == pytest.approx(2.0)


def test_restart_weight_weights_the_slow_agents_labelled_accelerate() -> None:
    t = 5
    target = torch.zeros(1, 2, t, 2)
    loc = torch.zeros(1, 2, 1, t, 2)
    loc[0, 0, 0, :, 1] = 0.5  # agent 0: 0.5 m off at every step (smooth-L1 0.125); agent 1 exact
    batch = make_batch(target)
    batch["history"][0, 1, :, 3] = 10.0  # agent 1 drives at 10 m/s, agent 0 stands
    batch["history_mask"] = torch.ones(1, 2, 20, dtype=torch.bool)
    batch["intention"][0, :, 1] = 0  # both labelled accelerate
    base = dict(reg_weight=1.0, final_weight=1.0, yaw_weight=0.0, nll_weight=0.0, score_weight=0.0, tau=0.0)
    plain = compute_loss(make_pred(loc), batch, LossConfig(**base), stage=1, dt=0.1)
    assert float(plain.reg) == pytest.approx(0.0625) and float(plain.final) == pytest.approx(0.0625)
    assert restarting_agents(batch, "intention", 2.0).tolist() == [[True, False]]
    weighted = compute_loss(make_pred(loc), batch, LossConfig(**base, restart_weight=3.0), stage=1, dt=0.1)
    assert float(weighted.reg) == pytest.approx(3 * 0.125 / 4) and float(weighted.final) == pytest.approx(3 * 0.125 / 4)
    # weight 1 is the unweighted loss, bit for bit
    same = compute_loss(make_pred(loc), batch, LossConfig(**base, restart_weight=1.0), stage=1, dt=0.1)
    assert torch.equal(same.total, plain.total)
    # not restarting: labelled constant, faster than restart_speed, or no current state
    for change in ("label", "speed", "mask"):
        b = {k: v.clone() for k, v in batch.items()}
        if change == "label":
            b["intention"][0, 0, 1] = 1
        elif change == "speed":
            b["history"][0, 0, -1, 3] = 2.5
        else:
            b["history_mask"][0, 0, -1] = False
        terms = compute_loss(make_pred(loc), b, LossConfig(**base, restart_weight=3.0), stage=1, dt=0.1)
        assert float(terms.reg) == pytest.approx(0.0625), change
    for key in ("restart_weight", "restart_speed"):
        for bad in (0.0, -1.0, float("nan"), True):
            with pytest.raises(ConfigError, match=f"loss.{key}"):
                LossConfig(**{key: bad})


def test_loss_is_computed_in_agent_frames() -> None:
    """The same error seen from a rotated and translated agent frame gives the same loss."""
    t = 3
    target_world = torch.tensor([[[[10.0, 5.0], [11.0, 5.0], [12.0, 5.0]]]])
    anchor = torch.tensor([[[9.0, 5.0, math.pi / 2]]])
    # in the agent frame (heading +y), world +x is local -y
    loc = torch.zeros(1, 1, 1, t, 2)
    loc[0, 0, 0, :, 1] = -torch.tensor([1.0, 2.0, 3.0])
    cfg = LossConfig(yaw_weight=0.0)
    terms = compute_loss(make_pred(loc, anchor=anchor), make_batch(target_world), cfg, stage=1, dt=0.1)
    assert float(terms.reg) == pytest.approx(0.0, abs=1e-6)


def test_intention_loss_ignores_unlabelled() -> None:
    loc = torch.zeros(1, 2, 1, 3, 2)
    pred = make_pred(loc)._replace(lateral_logits=torch.tensor([[[5.0, 0.0, 0.0], [0.0, 0.0, 9.0]]]),
                                   longitudinal_logits=torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]))
    labels = torch.tensor([[[0, 1], [-1, -1]]])
    loss = intention_loss(pred, labels)
    lat = -torch.log_softmax(torch.tensor([5.0, 0.0, 0.0]), 0)[0]
    lon = math.log(3)
    assert float(loss) == pytest.approx((float(lat) + lon) / 2, rel=1e-5)


def test_risk_term_prefers_the_safe_mode_and_has_gradients() -> None:
    """AV driving at an oncoming agent: higher risk than AV driving away; gradients reach the means."""
    t = 20
    times = torch.arange(1, t + 1, dtype=torch.float32) * 0.1
    loc = torch.zeros(1, 2, 2, t, 2)
    loc[0, 0, 0, :, 0] = 10 * times  # mode 0: AV drives +x at 10 m/s
    loc[0, 0, 1, :, 0] = -10 * times  # mode 1: AV reverses away
    loc[0, 1, :, :, 0] = 20 - 10 * times  # agent 1 comes from x=20 towards the AV (both modes)
    anchor = torch.zeros(1, 2, 3)
    anchor[0, 1] = torch.tensor([0.0, 0.0, 0.0])
    batch = make_batch(torch.zeros(1, 2, t, 2))
    for logits, expect in ((torch.tensor([[5.0, -5.0]]), "high"), (torch.tensor([[-5.0, 5.0]]), "low")):
        pred = make_pred(loc, scale=0.5, logits=logits, anchor=anchor)
        r = risk_term(pred, batch, 0.1)
        if expect == "high":
            high = float(r)
            r.backward()
            assert pred.loc.grad is not None and float(pred.loc.grad.abs().sum()) > 0
        else:
            low = float(r)
    assert high > 10 * max(low, 1e-9)


def test_stage_two_adds_the_risk_loss() -> None:
    t = 10
    loc = torch.zeros(1, 2, 1, t, 2)
    loc[0, 1, 0, :, 0] = 1.0  # agent 1 sits on the AV
    batch = make_batch(torch.zeros(1, 2, t, 2))
    cfg = LossConfig(tau=0.25)
    s1 = compute_loss(make_pred(loc), batch, cfg, stage=1, dt=0.1)
    s2 = compute_loss(make_pred(loc), batch, cfg, stage=2, dt=0.1)
    assert float(s1.risk) == 0.0 and float(s2.risk) > 0.0
    assert float(s2.total) == pytest.approx(float(s1.total) + 0.75 * float(s2.risk), rel=1e-5)
    off = compute_loss(make_pred(loc), batch, LossConfig(use_risk=False), stage=2, dt=0.1)
    assert float(off.risk) == 0.0
    with pytest.raises(ValueError, match="stage"):
        compute_loss(make_pred(loc), batch, cfg, stage=3, dt=0.1)


def test_top1_term_trains_the_most_probable_mode_not_the_winner() -> None:
    t = 4
    target = torch.zeros(1, 1, t, 2)
    loc = torch.zeros(1, 1, 2, t, 2)
    loc[0, 0, 0, :, 1] = 0.5  # mode 0 wins (0.5 m off)
    loc[0, 0, 1, :, 1] = 3.0  # mode 1 is 3 m off but the scorer ranks it first
    logits = torch.tensor([[0.0, 2.0]])
    batch = make_batch(target)
    base = dict(reg_weight=0.5, final_weight=0.0, yaw_weight=0.0, nll_weight=0.0, score_weight=0.0, tau=0.0)
    off = compute_loss(make_pred(loc, logits=logits), batch, LossConfig(**base), stage=1, dt=0.1)
    assert float(off.top1) == 0.0
    pred = make_pred(loc, logits=logits)
    on = compute_loss(pred, batch, LossConfig(**base, top1_weight=2.0), stage=1, dt=0.1)
    assert int(on.winner) == 0
    assert float(on.top1) == pytest.approx(2.5)  # smooth-L1 (beta 1) of a 3 m error: 3 - 0.5
    assert float(on.total) == pytest.approx(float(off.total) + 0.5 * 2.0 * 2.5, rel=1e-6)
    on.total.backward()
    assert pred.loc.grad is not None and float(pred.loc.grad[0, 0, 1].abs().sum()) > 0  # the top mode moves
    # when the winner is the top mode the term is the winner's position term
    same = compute_loss(make_pred(loc, logits=logits.flip(-1)), batch, LossConfig(**base, top1_weight=1.0),
                        stage=1, dt=0.1)
    assert float(same.top1) == pytest.approx(float(same.reg))
    # top1_start_epoch gates it by epoch; epoch None (validation, tests) counts as on
    late = LossConfig(**base, top1_weight=1.0, top1_start_epoch=3)
    assert float(compute_loss(make_pred(loc, logits=logits), batch, late, stage=1, dt=0.1, epoch=2).top1) == 0.0
    assert float(compute_loss(make_pred(loc, logits=logits), batch, late, stage=1, dt=0.1, epoch=3).top1) > 0.0
    with pytest.raises(ValueError, match="top1_weight"):
        LossConfig(top1_weight=-1.0)
    with pytest.raises(ValueError, match="top1_start_epoch"):
        LossConfig(top1_start_epoch=0)


def test_metrics_on_hand_made_numbers() -> None:
    t = 50
    future = torch.zeros(1, 2, t, 5)
    means = torch.zeros(1, 2, 2, t, 2)
    means[0, :, 0, :, 1] = 1.0  # mode 0: 1 m off everywhere
    means[0, 0, 1, :, 1] = 3.0  # mode 1: 3 m off for agent 0, exact for agent 1
    probs = torch.tensor([[0.7, 0.3]])
    mask = torch.ones(1, 2, t, dtype=torch.bool)
    mask[0, 1, 25:] = False  # agent 1 has no 5 s ground truth
    m = TrajectoryMetrics()
    m.update(means, probs, future, mask, torch.ones(1, 2, dtype=torch.bool))
    out = m.compute()
    assert out["ade_1s"] == pytest.approx(1.0)
    assert out["min_ade_1s"] == pytest.approx((1.0 + 0.0) / 2)
    assert out["ade_5s"] == pytest.approx(1.0)
    assert out["fde_5s"] == pytest.approx(1.0)  # only agent 0 counts at 5 s
    assert out["min_fde_5s"] == pytest.approx(1.0)
    assert out["mr_2m"] == 0.0
    assert out["brier_min_fde_5s"] == pytest.approx(1.0 + 0.3 ** 2)
    m.reset()
    means2 = means.clone()
    means2[0, 0, 0, :, 1] = 2.5
    m.update(means2, probs, future, mask, torch.ones(1, 2, dtype=torch.bool))
    assert m.compute()["mr_2m"] == 1.0


def test_calibration_of_a_true_gaussian() -> None:
    g = torch.Generator().manual_seed(0)
    b, n, t = 20, 10, 50
    cov = torch.tensor([[2.0, 0.6], [0.6, 0.5]])
    chol = torch.linalg.cholesky(cov)
    samples = torch.randn(b, n, t, 2, generator=g) @ chol.T
    future = torch.zeros(b, n, t, 5)
    future[..., :2] = samples
    m = TrajectoryMetrics()
    m.update(torch.zeros(b, n, 1, t, 2), torch.ones(b, 1), future, torch.ones(b, n, t, dtype=torch.bool),
             torch.ones(b, n, dtype=torch.bool), covariances=cov.expand(b, n, 1, t, 2, 2))
    out = m.compute()
    assert out["cal_1sigma"] == pytest.approx(1 - math.exp(-0.5), abs=0.02)
    assert out["cal_2sigma"] == pytest.approx(1 - math.exp(-2.0), abs=0.02)


def test_constant_velocity_is_exact_on_constant_velocity_motion() -> None:
    hist = torch.zeros(1, 1, 20, 7)
    hist[0, 0, -1, :2] = torch.tensor([3.0, -1.0])
    hist[0, 0, -1, 3:5] = torch.tensor([2.0, 0.5])
    cv = constant_velocity(hist, torch.ones(1, 1, 20, dtype=torch.bool), 50, 0.1)
    assert cv.shape == (1, 1, 1, 50, 2)
    torch.testing.assert_close(cv[0, 0, 0, -1], torch.tensor([3.0 + 10.0, -1.0 + 2.5]))
    torch.testing.assert_close(cv[0, 0, 0, 9], torch.tensor([3.0 + 2.0, -1.0 + 0.5]))


def test_risk_term_nearest_agents_only() -> None:
    """Keeping the 1 nearest agent drops a far one (same risk) but not a near one (risk changes)."""
    t = 20
    times = torch.arange(1, t + 1, dtype=torch.float32) * 0.1
    loc = torch.zeros(1, 3, 1, t, 2)
    loc[0, 0, 0, :, 0] = 10 * times
    anchor = torch.zeros(1, 3, 3)
    anchor[0, 1, :2] = torch.tensor([20.0, 0.0])  # agent 1 drives at the AV
    loc[0, 1, 0, :, 0] = -10 * times
    anchor[0, 2, :2] = torch.tensor([200.0, 0.0])  # agent 2 is far away
    batch = make_batch(torch.zeros(1, 3, t, 2))
    pred = make_pred(loc, scale=0.5, anchor=anchor)
    full = float(risk_term(pred, batch, 0.1))
    near = float(risk_term(pred, batch, 0.1, max_agents=1))
    assert full > 0
    # n (the number of agents) enters the cost normalisation, so compare against a 2-agent scene
    two = make_pred(loc[:, :2], scale=0.5, anchor=anchor[:, :2])
    assert near == pytest.approx(float(risk_term(two, {k: v[:, :2] for k, v in batch.items()}, 0.1)), rel=1e-6)
