"""Losses of the two training stages (spec section 3).

- Joint winner-takes-all: k* = argmin_k of the mean displacement over all valid (agent, step) pairs of
  the scene, so one joint mode wins for the whole scene.
- L_reg: smooth-L1 on the winner's (x, y) and wrapped yaw error over the valid steps, plus the same
  position term on each agent's last valid step (the final-step term), in each agent's own frame.
- L_nll: bivariate Gaussian NLL of the winner (calibrates the covariances); with
  ``loss.nll_detach_mean`` the means are detached in it, so the NLL shapes only sigma and rho (it then
  cannot trade position accuracy for a smaller density penalty, and its weight can be raised until the
  covariances are fitted without moving the means).
- L_cls: cross-entropy of the joint-mode logits against k*.
- L_man: cross-entropy of the lateral and longitudinal intentions (labels -1 are ignored), against the
  batch's ``loss.intention_target`` labels (``intention``: the source's where it states one;
  ``intention_rule``: the heading/acceleration rule on the 5 s future), optionally class-weighted
  (``loss.lateral_class_weights`` / ``loss.longitudinal_class_weights``).
- L_top1 (optional, ``loss.top1_weight``): the smooth-L1 position term on the most probable joint mode
  (detached argmax of the scores) instead of the winner, so the top-1 mode is a good single prediction;
  with ``loss.top1_nll_weight`` also the NLL of that mode (its covariance is the one scored).
- L_risk (stage 2): the torch risk twin on each joint mode's predicted AV trajectory against the other
  agents' mode-k Gaussians, as the expectation over the joint-mode probabilities (detached, so the risk
  term moves trajectories and covariances, never the mode probabilities).

Stage 1: L = L_pre + tau L_man. Stage 2: L = L_pre + tau L_man + (1 - tau) L_risk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from irpred.model.config import LossConfig
from irpred.model.geometry import to_local, wrap_angle
from irpred.model.net import Prediction
from irpred.scene import LONGITUDINAL

__all__ = ["LOSS_KEYS", "LossTerms", "bivariate_nll", "compute_loss", "joint_winner", "restarting_agents", "risk_term"]

_LOG_2PI = math.log(2.0 * math.pi)
_ACCELERATE = LONGITUDINAL.index("accelerate")


@dataclass
class LossTerms:
    total: Tensor
    reg: Tensor
    final: Tensor
    yaw: Tensor
    nll: Tensor
    cls: Tensor
    man: Tensor
    risk: Tensor
    winner: Tensor  # (B,) int64
    top1: Tensor

    def scalars(self) -> dict[str, float]:
        return {k: float(getattr(self, k).detach()) for k in LOSS_KEYS}


LOSS_KEYS = ("total", "reg", "final", "yaw", "nll", "cls", "man", "risk", "top1")
"""The scalar loss terms, in the order the metrics log writes them."""


def _masked_mean(values: Tensor, mask: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean of ``values`` over ``mask`` (same shape); 0 (with a graph) when the mask is empty.
    ``weight`` (per agent, (B, N)): a weighted mean over the mask instead (None: every element 1)."""
    m = mask.to(values.dtype)
    if weight is not None:
        m = m * (weight if weight.dim() == m.dim() else weight[..., None])
    return (values * m).sum() / m.sum().clamp_min(1.0)


def restarting_agents(batch: dict[str, Tensor], intention_target: str, speed: float) -> Tensor:
    """(B, N) bool: the agents slower than ``speed`` [m/s] at the current step whose longitudinal
    intention label (``batch[intention_target]``) is "accelerate" (:class:`LossConfig`'s
    ``restart_weight``)."""
    now = batch["history"][:, :, -1]
    slow = torch.linalg.vector_norm(now[..., 3:5], dim=-1) < speed
    return slow & batch["history_mask"][:, :, -1] & (batch[intention_target][..., 1] == _ACCELERATE)


def joint_winner(means_local: Tensor, target_local: Tensor, mask: Tensor) -> Tensor:
    """k* per scene: ``means_local`` (B, N, K, T, 2), ``target_local`` (B, N, T, 2), ``mask`` (B, N, T)
    -> (B,) the mode with the smallest mean displacement over the scene's valid (agent, step) pairs."""
    dist = torch.linalg.vector_norm(means_local - target_local[:, :, None], dim=-1)  # (B, N, K, T)
    m = mask[:, :, None].to(dist.dtype)
    per_mode = (dist * m).sum(dim=(1, 3)) / m.sum(dim=(1, 3)).clamp_min(1.0)  # (B, K)
    return per_mode.argmin(dim=-1)


def bivariate_nll(diff: Tensor, scale: Tensor, rho: Tensor) -> Tensor:
    """Negative log-density of a bivariate normal; ``diff`` (..., 2) = target - mean, ``scale``
    (..., 2) = (sigma_x, sigma_y), ``rho`` (...) the correlation."""
    zx = diff[..., 0] / scale[..., 0]
    zy = diff[..., 1] / scale[..., 1]
    one_m = (1.0 - rho * rho).clamp_min(1e-6)
    quad = (zx * zx + zy * zy - 2.0 * rho * zx * zy) / one_m
    return 0.5 * quad + torch.log(scale[..., 0]) + torch.log(scale[..., 1]) + 0.5 * torch.log(one_m) + _LOG_2PI


def _gather_mode(x: Tensor, winner: Tensor) -> Tensor:
    """Select mode ``winner[b]`` on axis 2 of (B, N, K, ...)."""
    idx = winner.view(-1, 1, 1, *([1] * (x.dim() - 3))).expand(x.shape[0], x.shape[1], 1, *x.shape[3:])
    return x.gather(2, idx).squeeze(2)


def intention_loss(pred: Prediction, intention: Tensor,
                   class_weights: tuple[tuple[float, ...] | None, tuple[float, ...] | None] = (None, None)
                   ) -> Tensor:
    """Mean of the lateral and longitudinal cross-entropies over labelled predicted agents; each head's
    classes weighted by ``class_weights`` (None: equal; the mean is then over the weights, as torch's)."""
    if pred.lateral_logits is None or pred.longitudinal_logits is None:
        return pred.loc.new_zeros(())
    valid = pred.valid
    total = pred.loc.new_zeros(())
    heads = ((pred.lateral_logits, intention[..., 0], class_weights[0]),
             (pred.longitudinal_logits, intention[..., 1], class_weights[1]))
    for logits, labels, weights in heads:
        labels = torch.where(valid, labels, torch.full_like(labels, -1))
        if bool((labels >= 0).any()):
            w = None if weights is None else logits.new_tensor(weights)
            total = total + F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1),
                                            weight=w, ignore_index=-1)
        else:
            total = total + 0.0 * logits.sum()
    return total / 2.0


def risk_term(pred: Prediction, batch: dict[str, Tensor], dt: float, max_agents: int = 0) -> Tensor:
    """Expected risk loss over joint modes of the AV's predicted trajectory (agent 0) against the other
    agents' predicted Gaussians of the same mode. Scenes without another predicted agent contribute 0.

    ``max_agents`` > 0 keeps only that many other agents, the nearest to the AV at the current step
    (far agents add collision probabilities of ~0 but cost as much as near ones)."""
    from irpred.torch_risk import risk_loss

    if max_agents and pred.valid.shape[1] - 1 > max_agents:
        d2 = ((pred.anchor[:, 1:, :2] - pred.anchor[:, :1, :2]) ** 2).sum(-1)
        d2 = d2.masked_fill(~pred.valid[:, 1:], float("inf"))
        keep = torch.topk(d2, max_agents, dim=1, largest=False).indices + 1  # (B, max_agents)
        idx = torch.cat((torch.zeros_like(keep[:, :1]), keep), dim=1)  # the AV first
        pred, batch = _select_agents(pred, batch, idx)

    means = pred.means()  # (B, N, K, T, 2)
    covs = pred.covariances()
    yaws = pred.yaws()
    b, n, k, t, _ = means.shape
    if n < 2:
        return means.new_zeros(())
    ego_xy = means[:, 0]  # (B, K, T, 2)
    start = pred.anchor[:, 0, None, None, :2].expand(b, k, 1, 2)
    steps = torch.diff(torch.cat((start, ego_xy), dim=2), dim=2)
    speed = torch.sqrt((steps * steps).sum(-1) + 1e-9) / dt
    ego = torch.cat((ego_xy, yaws[:, 0, ..., None], speed[..., None]), dim=-1).reshape(b * k, t, 4)
    others = slice(1, n)

    def per_mode(x: Tensor) -> Tensor:  # (B, N-1, K, ...) -> (B*K, N-1, 1, ...)
        return x[:, others].transpose(1, 2).reshape(b * k, n - 1, 1, *x.shape[3:])

    sizes = batch["history"][:, others, -1, 5:7]
    sizes = torch.where(pred.valid[:, others, None], sizes, torch.ones_like(sizes))

    def rep(x: Tensor) -> Tensor:
        return x[:, None].expand(b, k, *x.shape[1:]).reshape(b * k, *x.shape[1:])

    mask = pred.valid[:, others]
    types = batch["agent_type"][:, others]
    ego_size = batch["history"][:, 0, -1, 5:7]  # (B, 2) the AV's length and width
    per_flat = means.new_zeros(b * k)
    # the twin takes one ego size per call: group the scenes by their AV size (one call in practice)
    sizes_av, group = torch.unique(ego_size.detach().cpu(), dim=0, return_inverse=True)
    for g in range(sizes_av.shape[0]):
        sel = torch.nonzero(group.to(means.device).repeat_interleave(k) == g, as_tuple=False).squeeze(1)
        length, width = (float(v) for v in sizes_av[g])
        if not (length > 0 and width > 0):
            raise ValueError(f"risk loss: the AV's length and width must be > 0, got {length}, {width}")
        terms = risk_loss(ego[sel], per_mode(means)[sel], per_mode(covs)[sel], rep(sizes)[sel],
                          rep(types)[sel], agent_mask=rep(mask)[sel], ego_size=(length, width), dt=dt)
        per_flat = per_flat.index_copy(0, sel, terms.risk_loss.to(per_flat.dtype))
    per_scene = per_flat.view(b, k)
    weights = pred.mode_probs().detach()
    active = (pred.valid[:, 0] & mask.any(-1)).to(per_scene.dtype)
    return ((weights * per_scene).sum(-1) * active).sum() / active.sum().clamp_min(1.0)


def _select_agents(pred: Prediction, batch: dict[str, Tensor], idx: Tensor
                   ) -> tuple[Prediction, dict[str, Tensor]]:
    """Agents ``idx`` (B, M) of a prediction and of the batch fields the risk term reads."""
    b = torch.arange(idx.shape[0], device=idx.device)[:, None]
    sub = Prediction(pred.loc[b, idx], pred.scale[b, idx], pred.rho[b, idx], pred.yaw[b, idx], pred.mode_logits,
                     None, None, pred.anchor[b, idx], pred.valid[b, idx])
    return sub, {"history": batch["history"][b, idx], "agent_type": batch["agent_type"][b, idx]}


def compute_loss(pred: Prediction, batch: dict[str, Tensor], config: LossConfig, *, stage: int,
                 dt: float, epoch: int | None = None) -> LossTerms:
    """All loss terms for one batch; ``stage`` 1 or 2 (2 adds the risk loss). ``epoch`` (1-based)
    decides whether the top-1 term is on (``loss.top1_start_epoch``); None counts as on."""
    if stage not in (1, 2):
        raise ValueError(f"stage must be 1 or 2, got {stage}")
    future = batch["future"]
    mask = batch["future_mask"] & pred.valid[..., None]  # (B, N, T)
    anchor = pred.anchor[:, :, None, :]
    target = to_local(future[..., :2], anchor)
    target = torch.where(mask[..., None], target, torch.zeros_like(target))
    # masked like the positions: a NaN yaw at a masked-out step (which Scene.validate allows) made the
    # yaw term, and so the loss, NaN (session 32); finite values give the same bits as before
    target_yaw = torch.where(mask, wrap_angle(future[..., 2] - anchor[..., 2]), torch.zeros_like(future[..., 2]))

    # per-agent weights of the trajectory terms: None (every agent 1, the same bits as before the option)
    # unless restarting agents are weighted (LossConfig.restart_weight)
    weight = None
    if config.restart_weight != 1.0:
        restarting = restarting_agents(batch, config.intention_target, config.restart_speed)
        weight = torch.where(restarting, config.restart_weight, 1.0).to(future.dtype)
    winner = joint_winner(pred.loc.detach(), target, mask)
    loc = _gather_mode(pred.loc, winner)  # (B, N, T, 2)
    scale = _gather_mode(pred.scale, winner)
    rho = _gather_mode(pred.rho, winner)
    yaw = _gather_mode(pred.yaw, winner)

    beta = config.smooth_l1_beta
    pos_err = F.smooth_l1_loss(loc, target, reduction="none", beta=beta).sum(-1)
    reg = _masked_mean(pos_err, mask, weight)
    yaw_err = F.smooth_l1_loss(wrap_angle(yaw - target_yaw), torch.zeros_like(yaw), reduction="none", beta=beta)
    yaw_term = _masked_mean(yaw_err, mask, weight)
    # the final-step term: each agent's last valid future step
    has_future = mask.any(-1)
    steps = torch.arange(mask.shape[-1], device=mask.device)
    last = torch.where(mask, steps, torch.full_like(steps, -1)).max(-1).values.clamp_min(0)  # (B, N)
    idx = last[..., None, None].expand(*last.shape, 1, 2)
    final_err = F.smooth_l1_loss(loc.gather(2, idx).squeeze(2), target.gather(2, idx).squeeze(2),
                                 reduction="none", beta=beta).sum(-1)
    final = _masked_mean(final_err, has_future, weight)
    nll_loc = loc.detach() if config.nll_detach_mean else loc
    nll = _masked_mean(bivariate_nll(target - nll_loc, scale, rho), mask, weight)
    scene_has_target = mask.any(dim=(1, 2))
    ce = F.cross_entropy(pred.mode_logits, winner, reduction="none")
    cls = _masked_mean(ce, scene_has_target)
    man = intention_loss(pred, batch[config.intention_target],
                         (config.lateral_class_weights, config.longitudinal_class_weights))

    pre = (config.reg_weight * (reg + config.final_weight * final + config.yaw_weight * yaw_term)
           + config.nll_weight * nll + config.score_weight * cls)
    total = pre + config.tau * man
    top1 = pred.loc.new_zeros(())
    if config.top1_weight > 0 and (epoch is None or epoch >= config.top1_start_epoch):
        top = pred.mode_logits.detach().argmax(-1)
        top_err = F.smooth_l1_loss(_gather_mode(pred.loc, top), target, reduction="none", beta=beta).sum(-1)
        top1 = _masked_mean(top_err, mask, weight)
        total = total + config.reg_weight * config.top1_weight * top1
        if config.top1_nll_weight > 0:  # the top-1 mode's sigma should cover the top-1 mode's errors
            top_loc = _gather_mode(pred.loc, top)
            top_loc = top_loc.detach() if config.nll_detach_mean else top_loc
            top_nll = bivariate_nll(target - top_loc, _gather_mode(pred.scale, top), _gather_mode(pred.rho, top))
            total = total + config.top1_nll_weight * _masked_mean(top_nll, mask, weight)
    risk = pred.loc.new_zeros(())
    if stage == 2 and config.use_risk:
        risk = risk_term(pred, batch, config.risk_dt or dt, config.risk_max_agents)
        total = total + (1.0 - config.tau) * risk
    return LossTerms(total, reg, final, yaw_term, nll, cls, man, risk, winner, top1)
