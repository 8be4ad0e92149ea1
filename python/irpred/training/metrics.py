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
  (ideal 0.393 / 0.865), over all valid steps; ``cal_1sigma_{h}s`` / ``cal_2sigma_{h}s`` at the step of
  horizon h only; ``nll``: mean negative log-density [nats] of the top-1 Gaussian at the valid steps.
- ``lat_acc`` / ``lon_acc``: intention accuracy over labelled predicted agents; ``lat_recall_{class}``,
  ``lon_recall_{class}`` and the confusion matrices ``lat_cm_{true}_{pred}`` (counts).
- ``av_ade_5s`` / ``other_ade_5s``: top-1 ADE@5s of the AV (agent 0) and of the other agents.
- ``joint_best_share``: share of scenes whose top-1 joint mode is the scene's best joint mode (smallest
  mean displacement over all valid agents and steps up to the last horizon, as the winner-takes-all
  loss picks it); ``joint_min_ade_5s``: ADE@5s under that best joint mode (the oracle of the scorer).
- ``accel_median_pred`` / ``accel_median_true``: median |acceleration| [m/s^2] implied by the top-1
  mean positions and by the ground truth, second differences over steps whose neighbours are valid
  (the current position counts as step 0; needs ``current``), from a 0.01 m/s^2 histogram.
- ``collision_rate`` / ``collision_rate_true``: share of scenes in which two scored agents' boxes
  (current length and width; headings along the top-1 means, :func:`irpred.evaluation.collisions.path_headings`,
  or the ground truth's yaw) overlap at a step up to the last horizon where both are scored, under the
  top-1 joint mode / in the ground truth, over the scenes with two such agents; pairs whose boxes
  overlap at the current step (a crash already happened) are left out (needs ``boxes`` and ``current``).

Sums are kept in float64 and all-reduced across processes in :meth:`compute` when
``torch.distributed`` is initialised, so every rank returns the same figures.
"""

from __future__ import annotations

import math

import torch
import torch.distributed as dist
from torch import Tensor

from irpred.evaluation.collisions import current_boxes, forecast_collisions
from irpred.evaluation.horizons import (
    DEFAULT_HORIZONS_S,
    check_horizons,
    check_horizons_fit,
    horizon_steps,
    horizons_within,
)
from irpred.evaluation.records import check_scored_finite

__all__ = ["DEFAULT_HORIZONS_S", "TrajectoryMetrics", "constant_velocity", "current_boxes", "horizons_within"]

_ACCEL_BIN = 0.01  # [m/s^2] histogram bin of the implied-acceleration medians
_ACCEL_BINS = 4000  # up to 40 m/s^2; the last bin takes everything above
_CLASSES = {"lat": ("left", "straight", "right"), "lon": ("accelerate", "constant", "decelerate")}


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

    def __init__(self, *, dt: float = 0.1, horizons_s: tuple[float, ...] = DEFAULT_HORIZONS_S,
                 miss_threshold: float = 2.0) -> None:
        check_horizons(tuple(horizons_s), dt, "TrajectoryMetrics")
        self.dt = dt
        self.horizons_s = tuple(horizons_s)
        self.miss_threshold = miss_threshold
        self.reset()

    def _keys(self) -> list[str]:
        keys = []
        for h in self.horizons_s:
            keys += [f"ade_{h:g}s", f"min_ade_{h:g}s", f"n_ade_{h:g}s"]
        keys += ["fde", "min_fde", "miss", "min_miss", "brier", "n_fde", "cal1", "cal2", "n_cal", "nll",
                 "lat_ok", "lat_n", "lon_ok", "lon_n", "av_ade", "n_av", "other_ade", "n_other",
                 "joint_best", "n_scenes", "joint_min_ade", "n_joint", "coll_pred", "coll_true", "n_coll"]
        for h in self.horizons_s:
            keys += [f"cal1_{h:g}s", f"cal2_{h:g}s", f"n_cal_{h:g}s"]
        for head in _CLASSES:
            keys += [f"{head}_cm_{i}_{j}" for i in range(3) for j in range(3)]
        return keys

    def reset(self) -> None:
        self._names = self._keys()
        self._slot = {k: i for i, k in enumerate(self._names)}
        self._sums = torch.zeros(len(self._names), dtype=torch.float64)
        self._accel = torch.zeros(2, _ACCEL_BINS, dtype=torch.float64)  # predicted, true

    def _add(self, key: str, value: Tensor | float) -> None:
        self._sums[self._slot[key]] += float(value)

    def _add_accel(self, row: int, positions: Tensor, mask: Tensor) -> None:
        """Histogram of |second difference| / dt^2 of (B, N, T+1, 2) positions with (B, N, T+1) mask."""
        acc = positions[..., 2:, :] - 2 * positions[..., 1:-1, :] + positions[..., :-2, :]
        ok = mask[..., 2:] & mask[..., 1:-1] & mask[..., :-2]
        mag = torch.linalg.vector_norm(acc, dim=-1)[ok] / self.dt ** 2
        bins = (mag / _ACCEL_BIN).floor().clamp(max=_ACCEL_BINS - 1).long()
        self._accel[row] += torch.bincount(bins, minlength=_ACCEL_BINS).double()

    @torch.no_grad()
    def update(self, means: Tensor, mode_probs: Tensor, future: Tensor, future_mask: Tensor,
               valid: Tensor, *, covariances: Tensor | None = None, lateral_logits: Tensor | None = None,
               longitudinal_logits: Tensor | None = None, intention: Tensor | None = None,
               current: Tensor | None = None, boxes: Tensor | None = None) -> None:
        """``means`` (B, N, K, T, 2) batch frame, ``mode_probs`` (B, K), ``future`` (B, N, T, >=2; a
        third feature is the yaw), ``future_mask`` (B, N, T), ``valid`` (B, N) predicted agents; optional
        ``covariances`` (B, N, K, T, 2, 2), intention logits (B, N, 3) and labels (B, N, 2), the current
        positions ``current`` (B, N, 2) for the implied accelerations, and the current ``boxes`` (B, N, 3)
        as (yaw, length, width) for the collision rates (with ``current``)."""
        if means.ndim != 5 or means.shape[-1] != 2:
            raise ValueError(f"TrajectoryMetrics.update: means must be (B, N, K, T, 2), got {tuple(means.shape)}")
        b, n, k, t, _ = means.shape
        if mode_probs.shape != (b, k) or future_mask.shape != (b, n, t) or valid.shape != (b, n):
            raise ValueError(f"TrajectoryMetrics.update: shapes disagree: means {tuple(means.shape)}, "
                             f"mode_probs {tuple(mode_probs.shape)}, future_mask {tuple(future_mask.shape)}, "
                             f"valid {tuple(valid.shape)}")
        _check_update_inputs(b, n, k, t, future, future_mask, valid, covariances, lateral_logits,
                             longitudinal_logits, intention, current, boxes)
        check_horizons_fit(self.horizons_s, self.dt, t, "TrajectoryMetrics.update")
        means = means.double().cpu()
        gt = future[..., :2].double().cpu()
        mask = (future_mask & valid[..., None]).cpu()
        probs = mode_probs.double().cpu()
        cov = None if covariances is None else covariances.double().cpu()
        check_scored_finite(where="TrajectoryMetrics.update", means=means, mask=mask, probs=probs, covariances=cov)
        # masked steps read 0, not whatever the padding holds: NaN * 0 is NaN, and one NaN at a masked
        # step made ade_5s and the joint figures NaN (session 32)
        dist_all = torch.where(mask[:, :, None], torch.linalg.vector_norm(means - gt[:, :, None], dim=-1),
                               0.0)  # (B, N, K, T)
        top = probs.argmax(-1)  # (B,)
        dist_top = dist_all.gather(2, top.view(b, 1, 1, 1).expand(b, n, 1, t)).squeeze(2)  # (B, N, T)
        m = mask.double()
        for h in self.horizons_s:
            steps = horizon_steps(h, self.dt)
            mh = m[..., :steps]
            cnt = mh.sum(-1)  # (B, N)
            has = cnt > 0
            ade_top = (dist_top[..., :steps] * mh).sum(-1) / cnt.clamp_min(1)
            ade_k = (dist_all[..., :steps] * mh[:, :, None]).sum(-1) / cnt.clamp_min(1)[..., None]
            self._add(f"ade_{h:g}s", ade_top[has].sum())
            self._add(f"min_ade_{h:g}s", ade_k.min(-1).values[has].sum())
            self._add(f"n_ade_{h:g}s", has.sum())
        last = horizon_steps(self.horizons_s[-1], self.dt) - 1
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
        # AV against the other agents, top-1 ADE at the last horizon
        mlast = m[..., :last + 1]
        cnt = mlast.sum(-1)
        ade_last = (dist_top[..., :last + 1] * mlast).sum(-1) / cnt.clamp_min(1)
        has = cnt > 0
        self._add("av_ade", ade_last[:, 0][has[:, 0]].sum())
        self._add("n_av", has[:, 0].sum())
        self._add("other_ade", ade_last[:, 1:][has[:, 1:]].sum())
        self._add("n_other", has[:, 1:].sum())
        # joint modes: the scene's best (as the winner-takes-all loss defines it) against the top-1
        per_mode = (dist_all[..., :last + 1] * mlast[:, :, None]).sum(dim=(1, 3))  # (B, K)
        scene_has = mlast.sum(dim=(1, 2)) > 0
        best = per_mode.argmin(-1)
        self._add("joint_best", (best == top)[scene_has].sum())
        self._add("n_scenes", scene_has.sum())
        dist_best = dist_all.gather(2, best.view(b, 1, 1, 1).expand(b, n, 1, t)).squeeze(2)
        ade_best = (dist_best[..., :last + 1] * mlast).sum(-1) / cnt.clamp_min(1)
        self._add("joint_min_ade", ade_best[has].sum())
        self._add("n_joint", has.sum())
        mean_top = means.gather(2, top.view(b, 1, 1, 1, 1).expand(b, n, 1, t, 2)).squeeze(2)  # (B, N, T, 2)
        if current is not None:
            cur = current.double().cpu()[:, :, None]
            cur_ok = valid.cpu()[..., None]
            self._add_accel(0, torch.cat((cur, mean_top), 2), torch.cat((cur_ok, mask), 2))
            self._add_accel(1, torch.cat((cur, gt), 2), torch.cat((cur_ok, mask), 2))
        if boxes is not None:
            assert current is not None  # _check_update_inputs
            hit, hit_true, tested = forecast_collisions(mean_top, future, mask, valid, current, boxes, last)
            self._add("coll_pred", hit[tested].sum())
            self._add("coll_true", hit_true[tested].sum())
            self._add("n_coll", tested.sum())
        if cov is not None:
            cov_top = cov.gather(2, top.view(b, 1, 1, 1, 1, 1).expand(b, n, 1, t, 2, 2)).squeeze(2)
            # unscored slots (padding, agents not predicted) may hold degenerate covariances: they get
            # the identity before solving, as EvaluationRecords does; a zero one failed the whole update
            # (session 37). The scored slots' figures are unchanged.
            cov_top = torch.where(mask[..., None, None], cov_top, torch.eye(2, dtype=torch.float64))
            diff = (gt - mean_top)[..., None]
            try:
                maha = (diff.transpose(-1, -2) @ torch.linalg.solve(cov_top, diff)).squeeze(-1).squeeze(-1)
            except torch.linalg.LinAlgError as err:
                raise ValueError(f"TrajectoryMetrics.update: covariances: a top-mode covariance is singular "
                                 f"({err})") from None
            self._add("cal1", (maha[mask] <= 1.0).sum())
            self._add("cal2", (maha[mask] <= 4.0).sum())
            self._add("n_cal", mask.sum())
            logdet = torch.logdet(cov_top)
            nll = 0.5 * maha + 0.5 * logdet + math.log(2 * math.pi)
            self._add("nll", nll[mask].sum())
            for h in self.horizons_s:
                step = horizon_steps(h, self.dt) - 1
                at = mask[..., step]
                self._add(f"cal1_{h:g}s", (maha[..., step][at] <= 1.0).sum())
                self._add(f"cal2_{h:g}s", (maha[..., step][at] <= 4.0).sum())
                self._add(f"n_cal_{h:g}s", at.sum())
        if intention is not None:
            labels = intention.cpu()
            for logits, col, name in ((lateral_logits, 0, "lat"), (longitudinal_logits, 1, "lon")):
                if logits is None:
                    continue
                lab = labels[..., col]
                ok = valid.cpu() & (lab >= 0)
                guess = logits.cpu().argmax(-1)
                self._add(f"{name}_ok", (guess == lab)[ok].sum())
                self._add(f"{name}_n", ok.sum())
                cm = torch.bincount((lab[ok] * 3 + guess[ok]).long(), minlength=9)
                for idx in range(9):
                    self._add(f"{name}_cm_{idx // 3}_{idx % 3}", cm[idx])

    def compute(self) -> dict[str, float]:
        sums = self._sums.clone()
        accel = self._accel.clone()
        if dist.is_available() and dist.is_initialized():
            dist.all_reduce(sums)
            dist.all_reduce(accel)
        s = dict(zip(self._names, sums.tolist(), strict=True))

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
            out["nll"] = ratio("nll", "n_cal")
            for h in self.horizons_s:
                out[f"cal_1sigma_{h:g}s"] = ratio(f"cal1_{h:g}s", f"n_cal_{h:g}s")
                out[f"cal_2sigma_{h:g}s"] = ratio(f"cal2_{h:g}s", f"n_cal_{h:g}s")
        for head, classes in _CLASSES.items():
            if s[f"{head}_n"] <= 0:
                continue
            out[f"{head}_acc"] = ratio(f"{head}_ok", f"{head}_n")
            for i, name in enumerate(classes):
                row = sum(s[f"{head}_cm_{i}_{j}"] for j in range(3))
                out[f"{head}_recall_{name}"] = s[f"{head}_cm_{i}_{i}"] / row if row > 0 else float("nan")
                for j in range(3):
                    out[f"{head}_cm_{i}_{j}"] = s[f"{head}_cm_{i}_{j}"]
        out[f"av_ade_{hl}"] = ratio("av_ade", "n_av")
        out[f"other_ade_{hl}"] = ratio("other_ade", "n_other")
        out["joint_best_share"] = ratio("joint_best", "n_scenes")
        out[f"joint_min_ade_{hl}"] = ratio("joint_min_ade", "n_joint")
        if s["n_coll"] > 0:
            out["collision_rate"] = ratio("coll_pred", "n_coll")
            out["collision_rate_true"] = ratio("coll_true", "n_coll")
        for row, name in ((0, "pred"), (1, "true")):
            counts = accel[row]
            total = float(counts.sum())
            if total > 0:
                half = torch.tensor(total / 2, dtype=torch.float64)
                median_bin = int(torch.searchsorted(torch.cumsum(counts, 0), half))
                out[f"accel_median_{name}"] = (median_bin + 0.5) * _ACCEL_BIN
        out["num_agents"] = s["n_ade_" + f"{self.horizons_s[0]:g}s"]
        return out


def _check_update_inputs(b: int, n: int, k: int, t: int, future: Tensor, future_mask: Tensor, valid: Tensor,
                         covariances: Tensor | None, lateral_logits: Tensor | None,
                         longitudinal_logits: Tensor | None, intention: Tensor | None,
                         current: Tensor | None, boxes: Tensor | None = None) -> None:
    """The shapes, dtypes and label codes of :meth:`TrajectoryMetrics.update` (a wrong one failed deep in
    torch, or, as K = 2 covariances against 4 modes or a label 5, not at all)."""
    where = "TrajectoryMetrics.update"
    if future.ndim != 4 or tuple(future.shape[:3]) != (b, n, t) or future.shape[3] < 2:
        raise ValueError(f"{where}: future must be (B, N, T, >=2) = ({b}, {n}, {t}, >=2), got {tuple(future.shape)}")
    for name, mask in (("future_mask", future_mask), ("valid", valid)):
        if mask.dtype != torch.bool:
            raise ValueError(f"{where}: {name} must be a bool tensor, got {mask.dtype}")
    if covariances is not None and tuple(covariances.shape) != (b, n, k, t, 2, 2):
        raise ValueError(f"{where}: covariances must be (B, N, K, T, 2, 2) = ({b}, {n}, {k}, {t}, 2, 2), "
                         f"got {tuple(covariances.shape)}")
    if current is not None and tuple(current.shape) != (b, n, 2):
        raise ValueError(f"{where}: current must be (B, N, 2) = ({b}, {n}, 2), got {tuple(current.shape)}")
    if boxes is not None:
        if tuple(boxes.shape) != (b, n, 3):
            raise ValueError(f"{where}: boxes must be (B, N, 3) = ({b}, {n}, 3) (yaw, length, width), got "
                             f"{tuple(boxes.shape)}")
        if current is None:
            raise ValueError(f"{where}: boxes needs current (the predicted paths start there)")
    for name, logits in (("lateral_logits", lateral_logits), ("longitudinal_logits", longitudinal_logits)):
        if logits is not None and tuple(logits.shape) != (b, n, 3):
            raise ValueError(f"{where}: {name} must be (B, N, 3) = ({b}, {n}, 3), got {tuple(logits.shape)}")
    if intention is not None:
        if tuple(intention.shape) != (b, n, 2) or intention.dtype.is_floating_point or intention.dtype == torch.bool:
            raise ValueError(f"{where}: intention must be an integer (B, N, 2) = ({b}, {n}, 2) tensor, got "
                             f"{intention.dtype} {tuple(intention.shape)}")
        if intention.numel() and (int(intention.min()) < -1 or int(intention.max()) > 2):
            raise ValueError(f"{where}: intention: labels must lie in [-1, 3) (-1 unlabelled), got "
                             f"{int(intention.min())}..{int(intention.max())}")
