"""What every baseline shares: the batch's masked inputs in each agent's frame, and the conversion of
decoded positions into a :class:`irpred.model.Prediction`.

The baselines predict in each agent's own frame at the current step (its ``anchor`` pose), as IR-Pred
does, so that the loss and the metrics treat every model alike."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from irpred.model.config import AGENT_TYPES
from irpred.model.geometry import rotate, to_local, wrap_angle
from irpred.model.net import Prediction, validate_batch

__all__ = ["BatchInputs", "batch_inputs", "prediction_from_positions"]


@dataclass
class BatchInputs:
    """A batch's agent-side inputs, masked (padding and invalid steps are zeros)."""

    history: Tensor  # (B, N, H, 7) AV frame, zeros where history_mask is off
    history_mask: Tensor  # (B, N, H)
    valid: Tensor  # (B, N) predicted agents: agent_mask and valid at the current step
    anchor: Tensor  # (B, N, 3) current pose in the AV frame
    local_xy: Tensor  # (B, N, H, 2) past positions in each agent's current frame
    local_velocity: Tensor  # (B, N, H, 2) past velocities in each agent's current frame
    agent_type: Tensor  # (B, N) type codes ("unknown" on padding)


def batch_inputs(batch: dict[str, Tensor], num_map_types: int) -> BatchInputs:
    """Validate ``batch`` (the collate contract) and express each agent's history in its own frame."""
    validate_batch(batch, num_map_types)
    mask = batch["history_mask"]
    hist = torch.where(mask[..., None], batch["history"], torch.zeros_like(batch["history"]))
    valid = batch["agent_mask"] & mask[..., -1]
    anchor = hist[:, :, -1, :3]
    c, s = torch.cos(anchor[..., 2]), torch.sin(anchor[..., 2])
    local_xy = to_local(hist[..., :2], anchor[:, :, None, :])
    local_vel = rotate(hist[..., 3:5], c[..., None], -s[..., None])
    m = mask[..., None]
    local_xy = torch.where(m, local_xy, torch.zeros_like(local_xy))
    local_vel = torch.where(m, local_vel, torch.zeros_like(local_vel))
    agent_type = torch.where(batch["agent_mask"], batch["agent_type"],
                             torch.full_like(batch["agent_type"], AGENT_TYPES.index("unknown")))
    return BatchInputs(hist, mask, valid, anchor, local_xy, local_vel, agent_type)


def _yaw_from_positions(loc: Tensor, min_step: float = 0.05) -> Tensor:
    """Heading (B, N, K, T) of the displacement between consecutive decoded positions (agent frame,
    starting from the origin); where a step is shorter than ``min_step`` metres, the previous heading
    is kept (0 at the start: the agent's current yaw)."""
    prev = torch.cat((torch.zeros_like(loc[..., :1, :]), loc[..., :-1, :]), dim=-2)
    d = loc - prev
    heading = torch.atan2(d[..., 1], d[..., 0])
    moving = torch.linalg.vector_norm(d, dim=-1) > min_step
    out = []
    last = torch.zeros_like(heading[..., 0])
    for t in range(loc.shape[-2]):
        last = torch.where(moving[..., t], heading[..., t], last)
        out.append(last)
    return wrap_angle(torch.stack(out, dim=-1))


def prediction_from_positions(loc: Tensor, scale: Tensor, rho: Tensor, mode_logits: Tensor,
                              inputs: BatchInputs, *, yaw: Tensor | None = None,
                              lateral_logits: Tensor | None = None,
                              longitudinal_logits: Tensor | None = None) -> Prediction:
    """Assemble a :class:`Prediction` from per-agent-frame positions ``loc`` (B, N, K, T, 2), sigmas
    ``scale`` (B, N, K, T, 2) and correlations ``rho`` (B, N, K, T); unpredicted agents get the
    neutral outputs IR-Pred gives them (zeros, unit sigma). ``yaw`` defaults to the heading of the
    decoded displacements."""
    v5 = inputs.valid[:, :, None, None, None]
    loc = torch.where(v5, loc, torch.zeros_like(loc))
    if yaw is None:
        yaw = _yaw_from_positions(loc.detach())
    scale = torch.where(v5, scale, torch.ones_like(scale))
    rho = torch.where(v5[..., 0], rho, torch.zeros_like(rho))
    yaw = torch.where(v5[..., 0], yaw, torch.zeros_like(yaw))
    return Prediction(loc, scale, rho, yaw, mode_logits, lateral_logits, longitudinal_logits,
                      inputs.anchor, inputs.valid, None)
