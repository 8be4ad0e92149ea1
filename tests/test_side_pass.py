"""irpred.planning.side_pass: when the route counts as blocked, and the wider lattice the planner then adds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_planning import STRAIGHT, _scene

from irpred.cli import main
from irpred.planning import (
    BlockedRouteTimer,
    ConstantVelocityPredictor,
    EgoState,
    LatticeConfig,
    Planner,
    PlanningError,
    ReferencePath,
    SidePassConfig,
    planning_risk_config,
    route_blocker,
)
from irpred.planning.highway import DriveConfig
from irpred.planning.registry import DRIVE_SIDE_PASS, build_policy

ROUTE = ReferencePath(STRAIGHT)


def _standing_car(x: float, y: float = 0.0, yaw: float = 0.0, speed: float = 0.0) -> tuple:
    return ("car", x, y, yaw, speed, 5.0, 2.0)


def test_config_names_a_bad_field() -> None:
    for field, bad in (("wait_s", 0.0), ("ahead_m", float("inf")), ("lateral_m", -1.0), ("clear_m", True),
                       ("max_offset", "3"), ("n_offsets", 1), ("n_offsets", 3.0)):
        with pytest.raises(PlanningError, match=f"SidePassConfig.{field}"):
            SidePassConfig(**{field: bad})  # type: ignore[arg-type]


def test_side_pass_lattice_is_the_base_with_wider_offsets_and_a_longer_blend() -> None:
    base = LatticeConfig.preset("small", start_accelerations=(-3.0, 2.0))
    wide = SidePassConfig().lattice(base)
    assert (wide.max_offset, wide.n_offsets, wide.lateral_distance_min) == (3.5, 9, 10.0)
    assert wide.start_accelerations == ()
    assert (wide.n_speeds, wide.durations, wide.max_curvature) == (base.n_speeds, base.durations, base.max_curvature)


def test_route_blocker_is_the_nearest_standing_car_ahead_on_the_route() -> None:
    cfg = SidePassConfig()
    assert route_blocker(_scene([]), ROUTE, cfg) is None
    ahead = route_blocker(_scene([_standing_car(12.0), _standing_car(18.0)], ego_speed=0.0), ROUTE, cfg)
    assert ahead == pytest.approx(50.0 + 12.0)  # arc length from the route's start at x = -50
    # a crashed car at an angle, its centre 2.3 m off the route: its box still reaches the AV's path
    assert route_blocker(_scene([_standing_car(12.0, 2.3, 1.2)]), ROUTE, cfg) is not None
    for agents in ([_standing_car(12.0, 3.5)],           # in the next lane (box 1 m past the route's 2.5 m)
                   [_standing_car(12.0, speed=2.0)],     # moving
                   [_standing_car(-8.0)],                # behind
                   [_standing_car(25.0)]):               # beyond ahead_m
        assert route_blocker(_scene(agents), ROUTE, cfg) is None, agents
    scene = _scene([_standing_car(12.0)])
    scene.history_mask[1, -1] = False  # not observed now
    assert route_blocker(scene, ROUTE, cfg) is None


def test_timer_turns_on_after_the_wait_and_off_once_past_the_blocker() -> None:
    timer = BlockedRouteTimer(SidePassConfig(wait_s=1.0), dt=0.1)
    blocked = _scene([_standing_car(12.0)], ego_speed=0.0)
    answers = [timer.update(blocked, ROUTE, 0.0) for _ in range(10)]
    assert answers == [False] * 9 + [True]  # 10 cycles of 0.1 s: 1 s
    # on while the AV drives past (a manoeuvre begun is finished), off 10 m past the blocker
    for x, expected in ((5.0, True), (15.0, True), (21.0, True), (23.0, False)):
        moved = _scene([_standing_car(12.0 - x)], ego_speed=3.0)
        moved.origin[:] = [x, 0.0, 0.0]
        assert timer.update(moved, ROUTE, 3.0) is expected, x
    assert not timer.active and timer.waited_s == 0.0


def test_timer_restarts_the_wait_when_the_av_moves_or_the_blocker_goes() -> None:
    timer = BlockedRouteTimer(SidePassConfig(wait_s=1.0), dt=0.1)
    blocked = _scene([_standing_car(12.0)], ego_speed=0.0)
    for _ in range(8):
        timer.update(blocked, ROUTE, 0.0)
    assert timer.waited_s == pytest.approx(0.8)
    assert not timer.update(blocked, ROUTE, 1.0)  # the AV creeps on: the wait starts again
    assert timer.waited_s == 0.0
    for _ in range(8):
        timer.update(blocked, ROUTE, 0.0)
    assert not timer.update(_scene([], ego_speed=0.0), ROUTE, 0.0)  # the car has gone
    assert timer.waited_s == 0.0
    timer.update(blocked, ROUTE, 0.0)
    timer.reset()
    assert timer.waited_s == 0.0 and not timer.active
    with pytest.raises(PlanningError, match="ego_speed"):
        timer.update(blocked, ROUTE, float("nan"))
    with pytest.raises(PlanningError, match="dt"):
        BlockedRouteTimer(dt=0.0)


def _planner(side_pass: SidePassConfig | None) -> Planner:
    lat = LatticeConfig.preset("small", max_speed=11.0)
    return Planner(ConstantVelocityPredictor(), lattice_config=lat, num_threads=1, side_pass=side_pass,
                   risk_config=planning_risk_config(desired_speed=8.0, lattice=lat))


def test_a_blocked_route_adds_the_side_pass_family_and_the_planner_takes_it_past_a_standing_car() -> None:
    # the AV stands 15 m behind a standing car in its lane (room for a 3 m move within the curvature
    # limit before it); the lane to its left is free
    scene = _scene([_standing_car(15.0)], ego_speed=0.0)
    planner = _planner(SidePassConfig())
    stay = planner.plan(scene, STRAIGHT, ego_speed=0.0)
    assert "side-pass" not in stay.candidates.family_names
    assert stay.trajectory[:, 0].max() < 15.0 - 5.0 + 0.5  # behind the car: the +-1 m offsets cannot pass it
    passing = planner.plan(scene, STRAIGHT, ego_speed=0.0, route_blocked=True)
    assert passing.family == "side-pass", passing.summary()
    family = passing.candidates.family == passing.candidates.family_names.index("side-pass")
    assert np.abs(passing.candidates.end_offset[family]).max() == pytest.approx(3.5)
    assert passing.trajectory[-1, 0] > 15.0 + 5.0 and passing.trajectory[-1, 1] > 2.5  # past it, on the left
    car = np.array([15.0, 0.0])
    near = np.abs(passing.trajectory[:, 0] - car[0]) < 5.0  # beside the car: the boxes do not touch
    assert (passing.trajectory[near, 1] > 2.0).all()
    assert passing.scores.validity[passing.candidate] == 10
    # the same family as a planner call builds it
    wide = planner.side_pass_candidates(ROUTE, EgoState(0.0, 0.0, 0.0, 0.0))
    assert wide.family_names == ("side-pass",) and len(wide) == family.sum()


def test_route_blocked_needs_a_side_pass_config_and_a_bool() -> None:
    scene = _scene([_standing_car(8.0)], ego_speed=0.0)
    with pytest.raises(PlanningError, match="route_blocked: the planner has no side_pass"):
        _planner(None).plan(scene, STRAIGHT, route_blocked=True)
    with pytest.raises(PlanningError, match="route_blocked: must be a bool"):
        _planner(SidePassConfig()).plan(scene, STRAIGHT, route_blocked="yes")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="side_pass: must be a SidePassConfig"):
        Planner(ConstantVelocityPredictor(), side_pass=True)  # type: ignore[arg-type]
    assert _planner(SidePassConfig(wait_s=2.0)).with_options(score_all=True).side_pass == SidePassConfig(wait_s=2.0)


def test_side_pass_option_reaches_the_policy_and_the_results(tmp_path: Path) -> None:
    cfg = DriveConfig()
    off = build_policy("cv-risk", cfg, lattice="small")
    assert (off.planner.side_pass is not None) is DRIVE_SIDE_PASS[cfg.env_id]
    on = build_policy("cv-risk", cfg, lattice="small", side_pass=True)
    assert on.planner.side_pass == SidePassConfig()
    out = tmp_path / "r.json"
    assert main(["drive", "--planner", "cv-risk", "--side-pass", "on", "--episodes", "1", "--seed", "3",
                 "--max-duration", "1", "--json", str(out), "--quiet"]) == 0
    assert json.loads(out.read_text())["config"]["side_pass"] is True
    rule = tmp_path / "idm.json"
    assert main(["drive", "--planner", "idm", "--episodes", "1", "--seed", "3", "--max-duration", "1",
                 "--json", str(rule), "--quiet"]) == 0
    assert json.loads(rule.read_text())["config"]["side_pass"] is None  # rule policies do not plan
