"""Trajectory metrics as torchmetrics-style accumulators (``update`` / ``compute`` / ``reset``).

Conventions (spec section 4), stated once:

- Agents scored: every predicted agent (``agent_mask`` and valid at the current step), the AV
  included, at its valid future steps.
- ``ade_{h}s``: top-1 *joint* mode (the scene's most probable mode), mean displacement over the valid
  steps up to h seconds; agents with at least one valid step up to h.
- ``min_ade_{h}s``: min over the K modes per agent, each horizon independently (the WOMD / nuScenes
  convention, a marginal minimum); ``fde_5s`` / ``min_fde_5s`` at the last horizon step, agents valid there.
- ``mr_2m`` / ``min_mr_2m``: share of agents whose (min-over-K) FDE exceeds 2 m.
- ``brier_min_fde_5s``: min FDE + (1 - p)^2, p the scene probability of that agent's min-FDE mode.
- ``cal_1sigma`` / ``cal_2sigma``: share of top-1 ground-truth points inside the 1 / 2 sigma ellipse
  (ideal 0.393 / 0.865).
- ``lat_acc`` / ``lon_acc``: intention accuracy over labelled predicted agents.

Sums are kept in float64 and all-reduced across processes in :meth:`compute` when
``torch.distributed`` is initialised, so every rank returns the same figures.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import Tensor

__all__ = ["TrajectoryMetrics", "constant_velocity"]


def constant_velocity(history: Tensor, history_mask: Tensor, future_steps: int, dt: float) -> Tensor:
    """Constant-velocity baseline: x(t) = x0 + v0 t from the current step's position and velocity.

    ``history`` (B, N, H, 7) -> (B, N, 1, T, 2) in the batch frame (one mode). Agents invalid at the
    current step get zeros (they are not scored)."""
    cur = history[:, :, -1]
    ok = history_mask[:, :, -1, None]
    pos = torch.where(ok, cur[..., :2], torch.zeros_like(cur[..., :2]))
    vel = torch.where(ok, cur[..., 3:5], torch.zeros_like(cur[..., 3:5]))
    t = torch.arange(1, future_steps + 1, dtype=history.dtype, device=history.device) * dt
    return (pos[:, :, None, :] + vel[:, :, None, :] * t[:, None])[:, :, None]


class TrajectoryMetrics:
    """Accumulates the metrics above over batches; ``compute()`` returns a dict of floats."""

    def __init__(self, *, dt: float = 0.1, horizons_s: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0),
                 miss_threshold: float = 2.0) -> None:
        if dt <= 0 or not horizons_s or any(h <= 0 for h in horizons_s):
            raise ValueError("TrajectoryMetrics: dt and every horizon must be positive")
        self.dt = dt
        self.horizons_s = tuple(horizons_s)
        self.miss_threshold = miss_threshold
        self.reset()

    def _keys(self) -> list[str]:
        keys = []
        for h in self.horizons_s:
            keys += [f"ade_{h:g}s", f"min_ade_{h:g}s", f"n_ade_{h:g}s"]
        keys += ["fde", "min_fde", "miss", "min_miss", "brier", "n_fde", "cal1", "cal2", "n_cal",
                 "lat_ok", "lat_n", "lon_ok", "lon_n"]
        return keys

    def reset(self) -> None:
        self._sums = torch.zeros(len(self._keys()), dtype=torch.float64)

    def _add(self, key: str, value: Tensor | float) -> None:
        self._sums[self._keys().index(key)] += float(value)

    @torch.no_grad()
    def update(self, means: Tensor, mode_probs: Tensor, future: Tensor, future_mask: Tensor,
               valid: Tensor, *, covariances: Tensor | None = None, lateral_logits: Tensor | None = None,
               longitudinal_logits: Tensor | None = None, intention: Tensor | None = None) -> None:
        """``means`` (B, N, K, T, 2) batch frame, ``mode_probs`` (B, K), ``future`` (B, N, T, >=2),
        ``future_mask`` (B, N, T), ``valid`` (B, N) predicted agents; optional ``covariances``
        (B, N, K, T, 2, 2), intention logits (B, N, 3) and labels (B, N, 2)."""
        b, n, k, t, _ = means.shape
        if mode_probs.shape != (b, k) or future_mask.shape != (b, n, t) or valid.shape != (b, n):
            raise ValueError(f"TrajectoryMetrics.update: shapes disagree: means {tuple(means.shape)}, "
                             f"mode_probs {tuple(mode_probs.shape)}, future_mask {tuple(future_mask.shape)}, "
                             f"valid {tuple(valid.shape)}")
        means = means.double().cpu()
        gt = future[..., :2].double().cpu()
        mask = (future_mask & valid[..., None]).cpu()
        probs = mode_probs.double().cpu()
        dist_all = torch.linalg.vector_norm(means - gt[:, :, None], dim=-1)  # (B, N, K, T)
        top = probs.argmax(-1)  # (B,)
        dist_top = dist_all.gather(2, top.view(b, 1, 1, 1).expand(b, n, 1, t)).squeeze(2)  # (B, N, T)
        m = mask.double()
        for h in self.horizons_s:
            steps = min(t, int(round(h / self.dt)))
            mh = m[..., :steps]
            cnt = mh.sum(-1)  # (B, N)
            has = cnt > 0
            ade_top = (dist_top[..., :steps] * mh).sum(-1) / cnt.clamp_min(1)
            ade_k = (dist_all[..., :steps] * mh[:, :, None]).sum(-1) / cnt.clamp_min(1)[..., None]
            self._add(f"ade_{h:g}s", ade_top[has].sum())
            self._add(f"min_ade_{h:g}s", ade_k.min(-1).values[has].sum())
            self._add(f"n_ade_{h:g}s", has.sum())
        last = min(t, int(round(self.horizons_s[-1] / self.dt))) - 1
        at_end = mask[..., last]
        fde_top = dist_top[..., last]
        fde_k = dist_all[..., last]  # (B, N, K)
        min_fde, arg = fde_k.min(-1)
        p_arg = probs[:, None, :].expand(b, n, k).gather(2, arg[..., None]).squeeze(-1)
        self._add("fde", fde_top[at_end].sum())
        self._add("min_fde", min_fde[at_end].sum())
        self._add("miss", (fde_top[at_end] > self.miss_threshold).sum())
        self._add("min_miss", (min_fde[at_end] > self.miss_threshold).sum())
        self._add("brier", (min_fde + (1.0 - p_arg) ** 2)[at_end].sum())
        self._add("n_fde", at_end.sum())
        if covariances is not None:
            cov = covariances.double().cpu()
            cov_top = cov.gather(2, top.view(b, 1, 1, 1, 1, 1).expand(b, n, 1, t, 2, 2)).squeeze(2)
            mean_top = means.gather(2, top.view(b, 1, 1, 1, 1).expand(b, n, 1, t, 2)).squeeze(2)
            diff = (gt - mean_top)[..., None]
            maha = (diff.transpose(-1, -2) @ torch.linalg.solve(cov_top, diff)).squeeze(-1).squeeze(-1)
            self._add("cal1", (maha[mask] <= 1.0).sum())
            self._add("cal2", (maha[mask] <= 4.0).sum())
            self._add("n_cal", mask.sum())
        if intention is not None:
            labels = intention.cpu()
            for logits, col, name in ((lateral_logits, 0, "lat"), (longitudinal_logits, 1, "lon")):
                if logits is None:
                    continue
                lab = labels[..., col]
                ok = valid.cpu() & (lab >= 0)
                self._add(f"{name}_ok", (logits.cpu().argmax(-1) == lab)[ok].sum())
                self._add(f"{name}_n", ok.sum())

    def compute(self) -> dict[str, float]:
        sums = self._sums.clone()
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(sums)
        s = dict(zip(self._keys(), sums.tolist(), strict=True))

        def ratio(a: str, b: str) -> float:
            return s[a] / s[b] if s[b] > 0 else float("nan")

        out: dict[str, float] = {}
        for h in self.horizons_s:
            out[f"ade_{h:g}s"] = ratio(f"ade_{h:g}s", f"n_ade_{h:g}s")
            out[f"min_ade_{h:g}s"] = ratio(f"min_ade_{h:g}s", f"n_ade_{h:g}s")
        hl = f"{self.horizons_s[-1]:g}s"
        out[f"fde_{hl}"] = ratio("fde", "n_fde")
        out[f"min_fde_{hl}"] = ratio("min_fde", "n_fde")
        out[f"mr_{self.miss_threshold:g}m"] = ratio("miss", "n_fde")
        out[f"min_mr_{self.miss_threshold:g}m"] = ratio("min_miss", "n_fde")
        out[f"brier_min_fde_{hl}"] = ratio("brier", "n_fde")
        if s["n_cal"] > 0:
            out["cal_1sigma"] = ratio("cal1", "n_cal")
            out["cal_2sigma"] = ratio("cal2", "n_cal")
        if s["lat_n"] > 0:
            out["lat_acc"] = ratio("lat_ok", "lat_n")
        if s["lon_n"] > 0:
            out["lon_acc"] = ratio("lon_ok", "lon_n")
        out["num_agents"] = s["n_ade_" + f"{self.horizons_s[0]:g}s"]
        return out
