"""A recording: every track of one scenario in world coordinates, the common input of the sampler.

Each source (highway-env, DeepAccident) turns one episode/scenario into a :class:`Recording`; the
sampler (:mod:`irpred.data.sampling`) then cuts it into :class:`irpred.scene.Scene` samples. World
coordinates are right-handed and metric; sources that are not convert once, before building this.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from irpred.scene import AGENT_TYPES, HISTORY_FEATURES, MAP_TYPES, wrap_angle

STATE_FEATURES = HISTORY_FEATURES  # x, y, yaw, vx, vy, length, width per frame


@dataclass
class Recording:
    """All tracks of one scenario. A = tracks, F = frames (uniform steps of ``dt``)."""

    source: str
    scenario_id: str
    group: str  # scenarios of one group share a split (DeepAccident twins); the scenario id otherwise
    dt: float
    frames: np.ndarray  # (F,) int64 frame numbers
    states: np.ndarray  # (A, F, 7) float64 world STATE_FEATURES
    valid: np.ndarray  # (A, F) bool
    agent_type: np.ndarray  # (A,) int64 codes into AGENT_TYPES
    agent_id: np.ndarray  # (A,) int64 source actor ids
    av_index: int  # the AV's track
    lateral_source: np.ndarray  # (A, F) int64 lateral label stated by the source per frame, -1 if none
    crash_frame: np.ndarray  # (A,) int64 index into frames of the track's first crash, -1 if none
    map_chunks: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))  # (C, S, 3) world x, y, yaw
    map_chunk_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.bool_))  # (C, S)
    map_chunk_type: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (C,)
    accident_folder: bool | None = None
    split: str = "train"

    def check(self) -> None:
        """Internal consistency; a failure here is a bug in a source adapter, so it names the field."""
        a, f = self.valid.shape
        checks = {
            "frames": self.frames.shape == (f,), "states": self.states.shape == (a, f, len(STATE_FEATURES)),
            "agent_type": self.agent_type.shape == (a,), "agent_id": self.agent_id.shape == (a,),
            "lateral_source": self.lateral_source.shape == (a, f), "crash_frame": self.crash_frame.shape == (a,),
            "av_index": 0 <= self.av_index < a,
            "agent_type codes": bool(np.all((self.agent_type >= 0) & (self.agent_type < len(AGENT_TYPES)))),
            "map_chunk_type codes": bool(np.all((self.map_chunk_type >= 0) & (self.map_chunk_type < len(MAP_TYPES)))),
            "map_chunks": self.map_chunks.shape[:2] == self.map_chunk_mask.shape
            and self.map_chunk_type.shape == (self.map_chunks.shape[0],),
            "finite states": bool(np.all(np.isfinite(self.states[self.valid]))),
        }
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"recording {self.scenario_id}: inconsistent {', '.join(bad)}")


def backward_difference_velocity(xy: np.ndarray, valid: np.ndarray, dt: float,
                                 fallback: np.ndarray | None = None) -> np.ndarray:
    """Causal velocities (F, 2) from positions (F, 2): v[i] = (xy[i] - xy[i-1]) / dt where frames i-1
    and i are both valid, so no velocity depends on a later frame (a central difference would put the
    first future position into the current step's features). At the first frame of each run of valid
    frames there is no earlier position: ``fallback[i]`` (a velocity the source measured at that frame)
    is used if given, else zero. Invalid frames are zero."""
    v = np.zeros_like(xy)
    run_start = valid.copy()
    run_start[1:] &= ~valid[:-1]
    inside = valid & ~run_start
    idx = np.flatnonzero(inside)
    v[idx] = (xy[idx] - xy[idx - 1]) / dt
    if fallback is not None:
        v[run_start] = fallback[run_start]
    return v


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a (K, 2) polyline at ``spacing`` metres along its length; returns (M, 3) x, y, yaw."""
    if not (isinstance(spacing, (int, float, np.floating)) and np.isfinite(spacing) and spacing > 0):
        # 0 was an OverflowError, NaN "cannot convert float NaN to integer", a negative spacing accepted
        raise ValueError(f"resample_polyline: spacing must be finite and > 0, got {spacing!r}")
    points = np.asarray(points, dtype=np.float64)
    seg = np.diff(points, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    keep = np.concatenate([[True], seg_len > 1e-9])  # drop repeated points
    points = points[keep]
    if len(points) < 2:
        return np.zeros((0, 3))
    seg = np.diff(points, axis=0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(seg[:, 0], seg[:, 1]))])
    count = max(2, int(np.ceil(arc[-1] / spacing)) + 1)
    s = np.linspace(0.0, arc[-1], count)
    x = np.interp(s, arc, points[:, 0])
    y = np.interp(s, arc, points[:, 1])
    yaw = np.arctan2(np.gradient(y), np.gradient(x))
    return np.stack([x, y, wrap_angle(yaw)], axis=1)


def chunk_polylines(polylines: list[np.ndarray], types: list[int], points_per_chunk: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut (M, 3) polylines into chunks of ``points_per_chunk`` points that share their end points.

    Returns chunks (C, S, 3), mask (C, S) and type (C,); the last chunk of a polyline is padded.
    """
    if isinstance(points_per_chunk, bool) or not isinstance(points_per_chunk, (int, np.integer)) \
            or points_per_chunk < 2:  # 1 or 0 never advanced: an endless loop (session 32)
        raise ValueError(f"chunk_polylines: points_per_chunk must be an integer >= 2, got {points_per_chunk!r}")
    s = points_per_chunk
    chunks: list[np.ndarray] = []
    masks: list[np.ndarray] = []
    chunk_types: list[int] = []
    for line, kind in zip(polylines, types, strict=True):
        start = 0
        while start < len(line) - 1:
            piece = line[start:start + s]
            chunk = np.zeros((s, 3))
            chunk[:len(piece)] = piece
            mask = np.zeros(s, dtype=np.bool_)
            mask[:len(piece)] = True
            chunks.append(chunk)
            masks.append(mask)
            chunk_types.append(kind)
            start += s - 1
    if not chunks:
        return np.zeros((0, s, 3)), np.zeros((0, s), np.bool_), np.zeros(0, np.int64)
    return np.stack(chunks), np.stack(masks), np.asarray(chunk_types, dtype=np.int64)
