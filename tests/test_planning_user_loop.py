"""Session 38: irpred as a highway-env user drives it: their own gymnasium wrappers, planner inputs, lattice
settings."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import OrderEnforcing, RecordEpisodeStatistics, TimeLimit

from irpred.planning.highway import (
    DriveConfig,
    HighwayPlannerPolicy,
    conflict_zones,
    make_drive_env,
    route_polyline,
    run_episode,
)
from irpred.planning.registry import build_policy
from irpred.planning.render import EpisodeRecorder


class _CheckedObservation(gym.ObservationWrapper):  # type: ignore[type-arg]
    """A user's observation wrapper: it reads every observation the env returns."""

    def observation(self, observation: object) -> object:
        assert observation is not None, "the wrapper got no observation"
        return observation


def _record(result: object) -> dict[str, object]:
    out = result.to_json()  # type: ignore[attr-defined]
    out.pop("cycle_ms")
    return out


def test_session_38_run_episode_drives_a_wrapped_env_like_the_bare_one() -> None:
    # Regression (session 38): run_episode, route_polyline and conflict_zones read highway-env's
    # attributes off the env as given, and gymnasium 1.x wrappers forward none: "'TimeLimit' object
    # has no attribute 'observation_type'" / "... 'road'". A wrapped env is now stepped through its
    # wrappers and read unwrapped; the episode is the bare env's, bit for bit.
    cfg = DriveConfig("intersection-v0", max_duration_s=1.5)
    policy = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    bare_env = make_drive_env(cfg)
    bare = _record(run_episode(bare_env, policy, 1000))
    bare_env.reset(seed=1000)
    route, zones = route_polyline(bare_env), conflict_zones(bare_env)
    for wrap in (OrderEnforcing, RecordEpisodeStatistics, _CheckedObservation):
        env = wrap(make_drive_env(cfg))
        recorder = EpisodeRecorder()
        # without drive_config: the unwrapped env's own config (max_duration_s 1.5), not DriveConfig()'s 30 s
        assert _record(run_episode(env, policy, 1000, on_step=recorder.on_step)) == bare, wrap
        assert len(recorder.frames) == round(bare["duration_s"] / cfg.dt)  # type: ignore[operator]
        env.reset(seed=1000)
        np.testing.assert_array_equal(route_polyline(env), route)
        assert conflict_zones(env) == zones


def test_session_38_a_time_limit_ends_the_episode_as_a_time_out() -> None:
    # a TimeLimit shorter than max_duration_s truncates the episode: it ends there (it was stepped on
    # past the truncation, which gymnasium's API forbids, and reported the full duration)
    cfg = DriveConfig("intersection-v0", max_duration_s=2.0)
    policy = build_policy("cv-risk", cfg, lattice="small", num_threads=1)
    result = run_episode(TimeLimit(make_drive_env(cfg), max_episode_steps=4), policy, 1000)
    assert result.duration_s == pytest.approx(0.4)
    assert not result.crashed and not result.arrived
    assert len(policy.cycle_ms) == 4


def test_session_38_a_wrapped_env_keeps_observing_during_the_episode() -> None:
    # only a bare env has its observation switched off for speed: a wrapper may read it
    cfg = DriveConfig("intersection-v0", max_duration_s=0.3)
    env = _CheckedObservation(make_drive_env(cfg))
    policy = HighwayPlannerPolicy(build_policy("cv-risk", cfg, lattice="small", num_threads=1).planner, cfg)
    run_episode(env, policy, 3)  # the wrapper's assert would fail on a None observation
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert obs is not None


def test_session_38_a_rule_policy_names_an_env_without_discrete_meta_actions() -> None:
    # Regression (session 38): RulePolicy("idm") on make_drive_env's default ContinuousAction env
    # failed with "'RoutedContinuousAction' object has no attribute 'actions_indexes'"
    from irpred.planning.highway import RulePolicy
    from irpred.planning.lattice import PlanningError

    cfg = DriveConfig(max_duration_s=0.3)
    for name in ("idm", "yield"):
        with pytest.raises(PlanningError, match=rf"env: RulePolicy\('{name}'\) needs highway-env's DiscreteMetaAction "
                                                r"env .*got RoutedContinuousAction; make it with make_drive_env"):
            run_episode(make_drive_env(cfg), RulePolicy(name), 3)
        assert not run_episode(OrderEnforcing(make_drive_env(cfg, continuous=False)), RulePolicy(name), 3).crashed


def test_session_38_plan_refuses_an_ego_acceleration_beyond_the_lattice_limit() -> None:
    # Regression (session 38): Planner.plan(ego_acceleration=100) was taken: the jerk filter kept 8 of
    # 1,552 candidates and the plan reached 39 m/s in 0.3 s. The rule is LatticeConfig.start_accelerations':
    # |a| <= lattice_config.max_acceleration; a string was a raw TypeError.
    import sys
    from pathlib import Path

    from irpred.planning.lattice import LatticeConfig, PlanningError
    from irpred.planning.planner import Planner
    from irpred.planning.predictors import ConstantVelocityPredictor

    sys.path.insert(0, str(Path(__file__).parent))
    from test_planning import STRAIGHT, _scene

    planner = Planner(ConstantVelocityPredictor(), lattice_config=LatticeConfig.preset("small"), num_threads=1)
    scene = _scene()
    for ok in (-8.0, 0.0, 8.0):
        planner.plan(scene, STRAIGHT, ego_acceleration=ok)
    for bad in (100.0, -8.5):
        with pytest.raises(PlanningError, match=r"^ego_acceleration: must lie within "
                                                r"\+-lattice_config.max_acceleration "
                                                rf"\(8 m/s\^2\), got {bad:g}$"):
            planner.plan(scene, STRAIGHT, ego_acceleration=bad)
    for name in ("ego_speed", "ego_acceleration", "ego_yaw"):
        with pytest.raises(PlanningError, match=rf"^{name}: must be a finite number, got '3'"):
            planner.plan(scene, STRAIGHT, **{name: "3"})  # type: ignore[arg-type]


def test_session_38_the_policy_keeps_its_acceleration_within_a_tighter_lattice_limit() -> None:
    # the policy passes its last commanded acceleration, clipped to +-4 m/s^2 and to the lattice's
    # limit: a lattice with max_acceleration 0.1 drives instead of being refused mid-episode
    from irpred.planning.lattice import LatticeConfig
    from irpred.planning.planner import Planner, planning_risk_config
    from irpred.planning.predictors import ConstantVelocityPredictor

    cfg = DriveConfig("intersection-v0", max_duration_s=2.0)
    lat = LatticeConfig.preset("small", max_acceleration=0.1)
    planner = Planner(ConstantVelocityPredictor(), lattice_config=lat, num_threads=1,
                      risk_config=planning_risk_config(desired_speed=cfg.desired_speed, lattice=lat))
    seen: list[float] = []
    original = planner.plan

    def plan(*args: object, **kwargs: object) -> object:
        seen.append(float(kwargs["ego_acceleration"]))  # type: ignore[arg-type]
        return original(*args, **kwargs)  # type: ignore[arg-type]

    planner.plan = plan  # type: ignore[method-assign]
    run_episode(make_drive_env(cfg), HighwayPlannerPolicy(planner, cfg), 1000)
    assert len(seen) == 20 and max(abs(a) for a in seen) <= 0.1


def test_session_38_one_end_speed_is_min_speed_and_one_offset_the_route_as_documented() -> None:
    # LatticeConfig's docs said "n_speeds end speeds in [min_speed, max_speed]": n_speeds=1 builds
    # min_speed alone (the default 0: stopping candidates only), n_offsets=1 offset 0 (not -max_offset);
    # the docstring now says so, and this holds the code to it
    from irpred.planning.lattice import EgoState, LatticeConfig, ReferencePath, frenet_lattice

    ref = ReferencePath(np.array([[-10.0, 0.0], [200.0, 0.0]]))
    ego = EgoState(0.0, 0.0, 0.0, 8.0)
    doc = LatticeConfig.__doc__ or ""
    assert "``n_speeds=1`` is min_speed alone" in doc and "``n_offsets=1`` is offset 0 alone" in doc
    one = frenet_lattice(ref, ego, LatticeConfig(n_speeds=1, n_offsets=1, durations=(2.0,)))
    assert one.end_speed.tolist() == [0.0] and one.end_offset.tolist() == [0.0]
    assert one.states[0, -1, 3] == 0.0  # it stops
    cruise = frenet_lattice(ref, ego, LatticeConfig(n_speeds=1, min_speed=9.0, max_speed=9.0, n_offsets=2,
                                                    max_offset=1.0, durations=(2.0,)))
    assert cruise.end_speed.tolist() == [9.0, 9.0] and cruise.end_offset.tolist() == [-1.0, 1.0]


def test_session_38_run_episode_takes_a_plain_function_as_its_policy() -> None:
    # Regression (session 38): run_episode's docs say "policy (policy(env) -> action)", but it called
    # policy.reset and read policy.cycle_ms: a function was "'function' object has no attribute 'reset'"
    cfg = DriveConfig("intersection-v0", max_duration_s=0.5)
    calls: list[object] = []

    def idle(env: object) -> int:
        calls.append(env)
        return 1  # DiscreteMetaAction's IDLE

    env = make_drive_env(cfg, continuous=False)
    result = run_episode(env, idle, 3)
    assert result.duration_s == pytest.approx(0.5) and result.cycle_ms == []
    assert len(calls) == 5 and all(c is env for c in calls)


def test_session_38_an_episode_does_not_depend_on_an_intersection_episode_driven_before(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Regression (session 38): intersection-v0's reset overwrites highway-env's IDMVehicle class
    # attributes (DISTANCE_WANTED, COMFORT_ACC_MAX / MIN) for the whole process, so a merge-v0 episode
    # driven after an intersection-v0 one in the same process met other traffic than the same seed in a
    # fresh process. run_episode now restores highway-env's defaults before each reset.
    from highway_env.vehicle.behavior import IDMVehicle

    from irpred.data.highway import IDM_CLASS_DEFAULTS

    # from highway-env's own values, whatever earlier tests of this process left (without this the
    # test passed with the fix removed after any intersection-v0 test: session 38's review)
    for name, value in IDM_CLASS_DEFAULTS.items():
        monkeypatch.setattr(IDMVehicle, name, value)
    merge = DriveConfig("merge-v0", max_duration_s=6.0)
    policy = build_policy("cv-risk", merge, lattice="small", num_threads=1)
    first = _record(run_episode(make_drive_env(merge), policy, 3))
    cross = DriveConfig("intersection-v0", max_duration_s=0.2)
    run_episode(make_drive_env(cross), build_policy("cv-risk", cross, lattice="small", num_threads=1), 3)
    assert IDMVehicle.DISTANCE_WANTED != IDM_CLASS_DEFAULTS["DISTANCE_WANTED"]  # what intersection-v0 left
    assert _record(run_episode(make_drive_env(merge), policy, 3)) == first
