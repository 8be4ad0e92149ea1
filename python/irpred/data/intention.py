"""Intention labels from the ground-truth future (spec section 1), vectorised over agents.

Lateral: heading change over the valid future, measured from the agent's current heading:
left >= +threshold, right <= -threshold, else straight; stationary agents (max speed below
``stationary_speed`` and displacement below ``stationary_displacement``) are straight.
Longitudinal: mean acceleration (speed change over the elapsed time to the last valid future step):
accelerate above +band, decelerate below -band, constant otherwise. Agents with fewer than
``min_label_steps`` valid future steps get -1 (too short to label).
"""

from __future__ import annotations

import numpy as np

from irpred.data.config import SceneConfig
from irpred.scene import LATERAL, LONGITUDINAL, UNLABELLED, wrap_angle

LEFT, STRAIGHT, RIGHT = (LATERAL.index(n) for n in ("left", "straight", "right"))
ACCELERATE, CONSTANT, DECELERATE = (LONGITUDINAL.index(n) for n in ("accelerate", "constant", "decelerate"))


def label_intentions(current: np.ndarray, future: np.ndarray, future_mask: np.ndarray,
                     config: SceneConfig) -> np.ndarray:
    """Label N agents.

    current: (N, 5) x, y, yaw, vx, vy at the current step (any common frame);
    future: (N, T, 5) same features, future_mask: (N, T). Returns (N, 2) int64 (lateral, longitudinal).
    """
    n, t = future_mask.shape
    labels = np.full((n, 2), UNLABELLED, dtype=np.int64)
    if n == 0:
        return labels
    valid_count = future_mask.sum(axis=1)
    labelled = valid_count >= config.min_label_steps
    if not labelled.any():
        return labels
    steps = np.arange(t)
    last = np.where(future_mask, steps, -1).max(axis=1)  # index of the last valid future step
    safe_last = np.maximum(last, 0)
    rows = np.arange(n)

    # heading change accumulated step by step over the valid future (robust to the +-pi wrap and to
    # gaps: each increment is wrapped, invalid steps carry the previous yaw)
    yaw = np.where(future_mask, future[:, :, 2], np.nan)
    yaw = np.concatenate([current[:, None, 2], yaw], axis=1)
    filled = _forward_fill(yaw)
    heading_change = wrap_angle(np.diff(filled, axis=1)).sum(axis=1)

    speed_now = np.hypot(current[:, 3], current[:, 4])
    future_speed = np.where(future_mask, np.hypot(future[:, :, 3], future[:, :, 4]), 0.0)
    max_speed = np.maximum(speed_now, future_speed.max(axis=1))
    displacement = np.hypot(future[rows, safe_last, 0] - current[:, 0], future[rows, safe_last, 1] - current[:, 1])
    stationary = (max_speed < config.stationary_speed) & (displacement < config.stationary_displacement)

    lateral = np.full(n, STRAIGHT, dtype=np.int64)
    lateral[heading_change >= config.lateral_yaw_threshold] = LEFT
    lateral[heading_change <= -config.lateral_yaw_threshold] = RIGHT
    lateral[stationary] = STRAIGHT

    elapsed = (safe_last + 1) * config.dt
    accel = (future_speed[rows, safe_last] - speed_now) / elapsed
    longitudinal = np.full(n, CONSTANT, dtype=np.int64)
    longitudinal[accel > config.longitudinal_accel_threshold] = ACCELERATE
    longitudinal[accel < -config.longitudinal_accel_threshold] = DECELERATE

    labels[labelled, 0] = lateral[labelled]
    labels[labelled, 1] = longitudinal[labelled]
    return labels


def _forward_fill(values: np.ndarray) -> np.ndarray:
    """Replace NaNs along axis 1 with the last finite value before them (column 0 must be finite)."""
    idx = np.where(np.isfinite(values), np.arange(values.shape[1]), 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    return np.take_along_axis(values, idx, axis=1)
