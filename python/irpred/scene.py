"""The scene: one sample of every data source, in the AV's frame at the current step (spec section 1).

A :class:`Scene` holds NumPy arrays with explicit masks (never zero sentinels). Agent 0 is the AV.
Coordinates are right-handed (x forward of the AV, y to its left, yaw counter-clockwise) and metric.
``origin`` is the world pose of the AV frame, so :meth:`Scene.to_world` / :meth:`Scene.from_world`
move points and yaws between the two frames. :func:`collate_scenes` pads a list of scenes into a
dict of torch tensors for the predictor.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from irpred.risk.agents import AGENT_TYPES  # the core's list and coding order (one definition)

if TYPE_CHECKING:  # torch is imported lazily: collate is the only torch part here
    import torch

LATERAL: tuple[str, ...] = ("left", "straight", "right")
LONGITUDINAL: tuple[str, ...] = ("accelerate", "constant", "decelerate")
MAP_TYPES: tuple[str, ...] = ("lane_centerline", "road_edge", "lane_divider", "unknown")
HISTORY_FEATURES: tuple[str, ...] = ("x", "y", "yaw", "vx", "vy", "length", "width")
FUTURE_FEATURES: tuple[str, ...] = ("x", "y", "yaw", "vx", "vy")
SPLITS: tuple[str, ...] = ("train", "val", "test")
UNLABELLED = -1  # intention code where the future is too short to label
# How far the AV's current pose may lie from the frame's origin (Scene.validate): every source writes
# exact zeros there; the tolerance only absorbs float32 storage of a transformed pose.
AV_FRAME_TOLERANCE_M = 1e-3
AV_FRAME_TOLERANCE_RAD = 1e-3

# array fields of a Scene, in order, with their dtype and the number of trailing feature axes
ARRAY_FIELDS: dict[str, np.dtype[Any]] = {
    "history": np.dtype(np.float32),
    "history_mask": np.dtype(np.bool_),
    "future": np.dtype(np.float32),
    "future_mask": np.dtype(np.bool_),
    "agent_type": np.dtype(np.int64),
    "agent_mask": np.dtype(np.bool_),
    "agent_id": np.dtype(np.int64),
    "intention": np.dtype(np.int64),
    "intention_rule": np.dtype(np.int64),
    "intention_source": np.dtype(np.bool_),
    "map_polylines": np.dtype(np.float32),
    "map_type": np.dtype(np.int64),
    "map_mask": np.dtype(np.bool_),
    "origin": np.dtype(np.float64),
}
AGENT_FIELDS: tuple[str, ...] = ("history", "history_mask", "future", "future_mask", "agent_type", "agent_mask",
                                 "agent_id", "intention", "intention_rule", "intention_source")
MAP_FIELDS: tuple[str, ...] = ("map_polylines", "map_type", "map_mask")


class SceneError(ValueError):
    """A scene breaks the format contract; the message names the field and the rule."""


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(yaw: float) -> np.ndarray:
    """The 2-D rotation matrix by ``yaw`` (counter-clockwise)."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def world_to_frame(origin: np.ndarray, xy: np.ndarray, yaw: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """Express world points (..., 2) and yaws (...) in the frame whose world pose is ``origin``."""
    xy = np.asarray(xy, dtype=np.float64)
    local = (xy - origin[:2]) @ rotation(float(origin[2]))  # row vectors: p @ R == R^T p
    local_yaw = None if yaw is None else wrap_angle(np.asarray(yaw, dtype=np.float64) - origin[2])
    return local, local_yaw


def frame_to_world(origin: np.ndarray, xy: np.ndarray, yaw: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray | None]:
    """The inverse of :func:`world_to_frame`."""
    xy = np.asarray(xy, dtype=np.float64)
    world = xy @ rotation(float(origin[2])).T + origin[:2]
    world_yaw = None if yaw is None else wrap_angle(np.asarray(yaw, dtype=np.float64) + origin[2])
    return world, world_yaw


@dataclass
class SceneMeta:
    """Where a scene comes from and whether it is an accident sample."""

    source: str  # "highway:intersection-v0", "deepaccident", ...
    scenario_id: str  # unique per recording (episode / DeepAccident scenario_type/name)
    frame: int  # the current step's frame number in the recording
    accident: bool  # the window ends within accident_window_s before a crash (spec section 2)
    accident_folder: bool | None = None  # DeepAccident folder family (*_accident); None elsewhere
    collision_ids: tuple[int, ...] = ()  # actor ids (agent_id values) of the colliding agents
    collision_time: float | None = None  # [s] first crash after the current step minus now; None if none
    split: str = "train"
    group: str = ""  # scenarios with the same group (DeepAccident twins) share a split

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> SceneMeta:
        data = json.loads(text)
        data["collision_ids"] = tuple(int(i) for i in data.get("collision_ids", ()))
        return cls(**data)


@dataclass
class Scene:
    """One sample in the AV frame at the current step. N agents (agent 0 = AV), P map polylines."""

    history: np.ndarray  # (N, H, 7) float32: HISTORY_FEATURES, current step last
    history_mask: np.ndarray  # (N, H) bool
    future: np.ndarray  # (N, T, 5) float32: FUTURE_FEATURES
    future_mask: np.ndarray  # (N, T) bool
    agent_type: np.ndarray  # (N,) int64 codes into AGENT_TYPES
    agent_mask: np.ndarray  # (N,) bool: the slot is a real agent
    intention: np.ndarray  # (N, 2) int64 (lateral, longitudinal); source label where stated, -1 unlabelled
    map_polylines: np.ndarray  # (P, S, 3) float32 (x, y, yaw)
    map_type: np.ndarray  # (P,) int64 codes into MAP_TYPES
    map_mask: np.ndarray  # (P, S) bool
    origin: np.ndarray  # (3,) float64 world (x, y, yaw) of the AV frame
    meta: SceneMeta
    agent_id: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (N,) track id in the recording
    intention_rule: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))  # (N, 2) heading rule
    intention_source: np.ndarray = field(default_factory=lambda: np.zeros(0, np.bool_))  # (N,) lateral from source

    def __post_init__(self) -> None:
        # A field that is no NumPy array (a Python list, a torch tensor) failed here with "'list' object has
        # no attribute 'shape'", naming no field, or later in validate() (session 38); nothing is converted,
        # as validate() converts no dtype either
        for name in ARRAY_FIELDS:
            value = getattr(self, name)
            if not isinstance(value, np.ndarray):
                raise SceneError(f"Scene: {name} must be a numpy array ({ARRAY_FIELDS[name]}), got "
                                 f"{type(value).__name__}")
        if not isinstance(self.meta, SceneMeta):
            raise SceneError(f"Scene: meta must be a SceneMeta, got {type(self.meta).__name__}")
        # Only the fields left at their empty defaults are filled in: a given one of the wrong length was
        # replaced silently before session 32 (ids renumbered, the rule labels lost); validate() names it.
        n = self.history.shape[0]
        if len(self.agent_id) == 0 and n:
            self.agent_id = np.arange(n, dtype=np.int64)
        if len(self.intention_rule) == 0 and n:
            self.intention_rule = self.intention.copy()
        if len(self.intention_source) == 0 and n:
            self.intention_source = np.zeros(n, dtype=np.bool_)

    @property
    def num_agents(self) -> int:
        return int(self.history.shape[0])

    @property
    def num_polylines(self) -> int:
        return int(self.map_polylines.shape[0])

    def to_world(self, xy: np.ndarray, yaw: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Points (..., 2) and optional yaws (...) from the AV frame to world coordinates."""
        return frame_to_world(self.origin, xy, yaw)

    def from_world(self, xy: np.ndarray, yaw: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Points (..., 2) and optional yaws (...) from world coordinates to the AV frame."""
        return world_to_frame(self.origin, xy, yaw)

    def vectors_to_world(self, v: np.ndarray) -> np.ndarray:
        """Free vectors (velocities, ..., 2) from the AV frame to world axes (rotation only)."""
        return np.asarray(v, dtype=np.float64) @ rotation(float(self.origin[2])).T

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in ARRAY_FIELDS}

    def validate(self) -> None:
        """Check shapes, dtypes, masks and codes; raise :class:`SceneError` naming the field and rule."""
        where = f"scene {self.meta.scenario_id}@{self.meta.frame}"
        for name, dtype in ARRAY_FIELDS.items():
            value = getattr(self, name)
            if not isinstance(value, np.ndarray):
                raise SceneError(f"{where}: {name} must be a numpy array, got {type(value).__name__}")
            if value.dtype != dtype:
                raise SceneError(f"{where}: {name} must have dtype {dtype}, got {value.dtype}")
        n, h = self.history_mask.shape if self.history_mask.ndim == 2 else (-1, -1)
        t = self.future_mask.shape[1] if self.future_mask.ndim == 2 else -1
        p, s = self.map_mask.shape if self.map_mask.ndim == 2 else (-1, -1)
        expected = {
            "history": (n, h, len(HISTORY_FEATURES)), "history_mask": (n, h),
            "future": (n, t, len(FUTURE_FEATURES)), "future_mask": (n, t),
            "agent_type": (n,), "agent_mask": (n,), "agent_id": (n,), "intention": (n, 2),
            "intention_rule": (n, 2), "intention_source": (n,),
            "map_polylines": (p, s, 3), "map_type": (p,), "map_mask": (p, s), "origin": (3,),
        }
        for name, shape in expected.items():
            if getattr(self, name).shape != shape or -1 in shape:
                raise SceneError(f"{where}: {name} must have shape {shape} (N={n}, H={h}, T={t}, P={p}, S={s}), "
                                 f"got {getattr(self, name).shape}")
        if h < 1:
            raise SceneError(f"{where}: history must have at least one step (the current one), got H = {h}")
        # S = 0 passed and failed predict with torch's bare IndexError (the polyline encoder pools over the
        # points; collate pads P up to 1, so P = 0 with S = 0 failed too); P = 0 with S >= 1 is a scene
        # without a map (session 37)
        if s < 1:
            raise SceneError(f"{where}: map_polylines must have at least one point per polyline (S >= 1), got shape "
                             f"{self.map_polylines.shape}")
        if n < 1 or not self.agent_mask[0] or not self.history_mask[0, -1]:
            raise SceneError(f"{where}: agent 0 (the AV) must be a real agent, valid at the current step")
        # the scene is in the AV's frame at the current step (spec section 1): a scene written in world
        # coordinates validated, and the planner planned from the origin while the AV stood elsewhere
        # (session 37)
        pose = self.history[0, -1, :3].astype(np.float64)
        if not (np.all(np.isfinite(pose)) and np.hypot(pose[0], pose[1]) <= AV_FRAME_TOLERANCE_M
                and abs(np.angle(np.exp(1j * pose[2]))) <= AV_FRAME_TOLERANCE_RAD):
            raise SceneError(f"{where}: history[0, -1, :3] (the AV's current x, y, yaw) must be 0, 0, 0: a scene "
                             f"is in the AV's frame at the current step (origin holds the world pose), got "
                             f"{pose.tolist()}")
        if np.any((self.history_mask.any(1) | self.future_mask.any(1)) & ~self.agent_mask):
            raise SceneError(f"{where}: history_mask/future_mask set on a slot whose agent_mask is False")
        if np.any(self.map_mask.any(1) & (self.map_type < 0)):
            raise SceneError(f"{where}: map_type must be a MAP_TYPES code on every used polyline")
        for name, values, hi in (("agent_type", self.agent_type[self.agent_mask], len(AGENT_TYPES)),
                                 ("map_type", self.map_type[self.map_mask.any(1)], len(MAP_TYPES)),
                                 ("intention[:, 0]", self.intention[:, 0], len(LATERAL)),
                                 ("intention[:, 1]", self.intention[:, 1], len(LONGITUDINAL)),
                                 ("intention_rule[:, 0]", self.intention_rule[:, 0], len(LATERAL)),
                                 ("intention_rule[:, 1]", self.intention_rule[:, 1], len(LONGITUDINAL))):
            low = 0 if name in ("agent_type", "map_type") else UNLABELLED
            if values.size and (values.min() < low or values.max() >= hi):
                raise SceneError(f"{where}: {name} codes must lie in [{low}, {hi}), got {values.min()}..{values.max()}")
        for name, mask in (("history", self.history_mask), ("future", self.future_mask),
                           ("map_polylines", self.map_mask)):
            if not np.all(np.isfinite(getattr(self, name)[mask])):
                raise SceneError(f"{where}: {name} has non-finite values where its mask is True")
        # a negative or zero length passed and went into the model's box features and the risk scorer
        # (session 37)
        for axis, name in ((HISTORY_FEATURES.index("length"), "length"), (HISTORY_FEATURES.index("width"), "width")):
            bad = np.argwhere(self.history_mask & ~(self.history[..., axis] > 0))
            if bad.size:
                i, j = (int(x) for x in bad[0])
                raise SceneError(f"{where}: history[{i}, {j}, {axis}] ({name} of agent {i} at history step {j}) must "
                                 f"be > 0 where history_mask is True, got {self.history[i, j, axis]:g}")
        if not np.all(np.isfinite(self.origin)):
            raise SceneError(f"{where}: origin must be finite")
        if self.meta.split not in SPLITS:
            raise SceneError(f"{where}: meta.split must be one of {SPLITS}, got {self.meta.split!r}")


def validate_scenes(scenes: Sequence[Scene]) -> None:
    """:meth:`Scene.validate` on each of a predictor's inputs, the :class:`SceneError` prefixed with
    ``scenes[i]``: a NaN in one agent's observed history would otherwise come out of IR-Pred's
    attention as NaN futures of every agent, all marked valid (about 40 us a scene)."""
    for i, scene in enumerate(scenes):
        try:
            scene.validate()
        except SceneError as err:
            raise SceneError(f"scenes[{i}]: {err}") from None


def _pad(array: np.ndarray, size: int, fill: int | float | bool) -> np.ndarray:
    """Pad axis 0 of ``array`` up to ``size`` with ``fill``."""
    if array.shape[0] == size:
        return array
    pad = np.full((size - array.shape[0], *array.shape[1:]), fill, dtype=array.dtype)
    return np.concatenate([array, pad], axis=0)


def collate_scenes(scenes: Sequence[Scene], *, min_agents: int = 1, min_polylines: int = 1
                   ) -> dict[str, torch.Tensor]:
    """Stack scenes into a batch, padding N and P to the batch maximum (at least ``min_agents`` and
    ``min_polylines``) with False masks.

    Keys: every array field of :class:`Scene` (``origin`` included), plus ``accident`` (B,) bool and
    ``accident_folder`` (B,) int64 (1, 0, or -1 where the source has no folder family). Padded agent
    slots get type "unknown", id -1 and intention -1.
    """
    import torch

    if not scenes:
        raise ValueError("collate_scenes: needs at least one scene")
    for arg, minimum in (("min_agents", min_agents), ("min_polylines", min_polylines)):
        if not isinstance(minimum, int) or isinstance(minimum, bool) or minimum < 1:
            raise ValueError(f"collate_scenes: {arg} must be an integer >= 1, got {minimum!r}")
    n_max = max(min_agents, max(s.num_agents for s in scenes))
    p_max = max(min_polylines, max(s.num_polylines for s in scenes))
    fills: dict[str, int | float | bool] = {"agent_type": AGENT_TYPES.index("unknown"), "agent_id": -1,
                                           "intention": UNLABELLED, "intention_rule": UNLABELLED,
                                           "map_type": MAP_TYPES.index("unknown")}
    batch: dict[str, torch.Tensor] = {}
    for name in ARRAY_FIELDS:
        size = n_max if name in AGENT_FIELDS else p_max if name in MAP_FIELDS else None
        parts: list[np.ndarray] = []
        for i, scene in enumerate(scenes):
            value = getattr(scene, name)
            # checked here because a mismatch was numpy's "all input arrays must have the same shape"
            # (naming no field or scene) and a wrong dtype went into the batch as it was (session 32)
            if not isinstance(value, np.ndarray) or value.dtype != ARRAY_FIELDS[name]:
                got = value.dtype if isinstance(value, np.ndarray) else type(value).__name__
                raise SceneError(f"collate_scenes: scenes[{i}].{name} must be a {ARRAY_FIELDS[name]} array, "
                                 f"got {got}")
            if size is not None:
                value = _pad(value, size, fills.get(name, False if value.dtype == np.bool_ else 0))
            if parts and value.shape != parts[0].shape:
                raise SceneError(f"collate_scenes: scenes[{i}].{name} has shape {getattr(scene, name).shape}, "
                                 f"which does not stack with scenes[0]'s {getattr(scenes[0], name).shape} "
                                 "(the scenes differ in H, T or points per polyline)")
            parts.append(value)
        batch[name] = torch.from_numpy(np.stack(parts))
    batch["accident"] = torch.tensor([s.meta.accident for s in scenes], dtype=torch.bool)
    batch["accident_folder"] = torch.tensor(
        [-1 if s.meta.accident_folder is None else int(s.meta.accident_folder) for s in scenes], dtype=torch.int64)
    return batch
