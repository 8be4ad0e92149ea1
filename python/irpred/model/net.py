"""IR-Pred: the intention-based, risk-aware joint predictor (spec section 3).

Pipeline for a collated batch (``irpred.scene.collate_scenes``):

1. per-type LSTM over each agent's history in its own current frame; polyline MLP over each map
   polyline in its anchor frame;
2. agent-map cross-attention and 2 agent-agent self-attention layers, with the relative descriptor
   r_ij and the key's category (agent type / map type) injected into keys and values;
3. intention heads and the fused intention feature Z;
4. K joint modes, each a per-step bivariate Gaussian plus yaw in each agent's frame, and the joint-mode
   scores (max-pool over agents + MLP).

An agent is *predicted* when ``agent_mask`` is set and its history is valid at the current (last)
step; the others are masked out of every attention and loss and their outputs are zero.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from irpred.model.attention import RelativeAttentionLayer
from irpred.model.config import AGENT_TYPES, ModelConfig
from irpred.model.decoder import JointDecoder, ModeScorer
from irpred.model.encoders import (
    AbsolutePoseEncoder,
    HistoryEncoder,
    PolylineEncoder,
    RelativeEncoder,
    history_features,
)
from irpred.model.geometry import local_to_frame, nearest_polylines, polyline_anchors, rotate, wrap_angle
from irpred.model.intention import IntentionModule

__all__ = ["BatchError", "IRPred", "Prediction", "validate_batch"]

_INPUT_KEYS = ("history", "history_mask", "agent_type", "agent_mask", "map_polylines", "map_type",
               "map_mask")


class BatchError(ValueError):
    """A batch does not follow the collate contract; the message names the key and the rule."""


class Prediction(NamedTuple):
    """Raw network outputs. Per-agent quantities are in each agent's frame at the current step
    (``anchor``); :meth:`means`, :meth:`covariances` and :meth:`yaws` give them in the batch (AV) frame."""

    loc: Tensor  # (B, N, K, T, 2) agent frame
    scale: Tensor  # (B, N, K, T, 2) sigma_x, sigma_y in the agent frame
    rho: Tensor  # (B, N, K, T)
    yaw: Tensor  # (B, N, K, T) relative to the anchor yaw
    mode_logits: Tensor  # (B, K)
    lateral_logits: Tensor | None  # (B, N, 3) or None without the intention module
    longitudinal_logits: Tensor | None  # (B, N, 3)
    anchor: Tensor  # (B, N, 3) current pose of each agent in the batch frame
    valid: Tensor  # (B, N) bool: predicted agents
    controls: Tensor | None = None  # (B, N, K, T, 2) acceleration, turn rate of the kinematic decoder

    def means(self) -> Tensor:
        """(B, N, K, T, 2) mean positions in the batch frame."""
        return local_to_frame(self.loc, self.anchor[:, :, None, None, :])

    def covariances(self) -> Tensor:
        """(B, N, K, T, 2, 2) position covariances in the batch frame (R Sigma R^T)."""
        sx, sy = self.scale[..., 0], self.scale[..., 1]
        cxy = self.rho * sx * sy
        local = torch.stack((torch.stack((sx * sx, cxy), -1), torch.stack((cxy, sy * sy), -1)), -2)
        yaw = self.anchor[..., 2][:, :, None, None]
        c, s = torch.cos(yaw), torch.sin(yaw)
        rot = torch.stack((torch.stack((c, -s), -1), torch.stack((s, c), -1)), -2)
        return rot @ local @ rot.transpose(-1, -2)

    def yaws(self) -> Tensor:
        """(B, N, K, T) yaw in the batch frame, wrapped to [-pi, pi)."""
        return wrap_angle(self.yaw + self.anchor[..., 2][:, :, None, None])

    def mode_probs(self) -> Tensor:
        return torch.softmax(self.mode_logits, dim=-1)


@torch.compiler.disable  # data-dependent checks: compiled, they split the graph and recompile per size
def validate_batch(batch: dict[str, Tensor], num_map_types: int) -> None:
    """Check the keys, shapes, dtypes and codes the model reads; raise :class:`BatchError`."""
    for key in _INPUT_KEYS:
        if key not in batch:
            raise BatchError(f"batch is missing {key!r} (needs {', '.join(_INPUT_KEYS)})")
        if not isinstance(batch[key], Tensor):
            raise BatchError(f"batch[{key!r}] must be a torch.Tensor, got {type(batch[key]).__name__}")
    hist = batch["history"]
    if hist.dim() != 4 or hist.shape[-1] != 7 or not hist.is_floating_point():
        raise BatchError(f"batch['history'] must be a float tensor (B, N, H, 7), got {tuple(hist.shape)} "
                         f"{hist.dtype}")
    b, n, h, _ = hist.shape
    if n < 1 or h < 1:
        raise BatchError(f"batch['history'] needs N >= 1 agents and H >= 1 steps, got {tuple(hist.shape)}")
    pts = batch["map_polylines"]
    if pts.dim() != 4 or pts.shape[0] != b or pts.shape[-1] != 3 or not pts.is_floating_point():
        raise BatchError(f"batch['map_polylines'] must be a float tensor (B, P, S, 3) with B={b}, "
                         f"got {tuple(pts.shape)} {pts.dtype}")
    p, s = pts.shape[1], pts.shape[2]
    expected = {"history_mask": ((b, n, h), torch.bool), "agent_type": ((b, n), torch.int64),
                "agent_mask": ((b, n), torch.bool), "map_type": ((b, p), torch.int64),
                "map_mask": ((b, p, s), torch.bool)}
    for key, (shape, dtype) in expected.items():
        t = batch[key]
        if tuple(t.shape) != shape or t.dtype != dtype:
            raise BatchError(f"batch[{key!r}] must be {dtype} of shape {shape}, got {t.dtype} "
                             f"{tuple(t.shape)}")
    types = batch["agent_type"][batch["agent_mask"]]
    if types.numel() and (types.min() < 0 or types.max() >= len(AGENT_TYPES)):
        raise BatchError(f"batch['agent_type'] codes must lie in [0, {len(AGENT_TYPES)}) on real agents")
    mtypes = batch["map_type"][batch["map_mask"].any(-1)]
    if mtypes.numel() and (mtypes.min() < 0 or mtypes.max() >= num_map_types):
        raise BatchError(f"batch['map_type'] codes must lie in [0, {num_map_types}) (model.num_map_types) "
                         f"on used polylines, got {int(mtypes.min())}..{int(mtypes.max())}")


class IRPred(nn.Module):
    """The joint predictor; ``forward(batch) -> Prediction``. Sizes and switches: :class:`ModelConfig`."""

    # buffers of the sigma calibration (registered when config.sigma_calibration is on)
    sigma_calibration: Tensor
    type_group: Tensor
    speed_edges: Tensor

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        d = config.hidden_dim
        self.history_encoder = HistoryEncoder(d, config.lstm_layers, config.type_to_group)
        self.polyline_encoder = PolylineEncoder(config.map_point_dims, d, config.num_map_types,
                                                config.position_scale)
        rel = config.use_relative_encoding
        if rel:
            self.agent_edges = RelativeEncoder(len(AGENT_TYPES), config.category_dim, d,
                                               config.relative_distance_scale)
            self.map_edges = RelativeEncoder(config.num_map_types, config.category_dim, d,
                                             config.relative_distance_scale)
        else:
            self.agent_pose = AbsolutePoseEncoder(d, config.relative_distance_scale)
            self.map_pose = AbsolutePoseEncoder(d, config.relative_distance_scale)
        self.map_layers = nn.ModuleList(
            RelativeAttentionLayer(d, config.num_heads, config.ff_dim, config.dropout, use_edges=rel)
            for _ in range(config.num_map_layers))
        self.agent_layers = nn.ModuleList(
            RelativeAttentionLayer(d, config.num_heads, config.ff_dim, config.dropout, use_edges=rel)
            for _ in range(config.num_agent_layers if config.use_interaction else 0))
        self.intention = IntentionModule(d, config.intention_dim) if config.use_intention else None
        self.decoder = JointDecoder(d, config.decoder_dim, config.num_modes, config.future_steps,
                                    config.min_sigma, config.max_rho, config.dt, config.velocity_prior,
                                    config.position_scale, kinematic=config.kinematic,
                                    control_knots=config.control_knots, max_accel=config.max_accel,
                                    max_turn_rate=config.max_turn_rate, control_gain=config.control_gain)
        self.scorer = ModeScorer(config.decoder_dim)
        if config.av_embedding:
            self.av_embedding = nn.Parameter(torch.zeros(d))
        if config.sigma_calibration:
            groups = len(config.history_encoder_groups)
            bands = len(config.calibration_speed_edges) + 1
            self.register_buffer("sigma_calibration", torch.ones(groups, bands, config.future_steps))
            self.register_buffer("type_group", torch.tensor(config.type_to_group, dtype=torch.long),
                                 persistent=False)
            self.register_buffer("speed_edges", torch.tensor(config.calibration_speed_edges), persistent=False)

    def calibration_cells(self, agent_type: Tensor, velocity: Tensor) -> tuple[Tensor, Tensor]:
        """(group, speed band) indices (B, N) of each agent for the sigma calibration table."""
        speed = torch.linalg.vector_norm(velocity, dim=-1)
        return self.type_group[agent_type], torch.bucketize(speed, self.speed_edges.to(speed.dtype))

    def forward(self, batch: dict[str, Tensor]) -> Prediction:
        validate_batch(batch, self.config.num_map_types)
        hist_mask = batch["history_mask"]
        valid = batch["agent_mask"] & hist_mask[..., -1]
        hist = torch.where(hist_mask[..., None], batch["history"], torch.zeros_like(batch["history"]))
        map_mask = batch["map_mask"]
        points = torch.where(map_mask[..., None], batch["map_polylines"],
                             torch.zeros_like(batch["map_polylines"]))
        map_valid = map_mask.any(-1)
        agent_type = torch.where(batch["agent_mask"], batch["agent_type"],
                                 torch.full_like(batch["agent_type"], AGENT_TYPES.index("unknown")))
        map_type = torch.where(map_valid, batch["map_type"], torch.zeros_like(batch["map_type"]))

        anchor = hist[:, :, -1, :3]  # current pose of every agent (zeros for the unpredicted)
        map_anchor = polyline_anchors(points, map_mask)

        feats = history_features(hist, hist_mask, anchor, self.config.position_scale, self.config.velocity_scale)
        x = self.history_encoder(feats, agent_type, valid)
        if self.config.av_embedding:  # agent 0 is the AV (scene format)
            is_av = torch.zeros_like(valid)
            is_av[:, 0] = valid[:, 0]
            x = x + is_av[..., None].to(x.dtype) * self.av_embedding
        m = self.polyline_encoder(points, map_mask, map_anchor, map_type)
        if not self.config.use_relative_encoding:
            x = torch.where(valid[..., None], x + self.agent_pose(anchor), torch.zeros_like(x))
            m = torch.where(map_valid[..., None], m + self.map_pose(map_anchor), torch.zeros_like(m))
        # each agent attends to its map_neighbors nearest polylines (all when 0)
        if self.config.map_neighbors and len(self.map_layers):
            idx, near = nearest_polylines(anchor[..., :2], points, map_mask, self.config.map_neighbors)
            b_idx = torch.arange(idx.shape[0], device=idx.device)[:, None, None]
            m_ctx, m_anchor, m_type = m[b_idx, idx], map_anchor[b_idx, idx], map_type[b_idx, idx]
            map_pairs = valid[..., None] & near & map_valid[b_idx, idx]
        else:
            m_ctx, m_anchor, m_type = m, map_anchor, map_type
            map_pairs = valid[:, :, None] & map_valid[:, None, :]
        a2m = a2a = None
        if self.config.use_relative_encoding:
            if len(self.map_layers):
                a2m = self.map_edges(anchor, m_anchor, m_type)
            if len(self.agent_layers):
                a2a = self.agent_edges(anchor, anchor, agent_type)

        for layer in self.map_layers:
            x = layer(x, m_ctx, a2m, map_pairs, valid)
        agent_pairs = valid[:, :, None] & valid[:, None, :]
        for layer in self.agent_layers:
            x = layer(x, x, a2a, agent_pairs, valid)

        lat = lon = None
        if self.intention is not None:
            x, lat, lon = self.intention(x)
            x = torch.where(valid[..., None], x, torch.zeros_like(x))

        c, s = torch.cos(anchor[..., 2]), torch.sin(anchor[..., 2])
        velocity = rotate(hist[:, :, -1, 3:5], c, -s)
        feat, loc, scale, rho, yaw, controls = self.decoder(x, velocity)
        v5 = valid[:, :, None, None, None]
        loc = torch.where(v5, loc, torch.zeros_like(loc))
        if self.config.sigma_calibration:
            group, band = self.calibration_cells(agent_type, velocity)
            scale = scale * self.sigma_calibration[group, band][..., None, :, None]
        scale = torch.where(v5, scale, torch.ones_like(scale))
        rho = torch.where(v5[..., 0], rho, torch.zeros_like(rho))
        yaw = torch.where(v5[..., 0], yaw, torch.zeros_like(yaw))
        if controls is not None:
            controls = torch.where(v5, controls, torch.zeros_like(controls))
        logits = self.scorer(feat, valid)
        return Prediction(loc, scale, rho, yaw, logits, lat, lon, anchor, valid, controls)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
