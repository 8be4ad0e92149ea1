"""The joint-mode decoder and the joint-mode scores.

Mode k of every agent belongs to joint scene future k. For agent i and mode k the decoder reads
[h_i, e_k] (e_k a learnt mode embedding) and emits, for each of the T steps and in agent i's frame at
the current step, a bivariate Gaussian (mu_x, mu_y, sigma_x, sigma_y, rho) and a yaw.

With ``kinematic=True`` (the reference) the means and yaws are not emitted directly: the decoder emits
controls, a longitudinal acceleration and a turn rate, at ``control_knots`` knots evenly spread over
the horizon (linear in between, so the controls are piecewise linear in time and the implied
acceleration cannot zig-zag from step to step), bounded by ``max_accel`` and ``max_turn_rate`` through
tanh, and integrates them through a unicycle from the agent's current speed and direction of motion
(DIPP's decoder does this for the AV). Position, yaw and speed are then mutually consistent; yaw is the
change of the direction of motion (the slip angle at the current step is kept). Pedestrians and
cyclists use the same model (a point mass with a heading). The joint-mode
scores max-pool the per-(agent, mode) features over the valid agents and map them to one logit per
mode through an MLP; nothing is detached, so the score loss also trains the encoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from irpred.model.encoders import mlp

__all__ = ["JointDecoder", "ModeScorer", "knot_interpolation", "unicycle_rollout"]

MOVING_SPEED = 0.5  # [m/s] below this the direction of motion is unreliable: the agent's heading is used


def knot_interpolation(knots: int, steps: int) -> Tensor:
    """(steps, knots) matrix mapping control values at ``knots`` evenly spaced knots (the first at step 1,
    the last at step ``steps``) to every step, linearly in between."""
    if knots < 2:
        raise ValueError(f"knots must be >= 2, got {knots}")
    pos = torch.linspace(0.0, knots - 1.0, steps, dtype=torch.float64)
    lo = pos.floor().clamp(max=knots - 2).long()
    frac = pos - lo
    w = torch.zeros(steps, knots, dtype=torch.float64)
    w[torch.arange(steps), lo] = 1.0 - frac
    w[torch.arange(steps), lo + 1] += frac
    return w.float()


def unicycle_rollout(velocity: Tensor, accel: Tensor, turn_rate: Tensor, dt: float
                     ) -> tuple[Tensor, Tensor, Tensor]:
    """Integrate per-step controls from the current state, in the agent's frame.

    ``velocity`` (..., 2) the current velocity; ``accel`` and ``turn_rate`` (..., T). Returns positions
    (..., T, 2), the change of the direction of motion (..., T) and speeds (..., T) >= 0, semi-implicit
    Euler: v_t = max(0, v_0 + dt sum a), theta_t = theta_0 + dt sum omega, p_t = p_{t-1} + dt v_t
    (cos theta_t, sin theta_t)."""
    v0 = torch.linalg.vector_norm(velocity, dim=-1)
    moving = v0 > MOVING_SPEED
    theta0 = torch.where(moving, torch.atan2(velocity[..., 1], velocity[..., 0]), torch.zeros_like(v0))
    speed = torch.relu(v0[..., None] + dt * torch.cumsum(accel, dim=-1))
    dtheta = dt * torch.cumsum(turn_rate, dim=-1)
    theta = theta0[..., None] + dtheta
    step = torch.stack((speed * torch.cos(theta), speed * torch.sin(theta)), dim=-1) * dt
    return torch.cumsum(step, dim=-2), dtheta, speed


class JointDecoder(nn.Module):
    times: Tensor  # buffer: the future step instants (s)

    def __init__(self, hidden_dim: int, decoder_dim: int, num_modes: int, future_steps: int,
                 min_sigma: float, max_rho: float, dt: float, velocity_prior: bool,
                 position_scale: float = 1.0, kinematic: bool = False, control_knots: int = 11,
                 max_accel: float = 8.0, max_turn_rate: float = 1.5, control_gain: float = 1.0) -> None:
        super().__init__()
        self.kinematic = kinematic
        self.control_gain = control_gain
        self.dt = dt
        self.max_accel = max_accel
        self.max_turn_rate = max_turn_rate
        self.position_scale = position_scale
        self.velocity_prior = velocity_prior
        self.register_buffer("times", torch.arange(1, future_steps + 1, dtype=torch.float32) * dt,
                             persistent=False)
        self.num_modes = num_modes
        self.future_steps = future_steps
        self.min_sigma = min_sigma
        self.max_rho = max_rho
        self.mode_embedding = nn.Parameter(torch.randn(num_modes, hidden_dim) * 0.5)
        self.trunk = mlp([2 * hidden_dim, decoder_dim, decoder_dim], final_activation=True)
        if kinematic:
            self.control_knots = control_knots
            self.controls = nn.Linear(decoder_dim, control_knots * 2)
            nn.init.zeros_(self.controls.weight)  # start at constant velocity
            nn.init.zeros_(self.controls.bias)
            self.register_buffer("interp", knot_interpolation(control_knots, future_steps), persistent=False)
        else:
            self.loc = nn.Linear(decoder_dim, future_steps * 2)
            self.yaw = nn.Linear(decoder_dim, future_steps)
        self.scale = nn.Linear(decoder_dim, future_steps * 2)
        self.rho = nn.Linear(decoder_dim, future_steps)

    def forward(self, h: Tensor, velocity: Tensor
                ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor | None]:
        """``h`` (B, N, D) and the current velocity in each agent's frame (B, N, 2)
        -> per-(agent, mode) feature (B, N, K, C), loc (B, N, K, T, 2),
        scale (B, N, K, T, 2) > 0, rho (B, N, K, T) in (-max_rho, max_rho), yaw (B, N, K, T), all in
        each agent's current frame, and the per-step controls (B, N, K, T, 2: acceleration [m/s^2],
        turn rate [rad/s]) of the kinematic decoder (None otherwise)."""
        b, n, d = h.shape
        k, t = self.num_modes, self.future_steps
        pair = torch.cat((h[:, :, None].expand(b, n, k, d),
                          self.mode_embedding[None, None].expand(b, n, k, d)), dim=-1)
        feat = self.trunk(pair)
        controls = None
        if self.kinematic:
            raw = torch.tanh(self.control_gain * self.controls(feat).view(b, n, k, self.control_knots, 2))
            bounds = raw.new_tensor([self.max_accel, self.max_turn_rate])
            controls = torch.einsum("tj,bnkjc->bnktc", self.interp, raw * bounds)
            v = velocity[:, :, None, :].expand(b, n, k, 2)
            loc, yaw, _ = unicycle_rollout(v, controls[..., 0], controls[..., 1], self.dt)
        else:
            loc = self.loc(feat).view(b, n, k, t, 2) * self.position_scale  # the head works in scaled units
            if self.velocity_prior:  # the network learns the residual to constant velocity
                loc = loc + velocity[:, :, None, None, :] * self.times[:, None]
            yaw = self.yaw(feat)
        scale = F.softplus(self.scale(feat)).view(b, n, k, t, 2) + self.min_sigma
        rho = self.max_rho * torch.tanh(self.rho(feat))
        return feat, loc, scale, rho, yaw, controls


class ModeScorer(nn.Module):
    """Max-pool over valid agents of the per-(agent, mode) features, then an MLP -> (B, K) logits."""

    def __init__(self, decoder_dim: int) -> None:
        super().__init__()
        self.mlp = mlp([decoder_dim, decoder_dim, 1])

    def forward(self, feat: Tensor, agent_valid: Tensor) -> Tensor:
        masked = feat.masked_fill(~agent_valid[:, :, None, None], float("-inf"))
        pooled = masked.max(dim=1).values  # (B, K, C)
        pooled = torch.where(agent_valid.any(1)[:, None, None], pooled, torch.zeros_like(pooled))
        return self.mlp(pooled).squeeze(-1)
