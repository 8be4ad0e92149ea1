"""No input at or before the current step depends on anything after it (issue 9, point 1).

For each source the future of a recording is perturbed (positions and the source's own velocities of
every frame after the current step) and the sample is cut again: the history arrays must not change,
while the future arrays do (so the check can fail). The old central difference, which put the first
future position into the current step's velocity, fails the same check (tested too).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irpred.data.config import SceneConfig
from irpred.data.deepaccident import ScenarioRef, load_scenario
from irpred.data.highway import HighwayConfig, causal_velocity, generate_episode, make_env
from irpred.data.recording import Recording
from irpred.data.sampling import anchor_indices, recording_to_scenes, scene_at

import test_deepaccident as da

HISTORY_FIELDS = ("history", "history_mask", "agent_type", "agent_mask", "agent_id", "map_polylines",
                  "map_mask", "map_type")


def _central_difference(xy: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
    """The former (leaking) velocity: central differences inside runs of valid frames."""
    v = np.zeros_like(xy)
    for i in np.flatnonzero(valid):
        lo = i - 1 if i > 0 and valid[i - 1] else i
        hi = i + 1 if i + 1 < len(valid) and valid[i + 1] else i
        if hi > lo:
            v[i] = (xy[hi] - xy[lo]) / ((hi - lo) * dt)
    return v


def _same_history(a: object, b: object) -> None:
    for name in HISTORY_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(scope="module")
def highway_recording() -> tuple[Recording, np.ndarray, SceneConfig]:
    """One recorded intersection episode and the simulator's raw states (before velocities)."""
    scfg = SceneConfig()
    hcfg = HighwayConfig(seed=11)
    env = make_env(hcfg, scfg)
    raw: list[np.ndarray] = []
    import irpred.data.highway as highway

    original = highway.causal_velocity

    def keep_raw(states: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
        raw.append(states.copy())
        return original(states, valid, dt)

    highway.causal_velocity = keep_raw  # record what the recorder differentiates
    try:
        rec, _ = generate_episode(env, 0, hcfg, scfg)
    finally:
        highway.causal_velocity = original
    return rec, np.stack(raw), scfg


def _perturbed(rec: Recording, raw: np.ndarray, t: int, velocity) -> Recording:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    states = raw.copy()
    states[:, t + 1:, :2] += rng.normal(0.0, 2.0, size=states[:, t + 1:, :2].shape)
    states[:, t + 1:, 3:5] += rng.normal(0.0, 2.0, size=states[:, t + 1:, 3:5].shape)
    for i in range(len(states)):
        states[i, :, 3:5] = velocity(states[i], rec.valid[i], rec.dt)
    out = Recording(**{**rec.__dict__, "states": states})
    return out


def test_highway_history_does_not_see_the_future(highway_recording) -> None:  # type: ignore[no-untyped-def]
    rec, raw, scfg = highway_recording
    anchors = anchor_indices(rec, scfg)
    assert len(anchors) >= 3
    for t in anchors[1:-1:3]:
        clean = scene_at(_perturbed(rec, raw, len(rec.frames), causal_velocity), t, scfg)
        np.testing.assert_allclose(clean.history, scene_at(rec, t, scfg).history)  # same pipeline
        moved = scene_at(_perturbed(rec, raw, t, causal_velocity), t, scfg)
        _same_history(clean, moved)
        assert not np.allclose(clean.future[clean.future_mask], moved.future[moved.future_mask])


def test_the_check_catches_a_central_difference(highway_recording) -> None:  # type: ignore[no-untyped-def]
    rec, raw, scfg = highway_recording

    def central(states: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
        return _central_difference(states[:, :2], valid, dt)

    t = anchor_indices(rec, scfg)[1]
    a = scene_at(_perturbed(rec, raw, len(rec.frames), central), t, scfg)
    b = scene_at(_perturbed(rec, raw, t, central), t, scfg)
    assert not np.array_equal(a.history, b.history)


@pytest.mark.parametrize("velocity", ["undo_quirk", "backward_difference"])
def test_deepaccident_history_does_not_see_the_future(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      velocity: str) -> None:
    config = SceneConfig()
    ref = ScenarioRef("type1_subtype1_accident", da.SCENARIO)
    da.write_scenario(tmp_path / "clean")
    clean_rec, _ = load_scenario(tmp_path / "clean", ref, config, velocity=velocity)
    cut = 20  # frames after index 20 (time 2.0 s) are changed
    original = da.truth

    def perturbed(t: float):  # type: ignore[no-untyped-def]
        actors = original(t)
        if t > cut * da.DT + 1e-9:
            for actor, (cls, centre, yaw, vel, size) in list(actors.items()):
                bump = np.array([3.0 * np.sin(7 * t), 2.0 * np.cos(5 * t), 0.0])
                actors[actor] = (cls, centre + bump, yaw + 0.3, vel + bump[:2], size)
        return actors

    monkeypatch.setattr(da, "truth", perturbed)
    da.write_scenario(tmp_path / "moved")
    moved_rec, _ = load_scenario(tmp_path / "moved", ref, config, velocity=velocity)
    frame = int(clean_rec.frames[cut])
    clean = {s.meta.frame: s for s in recording_to_scenes(clean_rec, config)}
    moved = {s.meta.frame: s for s in recording_to_scenes(moved_rec, config)}
    checked = [f for f in clean if f <= frame]
    assert checked, "no sample with its current step before the perturbation"
    for f in checked:
        _same_history(clean[f], moved[f])
        assert not np.allclose(clean[f].future[clean[f].future_mask], moved[f].future[moved[f].future_mask])
