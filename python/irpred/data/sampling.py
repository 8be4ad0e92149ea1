"""Cut a :class:`~irpred.data.recording.Recording` into :class:`~irpred.scene.Scene` samples.

Anchors (current steps) fall every ``sample_stride_s``, aligned to the AV's last frame as
DeepAccident's keyframes are (``(last - t) % stride == 0``). A sample needs the AV valid over its
whole history and at least ``min_future_steps`` of future, and (unless ``samples_after_av_crash``) a
current step before the AV's own crash. Agents valid at the current step are kept,
nearest to the AV first, up to ``max_agents``; map chunks within ``map_radius``, nearest first, up to
``max_polylines``. An accident sample is one whose window ends within ``accident_window_s`` before a
crash of the AV or of any agent in the scene (spec section 2).
"""

from __future__ import annotations

import numpy as np

from irpred.data.config import SceneConfig
from irpred.data.intention import label_intentions
from irpred.data.recording import Recording
from irpred.scene import UNLABELLED, Scene, SceneMeta, rotation, world_to_frame


def anchor_indices(recording: Recording, config: SceneConfig) -> list[int]:
    """Frame indices of the current steps that make valid samples."""
    av_valid = recording.valid[recording.av_index]
    if not av_valid.any():
        return []
    last = int(np.flatnonzero(av_valid)[-1])
    av_crash = int(recording.crash_frame[recording.av_index])
    latest = last if av_crash < 0 or config.samples_after_av_crash else av_crash - 1
    h = config.history_steps
    stride = config.stride_steps
    first = last - -(-config.min_future_steps // stride) * stride  # keeps (last - t) % stride == 0
    anchors = []
    for t in range(first, h - 2, -stride):
        history_ok = av_valid[t - h + 1:t + 1].all()
        future_ok = av_valid[t + 1:t + 1 + config.future_steps].sum() >= config.min_future_steps
        if history_ok and future_ok and t <= latest:
            anchors.append(t)
    return sorted(anchors)


def _window(array: np.ndarray, start: int, stop: int, fill: float | bool) -> np.ndarray:
    """array[:, start:stop] with out-of-range frames filled (axis 1 is time)."""
    f = array.shape[1]
    out = np.full((array.shape[0], stop - start, *array.shape[2:]), fill, dtype=array.dtype)
    lo, hi = max(start, 0), min(stop, f)
    if hi > lo:
        out[:, lo - start:hi - start] = array[:, lo:hi]
    return out


def to_frame(origin: np.ndarray, states: np.ndarray) -> np.ndarray:
    """World states (..., >=5: x, y, yaw, vx, vy, ...) into the frame posed at ``origin``."""
    out = states.copy()
    xy, yaw = world_to_frame(origin, states[..., :2], states[..., 2])
    out[..., :2] = xy
    out[..., 2] = yaw
    out[..., 3:5] = states[..., 3:5] @ rotation(float(origin[2]))
    return out


def scene_at(recording: Recording, t: int, config: SceneConfig) -> Scene:
    """The sample whose current step is frame index ``t``."""
    rec, h, T = recording, config.history_steps, config.future_steps
    av = rec.av_index
    # t = -1 wrapped to the last frame, t = F was a bare IndexError, and where the AV is not valid at t
    # another agent took slot 0 with the scene still passing validate() (session 32)
    frames = rec.valid.shape[1]
    if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or not 0 <= t < frames:
        raise ValueError(f"scene_at: t must be a frame index in [0, {frames}), got {t!r}")
    if not rec.valid[av, t]:
        raise ValueError(f"scene_at: the AV (track {av}) is not valid at frame index {t}")
    origin = rec.states[av, t, :3].copy()

    present = np.flatnonzero(rec.valid[:, t])
    dist = np.hypot(*(rec.states[present, t, :2] - origin[:2]).T)
    dist[present == av] = -1.0  # the AV is always slot 0
    chosen = present[np.argsort(dist, kind="stable")][:config.max_agents]

    hist = to_frame(origin, _window(rec.states[chosen], t - h + 1, t + 1, 0.0))
    hist_mask = _window(rec.valid[chosen], t - h + 1, t + 1, False)
    fut = to_frame(origin, _window(rec.states[chosen], t + 1, t + 1 + T, 0.0))[..., :5]
    fut_mask = _window(rec.valid[chosen], t + 1, t + 1 + T, False)
    hist[~hist_mask] = 0.0
    fut[~fut_mask] = 0.0

    rule = label_intentions(hist[:, -1, :5], fut, fut_mask, config)
    source = rec.lateral_source[chosen, t]
    has_source = (source >= 0) & (rule[:, 0] != UNLABELLED)
    intention = rule.copy()
    intention[has_source, 0] = source[has_source]

    # accident: a crash of any scene agent within (t, t + window]
    crash = rec.crash_frame[chosen]
    ahead = crash - t
    soon = (crash >= 0) & (ahead > 0) & (ahead <= config.accident_window_steps)
    future_crash = (crash >= 0) & (ahead > 0)
    collision_time = float(ahead[future_crash].min() * rec.dt) if future_crash.any() else None

    polylines, poly_mask, poly_type = _select_map(rec, origin, config)

    meta = SceneMeta(
        source=rec.source, scenario_id=rec.scenario_id, frame=int(rec.frames[t]), accident=bool(soon.any()),
        accident_folder=rec.accident_folder,
        collision_ids=tuple(int(i) for i in rec.agent_id[chosen][soon]),
        collision_time=collision_time, split=rec.split, group=rec.group,
    )
    return Scene(
        history=hist.astype(np.float32), history_mask=hist_mask, future=fut.astype(np.float32),
        future_mask=fut_mask, agent_type=rec.agent_type[chosen].astype(np.int64),
        agent_mask=np.ones(len(chosen), dtype=np.bool_), intention=intention, map_polylines=polylines,
        map_type=poly_type, map_mask=poly_mask, origin=origin.astype(np.float64), meta=meta,
        agent_id=rec.agent_id[chosen].astype(np.int64), intention_rule=rule, intention_source=has_source,
    )


def _select_map(rec: Recording, origin: np.ndarray, config: SceneConfig
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = config.points_per_polyline
    if rec.map_chunks.shape[0] == 0:
        return np.zeros((0, s, 3), np.float32), np.zeros((0, s), np.bool_), np.zeros(0, np.int64)
    if rec.map_chunks.shape[1] != s:
        raise ValueError(f"recording {rec.scenario_id}: map chunks have {rec.map_chunks.shape[1]} points, "
                         f"config.points_per_polyline is {s}")
    d = np.hypot(rec.map_chunks[..., 0] - origin[0], rec.map_chunks[..., 1] - origin[1])
    d = np.where(rec.map_chunk_mask, d, np.inf).min(axis=1)
    near = np.flatnonzero(d <= config.map_radius)
    near = near[np.argsort(d[near], kind="stable")][:config.max_polylines]
    chunks = rec.map_chunks[near]
    xy, yaw = world_to_frame(origin, chunks[..., :2], chunks[..., 2])
    assert yaw is not None
    local = np.concatenate([xy, yaw[..., None]], axis=-1)
    mask = rec.map_chunk_mask[near]
    local[~mask] = 0.0
    return local.astype(np.float32), mask.copy(), rec.map_chunk_type[near].astype(np.int64)


def recording_to_scenes(recording: Recording, config: SceneConfig) -> list[Scene]:
    """Every sample of a recording, validated."""
    recording.check()
    scenes = [scene_at(recording, t, config) for t in anchor_indices(recording, config)]
    for scene in scenes:
        scene.validate()
    return scenes
