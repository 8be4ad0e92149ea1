"""The intention module: lateral and longitudinal heads and the fused intention feature Z.

Each head is an MLP over the interaction feature giving 3 logits (lateral left/straight/right,
longitudinal accelerate/constant/decelerate, the codes of ``irpred.scene.LATERAL`` / ``LONGITUDINAL``).
Their softmax probabilities weight an intention-specific embedding table each, the two expectations are
fused by an MLP into Z, and [h, Z] is projected back to the model width.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from irpred.model.encoders import mlp
from irpred.scene import LATERAL, LONGITUDINAL

__all__ = ["IntentionModule"]


class IntentionModule(nn.Module):
    def __init__(self, hidden_dim: int, intention_dim: int) -> None:
        super().__init__()
        self.lateral_head = mlp([hidden_dim, hidden_dim, len(LATERAL)])
        self.longitudinal_head = mlp([hidden_dim, hidden_dim, len(LONGITUDINAL)])
        self.lateral_embedding = nn.Parameter(torch.randn(len(LATERAL), intention_dim) * 0.1)
        self.longitudinal_embedding = nn.Parameter(torch.randn(len(LONGITUDINAL), intention_dim) * 0.1)
        self.fuse = mlp([2 * intention_dim, intention_dim, intention_dim], final_activation=True)
        self.project = nn.Linear(hidden_dim + intention_dim, hidden_dim)
        self.norm = nn.LayerNorm(hidden_dim)

    def forward(self, h: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``h`` (B, N, D) -> (h' (B, N, D), lateral logits (B, N, 3), longitudinal logits (B, N, 3))."""
        lat = self.lateral_head(h)
        lon = self.longitudinal_head(h)
        z = self.fuse(torch.cat((torch.softmax(lat, -1) @ self.lateral_embedding,
                                 torch.softmax(lon, -1) @ self.longitudinal_embedding), dim=-1))
        return self.norm(h + self.project(torch.cat((h, z), dim=-1))), lat, lon
