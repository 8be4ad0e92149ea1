"""irpred.planning: the lattice's geometry, the planner on scenes where the right choice is obvious,
the tracker on highway-env's own vehicle model, the predictor -> scorer bridge, and bad input."""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pytest

from irpred.planning import (
    Candidates,
    ConstantVelocityPredictor,
    EgoState,
    LatticeConfig,
    Planner,
    PlanningError,
    ReferencePath,
    TrackerConfig,
    TrajectoryTracker,
    frenet_lattice,
    grid_candidates,
    planning_candidates,
    planning_risk_config,
    seeded_candidates,
)
from irpred.scene import AGENT_TYPES, MAP_TYPES, Scene, SceneMeta

STRAIGHT = np.array([[-50.0, 0.0], [200.0, 0.0]])


def _circle(radius: float, n: int = 400, turn: float = np.pi) -> np.ndarray:
    a = np.linspace(-np.pi / 2, -np.pi / 2 + turn, n)
    return np.stack([radius * np.cos(a), radius * np.sin(a) + radius], axis=1)


# ------------------------------------------------------------------------------------ reference


def test_reference_path_projects_back_what_it_maps() -> None:
    ref = ReferencePath(_circle(20.0))
    s = np.linspace(1.0, ref.length - 1.0, 30)
    d = np.linspace(-2.0, 2.0, 30)
    s2, d2 = ref.project(ref.to_cartesian(s, d))
    np.testing.assert_allclose(s2, s, atol=0.05)
    np.testing.assert_allclose(d2, d, atol=0.02)
    mid = (ref.s > 5) & (ref.s < ref.length - 5)
    np.testing.assert_allclose(ref.curvature[mid], 1 / 20.0, rtol=0.03)  # counter-clockwise = left = positive


def test_reference_path_pickled_without_its_derived_arrays_still_builds_and_projects() -> None:
    # regression: a path pickled before the contiguous x/y columns were stored unpickled without
    # them, and the lattice build and `project` then failed with AttributeError
    ref = ReferencePath(_circle(20.0))
    state = dict(ref.__dict__)
    for name in ("_x", "_y"):
        del state[name]
    state["_xy_norm2"] = (ref.xy**2).sum(axis=1)  # what releases before the Rust projection stored
    old = ReferencePath.__new__(ReferencePath)
    old.__setstate__(state)
    again = pickle.loads(pickle.dumps(ref))
    pts = ref.to_cartesian(np.linspace(1.0, 30.0, 7), np.linspace(-1.0, 1.0, 7))
    for path in (old, again):
        np.testing.assert_array_equal(path.project(pts)[0], ref.project(pts)[0])
        np.testing.assert_array_equal(path.project(pts)[1], ref.project(pts)[1])
        assert path._x.flags.c_contiguous and path._y.flags.c_contiguous
        np.testing.assert_array_equal(path._x, ref._x)
    ego = EgoState(0.0, 0.0, 0.0, 5.0)
    np.testing.assert_array_equal(frenet_lattice(old, ego, LatticeConfig()).states,
                                  frenet_lattice(ref, ego, LatticeConfig()).states)


@pytest.mark.parametrize("points", [np.zeros((1, 2)), np.zeros((5, 3)), np.zeros((4, 2)), [[0, 0], [np.nan, 1]]])
def test_reference_path_rejects_degenerate_routes(points: object) -> None:
    with pytest.raises(PlanningError, match="route"):
        ReferencePath(points)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ lattice


def test_lattice_reaches_its_end_speeds_and_offsets_and_starts_at_the_ego() -> None:
    ref = ReferencePath(STRAIGHT)
    ego = EgoState(0.0, 0.3, 0.0, 8.0)
    cfg = LatticeConfig()
    cand = frenet_lattice(ref, ego, cfg)
    assert 900 <= len(cand) <= cfg.size  # a few jerk-infeasible ones are dropped
    states = cand.states
    assert states.shape[1:] == (cfg.horizon_steps, 4) and np.all(np.isfinite(states))
    # continuity with the current state: the first step is one step of motion ahead, same heading
    step = np.hypot(states[:, 0, 0] - ego.x, states[:, 0, 1] - ego.y)
    assert np.all(np.abs(step - 8.0 * cfg.dt) < 0.35)
    assert np.all(np.abs(states[:, 0, 2]) < 0.05)
    # end speeds are reached at the duration and held; end offsets are reached once the blend is driven
    t = (np.arange(cfg.horizon_steps) + 1) * cfg.dt
    for c in range(0, len(cand), 37):
        after = t >= cand.duration[c] + 1e-9
        np.testing.assert_allclose(states[c, after, 3], cand.end_speed[c], rtol=0.03, atol=1e-6)  # + lateral motion
        if cand.end_speed[c] >= 4.0:
            assert abs(states[c, -1, 1] - cand.end_offset[c]) < 1e-6
    assert np.all(states[..., 3] >= 0.0)  # a braking candidate stops, it never reverses
    stop = np.flatnonzero(cand.end_speed == 0.0)
    assert len(stop) and np.all(np.diff(states[stop, :, 0], axis=1) >= -1e-9)


def test_lattice_follows_a_curved_route_within_the_curvature_limit() -> None:
    ref = ReferencePath(_circle(15.0))
    p, h, _ = ref.frame_at(5.0)
    cand = frenet_lattice(ref, EgoState(float(p[0]), float(p[1]), float(h), 7.0), LatticeConfig.preset("small"))
    xy = cand.states[..., :2]
    yaw = np.unwrap(cand.states[..., 2], axis=1)
    ds = np.hypot(*np.diff(xy, axis=1).transpose(2, 0, 1))
    moving = ds > 0.05
    kappa = np.abs(np.diff(yaw, axis=1))[moving] / ds[moving]
    assert np.percentile(kappa, 99) < LatticeConfig().max_curvature
    _, d = ref.project(xy[cand.end_offset == 0.0][:, -1])
    assert np.all(np.abs(d) < 0.1)  # the zero-offset candidates stay on the route


def test_lattice_presets_have_their_sizes() -> None:
    sizes = {name: LatticeConfig.preset(name).size for name in ("small", "default", "large", "xl")}
    assert sizes == {"small": 250, "default": 1000, "large": 4000, "xl": 10000}
    with pytest.raises(PlanningError, match="preset"):
        LatticeConfig.preset("huge")
    with pytest.raises(PlanningError, match="n_speeds"):
        LatticeConfig(n_speeds=0)
    # Regression (session 31): NaN seed deltas were accepted (NaN candidate states), and a lattice
    # of 10^9 end speeds was accepted until the allocation.
    for name in ("seed_speed_deltas", "seed_offset_deltas"):
        with pytest.raises(PlanningError, match=f"LatticeConfig.{name} must be finite"):
            LatticeConfig(**{name: (0.0, float("nan"))})
        with pytest.raises(PlanningError, match=f"LatticeConfig.{name} must be numbers"):
            LatticeConfig(**{name: ("fast",)})
    assert LatticeConfig(seed_speed_deltas=[1, 2]).seed_speed_deltas == (1.0, 2.0)  # a YAML list
    with pytest.raises(PlanningError, match="states"):
        LatticeConfig(n_speeds=10**9)
    LatticeConfig.preset("xl", horizon_steps=80)  # 800,000 states: well inside the limit


def test_a_zero_width_range_or_a_repeated_duration_builds_each_candidate_once_session_39() -> None:
    # Regression (session 39): max_offset=0 with 5 offsets built 5 copies of every candidate (970 for 194),
    # min_speed = max_speed with 25 speeds 25 copies, durations (2, 2) 2 copies: n times the scoring work
    ref, ego = ReferencePath(STRAIGHT), EgoState(0.0, 0.0, 0.0, 8.0)
    for wide, narrow in ((dict(max_offset=0.0), dict(n_offsets=1)),
                         (dict(min_speed=8.0, max_speed=8.0), dict(min_speed=8.0, max_speed=8.0, n_speeds=1)),
                         (dict(durations=(2.0, 3.0, 2.0)), dict(durations=(2.0, 3.0)))):
        got, want = frenet_lattice(ref, ego, LatticeConfig(**wide)), frenet_lattice(ref, ego, LatticeConfig(**narrow))
        assert len(got) == len(want) and np.array_equal(got.states, want.states), wide
        both = planning_candidates(ref, ego, LatticeConfig(**wide))
        assert len(both) == len(want) and np.array_equal(both.states, want.states), wide
    # distinct values are built as before, in the same order
    cfg = LatticeConfig(n_speeds=4, n_offsets=3, durations=(3.0, 1.0))
    got = frenet_lattice(ref, ego, cfg)
    direct = grid_candidates(ref, ego, np.linspace(0, 12, 4), np.linspace(-1, 1, 3), [3.0, 1.0], cfg)
    assert np.array_equal(got.states, direct.states) and np.array_equal(got.end_speed, direct.end_speed)


def test_seeded_candidates_surround_each_predicted_future() -> None:
    ref = ReferencePath(STRAIGHT)
    t = (np.arange(50) + 1) * 0.1
    futures = np.stack([np.stack([4.0 * t, np.zeros(50)], 1), np.stack([9.0 * t, np.full(50, 0.5)], 1)])
    cand = seeded_candidates(ref, EgoState(0.0, 0.0, 0.0, 6.0), futures, LatticeConfig())
    assert set(cand.family_names) == {"prediction:0", "prediction:1"}
    for k, (v, d) in enumerate(((4.0, 0.0), (9.0, 0.5))):
        mine = cand.family == cand.family_names.index(f"prediction:{k}")
        assert abs(np.median(cand.end_speed[mine]) - v) < 0.3 and abs(np.median(cand.end_offset[mine]) - d) < 1e-9


def test_seeds_take_the_last_seconds_progress_at_any_step_session_39() -> None:
    # Regression (session 39): the seed's end speed was the progress over the last 10 steps, documented as
    # the last second's: at dt 0.2 s a future that braked to 3 m/s a second before its end was seeded at
    # 3.7 m/s (the last 2 s)
    ref = ReferencePath(STRAIGHT)
    for dt, steps in ((0.1, 50), (0.2, 25), (0.5, 10)):
        t = (np.arange(steps) + 1) * dt
        v = np.where(t > 4.0 + 1e-9, 3.0, 8.0 - t)  # braking, then 3 m/s over the last second
        x = np.cumsum(v * dt)
        cfg = LatticeConfig(dt=dt, horizon_steps=steps, seed_speed_deltas=(0.0,), seed_offset_deltas=(0.0,))
        cand = seeded_candidates(ref, EgoState(0.0, 0.0, 0.0, 8.0), np.stack([x, np.zeros(steps)], 1)[None], cfg)
        np.testing.assert_allclose(cand.end_speed, 3.0, atol=1e-9, err_msg=str(dt))


def test_planning_candidates_are_the_two_families_bit_for_bit() -> None:
    # one pass over both families must give exactly what building them apart and concatenating gives
    ref = ReferencePath(_circle(30.0, turn=np.pi / 2))
    p, h = ref.frame_at(12.0)[:2]
    ego = EgoState(float(p[0]) + 0.3, float(p[1]), float(h) + 0.05, 6.5, 0.4)
    t = (np.arange(50) + 1) * 0.1
    futures = np.stack([ref.to_cartesian(12.0 + v * t, np.full(50, d)) for v, d in ((3.0, 0.0), (7.0, 0.4))])
    futures[1, 10] = np.nan  # a non-finite future is skipped by both
    cfg = LatticeConfig.preset("small")
    both = planning_candidates(ref, ego, cfg, futures)
    apart = Candidates.concatenate([frenet_lattice(ref, ego, cfg), seeded_candidates(ref, ego, futures, cfg)])
    for name in ("states", "end_speed", "end_offset", "duration", "family"):
        assert getattr(both, name).tobytes() == getattr(apart, name).tobytes(), name
    assert both.family_names == apart.family_names == ("lattice", "prediction:0")
    alone = planning_candidates(ref, ego, cfg)
    assert alone.states.tobytes() == frenet_lattice(ref, ego, cfg).states.tobytes()


def test_start_accelerations_add_lattice_families_that_start_at_those_accelerations() -> None:
    # Regression (session 18, tuning seed 2): a lattice that only inherits the current acceleration
    # keeps accelerating at first even in a plan that brakes to a stop (a0 = +4 m/s^2: the first step
    # still at +3.5); the further families start where they say.
    ref = ReferencePath(STRAIGHT)
    ego = EgoState(0.0, 0.0, 0.0, 10.0, 4.0)
    plain = LatticeConfig.preset("small")
    cfg = replace(plain, start_accelerations=(-3.0, 0.0, 4.02, 2.0, -3.0))  # 4.02: the current one; -3 again
    assert cfg.size == 6 * plain.size
    cand = frenet_lattice(ref, ego, cfg)
    assert cand.family_names == ("lattice", "lattice:a0=-3", "lattice:a0=0", "lattice:a0=2")
    first = (cand.states[:, 0, 3] - ego.speed) / cfg.dt
    for code, a0 in enumerate((4.0, -3.0, 0.0, 2.0)):
        mine = cand.family == code
        assert mine.sum() > 100 and np.all(np.abs(first[mine] - a0) < 1.5), cand.family_names[code]
        built = frenet_lattice(ref, replace(ego, acceleration=a0), plain)  # each family: the lattice from a0
        assert cand.states[mine].tobytes() == built.states.tobytes()
    # with the seeds: the inherited lattice and the seeded families first, as without further starts
    futures = ref.to_cartesian(6.0 * (np.arange(50) + 1) * 0.1, np.zeros(50))[None]
    both = planning_candidates(ref, ego, cfg, futures)
    alone = planning_candidates(ref, ego, plain, futures)
    assert both.family_names == ("lattice", "prediction:0", "lattice:a0=-3", "lattice:a0=0", "lattice:a0=2")
    assert both.states[: len(alone)].tobytes() == alone.states.tobytes()
    assert both.states[len(alone):].tobytes() == cand.states[cand.family > 0].tobytes()
    for bad in ((9.0,), (np.nan,), ("fast",)):
        with pytest.raises(PlanningError, match="start_accelerations"):
            LatticeConfig(start_accelerations=bad)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------ planner


def _scene(agents: Sequence[tuple[str, float, float, float, float, float, float]] = (),
           edges: tuple[float, ...] = (-1.75, 5.25), ego_speed: float = 8.0) -> Scene:
    """A scene on a straight two-lane road (AV at the origin heading +x, lane centres y = 0 and 3.5).

    ``agents``: (type, x, y, yaw, speed, length, width) at the current step; histories are constant
    velocity."""
    H = 20
    rows = [("car", 0.0, 0.0, 0.0, ego_speed, 5.0, 2.0), *agents]
    n = len(rows)
    history = np.zeros((n, H, 7), np.float32)
    t = (np.arange(H) - (H - 1)) * 0.1
    for i, (_, x, y, yaw, v, length, width) in enumerate(rows):
        vx, vy = v * np.cos(yaw), v * np.sin(yaw)
        history[i, :, 0] = x + vx * t
        history[i, :, 1] = y + vy * t
        history[i, :, 2] = yaw
        history[i, :, 3] = vx
        history[i, :, 4] = vy
        history[i, :, 5] = length
        history[i, :, 6] = width
    polylines = np.zeros((len(edges), 20, 3), np.float32)
    for p, y in enumerate(edges):
        polylines[p, :, 0] = np.linspace(-40, 150, 20)
        polylines[p, :, 1] = y
    T = 50
    return Scene(
        history=history, history_mask=np.ones((n, H), bool), future=np.zeros((n, T, 5), np.float32),
        future_mask=np.zeros((n, T), bool), agent_type=np.array([AGENT_TYPES.index(r[0]) for r in rows]),
        agent_mask=np.ones(n, bool), intention=np.full((n, 2), -1), map_polylines=polylines,
        map_type=np.full(len(edges), MAP_TYPES.index("road_edge")), map_mask=np.ones((len(edges), 20), bool),
        origin=np.zeros(3), meta=SceneMeta(source="test", scenario_id="constructed", frame=0, accident=False))


def _planner(ignore_followers: bool = False, **lattice: object) -> Planner:
    lat = LatticeConfig(**{"max_offset": 3.5, "n_offsets": 8, **lattice})  # type: ignore[arg-type]
    return Planner(ConstantVelocityPredictor(), lattice_config=lat,
                   risk_config=planning_risk_config(desired_speed=8.0, lattice=lat), num_threads=1,
                   ignore_followers=ignore_followers)


def test_planner_passes_a_stopped_car_through_the_free_lane() -> None:
    scene = _scene([("car", 25.0, 0.0, 0.0, 0.0, 5.0, 2.0)])
    plan = _planner().plan(scene, STRAIGHT)
    end = plan.trajectory[-1]
    assert end[1] >= 2.0, f"stays in the blocked lane: {plan.summary()}"
    assert plan.trajectory[:, 3].mean() > 5.0  # and keeps going instead of stopping
    stopped = np.array([25.0, 0.0])
    gap = np.hypot(*(plan.trajectory[:, :2] - stopped).T)
    assert gap[plan.trajectory[:, 0] > 20].min() > 2.2  # the two 2 m wide boxes never touch
    assert plan.scores.validity[plan.candidate] == 10
    assert set(plan.timings_ms) == {"predict", "build", "score", "select", "total"}


def test_score_stride_must_divide_the_horizon_so_that_its_last_step_is_scored_session_39() -> None:
    # Regression (session 39): steps k - 1, 2k - 1, ... were scored, so a stride that does not divide the
    # horizon never scored its last steps: with stride 3 (4), steps 48-49 (4.9 and 5.0 s) were left out and
    # a candidate that runs into a standing car's box at 4.9 s was rated valid
    lat = LatticeConfig(n_speeds=1, min_speed=8.0, max_speed=8.0, n_offsets=1, durations=(1.0,))
    scene = _scene([("car", 43.8, 0.0, 0.0, 0.0, 5.0, 2.0)], ego_speed=8.0)  # the ego's front reaches it at 4.85 s
    risk = planning_risk_config(desired_speed=8.0, lattice=lat)
    for stride in (3, 4, 7):
        with pytest.raises(PlanningError, match=r"score_stride: must divide lattice_config.horizon_steps \(50\)"):
            Planner(ConstantVelocityPredictor(), lattice_config=lat, risk_config=risk, score_stride=stride)
    for stride in (1, 2, 5, 10):
        plan = Planner(ConstantVelocityPredictor(), lattice_config=lat, risk_config=risk, num_threads=1,
                       score_stride=stride).plan(scene, STRAIGHT)
        assert plan.scores.validity[0] == 1, stride  # overlaps the mean box of an agent
    odd = replace(lat, horizon_steps=25)
    with pytest.raises(PlanningError, match=r"must divide lattice_config.horizon_steps \(25\)"):
        Planner(ConstantVelocityPredictor(steps=25), lattice_config=odd)  # the default stride 2
    assert Planner(ConstantVelocityPredictor(steps=25), lattice_config=odd, score_stride=5).score_stride == 5


def test_planner_lets_a_crossing_pedestrian_pass() -> None:
    # the pedestrian crosses the AV's lane 20 m ahead at 1.4 m/s, reaching it in about 1.3 s
    scene = _scene([("pedestrian", 20.0, -3.5, np.pi / 2, 1.4, 0.6, 0.6)], edges=(-5.0, 5.25))
    plan = _planner(max_offset=0.5, n_offsets=3).plan(scene, STRAIGHT)
    t = (np.arange(50) + 1) * 0.1
    ped = np.stack([np.full(50, 20.0), -3.5 + 1.4 * t], axis=1)
    gap = np.hypot(*(plan.trajectory[:, :2] - ped).T)
    assert gap.min() > 2.0, plan.summary()
    fast = _planner(max_offset=0.5, n_offsets=3, min_speed=8.0, n_speeds=1).plan(scene, STRAIGHT)
    assert plan.scores.risk_loss[plan.candidate] < fast.scores.risk_loss[fast.candidate]


def test_followers_are_the_cars_behind_the_av_in_its_lane() -> None:
    scene = _scene([("car", -15.0, 0.3, 0.1, 8.0, 5.0, 2.0),    # behind, in the lane: a follower
                    ("car", -15.0, 3.5, 0.0, 8.0, 5.0, 2.0),    # behind, in the next lane
                    ("car", -4.0, 0.0, 0.0, 8.0, 5.0, 2.0),     # overlapping the AV's length: not behind
                    ("car", 15.0, 0.0, 0.0, 8.0, 5.0, 2.0),     # ahead
                    ("car", -15.0, 0.0, np.pi, 8.0, 5.0, 2.0),  # behind, driving away
                    ("car", -15.0, 0.0, 0.7, 8.0, 5.0, 2.0)])   # behind, 40 degrees off the heading
    planner = _planner()
    forecast = ConstantVelocityPredictor().predict([scene])[0].scorer_inputs(scene)
    assert planner.followers(scene, forecast).tolist() == [True, False, False, False, False, False]
    scene.history_mask[1, -1] = False  # not observed now: not known to follow
    assert not planner.followers(scene, forecast)[0]


def test_ignoring_followers_lets_the_planner_brake_for_a_blocked_lane() -> None:
    # one lane, a car standing 30 m ahead, a car following 12 m behind at the AV's speed: the
    # constant-velocity forecast drives the follower into every braking candidate
    agents = [("car", 30.0, 0.0, 0.0, 0.0, 5.0, 2.0), ("car", -12.0, 0.0, 0.0, 8.0, 5.0, 2.0)]
    scene = _scene(agents, edges=(-1.75, 1.75))
    lattice = {"max_offset": 0.5, "n_offsets": 3}
    plain = _planner(**lattice).plan(scene, STRAIGHT)
    assert plain.scores.validity.max() < 10  # every candidate meets the follower's or the stopped car's box
    plan = _planner(ignore_followers=True, **lattice).plan(scene, STRAIGHT)
    assert 2 not in plan.forecast.index.tolist() and 1 in plan.forecast.index.tolist()
    assert plan.scores.validity[plan.candidate] == 10, plan.summary()
    assert plan.trajectory[:, 0].max() < 30.0 - 5.0  # stops short of the standing car
    assert plan.trajectory[-1, 3] < 1.0
    assert _planner(ignore_followers=True).with_options(score_all=True).ignore_followers


def _ending_at(*x_end: float) -> Candidates:
    """Straight candidates along y = 0 that end at ``x_end``."""
    states = np.zeros((len(x_end), 50, 4))
    for c, x in enumerate(x_end):
        states[c, :, 0] = np.linspace(0.0, x, 50)
    n = len(x_end)
    return Candidates(states, np.zeros(n), np.zeros(n), np.ones(n), np.zeros(n, np.int64))


def test_keep_clear_drops_the_candidates_that_end_in_a_zone_not_yet_left() -> None:
    reference = ReferencePath(STRAIGHT)  # arc length s = x + 50
    zone = [(70.0, 80.0)]  # x in [20, 30]
    planner = _planner()
    ends = _ending_at(15.0, 25.0, 40.0, 31.0)  # clear before, inside, clear after, the rear 1.5 m inside
    before = EgoState(0.0, 0.0, 0.0, 8.0)
    assert planner.clear_of(ends, reference, before, zone).tolist() == [0, 2]
    inside = EgoState(24.0, 0.0, 0.0, 2.0)  # the AV is in the zone: only leaving it keeps it clear
    assert planner.clear_of(ends, reference, inside, zone).tolist() == [0, 2]
    past = EgoState(33.0, 0.0, 0.0, 8.0)  # its rear has left the zone: nothing to keep clear
    assert planner.clear_of(ends, reference, past, zone).tolist() == [0, 1, 2, 3]
    for bad in ([(80.0, 70.0)], [(np.nan, 80.0)], [(1.0, 2.0, 3.0)]):
        with pytest.raises(PlanningError, match="keep_clear"):
            planner.clear_of(ends, reference, before, bad)


def test_keep_clear_planner_does_not_stop_in_the_box_unless_leaving_it_is_unsafe() -> None:
    box = [(75.0, 95.0)]  # x in [25, 45]: where the unconstrained plan at 8 m/s ends (about 40 m on)
    scene = _scene([], edges=(-1.75, 1.75))
    lattice = {"max_offset": 0.0, "n_offsets": 1}
    free = _planner(**lattice).plan(scene, STRAIGHT, keep_clear=box)  # keep_clear off: zones ignored
    assert 25.0 - 2.5 < free.trajectory[-1, 0] < 45.0 + 2.5
    kept = _planner(**lattice).with_options(keep_clear=True).plan(scene, STRAIGHT, keep_clear=box)
    x_end = kept.trajectory[-1, 0]
    assert x_end + 2.5 <= 25.0 or x_end - 2.5 >= 45.0, kept.summary()
    assert kept.scores.validity[kept.candidate] == 10
    # the AV stands in the box with a car stopped right after it: every candidate that leaves the box
    # meets that car's box, so the planner stays (a valid plan) rather than drive into it
    blocked = _scene([("car", 24.0, 0.0, 0.0, 0.0, 5.0, 2.0)], edges=(-1.75, 1.75), ego_speed=1.0)
    inside = [(40.0, 70.0)]  # x in [-10, 20]: the AV at x = 0 is in it
    stay = _planner(**lattice).with_options(keep_clear=True).plan(blocked, STRAIGHT, keep_clear=inside)
    assert stay.scores.validity[stay.candidate] == 10, stay.summary()
    assert stay.trajectory[:, 0].max() < 24.0 - 5.0
    go = _planner(**lattice).with_options(keep_clear=True).plan(_scene([], edges=(-1.75, 1.75), ego_speed=1.0),
                                                               STRAIGHT, keep_clear=inside)
    assert go.trajectory[-1, 0] - 2.5 >= 20.0, go.summary()  # nothing in the way: it leaves the box


def test_probability_objective_ranks_by_collision_probability() -> None:
    scene = _scene([("car", 25.0, 0.0, 0.0, 0.0, 5.0, 2.0)])
    planner = _planner().with_options(objective="probability")
    plan = planner.plan(scene, STRAIGHT)
    terms = plan.scores.cost - planner.risk_config.w_risk * plan.scores.risk_loss
    np.testing.assert_allclose(plan.cost, terms + planner.probability_weight * plan.scores.max_prob.sum(1))


def test_planner_bad_input_is_named() -> None:
    scene = _scene([])
    with pytest.raises(PlanningError, match="route"):
        _planner().plan(scene, None)
    with pytest.raises(PlanningError, match="predictor"):
        Planner(object())  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="objective"):
        Planner(ConstantVelocityPredictor(), objective="fastest")
    # Regression (session 31): a lattice on another clock than the predictor's was scored against
    # the wrong agent positions without a word; another horizon failed in a NumPy broadcast
    with pytest.raises(PlanningError, match=r"lattice_config.dt: must equal the predictor's step \(0.1 s\)"):
        Planner(ConstantVelocityPredictor(), lattice_config=LatticeConfig(dt=0.2))
    Planner(ConstantVelocityPredictor(dt=0.2), lattice_config=LatticeConfig(dt=0.2))
    with pytest.raises(PlanningError, match=r"lattice_config.horizon_steps: must equal the predictor's horizon "
                                            r"\(50 steps\), got 30"):
        Planner(ConstantVelocityPredictor(), lattice_config=LatticeConfig(horizon_steps=30)).plan(scene, STRAIGHT)
    # Regression (session 31): these were accepted (max_agents=-1 dropped the farthest agent)
    for bad, says in ((dict(max_agents=-1), "max_agents"), (dict(max_agents=0), "max_agents"),
                      (dict(max_agents=2.5), "max_agents"), (dict(probability_weight=np.nan), "probability_weight"),
                      (dict(probability_weight=-1.0), "probability_weight"), (dict(replan_hz=np.inf), "replan_hz")):
        with pytest.raises(PlanningError, match=f"^{says}: must"):
            Planner(ConstantVelocityPredictor(), **bad)  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="scene"):
        _planner().plan("not a scene", STRAIGHT)  # type: ignore[arg-type]
    # Regression (session 31): a NaN or infinite ego_yaw was reported as "speed: must be finite".
    for name in ("ego_speed", "ego_acceleration", "ego_yaw"):
        for bad in (np.nan, np.inf):
            with pytest.raises(PlanningError, match=f"^{name}: must be finite"):
                _planner().plan(scene, STRAIGHT, **{name: bad})
    plan = _planner().plan(scene, STRAIGHT)  # no other agent: boundary and planner terms only
    assert plan.trajectory[:, 3].mean() > 6.0


def test_planning_risk_config_names_a_bad_desired_speed_or_lattice_session_39() -> None:
    # Regression (session 39): desired_speed="9" was a raw TypeError ('>' not supported), lattice="small"
    # an AttributeError ('str' object has no attribute 'max_acceleration')
    for bad in ("9", None, True):
        with pytest.raises(PlanningError, match="^desired_speed: must be a number"):
            planning_risk_config(desired_speed=bad)  # type: ignore[arg-type]
    for lattice in ("small", {"max_speed": 10.0}):
        with pytest.raises(PlanningError, match="^lattice: must be a LatticeConfig or None"):
            planning_risk_config(lattice=lattice)  # type: ignore[arg-type]
    assert planning_risk_config(desired_speed=np.float32(8.0), lattice=None).desired_speed == 8.0


def test_consistency_term_is_the_mean_distance_to_the_previous_plan_one_cycle_on() -> None:
    scene = _scene([])
    planner = _planner().with_options(consistency_weight=0.5)
    free = planner.with_options(consistency_weight=0.0, score_all=True).plan(scene, STRAIGHT)
    # a previous plan that stopped 10 m ahead: every candidate's cost grows by 0.5 x its mean distance
    # to it one step on, and the chosen plan moves towards it
    t = (np.arange(50) + 1) * 0.1
    stop = np.stack([np.minimum(8.0 * t - 4.0 * t**2, 4.0), np.zeros(50), np.zeros(50), np.zeros(50)], axis=1)
    kept = planner.plan(scene, STRAIGHT, previous=stop)
    xy = kept.candidates.states[:, :49, :2]
    expected = np.hypot(*(xy - stop[None, 1:, :2]).transpose(2, 0, 1)).mean(axis=1)
    np.testing.assert_allclose(planner.deviation(kept.candidates.states, stop), expected, rtol=1e-12)
    np.testing.assert_allclose(kept.cost, free.cost + 0.5 * expected, rtol=1e-12)
    assert kept.trajectory[:, 3].mean() < free.trajectory[:, 3].mean()
    # weight 0 (the default of a Planner) ignores the previous plan, bit for bit
    off = planner.with_options(consistency_weight=0.0, score_all=True).plan(scene, STRAIGHT, previous=stop)
    assert np.array_equal(off.cost, free.cost)
    with pytest.raises(PlanningError, match="previous"):
        planner.plan(scene, STRAIGHT, previous=np.full((50, 4), np.nan))
    with pytest.raises(PlanningError, match="consistency_weight"):
        _planner().with_options(consistency_weight=-1.0)


@pytest.mark.parametrize("hz", [20.0, 4.0, 30.0, 10.0, 5.0])
def test_consistency_term_compares_at_the_time_one_cycle_on_at_any_replan_rate_session_39(hz: float) -> None:
    # Regression (session 39): the shift of 1 / (replan_hz dt) steps was rounded (to at least one step), so
    # at 20 Hz (half a step) or 4 Hz (2.5 steps) a candidate that continues the previous plan exactly was
    # 0.4 m away from it; whole steps (10 Hz, 5 Hz) are compared as before
    planner = _planner().with_options(replan_hz=hz, consistency_weight=1.0)
    t = (np.arange(50) + 1) * 0.1
    previous = np.stack([8.0 * t, np.zeros(50), np.zeros(50), np.full(50, 8.0)], axis=1)  # 8 m/s, planned at x = 0
    cycle = 1.0 / hz
    same = previous.copy()
    same[:, 0] = 8.0 * (t + cycle)  # the same motion, planned one cycle later
    other = same.copy()
    other[:, 1] = 1.0  # 1 m beside it
    got = planner.deviation(np.stack([same, other]), previous)
    np.testing.assert_allclose(got, [0.0, 1.0], atol=1e-9)


def test_a_highway_policy_refuses_a_planner_told_it_runs_at_another_rate_session_39() -> None:
    # Regression (session 39): Planner(replan_hz=5) was documented as "the tracker holds each plan 0.2 s",
    # but the policy plans on every 0.1 s env step, and its consistency term compared two steps on
    from irpred.planning.highway import DriveConfig, HighwayPlannerPolicy, make_drive_env

    cfg = DriveConfig()
    env = make_drive_env(cfg)
    env.reset(seed=3)
    with pytest.raises(PlanningError, match=r"planner.replan_hz: must be the env's step rate \(10 Hz"):
        HighwayPlannerPolicy(_planner().with_options(replan_hz=5.0), cfg).reset(env)
    policy = HighwayPlannerPolicy(_planner(), cfg)
    policy.reset(env)
    assert policy.route is not None


def test_irpred_predictions_feed_the_scorer() -> None:
    from irpred.predictor import Predictor
    from irpred.risk import score_candidates

    scene = _scene([("car", 15.0, 3.5, np.pi, 7.0, 4.5, 1.8), ("car", -12.0, 0.0, 0.0, 8.0, 4.5, 1.8)])
    pred = Predictor.from_checkpoint("reference").predict(scene)[0]
    assert pred.covariances.dtype == np.float64
    v = pred.valid
    np.testing.assert_array_equal(pred.covariances[v], np.swapaxes(pred.covariances[v], -1, -2))
    fc = pred.scorer_inputs(scene)
    assert list(fc.index) == [1, 2] and fc.types == ("car", "car")
    np.testing.assert_allclose(fc.sizes, [[4.5, 1.8], [4.5, 1.8]], rtol=1e-6)
    np.testing.assert_allclose(fc.mode_probs, np.broadcast_to(pred.mode_probs, fc.mode_probs.shape))
    ego = frenet_lattice(ReferencePath(STRAIGHT), EgoState(0.0, 0.0, 0.0, 8.0), LatticeConfig.preset("small"))
    scores = score_candidates(ego.states, **fc.score_kwargs(), num_threads=1)  # no CovarianceError
    assert scores.cost.shape == (len(ego),)
    agents = pred.agent_predictions(scene)  # the same agents as one AgentPredictions
    assert agents.types == fc.types
    np.testing.assert_array_equal(agents.means, fc.means)
    np.testing.assert_array_equal(score_candidates(ego.states, agents, num_threads=1).cost, scores.cost)


def test_cv_hedge_adds_each_agents_constant_velocity_future_as_one_more_mode() -> None:
    from irpred.predictor import Predictor

    scene = _scene([("car", 15.0, 3.5, np.pi, 7.0, 4.5, 1.8), ("car", -12.0, 0.0, 0.0, 8.0, 4.5, 1.8)])
    irpred = Predictor.from_checkpoint("reference")
    fc = irpred.predict(scene)[0].scorer_inputs(scene)
    cv = ConstantVelocityPredictor().predict(scene)[0].scorer_inputs(scene)
    hedged = Planner(irpred, num_threads=1, cv_hedge=0.25)._hedged(fc, scene)
    K = fc.means.shape[1]
    assert hedged.means.shape[1] == K + 1 and list(hedged.index) == list(fc.index)
    np.testing.assert_array_equal(hedged.means[:, :K], fc.means)  # IR-Pred's modes untouched ...
    np.testing.assert_allclose(hedged.mode_probs[:, :K], 0.75 * fc.mode_probs)  # ... with 1 - w of the mass
    np.testing.assert_allclose(hedged.mode_probs.sum(axis=1), 1.0)
    np.testing.assert_array_equal(hedged.means[:, K], cv.means[:, 0])  # the last: constant velocity
    np.testing.assert_array_equal(hedged.covariances[:, K], cv.covariances[:, 0])
    np.testing.assert_allclose(hedged.means[0, K, 9], [15.0 - 7.0, 3.5], atol=1e-4)  # 7 m/s for 1 s, heading -x
    assert Planner(irpred, num_threads=1)._hedged(fc, scene) is fc  # off by default
    one_mode = ConstantVelocityPredictor()
    assert Planner(one_mode, num_threads=1, cv_hedge=0.25)._hedged(cv, scene) is cv  # a CV forecast: nothing to add
    plan = Planner(irpred, lattice_config=LatticeConfig.preset("small"), num_threads=1, cv_hedge=0.25).plan(
        scene, STRAIGHT)
    assert plan.forecast.means.shape[1] == K + 1
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(PlanningError, match="cv_hedge"):
            Planner(irpred, cv_hedge=bad)


def _restarting_scene() -> Scene:
    """Agent 1 ahead in the other lane, heading -x, speeding up from 1 to 3 m/s over the last 0.5 s
    (4 m/s^2); agent 2 behind at a steady 8 m/s."""
    scene = _scene([("car", 15.0, 3.5, np.pi, 3.0, 4.5, 1.8), ("car", -12.0, 0.0, 0.0, 8.0, 4.5, 1.8)])
    speeds = np.concatenate([np.full(14, 1.0), np.linspace(1.0, 3.0, 6)])  # the history's 20 steps
    x = 15.0 + np.cumsum((speeds * 0.1)[::-1])[::-1] - speeds[-1] * 0.1  # the last position is x = 15
    scene.history[1, :, 0] = x
    scene.history[1, :, 3] = -speeds
    return scene


def test_restart_accelerations_name_the_cars_speeding_up() -> None:
    from irpred.planning.predictors import RestartModel, restart_accelerations

    scene = _restarting_scene()
    accel = restart_accelerations(scene)
    assert np.isnan(accel[0]) and np.isnan(accel[2])  # the AV, and a car at a steady speed
    np.testing.assert_allclose(accel[1], 4.0, rtol=1e-5)
    assert np.isnan(restart_accelerations(scene, RestartModel(min_acceleration=4.5, max_acceleration=5.0))[1])
    scene.history_mask[1, -6] = False  # the window's start unobserved: no acceleration to speak of
    assert np.isnan(restart_accelerations(scene)[1])
    with pytest.raises(ValueError, match="RestartModel"):
        RestartModel(min_acceleration=2.0, max_acceleration=1.0)


def test_predict_accelerating_keeps_the_acceleration_until_the_speed_cap() -> None:
    from irpred.planning.predictors import RestartModel

    scene = _restarting_scene()
    cv = ConstantVelocityPredictor()
    plain = cv.predict(scene)[0]
    same = cv.predict_accelerating(scene, np.full(scene.num_agents, np.nan))
    np.testing.assert_array_equal(same.means, plain.means)  # no acceleration: constant velocity, bit for bit
    got = cv.predict_accelerating(scene, np.array([np.nan, 4.0, np.nan]), RestartModel(max_speed=10.0))
    t = (np.arange(50) + 1.0) * 0.1
    t_cap = (10.0 - 3.0) / 4.0
    tt = np.minimum(t, t_cap)
    dist = 3.0 * tt + 2.0 * tt**2 + 10.0 * (t - tt)
    np.testing.assert_allclose(got.means[1, 0, :, 0], 15.0 - dist, atol=1e-4)  # heading -x
    np.testing.assert_allclose(got.means[1, 0, :, 1], 3.5, atol=1e-5)
    np.testing.assert_array_equal(got.means[2], plain.means[2])  # the others: constant velocity
    np.testing.assert_array_equal(got.covariances, plain.covariances)
    capped = cv.predict_accelerating(scene, np.array([np.nan, 9.0, np.nan]), RestartModel(max_acceleration=4.0))
    np.testing.assert_array_equal(capped.means[1], got.means[1])  # 9 m/s^2 is held at 4
    with pytest.raises(ValueError, match="accelerations"):
        cv.predict_accelerating(scene, np.zeros(2))


def test_restart_hedge_adds_a_mode_in_which_the_cars_speeding_up_keep_accelerating() -> None:
    from irpred.planning.predictors import restart_accelerations
    from irpred.predictor import Predictor

    scene = _restarting_scene()
    irpred = Predictor.from_checkpoint("reference")
    fc = irpred.predict(scene)[0].scorer_inputs(scene)
    ca = ConstantVelocityPredictor().predict_accelerating(scene, restart_accelerations(scene))
    hedged = Planner(irpred, num_threads=1, restart_hedge=0.25)._restart_hedged(fc, scene)
    K = fc.means.shape[1]
    assert list(fc.index) == [1, 2]
    assert hedged.means.shape[1] == K + 1 and list(hedged.index) == list(fc.index)
    np.testing.assert_array_equal(hedged.means[:, :K], fc.means)  # IR-Pred's modes untouched ...
    np.testing.assert_allclose(hedged.mode_probs[0, :K], 0.75 * fc.mode_probs[0])  # ... 1 - w of the mass
    np.testing.assert_array_equal(hedged.mode_probs[1, :K], fc.mode_probs[1])  # ... all of it for the other
    np.testing.assert_array_equal(hedged.mode_probs[:, K], [0.25, 0.0])
    np.testing.assert_allclose(hedged.mode_probs.sum(axis=1), 1.0)
    np.testing.assert_array_equal(hedged.means[0, K], ca.means[1, 0])  # the restarting car keeps accelerating
    np.testing.assert_array_equal(hedged.covariances[0, K], ca.covariances[1, 0])
    assert np.isfinite(hedged.means[1, K]).all()  # the other's (uncounted) extra mode is finite
    assert Planner(irpred, num_threads=1)._restart_hedged(fc, scene) is fc  # off by default
    steady = _scene([("car", 15.0, 3.5, np.pi, 3.0, 4.5, 1.8)])
    steady_fc = irpred.predict(steady)[0].scorer_inputs(steady)
    assert Planner(irpred, num_threads=1, restart_hedge=0.25)._restart_hedged(steady_fc, steady) is steady_fc
    planner = Planner(irpred, lattice_config=LatticeConfig.preset("small"), num_threads=1, restart_hedge=0.25)
    plan = planner.plan(scene, STRAIGHT)
    assert plan.forecast.means.shape[1] == K + 1
    # scored together, the steady car's risks are what they are without the hedge (its mode of
    # probability 0 is not counted) and the restarting car's are not
    everything = planner.with_options(score_all=True, prune_agents=False)
    reference = everything._reference(STRAIGHT)
    with_hedge = everything._score(plan.candidates, hedged, scene, reference)
    without = everything._score(plan.candidates, fc, scene, reference)
    np.testing.assert_array_equal(with_hedge.ego_risk[:, 1], without.ego_risk[:, 1])
    np.testing.assert_array_equal(with_hedge.agent_risk[:, 1], without.agent_risk[:, 1])
    assert not np.array_equal(with_hedge.ego_risk[:, 0], without.ego_risk[:, 0])
    assert Planner(irpred, num_threads=1, restart_hedge=0.25).with_options().restart_hedge == 0.25
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(PlanningError, match="restart_hedge"):
            Planner(irpred, restart_hedge=bad)


# ------------------------------------------------------------------------------------ tracker


def _track(reference: np.ndarray, speed: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Drive highway-env's kinematic vehicle along ``reference`` (right-handed) with the lattice and
    the tracker, replanning every step; returns the lateral offsets and speeds."""
    from highway_env.vehicle.kinematics import Vehicle

    ref = ReferencePath(reference)
    p, h, _ = ref.frame_at(2.0)
    car = Vehicle(None, [float(p[0]), -float(p[1])], heading=-float(h), speed=speed)
    tracker = TrajectoryTracker()
    cfg = LatticeConfig(n_speeds=1, min_speed=speed, max_speed=speed, n_offsets=1, durations=(2.0,))
    offsets, speeds = [], []
    for _ in range(steps):
        beta = np.arctan(0.5 * np.tan(car.action["steering"]))
        x, y = float(car.position[0]), -float(car.position[1])
        plan = frenet_lattice(ref, EgoState(x, y, float(-(car.heading + beta)), float(car.speed)), cfg)
        accel, steer = tracker.action(x, y, float(-car.heading), float(car.speed), plan.states[0])
        car.act({"acceleration": accel, "steering": -steer})
        car.step(0.1)
        offsets.append(float(ref.project(np.array([car.position[0], -car.position[1]]))[1]))
        speeds.append(float(car.speed))
    return np.asarray(offsets), np.asarray(speeds)


def test_tracker_holds_a_straight_reference() -> None:
    d, v = _track(STRAIGHT, 9.0, 60)
    assert np.abs(d).max() < 0.01 and np.abs(v - 9.0).max() < 0.01


def test_tracker_holds_a_curved_reference() -> None:
    d, v = _track(_circle(20.0, turn=1.5 * np.pi), 8.0, 70)
    assert np.abs(d).max() < 0.5, np.abs(d).max()  # stated in tracking.py's docs
    assert np.abs(d[20:]).mean() < 0.25
    assert np.abs(v - 8.0).max() < 0.5  # the speed drifts by about 0.05 m/s per second on this curve


def test_tracker_rejects_a_malformed_trajectory() -> None:
    with pytest.raises(ValueError, match="trajectory"):
        TrajectoryTracker().action(0, 0, 0, 5, np.zeros((3, 2)))


@pytest.mark.parametrize("bad", [dict(x=np.nan), dict(y=np.inf), dict(heading=np.nan), dict(speed=np.nan),
                                 dict(speed="5"), dict(traj_x=np.nan), dict(traj_speed=np.nan),
                                 dict(start=(np.nan, 0.0))])
def test_tracker_refuses_non_finite_states_naming_them_session_39(bad: dict[str, object]) -> None:
    # Regression (session 39): a NaN speed, heading or trajectory speed gave NaN controls, a NaN x or a
    # NaN trajectory point a plausible (0, 0): the env was stepped with them, silently
    t = (np.arange(20) + 1) * 0.1
    clean = np.stack([8 * t, 0 * t, 0 * t, np.full(20, 8.0)], 1)
    traj = clean.copy()
    if "traj_x" in bad:
        traj[5, 0] = np.nan
    if "traj_speed" in bad:
        traj[0, 3] = np.nan
    state = {"x": 0.0, "y": 0.0, "heading": 0.0, "speed": 8.0,
             **{k: v for k, v in bad.items() if k in ("x", "y", "heading", "speed")}}
    name = next(iter(bad)).split("_")[0].replace("traj", "trajectory")
    with pytest.raises(ValueError, match=f"^{name}: must"):
        TrajectoryTracker().action(state["x"], state["y"], state["heading"], state["speed"], traj,  # type: ignore[arg-type]
                                   start=bad.get("start"))  # type: ignore[arg-type]
    assert TrajectoryTracker().action(0, 0, 0, 8, clean) == (0.0, 0.0)  # integers are numbers too


@pytest.mark.parametrize("bad", [dict(length=0.0), dict(dt=np.nan), dict(dt=np.inf), dict(cross_track_gain=-1.0),
                                 dict(speed_ki=np.nan), dict(heading_gain=1.5), dict(max_steering=2.0),
                                 dict(accel_range=(4.0, -8.0)), dict(accel_range=(np.nan, 4.0)),
                                 # session 39: raw TypeError / "too many values to unpack" before
                                 dict(length="5"), dict(max_steering=None), dict(accel_range=(-8.0, 4.0, 1.0)),
                                 dict(accel_range="ab"), dict(accel_range=(-8.0, "4"))])
def test_tracker_config_names_a_bad_field(bad: dict[str, object]) -> None:
    # Regression (session 31): TrackerConfig checked nothing (a NaN dt gave NaN controls)
    with pytest.raises(ValueError, match=f"^TrackerConfig.{next(iter(bad))}: must"):
        TrackerConfig(**bad)  # type: ignore[arg-type]


def test_road_edges_the_route_crosses_are_no_boundary() -> None:
    # two kerbs along the road and one line across it (a merging lane's side line at an entry)
    scene = _scene([], edges=(-1.75, 5.25, 0.0))
    scene.map_polylines[2, :, 0] = 30.0
    scene.map_polylines[2, :, 1] = np.linspace(-10, 10, 20)
    kept = Planner.road_boundary(scene, ReferencePath(STRAIGHT))
    assert len(Planner.road_boundary(scene)) == 3 and len(kept) == 2
    assert all(np.allclose(line[:, 1], line[0, 1]) for line in kept)  # the two kerbs


def test_keep_freed_memory_sets_glibc_malloc_or_reports_it_cannot() -> None:
    import sys

    from irpred.planning.allocator import MAX_MMAP_THRESHOLD, keep_freed_memory

    applied = keep_freed_memory()
    assert applied is (sys.platform.startswith("linux") and _glibc())
    for bad in (0, -1, MAX_MMAP_THRESHOLD + 1, 1.5, True):
        with pytest.raises(ValueError, match="mmap_threshold"):
            keep_freed_memory(mmap_threshold=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="trim_threshold"):
        keep_freed_memory(trim_threshold=2**31)


def _glibc() -> bool:
    import ctypes

    try:
        return hasattr(ctypes.CDLL("libc.so.6"), "gnu_get_libc_version")
    except OSError:
        return False


def test_scoring_only_the_candidates_that_can_win_chooses_the_same_plan() -> None:
    # the stopped car in the own lane and the crossing pedestrian: the default cycle scores only the
    # candidates whose planner terms stay below the best cost; --score-all scores every one
    for scene in (_scene([("car", 25.0, 0.0, 0.0, 0.0, 5.0, 2.0)]),
                  _scene([("pedestrian", 20.0, -3.5, np.pi / 2, 1.4, 0.6, 0.6)], edges=(-5.0, 5.25))):
        planner = _planner()
        assert planner.scores_only_best
        fast, full = planner.plan(scene, STRAIGHT), planner.with_options(score_all=True).plan(scene, STRAIGHT)
        assert fast.candidate == full.candidate
        np.testing.assert_array_equal(fast.trajectory, full.trajectory)
        assert full.scores.scored is None and fast.scores.scored is not None
        scored = fast.scores.scored
        assert 0 < scored.sum() < len(scored), "the bound pruned nothing (or everything)"
        np.testing.assert_array_equal(fast.cost[scored], full.cost[scored])
        assert (fast.scores.validity[~scored] == -1).all()
        # what was skipped could not have won: its planner terms alone exceed the best cost
        terms = full.scores.cost - planner.risk_config.w_risk * full.scores.risk_loss
        top = full.scores.validity == full.scores.validity.max()
        skipped = ~scored & top
        assert (terms[skipped] >= full.cost[full.candidate]).all()
        assert fast.summary()  # explains the chosen (scored) candidate
    # the probability objective and the consistency term need every candidate's scores
    assert not _planner().with_options(objective="probability").scores_only_best
    assert not _planner().with_options(consistency_weight=0.05).scores_only_best


# -- regressions found by probing the lattice and the conversions (session 32)


def test_candidates_past_the_end_of_the_route_keep_moving() -> None:
    # the lattice clipped the arc length at the reference's end: a 25 m/s candidate stood still there for
    # its last steps while its speed column said 30 m/s, and the core rated it valid
    ref = ReferencePath(np.array([[0.0, 0.0], [20.0, 0.0]]), extension=0.0)
    c = frenet_lattice(ref, EgoState(15.0, 0.0, 0.0, 25.0), LatticeConfig.preset("small"))
    x = c.states[..., 0]
    moved = np.diff(x, axis=1) / 0.1
    np.testing.assert_allclose(moved, 0.5 * (c.states[:, 1:, 3] + c.states[:, :-1, 3]), atol=0.5)
    assert x.max() > 100.0
    p, h, k = ref.frame_at(np.array([10.0, 30.0]))  # the Python frame continues it the same way
    np.testing.assert_allclose(p, [[10.0, 0.0], [30.0, 0.0]], atol=1e-9)
    assert h.tolist() == [0.0, 0.0] and k[1] == 0.0


def test_an_av_off_the_ends_of_its_route_is_refused() -> None:
    # the projection clamps at the ends, so the candidates of an AV 20 m before the start began at the
    # start (a 20 m jump in 0.1 s)
    ref = ReferencePath(np.array([[0.0, 0.0], [100.0, 0.0]]))
    cfg = LatticeConfig.preset("small")
    with pytest.raises(PlanningError, match=r"ego: the AV lies 20.0 m before the start of the route"):
        frenet_lattice(ref, EgoState(-20.0, 0.0, 0.0, 0.0), cfg)
    with pytest.raises(PlanningError, match=r"ego: the AV lies 50.0 m past the end \(its extension included\)"):
        frenet_lattice(ref, EgoState(250.0, 0.0, 0.0, 0.0), cfg)
    frenet_lattice(ref, EgoState(-0.5, 0.3, 0.0, 0.0), cfg)  # within ROUTE_END_TOLERANCE_M
    for field, value in (("yaw", np.nan), ("x", np.inf), ("speed", np.nan)):
        ego = replace(EgoState(5.0, 0.0, 0.0, 1.0), **{field: value})
        with pytest.raises(PlanningError, match=rf"ego.{field}: must be a finite number"):
            frenet_lattice(ref, ego, cfg)


def test_reference_path_checks_spacing_and_extension() -> None:
    line = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    for kwargs, says in (({"spacing": 0.0}, "spacing"), ({"spacing": -1.0}, "spacing"),
                         ({"spacing": 1e-9}, "spacing"), ({"spacing": np.nan}, "spacing"),
                         ({"extension": np.inf}, "extension"), ({"extension": np.nan}, "extension"),
                         ({"extension": -1.0}, "extension")):
        with pytest.raises(PlanningError, match=rf"{says}: must"):
            ReferencePath(line, **kwargs)
    assert ReferencePath(line, extension=0.0).length == pytest.approx(40.0)


def test_constant_velocity_predictor_checks_steps_and_dt() -> None:
    for steps, dt in ((2.5, 0.1), (0, 0.1), (True, 0.1), (10, np.inf), (10, np.nan), (10, 0.0)):
        with pytest.raises(ValueError, match="ConstantVelocityPredictor: (steps|dt) must"):
            ConstantVelocityPredictor(steps, dt)  # type: ignore[arg-type]


def test_planner_switches_must_be_bools_and_the_ego_size_a_size() -> None:
    # Regression (session 32): keep_clear="false" was stored as on (and chose another candidate),
    # ego_size=(5, 2, 99) was cut to (5, 2) and (-5, 2) failed only in plan() as the core's ego_length
    predictor = ConstantVelocityPredictor()
    for name in ("keep_clear", "score_all", "ignore_followers", "seed_from_prediction", "prune_agents"):
        with pytest.raises(PlanningError, match=rf"{name}: must be a bool, got 'false'"):
            Planner(predictor, **{name: "false"})
    assert Planner(predictor, keep_clear=np.bool_(True)).keep_clear is True
    for size in ((5.0, 2.0, 99.0), (-5.0, 2.0), (5.0, np.nan), ("a", "b")):
        with pytest.raises(PlanningError, match="ego_size: must be a finite"):
            Planner(predictor, ego_size=size)  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="cv_hedge: must be a number, got '0.2'"):
        Planner(predictor, cv_hedge="0.2")  # type: ignore[arg-type]
    assert Planner(predictor, score_stride=np.int64(2)).score_stride == 2
    with pytest.raises(PlanningError, match="score_stride"):
        Planner(predictor, score_stride=True)
