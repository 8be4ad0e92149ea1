"""Small deterministic kinematic scenes in the real :class:`irpred.scene.Scene` format.

For tests, benchmarks and smoke runs where the highway-env cache is not needed: every agent follows a
unicycle model with its own constant acceleration and yaw rate (so lateral and longitudinal intentions
vary), the map holds polylines along some agents' paths plus straight lanes, and the labels follow the
spec's heading / acceleration rule. Same seed, same scenes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from irpred.data.config import SceneConfig
from irpred.scene import AGENT_TYPES, MAP_TYPES, Scene, SceneMeta, world_to_frame, wrap_angle

__all__ = ["SyntheticScenes", "make_scene"]

_SIZES = {"car": (4.5, 1.9), "truck": (8.0, 2.5), "cyclist": (1.8, 0.6), "pedestrian": (0.6, 0.6)}


def make_scene(rng: np.random.Generator, *, num_agents: int, num_polylines: int, polyline_points: int,
               scene_config: SceneConfig, index: int = 0) -> Scene:
    """One random scene; agent 0 is the AV. Positions in the AV frame at the current step."""
    h, t, dt = scene_config.history_steps, scene_config.future_steps, scene_config.dt
    steps = h + t
    n = num_agents
    kinds = rng.choice(["car", "car", "car", "truck", "cyclist", "pedestrian"], size=n)
    kinds[0] = "car"
    speed0 = np.where(np.isin(kinds, ["pedestrian"]), rng.uniform(0.5, 1.8, n),
                      np.where(np.isin(kinds, ["cyclist"]), rng.uniform(2, 6, n), rng.uniform(3, 15, n)))
    accel = rng.choice([-1.2, 0.0, 0.0, 1.0], size=n) * rng.uniform(0.6, 1.0, n)
    yaw_rate = rng.choice([-0.25, 0.0, 0.0, 0.0, 0.25], size=n) * rng.uniform(0.6, 1.0, n)
    # positions at the first step, world frame
    pos = np.zeros((n, steps, 2))
    yaw = np.zeros((n, steps))
    speed = np.zeros((n, steps))
    pos[:, 0] = rng.uniform(-40, 40, (n, 2))
    yaw[:, 0] = rng.uniform(-math.pi, math.pi, n)
    speed[:, 0] = speed0
    for k in range(1, steps):
        speed[:, k] = np.clip(speed[:, k - 1] + accel * dt, 0.0, 20.0)
        yaw[:, k] = yaw[:, k - 1] + yaw_rate * dt * (speed[:, k] > 0.1)
        pos[:, k] = pos[:, k - 1] + speed[:, k, None] * dt * np.stack((np.cos(yaw[:, k]), np.sin(yaw[:, k])), -1)
    origin = np.array([pos[0, h - 1, 0], pos[0, h - 1, 1], yaw[0, h - 1]])
    local, local_yaw = world_to_frame(origin, pos, yaw)
    assert local_yaw is not None  # yaws given, yaws returned
    vel = np.stack((np.cos(local_yaw), np.sin(local_yaw)), -1) * speed[..., None]
    size = np.array([_SIZES[str(kind)] for kind in kinds])
    states = np.concatenate((local, local_yaw[..., None], vel), -1).astype(np.float32)
    history = np.concatenate((states[:, :h], np.broadcast_to(size[:, None], (n, h, 2))), -1).astype(np.float32)
    future = states[:, h:].copy()
    history_mask = np.ones((n, h), bool)
    future_mask = np.ones((n, t), bool)
    # a few agents appear late or leave early
    # (draws as before for H > 2 and T > 1; with T = 1 the cut removed the whole future and the labels
    # below failed with an IndexError, session 32)
    for i in range(1, n):
        if h > 2 and rng.random() < 0.2:
            history_mask[i, : rng.integers(1, h - 1)] = False
        if t > 1 and rng.random() < 0.2:
            future_mask[i, rng.integers(t // 2, t):] = False
    history[~history_mask] = 0.0
    future[~future_mask] = 0.0
    # intention labels by the spec's rule on the valid future
    intention = np.zeros((n, 2), np.int64)
    for i in range(n):
        valid = np.flatnonzero(future_mask[i])
        last = valid[-1]
        dyaw = float(wrap_angle(future[i, last, 2] - history[i, -1, 2]))
        sp = np.hypot(future[i, valid, 3], future[i, valid, 4])
        disp = float(np.hypot(*(future[i, last, :2] - history[i, -1, :2])))
        stationary = sp.max() < scene_config.stationary_speed and disp < scene_config.stationary_displacement
        lat = 1 if stationary or abs(dyaw) < scene_config.lateral_yaw_threshold else (0 if dyaw > 0 else 2)
        v0 = float(np.hypot(history[i, -1, 3], history[i, -1, 4]))
        mean_acc = (sp[-1] - v0) / ((last + 1) * dt)
        thr = scene_config.longitudinal_accel_threshold
        lon = 0 if mean_acc > thr else (2 if mean_acc < -thr else 1)
        intention[i] = (lat, lon)
    # map: polylines along agents' whole paths (the lanes they drive), then straight distractors
    p, s = num_polylines, polyline_points
    polylines = np.zeros((p, s, 3), np.float32)
    for j in range(p):
        if j < n:
            idx = np.linspace(0, steps - 1, s).round().astype(int)
            pts = local[j, idx] + rng.normal(0.0, 0.3, (s, 2))
            pyaw = local_yaw[j, idx]
        else:
            start = rng.uniform(-50, 50, 2)
            heading = rng.uniform(-math.pi, math.pi)
            along = np.linspace(0, 60, s)
            pts = start + along[:, None] * np.array([math.cos(heading), math.sin(heading)])
            pyaw = np.full(s, heading)
        polylines[j] = np.concatenate((pts, pyaw[:, None]), -1)
    map_mask = np.ones((p, s), bool)
    cut = rng.integers(0, s // 2 + 1, p)
    for j in range(p):
        map_mask[j, s - cut[j]:] = False
    map_mask[:, :2] = True
    polylines[~map_mask] = 0.0
    map_type = rng.integers(0, len(MAP_TYPES), p).astype(np.int64)
    return Scene(
        history=history, history_mask=history_mask, future=future, future_mask=future_mask,
        agent_type=np.array([AGENT_TYPES.index(str(k)) for k in kinds], np.int64),
        agent_mask=np.ones(n, bool), intention=intention, map_polylines=polylines, map_type=map_type,
        map_mask=map_mask, origin=origin.astype(np.float64),
        meta=SceneMeta(source="synthetic", scenario_id=f"synthetic-{index}", frame=h - 1, accident=False))


class SyntheticScenes(Dataset[Scene]):
    """``size`` scenes, scene i drawn from ``numpy.random.default_rng([seed, i])``; agent counts vary
    between ``num_agents // 2`` and ``num_agents`` so batches carry padding."""

    def __init__(self, size: int, *, seed: int = 0, num_agents: int = 8, num_polylines: int = 8,
                 polyline_points: int = 10, scene_config: SceneConfig | None = None) -> None:
        if size < 1:
            raise ValueError(f"SyntheticScenes: size must be >= 1, got {size}")
        if num_agents < 1 or num_polylines < 1 or polyline_points < 2:
            raise ValueError("SyntheticScenes: num_agents and num_polylines must be >= 1, "
                             "polyline_points >= 2")
        self.size = size
        self.seed = seed
        self.num_agents = num_agents
        self.num_polylines = num_polylines
        self.polyline_points = polyline_points
        self.scene_config = scene_config or SceneConfig()
        self._cache: dict[int, Scene] = {}

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, index: int) -> Scene:
        if not 0 <= index < self.size:
            raise IndexError(f"SyntheticScenes: index {index} out of range [0, {self.size})")
        if index not in self._cache:
            rng = np.random.default_rng([self.seed, index])
            n = int(rng.integers(max(1, self.num_agents // 2), self.num_agents + 1))
            self._cache[index] = make_scene(rng, num_agents=n, num_polylines=self.num_polylines,
                                            polyline_points=self.polyline_points,
                                            scene_config=self.scene_config, index=index)
        return self._cache[index]


def synthetic_batch(batch_size: int, *, seed: int = 0, **kwargs: Any) -> dict[str, torch.Tensor]:
    """A collated batch of synthetic scenes (a test helper)."""
    from irpred.scene import collate_scenes

    data = SyntheticScenes(batch_size, seed=seed, **kwargs)
    return collate_scenes([data[i] for i in range(batch_size)])
