"""The joint-mode decoder and the joint-mode scores.

Mode k of every agent belongs to joint scene future k. For agent i and mode k the decoder reads
[h_i, e_k] (e_k a learnt mode embedding) and emits, for each of the T steps and in agent i's frame at
the current step, a bivariate Gaussian (mu_x, mu_y, sigma_x, sigma_y, rho) and a yaw. The joint-mode
scores max-pool the per-(agent, mode) features over the valid agents and map them to one logit per
mode through an MLP; nothing is detached, so the score loss also trains the encoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from irpred.model.encoders import mlp

__all__ = ["JointDecoder", "ModeScorer"]


class JointDecoder(nn.Module):
    def __init__(self, hidden_dim: int, decoder_dim: int, num_modes: int, future_steps: int,
                 min_sigma: float, max_rho: float, dt: float, velocity_prior: bool,
                 position_scale: float = 1.0) -> None:
        super().__init__()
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
        self.loc = nn.Linear(decoder_dim, future_steps * 2)
        self.scale = nn.Linear(decoder_dim, future_steps * 2)
        self.rho = nn.Linear(decoder_dim, future_steps)
        self.yaw = nn.Linear(decoder_dim, future_steps)

    def forward(self, h: Tensor, velocity: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """``h`` (B, N, D) and the current velocity in each agent's frame (B, N, 2)
        -> per-(agent, mode) feature (B, N, K, C), loc (B, N, K, T, 2),
        scale (B, N, K, T, 2) > 0, rho (B, N, K, T) in (-max_rho, max_rho), yaw (B, N, K, T); all in
        each agent's current frame."""
        b, n, d = h.shape
        k, t = self.num_modes, self.future_steps
        pair = torch.cat((h[:, :, None].expand(b, n, k, d),
                          self.mode_embedding[None, None].expand(b, n, k, d)), dim=-1)
        feat = self.trunk(pair)
        loc = self.loc(feat).view(b, n, k, t, 2) * self.position_scale  # the head works in scaled units
        if self.velocity_prior:  # the network learns the residual to constant velocity
            loc = loc + velocity[:, :, None, None, :] * self.times[:, None]
        scale = F.softplus(self.scale(feat)).view(b, n, k, t, 2) + self.min_sigma
        rho = self.max_rho * torch.tanh(self.rho(feat))
        yaw = self.yaw(feat)
        return feat, loc, scale, rho, yaw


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
