"""Input checks of the data layer and the metrics (session 37 review): each test pins one defect the
review found, named after it; the figures of valid inputs are unchanged by the checks."""

from __future__ import annotations

import json
import math
import pickle
from collections.abc import Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import torch

import irpred.data.cache as cache_module
from irpred.data.cache import CachePlan, build_cache, load_records, read_index, shard_path
from irpred.data.config import SceneConfig, SceneConfigError
from irpred.data.convert import convert_deepaccident
from irpred.data.deepaccident import DeepAccidentFormatError, ScenarioRef, load_scenario
from irpred.data.intention import LEFT, STRAIGHT
from irpred.evaluation.records import EvaluationRecords
from irpred.scene import Scene, SceneError
from irpred.training.metrics import TrajectoryMetrics
from irpred.training.synthetic import SyntheticScenes

from test_deepaccident import DT, EGO_ID, FRAMES, OTHER_ID, PED_ID, SCENARIO, _label_line, _pose, truth, write_scenario

ACCIDENT = "type1_subtype1_accident"

# ----------------------------------------------------------------------------------- DeepAccident


def test_deepaccident_refuses_a_scene_dt_other_than_its_10_hz_frames(tmp_path: Path) -> None:
    # Regression (session 37): the frames were labelled at SceneConfig.dt as they came, so dt=0.2 halved
    # every speed and doubled every time; convert with --skip-bad would have skipped every scenario
    write_scenario(tmp_path)
    ref = ScenarioRef(ACCIDENT, SCENARIO)
    slow = SceneConfig(dt=0.2, sample_stride_s=0.4)
    with pytest.raises(SceneConfigError, match=r"SceneConfig\.dt must be 0\.1 for DeepAccident .*got dt=0\.2"):
        load_scenario(tmp_path, ref, slow)
    out = tmp_path / "cache"
    with pytest.raises(SceneConfigError, match=r"SceneConfig\.dt must be 0\.1"):
        convert_deepaccident(tmp_path, out, slow, skip_bad=True, progress=False)
    assert not out.exists()  # refused before anything was written
    rounded = 0.7 - 0.6  # 0.09999999999999998: 0.1 within float rounding
    rec, _ = load_scenario(tmp_path, ref, SceneConfig(dt=rounded))
    assert rec.dt == rounded


def _write_other_vehicle(root: Path) -> None:
    """Labels and calib of the other_vehicle agent (actor OTHER_ID, its own row id -100), as DeepAccident
    writes them."""
    base = root / ACCIDENT
    for kind in ("label", "calib"):
        (base / "other_vehicle" / kind / SCENARIO).mkdir(parents=True, exist_ok=True)
    for k in range(1, FRAMES + 1):
        actors = truth((k - 1) * DT)
        _, centre, yaw, vel, _ = actors[OTHER_ID]
        e2w, l2e = _pose(centre[0], centre[1], 0.0, yaw), _pose(0.0, 0.0, 1.942, 0.0)
        lines = [f"{vel[0]:.6f} {vel[1]:.6f}"]
        for actor, (cls, c, y, v, size) in actors.items():
            lines.append(_label_line(cls, e2w @ l2e, c, y, v, size, -100 if actor == OTHER_ID else actor))
        stem = f"{SCENARIO}_{k:03d}"
        (base / "other_vehicle" / "label" / SCENARIO / f"{stem}.txt").write_text("\n".join(lines) + "\n")
        (base / "other_vehicle" / "calib" / SCENARIO / f"{stem}.pkl").write_bytes(
            pickle.dumps({"ego_to_world": e2w, "lidar_to_ego": l2e}, protocol=4))


def _set_agent_ids(root: Path, ids: str | None) -> None:
    meta = root / ACCIDENT / "meta" / f"{SCENARIO}.txt"
    lines = [line for line in meta.read_text().splitlines() if not line.strip().startswith("agents id")]
    if ids is not None:
        lines.insert(2, f" agents id: {ids}")
    meta.write_text("\n".join(lines) + "\n")


def test_deepaccident_meta_id_minus_one_for_a_labelled_recording_agent_is_refused(tmp_path: Path) -> None:
    # Regression (session 37): a -1 in 'agents id' for an agent with labels gave its own rows a stand-in
    # id, so the vehicle was two tracks (its own rows and the other agents' view under its actor id); for
    # the ego_vehicle, a phantom agent on the AV
    write_scenario(tmp_path)
    _write_other_vehicle(tmp_path)
    ref = ScenarioRef(ACCIDENT, SCENARIO)
    rec, _ = load_scenario(tmp_path, ref, SceneConfig())  # every labelled agent has its id: one track each
    ids = rec.agent_id.tolist()
    assert ids[0] == EGO_ID and sorted(ids) == sorted([EGO_ID, OTHER_ID, PED_ID])
    assert rec.lateral_source[ids.index(OTHER_ID), 0] == STRAIGHT and rec.lateral_source[0, 0] == LEFT
    meta = f"meta/{SCENARIO}.txt"
    for given, agent in ((f"{EGO_ID} -1 -1 -1", "other_vehicle"), (f"-1 -1 {OTHER_ID} -1", "ego_vehicle")):
        _set_agent_ids(tmp_path, given)
        with pytest.raises(DeepAccidentFormatError, match=rf"{meta}:3: 'agents id' gives {agent} -1 \(untracked\), "
                                                          r"but its labels hold its own rows \(id -100\)"):
            load_scenario(tmp_path, ref, SceneConfig())
    _set_agent_ids(tmp_path, None)
    with pytest.raises(DeepAccidentFormatError, match=r"gives ego_vehicle no id \(no 'agents id' line\)"):
        load_scenario(tmp_path, ref, SceneConfig())


# ----------------------------------------------------------------------------------- SceneConfig


def test_sceneconfig_samples_after_av_crash_must_be_a_bool(tmp_path: Path) -> None:
    # Regression (session 37): "false" (a truthy string), 2, None or 0.0 were accepted and read by truth value
    for bad in ("false", 2, 1, None, 0.0):
        with pytest.raises(SceneConfigError, match=r"samples_after_av_crash must be true or false \(a bool\), "
                                                   rf"got {bad!r}"):
            SceneConfig(samples_after_av_crash=bad)  # type: ignore[arg-type]
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"samples_after_av_crash": "false"}))
    with pytest.raises(SceneConfigError, match=r"scene\.json: SceneConfig\.samples_after_av_crash"):
        SceneConfig.load(path)
    path.write_text(json.dumps({"samples_after_av_crash": True}))
    assert SceneConfig.load(path).samples_after_av_crash is True
    assert SceneConfig().samples_after_av_crash is False


def test_session_39_sceneconfig_refuses_scene_keys_beside_a_scene_table(tmp_path: Path) -> None:
    """Session 39: a scene field next to a ``scene`` table (``history_steps: 10`` beside ``scene: {max_agents:
    8}``) was dropped without a word (history_steps stayed 20); it is refused naming the key, while other
    sections beside the table are still allowed."""
    path = tmp_path / "scene.json"
    path.write_text(json.dumps({"history_steps": 10, "scene": {"max_agents": 8}}))
    with pytest.raises(SceneConfigError, match=r"scene\.json: scene config key\(s\) \['history_steps'\] beside the "
                                               r"'scene' table would be ignored"):
        SceneConfig.load(path)
    path.write_text(json.dumps({"model": {"hidden_dim": 8}, "scene": {"max_agents": 8, "history_steps": 10}}))
    loaded = SceneConfig.load(path)
    assert (loaded.max_agents, loaded.history_steps) == (8, 10)


# ----------------------------------------------------------------------------------- Scene.validate


def _scene() -> Scene:
    return SyntheticScenes(1, seed=3, num_agents=4, num_polylines=3, polyline_points=20)[0]


def _with(scene: Scene, **fields: Any) -> Scene:
    return Scene(**{**scene.__dict__, **fields})


def test_scene_validate_refuses_a_map_with_zero_points_per_polyline() -> None:
    # Regression (session 37): S = 0 passed validate and predict failed with torch's bare IndexError
    # ("max(): Expected reduction dim 2 to have non-zero size"); collate pads P up to 1, so P = 0 too
    scene = _scene()
    scene.validate()
    for p in (0, scene.num_polylines):
        bad = _with(scene, map_polylines=np.zeros((p, 0, 3), np.float32), map_type=np.zeros(p, np.int64),
                    map_mask=np.zeros((p, 0), np.bool_))
        with pytest.raises(SceneError, match=r"map_polylines must have at least one point per polyline \(S >= 1\), "
                                             rf"got shape \({p}, 0, 3\)"):
            bad.validate()
    # no map (P = 0 with S points, as the sampler writes it) and one-point polylines stay valid
    _with(scene, map_polylines=np.zeros((0, 20, 3), np.float32), map_type=np.zeros(0, np.int64),
          map_mask=np.zeros((0, 20), np.bool_)).validate()
    _with(scene, map_polylines=scene.map_polylines[:, :1].copy(), map_mask=scene.map_mask[:, :1].copy()).validate()


def test_scene_validate_refuses_non_positive_agent_length_or_width_at_valid_steps() -> None:
    # Regression (session 37): a negative length passed validate and predict
    scene = _scene()
    assert scene.history_mask[2, 7]
    for axis, name, value in ((5, "length", -4.0), (6, "width", 0.0)):
        history = scene.history.copy()
        history[2, 7, axis] = value
        with pytest.raises(SceneError, match=rf"history\[2, 7, {axis}\] \({name} of agent 2 at history step 7\) "
                                             rf"must be > 0 where history_mask is True, got {value:g}"):
            _with(scene, history=history).validate()
        mask = scene.history_mask.copy()
        mask[2, 7] = False
        _with(scene, history=history, history_mask=mask).validate()  # a masked step may hold anything


def test_scene_validate_refuses_an_av_away_from_the_frames_origin() -> None:
    # Regression (session 37): a scene written in world coordinates (the AV at x = 40) validated, and the
    # planner planned from (0, 0), taking the AV's pose from scene.origin
    scene = _scene()
    scene.validate()
    for column, value in ((0, 40.0), (1, -0.01), (2, 0.2)):
        history = scene.history.copy()
        history[0, -1, column] = value
        with pytest.raises(SceneError, match=r"history\[0, -1, :3\] \(the AV's current x, y, yaw\) must be 0, 0, 0"):
            _with(scene, history=history).validate()
    history = scene.history.copy()
    history[0, -1, 2] = 2 * np.pi  # the same heading
    _with(scene, history=history).validate()


# ----------------------------------------------------------------------------------- metrics

B, N, K, T = 2, 3, 2, 50


def _inputs() -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(5)
    a = torch.randn(B, N, K, T, 2, 2, generator=gen) * 0.5
    fmask = torch.ones(B, N, T, dtype=torch.bool)
    fmask[0, 0, 40:] = False
    return {"means": torch.randn(B, N, K, T, 2, generator=gen), "probs": torch.tensor([[0.7, 0.3], [0.2, 0.8]]),
            "future": torch.randn(B, N, T, 5, generator=gen), "fmask": fmask,
            "valid": torch.tensor([[True, True, False], [True, False, False]]),
            "cov": a @ a.transpose(-1, -2) + 0.1 * torch.eye(2)}


def _tm(x: dict[str, torch.Tensor]) -> dict[str, float]:
    tm = TrajectoryMetrics()
    tm.update(x["means"], x["probs"], x["future"], x["fmask"], x["valid"], covariances=x["cov"])
    return tm.compute()


def _er(x: dict[str, torch.Tensor]) -> dict[str, Any]:
    pred = SimpleNamespace(means=lambda: x["means"], covariances=lambda: x["cov"], mode_probs=lambda: x["probs"],
                           valid=x["valid"], lateral_logits=None, longitudinal_logits=None)
    batch = {"future": x["future"], "future_mask": x["fmask"], "agent_type": torch.zeros(B, N, dtype=torch.long),
             "accident": torch.zeros(B, dtype=torch.bool), "intention_rule": torch.full((B, N, 2), -1)}
    er = EvaluationRecords()
    er.update(pred, batch)  # type: ignore[arg-type]
    return {k: v.to_dict() for k, v in er.compute(bootstrap=0)["all"].items()}


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    def eq(x: Any, y: Any) -> bool:
        if isinstance(x, dict):
            return x.keys() == y.keys() and all(eq(x[k], y[k]) for k in x)
        return (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)) or x == y
    return eq(a, b)


def _unscored(x: dict[str, torch.Tensor]) -> torch.Tensor:
    """(B, N, T) bool: the slots neither accumulator scores."""
    return ~(x["fmask"] & x["valid"][..., None])


def test_trajectory_metrics_ignore_degenerate_covariances_at_unscored_slots() -> None:
    # Regression (session 37): a zero covariance at an agent that is not predicted (padding) failed the
    # whole update as "singular"; EvaluationRecords gave such slots the identity
    x = _inputs()
    reference = _tm(x)
    off = _unscored(x)[:, :, None, :, None, None].expand(B, N, K, T, 2, 2)
    for fill in (0.0, math.nan):
        degenerate = dict(x, cov=torch.where(off, fill, x["cov"]))
        assert _same(_tm(degenerate), reference)
        assert _same(_er(degenerate), _er(x))
    singular = x["cov"].clone()
    singular[0, 1, :, 3] = 0.0  # scored: agent 1 of scene 0 is predicted and valid at step 3
    with pytest.raises(ValueError, match="a top-mode covariance is singular"):
        _tm(dict(x, cov=singular))


def test_non_finite_predictions_at_scored_slots_are_refused_by_both_accumulators() -> None:
    # Regression (session 37): EvaluationRecords dropped an agent with a NaN mean from ade and counted it as
    # a hit in mr_2m; TrajectoryMetrics gave NaN figures
    x = _inputs()
    means = x["means"].clone()
    means[0, 1, 1, 10, 0] = math.nan  # agent 1 of scene 0, mode 1 (not the top one), step 10: scored
    cov = x["cov"].clone()
    cov[1, 0, 1, 49, 1, 1] = math.inf  # the top mode of scene 1
    probs = x["probs"].clone()
    probs[1, 0] = math.nan
    cases = ((dict(x, means=means), r"means are not finite at a scored slot \(scene 0, agent 1, step 10\)"),
             (dict(x, cov=cov), r"the top mode's covariances are not finite at a scored slot \(scene 1, agent 0, "
                                r"step 49\)"),
             (dict(x, probs=probs), r"mode_probs are not finite for scene 1"))
    for bad, says in cases:
        for run, where in ((_tm, "TrajectoryMetrics.update"), (_er, "EvaluationRecords.update")):
            with pytest.raises(ValueError, match=rf"{where}: {says}"):
                run(bad)
    # where nothing is scored (padding, masked steps, agents not predicted; the covariances of modes other
    # than the top one) anything goes, as before
    off = _unscored(x)
    top = x["probs"].argmax(-1)  # (B,): mode 0 in scene 0, mode 1 in scene 1
    other_mode = (torch.arange(K)[None] != top[:, None]).view(B, 1, K, 1, 1, 1)
    junk = dict(x, means=torch.where(off[:, :, None, :, None], math.nan, x["means"]),
                cov=torch.where(off[:, :, None, :, None, None] | other_mode, math.inf, x["cov"]))
    assert _same(_tm(junk), _tm(x)) and _same(_er(junk), _er(x))


# ----------------------------------------------------------------------------------- the cache


def _empty_shard(items: Sequence[Any], shard_index: int) -> tuple[list[Scene], dict[str, Any]]:
    return [], {}


def _failing_shard(items: Sequence[Any], shard_index: int) -> tuple[list[Scene], dict[str, Any]]:
    raise RuntimeError("builder failed")


def test_rerun_on_a_complete_cache_keeps_it_complete_until_there_is_work(tmp_path: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    # Regression (session 37): a rerun wrote complete: False before hashing the existing shards, so a
    # Ctrl-C there left an intact cache that every reader refused until the command was run again
    plan = CachePlan(source="test", scene_config=SceneConfig().to_dict(), source_config={}, shards=[[0], [1]])
    before = build_cache(tmp_path, plan, _empty_shard, progress=False)

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(cache_module, "read_record", interrupted)
        with pytest.raises(KeyboardInterrupt):
            build_cache(tmp_path, plan, _empty_shard, progress=False)
    assert read_index(tmp_path) == before and len(load_records(tmp_path)) == 2  # left as it was
    index = build_cache(tmp_path, plan, _failing_shard, progress=False)  # nothing pending: the builder never runs
    assert index["complete"] and index["runs"] == 2
    # with a shard to build, the index says incomplete until it is built
    shard_path(tmp_path, 1).unlink()
    with pytest.raises(RuntimeError, match="builder failed"):
        build_cache(tmp_path, plan, _failing_shard, progress=False)
    assert not read_index(tmp_path)["complete"]
    assert build_cache(tmp_path, plan, _empty_shard, progress=False)["complete"]
