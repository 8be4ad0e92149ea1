"""Pishgu (Alinezhad Noghre et al., ICCPS 2023), written compactly after the paper; our own code.

Structure (as the paper; sizes in terms of the observed length T = :data:`OBS_STEPS`):

- history: every :data:`OBS_STRIDE`-th 10 Hz step, the last :data:`OBS_STEPS` of them, ending at the
  current one (5 Hz, 2 s: Pishgu's convolution strides reduce the time axis to one only for T in
  8..15, so the 20-step history is downsampled, as the paper runs NGSIM at 5 Hz); steps before the
  scene's history start, or missing, are zeros;
- node features: the flattened [positions, displacements] history (4T values), Pishgu's [absolute,
  relative] trajectory; Linear(4T -> 8T) + LeakyReLU;
- graph: fully connected over the scene's predicted agents; a modified GIN layer
  out_i = LeakyReLU(MLP_1((1 + eps) x_i) + MLP_2(sum_{j != i} x_j)), trainable eps, each MLP
  8T -> 4T -> 2T with a LeakyReLU after each layer, Xavier-initialised with the leaky-ReLU gain;
- decoder: the agent's displacement history and the GIN output reshaped to (1, T, 2), stacked
  channel-wise -> (2, T, 2), then Conv2d(2 -> c, (2, 2), stride 2) -> CBAM -> Conv2d(c -> 2c, (2, 1), 2)
  -> CBAM -> Conv2d(2c -> 4c, (2, 1), 2) -> CBAM (a LeakyReLU after each convolution) -> 1 x 1
  convolution to the future displacements, summed cumulatively into positions. c = ``hidden_dim``
  (the paper's 64 at hidden_dim 64). CBAM: a channel gate (shared MLP with reduction 16 over average-
  and max-pooling) then a 7 x 7 spatial gate.

Differences from the paper, and why:

- frame: the paper's "absolute" positions are in the scene's frame; here each agent receives its
  neighbours' histories expressed in its own current frame (x_j above is j's history seen from i), so
  that the model is invariant to a rigid motion of the scene and outputs in the agent's frame as every
  model here does. The GIN sum is then over per-receiver features, computed for all pairs at once;
- covariances: Pishgu is deterministic (an L2 loss, no covariance). The risk core and the calibration
  metrics need a Gaussian per step, so the last 1 x 1 convolution also emits sigma_x, sigma_y
  (min_sigma + softplus) and rho (max_rho * tanh) per future step, trained by the shared trainer's NLL
  term; the means are trained by its smooth-L1 (with K = 1 the joint winner is the only mode), not the
  paper's L2;
- no batch normalisation (the paper's CBAM spatial gate has one), so that agents, scenes and padding
  never influence each other through the batch statistics; no LeakyReLU on the last 1 x 1 convolution
  (the paper's code has one on its displacement output; ours also carries the sigma/rho logits);
- single mode (K = 1); the future steps are the model's (``future_steps`` at ``dt``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from irpred.baselines.common import BatchInputs, batch_inputs, prediction_from_positions
from irpred.model.config import ModelConfig
from irpred.model.geometry import to_local
from irpred.model.net import Prediction

__all__ = ["OBS_STEPS", "OBS_STRIDE", "Pishgu"]

OBS_STEPS = 10  # the observed steps the network sees (in Pishgu's working range 8..15)
OBS_STRIDE = 2  # of the 10 Hz history: 5 Hz, 2 s
CBAM_REDUCTION = 16
LEAK = 0.01  # LeakyReLU's default slope, as the paper's code uses


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        lin = nn.Linear(a, b)
        nn.init.xavier_uniform_(lin.weight, gain=nn.init.calculate_gain("leaky_relu", LEAK))
        nn.init.zeros_(lin.bias)
        layers += [lin, nn.LeakyReLU(LEAK)]
    return nn.Sequential(*layers)


class CBAM(nn.Module):
    """Convolutional block attention (Woo et al. 2018): channel gate, then spatial gate."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        # at least 4 hidden units: at small widths (tests) a single ReLU unit can start dead
        mid = max(channels // CBAM_REDUCTION, 4)
        self.channel_mlp = nn.Sequential(nn.Linear(channels, mid), nn.ReLU(), nn.Linear(mid, channels))
        self.spatial = nn.Conv2d(2, 1, kernel_size=7, padding=3)

    def forward(self, x: Tensor) -> Tensor:  # (R, C, H, W)
        gate = self.channel_mlp(x.mean((2, 3))) + self.channel_mlp(x.amax((2, 3)))
        x = x * torch.sigmoid(gate)[:, :, None, None]
        pooled = torch.cat((x.mean(1, keepdim=True), x.amax(1, keepdim=True)), 1)
        return x * torch.sigmoid(self.spatial(pooled))


class Pishgu(nn.Module):
    """Attentive graph network + CNN decoder; ``forward(batch) -> Prediction`` with K = 1."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        t = OBS_STEPS
        c = config.hidden_dim
        self.embed = _mlp([4 * t, 8 * t])
        self.gin_self = _mlp([8 * t, 4 * t, 2 * t])
        self.gin_neigh = _mlp([8 * t, 4 * t, 2 * t])
        self.eps = nn.Parameter(torch.zeros(()))
        self.conv1 = nn.Conv2d(2, c, kernel_size=(2, 2), stride=2)
        self.cbam1 = CBAM(c)
        self.conv2 = nn.Conv2d(c, 2 * c, kernel_size=(2, 1), stride=2)
        self.cbam2 = CBAM(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, kernel_size=(2, 1), stride=2)
        self.cbam3 = CBAM(4 * c)
        # per future step: displacement (2), sigma (2), rho (1)
        self.out = nn.Conv2d(4 * c, 5 * config.future_steps, kernel_size=1)

    def _observed(self, inputs: BatchInputs, agent: Tensor) -> tuple[Tensor, Tensor]:
        """Positions (B, N, T + 1, 2) in the batch frame at the observed steps, the earliest one an extra
        step for the first displacement, and their mask (B, N, T + 1); steps before the history: off."""
        h = inputs.history_mask.shape[-1]
        idx = torch.arange(h - 1 - OBS_STRIDE * OBS_STEPS, h, OBS_STRIDE, device=agent.device)
        inside = idx >= 0
        safe = idx.clamp_min(0)
        mask = (inputs.history_mask & agent[..., None])[:, :, safe] & inside
        xy = torch.where(mask[..., None], inputs.history[:, :, safe, :2], inputs.history.new_zeros(()))
        return xy, mask

    def forward(self, batch: dict[str, Tensor]) -> Prediction:
        cfg = self.config
        inputs = batch_inputs(batch, cfg.num_map_types)
        agent = batch["agent_mask"]
        xy, mask = self._observed(inputs, agent)
        b, n = agent.shape
        t = OBS_STEPS
        zero = xy.new_zeros(())
        # every agent j's observed history in every agent i's current frame: (B, N_i, N_j, T + 1, 2)
        seen = to_local(xy[:, None], inputs.anchor[:, :, None, None, :])
        m = mask[:, None, :, :, None]
        seen = torch.where(m, seen, zero)
        disp = torch.where(m[..., 1:, :] & m[..., :-1, :], seen[..., 1:, :] - seen[..., :-1, :], zero)
        pos = seen[..., 1:, :]
        feat = torch.cat((pos.flatten(-2) / cfg.position_scale,
                          disp.flatten(-2) / (cfg.velocity_scale * cfg.dt * OBS_STRIDE)), -1)  # (B, N, N, 4T)
        emb = self.embed(feat)
        eye = torch.eye(n, dtype=torch.bool, device=agent.device)
        own = emb[:, eye].view(b, n, -1)  # x_i: i's own history in its frame
        valid = inputs.valid
        neigh = (valid[:, None, :] & ~eye[None]).to(emb.dtype)[..., None]  # (B, N_i, N_j, 1)
        gin = self.gin_self((1 + self.eps) * own) + self.gin_neigh((emb * neigh).sum(2))
        gin = F.leaky_relu(gin, LEAK)  # (B, N, 2T)

        own_disp = disp[:, eye].view(b, n, t, 2) / (cfg.velocity_scale * cfg.dt * OBS_STRIDE)
        image = torch.stack((own_disp, gin.view(b, n, t, 2)), 2).view(b * n, 2, t, 2)
        x = self.cbam1(F.leaky_relu(self.conv1(image), LEAK))
        x = self.cbam2(F.leaky_relu(self.conv2(x), LEAK))
        x = self.cbam3(F.leaky_relu(self.conv3(x), LEAK))
        x = self.out(x).mean((2, 3))  # the time axis is 1 here for T = 10; the mean only drops the axes
        tf = cfg.future_steps
        out = x.view(b, n, tf, 5)
        loc = torch.cumsum(out[..., :2] * (cfg.velocity_scale * cfg.dt), 2)[:, :, None]
        scale = (F.softplus(out[..., 2:4]) + cfg.min_sigma)[:, :, None]
        rho = (cfg.max_rho * torch.tanh(out[..., 4]))[:, :, None]
        return prediction_from_positions(loc, scale, rho, loc.new_zeros(b, 1), inputs)
