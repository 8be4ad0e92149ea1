"""Regressions of session 37's review of the planning inputs: a non-finite forecast is refused (not
pruned away), the route cache compares content, the policy plans once per env step and reads wrapped
envs, keep-clear zones may be an array, config values of the wrong type get a named error, and the
predict stage's timing holds the predictor alone."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import pytest
from test_planning import _scene

import irpred
from irpred.planning import (
    ConstantVelocityPredictor,
    CvUncertainty,
    LatticeConfig,
    Planner,
    PlanningError,
    ReferencePath,
    RestartModel,
    planning_risk_config,
    restart_accelerations,
)
from irpred.planning import planner as planner_module
from irpred.prediction import ScenePrediction
from irpred.risk import NonFiniteError, RiskConfig

ROUTE = np.array([[-10.0, 0.0], [200.0, 0.0]])
LATTICE = LatticeConfig.preset("small")


class _Glitchy:
    """The constant-velocity forecast with NaN (or inf) written into one field of one valid agent."""

    dt = 0.1

    def __init__(self, field: str, steps: Any, value: float = np.nan) -> None:
        self.cv, self.field, self.steps, self.value = ConstantVelocityPredictor(), field, steps, value

    def predict(self, scenes: Any) -> list[ScenePrediction]:
        out = self.cv.predict(scenes)
        getattr(out[0], self.field)[1, 0, self.steps] = self.value  # agent 1, valid
        return out


# ----------------------------------------------------------------------------- 1. non-finite forecasts


@pytest.mark.parametrize("field", ["means", "covariances", "yaw"])
@pytest.mark.parametrize("steps", [slice(None), 31])
def test_nan_forecast_of_a_valid_agent_is_refused_not_pruned_away(field: str, steps: Any) -> None:
    # Regression (session 37): a car standing in the AV's lane with a NaN forecast at every step was
    # dropped by the agent pruning (no distance is <= a NaN reach) and the plan drove through it at
    # 9.3 m/s; at one step the core refused it under the scorer's row, not the agent's slot
    scene = _scene([("car", 15.0, 0.0, 0.0, 0.0, 4.5, 1.8)])
    for prune in (True, False):
        planner = Planner(_Glitchy(field, steps), lattice_config=LATTICE, num_threads=1, prune_agents=prune)
        with pytest.raises(NonFiniteError, match=rf"ScenePrediction\.{field}\[1\]: .*scene slot 1"):
            planner.plan(scene, ROUTE)
    clean = Planner(ConstantVelocityPredictor(), lattice_config=LATTICE, num_threads=1).plan(scene, ROUTE)
    assert len(clean.forecast) == 1


def test_infinite_forecast_is_refused_by_scorer_inputs_and_invalid_agents_may_stay_nan() -> None:
    scene = _scene([("car", 15.0, 0.0, 0.0, 0.0, 4.5, 1.8), ("car", 30.0, 3.5, np.pi, 8.0, 4.5, 1.8)])
    prediction = _Glitchy("means", 5, np.inf).predict([scene])[0]
    with pytest.raises(ValueError, match=r"ScenePrediction\.means\[1\]") as info:  # a ValueError too
        prediction.scorer_inputs(scene)
    assert isinstance(info.value, irpred.NonFiniteError) and info.value.arg == "ScenePrediction.means"  # type: ignore[attr-defined]
    # an agent that was not predicted (valid False) keeps its NaN rows, and is left out
    ok = ConstantVelocityPredictor().predict([scene])[0]
    ok.valid[1] = False
    ok.means[1] = np.nan
    assert ok.scorer_inputs(scene).index.tolist() == [2]


def test_cv_uncertainty_refuses_nan_negative_and_malformed_coefficients() -> None:
    # Regression (session 37): a NaN coefficient made every valid agent's covariance NaN, and the planner
    # planned as if the road were empty (or failed with an IndexError naming nothing)
    for bad in [(float("nan"), 0.3, 0.1), (0.1, float("inf"), 0.1), (-1.0, 0.0, 0.0), (1.0, 2.0), "abc",
                (0.1, "x", 0.1), None]:
        with pytest.raises(ValueError, match="CvUncertainty.along"):
            CvUncertainty(along=bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="CvUncertainty.across"):
            CvUncertainty(across=bad)  # type: ignore[arg-type]
    assert CvUncertainty(along=[0, 1, 0]).along == (0.0, 1.0, 0.0)  # type: ignore[arg-type]  # a YAML list
    assert CvUncertainty() == CvUncertainty(along=(0.026, 0.320, 0.111), across=(0.026, 0.356, 0.056))
    CvUncertainty(along=(0.0, 0.0, 0.0), across=(0.0, 0.0, 0.0))  # zero is a (degenerate) uncertainty
    with pytest.raises(ValueError, match="uncertainty must be a CvUncertainty"):
        ConstantVelocityPredictor(uncertainty="bad")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt must be finite"):
        ConstantVelocityPredictor(dt=True)
    assert ConstantVelocityPredictor(steps=np.int64(50), dt=np.float32(0.1)).steps == 50  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- 2. the route cache


def test_route_changed_in_place_is_not_planned_along_its_old_content() -> None:
    # Regression (session 37): the route cache matched the array by identity, so a buffer reused from
    # one cycle to the next was planned along its old content
    scene = _scene(edges=(-40.0, 40.0))
    buf = ROUTE.copy()
    planner = Planner(ConstantVelocityPredictor(), lattice_config=LATTICE, num_threads=1)
    planner.plan(scene, buf)
    buf[:, 1] = 3.0  # the route now runs along y = 3
    stale = planner.plan(scene, buf)
    fresh = Planner(ConstantVelocityPredictor(), lattice_config=LATTICE, num_threads=1).plan(scene, buf.copy())
    assert stale.trajectory.tobytes() == fresh.trajectory.tobytes()
    assert abs(stale.trajectory[-1, 1] - 3.0) < 1.5
    # an unchanged route (the same array, an equal copy or a list) still reuses the resampled path
    ref = planner._reference(buf)
    assert planner._reference(buf) is ref and planner._reference(buf.copy()) is ref
    assert planner._reference(buf.tolist()) is ref
    assert planner._reference(ROUTE) is not ref
    given = ReferencePath(ROUTE)
    assert planner._reference(given) is given


# ----------------------------------------------------------------------------- 3. / 4. the policy


def _policy() -> Any:
    from irpred.planning.highway import DriveConfig, HighwayPlannerPolicy
    from irpred.planning.registry import build_planner

    cfg = DriveConfig("intersection-v0")
    return HighwayPlannerPolicy(build_planner("cv-risk", cfg, num_threads=1), cfg), cfg


def test_second_policy_call_in_one_env_step_records_no_duplicate_frame() -> None:
    # Regression (session 37): policy(env) twice in one step ("look, then act") recorded the frame
    # twice, every backward-difference velocity of the second scene was 0, and the action changed
    from irpred.planning.highway import LiveSceneBuilder, make_drive_env

    policy, cfg = _policy()
    env = make_drive_env(cfg)
    env.reset(seed=1000)
    for _ in range(6):
        env.step(policy(env))
    first = policy(env)
    scene, plan, cycles = policy.last_scene, policy.last_plan, len(policy.cycle_ms)
    second = policy(env)  # nothing stepped
    assert np.array_equal(first, second)
    assert policy.last_scene is scene and policy.last_plan is plan and len(policy.cycle_ms) == cycles
    speeds = np.hypot(scene.history[:, -1, 3], scene.history[:, -1, 4])
    assert speeds[0] > 1.0
    env.step(second)
    third = policy(env)  # the next step is planned again
    assert policy.last_scene is not scene and len(policy.cycle_ms) == cycles + 1 and third.shape == (2,)
    # the scene builder on its own: a second observe at the same env time replaces the frame
    builder = LiveSceneBuilder(env)
    builder.observe()
    env.step(np.zeros(2, dtype=np.float32))
    builder.observe()
    once = builder.scene()
    builder.observe()
    twice = builder.scene()
    assert np.array_equal(once.history, twice.history) and np.array_equal(once.history_mask, twice.history_mask)
    assert np.hypot(twice.history[0, -1, 3], twice.history[0, -1, 4]) > 1.0


def test_policy_drives_a_gymnasium_wrapped_env() -> None:
    # Regression (session 37): the env gym.make returns (wrapped) failed with "'OrderEnforcing' object
    # has no attribute 'vehicle'"
    import gymnasium as gym
    import highway_env  # noqa: F401

    policy, cfg = _policy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = gym.make("intersection-v0", config={
            "action": {"type": "ContinuousAction", "acceleration_range": cfg.acceleration_range,
                       "steering_range": cfg.steering_range},
            "policy_frequency": 10, "simulation_frequency": 10})
        env.reset(seed=1000)
        assert not hasattr(env, "vehicle")  # the wrapper forwards nothing
        wrapped = policy(env)
        unwrapped = _policy()[0](env.unwrapped)
        assert np.array_equal(wrapped, unwrapped)
        env.step(wrapped)
        env.step(policy(env))
    assert len(policy.cycle_ms) == 2


# ----------------------------------------------------------------------------- 5. keep-clear zones


def test_keep_clear_zones_may_be_a_numpy_array() -> None:
    # Regression (session 37): zones as an (M, 2) array failed on NumPy's ambiguous truth value
    scene = _scene([("car", 30.0, 3.5, np.pi, 8.0, 4.5, 1.8)])
    planner = Planner(ConstantVelocityPredictor(), lattice_config=LATTICE, num_threads=1, keep_clear=True)
    as_list = planner.plan(scene, ROUTE, keep_clear=[(5.0, 15.0)])
    as_array = planner.plan(scene, ROUTE, keep_clear=np.array([[5.0, 15.0]]))  # type: ignore[arg-type]
    assert as_array.candidate == as_list.candidate and len(as_array.candidates) == len(as_list.candidates)
    assert as_array.trajectory.tobytes() == as_list.trajectory.tobytes()
    none = planner.plan(scene, ROUTE)
    empty = planner.plan(scene, ROUTE, keep_clear=np.zeros((0, 2)))  # type: ignore[arg-type]
    assert empty.trajectory.tobytes() == none.trajectory.tobytes() and len(empty.candidates) == len(none.candidates)
    with pytest.raises(PlanningError, match="keep_clear"):
        planner.plan(scene, ROUTE, keep_clear=np.array([5.0, 15.0]))  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- 6. config validation


def test_lattice_durations_are_normalised_like_the_seed_deltas() -> None:
    # Regression (session 37): a list was stored (the config unhashable), an array failed on its truth
    # value, strings with a NumPy TypeError
    for name in ("durations", "seed_durations"):
        for given in ([1.0, 2.0], np.array([1.0, 2.0]), (1, 2)):
            cfg = LatticeConfig(**{name: given})
            assert getattr(cfg, name) == (1.0, 2.0) and isinstance(getattr(cfg, name), tuple)
            hash(cfg)
            assert cfg == LatticeConfig(**{name: (1.0, 2.0)})
        for bad in [("1", "2"), "12", (True,), 1.0, (float("nan"),), (-1.0,)]:
            with pytest.raises(PlanningError, match=f"LatticeConfig.{name}"):
                LatticeConfig(**{name: bad})
    with pytest.raises(PlanningError, match="LatticeConfig.durations"):
        LatticeConfig(durations=())
    assert LatticeConfig(seed_durations=()).seed_durations == ()
    assert LatticeConfig.preset("small").durations == (1.0, 2.0, 3.0, 4.0, 5.0)


def test_lattice_scalars_of_the_wrong_type_get_a_named_error() -> None:
    # Regression (session 37): dt="0.1" and max_offset="1" were raw TypeErrors, dt=True a 1 s step,
    # horizon_steps=np.int64(50) was refused
    for name in ("dt", "max_offset", "min_speed", "max_speed", "max_jerk", "lateral_time", "max_acceleration",
                 "max_curvature", "lateral_distance_min"):
        for bad in ("1", True, None):
            with pytest.raises(PlanningError, match=f"LatticeConfig.{name} must be a number"):
                LatticeConfig(**{name: bad})
    cfg = LatticeConfig(horizon_steps=np.int64(50), n_speeds=np.int32(3), n_offsets=np.int64(2))  # type: ignore[arg-type]
    assert (cfg.horizon_steps, cfg.n_speeds, cfg.n_offsets) == (50, 3, 2)
    assert all(type(v) is int for v in (cfg.horizon_steps, cfg.n_speeds, cfg.n_offsets))
    assert LatticeConfig(dt=np.float32(0.1)).dt == np.float32(0.1)  # type: ignore[arg-type]
    assert LatticeConfig(max_offset=1, max_speed=np.int64(12)).max_offset == 1  # type: ignore[arg-type]
    for bad in (np.bool_(True), 50.0):
        with pytest.raises(PlanningError, match="horizon_steps"):
            LatticeConfig(horizon_steps=bad)  # type: ignore[arg-type]


def test_planner_numbers_and_configs_of_the_wrong_type_get_a_named_error() -> None:
    # Regression (session 37): replan_hz="10" and probability_weight="12" were raw TypeErrors,
    # replan_hz=True a 1 Hz cycle, a dict lattice_config an AttributeError
    cv = ConstantVelocityPredictor()
    for name in ("replan_hz", "probability_weight"):
        for bad in ("10", True, np.bool_(False), None):
            with pytest.raises(PlanningError, match=f"{name}: must be a number"):
                Planner(cv, **{name: bad})
    assert Planner(cv, replan_hz=np.float32(5.0), probability_weight=np.int64(4)).replan_hz == 5.0  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="lattice_config: must be a LatticeConfig"):
        Planner(cv, lattice_config={"n_speeds": 3})  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="risk_config: must be a RiskConfig"):
        Planner(cv, risk_config="default")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="risk_config"):
        Planner(cv, risk_config={"w_risky": 1.0})  # type: ignore[arg-type]


def test_risk_config_as_a_dict_is_the_risk_config_the_core_would_make_of_it() -> None:
    # Regression (session 37): a dict was stored as it was, and objective="probability" failed after
    # scoring ('dict' object has no attribute 'w_risk'); the core takes dicts of RiskConfig fields
    scene = _scene([("car", 20.0, 3.5, np.pi, 8.0, 4.5, 1.8)])
    values = {"w_risk": 1.0, "w_speed": 0.1, "desired_speed": 9.0}
    for objective in ("risk", "probability"):
        from_dict = Planner(ConstantVelocityPredictor(), risk_config=values,  # type: ignore[arg-type]
                            lattice_config=LATTICE, objective=objective, num_threads=1)
        assert from_dict.risk_config == RiskConfig(**values)
        given = Planner(ConstantVelocityPredictor(), risk_config=RiskConfig(**values), lattice_config=LATTICE,
                        objective=objective, num_threads=1)
        a, b = from_dict.plan(scene, ROUTE), given.plan(scene, ROUTE)
        assert a.candidate == b.candidate and a.cost.tobytes() == b.cost.tobytes()
    # an empty dict is the planning default, as before
    assert Planner(ConstantVelocityPredictor(), risk_config={}).risk_config == planning_risk_config()  # type: ignore[arg-type]


def test_restart_model_window_steps_must_be_an_integer() -> None:
    # Regression (session 37): window_steps=2.5 was accepted and failed in restart_accelerations with an
    # IndexError; min_acceleration="1" was a raw TypeError
    scene = _scene([("car", 20.0, 3.5, np.pi, 8.0, 4.5, 1.8)])
    for bad in (2.5, True, "5", None):
        with pytest.raises(ValueError, match="RestartModel.window_steps"):
            RestartModel(window_steps=bad)  # type: ignore[arg-type]
    for name in ("min_acceleration", "max_acceleration", "max_speed"):
        with pytest.raises(ValueError, match=f"RestartModel.{name}: must be a number"):
            RestartModel(**{name: "1"})
    assert restart_accelerations(scene, RestartModel(window_steps=np.int64(5))).shape == (2,)  # type: ignore[arg-type]
    assert RestartModel(max_speed=float("inf")).max_speed == float("inf")  # no speed cap


# ----------------------------------------------------------------------------- 7. stage timings


def test_predict_timing_holds_the_predictor_not_the_reference_path(monkeypatch: pytest.MonkeyPatch) -> None:
    # Regression (session 37): timings_ms["predict"] included resampling the route into the
    # ReferencePath (1.1 ms for a 3 km route, more than the constant-velocity predictor's 0.3 ms)
    slow = 0.2

    class SlowPath(ReferencePath):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            time.sleep(slow)
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(planner_module, "ReferencePath", SlowPath)
    scene = _scene([("car", 20.0, 3.5, np.pi, 8.0, 4.5, 1.8)])
    plan = Planner(ConstantVelocityPredictor(), lattice_config=LATTICE, num_threads=1).plan(scene, ROUTE)
    t = plan.timings_ms
    assert t["predict"] < 0.5 * slow * 1e3 <= slow * 1e3 <= t["build"]
    assert sum(t[k] for k in ("predict", "build", "score", "select")) == pytest.approx(t["total"], rel=1e-9)


def test_regression_take_of_no_rows_is_an_empty_candidate_set() -> None:
    """Session 37: ``Candidates.take([])`` raised an IndexError (``np.asarray([])`` is float64)."""
    from irpred.planning import EgoState, LatticeConfig, ReferencePath, planning_candidates

    route = np.stack([np.linspace(0.0, 100.0, 101), np.zeros(101)], axis=1)
    cands = planning_candidates(ReferencePath(route), EgoState(0.0, 0.0, 0.0, 5.0), LatticeConfig.preset("small"))
    for rows in ([], np.array([], dtype=np.int64), np.zeros(len(cands), dtype=bool)):
        empty = cands.take(rows)
        assert len(empty) == 0 and empty.states.shape == (0, *cands.states.shape[1:])
    assert len(cands.take([0, 2])) == 2
