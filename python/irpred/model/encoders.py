"""Encoders: the per-type LSTM history encoder, the polyline map encoder, the relative position encoder.

All inputs are turned into relative features before anything is learned: an agent's history in its own
frame at the current step, a polyline's points in the polyline's anchor frame, and each interaction pair
by the descriptor r_ij of :func:`irpred.model.geometry.relative_descriptor`.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from irpred.model.geometry import relative_descriptor, rotate, to_local, wrap_angle

__all__ = ["HISTORY_INPUT_DIM", "HistoryEncoder", "PolylineEncoder", "RelativeEncoder", "mlp"]

# per-step input of the history LSTM: local x, y, cos/sin of the local yaw, local vx, vy, length, width,
# and the step's validity flag.
HISTORY_INPUT_DIM = 9


def mlp(dims: list[int], *, final_activation: bool = False, norm: bool = True) -> nn.Sequential:
    """Linear layers of the given widths with LayerNorm + ReLU between them."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2 or final_activation:
            if norm:
                layers.append(nn.LayerNorm(b))
            layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def history_features(history: Tensor, history_mask: Tensor, anchor: Tensor, position_scale: float = 1.0,
                     velocity_scale: float = 1.0) -> Tensor:
    """(B, N, H, 7) [x, y, yaw, vx, vy, length, width] -> (B, N, H, 9) in each agent's current frame,
    positions and sizes divided by ``position_scale``, velocities by ``velocity_scale``.

    Invalid steps are all zeros (validity flag 0), whatever the padding held.
    """
    pose = anchor[:, :, None, :]
    xy = to_local(history[..., :2], pose)
    yaw = wrap_angle(history[..., 2] - pose[..., 2])
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])
    vel = rotate(history[..., 3:5], c, -s)
    feats = torch.cat(
        (xy / position_scale, torch.cos(yaw)[..., None], torch.sin(yaw)[..., None], vel / velocity_scale,
         history[..., 5:7] / position_scale, torch.ones_like(yaw)[..., None]), dim=-1)
    return torch.where(history_mask[..., None], feats, torch.zeros_like(feats))


class HistoryEncoder(nn.Module):
    """One LSTM per group of agent types (DIPP: vehicle / two-wheeler / pedestrian) over the history
    in the agent's own frame; the state at the current step, plus an agent-type embedding."""

    type_to_group: Tensor  # buffer: agent type code -> encoder group

    def __init__(self, hidden_dim: int, num_layers: int, type_to_group: tuple[int, ...]) -> None:
        super().__init__()
        num_groups = max(type_to_group) + 1
        self.lstms = nn.ModuleList(
            nn.LSTM(HISTORY_INPUT_DIM, hidden_dim, num_layers=num_layers, batch_first=True)
            for _ in range(num_groups))
        self.register_buffer("type_to_group", torch.tensor(type_to_group, dtype=torch.long),
                             persistent=False)
        self.type_embedding = nn.Embedding(len(type_to_group), hidden_dim)
        self.norm = nn.LayerNorm(hidden_dim)
        self.hidden_dim = hidden_dim

    def forward(self, feats: Tensor, agent_type: Tensor, valid: Tensor) -> Tensor:
        """``feats`` (B, N, H, 9), ``agent_type`` (B, N), ``valid`` (B, N) -> (B, N, D), zero where invalid."""
        b, n, h, f = feats.shape
        flat = feats.reshape(b * n, h, f)
        group = self.type_to_group[agent_type.reshape(-1)]
        keep = valid.reshape(-1)
        out = feats.new_zeros(b * n, self.hidden_dim)
        for g, lstm in enumerate(self.lstms):
            idx = torch.nonzero(keep & (group == g), as_tuple=False).squeeze(1)
            if idx.numel() == 0:
                continue
            seq, _ = lstm(flat.index_select(0, idx))
            out = out.index_copy(0, idx, seq[:, -1])
        out = out.reshape(b, n, self.hidden_dim) + self.type_embedding(agent_type)
        out = self.norm(out)
        return torch.where(valid[..., None], out, torch.zeros_like(out))


class PolylineEncoder(nn.Module):
    """A point-wise MLP on each polyline's points in its anchor frame, max-pooled over valid points,
    plus a map-type embedding (VectorNet / DIPP lane encoder without the per-agent selection)."""

    def __init__(self, point_dims: tuple[int, ...], hidden_dim: int, num_map_types: int,
                 position_scale: float = 1.0) -> None:
        super().__init__()
        self.position_scale = position_scale
        self.point_mlp = mlp([4, *point_dims], final_activation=True)
        self.out = nn.Linear(point_dims[-1], hidden_dim)
        self.type_embedding = nn.Embedding(num_map_types, hidden_dim)
        self.norm = nn.LayerNorm(hidden_dim)

    def forward(self, points: Tensor, mask: Tensor, anchor: Tensor, map_type: Tensor) -> Tensor:
        """``points`` (B, P, S, 3), ``mask`` (B, P, S), ``anchor`` (B, P, 3), ``map_type`` (B, P)
        -> (B, P, D), zero for polylines without a valid point."""
        pose = anchor[:, :, None, :]
        xy = to_local(points[..., :2], pose)
        yaw = wrap_angle(points[..., 2] - pose[..., 2])
        feats = torch.cat((xy / self.position_scale, torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]), dim=-1)
        feats = torch.where(mask[..., None], feats, torch.zeros_like(feats))
        per_point = self.point_mlp(feats)
        per_point = per_point.masked_fill(~mask[..., None], float("-inf"))
        pooled = per_point.max(dim=2).values
        valid = mask.any(-1)
        pooled = torch.where(valid[..., None], pooled, torch.zeros_like(pooled))
        out = self.norm(self.out(pooled) + self.type_embedding(map_type))
        return torch.where(valid[..., None], out, torch.zeros_like(out))


class RelativeEncoder(nn.Module):
    """MLP over [r_ij, embedding(category of j)] -> (B, Q, K, D): the edge feature that the attention
    layers add to their keys and values."""

    def __init__(self, num_categories: int, category_dim: int, hidden_dim: int,
                 distance_scale: float) -> None:
        super().__init__()
        self.category = nn.Embedding(num_categories, category_dim)
        self.mlp = mlp([5 + category_dim, hidden_dim, hidden_dim], final_activation=False)
        self.norm = nn.LayerNorm(hidden_dim)
        self.distance_scale = distance_scale

    def forward(self, query_pose: Tensor, key_pose: Tensor, key_category: Tensor) -> Tensor:
        """``key_pose`` / ``key_category`` (B, K, ...) shared by all queries or (B, Q, K, ...) per query."""
        r = relative_descriptor(query_pose, key_pose, self.distance_scale)
        cat = self.category(key_category)
        if cat.dim() == 3:
            cat = cat[:, None].expand(-1, r.shape[1], -1, -1)
        return self.norm(self.mlp(torch.cat((r, cat), dim=-1)))


class AbsolutePoseEncoder(nn.Module):
    """For the DIPP-style ablation without relative encoding: an MLP of the absolute AV-frame pose
    [x / s, y / s, cos yaw, sin yaw], added to the node features."""

    def __init__(self, hidden_dim: int, distance_scale: float) -> None:
        super().__init__()
        self.mlp = mlp([4, hidden_dim, hidden_dim])
        self.distance_scale = distance_scale

    def forward(self, pose: Tensor) -> Tensor:
        feats = torch.cat((pose[..., :2] / self.distance_scale, torch.cos(pose[..., 2:3]),
                           torch.sin(pose[..., 2:3])), dim=-1)
        return self.mlp(feats)
