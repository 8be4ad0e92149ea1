"""Predicted collisions: do two agents' boxes overlap at the same future step (spec section 4,
"predicted collision rate").

- :func:`boxes_overlap` — oriented rectangles (centre, heading, length, width) tested by the
  separating-axis theorem, broadcast over any leading axes;
- :func:`path_headings` — headings along predicted positions that carry no yaw: the direction of
  each step's displacement, the previous heading kept where an agent moves less than ``min_step``
  (a standing car keeps its current yaw instead of pointing wherever noise moves it);
- :func:`scene_collisions` — per scene, whether any pair of scored agents overlaps at a step where
  both are scored (pairs in contact now, :func:`contact_pairs`, left out: a crash already happened);
- :func:`forecast_collisions` — the collision rates' per-scene counts under the top-1 joint mode and
  in the ground truth, what :class:`irpred.training.metrics.TrajectoryMetrics` and
  :class:`irpred.evaluation.EvaluationRecords` both sum.

A joint forecast whose agents drive through each other is not a future that can happen (unless it is
an accident); the rate of such scenes under the top-1 joint mode, beside the ground truth's own rate
over the same slots, says how often a forecast is physically inconsistent.
"""

from __future__ import annotations

import torch
from torch import Tensor

from irpred.scene import HISTORY_FEATURES

__all__ = ["MIN_HEADING_STEP_M", "boxes_overlap", "contact_pairs", "current_boxes", "forecast_collisions",
           "path_headings", "scene_collisions"]

#: Below this displacement per step [m] (1 m/s at 0.1 s) a predicted heading is kept from the step
#: before: the direction of a near-zero displacement is noise.
MIN_HEADING_STEP_M = 0.1


def boxes_overlap(centre_a: Tensor, yaw_a: Tensor, size_a: Tensor, centre_b: Tensor, yaw_b: Tensor,
                  size_b: Tensor) -> Tensor:
    """Whether rectangle a and rectangle b overlap (touching counts as not overlapping: the core's
    ``riskcore::geometry::obb_overlap`` for the mean-box validity counts touching as overlap; here a
    collision needs the boxes to interpenetrate).

    ``centre_*`` (..., 2), ``yaw_*`` (...), ``size_*`` (..., 2) as (length, width); all broadcast
    together. Returns a bool tensor of the broadcast leading shape. The separating-axis test on the
    four edge normals, written with the relative heading: projected on a's axis along, b's half extent
    is hl_b |cos d| + hw_b |sin d| (d = yaw_b - yaw_a), and so on."""
    dx, dy = centre_b[..., 0] - centre_a[..., 0], centre_b[..., 1] - centre_a[..., 1]
    hla, hwa = 0.5 * size_a[..., 0], 0.5 * size_a[..., 1]
    hlb, hwb = 0.5 * size_b[..., 0], 0.5 * size_b[..., 1]
    ca, sa, cb, sb = torch.cos(yaw_a), torch.sin(yaw_a), torch.cos(yaw_b), torch.sin(yaw_b)
    rel = yaw_b - yaw_a
    c, s = torch.cos(rel).abs(), torch.sin(rel).abs()
    return (((dx * ca + dy * sa).abs() < hla + hlb * c + hwb * s)
            & ((dy * ca - dx * sa).abs() < hwa + hlb * s + hwb * c)
            & ((dx * cb + dy * sb).abs() < hlb + hla * c + hwa * s)
            & ((dy * cb - dx * sb).abs() < hwb + hla * s + hwa * c))


def path_headings(positions: Tensor, start: Tensor, start_yaw: Tensor, *,
                  min_step: float = MIN_HEADING_STEP_M) -> Tensor:
    """Headings (..., T) along ``positions`` (..., T, 2) that start at ``start`` (..., 2) with heading
    ``start_yaw`` (...): step t points along p_t - p_{t-1}, or keeps step t-1's heading where that
    displacement is shorter than ``min_step``."""
    previous = torch.cat((start[..., None, :], positions[..., :-1, :]), -2)
    step = positions - previous
    moving = torch.linalg.vector_norm(step, dim=-1) >= min_step
    direction = torch.atan2(step[..., 1], step[..., 0])
    steps = torch.arange(positions.shape[-2], device=positions.device).expand(moving.shape)
    # the last moving step at or before t (-1: none yet, the start heading)
    last = torch.where(moving, steps, torch.full_like(steps, -1)).cummax(-1).values
    carried = direction.gather(-1, last.clamp_min(0))
    return torch.where(last >= 0, carried, start_yaw.to(positions.dtype)[..., None].expand(carried.shape))


#: Pair-steps tested at once in :func:`scene_collisions` (memory: a few float64 tensors of this size
#: times 2).
_PAIR_STEPS_PER_CHUNK = 2_000_000


def scene_collisions(positions: Tensor, headings: Tensor, sizes: Tensor, mask: Tensor, *,
                     in_contact: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Per scene, (whether two agents' boxes overlap at a step where both are in ``mask``, whether the
    scene has such a pair-step to test at all).

    ``positions`` (B, N, T, 2), ``headings`` (B, N, T), ``sizes`` (B, N, 2) length and width, ``mask``
    (B, N, T) the scored slots; ``in_contact`` (B, N, N), pairs left out (already touching at the
    current step: their overlap later is no new collision). Returns two (B,) bool tensors."""
    b, n, t = positions.shape[:3]
    hit = torch.zeros(b, dtype=torch.bool, device=positions.device)
    tested = torch.zeros(b, dtype=torch.bool, device=positions.device)
    if n < 2 or b == 0:
        return hit, tested
    each_pair_once = torch.triu(torch.ones(n, n, dtype=torch.bool, device=positions.device), diagonal=1)
    pairs = each_pair_once.expand(b, n, n)
    if in_contact is not None:
        pairs = pairs & ~in_contact
    both = mask[:, :, None] & mask[:, None, :] & pairs[..., None]  # (B, N, N, T)
    tested = both.flatten(1).any(-1)
    chunk = max(1, _PAIR_STEPS_PER_CHUNK // max(n * n * t, 1))
    radius = 0.5 * torch.linalg.vector_norm(sizes, dim=-1)  # (B, N): the circle around each box
    for lo in range(0, b, chunk):
        k, i, j, step = both[lo:lo + chunk].nonzero(as_tuple=True)
        k = k + lo
        pi, pj = positions[k, i, step], positions[k, j, step]
        # only pair-steps whose circles meet can overlap: the box test runs on those alone
        near = ((pi - pj) ** 2).sum(-1) < (radius[k, i] + radius[k, j]) ** 2
        k, i, j, step, pi, pj = k[near], i[near], j[near], step[near], pi[near], pj[near]
        overlap = boxes_overlap(pi, headings[k, i, step], sizes[k, i], pj, headings[k, j, step], sizes[k, j])
        hit[k[overlap]] = True
    return hit, tested


def contact_pairs(centres: Tensor, yaws: Tensor, sizes: Tensor, valid: Tensor) -> Tensor:
    """(B, N, N) pairs of ``valid`` (B, N) agents whose boxes overlap now (``centres`` (B, N, 2),
    ``yaws`` (B, N), ``sizes`` (B, N, 2))."""
    overlap = boxes_overlap(centres[:, :, None], yaws[:, :, None], sizes[:, :, None], centres[:, None],
                            yaws[:, None], sizes[:, None])
    return overlap & valid[:, :, None] & valid[:, None, :]


def current_boxes(history: Tensor) -> Tensor:
    """(B, N, 3) yaw, length and width at the current step of a (B, N, H, 7) history: the ``boxes`` of
    :func:`forecast_collisions` and :meth:`irpred.training.metrics.TrajectoryMetrics.update`."""
    return history[:, :, -1, [HISTORY_FEATURES.index(f) for f in ("yaw", "length", "width")]]


def forecast_collisions(mean_top: Tensor, future: Tensor, mask: Tensor, valid: Tensor, current: Tensor,
                        boxes: Tensor, last: int) -> tuple[Tensor, Tensor, Tensor]:
    """Per scene (B,) bool: (a collision under the top-1 joint mode, one in the ground truth, a pair to
    test), over the steps up to ``last`` (inclusive) where both agents are scored.

    ``mean_top`` (B, N, T, 2) the top-1 means and ``future`` (B, N, T, >=2) the ground truth (a third
    feature is its yaw; else headings along its positions), float64 on the CPU; ``mask`` (B, N, T) the
    scored slots, ``valid`` (B, N) the predicted agents, ``current`` (B, N, 2) their positions and
    ``boxes`` (B, N, 3) their yaw, length and width now. Predicted headings run along the top-1 means
    (:func:`path_headings`); pairs in contact now (:func:`contact_pairs`) are left out."""
    box = boxes.double().cpu()
    cur = current.double().cpu()
    scored = mask[..., :last + 1]
    gt = future[..., :2].double().cpu()
    pred_yaw = path_headings(mean_top[..., :last + 1, :], cur, box[..., 0])
    true_yaw = (future[..., :last + 1, 2].double().cpu() if future.shape[-1] > 2
                else path_headings(gt[..., :last + 1, :], cur, box[..., 0]))
    touching = contact_pairs(cur, box[..., 0], box[..., 1:], valid.cpu())
    hit, tested = scene_collisions(mean_top[..., :last + 1, :], pred_yaw, box[..., 1:], scored, in_contact=touching)
    hit_true, _ = scene_collisions(gt[..., :last + 1, :], true_yaw, box[..., 1:], scored, in_contact=touching)
    return hit, hit_true, tested
