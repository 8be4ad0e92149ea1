"""Closed loop in highway-env: every planner drives, seeds are episode identities, results are
documented JSON, shards merge, bad input gets a clear error. Episodes are capped short to keep CI fast."""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from irpred.cli import main
from irpred.planning.evaluate import (
    check_video_template,
    joined_config,
    markdown_table,
    mcnemar_p,
    merge_results,
    paired_comparisons,
    paired_table,
    run_episodes,
    settings_differences,
    shard_seeds,
    summarize,
    wilson_interval,
)
from irpred.planning.highway import (
    DriveConfig,
    LiveSceneBuilder,
    RulePolicy,
    _crossings,
    conflict_zones,
    crash_harm,
    make_drive_env,
    route_polyline,
    run_episode,
)
from irpred.planning.lattice import PlanningError
from irpred.planning.registry import DRIVE_HARM_FLOOR, PLANNERS, build_planner, build_policy

EPISODE_KEYS = {"seed", "planner", "env", "crashed", "partner", "crash_harm", "arrived", "duration_s", "mean_speed",
                "max_abs_jerk", "min_ttc", "cycle_ms", "families", "traffic_crashes"}


def test_every_planner_drives_two_episodes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "drive.json"
    argv = ["drive", "--compare", "all", "--episodes", "2", "--seed", "3", "--max-duration", "3", "--lattice",
            "small", "--json", str(out), "--out-dir", str(tmp_path), "--quiet", "--threads", "1"]
    assert main(argv) == 0
    data = json.loads(out.read_text())
    assert set(data) == {"config", "summary", "paired", "episodes"}
    # every other planner against irpred-risk on the two common seeds
    assert {r["planner"] for r in data["paired"]} == set(PLANNERS) - {"irpred-risk"}
    assert all(r["episodes"] == 2 and 0.0 <= r["crash_p_mcnemar"] <= 1.0 for r in data["paired"])
    assert len(data["episodes"]) == 2 * len(PLANNERS)
    for ep in data["episodes"]:
        assert set(ep) == EPISODE_KEYS and ep["seed"] in (3, 4) and ep["env"] == "intersection-v0"
        assert 0 < ep["duration_s"] <= 3.0 + 1e-9 and ep["mean_speed"] >= 0
        if ep["planner"] not in ("idm", "yield"):
            assert len(ep["cycle_ms"]) == round(ep["duration_s"] / 0.1) and min(ep["cycle_ms"]) > 0
            assert sum(ep["families"].values()) == len(ep["cycle_ms"])
        assert isinstance(ep["traffic_crashes"], int) and ep["traffic_crashes"] >= 0
    assert set(data["summary"]) == {f"{p}/intersection-v0" for p in PLANNERS}
    table = (tmp_path / "table.md").read_text()
    assert all(p in table for p in PLANNERS) and "McNemar" in table
    assert (tmp_path / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # rerunning resumes: nothing left to do, same file
    assert main(argv) == 0
    assert json.loads(out.read_text())["episodes"] == data["episodes"]


def test_followers_option_reaches_the_planner_and_the_results(tmp_path: Path) -> None:
    out = tmp_path / "f.json"
    assert main(["drive", "--planner", "cv-risk", "--followers", "ignore", "--episodes", "1", "--seed", "3",
                 "--max-duration", "1", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]) == 0
    assert json.loads(out.read_text())["config"]["followers"] == "ignore"
    cfg = DriveConfig(max_duration_s=1.0)
    assert build_policy("cv-risk", cfg, lattice="small", ignore_followers=True).planner.ignore_followers
    assert not build_policy("cv-risk", cfg, lattice="small").planner.ignore_followers


def test_keep_clear_option_reaches_the_planner_and_the_results(tmp_path: Path) -> None:
    out = tmp_path / "k.json"
    assert main(["drive", "--planner", "cv-risk", "--keep-clear", "on", "--episodes", "1", "--seed", "3",
                 "--max-duration", "1", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]) == 0
    assert json.loads(out.read_text())["config"]["keep_clear"] is True
    cfg = DriveConfig(max_duration_s=1.0)
    policy = build_policy("cv-risk", cfg, lattice="small", keep_clear=True)
    env = make_drive_env(cfg)
    run_episode(env, policy, 26, drive_config=cfg)  # seed 26: the AV's route goes straight through
    assert policy.planner.keep_clear and len(policy._zones) == 1
    builder = policy.scene_builder  # a scene's agent ids map back to the simulator's vehicles
    assert builder is not None and builder.vehicles[0] is env.vehicle
    scene = policy.last_scene
    assert scene is not None and all(builder.vehicles[int(i)] in env.road.vehicles for i in scene.agent_id[:3])
    assert not build_policy("cv-risk", cfg, lattice="small").planner.keep_clear


def test_start_accelerations_option_reaches_the_planner_and_the_results(tmp_path: Path) -> None:
    out = tmp_path / "a.json"
    assert main(["drive", "--planner", "cv-risk", "--start-accelerations=-3,0", "--episodes", "1", "--seed", "3",
                 "--max-duration", "1", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]) == 0
    assert json.loads(out.read_text())["config"]["start_accelerations"] == [-3.0, 0.0]
    cfg = DriveConfig(max_duration_s=1.0)
    policy = build_policy("cv-risk", cfg, lattice="small", start_accelerations=(-3.0, 0.0))
    assert policy.planner.lattice_config.start_accelerations == (-3.0, 0.0)
    run_episode(make_drive_env(cfg), policy, 3, drive_config=cfg)
    plan = policy.last_plan
    assert plan is not None and any(n.startswith("lattice:a0=") for n in plan.candidates.family_names)
    assert build_policy("cv-risk", cfg, lattice="small").planner.lattice_config.start_accelerations == ()


@pytest.mark.parametrize(("flag", "field"), [("--cv-hedge", "cv_hedge"), ("--restart-hedge", "restart_hedge")])
def test_hedge_options_reach_the_planner_and_the_results(tmp_path: Path, flag: str, field: str) -> None:
    out = tmp_path / "h.json"
    assert main(["drive", "--planner", "cv-risk", flag, "0.2", "--episodes", "1", "--seed", "3",
                 "--max-duration", "0.3", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]) == 0
    assert json.loads(out.read_text())["config"][field] == 0.2
    assert getattr(build_policy("irpred-risk", DriveConfig(), lattice="small", **{field: 0.2}).planner, field) == 0.2
    assert getattr(build_policy("irpred-risk", DriveConfig(), lattice="small").planner, field) == 0.0


@pytest.mark.slow
def test_compile_predictor_option_drives_and_is_recorded(tmp_path: Path) -> None:
    out = tmp_path / "c.json"
    assert main(["drive", "--planner", "irpred-risk", "--compile-predictor", "--episodes", "1", "--seed", "3",
                 "--max-duration", "0.5", "--json", str(out), "--quiet", "--threads", "1"]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["compile_predictor"] is True and len(data["episodes"]) == 1
    policy = build_policy("irpred-risk", DriveConfig(), lattice="small", compile_predictor=True)
    assert policy.planner.predictor.compiled
    from irpred.predictor import Predictor

    given = Predictor.from_checkpoint("reference")  # a predictor passed in is compiled in place
    assert build_planner("irpred-risk", predictor=given, compile_predictor=True).predictor is given
    assert given.compiled
    assert not build_policy("irpred-risk", DriveConfig(), lattice="small").planner.predictor.compiled


@pytest.mark.slow
def test_compile_predictor_without_a_compiler_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import torch._dynamo
    import torch._inductor.config as inductor_config

    torch._dynamo.reset()  # nothing compiled in memory or on disk: the missing compiler is really called
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "c.json"
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/c++",)}):
        assert main(["drive", "--planner", "irpred-risk", "--compile-predictor", "--episodes", "1", "--seed", "3",
                     "--max-duration", "0.5", "--json", str(out), "--quiet", "--threads", "1"]) == 1
    err = capsys.readouterr().err
    assert "irpred drive: error: compile: torch.compile could not build" in err and "No working C++ compiler" in err
    assert not out.exists()


def test_crossings_leave_out_lines_that_meet_at_their_ends() -> None:
    horizontal = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert _crossings(horizontal, np.array([[4.0, -5.0], [4.0, 5.0]]), 1.0).tolist() == [[4.0, 0.0]]
    assert len(_crossings(horizontal, np.array([[10.0, 0.0], [10.0, 5.0]]), 1.0)) == 0  # meets at an end
    assert len(_crossings(horizontal, np.array([[0.5, -5.0], [0.5, 5.0]]), 1.0)) == 0  # within 1 m of an end
    assert len(_crossings(horizontal, np.array([[0.0, 1.0], [10.0, 1.0]]), 1.0)) == 0  # parallel


def test_conflict_zones_are_the_junction_where_other_lanes_cross_the_route() -> None:
    env = make_drive_env(DriveConfig())
    lanes = {}
    for seed in (26, 15, 0):  # the ego's route goes straight on, turns left, turns right
        env.reset(seed=seed)
        route = env.vehicle.route
        lanes[seed] = route[1][1]
        net = env.road.network
        entry = net.get_lane((route[0][0], route[0][1], 0)).length  # the junction starts where the approach ends
        exit_ = entry + net.get_lane((route[1][0], route[1][1], 0)).length
        zones = conflict_zones(env)
        if seed == 0:
            assert zones == []  # the right turn crosses no lane: it only merges into the exit
            continue
        assert len(zones) == 1
        s0, s1 = zones[0]
        assert entry - 1.0 < s0 < s1 < exit_ + 1.0 and s1 - s0 > 8.0, (seed, zones, entry, exit_)
    assert lanes == {26: "il2", 15: "il1", 0: "il3"}
    for name in ("roundabout-v0", "merge-v0"):  # lanes there merge and split; none crosses the route
        other = make_drive_env(DriveConfig(env_id=name))
        other.reset(seed=1000)
        assert conflict_zones(other) == []


def test_roundabout_route_is_smooth_and_on_the_lanes_highway_env_takes() -> None:
    # Regression (session 34): route steps without a lane number took lane 0 (the ring's inner lane,
    # 7.7 m from the entry's end; highway-env's own vehicles on that route take the outer lane) and the
    # lanes were joined by a straight chord: two heading kinks of 20-40 degrees, a curvature spike of
    # 0.3 1/m (six times the ring's) where the route enters and leaves the ring.
    from irpred.planning.highway import ROUTE_GAP_M, _route_lanes
    from irpred.planning.lattice import ReferencePath

    env = make_drive_env(DriveConfig(env_id="roundabout-v0"))
    env.reset(seed=1000)
    lanes = _route_lanes(env)
    assert [i for _, _, i in lanes] == [0, 0, 1, 1, 1, 0]  # the one-lane entry, the ring's outer lane, the exit
    ring = env.road.network.get_lane(lanes[2])
    points = route_polyline(env)
    assert np.hypot(*np.diff(points, axis=0).T).max() < 0.6  # no jump (was 5.6 m onto the outer lane)
    ref = ReferencePath(points)
    assert np.abs(ref.curvature).max() < 1.2 / ring.radius  # was 0.3 1/m; the outer ring's is 1 / 24 m
    # it starts and ends where the lanes do, and follows the ring in between
    net = env.road.network
    last = net.get_lane(lanes[-1])
    start, end = net.get_lane(lanes[0]).position(0, 0), last.position(last.length, 0)
    assert np.allclose(points[0], [start[0], -start[1]]) and np.allclose(points[-1], [end[0], -end[1]])
    radius = np.hypot(*points.T)
    assert (radius > ring.radius - 0.5).all()  # never inside the outer lane's centreline
    # routes whose lanes meet (intersection-v0, merge-v0) are the lanes' centrelines end to end
    for name, seed in (("intersection-v0", 15), ("merge-v0", 1000)):
        other = make_drive_env(DriveConfig(env_id=name))
        other.reset(seed=seed)
        parts = [_centreline_of(other, index) for index in _route_lanes(other)]
        assert all(np.hypot(*(b[0] - a[-1])) <= ROUTE_GAP_M for a, b in zip(parts, parts[1:], strict=False))
        assert np.array_equal(route_polyline(other), np.concatenate([parts[0], *(p[1:] for p in parts[1:])]))


def test_lane_connector_edge_cases() -> None:
    # Regression (session 34 review): a one-point piece before a gap (a lane no longer than the
    # spacing) was an IndexError, repeated points a NaN tangent, and the search grid grew with the
    # square of the gap.
    from irpred.planning.highway import _lane_connector
    from irpred.planning.lattice import ReferencePath

    env = make_drive_env(DriveConfig(env_id="roundabout-v0"))
    env.reset(seed=1000)
    coarse = route_polyline(env, spacing=20.0)  # lanes of 2 points each
    assert np.isfinite(coarse).all() and len(coarse) >= 8
    ReferencePath(coarse)
    still = np.zeros((3, 2))  # no direction anywhere: the plain chord
    keep, inner, start = _lane_connector(still, np.array([[5.0, 0.0], [6.0, 0.0]]), 0.5)
    assert (keep, inner.shape, start) == (3, (0, 2), 0)
    before = np.stack([np.linspace(-400.0, 0.0, 801), np.zeros(801)], axis=1)
    after = np.stack([np.full(801, 300.0), np.linspace(0.0, 400.0, 801)], axis=1)
    keep, inner, start = _lane_connector(before, after, 0.5)  # a 300 m gap: at most 64 x 64 candidates
    joined = np.concatenate([before[:keep], inner, after[start:]])
    assert np.isfinite(joined).all() and np.hypot(*np.diff(joined, axis=0).T).max() < 0.6


def _centreline_of(env: object, index: tuple[str, str, int]) -> np.ndarray:
    from irpred.planning.highway import _centreline

    return _centreline(env.road.network.get_lane(index), 0.5)  # type: ignore[attr-defined]


def test_risk_overrides_reach_the_planners_and_the_results(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    assert main(["drive", "--compare", "idm,cv-risk", "--risk", "w_jerk=0.0005", "--risk", "combine=sum",
                 "--episodes", "1", "--seed", "3", "--max-duration", "1", "--lattice", "small", "--json", str(out),
                 "--quiet", "--threads", "1"]) == 0
    assert json.loads(out.read_text())["config"]["risk_overrides"] == {"w_jerk": 0.0005, "combine": "sum"}
    cfg = DriveConfig(max_duration_s=1.0)
    planner = build_policy("cv-risk", cfg, lattice="small", w_jerk=0.0005).planner
    assert planner.risk_config.w_jerk == 0.0005
    assert build_policy("cv-risk", cfg, lattice="small").planner.risk_config.w_jerk == 0.002


def test_trace_records_every_planning_cycle(tmp_path: Path) -> None:
    trace = tmp_path / "trace.jsonl"
    argv = ["drive", "--compare", "idm,cv-risk", "--episodes", "1", "--seed", "3", "--max-duration", "1",
            "--lattice", "small", "--trace", str(trace), "--quiet", "--threads", "1", "--score-all"]
    assert main(argv) == 0
    rows = [json.loads(line) for line in trace.read_text().splitlines()]
    assert len(rows) == 10 and {r["planner"] for r in rows} == {"cv-risk"}  # idm has no plans
    assert [r["t"] for r in rows] == pytest.approx([0.1 * k for k in range(10)])
    for r in rows:
        assert set(r) == {"seed", "planner", "t", "speed", "chosen", "stop", "levels", "agents", "timings_ms"}
        assert r["seed"] == 3 and r["speed"] >= 0
        chosen, stop = r["chosen"], r["stop"]
        assert chosen["validity"] == max(int(k) for k in r["levels"]) and chosen["cost"] is not None
        # every candidate scored: the best of the lowest end speed exists and costs no less than the choice
        assert stop is not None and stop["end_speed"] == 0.0
        assert stop["validity"] < chosen["validity"] or stop["cost"] >= chosen["cost"]
        assert "-1" not in r["levels"] and all(a["slot"] > 0 for a in r["agents"])
    # episodes resumed from a results file are not traced twice
    out = tmp_path / "r.json"
    again = ["drive", "--planner", "cv-risk", "--episodes", "1", "--seed", "3", "--max-duration", "1",
             "--lattice", "small", "--json", str(out), "--trace", str(tmp_path / "t2.jsonl"), "--quiet",
             "--threads", "1"]
    assert main(again) == 0 and main(again) == 0
    rows = [json.loads(line) for line in (tmp_path / "t2.jsonl").read_text().splitlines()]
    assert len(rows) == 10
    # scoring only the candidates that can be chosen: a stop entry is a scored candidate or none
    assert all(r["stop"] is None or r["stop"]["cost"] is not None for r in rows)


def test_the_same_seed_gives_the_same_episode() -> None:
    cfg = DriveConfig(max_duration_s=4.0)
    env = make_drive_env(cfg)
    policy = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    first = run_episode(env, policy, 11, planner_name="cv-risk").to_json()
    second = run_episode(env, policy, 11, planner_name="cv-risk").to_json()
    first.pop("cycle_ms"), second.pop("cycle_ms")
    assert first == second


def test_a_seed_gives_every_planner_the_same_initial_traffic() -> None:
    starts = []
    for continuous in (False, True):
        env = make_drive_env("intersection-v0", continuous=continuous)
        env.reset(seed=21)
        starts.append(sorted((round(v.position[0], 6), round(v.position[1], 6)) for v in env.road.vehicles))
    assert starts[0] == starts[1]
    route = route_polyline(env)
    assert route.shape[1] == 2 and np.hypot(*np.diff(route, axis=0).T).sum() > 100


def test_shards_split_the_seeds_and_merge_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    seeds = list(range(10, 20))
    parts = [shard_seeds(seeds, (i, 3)) for i in range(3)]
    assert sorted(sum(parts, [])) == seeds and all(parts)
    files = []
    for i in range(2):
        f = tmp_path / f"s{i}.json"
        assert main(["drive", "--planner", "idm", "--episodes", "4", "--seed", "5", "--shard", f"{i}/2",
                     "--max-duration", "2", "--json", str(f), "--quiet"]) == 0
        files.append(f)
    merged = tmp_path / "all.json"
    assert main(["drive", "--merge", *map(str, files), "--json", str(merged)]) == 0
    config, episodes = merge_results([merged])
    assert sorted(e["seed"] for e in episodes) == [5, 6, 7, 8]
    assert json.loads(merged.read_text())["summary"]["idm/intersection-v0"]["episodes"] == 4
    # a file driven with other settings does not join them
    other = tmp_path / "other.json"
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--seed", "9", "--max-duration", "1",
                 "--json", str(other), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["drive", "--merge", str(files[0]), str(other), "--json", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err
    assert f"{other}: its episodes were driven with other settings than those of {files[0]}" in err
    assert "max_duration_s: 2.0 -> 1.0" in err and not (tmp_path / "bad.json").exists()


def test_session_38_merge_refuses_the_driving_options_it_would_ignore(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 38): `--merge a.json --json all.json --trace t.jsonl` (or --video, --env,
    # --shard, --risk, ...) merged and exited 0, the option ignored without a word (no trace, no video,
    # every environment's episodes); --print-summary printed nothing
    shard = tmp_path / "s0.json"
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--seed", "5", "--max-duration", "0.3",
                 "--json", str(shard), "--quiet"]) == 0
    capsys.readouterr()
    merged = tmp_path / "all.json"
    for extra, named in ((["--trace", str(tmp_path / "t.jsonl")], "--trace has"),
                         (["--video", str(tmp_path / "v.gif"), "--env", "merge-v0"], "--env, --video have"),
                         (["--shard", "0/2"], "--shard has"), (["--risk", "w_jerk=0.1"], "--risk has"),
                         (["--planner", "cv-risk"], "--planner has"), (["--threads", "1"], "--threads has")):
        assert main(["drive", "--merge", str(shard), "--json", str(merged), *extra]) == 2, extra
        assert f"{named} no effect with --merge" in capsys.readouterr().err
        assert not merged.exists()
    # at their defaults, and from an options file shared with the driving runs, they are accepted
    options = tmp_path / "drive.yaml"
    options.write_text("planner: cv-risk\nlattice: default\nquiet: true\n")
    assert main(["drive", "--config", str(options), "--merge", str(shard), "--json", str(merged),
                 "--lattice", "small", "--print-summary"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out[out.index("\n{") + 1:])["idm/intersection-v0"]["episodes"] == 1
    # an append option: a file's risk items beside a command-line --risk merge into one list, which
    # counted as the file's and was let through (session 38's review)
    merged.unlink()
    options.write_text("risk: [w_jerk=0.1]\n")
    assert main(["drive", "--config", str(options), "--merge", str(shard), "--json", str(merged),
                 "--risk", "w_jerk=0.5"]) == 2
    assert "--risk has no effect with --merge" in capsys.readouterr().err and not merged.exists()
    assert main(["drive", "--config", str(options), "--merge", str(shard), "--json", str(merged)]) == 0


def test_a_malformed_episode_record_is_named_with_its_file(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): `irpred drive --merge` of a record without "planner" printed
    # "irpred drive: error: 'planner'" (exit 1), a record that is a number "'int' object is not
    # subscriptable"; the same records in a --json being resumed failed the same way.
    good = {"seed": 1, "planner": "idm", "env": "intersection-v0", "crashed": False, "arrived": True,
            "crash_harm": 0.0, "duration_s": 3.0, "mean_speed": 8.0, "max_abs_jerk": 0.0}
    cases = [({k: v for k, v in good.items() if k != "planner"}, "the episode record has no 'planner'"),
             (5, "an episode record must be a JSON object, got int"),
             ({**good, "seed": "1"}, "'seed' must be int, got '1'"),
             ({**good, "seed": True}, "'seed' must be int, got True"),
             ({**good, "crashed": 0}, "'crashed' must be bool, got 0"),
             ({**good, "mean_speed": None}, "'mean_speed' must be int or float, got None")]
    for record, says in cases:
        f = tmp_path / "bad.json"
        f.write_text(json.dumps({"config": {}, "episodes": [good, record]}))
        with pytest.raises(ValueError, match=re.escape(f"{f}: episodes[1]: {says}")):
            merge_results([f])
        capsys.readouterr()
        assert main(["drive", "--merge", str(f), "--json", str(tmp_path / "m.json")]) == 2
        assert f"episodes[1]: {says}" in capsys.readouterr().err and not (tmp_path / "m.json").exists()
        # resuming such a file is refused the same way, and the file is left as it was
        before = f.read_bytes()
        assert main(["drive", "--planner", "idm", "--episodes", "1", "--seed", "1", "--max-duration", "0.3",
                     "--json", str(f), "--quiet"]) == 2
        assert f"episodes[1]: {says}" in capsys.readouterr().err and f.read_bytes() == before


def test_merging_the_same_episode_with_another_outcome_is_refused(tmp_path: Path) -> None:
    # Regression (session 32): an episode present in two files was kept once, whichever came last, even
    # when the two records disagreed (files of two code versions with the same settings)
    ep = {"seed": 1, "planner": "idm", "env": "intersection-v0", "crashed": False, "arrived": True,
          "crash_harm": 0.0, "duration_s": 3.0, "mean_speed": 8.0, "max_abs_jerk": 0.0, "cycle_ms": [1.0]}
    a, b, c = (tmp_path / f"{n}.json" for n in "abc")
    a.write_text(json.dumps({"config": {}, "episodes": [ep]}))
    b.write_text(json.dumps({"config": {}, "episodes": [{**ep, "cycle_ms": [2.0]}]}))  # timings only
    c.write_text(json.dumps({"config": {}, "episodes": [{**ep, "crashed": True, "arrived": False}]}))
    assert len(merge_results([a, b])[1]) == 1
    with pytest.raises(ValueError, match=re.escape(f"{c}: episode idm / intersection-v0 / seed 1 differs from the "
                                                   f"same episode in {b} (arrived: True -> False)")):
        merge_results([a, b, c])


def test_settings_differences_compare_how_episodes_were_driven_not_which() -> None:
    old = {"planners": ["idm"], "first_seed": 0, "episodes": 5, "shard": "0/2", "env": "intersection-v0",
           "cv_hedge": 0.0, "lattice": "small"}
    assert settings_differences(old, {**old, "planners": ["cv-risk"], "first_seed": 7, "episodes": 9,
                                      "shard": None, "merged_from": ["a.json"], "env": "merge-v0"}) == []
    assert settings_differences(old, {**old, "cv_hedge": 0.2, "lattice": "large"}) == [
        "cv_hedge: 0.0 -> 0.2", 'lattice: "small" -> "large"']
    # a key the older file lacks is an option it predates; absent risk overrides mean none
    assert settings_differences(old, {**old, "restart_hedge": 0.0}) == []
    assert settings_differences(old, {**old, "risk_overrides": {}}) == []
    assert settings_differences({**old, "risk_overrides": {"w_risk": 3.0}}, old) == [
        'risk_overrides: {"w_risk": 3.0} -> {}']
    # a file without a harm floor predates it: driven with none, on any env
    assert settings_differences(old, {**old, "harm_floor": 0.0}) == []
    assert settings_differences(old, {**old, "harm_floor": 0.05}) == ["harm_floor: 0.0 -> 0.05"]
    # a run of the rule policies alone records no floor (None): it shares a file with any floor
    assert settings_differences({**old, "harm_floor": 0.05}, {**old, "harm_floor": None}) == []
    assert settings_differences({**old, "harm_floor": None}, {**old, "harm_floor": 0.05}) == []
    assert settings_differences({**old, "harm_floor": 0.0}, {**old, "harm_floor": 0.05}) == [
        "harm_floor: 0.0 -> 0.05"]


def test_joined_config_keeps_the_floor_a_rule_policy_run_does_not_use() -> None:
    base = {"planners": ["idm"], "env": "merge-v0"}
    assert joined_config({**base, "harm_floor": 0.05}, {**base, "harm_floor": None})["harm_floor"] == 0.05
    # a file written before the floor drove its lattice planners with none
    assert joined_config(base, {**base, "harm_floor": None})["harm_floor"] == 0.0
    assert joined_config({**base, "harm_floor": None}, {**base, "harm_floor": 0.05})["harm_floor"] == 0.05
    assert joined_config({**base, "harm_floor": None}, {**base, "harm_floor": None})["harm_floor"] is None
    assert "harm_floor" not in joined_config(base, base)  # two files from before the floor stay as they were


def test_the_lattice_planners_take_their_envs_harm_floor_unless_told(tmp_path: Path) -> None:
    for env, floor in DRIVE_HARM_FLOOR.items():
        cfg = DriveConfig(env_id=env)
        assert build_planner("cv-risk", cfg).risk_config.harm_floor == floor
        assert build_planner("cv-risk", cfg, harm_floor=0.2).risk_config.harm_floor == 0.2
    assert DRIVE_HARM_FLOOR["merge-v0"] > 0.0  # the merge floor this table exists for
    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "cv-risk", "--env", "merge-v0", "--episodes", "1", "--seed", "3",
            "--max-duration", "0.2", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]
    assert main(argv) == 0
    assert json.loads(out.read_text())["config"]["harm_floor"] == DRIVE_HARM_FLOOR["merge-v0"]
    out.unlink()
    assert main(argv + ["--risk", "harm_floor=0.3"]) == 0
    config = json.loads(out.read_text())["config"]
    assert config["harm_floor"] == 0.3 and "risk_overrides" not in config  # recorded once, on its own


def test_a_results_file_resumes_across_floors_only_where_the_floors_agree(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 35 review): ``--risk harm_floor=0`` was recorded in risk_overrides as well as
    in harm_floor, so a no-floor run could resume neither a file written before the floor nor one
    without --risk; and a run of the rule policies recorded a floor they do not use."""
    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "cv-risk", "--env", "merge-v0", "--episodes", "1", "--seed", "3",
            "--max-duration", "0.2", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]
    assert main(argv + ["--risk", "harm_floor=0"]) == 0
    data = json.loads(out.read_text())
    del data["config"]["harm_floor"]  # as a merge-v0 file of session 34 (no floor) was written
    out.write_text(json.dumps(data))
    assert main([*argv[:6], "2", *argv[7:], "--risk", "harm_floor=0"]) == 0  # drives as that file did
    written = out.read_bytes()
    capsys.readouterr()
    assert main([*argv[:6], "3", *argv[7:]]) == 2  # merge-v0's own floor is another setting
    assert "harm_floor: 0.0 -> 0.05" in capsys.readouterr().err
    assert out.read_bytes() == written
    # the rule policies use no floor: they go on in a floored file and leave its floor as it was
    floored = tmp_path / "f.json"
    fargv = [*argv[:-4], str(floored), *argv[-3:]]
    assert main([*fargv[:2], "idm", *fargv[3:]]) == 0
    assert json.loads(floored.read_text())["config"]["harm_floor"] is None
    assert main(fargv) == 0
    assert json.loads(floored.read_text())["config"]["harm_floor"] == DRIVE_HARM_FLOOR["merge-v0"]
    assert main([*fargv[:2], "yield", *fargv[3:]]) == 0
    data = json.loads(floored.read_text())
    assert data["config"]["harm_floor"] == DRIVE_HARM_FLOOR["merge-v0"]
    assert sorted(e["planner"] for e in data["episodes"]) == ["cv-risk", "idm", "yield"]


def test_resuming_a_results_file_with_other_settings_is_refused(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "cv-risk", "--episodes", "1", "--seed", "3", "--max-duration", "0.3",
            "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]
    assert main(argv) == 0
    written = out.read_bytes()
    for extra, says in ((["--cv-hedge", "0.2"], "cv_hedge: 0.0 -> 0.2"),
                        (["--risk", "w_jerk=2"], 'risk_overrides: {} -> {"w_jerk": 2.0}'),
                        (["--max-duration", "0.5"], "max_duration_s: 0.3 -> 0.5")):
        capsys.readouterr()
        assert main(argv + extra) == 2
        err = capsys.readouterr().err
        assert f"{out}: its episodes were driven with other settings" in err and says in err, err
        assert out.read_bytes() == written  # nothing run, nothing rewritten
    # more seeds and other planners with the same settings go on in the same file
    assert main([*argv[:4], "2", *argv[5:]]) == 0
    assert main([*argv[:2], "yield", *argv[3:]]) == 0
    data = json.loads(out.read_text())
    assert sorted((e["planner"], e["seed"]) for e in data["episodes"]) == [("cv-risk", 3), ("cv-risk", 4), ("yield", 3)]
    assert data["config"]["planners"] == ["cv-risk", "yield"]  # the config names every planner the file holds


def test_options_file_drives_with_its_settings_and_the_command_line_wins(tmp_path: Path) -> None:
    cfg = tmp_path / "drive.yaml"
    cfg.write_text("planner: cv-risk\nepisodes: 1\nseed: 3\nmax-duration: 0.3\nlattice: small\n"
                   "cv_hedge: 0.2\nkeep-clear: on\nrisk: {w_jerk: 0.001}\nstart-accelerations: none\n"
                   "threads: 1\nquiet: true\nscore-all: true\n"
                   f"json: {tmp_path / 'a.json'}\n")
    assert main(["drive", "--config", str(cfg)]) == 0
    config = json.loads((tmp_path / "a.json").read_text())["config"]
    assert config["planners"] == ["cv-risk"] and config["first_seed"] == 3 and config["max_duration_s"] == 0.3
    assert config["cv_hedge"] == 0.2 and config["keep_clear"] is True and config["score_all"] is True
    assert config["risk_overrides"] == {"w_jerk": 0.001}
    assert main(["drive", "--cv-hedge", "0.1", "--config", str(cfg), "--risk", "w_jerk=0.002",
                 "--json", str(tmp_path / "b.json"), "--no-score-all"]) == 0
    config = json.loads((tmp_path / "b.json").read_text())["config"]
    assert config["cv_hedge"] == 0.1 and config["risk_overrides"] == {"w_jerk": 0.002}
    assert config["score_all"] is False  # a flag the file sets is switched off on the command line
    assert config["keep_clear"] is True


def test_options_file_errors_name_the_file_and_the_key(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from irpred.cli import build_parser, options_file_argv

    def fails(text: str, suffix: str = ".yaml") -> str:
        f = tmp_path / f"c{suffix}"
        f.write_text(text)
        capsys.readouterr()
        assert main(["drive", "--config", str(f)]) == 2
        err = capsys.readouterr().err
        assert f"irpred drive: error: --config {f}: " in err, err
        return err

    assert "unknown option 'cv_hedgee'" in fails("cv_hedgee: 0.2\n")
    assert "argument --cv-hedge: invalid float value: 'lots'" in fails("cv-hedge: lots\n")
    assert "invalid choice: 'warp'" in fails("planner: warp\n")
    assert "quiet is a flag: expected true or false" in fails("quiet: 1\n")
    assert "expected a mapping" in fails("- cv-hedge\n")
    assert "not valid YAML: " in fails("cv-hedge: [1,\n")
    assert "unknown option 'config'" in fails("config: other.yaml\n")
    assert "not valid TOML: " in fails("cv_hedge = \n", ".toml")
    missing = tmp_path / "none.yaml"
    assert main(["drive", "--config", str(missing)]) == 2
    assert f"--config {missing}: no such file" in capsys.readouterr().err
    # TOML and JSON read alike; lists become comma lists, repeatable options repeat
    drive = next(a for a in build_parser()._subparsers._actions if a.dest == "command").choices["drive"]
    toml = tmp_path / "c.toml"
    toml.write_text('compare = ["idm", "cv-risk"]\nrisk = ["w_jerk=1", "w_risk=2"]\nmerge = ["a.json", "b.json"]\n'
                    "start_accelerations = [-3, 0, 2]\n")
    assert options_file_argv(toml, drive) == ["--compare=idm,cv-risk", "--risk=w_jerk=1", "--risk=w_risk=2",
                                              "--merge", "a.json", "b.json", "--start-accelerations=-3,0,2"]
    (tmp_path / "c.json").write_text('{"score_all": true, "quiet": false, "keep_clear": "off", "seed": null}')
    assert options_file_argv(tmp_path / "c.json", drive) == ["--score-all", "--no-quiet", "--keep-clear=off"]


def test_a_results_file_has_one_writer_at_a_time(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import fcntl

    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "idm", "--episodes", "1", "--seed", "3", "--max-duration", "0.5",
            "--json", str(out), "--quiet"]
    source = tmp_path / "other.json"
    assert main([*argv[:-2], str(source), "--quiet"]) == 0
    lock = tmp_path / "r.json.lock"
    with open(lock, "a") as held:  # another run holds the file
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        capsys.readouterr()
        assert main(argv) == 2
        assert f"{out}: another process is writing it" in capsys.readouterr().err and not out.exists()
        assert main(["drive", "--merge", str(source), "--json", str(out)]) == 2  # nor does a merge write it
        assert f"{out}: another process is writing it" in capsys.readouterr().err and not out.exists()
    assert main(argv) == 0 and out.exists() and not lock.exists()  # the lock goes with its run


def test_a_lock_on_a_file_already_removed_from_the_path_is_taken_again(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Regression (session 25): a run that opened ``<out>.lock`` just before the previous holder removed
    it at its end locked a file no longer at the path, and a third run could then lock a new one there:
    two writers. The lock now counts only when it is on the file the path names."""
    import fcntl

    from irpred.planning.evaluate import results_file_lock

    out = tmp_path / "r.json"
    lock = tmp_path / "r.json.lock"
    real_flock, calls = fcntl.flock, []

    def flock_after_the_holder_left(handle: object, op: int) -> None:
        if not calls:  # the previous holder ends between this run's open and its flock
            lock.unlink()
        calls.append(op)
        real_flock(handle, op)

    monkeypatch.setattr(fcntl, "flock", flock_after_the_holder_left)
    with results_file_lock(out):
        monkeypatch.setattr(fcntl, "flock", real_flock)
        assert len(calls) == 2 and lock.exists()  # opened again and locked the file at the path
        with open(lock, "a") as third, pytest.raises(BlockingIOError):
            fcntl.flock(third, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a third run finds it held
    assert not lock.exists()


def test_compile_predictor_refuses_a_given_predictor_without_compile() -> None:
    from irpred.planning.predictors import ConstantVelocityPredictor

    with pytest.raises(PlanningError, match=r"compile_predictor: the given predictor \(ConstantVelocityPredictor\)"):
        build_planner("irpred-risk", predictor=ConstantVelocityPredictor(), compile_predictor=True)
    # cv-risk's own constant-velocity predictor has nothing to compile: the flag leaves it as it is
    assert isinstance(build_planner("cv-risk", compile_predictor=True).predictor, ConstantVelocityPredictor)


def test_a_resumed_run_with_nothing_left_compiles_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "irpred-risk", "--episodes", "1", "--seed", "3", "--max-duration", "0.3",
            "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]
    assert main(argv) == 0
    data = json.loads(out.read_text())
    data["config"]["compile_predictor"] = True  # as a compiled run would have written it
    out.write_text(json.dumps(data))
    capsys.readouterr()
    assert main([*argv, "--compile-predictor"]) == 0
    assert "compiling" not in capsys.readouterr().err  # every episode resumed: no planner was built


def test_a_checkpoint_changed_at_the_same_path_is_another_setting(tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 25): the resume check compared the checkpoint's path only, so episodes of a
    checkpoint retrained in place could join those of the old one under one config."""
    import hashlib
    import shutil

    from irpred.predictor import checkpoint_sha256, reference_checkpoint_path

    ckpt = tmp_path / "ckpt"
    shutil.copytree(reference_checkpoint_path(), ckpt)
    weights = ckpt / "model.safetensors"
    assert checkpoint_sha256("reference") == checkpoint_sha256(ckpt) == hashlib.sha256(weights.read_bytes()).hexdigest()
    out = tmp_path / "r.json"
    argv = ["drive", "--planner", "irpred-risk", "--checkpoint", str(ckpt), "--episodes", "1", "--seed", "3",
            "--max-duration", "0.3", "--lattice", "small", "--json", str(out), "--quiet", "--threads", "1"]
    assert main(argv) == 0
    written = out.read_bytes()
    assert json.loads(written)["config"]["checkpoint_sha256"] == checkpoint_sha256(ckpt)
    weights.write_bytes(weights.read_bytes() + b" ")  # another file at the same path
    capsys.readouterr()
    assert main([*argv[:8], "2", *argv[9:]]) == 2  # one more seed: refused before it runs
    err = capsys.readouterr().err
    assert f"{out}: its episodes were driven with other settings" in err and "checkpoint_sha256" in err, err
    assert out.read_bytes() == written
    # planners without a network record no digest, and a missing checkpoint is refused before any episode
    assert main(["drive", "--planner", "irpred-risk", "--checkpoint", str(tmp_path / "none"), "--episodes", "1",
                 "--max-duration", "0.3", "--quiet"]) == 2
    assert "--checkpoint:" in capsys.readouterr().err
    idm = tmp_path / "idm.json"
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--max-duration", "0.3", "--json", str(idm),
                 "--quiet"]) == 0
    assert "checkpoint_sha256" not in json.loads(idm.read_text())["config"]


def test_summary_intervals_and_crash_harm() -> None:
    lo, hi = wilson_interval(32, 100)
    assert 0.23 < lo < 0.25 and 0.41 < hi < 0.43  # the reference's idm interval (0.24-0.42)
    ep = {"planner": "x", "env": "e", "crashed": True, "crash_harm": 0.1, "arrived": False, "mean_speed": 5.0,
          "duration_s": 3.0, "max_abs_jerk": 1.0, "min_ttc": 0.0, "partner": {"kind": "crossing"}, "cycle_ms": [5.0]}
    s = summarize([ep, {**ep, "crashed": False, "crash_harm": 0.0, "partner": None}])["x/e"]
    assert s["crash_rate"] == 0.5 and s["crash_harm"] == pytest.approx(0.05) and s["crash_kinds"]["crossing"] == 1
    # time-outs, and how many of them followed a crash among the other vehicles (unknown in old records)
    stuck = {**ep, "crashed": False, "crash_harm": 0.0, "partner": None}
    s = summarize([ep, {**stuck, "traffic_crashes": 2}, {**stuck, "traffic_crashes": 0},
                   {**stuck, "arrived": True, "traffic_crashes": 1}])["x/e"]
    assert s["timeouts"] == 2 and s["timeouts_after_traffic_crash"] == 1
    assert summarize([ep, stuck])["x/e"]["timeouts_after_traffic_crash"] is None
    car = {"x": 0.0, "y": 0.0, "heading": 0.0, "speed": 10.0, "length": 5.0, "width": 2.0}
    side = crash_harm(car, {**car, "x": 0.0, "y": 3.0, "heading": -np.pi / 2, "speed": 10.0})
    slow = crash_harm(car, {**car, "x": 0.0, "y": 3.0, "heading": -np.pi / 2, "speed": 2.0})
    assert 0 < slow["total"] < side["total"] < 2  # harm grows with the impact's delta-v
    assert side["delta_v_ego"] == pytest.approx(np.hypot(10, 10) / 2)


def test_paired_comparison_counts_discordant_seeds_and_tests_them_exactly() -> None:
    # 6 seeds crash only with "other", none only with the reference: p = 2 / 2^6 exactly
    assert mcnemar_p(0, 6) == pytest.approx(2 / 64) and mcnemar_p(6, 0) == mcnemar_p(0, 6)
    assert mcnemar_p(0, 0) == 1.0 and mcnemar_p(5, 5) == 1.0
    base = {"env": "e", "arrived": True, "mean_speed": 5.0, "duration_s": 3.0, "max_abs_jerk": 1.0, "min_ttc": 1.0,
            "partner": None, "cycle_ms": []}
    eps = []
    for seed in range(10):
        eps.append({**base, "planner": "irpred-risk", "seed": seed, "crashed": seed == 0,
                    "crash_harm": 0.2 if seed == 0 else 0.0})
        eps.append({**base, "planner": "other", "seed": seed, "crashed": seed < 7,
                    "crash_harm": 0.1 if seed < 7 else 0.0})
    eps.append({**base, "planner": "other", "seed": 99, "crashed": True, "crash_harm": 1.0})  # no partner seed
    (row,) = paired_comparisons(eps)
    assert (row["planner"], row["reference"], row["episodes"]) == ("other", "irpred-risk", 10)
    assert (row["planner_crashes"], row["reference_crashes"]) == (7, 1)
    assert (row["only_planner_crashed"], row["only_reference_crashed"]) == (6, 0)
    assert row["crash_p_mcnemar"] == pytest.approx(2 / 64)
    assert row["harm_difference"] == pytest.approx((0.7 - 0.2) / 10)
    lo, hi = row["harm_difference_ci95"]
    assert lo <= row["harm_difference"] <= hi
    assert "other vs irpred-risk" in paired_table([row])
    assert paired_comparisons([e for e in eps if e["planner"] == "other"]) == []


@pytest.mark.parametrize("argv, message", [
    (["drive", "--planner", "warp"], "invalid choice"),
    (["drive", "--env", "moon-v0"], "invalid choice"),
    (["drive", "--compare", "idm,warp"], "unknown planner"),
    (["drive", "--shard", "3/2"], "--shard"),
    (["drive", "--followers", "maybe"], "invalid choice"),
    (["drive", "--start-accelerations", "fast"], "--start-accelerations"),
    (["drive", "--start-accelerations=1,nan"], "finite"),
    (["drive", "--max-duration", "-1"], "argument --max-duration: must be > 0 and finite"),
    (["drive", "--threads", "0"], "argument --threads: must be >= 1"),
])
def test_drive_usage_errors_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_drive_bad_input_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drive", "--merge", str(tmp_path / "missing.json"), "--json", str(tmp_path / "o.json")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["drive", "--episodes", "0"]) == 2
    assert main(["drive", "--consistency", "-0.1"]) == 2
    assert "--consistency" in capsys.readouterr().err
    assert main(["drive", "--cv-hedge", "1.5"]) == 2
    assert "--cv-hedge" in capsys.readouterr().err
    assert main(["drive", "--restart-hedge", "-0.5"]) == 2
    assert "--restart-hedge" in capsys.readouterr().err
    assert main(["drive", "--compare", "idm,cv-risk", "--compile-predictor", "--json", str(tmp_path / "c.json")]) == 2
    assert "--compile-predictor: only the irpred-* planners" in capsys.readouterr().err
    assert not (tmp_path / "c.json").exists()
    for bad, says in ((["--risk", "w_jerk"], "KEY=VALUE"), (["--risk", "w_warp=1"], "unknown RiskConfig field"),
                      (["--risk", "w_jerk=fast"], "expected a number"), (["--risk", "w_jerk=-1"], "w_jerk"),
                      (["--risk", "etp_maximin_as_coded=maybe"], "true or false"),
                      (["--risk", "desired_speed=3"], "drive configuration"),
                      (["--start-accelerations=-9"], "max_acceleration")):
        assert main(["drive", *bad, "--episodes", "1"]) == 2
        assert says in capsys.readouterr().err
    with pytest.raises(PlanningError, match="env"):
        DriveConfig(env_id="moon-v0")
    # Regression (session 31): these were accepted (an endless episode; a simulation at round(1 / dt)
    # Hz that disagrees with dt; a NaN or reversed control range handed to highway-env)
    for bad, says in ((dict(max_duration_s=math.inf), "max_duration_s"), (dict(dt=0.0), "dt"),
                      (dict(dt=0.3), "dt"), (dict(dt=math.nan), "dt"),
                      (dict(acceleration_range=(4.0, -8.0)), "acceleration_range"),
                      (dict(acceleration_range=(math.nan, 4.0)), "acceleration_range"),
                      (dict(steering_range=(0.5, -0.5)), "steering_range"),
                      (dict(arrival_margin_m=-1.0), "arrival_margin_m")):
        with pytest.raises(PlanningError, match=f"^{says}: must"):
            DriveConfig(**bad)  # type: ignore[arg-type]
    assert DriveConfig(dt=0.05).dt == 0.05  # 20 Hz is on the grid
    with pytest.raises(PlanningError, match="planner"):
        build_policy("warp")
    with pytest.raises(PlanningError, match="checkpoint|No such file|not found"):
        build_policy("irpred-risk", checkpoint=str(tmp_path / "none.safetensors"))


def test_drive_records_the_episode_as_mp4_or_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import imageio_ffmpeg
    from PIL import Image

    out = tmp_path / "e.json"
    argv = ["drive", "--planner", "cv-risk", "--episodes", "1", "--seed", "3", "--max-duration", "1", "--lattice",
            "small", "--quiet", "--threads", "1"]
    assert main([*argv, "--video", str(tmp_path / "e.mp4"), "--json", str(out)]) == 0
    steps = len(json.loads(out.read_text())["episodes"][0]["cycle_ms"])
    assert f"wrote {tmp_path / 'e.mp4'}" in capsys.readouterr().out
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "e.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and meta["fps"] == 10.0 and sum(1 for _ in reader) == steps == 10
    assert main([*argv, "--gif", str(tmp_path / "e.gif")]) == 0  # the older spelling of the same option
    with Image.open(tmp_path / "e.gif") as im:
        assert im.n_frames == steps


def test_drive_records_many_episodes_one_file_each_filtered_by_outcome(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    from irpred.planning.evaluate import episode_outcome, video_path

    argv = ["drive", "--planner", "cv-risk", "--episodes", "2", "--seed", "3", "--max-duration", "0.5", "--lattice",
            "small", "--quiet", "--threads", "1", "--video", str(tmp_path / "v" / "{planner}_{seed}_{outcome}.gif")]
    assert main([*argv, "--video-outcomes", "crashed,arrived"]) == 0  # both time out after 0.5 s
    assert not (tmp_path / "v").exists()
    assert main([*argv, "--video-outcomes", "timed-out"]) == 0
    names = ["cv-risk_3_timed-out.gif", "cv-risk_4_timed-out.gif"]
    assert sorted(p.name for p in (tmp_path / "v").iterdir()) == names
    printed = capsys.readouterr().out
    assert all(f"wrote {tmp_path / 'v' / n}" in printed for n in names)
    with Image.open(tmp_path / "v" / names[0]) as im:
        assert im.n_frames == 5
    assert video_path(Path("{env}/{seed:04d}.mp4"), planner="p", env="merge-v0", seed=7, outcome="arrived") \
        == Path("merge-v0/0007.mp4")
    assert [episode_outcome(c, a) for c, a in ((True, True), (True, False), (False, True), (False, False))] == \
        ["crashed", "crashed", "arrived", "timed-out"]


def test_drive_refuses_a_video_it_cannot_write_before_driving(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "e.json"
    base = ["drive", "--planner", "cv-risk", "--seed", "3", "--max-duration", "1", "--quiet", "--json", str(out)]
    assert main([*base, "--episodes", "1", "--video", str(tmp_path / "e.avi")]) == 2
    assert "--video" in (err := capsys.readouterr().err) and "must end in one of .gif, .mp4" in err
    assert main([*base, "--episodes", "2", "--video", str(tmp_path / "e.mp4")]) == 2
    assert "--video: 2 seeds would write one file: name {seed}" in capsys.readouterr().err
    compare = [a for a in base if a not in ("--planner", "cv-risk")] + ["--compare", "idm,cv-risk"]  # not both
    assert main([*compare, "--episodes", "1", "--video", str(tmp_path / "{seed}.gif")]) == 2
    assert "--video: 2 planners would write one file: name {planner}" in capsys.readouterr().err
    assert main([*base, "--episodes", "1", "--video", str(tmp_path / "{crash}.gif")]) == 2
    assert "unknown field(s) 'crash'; known: {planner}, {env}, {seed}, {outcome}" in capsys.readouterr().err
    assert main([*base, "--episodes", "1", "--video", str(tmp_path / "{seed.gif")]) == 2
    assert "not a valid path template" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--episodes", "1", "--video", str(tmp_path / "e.gif"), "--video-outcomes", "crashed,won"])
    assert "unknown outcome(s) ['won']" in capsys.readouterr().err
    assert main([*base, "--episodes", "1", "--video-outcomes", "crashed"]) == 2
    assert "--video-outcomes chooses which episodes --video records" in capsys.readouterr().err
    assert sorted(tmp_path.iterdir()) == []  # nothing driven, nothing written
    with pytest.raises(ValueError, match="video: .* must end in one of"):
        from irpred.planning.evaluate import run_episodes

        run_episodes(["cv-risk"], "intersection-v0", [3], out=out, progress=False, video=tmp_path / "e.webm")
    assert sorted(tmp_path.iterdir()) == []


def test_demo_drives_one_episode_and_writes_the_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--out-dir", str(tmp_path), "--max-duration", "2", "--lattice", "small", "--every", "5",
                 "--threads", "1"]) == 0
    text = capsys.readouterr().out
    assert "cycle   0" in text and "episode:" in text and "median" in text
    assert (tmp_path / "demo.gif").read_bytes()[:6] == b"GIF89a"
    assert (tmp_path / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["demo", "--out-dir", str(tmp_path / "mp4"), "--max-duration", "0.5", "--video-format", "mp4",
                 "--threads", "1"]) == 0
    assert sorted(p.name for p in (tmp_path / "mp4").iterdir()) == ["demo.mp4", "demo.png"]
    assert main(["demo", "--out-dir", str(tmp_path / "none"), "--max-duration", "0.5", "--no-video",
                 "--threads", "1"]) == 0
    assert sorted(p.name for p in (tmp_path / "none").iterdir()) == ["demo.png"]


@pytest.mark.slow
def test_demo_can_compile_the_predictor(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--out-dir", str(tmp_path), "--max-duration", "0.5", "--no-gif", "--threads", "1",
                 "--compile-predictor"]) == 0
    text = capsys.readouterr().out
    assert "compiling its forward with torch.compile" in text and "episode:" in text
    assert (tmp_path / "demo.png").exists()


def test_driving_entry_points_default_to_the_evaluated_lattice() -> None:
    """``irpred drive``, ``irpred demo`` and ``build_planner`` drive with the lattice the closed-loop
    figures were measured with (``DRIVE_LATTICE``), not the larger ``default`` preset."""
    import inspect

    from irpred.cli import build_parser
    from irpred.planning import DRIVE_LATTICE, LATTICE_PRESETS
    from irpred.planning.registry import build_planner

    assert DRIVE_LATTICE == "small" and DRIVE_LATTICE in LATTICE_PRESETS
    parser = build_parser()
    assert parser.parse_args(["drive"]).lattice == DRIVE_LATTICE
    assert parser.parse_args(["demo"]).lattice == DRIVE_LATTICE
    assert inspect.signature(build_planner).parameters["lattice"].default == DRIVE_LATTICE
    # and with the plan-consistency weight they were measured with
    from irpred.planning.registry import DRIVE_CONSISTENCY

    assert parser.parse_args(["drive"]).consistency == DRIVE_CONSISTENCY
    assert build_planner("cv-risk").consistency_weight == DRIVE_CONSISTENCY
    planner = build_planner("cv-risk")
    assert planner.lattice_config.n_speeds == LATTICE_PRESETS[DRIVE_LATTICE]["n_speeds"]


def test_a_recording_keeps_the_env_clock_at_another_policy_frequency(tmp_path: Path) -> None:
    # Regression (session 31): the recorder stamped frames at steps x 0.1 s and wrote videos at 10
    # fps whatever the env's frequency, so a 20 Hz episode's video ran at half speed.
    from irpred.planning.render import EpisodeRecorder

    cfg = DriveConfig(dt=0.05, max_duration_s=0.5)
    rec = EpisodeRecorder()
    run_episode(make_drive_env(cfg, continuous=False), RulePolicy("idm"), 3, drive_config=cfg, on_step=rec.on_step)
    assert rec.frequency == 20
    times = np.array([f.time for f in rec.frames])
    np.testing.assert_allclose(np.diff(times), 0.05)
    out = tmp_path / "e.gif"
    rec.write_video(out)
    with Image.open(out) as im:
        assert im.info["duration"] == 50  # ms per frame: the episode's own pace
    # a planner, whose scenes are 0.1 s apart, is refused at that frequency instead of being fed
    # histories on the wrong clock
    planner = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    with pytest.raises(PlanningError, match=r"the env steps at 20 Hz \(its policy_frequency\) but scenes are 0.1 s "
                                            r"apart .* or set its policy_frequency to 10"):
        run_episode(make_drive_env(cfg), planner, 3, drive_config=cfg)


def test_the_planner_policy_names_an_env_without_continuous_actions() -> None:
    # Regression (session 31): on a DiscreteMetaAction env (make_drive_env(continuous=False), or
    # gym.make("intersection-v0") as it comes) the policy's [acceleration, steering] failed inside
    # highway-env's step ("only 0-dimensional arrays can be converted to Python scalars").
    cfg = DriveConfig(max_duration_s=1.0)
    policy = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    with pytest.raises(PlanningError, match="env: HighwayPlannerPolicy needs a ContinuousAction env, got "
                                            "DiscreteMetaAction"):
        run_episode(make_drive_env(cfg, continuous=False), policy, 3, drive_config=cfg)


def test_the_planner_policy_refuses_an_env_whose_action_ranges_differ() -> None:
    # Regression (session 32): a ContinuousAction env at highway-env's default acceleration range
    # (-5, 5) read the policy's actions, normalised with DriveConfig's (-8, 4), scaled wrongly: a
    # commanded 0 m/s^2 was applied as +1.7 m/s^2, silently.
    import gymnasium as gym

    cfg = DriveConfig(max_duration_s=1.0)
    env = make_drive_env(cfg)
    policy = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    env.reset(seed=3)
    env.action_type.acceleration_range = (-5.0, 5.0)
    with pytest.raises(PlanningError, match=r"env: its ContinuousAction's acceleration_range \(-5.0, 5.0\) differs "
                                            r"from the policy's DriveConfig.acceleration_range \(-8.0, 4.0\)"):
        policy(env)
    env.action_type.acceleration_range = cfg.acceleration_range
    env.action_type.lateral = False
    with pytest.raises(PlanningError, match="needs a ContinuousAction with both controls"):
        policy(env)
    # a user's own env with highway-env's ContinuousAction drives once the policy is told its ranges
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        own = gym.make("intersection-v0", config={"action": {"type": "ContinuousAction"}, "policy_frequency": 10,
                                                  "simulation_frequency": 10}).unwrapped
    own.reset(seed=3)
    matched = DriveConfig(max_duration_s=1.0, acceleration_range=tuple(own.action_type.acceleration_range))
    action = build_policy("cv-risk", matched, lattice="small", num_threads=1)(own)
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)


def test_live_scenes_refuse_a_simulation_frequency_off_the_policy_clock() -> None:
    # Regression (session 32): highway-env's default simulation_frequency (15 Hz) under a 10 Hz policy
    # moves the road one 1/15 s frame per step, so the live histories were 1/15 s apart, labelled 0.1 s.
    import gymnasium as gym

    for simulation, ok in ((15, False), (25, False), (20, True), (10, True)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            env = gym.make("intersection-v0", config={"action": {"type": "ContinuousAction"}, "policy_frequency": 10,
                                                      "simulation_frequency": simulation}).unwrapped
        env.reset(seed=3)
        if ok:
            LiveSceneBuilder(env)
            continue
        with pytest.raises(PlanningError, match=rf"the env's simulation_frequency \({simulation} Hz\) is not a "
                                                rf"multiple of its policy_frequency \(10 Hz\): each step moves"):
            LiveSceneBuilder(env)


def test_drive_destinations_are_checked_before_the_first_episode(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): a --trace that is a folder, a --video whose parent is a file or a
    # colliding/invalid template failed after the episode with a bare OSError, and the episode never
    # reached --json
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("x")
    base = ["drive", "--planner", "idm", "--episodes", "1", "--seed", "3", "--max-duration", "0.3", "--quiet",
            "--json", str(tmp_path / "r.json")]
    for extra, says in ((["--trace", str(tmp_path / "adir")], "--trace: .*adir is a folder, not a file"),
                        (["--video", str(tmp_path / "afile" / "v.gif")], "--video: .*afile is a file, not a folder"),
                        (["--video", str(tmp_path / "{seed:s}.gif")], "--video: .* is not a valid path template"),
                        (["--out-dir", str(tmp_path / "afile")], "--out-dir: .*afile is a file, not a folder")):
        assert main(base + extra) == 2
        assert re.search(says, capsys.readouterr().err), extra
    assert not (tmp_path / "r.json").exists()
    assert main(["drive", "--merge", str(tmp_path / "r.json"), "--json", str(tmp_path / "m.json"),
                 "--out-dir", str(tmp_path / "afile")]) == 2  # before the merge, too
    assert "--out-dir:" in capsys.readouterr().err and not (tmp_path / "m.json").exists()
    with pytest.raises(ValueError, match="gives irpred-prob seed 1 and irpred-risk seed 1 the same file"):
        check_video_template(tmp_path / "{planner:.6}_{seed}.gif", ["irpred-prob", "irpred-risk"], [1, 2])


def test_the_episode_is_kept_when_its_trace_cannot_be_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # the record is written before the trace and the video, so a failure there loses no episode
    from irpred.planning import trace as trace_module

    def broken(self: object, path: Path) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(trace_module.EpisodeTracer, "write", broken)
    out = tmp_path / "r.json"
    with pytest.raises(OSError, match="disk full"):
        run_episodes(["cv-risk"], "intersection-v0", [3], out=out, progress=False, max_duration_s=0.3,
                     trace=tmp_path / "t.jsonl", build={"lattice": "small", "num_threads": 1})
    assert [e["seed"] for e in json.loads(out.read_text())["episodes"]] == [3]


def test_run_episode_refuses_a_drive_config_of_another_env_and_restores_observing() -> None:
    # Regression (session 32): DriveConfig(dt=0.2) on a 10 Hz env reported a 1 s episode as 2 s (and
    # scaled the jerk and the tracker), another env_id mislabelled the record; the env's observation
    # stayed switched off after the episode
    env = make_drive_env(DriveConfig(max_duration_s=0.5), continuous=False)
    policy = RulePolicy("idm")
    with pytest.raises(PlanningError, match=r"drive_config.dt: 0.2 s, but the env steps at 10 Hz"):
        run_episode(env, policy, 3, drive_config=DriveConfig(dt=0.2, max_duration_s=1.0))
    with pytest.raises(PlanningError, match=r"drive_config.env_id: 'merge-v0', but the env is 'intersection-v0'"):
        run_episode(env, policy, 3, drive_config=DriveConfig(env_id="merge-v0", max_duration_s=1.0))
    run_episode(env, policy, 3)
    obs, *_ = env.step(1)
    assert obs is not None


def test_collision_recorder_takes_the_partner_of_a_predicted_overlap() -> None:
    """Regression (session 33): highway-env flags most crashes as a predicted overlap (an ``impact`` set
    in the collision check, ``crashed`` only on the next step); the recorder missed those and took the
    first vehicle the crashed ego was checked against next frame, often tens of metres away, as the
    partner (18 of idm's 23 crashes on intersection-v0 seeds 1000-1059: wrong crash harm and kind)."""
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.kinematics import Vehicle

    from irpred.planning.highway import CollisionRecorder

    road = Road(RoadNetwork.straight_road_network(lanes=1, length=1000.0), np_random=np.random.default_rng(0))
    far = Vehicle(road, [200.0, 0.0], heading=0.0, speed=5.0)  # checked against the ego first
    partner = Vehicle(road, [106.5, 0.0], heading=0.0, speed=0.0)  # 0.5 m ahead after the ego's next move
    ego = Vehicle(road, [100.0, 0.0], heading=0.0, speed=10.0)
    road.vehicles = [far, ego, partner]
    with CollisionRecorder(ego) as collisions:
        road.step(0.1)  # no overlap yet, one predicted: the impact is set
        assert not ego.crashed and ego.impact is not None
        road.step(0.1)  # the impact is applied: both crashed
    assert ego.crashed and partner.crashed and not far.crashed
    assert collisions.partner is partner
    assert collisions.states is not None
    e_state, p_state = collisions.states
    assert (e_state["speed"], p_state["speed"]) == (10.0, 0.0) and p_state["x"] == 106.5


def test_summary_does_not_depend_on_the_order_of_the_episodes() -> None:
    """Regression (session 33): the crash-harm bootstrap drew index positions, so the same episodes
    in shard order (``irpred drive --merge`` printed its table from them) gave other harm intervals
    than in seed order (the file's summary, one run of all the seeds)."""
    base = {"planner": "x", "env": "e", "arrived": False, "mean_speed": 5.0, "duration_s": 3.0,
            "max_abs_jerk": 1.0, "min_ttc": 1.0, "partner": None, "cycle_ms": [1.0]}
    eps = [{**base, "seed": s, "crashed": s % 3 > 0, "crash_harm": 0.01 * s * (s % 3)} for s in range(12)]
    shard_order = eps[0::2] + eps[1::2]  # two shards merged: one after the other
    assert summarize(shard_order) == summarize(eps) == summarize(eps[::-1])


def test_min_ttc_counts_a_vehicle_closing_from_beyond_60_m() -> None:
    """Regression (session 33): vehicles more than 60 m away were left out, so two cars closing at
    40 m/s from 100 m (TTC 2.4 s, well inside the 10 s horizon) gave no TTC at all (inf)."""
    from types import SimpleNamespace

    from irpred.planning.highway import _min_ttc

    def car(x: float, heading: float, speed: float) -> SimpleNamespace:
        return SimpleNamespace(position=np.array([x, 0.0]), heading=heading, speed=speed, LENGTH=5.0, WIDTH=2.0)

    ego = car(0.0, 0.0, 20.0)
    env = SimpleNamespace(vehicle=ego, road=SimpleNamespace(vehicles=[ego, car(100.0, np.pi, 20.0)]))
    assert _min_ttc(env) == pytest.approx((100.0 - 3.5) / 40.0)
    env.road.vehicles = [ego, car(500.0, np.pi, 20.0)]  # 12.4 s away: beyond the horizon
    assert _min_ttc(env) == math.inf
    env.road.vehicles = [ego, car(3.0, np.pi, 0.0)]  # closer than 3.5 m: 0
    assert _min_ttc(env) == 0.0


def test_min_ttc_median_counts_episodes_without_a_conflict_as_infinite() -> None:
    """Regression (session 33): episodes whose min_ttc is null (no vehicle within the horizon: the
    calmest) were left out of the median, which moved it down (0.5 s for [0.5, 1.0, null])."""
    base = {"planner": "x", "env": "e", "crashed": False, "crash_harm": 0.0, "arrived": True, "mean_speed": 5.0,
            "duration_s": 3.0, "max_abs_jerk": 1.0, "partner": None, "cycle_ms": []}
    eps = [{**base, "seed": i, "min_ttc": t} for i, t in enumerate([0.5, 1.0, None])]
    assert summarize(eps)["x/e"]["min_ttc_median"] == 1.0
    assert summarize([*eps, {**base, "seed": 3, "min_ttc": None}])["x/e"]["min_ttc_median"] is None
    assert "| — |" in markdown_table(summarize([*eps, {**base, "seed": 3, "min_ttc": None}]))
    old = {k: v for k, v in base.items()}  # a record without the field: unknown, left out
    assert summarize([*eps[:2], {**old, "seed": 5}])["x/e"]["min_ttc_median"] == 0.75


def test_an_episode_shorter_than_one_step_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 33): --max-duration 0.04 ran round(0.4) = 0 steps and recorded a 0 s
    time-out at the initial speed, with no error."""
    with pytest.raises(PlanningError, match="max_duration_s: must be at least one step"):
        DriveConfig(max_duration_s=0.04)
    assert DriveConfig(max_duration_s=0.1).max_duration_s == 0.1
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--max-duration", "0.04", "--quiet"]) == 2
    assert "max_duration_s: must be at least one step" in capsys.readouterr().err


def test_closed_loop_script_fails_when_a_shard_fails(tmp_path: Path) -> None:
    """Regression (session 33): benches/closed_loop.sh waited for its shards with a bare `wait`, which
    returns 0 under `set -e` even when a shard failed, and merged whatever shard files existed."""
    import shutil
    import subprocess

    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    script = Path(__file__).resolve().parents[1] / "benches" / "closed_loop.sh"
    env = {**os.environ, "IRPRED": shutil.which("false") or "/bin/false", "OUT": str(tmp_path), "EPISODES": "1"}
    done = subprocess.run(["bash", str(script)], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode != 0
    assert "shard 0/2 failed" in done.stderr and "shard 1/2 failed" in done.stderr
    assert not (tmp_path / "intersection-v0.json").exists()


def test_closed_loop_script_passes_a_checkpoint(tmp_path: Path) -> None:
    """benches/closed_loop.sh's CHECKPOINT reaches every shard's `irpred drive` (session 34: evaluating
    a retrained checkpoint needed an edited copy of the script)."""
    import shutil
    import subprocess

    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    script = Path(__file__).resolve().parents[1] / "benches" / "closed_loop.sh"
    fake = tmp_path / "fake_irpred"
    fake.write_text(f'#!/usr/bin/env bash\necho "$@" >> {tmp_path / "calls.txt"}\nexit 1\n')
    fake.chmod(0o755)
    base = {**os.environ, "IRPRED": str(fake), "OUT": str(tmp_path / "out"), "EPISODES": "1"}
    for checkpoint, says in (("", None), ("runs/mine/best.safetensors", "--checkpoint runs/mine/best.safetensors")):
        (tmp_path / "calls.txt").unlink(missing_ok=True)
        done = subprocess.run(["bash", str(script)], env={**base, "CHECKPOINT": checkpoint}, capture_output=True,
                              text=True, timeout=60)
        assert done.returncode != 0  # the fake fails every shard: no merge
        calls = (tmp_path / "calls.txt").read_text().splitlines()
        assert len(calls) == 2 and all(c.startswith("drive --compare") for c in calls)
        assert all((says in c) if says else ("--checkpoint" not in c) for c in calls), calls


def test_markdown_table_shows_the_arrival_rate_to_three_places() -> None:
    """Regression (session 33): the table rounded the arrival rate to two places, so 254 arrivals in 300
    episodes (0.847, an 85 % target missed) read 0.85."""
    eps = [{"planner": "p", "env": "intersection-v0", "seed": i, "crashed": False, "arrived": i < 254,
            "crash_harm": 0.0, "duration_s": 10.0, "mean_speed": 7.0, "max_abs_jerk": 1.0, "min_ttc": None,
            "cycle_ms": [], "partner": None, "traffic_crashes": 0} for i in range(300)]
    row = markdown_table(summarize(eps)).splitlines()[2]
    assert "| 0.847 |" in row


def test_asymmetric_steering_range_bounds_the_tracker_on_both_sides() -> None:
    # Regression (session 34): the tracker clamps steering symmetrically and took the range's upper
    # limit, so with (-0.3, 0.6) it steered right up to 0.6 rad and highway-env clipped the action to
    # 0.3 rad without a word; a tracker passed in was not checked against the env's ranges at all.
    from irpred.planning.highway import HighwayPlannerPolicy
    from irpred.planning.tracking import TrackerConfig, TrajectoryTracker

    cfg = DriveConfig(steering_range=(-0.3, 0.6))
    policy = build_policy("cv-risk", cfg)
    assert policy.tracker.config.max_steering == pytest.approx(0.3)
    assert build_policy("cv-risk").tracker.config.max_steering == pytest.approx(math.pi / 4)
    planner = policy.planner
    for tracker, says in ((TrajectoryTracker(TrackerConfig(max_steering=0.5)), "max_steering"),
                          (TrajectoryTracker(TrackerConfig(max_steering=0.3, accel_range=(-9.0, 4.0))),
                           "accel_range"),
                          (TrajectoryTracker(TrackerConfig(max_steering=0.3, dt=0.05)), "dt")):
        with pytest.raises(PlanningError, match=f"^tracker: its {says}"):
            HighwayPlannerPolicy(planner, cfg, tracker=tracker)
    ok = TrajectoryTracker(TrackerConfig(max_steering=0.25, accel_range=(-6.0, 3.0)))
    assert HighwayPlannerPolicy(planner, cfg, tracker=ok).tracker is ok
