"""Closed-loop driving in highway-env: the AV driven by a planner at 10 Hz, the traffic by the simulator.

Entry points:

- :func:`make_drive_env` — an intersection-v0 / roundabout-v0 / merge-v0 environment with the built-in
  benchmark's traffic settings, stepping at 10 Hz; ``continuous=True`` gives the ego continuous
  (acceleration, steering) control and keeps its route;
- :class:`HighwayPlannerPolicy` — a :class:`~irpred.planning.Planner` as a policy for your own
  gymnasium loop: ``action = policy(env)`` builds the live scene, plans, tracks;
- :func:`run_episode` — one seeded episode with any policy, measured (crash, partner, crash harm,
  arrival, time, speed, jerk, TTC, cycle latencies).

Frames: highway-env draws with y down; scenes and plans are right-handed (y, yaw mirrored once, as
the data generator does), and the tracker's controls are mirrored back.
"""

from __future__ import annotations

import math
import time
import types
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from irpred.data.config import SceneConfig
from irpred.data.highway import HighwayConfig, causal_velocity, map_polylines, simulator_state
from irpred.data.recording import Recording
from irpred.data.sampling import scene_at
from irpred.planning.lattice import PlanningError, ReferencePath
from irpred.planning.planner import Plan, Planner
from irpred.planning.side_pass import BlockedRouteTimer
from irpred.planning.tracking import TrackerConfig, TrajectoryTracker
from irpred.scene import AGENT_TYPES, Scene

__all__ = ["DRIVE_ENVS", "DriveConfig", "EpisodeResult", "HighwayPlannerPolicy", "LiveSceneBuilder", "conflict_zones",
           "crash_harm", "make_drive_env", "route_polyline", "run_episode"]

DRIVE_ENVS: tuple[str, ...] = ("intersection-v0", "roundabout-v0", "merge-v0")
#: The speed each environment's own AV drives at (its lane speed / target speed), the planner's goal.
DESIRED_SPEED: dict[str, float] = {"intersection-v0": 9.0, "roundabout-v0": 8.0, "merge-v0": 30.0}
_CAR = AGENT_TYPES.index("car")


@dataclass(frozen=True)
class DriveConfig:
    """How closed-loop episodes are run. Traffic settings default to the built-in benchmark's."""

    env_id: str = "intersection-v0"
    max_duration_s: float = 30.0  # an episode ends at a crash, at arrival, or after this long
    # [s] 10 Hz policy and simulation; the planners need 0.1 (their scenes' step, SceneConfig.dt),
    # idm / yield run at any 1/n s
    dt: float = 0.1
    acceleration_range: tuple[float, float] = (-8.0, 4.0)  # [m/s^2] the continuous ego's limits
    steering_range: tuple[float, float] = (-np.pi / 4, np.pi / 4)
    arrival_margin_m: float = 10.0  # roundabout/merge: arrived within this of the route's end (or when
    # the env itself ends the episode without a crash: merge-v0 does past x = 370 m)

    def __post_init__(self) -> None:
        if self.env_id not in DRIVE_ENVS:
            raise PlanningError(f"env: unknown environment {self.env_id!r} (known: {', '.join(DRIVE_ENVS)})")
        if not 0 < self.max_duration_s < math.inf:
            raise PlanningError(f"max_duration_s: must be > 0 and finite, got {self.max_duration_s}")
        # the simulation runs at round(1 / dt) Hz: a dt off that grid would disagree with the scenes' dt
        if not 0 < self.dt <= 1.0 or abs(1.0 / self.dt - round(1.0 / self.dt)) > 1e-9:
            raise PlanningError(f"dt: must be 1 / n s for a whole n >= 1 (the simulation's frequency), got {self.dt}")
        # an episode runs round(max_duration_s / dt) steps: below half a step none ran, and the episode
        # was recorded as a 0 s time-out at its initial speed (session 33)
        if self.max_duration_s < self.dt * (1 - 1e-9):
            raise PlanningError(f"max_duration_s: must be at least one step (dt = {self.dt:g} s), "
                                f"got {self.max_duration_s:g}")
        for name in ("acceleration_range", "steering_range"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < 0 < hi):
                raise PlanningError(f"{name}: must be finite (low, high) with low < 0 < high, got {(lo, hi)}")
        if not 0 <= self.arrival_margin_m < math.inf:
            raise PlanningError(f"arrival_margin_m: must be >= 0 and finite, got {self.arrival_margin_m}")

    @property
    def desired_speed(self) -> float:
        return DESIRED_SPEED[self.env_id]

    @property
    def speed_range(self) -> tuple[float, float]:
        return (0.0, self.desired_speed + 6.0)


# ------------------------------------------------------------------------------- environment


def _routed_vehicle_class() -> type:
    from highway_env.vehicle.kinematics import Vehicle

    class RoutedVehicle(Vehicle):
        """highway-env's plain kinematic vehicle, remembering the route the env plans for its ego."""

        route: list[tuple[str, str, int | None]] | None = None

        def plan_route_to(self, destination: str) -> RoutedVehicle:
            path = self.road.network.shortest_path(self.lane_index[1], destination)
            self.route = [self.lane_index] + [(path[i], path[i + 1], None) for i in range(len(path) - 1)]
            return self

    return RoutedVehicle


def make_drive_env(config: DriveConfig | str = "intersection-v0", *, continuous: bool = True) -> Any:
    """The unwrapped environment at 10 Hz with the built-in benchmark's traffic density.

    ``continuous=False`` keeps the env's own controlled vehicle (``DiscreteMetaAction``: the ``idm``
    and ``yield`` baselines); ``continuous=True`` gives ``ContinuousAction`` (acceleration, steering)
    on a kinematic vehicle that keeps the route the env draws for it. Either way, a seed gives the same
    initial traffic and the same spawn draws."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)
    from highway_env.envs.common.action import ContinuousAction
    from highway_env.envs.common.observation import observation_factory

    cfg = DriveConfig(env_id=config) if isinstance(config, str) else config
    traffic = HighwayConfig(env_id=cfg.env_id)
    rate = int(round(1.0 / cfg.dt))
    env_config: dict[str, Any] = {"policy_frequency": rate, "simulation_frequency": rate,
                                  "duration": cfg.max_duration_s + 1.0}
    if cfg.env_id == "intersection-v0":
        env_config.update(destination=None, initial_vehicle_count=traffic.initial_vehicle_count,
                          spawn_probability=traffic.spawn_probability)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        # highway-env's AbstractEnv (config, define_spaces, rewards): more than gymnasium's Env type says
        env: Any = gym.make(cfg.env_id, config=env_config).unwrapped
    if continuous:  # switched after construction: gym.make resets once, with the env's own action type
        env.config["action"] = {"type": "ContinuousAction", "acceleration_range": cfg.acceleration_range,
                                "steering_range": cfg.steering_range, "speed_range": cfg.speed_range,
                                "longitudinal": True, "lateral": True}
        routed = _routed_vehicle_class()

        class RoutedContinuousAction(ContinuousAction):
            @property
            def vehicle_class(self) -> type:
                return routed

        def define_spaces(self: Any) -> None:
            self.observation_type = observation_factory(self, self.config["observation"])
            self.action_type = RoutedContinuousAction(self, **self.config["action"])
            self.observation_space = self.observation_type.space()
            self.action_space = self.action_type.space()

        env.define_spaces = types.MethodType(define_spaces, env)
        env.define_spaces()
        if cfg.env_id != "intersection-v0":
            # roundabout-v0 and merge-v0 compute their rewards from discrete action indices; the
            # closed loop never reads rewards, so they are switched off rather than fed a wrong index
            env._reward = lambda action: 0.0
            env._rewards = lambda action: {}
    env.irpred_drive_config = cfg
    return env


def _route_lanes(env: Any) -> list[tuple[str, str, int]]:
    """The lane indices of the ego's route (the env's planned route, else the lanes ahead of its
    current lane), each with a concrete lane number."""
    ego = env.vehicle
    network = env.road.network
    route = list(getattr(ego, "route", None) or [])
    if not route:
        route = [ego.lane_index]
        for _ in range(20):
            nxt = network.next_lane(route[-1], position=ego.position)
            if nxt == route[-1] or nxt[:2] == route[-1][:2] or nxt in route:
                break
            route.append(nxt)
    return _resolve_lane_numbers(network, route)


def _resolve_lane_numbers(network: Any, route: list[Any]) -> list[tuple[str, str, int]]:
    """The lane of every route step as highway-env's own vehicle takes it
    (``RoadNetwork.next_lane_given_next_road``): where the step's road has as many lanes as the
    previous one, the number the route names, else the previous step's; where the counts differ, the
    lane closest to the end of the previous step's lane, whatever the route names. (Before session 34 a
    step without a number took lane 0: on roundabout-v0 the ring's inner lane, 7.7 m from the one-lane
    entry's end, while highway-env's vehicles on that route enter the outer lane, 5.6 m from it.)"""
    out: list[tuple[str, str, int]] = []
    for a, b, i in route:
        if out:
            pa, pb, pi = out[-1]
            lanes = network.graph[a][b]
            if len(network.graph[pa][pb]) == len(lanes):
                i = pi if i is None else i
            else:
                prev = network.get_lane((pa, pb, pi))
                end = prev.position(prev.length, 0.0)
                i = min(range(len(lanes)), key=lambda k: network.get_lane((a, b, k)).distance(end))
        out.append((a, b, 0 if i is None else int(i)))
    return out


def _centreline(lane: Any, spacing: float) -> np.ndarray:
    """A lane's centreline (K, 2) in the right-handed world frame, a point every ``spacing`` metres."""
    s = np.linspace(0.0, lane.length, max(2, int(np.ceil(lane.length / spacing)) + 1))
    pts = np.array([lane.position(si, 0.0) for si in s], dtype=np.float64)
    pts[:, 1] *= -1.0
    return pts


#: [m] consecutive route lanes whose end and start lie further apart than this are joined by a smooth
#: connector (:func:`_lane_connector`), closer ones end to end. highway-env's roundabout-v0 leaves a
#: gap (5.6 m to the ring's outer lane, 7.7 m to the inner one) and a 47 degree turn where its entry and
#: exit lanes meet the ring; intersection-v0's and merge-v0's lanes meet exactly (0 m), so their routes
#: do not depend on this value.
ROUTE_GAP_M = 0.05


def _hermite(p0: np.ndarray, m0: np.ndarray, p1: np.ndarray, m1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Points of the cubic Hermite curve at parameters ``u`` (..., U): (..., U, 2)."""
    u = u[..., None]
    return np.asarray((2 * u**3 - 3 * u**2 + 1) * p0[..., None, :] + (u**3 - 2 * u**2 + u) * m0[..., None, :]
                      + (-2 * u**3 + 3 * u**2) * p1[..., None, :] + (u**3 - u**2) * m1[..., None, :])


#: the most join points tried on each side of a gap (the roundabout's gaps have about 20)
_CONNECTOR_CANDIDATES = 64


def _lane_connector(before: np.ndarray, after: np.ndarray, spacing: float) -> tuple[int, np.ndarray, int]:
    """Join polyline ``before`` (the route so far, >= 2 points) to ``after`` (the next lane's
    centreline) across a gap.

    A cubic Hermite curve leaves ``before`` at one of its points along its direction there and joins
    ``after`` at one of its points along its direction there (tangents scaled by the chord). The two
    points are searched within twice the gap of the ends (at most :data:`_CONNECTOR_CANDIDATES` on each
    side), for the smallest peak curvature, then the shortest cut: joined at the very ends, the
    roundabout's entry (5.6 m apart, 47 degrees of turn, the ring's start point beside rather than
    ahead of the entry's end) needed an S-bend. Returns (how many of ``before``'s points to keep, the
    connector's interior points, the index of the first point of ``after`` to keep); where no point
    has a direction (repeated points), the plain chord: (all of ``before``, none, 0)."""
    gap = float(np.hypot(*(after[0] - before[-1])))
    reach = 2.0 * gap

    def arc(p: np.ndarray) -> np.ndarray:
        return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])

    def thin(idx: np.ndarray) -> np.ndarray:  # the grid grows with the square of the gap
        return idx[:: max(1, -(-len(idx) // _CONNECTOR_CANDIDATES))]

    back = np.flatnonzero(arc(before[::-1]) <= reach)  # candidates counted from the end of before
    back = thin(back[back <= len(before) - 2])
    ahead = np.flatnonzero(arc(after) <= reach)
    ahead = thin(ahead[ahead <= len(after) - 2])
    grid_b, grid_a = np.meshgrid(len(before) - 1 - back, ahead, indexing="ij")
    ib, ia = grid_b.ravel(), grid_a.ravel()
    t0 = before[ib] - before[ib - 1]
    t1 = after[ia + 1] - after[ia]
    n0, n1 = np.hypot(*t0.T), np.hypot(*t1.T)
    ok = (n0 > 1e-9) & (n1 > 1e-9)
    if not ok.any():
        return len(before), np.zeros((0, 2)), 0
    ib, ia = ib[ok], ia[ok]
    p0, p1 = before[ib], after[ia]
    t0 = t0[ok] / n0[ok, None]
    t1 = t1[ok] / n1[ok, None]
    chord = np.hypot(*(p1 - p0).T)[:, None]
    m0, m1 = chord * t0, chord * t1
    u = np.linspace(0.0, 1.0, 33)
    # analytic derivatives of the Hermite basis: curvature |x'y'' - y'x''| / |v|^3
    d1 = ((6 * u**2 - 6 * u)[None, :, None] * p0[:, None] + (3 * u**2 - 4 * u + 1)[None, :, None] * m0[:, None]
          + (-6 * u**2 + 6 * u)[None, :, None] * p1[:, None] + (3 * u**2 - 2 * u)[None, :, None] * m1[:, None])
    d2 = ((12 * u - 6)[None, :, None] * p0[:, None] + (6 * u - 4)[None, :, None] * m0[:, None]
          + (-12 * u + 6)[None, :, None] * p1[:, None] + (6 * u - 2)[None, :, None] * m1[:, None])
    speed = np.hypot(d1[..., 0], d1[..., 1])
    kappa = np.abs(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]) / np.maximum(speed, 1e-9) ** 3
    peak = kappa.max(axis=1)
    cut = (len(before) - 1 - ib) + ia  # points of the lanes left out: a shorter detour first among ties
    best = int(np.lexsort((cut, np.round(peak, 6)))[0])
    dense = _hermite(p0[best], m0[best], p1[best], m1[best], np.linspace(0.0, 1.0, 65))
    n = max(2, int(np.ceil(np.hypot(*np.diff(dense, axis=0).T).sum() / spacing)))
    inner = _hermite(p0[best], m0[best], p1[best], m1[best], np.linspace(0.0, 1.0, n + 1)[1:-1])
    return int(ib[best]) + 1, inner, int(ia[best])


def route_polyline(env: Any, spacing: float = 0.5) -> np.ndarray:
    """The ego's reference route (K, 2) in the right-handed world frame: the centrelines of the lanes
    of its route (the env's planned route, else the lanes ahead of its current lane), with a smooth
    connector across a gap between consecutive lanes (:data:`ROUTE_GAP_M`). A gymnasium-wrapped env
    is read through its ``unwrapped`` env (session 38: an AttributeError "no attribute 'road'")."""
    env = getattr(env, "unwrapped", env)
    network = env.road.network
    route: np.ndarray | None = None
    for index in _route_lanes(env):
        pts = _centreline(network.get_lane(index), spacing)
        if route is None:
            route = pts
        elif np.hypot(*(pts[0] - route[-1])) > ROUTE_GAP_M:
            keep, inner, start = _lane_connector(route, pts, spacing)
            route = np.concatenate([route[:keep], inner, pts[start:]])
        else:
            route = np.concatenate([route, pts[1:]])
    assert route is not None  # _route_lanes returns at least the current lane
    return route


def _crossings(p: np.ndarray, q: np.ndarray, end_margin: float) -> np.ndarray:
    """Points (M, 2) where polyline ``p`` crosses polyline ``q``, leaving out those within
    ``end_margin`` metres (along either line) of either line's ends: lanes that merge or split meet
    at their ends, and that is no crossing."""
    a, b = p[:-1, None], p[1:, None]  # (P, 1, 2)
    c, d = q[None, :-1], q[None, 1:]  # (1, Q, 2)
    r, s = b - a, d - c

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    denom = cross(r, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(c - a, s) / denom
        u = cross(c - a, r) / denom
    hit = (np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    if not hit.any():
        return np.zeros((0, 2))
    i, j = np.nonzero(hit)
    arc_p = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    arc_q = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
    sp = arc_p[i] + t[i, j] * (arc_p[i + 1] - arc_p[i])
    sq = arc_q[j] + u[i, j] * (arc_q[j + 1] - arc_q[j])
    inner = (sp > end_margin) & (sp < arc_p[-1] - end_margin) & (sq > end_margin) & (sq < arc_q[-1] - end_margin)
    points = a[i, 0] + t[i, j, None] * r[i, 0]
    return np.asarray(points[inner])


def conflict_zones(env: Any, route: ReferencePath | None = None, *, spacing: float = 1.0,
                   end_margin: float = 1.0) -> list[tuple[float, float]]:
    """Arc-length intervals ``(s_start, s_end)`` of the ego's route (along ``route``, the ego's
    :func:`route_polyline` by default) where another lane of the road network crosses it: the
    junction's conflict area, which a car should not stop in (``Planner(keep_clear=True)``).

    A route lane's zone runs from its first to its last crossing point, widened on each side by the
    lane's width (half of it is the crossing lane's own width; the other half covers a crossing car
    off its centreline and the corners of a turning ego); lanes that only merge into or split from
    the route (meeting it at their ends, as at a roundabout's entries) give none. On intersection-v0
    the straight and left-turn connectors through the junction have a zone, the right turn, the
    approach and the exit lanes none. A gymnasium-wrapped env is read through its ``unwrapped`` env
    (session 38)."""
    env = getattr(env, "unwrapped", env)
    network = env.road.network
    lanes = _route_lanes(env)
    on_route = {(a, b) for a, b, _ in lanes}
    others = [_centreline(lane, spacing) for a in network.graph for b in network.graph[a] if (a, b) not in on_route
              for lane in network.graph[a][b]]
    reference = route if route is not None else ReferencePath(route_polyline(env))
    zones: list[tuple[float, float]] = []
    for index in lanes:
        lane = network.get_lane(index)
        line = _centreline(lane, spacing)
        found = [pts for q in others if len(pts := _crossings(line, q, end_margin))]
        if not found:
            continue
        s, _ = reference.project(np.concatenate(found))
        width = float(lane.width_at(0.0))
        zones.append((float(s.min()) - width, float(s.max()) + width))
    return zones


# ------------------------------------------------------------------------------- live scenes


class LiveSceneBuilder:
    """Keeps every vehicle's recent states and builds the current :class:`~irpred.scene.Scene`, with
    the same code that cuts recorded episodes into training samples (``scene_at``).

    Only the past is used: velocities are backward differences of recorded positions
    (:func:`~irpred.data.highway.causal_velocity`, the recorder's own), as in a real car.

    One frame per env step: an :meth:`observe` at the same ``env.time`` as the last one (nothing
    stepped in between) replaces that frame instead of adding a second, identical one (which made
    every backward-difference velocity 0). An env without a ``time`` attribute gets a frame per call.
    A gymnasium-wrapped env (what ``gym.make`` returns) is read through its ``unwrapped`` env."""

    def __init__(self, env: Any, scene_config: SceneConfig | None = None) -> None:
        env = getattr(env, "unwrapped", env)
        self.env = env
        self.config = scene_config or SceneConfig()
        # One observed frame per env step is one scene step: at another frequency the histories (and
        # their backward-difference velocities) would be on the wrong clock for the predictor.
        frequency = float(env.config["policy_frequency"])
        if abs(frequency * self.config.dt - 1.0) > 1e-9:
            raise PlanningError(f"the env steps at {frequency:g} Hz (its policy_frequency) but scenes are "
                                f"{self.config.dt:g} s apart (SceneConfig.dt, the predictor's step): make it with "
                                f"make_drive_env(DriveConfig(dt={self.config.dt:g})), or set its policy_frequency "
                                f"to {1.0 / self.config.dt:g}")
        # highway-env moves the road by simulation_frequency // policy_frequency frames of
        # 1 / simulation_frequency s per step: at its default 15 Hz under a 10 Hz policy that is one
        # frame, 1/15 s, while env.time still counts 0.1 s (checked since session 32; the histories
        # were on the wrong clock, silently)
        simulation = float(env.config["simulation_frequency"])
        step = (simulation // frequency) / simulation if simulation >= frequency else 0.0
        if abs(step - self.config.dt) > 1e-9:
            raise PlanningError(f"the env's simulation_frequency ({simulation:g} Hz) is not a multiple of its "
                                f"policy_frequency ({frequency:g} Hz): each step moves the road {step:g} s, not "
                                f"{self.config.dt:g} s; set simulation_frequency to a multiple of "
                                f"{frequency:g}, or make the env with make_drive_env")
        chunks, mask, kinds = map_polylines(env, self.config)
        self._map = (chunks, mask, kinds)
        self._ids: dict[int, int] = {}
        self._alive: list[Any] = []
        self._frames: list[dict[int, np.ndarray]] = []
        self._time: Any = None  # env.time at the last observe (None: not observed, or no clock)

    @property
    def vehicles(self) -> tuple[Any, ...]:
        """The simulator's vehicles by track id (a scene's ``agent_id``), in the order first observed;
        the AV is track 0."""
        return tuple(self._alive)

    def observe(self) -> None:
        """Record the current frame (call once per step, before :meth:`scene`; a second call at the same
        ``env.time`` replaces the frame recorded by the first)."""
        env = self.env
        frame: dict[int, np.ndarray] = {}
        for v in [env.vehicle] + [v for v in env.road.vehicles if v is not env.vehicle]:
            key = id(v)
            if key not in self._ids:
                self._ids[key] = len(self._alive)
                self._alive.append(v)
            frame[self._ids[key]] = simulator_state(v)
        now = getattr(env, "time", None)
        if now is not None and self._frames and self._time == now:
            # the same env step observed again (policy(env) called twice): one frame per step
            # (session 37: a duplicate frame zeroed every velocity)
            self._frames[-1] = frame
        else:
            self._frames.append(frame)
        self._time = now
        keep = self.config.history_steps + 1
        if len(self._frames) > keep:
            self._frames = self._frames[-keep:]

    def scene(self) -> Scene:
        """The scene at the last observed frame (AV = the env's controlled vehicle, slot 0)."""
        if not self._frames:
            raise PlanningError("scene: observe() at least one frame first")
        frames = self._frames
        tracks = sorted({t for f in frames for t in f})
        if tracks[0] != 0:
            raise PlanningError("scene: the AV must be observed")
        row = {t: i for i, t in enumerate(tracks)}
        n_frames, n_tracks = len(frames), len(tracks)
        states = np.zeros((n_tracks, n_frames, 7))
        valid = np.zeros((n_tracks, n_frames), dtype=np.bool_)
        for f, frame in enumerate(frames):
            for t, state in frame.items():
                states[row[t], f] = state
                valid[row[t], f] = True
        for i in range(n_tracks):
            states[i, :, 3:5] = causal_velocity(states[i], valid[i], self.config.dt)
        # early in an episode the history is shorter than H frames: the sampler masks the missing ones
        chunks, mask, kinds = self._map
        rec = Recording(source=f"highway:{self.env.irpred_drive_config.env_id}" if hasattr(
            self.env, "irpred_drive_config") else "highway:live", scenario_id="live", group="live",
            dt=self.config.dt, frames=np.arange(n_frames, dtype=np.int64), states=states, valid=valid,
            agent_type=np.full(n_tracks, _CAR, dtype=np.int64), agent_id=np.asarray(tracks, dtype=np.int64),
            av_index=0, lateral_source=np.full((n_tracks, n_frames), -1, dtype=np.int64),
            crash_frame=np.full(n_tracks, -1, dtype=np.int64), map_chunks=chunks, map_chunk_mask=mask,
            map_chunk_type=kinds)
        return scene_at(rec, n_frames - 1, self.config)


# ------------------------------------------------------------------------------- collisions


def crash_harm(ego: dict[str, float], partner: dict[str, float], harm_model: str = "lr4s") -> dict[str, float]:
    """The risk model's harm of a crash between two cars from their states at impact.

    Each dict holds x, y, heading (right-handed), speed, length, width. Delta-v of a party is
    m_other / (m_self + m_other) |v_self - v_other| (spec section 3) with masses from the true sizes;
    the impact area of each party comes from the direction of the other's centre. Returns the ego's,
    the partner's and the total (their sum: the expected number of MAIS3+ injured among the two)."""
    from irpred.risk.tables import agent_mass, harm_tables

    table = harm_tables()[harm_model].protected

    def vel(p: dict[str, float]) -> np.ndarray:
        return p["speed"] * np.array([np.cos(p["heading"]), np.sin(p["heading"])])

    m_e = agent_mass("car", ego["length"], ego["width"])
    m_p = agent_mass("car", partner["length"], partner["width"])
    rel = float(np.hypot(*(vel(ego) - vel(partner))))

    def party(self: dict[str, float], other: dict[str, float], dv: float) -> float:
        alpha = np.arctan2(other["y"] - self["y"], other["x"] - self["x"]) - self["heading"]
        alpha = abs((alpha + np.pi) % (2 * np.pi) - np.pi)
        area = 0 if alpha < np.pi / 4 else 1 if alpha < 3 * np.pi / 4 else 2
        coef = table.area_coefs[min(area, len(table.area_coefs) - 1)] if table.scheme != "none" else 0.0
        if table.kind == "logistic":
            return float(1.0 / (1.0 + np.exp(-(table.intercept + table.slope * dv + coef))))
        v_ref = table.v_refs[min(area, len(table.v_refs) - 1)]
        return float(min(1.0, (dv / v_ref) ** table.exponent))

    h_e = party(ego, partner, m_p / (m_e + m_p) * rel)
    h_p = party(partner, ego, m_e / (m_e + m_p) * rel)
    return {"ego": h_e, "partner": h_p, "total": h_e + h_p, "delta_v_ego": m_p / (m_e + m_p) * rel}


def _state(v: Any) -> dict[str, float]:
    return {"x": float(v.position[0]), "y": float(-v.position[1]), "heading": float(-v.heading),
            "speed": float(v.speed), "length": float(v.LENGTH), "width": float(v.WIDTH)}


class CollisionRecorder:
    """Catches the ego's first collision and its partner (highway-env sets ``crashed`` on both cars but
    never records with whom), with both states at the moment of impact.

    highway-env flags a crash in one of two ways: an overlap now sets ``crashed`` at once; a predicted
    overlap (within the step, at constant velocities) sets an ``impact`` on both cars, and their next
    ``Vehicle.step`` applies it and sets ``crashed``. The partner is the vehicle of whichever comes
    first. (Until session 33 only the first way was caught: after a predicted overlap the ego was
    already crashed when the next frame's collision checks ran, and the first vehicle it was checked
    against, often tens of metres away, was taken as the partner: 18 of idm's 23 crashes on seeds
    1000-1059, with that vehicle's speed, angle and harm.)"""

    def __init__(self, ego: Any) -> None:
        self.ego = ego
        self.partner: Any = None
        self.states: tuple[dict[str, float], dict[str, float]] | None = None
        self._original: Any = None

    def __enter__(self) -> CollisionRecorder:
        from highway_env.vehicle.objects import RoadObject

        original = RoadObject.handle_collisions
        recorder = self

        def handle_collisions(obj: Any, other: Any, dt: float = 0) -> None:
            ego = recorder.ego
            involved = obj is ego or other is ego
            # a crash, or a predicted one, not yet caught (one already flagged has its partner, or none
            # that can be named: better no partner than a wrong one)
            before = (involved and recorder.partner is None and not ego.crashed
                      and getattr(ego, "impact", None) is None)
            if before:
                pre = (_state(ego), _state(other if obj is ego else obj))
            original(obj, other, dt)
            if before and (ego.crashed or getattr(ego, "impact", None) is not None):
                recorder.partner = other if obj is ego else obj
                recorder.states = pre

        self._original = original
        RoadObject.handle_collisions = handle_collisions
        return self

    def __exit__(self, *exc: Any) -> None:
        from highway_env.vehicle.objects import RoadObject

        RoadObject.handle_collisions = self._original


def _min_ttc(env: Any, horizon: float = 10.0) -> float:
    """Time to collision with the nearest-to-collide vehicle within ``horizon`` seconds, at constant
    velocities: the first time the centres come closer than r = (w_a + w_b) / 2 + (l_a + l_b - w_a -
    w_b) / 4 (a disc per car of radius w / 2 + (l - w) / 4: 3.5 m for two 5 x 2 m cars); 0 while they
    are that close, inf when no vehicle comes that close within the horizon. Every vehicle counts,
    however far (a 60 m cut-off dropped those closing from farther, a TTC of 2 s at 30 m/s, until
    session 33)."""
    ego = env.vehicle
    best = np.inf
    p0 = np.asarray(ego.position)
    v0 = ego.speed * np.array([np.cos(ego.heading), np.sin(ego.heading)])
    for other in env.road.vehicles:
        if other is ego:
            continue
        dp = np.asarray(other.position) - p0
        dv = other.speed * np.array([np.cos(other.heading), np.sin(other.heading)]) - v0
        radius = 0.5 * (ego.WIDTH + other.WIDTH) + 0.25 * (ego.LENGTH + other.LENGTH - ego.WIDTH - other.WIDTH)
        a, b, c = float(dv @ dv), float(2 * dp @ dv), float(dp @ dp - radius**2)
        if c <= 0:
            return 0.0
        if a < 1e-9 or b >= 0:
            continue
        disc = b * b - 4 * a * c
        if disc < 0:
            continue
        t = (-b - np.sqrt(disc)) / (2 * a)
        if 0 <= t <= horizon:
            best = min(best, t)
    return float(best)


# ------------------------------------------------------------------------------- policies


def motion_direction(vehicle: Any) -> float:
    """The right-handed direction in which highway-env's kinematic vehicle moves: heading + slip
    beta = atan(tan(steering) / 2) of its last action, mirrored."""
    action = getattr(vehicle, "action", None) or {}
    beta = float(np.arctan(0.5 * np.tan(float(action.get("steering", 0.0)))))
    return float(-(vehicle.heading + beta))


class HighwayPlannerPolicy:
    """A :class:`~irpred.planning.Planner` driving highway-env's continuous ego, for any gymnasium loop.

    ``policy(env)`` (or ``policy.act(env)``) observes the road, builds the scene, plans, and returns the
    normalised ``ContinuousAction`` [acceleration, steering] in [-1, 1]. A new episode (another ego
    vehicle) resets it. The env must come from :func:`make_drive_env` (``continuous=True``) or have a
    ContinuousAction configured with the ranges in ``drive_config``. The default tracker steers within
    the smaller side of ``drive_config.steering_range`` (it clamps symmetrically); a ``tracker`` passed
    in must have the config's dt and stay within both of its ranges.

    A gymnasium-wrapped env (what ``gym.make`` returns) works as well: the policy reads
    ``env.unwrapped``. One plan per env step (so the planner's ``replan_hz`` must be 1 / ``drive_config.dt``,
    checked at the episode's start): a second call at the same ``env.time`` (nothing stepped
    since the last call) returns the last action again, without observing, planning or tracking anew
    (``last_plan``, ``last_scene``, ``cycle_ms`` and ``on_plan`` see one cycle per step); an env without
    a ``time`` attribute is planned for on every call.

    One policy drives one env at a time: it keeps the episode's recent frames (the scene's history)
    and its last command. Called with another env (or another episode), it starts afresh from that
    env's current frame, so calls that alternate between two envs plan every cycle from a one-frame
    history (simulator velocities, no acceleration): give each env its own policy. Driving envs one
    after another, or resetting an env mid-episode, needs nothing (session 38).
    """

    continuous = True

    def __init__(self, planner: Planner, drive_config: DriveConfig | None = None,
                 tracker: TrajectoryTracker | None = None,
                 on_plan: Callable[[Plan, Scene], None] | None = None) -> None:
        self.planner = planner
        self.drive_config = drive_config or DriveConfig()
        cfg = self.drive_config
        # The tracker clamps steering symmetrically; the env clips an action outside [-1, 1] without a
        # word, so a tracker reaching beyond the env's range on either side would steer less than it
        # thinks (an asymmetric range took its upper limit on both sides before session 34).
        steer_limit = min(-cfg.steering_range[0], cfg.steering_range[1])
        if tracker is None:
            tracker = TrajectoryTracker(TrackerConfig(dt=cfg.dt, accel_range=cfg.acceleration_range,
                                                      max_steering=steer_limit))
        else:
            tc = tracker.config
            if tc.max_steering > steer_limit + 1e-12:
                raise PlanningError(f"tracker: its max_steering {tc.max_steering:g} rad exceeds the drive "
                                    f"config's steering range {cfg.steering_range} on one side (the env "
                                    f"would clip the action silently)")
            if tc.accel_range[0] < cfg.acceleration_range[0] - 1e-12 \
                    or tc.accel_range[1] > cfg.acceleration_range[1] + 1e-12:
                raise PlanningError(f"tracker: its accel_range {tc.accel_range} reaches beyond the drive "
                                    f"config's acceleration_range {cfg.acceleration_range} (the env would "
                                    f"clip the action silently)")
            if abs(tc.dt - cfg.dt) > 1e-12:
                raise PlanningError(f"tracker: its dt {tc.dt:g} s differs from the drive config's {cfg.dt:g} s")
        self.tracker = tracker
        self.on_plan = on_plan
        self._ego: Any = None
        self._builder: LiveSceneBuilder | None = None
        self._route: ReferencePath | None = None
        self._zones: list[tuple[float, float]] = []
        self._blocked: BlockedRouteTimer | None = None
        self._last_accel = 0.0
        self._last_action: tuple[Any, np.ndarray] | None = None  # (env.time, action) of the last act
        self.last_plan: Plan | None = None
        self.last_scene: Scene | None = None
        self.cycle_ms: list[float] = []
        self.stage_ms: list[dict[str, float]] = []

    def reset(self, env: Any) -> None:
        # The action is [acceleration, steering] in [-1, 1]: a DiscreteMetaAction env failed inside
        # highway-env's step with "only 0-dimensional arrays can be converted to Python scalars".
        from highway_env.envs.common.action import ContinuousAction

        env = getattr(env, "unwrapped", env)  # gym.make's wrappers forward no attributes
        if not isinstance(getattr(env, "action_type", None), ContinuousAction):
            raise PlanningError(f"env: HighwayPlannerPolicy needs a ContinuousAction env, got "
                                f"{type(getattr(env, 'action_type', None)).__name__}; make it with "
                                f"make_drive_env(DriveConfig(...)) (continuous=True)")
        self._check_action_type(env.action_type)
        check_drive_config(env, self.drive_config)
        self._ego = env.vehicle
        self._builder = LiveSceneBuilder(env)
        # the policy plans on every env step (checked after the env's own clock above): a planner told it
        # runs at another rate compared its consistency term against the previous plan at the wrong
        # shift (session 39)
        hz = getattr(self.planner, "replan_hz", None)
        if isinstance(hz, (int, float)) and abs(hz * self.drive_config.dt - 1.0) > 1e-9:
            raise PlanningError(f"planner.replan_hz: must be the env's step rate ({1.0 / self.drive_config.dt:g} Hz: "
                                f"the policy plans on every step), got {hz:g}")
        self._route = ReferencePath(route_polyline(env))
        # the junction's conflict zones along the route, for a planner that keeps them clear
        self._zones = conflict_zones(env, self._route) if self.planner.keep_clear else []
        self._blocked = None if self.planner.side_pass is None else \
            BlockedRouteTimer(self.planner.side_pass, dt=self.drive_config.dt)
        self._last_accel = 0.0
        self._last_action = None
        self.last_plan, self.last_scene = None, None  # the previous episode's plan is no plan to keep to
        self.tracker.reset()
        self.cycle_ms = []
        self.stage_ms = []

    def _check_action_type(self, action_type: Any) -> None:
        """The action is normalised with ``drive_config``'s ranges and read by the env with its own: a
        ContinuousAction at highway-env's default (-5, 5) m/s^2 turned a commanded 0 m/s^2 into
        +1.7 m/s^2, silently. Both controls must be on (a one-control env takes a 1-vector), and the
        tracker models the kinematic bicycle, not highway-env's dynamical one."""
        cfg = self.drive_config
        if not (action_type.longitudinal and action_type.lateral):
            raise PlanningError("env: HighwayPlannerPolicy needs a ContinuousAction with both controls "
                                f"(longitudinal and lateral), got longitudinal={action_type.longitudinal}, "
                                f"lateral={action_type.lateral}")
        if getattr(action_type, "dynamical", False):
            raise PlanningError("env: HighwayPlannerPolicy tracks a kinematic vehicle; the env's ContinuousAction "
                                "has dynamical=True")
        for name in ("acceleration_range", "steering_range"):
            env_range, ours = tuple(getattr(action_type, name)), getattr(cfg, name)
            if len(env_range) != 2 or not np.allclose(env_range, ours, rtol=0.0, atol=1e-9):
                raise PlanningError(f"env: its ContinuousAction's {name} {env_range} differs from the "
                                    f"policy's DriveConfig.{name} {ours}: the actions would be scaled wrongly; "
                                    f"pass HighwayPlannerPolicy(planner, DriveConfig({name}=...)) with the env's "
                                    f"range, or make the env with make_drive_env")

    @property
    def route(self) -> ReferencePath | None:
        return self._route

    @property
    def scene_builder(self) -> LiveSceneBuilder | None:
        """The builder of this episode's scenes (its ``vehicles`` map a scene's ``agent_id`` back to
        the simulator's vehicles); None before the first action."""
        return self._builder

    def __call__(self, env: Any) -> np.ndarray:
        return self.act(env)

    def act(self, env: Any) -> np.ndarray:
        env = getattr(env, "unwrapped", env)  # gym.make's wrappers forward no attributes (session 37)
        if env.vehicle is not self._ego or self._builder is None:
            self.reset(env)
        assert self._builder is not None and self._route is not None
        # the same env step again (session 37: a second call recorded a duplicate frame, which zeroed
        # every velocity, and planned from the first call's commanded acceleration): the same action
        now = getattr(env, "time", None)
        if now is not None and self._last_action is not None and self._last_action[0] == now:
            return self._last_action[1].copy()
        t0 = time.perf_counter()
        self._builder.observe()
        scene = self._builder.scene()
        ego = env.vehicle
        previous = self.last_plan.trajectory if self.last_plan is not None else None
        blocked = self._blocked is not None and self._blocked.update(scene, self._route, float(ego.speed))
        # the last commanded acceleration, within +-4 m/s^2 and the lattice's own limit (which
        # Planner.plan enforces since session 38; the presets' 8 m/s^2 leaves the +-4 as it was)
        bound = min(4.0, self.planner.lattice_config.max_acceleration)
        plan = self.planner.plan(scene, self._route, ego_speed=float(ego.speed),
                                 ego_acceleration=float(np.clip(self._last_accel, -bound, bound)),
                                 ego_yaw=motion_direction(ego), previous=previous, keep_clear=self._zones,
                                 route_blocked=blocked)
        accel, steer = self.tracker.action(float(ego.position[0]), float(-ego.position[1]), float(-ego.heading),
                                           float(ego.speed), plan.trajectory)
        self._last_accel = accel
        cycle = (time.perf_counter() - t0) * 1e3
        self.cycle_ms.append(plan.timings_ms["total"])
        self.stage_ms.append({**plan.timings_ms, "policy": cycle})
        self.last_plan, self.last_scene = plan, scene
        if self.on_plan is not None:
            self.on_plan(plan, scene)
        lo_a, hi_a = self.drive_config.acceleration_range
        lo_s, hi_s = self.drive_config.steering_range
        steer_hw = -steer  # back to highway-env's left-handed frame
        action = np.array([2 * (accel - lo_a) / (hi_a - lo_a) - 1, 2 * (steer_hw - lo_s) / (hi_s - lo_s) - 1],
                          dtype=np.float32)
        self._last_action = None if now is None else (now, action.copy())
        return action


# The named planners that are rule policies (RulePolicy), not lattice Planners: no RiskConfig, no harm floor.
RULE_POLICIES = ("idm", "yield")


class RulePolicy:
    """highway-env's own controlled vehicle (DiscreteMetaAction): ``idm`` holds the lane speed (the
    env's default AV: IDLE), ``yield`` is the data generator's constant-velocity yielding rule."""

    continuous = False

    def __init__(self, name: str) -> None:
        if name not in RULE_POLICIES:
            raise PlanningError(f"planner: unknown rule policy {name!r}")
        self.name = name
        self._policy: Callable[[int], int] | None = None
        self._ego: Any = None
        self._step = 0
        self.cycle_ms: list[float] = []
        self.stage_ms: list[dict[str, float]] = []
        self.last_plan = None

    def reset(self, env: Any) -> None:
        from irpred.data.highway import _policy

        env = getattr(env, "unwrapped", env)
        # the rules pick DiscreteMetaAction indices: a ContinuousAction env (make_drive_env's default)
        # failed with "'RoutedContinuousAction' object has no attribute 'actions_indexes'" (session 38)
        indexes = getattr(getattr(env, "action_type", None), "actions_indexes", None)
        if not isinstance(indexes, dict) or not {"SLOWER", "IDLE", "FASTER"} <= set(indexes):
            raise PlanningError(f"env: RulePolicy({self.name!r}) needs highway-env's DiscreteMetaAction env "
                                f"(SLOWER / IDLE / FASTER), got {type(getattr(env, 'action_type', None)).__name__}; "
                                f"make it with make_drive_env(DriveConfig(...), continuous=False)")
        self._ego = env.vehicle
        self._step = 0
        self.cycle_ms = []
        self.stage_ms = []
        if self.name == "idm":
            self._policy = lambda step: env.action_type.actions_indexes["IDLE"]
        else:
            self._policy = _policy("yield", env, np.random.default_rng(0), HighwayConfig(env_id=env.spec.id
                                   if env.spec is not None else "intersection-v0"))

    def __call__(self, env: Any) -> int:
        return self.act(env)

    def act(self, env: Any) -> int:
        env = getattr(env, "unwrapped", env)
        if env.vehicle is not self._ego or self._policy is None:
            self.reset(env)
        assert self._policy is not None
        t0 = time.perf_counter()
        action = int(self._policy(self._step))
        self.cycle_ms.append((time.perf_counter() - t0) * 1e3)
        self._step += 1
        return action


# ------------------------------------------------------------------------------- episodes


@dataclass
class EpisodeResult:
    """What happened in one closed-loop episode (the JSON record of ``irpred drive``)."""

    seed: int
    planner: str
    env: str
    crashed: bool
    partner: dict[str, Any] | None
    crash_harm: float
    arrived: bool
    duration_s: float
    mean_speed: float
    max_abs_jerk: float
    min_ttc: float | None
    cycle_ms: list[float] = field(default_factory=list)
    families: dict[str, int] = field(default_factory=dict)
    # other vehicles that crashed among themselves (not with the AV) by the episode's end: highway-env
    # leaves crashed cars where they stopped, so one crash in the junction blocks it for good and an AV
    # behind it can only time out
    traffic_crashes: int = 0

    def to_json(self) -> dict[str, Any]:
        return {"seed": self.seed, "planner": self.planner, "env": self.env, "crashed": self.crashed,
                "partner": self.partner, "crash_harm": self.crash_harm, "arrived": self.arrived,
                "duration_s": self.duration_s, "mean_speed": self.mean_speed, "max_abs_jerk": self.max_abs_jerk,
                "min_ttc": self.min_ttc, "cycle_ms": [round(c, 3) for c in self.cycle_ms],
                "families": self.families, "traffic_crashes": self.traffic_crashes}


def check_drive_config(env: Any, cfg: DriveConfig) -> None:
    """``cfg`` describes ``env``: its dt is the env's step and its env_id the env's. A DriveConfig(dt=0.2)
    on a 10 Hz env reported 2 s for a 1 s episode (and scaled the jerk and the tracker's gain), another
    env_id mislabelled the record or failed deep ("no attribute 'has_arrived'"; session 32). A wrapped
    env is read through its ``unwrapped`` env."""
    env = getattr(env, "unwrapped", env)
    config = getattr(env, "config", None)
    if isinstance(config, dict) and "policy_frequency" in config:
        frequency = float(config["policy_frequency"])
        if abs(frequency * cfg.dt - 1.0) > 1e-9:
            raise PlanningError(f"drive_config.dt: {cfg.dt:g} s, but the env steps at {frequency:g} Hz "
                                f"(its policy_frequency); pass DriveConfig(dt={1.0 / frequency:g})")
    own = getattr(env, "irpred_drive_config", None)
    spec = getattr(env, "spec", None)
    env_id = own.env_id if own is not None else getattr(spec, "id", None)
    if env_id is not None and env_id != cfg.env_id:
        raise PlanningError(f"drive_config.env_id: {cfg.env_id!r}, but the env is {env_id!r}")


def _arrived(env: Any, route: ReferencePath | None, cfg: DriveConfig) -> bool:
    ego = env.vehicle
    if cfg.env_id == "intersection-v0":
        return bool(env.has_arrived(ego))
    if route is None:
        return False
    s, _ = route.project(np.array([ego.position[0], -ego.position[1]]))
    return bool(float(s) >= route.length - cfg.arrival_margin_m)


def run_episode(env: Any, policy: Any, seed: int, *, planner_name: str = "", drive_config: DriveConfig | None = None,
                on_step: Callable[[Any, Any], None] | None = None) -> EpisodeResult:
    """Run one episode of ``env`` seeded with ``seed`` under ``policy`` (``policy(env) -> action``) until a
    crash, arrival or ``max_duration_s``; returns its measurements. ``on_step(env, policy)`` is called
    after every step (recording a GIF, for example). ``policy`` may be any callable; its
    ``reset(env)``, where it has one, is called after the env's reset, and its ``cycle_ms`` (a list of
    cycle times), where it has one, is the record's.

    A gymnasium-wrapped env (``gym.make``'s, ``RecordEpisodeStatistics``, ``TimeLimit``, an
    ``ObservationWrapper`` of your own) is reset and stepped through its wrappers and read (vehicles,
    road, config) through its ``unwrapped`` env; ``policy`` and ``on_step`` get the env as passed. The
    episode also ends when a step is truncated (a ``TimeLimit`` shorter than ``max_duration_s``: a
    time-out then). Only an unwrapped env has its observation switched off for the episode (nothing
    reads it; ~20 % of a step): a wrapper may read it. (Before session 38 a wrapped env failed with
    "'TimeLimit' object has no attribute 'observation_type'", and without ``drive_config`` its
    ``irpred_drive_config`` was not found.)"""
    base = getattr(env, "unwrapped", env)
    cfg = drive_config or getattr(base, "irpred_drive_config", None) or DriveConfig()
    check_drive_config(base, cfg)
    # highway-env's intersection-v0 reset sets IDMVehicle's class-wide gaps and accelerations for the
    # whole process: a roundabout-v0 or merge-v0 episode driven after one in the same process met other
    # traffic than in a fresh process (session 38; intersection-v0 sets its values again at its reset)
    from irpred.data.highway import restore_idm_defaults

    restore_idm_defaults()
    env.reset(seed=int(seed))
    if env is not base:
        return _drive_episode(env, policy, seed, planner_name, cfg, on_step)
    observation_type = env.observation_type
    observation_type.observe = lambda: None  # nothing reads the observation; it costs ~20 % of a step
    try:
        return _drive_episode(env, policy, seed, planner_name, cfg, on_step)
    finally:  # the env observes again afterwards (obs was None until the next reset, session 32)
        observation_type.__dict__.pop("observe", None)


def _drive_episode(env: Any, policy: Any, seed: int, planner_name: str, cfg: DriveConfig,
                   on_step: Callable[[Any, Any], None] | None) -> EpisodeResult:
    wrapped, env = env, getattr(env, "unwrapped", env)  # stepped through the wrappers, read unwrapped
    reset = getattr(policy, "reset", None)
    if callable(reset):  # a plain function is a policy too (it was an AttributeError before session 38)
        reset(wrapped)
    ego = env.vehicle
    route = ReferencePath(route_polyline(env))
    steps = int(round(cfg.max_duration_s / cfg.dt))
    speeds = [float(ego.speed)]
    ttc = np.inf
    families: dict[str, int] = {}
    arrived = False
    with CollisionRecorder(ego) as collisions:
        for _ in range(steps):
            action = policy(wrapped)
            plan = getattr(policy, "last_plan", None)
            if plan is not None:
                families[plan.family.split(":")[0]] = families.get(plan.family.split(":")[0], 0) + 1
            _, _, terminated, truncated, _ = wrapped.step(action)
            speeds.append(float(ego.speed))
            ttc = min(ttc, _min_ttc(env))
            if on_step is not None:
                on_step(wrapped, policy)
            # the env ending an episode without a crash is an arrival too (merge-v0 ends past the merge)
            arrived = _arrived(env, route, cfg) or bool(terminated and not ego.crashed)
            # truncated: a TimeLimit of the caller's (make_drive_env's own duration lies past
            # max_duration_s, so its episodes never get here truncated)
            if ego.crashed or arrived or terminated or truncated:
                break
    speeds_arr = np.asarray(speeds)
    accel = np.diff(speeds_arr) / cfg.dt
    jerk = np.diff(accel) / cfg.dt if len(accel) > 1 else np.zeros(1)
    partner = None
    harm = 0.0
    if ego.crashed:
        if collisions.partner is not None and collisions.states is not None:
            e_state, p_state = collisions.states
            harms = crash_harm(e_state, p_state)
            harm = harms["total"]
            rel = np.array([p_state["x"] - e_state["x"], p_state["y"] - e_state["y"]])
            along = float(rel @ np.array([np.cos(e_state["heading"]), np.sin(e_state["heading"])]))
            dyaw = abs((p_state["heading"] - e_state["heading"] + np.pi) % (2 * np.pi) - np.pi)
            # rear-end: the partner comes from behind in (about) the same direction; head-on: opposite
            # directions, ahead; otherwise a crossing or side impact
            kind = ("rear-end" if along < -1.0 and dyaw < np.pi / 4 else
                    "front" if along > 1.0 and dyaw < np.pi / 4 else
                    "head-on" if dyaw > 3 * np.pi / 4 else "crossing")
            partner = {"kind": kind, "relative": "behind" if along < -1.0 else "ahead" if along > 1.0 else "side",
                       "speed": p_state["speed"], "ego_speed": e_state["speed"],
                       "delta_v_ego": harms["delta_v_ego"], "ego_harm": harms["ego"],
                       "partner_harm": harms["partner"]}
        else:  # a crash without a partner vehicle (highway-env also crashes vehicles onto obstacles)
            partner = {"relative": "unknown"}
    traffic = sum(1 for v in env.road.vehicles
                  if v is not ego and v is not collisions.partner and getattr(v, "crashed", False))
    return EpisodeResult(
        seed=int(seed), planner=planner_name, env=cfg.env_id, crashed=bool(ego.crashed), partner=partner,
        crash_harm=float(harm), arrived=bool(arrived and not ego.crashed), duration_s=float((len(speeds) - 1) * cfg.dt),
        mean_speed=float(speeds_arr[1:].mean()) if len(speeds_arr) > 1 else float(speeds_arr[0]),
        max_abs_jerk=float(np.abs(jerk).max()) if jerk.size else 0.0,
        min_ttc=None if not np.isfinite(ttc) else float(ttc), cycle_ms=list(getattr(policy, "cycle_ms", [])),
        families=families,
        traffic_crashes=int(traffic))
