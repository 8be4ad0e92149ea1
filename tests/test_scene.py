"""The scene format: constants, transforms (round trip), validation, collate, intentions, config."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irpred.data.config import ConfigError, SceneConfig
from irpred.data.intention import ACCELERATE, CONSTANT, DECELERATE, LEFT, RIGHT, STRAIGHT, label_intentions
from irpred.data.recording import Recording
from irpred.data.sampling import anchor_indices, recording_to_scenes
from irpred.scene import (
    AGENT_TYPES,
    LATERAL,
    LONGITUDINAL,
    UNLABELLED,
    Scene,
    SceneError,
    SceneMeta,
    collate_scenes,
    frame_to_world,
    world_to_frame,
    wrap_angle,
)


def test_agent_types_are_the_rust_cores() -> None:
    import irpred

    assert AGENT_TYPES is irpred.AGENT_TYPES  # one definition, the core's
    assert tuple(irpred.risk._riskcore.AGENT_TYPES) == AGENT_TYPES


def test_class_names() -> None:
    assert LATERAL == ("left", "straight", "right")
    assert LONGITUDINAL == ("accelerate", "constant", "decelerate")


@settings(max_examples=50, deadline=None)
@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-10, 10),
       st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500), st.floats(-10, 10)), min_size=1, max_size=8))
def test_world_frame_round_trip(ox: float, oy: float, oyaw: float, pts: list[tuple[float, float, float]]) -> None:
    origin = np.array([ox, oy, oyaw])
    xy = np.array([p[:2] for p in pts])
    yaw = np.array([p[2] for p in pts])
    local, local_yaw = world_to_frame(origin, xy, yaw)
    back, back_yaw = frame_to_world(origin, local, local_yaw)
    np.testing.assert_allclose(back, xy, atol=1e-6)
    np.testing.assert_allclose(wrap_angle(back_yaw - yaw), 0.0, atol=1e-9)


def test_frame_convention_forward_is_x_left_is_y() -> None:
    origin = np.array([10.0, 5.0, math.pi / 2])  # AV at (10, 5) heading north
    local, _ = world_to_frame(origin, np.array([[10.0, 8.0], [7.0, 5.0]]))
    np.testing.assert_allclose(local, [[3.0, 0.0], [0.0, 3.0]], atol=1e-12)  # ahead, to the left


def _straight_recording(frames: int = 80, crash_at: int = -1) -> Recording:
    t = np.arange(frames) * 0.1
    states = np.zeros((2, frames, 7))
    states[0, :, 0] = 100.0 + 10.0 * t  # AV drives east at 10 m/s
    states[0, :, 1] = -50.0
    states[0, :, 3] = 10.0
    states[1, :, 0] = 130.0
    states[1, :, 1] = -50.0 + 3.0 * t  # a car going north at 3 m/s
    states[1, :, 2] = math.pi / 2
    states[1, :, 4] = 3.0
    states[:, :, 5:] = (4.5, 2.0)
    crash = np.array([crash_at, -1])
    return Recording(source="test", scenario_id="s", group="s", dt=0.1, frames=np.arange(frames) + 1,
                     states=states, valid=np.ones((2, frames), bool), agent_type=np.array([0, 0]),
                     agent_id=np.array([7, 9]), av_index=0, lateral_source=np.full((2, frames), -1),
                     crash_frame=crash)


def test_sampling_anchors_and_scene_round_trip() -> None:
    config = SceneConfig()
    rec = _straight_recording()
    anchors = anchor_indices(rec, config)
    last = 79
    assert anchors and all((last - a) % config.stride_steps == 0 for a in anchors)
    assert anchors[0] >= config.history_steps - 1 and anchors[-1] <= last - config.min_future_steps
    scenes = recording_to_scenes(rec, config)
    assert len(scenes) == len(anchors)
    scene = scenes[0]
    assert scene.history.shape == (2, 20, 7) and scene.future.shape == (2, 50, 5)
    np.testing.assert_allclose(scene.history[0, -1, :3], 0.0, atol=1e-5)  # the AV frame
    # every valid future point goes back to the recording's world position
    t = anchors[0]
    world, world_yaw = scene.to_world(scene.future[1, :, :2], scene.future[1, :, 2])
    valid = scene.future_mask[1]
    np.testing.assert_allclose(world[valid], rec.states[1, t + 1:t + 1 + valid.sum(), :2], atol=1e-4)
    np.testing.assert_allclose(wrap_angle(world_yaw[valid] - math.pi / 2), 0.0, atol=1e-5)
    np.testing.assert_allclose(scene.vectors_to_world(scene.future[1, valid, 3:5]), [[0.0, 3.0]] * valid.sum(),
                               atol=1e-4)
    assert scene.agent_id.tolist() == [7, 9]
    assert not any(s.meta.accident for s in scenes)


def test_accident_window() -> None:
    config = SceneConfig()
    scenes = recording_to_scenes(_straight_recording(crash_at=60), config)
    accident = [s for s in scenes if s.meta.accident]
    frames = sorted(s.meta.frame - 1 for s in accident)  # frame numbers are 1-based here
    assert frames and all(0 < 60 - f <= 20 for f in frames)
    assert all(s.meta.collision_ids == (7,) for s in accident)
    assert accident[0].meta.collision_time == pytest.approx((60 - frames[0]) * 0.1)
    assert max(s.meta.frame - 1 for s in scenes) < 60  # no sample after the AV's own crash
    later = recording_to_scenes(_straight_recording(crash_at=60), SceneConfig(samples_after_av_crash=True))
    assert max(s.meta.frame - 1 for s in later) > 60


def _future_from(yaw_rate: float, accel: float, speed: float = 8.0, steps: int = 50) -> tuple[np.ndarray, np.ndarray]:
    dt = 0.1
    state = np.array([0.0, 0.0, 0.0, speed, 0.0])
    current = state.copy()
    out = []
    x = y = yaw = 0.0
    v = speed
    for _ in range(steps):
        yaw += yaw_rate * dt
        v = max(v + accel * dt, 0.0)
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        out.append([x, y, yaw, v * math.cos(yaw), v * math.sin(yaw)])
    return current, np.array(out)


@pytest.mark.parametrize(("yaw_rate", "accel", "expected"), [
    (0.4, 0.0, (LEFT, CONSTANT)), (-0.4, 0.0, (RIGHT, CONSTANT)), (0.0, 1.0, (STRAIGHT, ACCELERATE)),
    (0.0, -1.0, (STRAIGHT, DECELERATE)), (0.05, 0.2, (STRAIGHT, CONSTANT)),
])
def test_intention_rule(yaw_rate: float, accel: float, expected: tuple[int, int]) -> None:
    current, future = _future_from(yaw_rate, accel)
    labels = label_intentions(current[None], future[None], np.ones((1, 50), bool), SceneConfig())
    assert tuple(labels[0]) == expected


def test_intention_stationary_and_short() -> None:
    config = SceneConfig()
    current, future = _future_from(3.0, 0.0, speed=0.2)  # spinning in place: heading noise of a parked car
    assert label_intentions(current[None], future[None], np.ones((1, 50), bool), config)[0, 0] == STRAIGHT
    mask = np.zeros((1, 50), bool)
    mask[0, :config.min_label_steps - 1] = True
    assert (label_intentions(current[None], future[None], mask, config) == UNLABELLED).all()


def test_intention_thresholds_come_from_config() -> None:
    current, future = _future_from(0.4, 0.0)  # 2 rad over 5 s
    config = SceneConfig(lateral_yaw_threshold=2.5)
    assert label_intentions(current[None], future[None], np.ones((1, 50), bool), config)[0, 0] == STRAIGHT


def test_validate_rejects_broken_scenes() -> None:
    scene = recording_to_scenes(_straight_recording(), SceneConfig())[0]
    scene.validate()
    bad = Scene(**{**scene.__dict__, "history": scene.history.astype(np.float64)})
    with pytest.raises(SceneError, match="history must have dtype float32"):
        bad.validate()
    mask = scene.agent_mask.copy()
    mask[1] = False
    with pytest.raises(SceneError, match="agent_mask is False"):
        Scene(**{**scene.__dict__, "agent_mask": mask}).validate()
    intention = scene.intention.copy()
    intention[0, 0] = 3
    with pytest.raises(SceneError, match="intention"):
        Scene(**{**scene.__dict__, "intention": intention}).validate()


def test_given_fields_are_kept_and_checked_not_replaced() -> None:
    # Regression (session 32): a given agent_id / intention_rule / intention_source of the wrong length
    # was replaced in __post_init__ (ids renumbered 0..N-1, the rule labels a copy of intention) and
    # validate() passed; intention_rule's codes were never checked (confusion() failed later); a scene
    # with H = 0 was an IndexError
    scene = recording_to_scenes(_straight_recording(), SceneConfig())[0]
    fields = dict(scene.__dict__)
    with pytest.raises(SceneError, match=r"agent_id must have shape \(2,\)"):
        Scene(**{**fields, "agent_id": np.array([7], np.int64)}).validate()
    with pytest.raises(SceneError, match=r"intention_rule must have shape \(2, 2\)"):
        Scene(**{**fields, "intention_rule": np.zeros((1, 2), np.int64)}).validate()
    kept = Scene(**{**fields, "agent_id": np.array([7, 9], np.int64)})
    assert kept.agent_id.tolist() == [7, 9]
    defaults = Scene(**{k: v for k, v in fields.items() if k not in ("agent_id", "intention_rule", "intention_source")})
    assert defaults.agent_id.tolist() == [0, 1] and defaults.intention_rule.tolist() == scene.intention.tolist()
    rule = scene.intention_rule.copy()
    rule[1, 0] = 7
    with pytest.raises(SceneError, match=r"intention_rule\[:, 0\] codes must lie in \[-1, 3\)"):
        Scene(**{**fields, "intention_rule": rule}).validate()
    empty = {**fields, "history": scene.history[:, :0], "history_mask": scene.history_mask[:, :0]}
    with pytest.raises(SceneError, match="history must have at least one step"):
        Scene(**empty).validate()


def test_collate_names_the_scene_and_field_that_do_not_stack() -> None:
    # Regression (session 32): numpy's "all input arrays must have the same shape" named neither, and a
    # float64 history went into the batch as torch.float64
    config = SceneConfig()
    a = recording_to_scenes(_straight_recording(), config)[0]
    short = Scene(**{**a.__dict__, "future": a.future[:, :10], "future_mask": a.future_mask[:, :10]})
    with pytest.raises(SceneError, match=r"collate_scenes: scenes\[1\].future has shape \(2, 10, 5\), which does "
                                         r"not stack with scenes\[0\]'s \(2, 50, 5\)"):
        collate_scenes([a, short])
    wide = Scene(**{**a.__dict__, "history": a.history.astype(np.float64)})
    with pytest.raises(SceneError, match=r"collate_scenes: scenes\[1\].history must be a float32 array, got float64"):
        collate_scenes([a, wide])


def test_collate_pads_with_masks() -> None:
    config = SceneConfig()
    a = recording_to_scenes(_straight_recording(), config)[0]
    one = _straight_recording()
    one.states, one.valid = one.states[:1], one.valid[:1]
    one.agent_type, one.agent_id = one.agent_type[:1], one.agent_id[:1]
    one.lateral_source, one.crash_frame = one.lateral_source[:1], one.crash_frame[:1]
    b = recording_to_scenes(one, config)[0]
    batch = collate_scenes([a, b])
    assert batch["history"].shape == (2, 2, 20, 7)
    assert batch["agent_mask"].tolist() == [[True, True], [True, False]]
    assert not batch["history_mask"][1, 1].any() and batch["intention"][1, 1].tolist() == [-1, -1]
    assert batch["map_polylines"].shape == (2, 1, 20, 3) and not batch["map_mask"].any()  # P padded to 1
    assert batch["origin"].dtype.is_floating_point and batch["accident_folder"].tolist() == [-1, -1]
    expected = {"history", "history_mask", "future", "future_mask", "agent_type", "agent_mask", "intention",
                "map_polylines", "map_type", "map_mask", "origin"}
    assert expected <= set(batch)


def test_config_json_is_read_as_every_other_config_file(tmp_path: Path) -> None:
    """Regression (session 33): the README says every configuration file, `irpred data --config`
    included, is read by read_config_file (JSON for .json), but SceneConfig.load refused a .json file
    ("scene config must be .yaml, .yml or .toml")."""
    (tmp_path / "a.json").write_text('{"scene": {"history_steps": 10, "max_agents": 16}}')
    cfg = SceneConfig.load(tmp_path / "a.json")
    assert (cfg.history_steps, cfg.max_agents) == (10, 16)
    (tmp_path / "b.json").write_text('{"histroy_steps": 10}')
    with pytest.raises(ConfigError, match=r"b\.json: unknown scene config key\(s\) \['histroy_steps'\]"):
        SceneConfig.load(tmp_path / "b.json")
    (tmp_path / "c.cfg").write_text("history_steps: 10\n")
    with pytest.raises(ConfigError, match=r"must be \.yaml, \.yml, \.toml or \.json, got '\.cfg'"):
        SceneConfig.load(tmp_path / "c.cfg")


def test_meta_json_round_trip() -> None:
    meta = SceneMeta(source="x", scenario_id="a/b", frame=3, accident=True, accident_folder=False,
                     collision_ids=(1, 2), collision_time=0.5, split="val")
    assert SceneMeta.from_json(meta.to_json()) == meta


def test_config_yaml_toml_and_errors(tmp_path: Path) -> None:
    (tmp_path / "a.yaml").write_text("scene:\n  history_steps: 10\n  dt: 0.1\n")
    assert SceneConfig.load(tmp_path / "a.yaml").history_steps == 10
    (tmp_path / "b.toml").write_text("future_steps = 30\nmax_agents = 8\n")
    cfg = SceneConfig.load(tmp_path / "b.toml")
    assert (cfg.future_steps, cfg.max_agents, cfg.history_steps) == (30, 8, 20)
    (tmp_path / "c.yaml").write_text("histroy_steps: 10\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: unknown scene config key\(s\) \['histroy_steps'\]"):
        SceneConfig.load(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("sample_stride_s: 0.25\n")
    with pytest.raises(ConfigError, match="whole multiple of dt"):
        SceneConfig.load(tmp_path / "d.yaml")
    with pytest.raises(ConfigError, match=r"max_agents must be an integer in \[1, 100000\]"):
        SceneConfig(max_agents=0)


def test_scene_at_checks_its_frame_index() -> None:
    # Regression (session 32): t = -1 wrapped to the last frame, t = F was a bare IndexError, and at a
    # frame where the AV is not valid another agent took slot 0
    from irpred.data.sampling import scene_at

    rec = _straight_recording()
    frames = rec.valid.shape[1]
    for t in (-1, frames, 2.0):
        with pytest.raises(ValueError, match=rf"t must be a frame index in \[0, {frames}\)"):
            scene_at(rec, t, SceneConfig())  # type: ignore[arg-type]
    rec.valid[rec.av_index, 30] = False
    with pytest.raises(ValueError, match="the AV .* is not valid at frame index 30"):
        scene_at(rec, 30, SceneConfig())


def test_polyline_helpers_check_their_arguments() -> None:
    # Regression (session 32): points_per_chunk 1 or 0 looped forever; spacing 0 was an OverflowError,
    # NaN a conversion error, a negative one accepted
    from irpred.data.recording import chunk_polylines, resample_polyline

    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    for bad in (0, 1, 2.5):
        with pytest.raises(ValueError, match="points_per_chunk must be an integer >= 2"):
            chunk_polylines([resample_polyline(line, 1.0)], [0], bad)  # type: ignore[arg-type]
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="spacing must be finite and > 0"):
            resample_polyline(line, bad)
    assert chunk_polylines([resample_polyline(line, 1.0)], [0], 2)[0].shape == (10, 2, 3)


def test_fields_that_are_not_arrays_are_refused_by_name_session_38() -> None:
    # Regression (session 38): Scene(history=<a list>) failed in __post_init__ with "'list' object has no
    # attribute 'shape'", and meta=<a dict> in validate() with "'dict' object has no attribute 'scenario_id'"
    scene = recording_to_scenes(_straight_recording(), SceneConfig())[0]
    fields = dict(scene.__dict__)
    with pytest.raises(SceneError, match=r"Scene: history must be a numpy array \(float32\), got list"):
        Scene(**{**fields, "history": scene.history.tolist()})
    with pytest.raises(SceneError, match=r"Scene: agent_mask must be a numpy array \(bool\), got tuple"):
        Scene(**{**fields, "agent_mask": tuple(scene.agent_mask)})
    with pytest.raises(SceneError, match="Scene: meta must be a SceneMeta, got dict"):
        Scene(**{**fields, "meta": {"source": "test"}})
