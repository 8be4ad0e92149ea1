"""Social LSTM (Alahi et al., CVPR 2016), written compactly after the paper and adapted to vehicles.

Structure (our own implementation; the paper has no official code):

- one LSTM per agent (weights shared by all agents) over the history, stepping at 5 Hz (every
  :data:`STEP_STRIDE`-th 10 Hz step, ending at the current one; the paper's pedestrians: 2.5 Hz); its
  input at step t is the embedding (ReLU) of the agent's position and velocity in its own current frame, concatenated
  with the embedding (ReLU) of its **social tensor**;
- social pooling: the neighbours' hidden states h_j(t-1) are summed into the cells of a grid centred
  on the agent's position at step t. The paper's grid is 8 x 8 cells over 32 pixels around a
  pedestrian; for vehicles we use a CS-LSTM-like grid of :data:`GRID_ALONG` x :data:`GRID_ACROSS`
  cells of :data:`CELL_ALONG` x :data:`CELL_ACROSS` metres (+-32.5 m along, +-10 m across), aligned
  with the agent's heading at the current step (its frame), so that the model is invariant to a
  rigid motion of the scene;
- prediction: the same LSTM rolls out the future steps, fed its own predicted position and velocity,
  re-pooling the neighbours' hidden states at their predicted means at every LSTM step (as the paper
  does at test time; no simplification). Each LSTM step emits a bivariate Gaussian (mu_x, mu_y,
  sigma_x, sigma_y, rho) for each of the STEP_STRIDE 10 Hz future steps it spans; mu is the previous
  mean plus a decoded displacement.

Differences from the paper, and why:

- 5 Hz LSTM steps, two output steps per decoder step: at 10 Hz the 20 + 50 sequential LSTM steps cost
  about twice IR-Pred's training step on a CPU; at 5 Hz (10 + 25 steps) the cost matches it;
- the hidden states are projected to :data:`POOL_DIM` channels before the sum-pooling (the paper embeds
  the full N_o x N_o x D tensor): a low-rank factorisation of the same linear map, which keeps the
  embedding layer at cells x 8 inputs instead of cells x D (8x fewer multiply-adds at D = 64);
- the Gaussian head also sees the step fraction (t+1)/T, so the sigmas can grow with the horizon
  without the LSTM counting steps;
- sigma = min_sigma + softplus(.) and rho = max_rho * tanh(.) (the paper: exp and tanh), the bounds
  the risk core needs;
- agents missing at some history steps keep their state through those steps (no update) and are left
  out of the other agents' pooling there; single mode (K = 1), trained by the shared trainer's loss
  (winner smooth-L1 + NLL; with K = 1 the winner is the only mode).

Sizes: hidden = ``hidden_dim`` (paper 128), input and social embeddings ``hidden_dim // 2`` each (paper
64 for the input embedding).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from irpred.baselines.common import BatchInputs, batch_inputs, prediction_from_positions
from irpred.model.config import ModelConfig
from irpred.model.geometry import local_to_frame, to_local
from irpred.model.net import Prediction

__all__ = ["SocialLSTM", "CELL_ALONG", "CELL_ACROSS", "GRID_ALONG", "GRID_ACROSS", "POOL_DIM", "STEP_STRIDE"]

# the vehicle-scale pooling grid (CS-LSTM: 13 x 3 cells of 15 ft x one lane; we keep 13 cells of 5 m
# along the heading and widen it to 5 cells of 4 m across, since intersections and roundabouts have
# neighbours beside and crossing, not only in adjacent lanes)
GRID_ALONG = 13
GRID_ACROSS = 5
CELL_ALONG = 5.0  # [m]
CELL_ACROSS = 4.0  # [m]
# the LSTM steps every STEP_STRIDE-th 10 Hz step (5 Hz; the paper's pedestrians: 2.5 Hz), and each
# decoder step emits the Gaussians of the STEP_STRIDE future steps it spans: 10 + 25 LSTM steps instead
# of 20 + 50 halve the training cost (the sequential steps dominate it on a CPU)
STEP_STRIDE = 2
POOL_DIM = 8  # channels each hidden state is projected to before the sum-pooling


def grid_cells(rel: Tensor) -> tuple[Tensor, Tensor]:
    """Cell index (..., ) in [0, GRID_ALONG * GRID_ACROSS) of offsets ``rel`` (..., 2) [m] from the
    grid's centre in the grid's (agent's) frame, and whether the offset lies inside the grid."""
    ia = torch.floor(rel[..., 0] / CELL_ALONG + GRID_ALONG / 2)
    ic = torch.floor(rel[..., 1] / CELL_ACROSS + GRID_ACROSS / 2)
    inside = (ia >= 0) & (ia < GRID_ALONG) & (ic >= 0) & (ic < GRID_ACROSS)
    idx = torch.where(inside, ia * GRID_ACROSS + ic, torch.zeros_like(ia)).long()
    return idx, inside


def social_tensor(hidden: Tensor, rel: Tensor, pool_mask: Tensor) -> Tensor:
    """Sum-pool the neighbours' ``hidden`` (B, N, P) into the grid cells around each agent: ``rel``
    (B, N_i, N_j, 2) is j's offset from i in i's frame, ``pool_mask`` (B, N_i, N_j) the pairs that
    pool -> (B, N, C * P). A scatter-add over the pairs (N^2 P work, not the dense one-hot's N^2 C P)."""
    b, n, p = hidden.shape
    cells = GRID_ALONG * GRID_ACROSS
    cell, inside = grid_cells(rel)
    use = inside & pool_mask
    row = (torch.arange(b * n, device=hidden.device).view(b, n, 1) * cells + cell)
    dump = b * n * cells  # pairs that do not pool go to one extra row, dropped below
    row = torch.where(use, row, torch.full_like(row, dump)).reshape(-1)
    src = hidden[:, None].expand(b, n, n, p).reshape(-1, p)
    out = hidden.new_zeros(dump + 1, p).index_add(0, row, src)
    return out[:dump].view(b, n, cells * p)


class SocialLSTM(nn.Module):
    """Social LSTM; ``forward(batch) -> Prediction`` with K = 1 (see the module docstring)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        d = config.hidden_dim
        emb = max(d // 2, 4)
        cells = GRID_ALONG * GRID_ACROSS
        self.input_embed = nn.Linear(4, emb)
        self.pool_proj = nn.Linear(d, POOL_DIM)
        self.social_embed = nn.Linear(cells * POOL_DIM, emb)
        self.cell = nn.LSTMCell(2 * emb, d)
        # displacement (2), sigma (2), rho (1) from the hidden state and the step fraction
        self.head = nn.Linear(d + 1, 5 * STEP_STRIDE)

    def _step(self, pos: Tensor, vel: Tensor, step_mask: Tensor, rel: Tensor, pool_mask: Tensor,
              state: tuple[Tensor, Tensor]) -> tuple[Tensor, Tensor]:
        """One LSTM step of every agent. ``pos``/``vel`` (B, N, 2) own frame; ``rel`` (B, N, N, 2):
        neighbour j's position relative to agent i's at this step (i's frame); ``pool_mask`` (B, N, N):
        pairs that pool; ``step_mask`` (B, N): agents that update."""
        cfg = self.config
        h, c = state
        b, n, d = h.shape
        x = torch.cat((pos / cfg.position_scale, vel / cfg.velocity_scale), -1)
        pooled = social_tensor(self.pool_proj(h), rel, pool_mask)
        inp = torch.cat((F.relu(self.input_embed(x)), F.relu(self.social_embed(pooled))), -1)
        h2, c2 = self.cell(inp.reshape(b * n, -1), (h.reshape(b * n, d), c.reshape(b * n, d)))
        m = step_mask[..., None]
        return torch.where(m, h2.view(b, n, d), h), torch.where(m, c2.view(b, n, d), c)

    def _gaussians(self, h: Tensor, frac: float) -> tuple[Tensor, Tensor, Tensor]:
        """The Gaussians of the STEP_STRIDE future steps one LSTM step spans: displacements (B, N, S, 2)
        from the previous step's mean, sigmas (B, N, S, 2), rho (B, N, S)."""
        cfg = self.config
        b, n, _ = h.shape
        out = self.head(torch.cat((h, torch.full_like(h[..., :1], frac)), -1)).view(b, n, STEP_STRIDE, 5)
        delta = out[..., :2] * (cfg.velocity_scale * cfg.dt)
        scale = F.softplus(out[..., 2:4]) + cfg.min_sigma
        rho = cfg.max_rho * torch.tanh(out[..., 4])
        return delta, scale, rho

    def forward(self, batch: dict[str, Tensor]) -> Prediction:
        cfg = self.config
        inputs: BatchInputs = batch_inputs(batch, cfg.num_map_types)
        agent = batch["agent_mask"]
        hsteps_all = inputs.history_mask.shape[-1]
        # the LSTM's steps: every STEP_STRIDE-th history step, ending at the current one
        steps = torch.arange(hsteps_all - 1, -1, -STEP_STRIDE, device=agent.device).flip(0)
        step_mask = (inputs.history_mask & agent[..., None])[:, :, steps]  # padding never counts
        b, n, hsteps = step_mask.shape
        anchor = inputs.anchor  # (B, N, 3)
        m3 = step_mask[..., None]
        zero = inputs.history.new_zeros(())
        own_xy = torch.where(m3, inputs.local_xy[:, :, steps], zero)
        own_vel = torch.where(m3, inputs.local_velocity[:, :, steps], zero)
        world_xy = torch.where(m3, inputs.history[:, :, steps, :2], zero)  # batch frame
        # every agent j's history positions in every agent i's current frame: (B, N_i, N_j, H, 2)
        in_i = to_local(world_xy[:, None], anchor[:, :, None, None, :])
        not_self = ~torch.eye(n, dtype=torch.bool, device=agent.device)[None]
        d = cfg.hidden_dim
        h = own_xy.new_zeros(b, n, d)
        c = own_xy.new_zeros(b, n, d)
        for t in range(hsteps):
            rel = in_i[:, :, :, t] - own_xy[:, :, None, t]
            pair = step_mask[:, :, None, t] & step_mask[:, None, :, t] & not_self
            h, c = self._step(own_xy[:, :, t], own_vel[:, :, t], step_mask[:, :, t], rel, pair, (h, c))

        valid = inputs.valid
        pair = valid[:, :, None] & valid[:, None, :] & not_self
        pos = own_xy.new_zeros(b, n, 2)  # the current position: the origin of each agent's frame
        vel = own_vel[:, :, -1]
        dec_steps = -(-cfg.future_steps // STEP_STRIDE)
        locs, scales, rhos = [], [], []
        for t in range(dec_steps):
            delta, scale, rho = self._gaussians(h, (t + 1) / dec_steps)
            path = pos[:, :, None] + torch.cumsum(delta, 2)
            vel = (path[:, :, -1] - pos) / (STEP_STRIDE * cfg.dt)
            pos = path[:, :, -1]
            locs.append(path)
            scales.append(scale)
            rhos.append(rho)
            if t + 1 == dec_steps:
                break
            # re-pool at the predicted positions: j's mean in the batch frame, then in i's frame
            world = local_to_frame(pos, anchor)
            rel = to_local(world[:, None], anchor[:, :, None, :]) - pos[:, :, None]
            h, c = self._step(pos, vel, valid, rel, pair, (h, c))
        tf = cfg.future_steps
        loc = torch.cat(locs, 2)[:, :, None, :tf]  # (B, N, 1, T, 2)
        scale_t = torch.cat(scales, 2)[:, :, None, :tf]
        rho_t = torch.cat(rhos, 2)[:, :, None, :tf]
        mode_logits = loc.new_zeros(b, 1)
        return prediction_from_positions(loc, scale_t, rho_t, mode_logits, inputs)
