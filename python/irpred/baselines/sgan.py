"""Social GAN (Gupta et al., CVPR 2018), written compactly after the paper: ``sgan`` (the generator
without pooling) and ``sgan-p`` (with its pooling module).

Generator, per agent and in the agent's own frame at its current pose (so the model is frame-invariant):
the history's step displacements (and a valid flag) through Linear -> LSTM encoder; for ``sgan-p``
the pooling module (every other predicted agent of the scene: its position and heading relative to
this agent, embedded, concatenated with its encoder state, through an MLP and max-pooled); a context
MLP to ``h_dec - noise_dim`` values, concatenated with a Gaussian noise vector; an LSTMCell decoder that
is fed its own last displacement and emits the next ones (SGAN's autoregressive relative decoding; one
LSTM step per 0.5 s emits that half second's :data:`DECODER_STRIDE` displacements, see below).

The K modes are K noise samples: **one noise vector per scene and mode** (SGAN's ``noise_mix_type:
global``), shared by the scene's agents, so that mode k is one joint sample of the scene and the
trainer's joint winner-takes-all over the modes (:func:`irpred.training.losses.compute_loss`) is SGAN's
variety loss (best of K per scene). In train mode the noise is random; in eval mode it is a fixed set of
K vectors drawn from a generator seeded with :data:`EVAL_NOISE_SEED` (the same for every scene and
batch), so the same batch always gives the same outputs. A GAN does not rank its samples: the mode
logits are all zero (equal probabilities), so **the top-1 prediction is an arbitrary sample** (mode 0)
and only the best-of-K metrics measure what SGAN was designed for.

Covariances: SGAN has none. Each mode gets a per-step sigma_x, sigma_y, rho from a small linear head on
the decoder's hidden state, trained by the loss's NLL term on the winning sample (the GAN's adversarial
loss never sees it). It is therefore the network's estimate of the spread of the truth around its best
sample, not something the paper's model provides; the calibration metrics report how good it is.

Discriminator (SGAN's "local" one): an LSTM over the agent's whole observed + future trajectory (step
displacements and valid flags, in the agent's frame, at every :data:`DISCRIMINATOR_STRIDE`-th step; the
fake's future steps are masked like the real one's), then an MLP to one logit. It uses LeakyReLU, and
its output is a plain linear logit: SGAN's ReLU after every layer, the last included, is the known
failure where the adversarial losses stick at 1.386 / 0.693 (dead units give zero scores). It lives in
the model so that checkpoints hold it, but :meth:`SocialGAN.forward` never runs it: inference needs only the generator.

:meth:`SocialGAN.auxiliary_loss` returns ``ADVERSARIAL_WEIGHT * (L_D + L_G)`` for the trainer's one Adam
over all parameters: L_D is the discriminator's BCE on real futures (label ~ U(0.7, 1.2), SGAN's
smoothing) vs detached fakes (label 0), so it trains only the discriminator; L_G is the generator's BCE
(label ~ U(0.7, 1.2)) on the same fakes scored by the discriminator with **detached parameters**
(``torch.func.functional_call``), so it trains only the generator, in its own direction.

Differences from the paper, and why: one discriminator step per generator step (SGAN: 2), because the
project has one trainer with one optimiser; the adversarial terms are weighted by
:data:`ADVERSARIAL_WEIGHT` against the trainer's smooth-L1 variety term (SGAN: L2 with weight 1); the
pooling module also sees the other agent's relative heading, because our encoder states are in each
agent's own frame (SGAN's are all in one world frame, so its relative position alone placed them);
a sigma/rho head is added (above); with ``model.velocity_prior`` (true by default, as for IR-Pred) the
decoder's outputs are offsets from the displacement it is fed (the current velocity at the first step),
so that a zero output continues at constant velocity (SGAN decodes plain displacements: ``false``);
the generator reads the history's displacements and the current velocity, no map (SGAN has none);
the decoder and the discriminator step at 2 Hz on our 10 Hz data (sequences of 10 and 14 steps, SGAN's
are 12 and 20 at 2.5 Hz), which keeps a training step about as cheap as IR-Pred's on the 2-core CPU
(50 and 70 steps cost 5x more).
Sizes follow the SGAN author's recommended settings (``scripts/run_traj.sh``) at ``hidden_dim = 64``:
embedding 16, encoder and decoder 32, bottleneck 32, MLP 64, discriminator 64, noise 8.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.func import functional_call

from irpred.baselines.common import BatchInputs, batch_inputs, prediction_from_positions
from irpred.model.config import ModelConfig
from irpred.model.geometry import to_local, wrap_angle
from irpred.model.net import Prediction

__all__ = ["ADVERSARIAL_WEIGHT", "DECODER_STRIDE", "DISCRIMINATOR_STRIDE", "EVAL_NOISE_SEED", "NOISE_DIM",
           "SocialGAN", "SocialGANPooling"]

NOISE_DIM = 8  # SGAN's recommended noise_dim
EVAL_NOISE_SEED = 20180618  # fixed eval-mode noise (any constant; the date of the SGAN paper at CVPR)
# weight of the adversarial terms against the trainer's objective (reg_weight 0.5 x smooth-L1 in metres):
# small enough that the variety (best-of-K) term leads, as in SGAN where the L2 term dominates early on
ADVERSARIAL_WEIGHT = 0.1
REAL_LABEL_RANGE = (0.7, 1.2)  # SGAN's label smoothing for real samples and for the generator's target
LEAKY_SLOPE = 0.2
# the recurrences run at 2 Hz on our 10 Hz steps, about SGAN's 2.5 Hz (ETH/UCY at 0.4 s): each decoder
# LSTM step emits the next DECODER_STRIDE displacements, and the discriminator reads every
# DISCRIMINATOR_STRIDE-th position (the current one and the last future one always), so their sequences
# are 10 and 14 steps long as in SGAN (8 + 12) rather than 50 and 70, at a fifth of the cost
DECODER_STRIDE = 5
DISCRIMINATOR_STRIDE = 5


def _mlp(sizes: list[int], activation: nn.Module, dropout: float, *, last_activation: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes, sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or last_activation:
            layers.append(activation)
            if dropout > 0:
                layers.append(nn.Dropout(dropout))
    return nn.Sequential(*layers)


def _step_features(xy: Tensor, mask: Tensor, scale: float) -> Tensor:
    """(..., S, 3): per step the displacement from the previous step divided by ``scale`` (zero where
    either step is invalid, and at the first step) and the step's valid flag."""
    prev_xy = torch.cat((xy[..., :1, :], xy[..., :-1, :]), dim=-2)
    prev_mask = torch.cat((torch.zeros_like(mask[..., :1]), mask[..., :-1]), dim=-1)
    both = (mask & prev_mask)[..., None]
    disp = torch.where(both, (xy - prev_xy) / scale, torch.zeros_like(xy))
    return torch.cat((disp, mask[..., None].to(xy.dtype)), dim=-1)


class TrajectoryDiscriminator(nn.Module):
    """SGAN's local discriminator: Linear -> LSTM over the observed + future step features -> MLP -> logit."""

    def __init__(self, embedding_dim: int, hidden_dim: int, mlp_dim: int) -> None:
        super().__init__()
        self.embedding = nn.Linear(3, embedding_dim)
        self.encoder = nn.LSTM(embedding_dim, hidden_dim, batch_first=True)
        self.classifier = _mlp([hidden_dim, mlp_dim, 1], nn.LeakyReLU(LEAKY_SLOPE), 0.0, last_activation=False)

    def forward(self, features: Tensor) -> Tensor:
        """``features`` (M, S, 3) -> logits (M,)."""
        out, _ = self.encoder(F.leaky_relu(self.embedding(features), LEAKY_SLOPE))
        logits: Tensor = self.classifier(out[:, -1]).squeeze(-1)
        return logits


class SocialGAN(nn.Module):
    """Social GAN's generator without pooling (``model.arch: sgan``) and its discriminator; see the
    module docstring. ``forward(batch) -> Prediction`` with K = ``config.num_modes`` noise samples
    (mode logits all zero: top-1 is an arbitrary sample)."""

    pooling = False

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        h = config.hidden_dim
        self.embedding_dim = max(h // 4, 4)
        self.encoder_dim = max(h // 2, 4)
        self.decoder_dim = max(h // 2, NOISE_DIM + 4)
        self.bottleneck_dim = max(h // 2, 4)
        self.mlp_dim = h
        drop = config.dropout
        emb, enc, dec = self.embedding_dim, self.encoder_dim, self.decoder_dim
        # the unit of displacements: one step at velocity_scale (a displacement of 1 = 10 m/s by default)
        self.step_scale = config.velocity_scale * config.dt
        self.input_embedding = nn.Linear(3, emb)
        self.encoder = nn.LSTM(emb, enc, batch_first=True)
        context_in = enc
        if self.pooling:
            self.pool_embedding = nn.Linear(4, emb)  # relative x, y (/ position_scale), cos, sin of heading
            self.pool_mlp = _mlp([emb + enc, self.mlp_dim, self.bottleneck_dim], nn.ReLU(), drop,
                                 last_activation=True)
            context_in += self.bottleneck_dim
        self.context = _mlp([context_in, self.mlp_dim, dec - NOISE_DIM], nn.ReLU(), drop, last_activation=True)
        self.decoder_embedding = nn.Linear(2, emb)
        self.decoder = nn.LSTMCell(emb, dec)
        self.chunk = min(DECODER_STRIDE, config.future_steps)
        self.output = nn.Linear(dec, 2 * self.chunk)
        # per step sigma_x, sigma_y (softplus), rho (tanh); not SGAN's (see the module docstring)
        self.uncertainty = nn.Linear(dec, 3 * self.chunk)
        self.discriminator = TrajectoryDiscriminator(emb, h, self.mlp_dim)
        with torch.no_grad():  # start near the prior (constant velocity, or standing still without it)
            self.output.weight.mul_(0.1)
            self.output.bias.zero_()

    # --- generator -------------------------------------------------------------------------------
    def _noise(self, batch_size: int, like: Tensor) -> Tensor:
        """(B, K, NOISE_DIM): random in train mode, the fixed eval set (same for every scene) otherwise."""
        k = self.config.num_modes
        if self.training:
            return torch.randn(batch_size, k, NOISE_DIM, dtype=like.dtype, device=like.device)
        g = torch.Generator(device="cpu").manual_seed(EVAL_NOISE_SEED)
        z = torch.randn(k, NOISE_DIM, generator=g, dtype=torch.float32)
        return z.to(dtype=like.dtype, device=like.device).expand(batch_size, k, NOISE_DIM)

    def _pool(self, inputs: BatchInputs, states: Tensor) -> Tensor:
        """SGAN's pooling module: (B, N, bottleneck) max over the scene's predicted agents j (itself
        included, as in SGAN) of MLP([embed(pose of j in i's frame), h_j])."""
        anchor = inputs.anchor
        rel = to_local(anchor[:, None, :, :2], anchor[:, :, None, :])  # (B, i, j, 2)
        dyaw = wrap_angle(anchor[:, None, :, 2] - anchor[:, :, None, 2])
        geo = torch.cat((rel / self.config.position_scale, torch.cos(dyaw)[..., None],
                         torch.sin(dyaw)[..., None]), dim=-1)
        n = states.shape[1]
        feat = torch.cat((self.pool_embedding(geo), states[:, None].expand(-1, n, -1, -1)), dim=-1)
        pooled = self.pool_mlp(feat)  # (B, i, j, bottleneck)
        others = inputs.valid[:, None, :, None]
        pooled = torch.where(others, pooled, torch.full_like(pooled, float("-inf"))).amax(dim=2)
        return torch.where(inputs.valid[..., None], pooled, torch.zeros_like(pooled))

    def forward(self, batch: dict[str, Tensor]) -> Prediction:
        cfg = self.config
        inputs = batch_inputs(batch, cfg.num_map_types)
        b, n, _ = inputs.local_xy.shape[:3]
        k, t_out = cfg.num_modes, cfg.future_steps
        like = inputs.local_xy
        rows = inputs.valid.reshape(-1).nonzero().squeeze(-1)  # predicted agents only (padding never runs)
        m = int(rows.numel())
        loc = like.new_zeros(b * n, k, t_out, 2)
        scale = like.new_ones(b * n, k, t_out, 2)
        rho = like.new_zeros(b * n, k, t_out)
        if m > 0:
            feats = _step_features(inputs.local_xy, inputs.history_mask, self.step_scale)
            feats = feats.reshape(b * n, *feats.shape[2:])[rows]  # (M, H, 3)
            _, (h_n, _) = self.encoder(self.input_embedding(feats))
            h_enc = h_n[-1]  # (M, enc)
            context = h_enc
            if self.pooling:
                states = like.new_zeros(b * n, self.encoder_dim).index_copy(0, rows, h_enc).view(b, n, -1)
                pooled = self._pool(inputs, states).reshape(b * n, -1)[rows]
                context = torch.cat((h_enc, pooled), dim=-1)
            ctx = self.context(context)  # (M, dec - noise)
            z = self._noise(b, like)[rows // n]  # (M, K, noise): one vector per scene and mode
            hx = torch.cat((ctx[:, None].expand(-1, k, -1), z), dim=-1).reshape(m * k, -1)
            cx = torch.zeros_like(hx)
            # the current velocity as one step's displacement, in step units (the recorded velocity, not
            # a position difference, which is missing where the previous step is)
            velocity = inputs.local_velocity[:, :, -1].reshape(b * n, 2)[rows] / cfg.velocity_scale
            step = velocity[:, None].expand(-1, k, -1).reshape(m * k, 2)
            hidden, chunks = [], []
            for _ in range(-(-t_out // self.chunk)):  # each LSTM step emits the next `chunk` displacements
                hx, cx = self.decoder(self.decoder_embedding(step), (hx, cx))
                chunk = self.output(hx).view(m * k, self.chunk, 2)
                if cfg.velocity_prior:  # offsets from the latest displacement: zero output = constant velocity
                    chunk = chunk + step[:, None]
                step = chunk[:, -1]  # fed back: the latest displacement, as SGAN feeds its last output
                hidden.append(hx)
                chunks.append(chunk)
            disp = torch.cat(chunks, dim=1)[:, :t_out] * self.step_scale  # (M*K, T, 2) metres
            positions = disp.cumsum(dim=1).view(m, k, t_out, 2)
            raw = self.uncertainty(torch.stack(hidden, dim=1)).view(m * k, -1, 3)[:, :t_out].reshape(m, k, t_out, 3)
            sig = F.softplus(raw[..., :2]) + cfg.min_sigma
            r = cfg.max_rho * torch.tanh(raw[..., 2])
            loc = loc.index_copy(0, rows, positions)
            scale = scale.index_copy(0, rows, sig)
            rho = rho.index_copy(0, rows, r)
        mode_logits = like.new_zeros(b, k)  # a GAN does not rank its samples
        return prediction_from_positions(loc.view(b, n, k, t_out, 2), scale.view(b, n, k, t_out, 2),
                                         rho.view(b, n, k, t_out), mode_logits, inputs)

    # --- adversarial terms ------------------------------------------------------------------------
    def adversarial_draws(self, batch_size: int, device: torch.device) -> tuple[Tensor, float, float]:
        """What :meth:`auxiliary_loss` draws from the global RNG, in this order: the mode shown to the
        discriminator per scene (B,), the real label and the generator's target (SGAN's smoothing)."""
        mode = torch.randint(0, self.config.num_modes, (batch_size,), device=device)
        lo, hi = REAL_LABEL_RANGE
        labels = lo + (hi - lo) * torch.rand(2)
        return mode, float(labels[0]), float(labels[1])

    def discriminator_features(self, pred: Prediction, batch: dict[str, Tensor],
                               mode: Tensor) -> tuple[Tensor, Tensor]:
        """Step features (M, H + T, 3) of the real and of the fake trajectories (mode ``mode[b]`` of
        each scene, not detached) for the M predicted agents with a future, in each agent's frame."""
        inputs = batch_inputs(batch, self.config.num_map_types)
        future_mask = batch["future_mask"] & inputs.valid[..., None]
        scored = future_mask.any(-1).reshape(-1).nonzero().squeeze(-1)
        b, n = inputs.valid.shape
        real_future = to_local(batch["future"][..., :2], inputs.anchor[:, :, None, :])
        index = mode.view(b, 1, 1, 1, 1).expand(b, n, 1, *pred.loc.shape[3:])
        fake_future = pred.loc.gather(2, index).squeeze(2)
        fm = future_mask[..., None]
        real_future = torch.where(fm, real_future, torch.zeros_like(real_future))
        fake_future = torch.where(fm, fake_future, torch.zeros_like(fake_future))
        h, t = inputs.history_mask.shape[-1], future_mask.shape[-1]
        hist_idx = torch.arange(h - 1, -1, -DISCRIMINATOR_STRIDE, device=mode.device).flip(0)
        fut_idx = torch.arange(t - 1, -1, -DISCRIMINATOR_STRIDE, device=mode.device).flip(0)
        mask = torch.cat((inputs.history_mask[..., hist_idx], future_mask[..., fut_idx]), dim=-1)
        unit = self.step_scale * DISCRIMINATOR_STRIDE

        def features(future: Tensor) -> Tensor:
            xy = torch.cat((inputs.local_xy[..., hist_idx, :], future[..., fut_idx, :]), dim=-2)
            f = _step_features(xy, mask, unit)
            return f.reshape(b * n, *f.shape[2:])[scored]

        return features(real_future), features(fake_future)

    def adversarial_losses(self, pred: Prediction, batch: dict[str, Tensor], mode: Tensor, real_label: float,
                           gen_label: float) -> tuple[Tensor, Tensor]:
        """(L_D, L_G): the discriminator's loss on real vs detached fakes, and the generator's loss with
        the discriminator's parameters detached."""
        real, fake = self.discriminator_features(pred, batch, mode)
        if real.shape[0] == 0:
            zero = pred.loc.sum() * 0.0
            return zero, zero
        scores = self.discriminator(torch.cat((real, fake.detach()), dim=0))
        s_real, s_fake = scores[: real.shape[0]], scores[real.shape[0]:]
        d_loss = (F.binary_cross_entropy_with_logits(s_real, torch.full_like(s_real, real_label))
                  + F.binary_cross_entropy_with_logits(s_fake, torch.zeros_like(s_fake)))
        frozen = {name: p.detach() for name, p in self.discriminator.named_parameters()}
        s_gen = functional_call(self.discriminator, frozen, (fake,))
        g_loss = F.binary_cross_entropy_with_logits(s_gen, torch.full_like(s_gen, gen_label))
        return d_loss, g_loss

    def auxiliary_loss(self, pred: Prediction, batch: dict[str, Tensor]) -> Tensor:
        """``ADVERSARIAL_WEIGHT * (L_D + L_G)`` (see the module docstring), added by the trainer."""
        mode, real_label, gen_label = self.adversarial_draws(pred.loc.shape[0], pred.loc.device)
        d_loss, g_loss = self.adversarial_losses(pred, batch, mode, real_label, gen_label)
        return ADVERSARIAL_WEIGHT * (d_loss + g_loss)


class SocialGANPooling(SocialGAN):
    """Social GAN with its pooling module between encoder and decoder (``model.arch: sgan-p``)."""

    pooling = True
