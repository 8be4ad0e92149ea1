"""The built-in benchmark source: highway-env episodes recorded at 10 Hz (spec section 2.2).

One episode becomes one :class:`~irpred.data.recording.Recording`: every vehicle's state at every
step, lane centrelines and road edges as polylines, the lateral intention from each vehicle's route
and the frame of each vehicle's first crash. The AV (highway-env's controlled vehicle) follows a policy
drawn per episode from a configurable mix, so that both normal and accident episodes occur.

highway-env draws with y pointing down the screen, so its (x, y, heading) frame is left-handed as a
picture (a route highway-env calls a left turn has decreasing heading). Everything is mirrored once
(y -> -y, yaw -> -yaw, vy -> -vy) while recording, which makes left turns counter-clockwise.

Everything is deterministic given (seed, episode index): the environment is reset with a seed derived
from both, and the policy draws from its own generator seeded the same way.
"""

from __future__ import annotations

import importlib.metadata
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from irpred.data.config import ConfigError, SceneConfig
from irpred.data.intention import LEFT, RIGHT, STRAIGHT
from irpred.data.recording import Recording, backward_difference_velocity, chunk_polylines, resample_polyline
from irpred.scene import AGENT_TYPES, MAP_TYPES

PINNED_VERSIONS = {"highway-env": "1.12.1", "gymnasium": "1.4.0"}
SUPPORTED_ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")
POLICIES = ("yield", "aggressive", "idle", "random")
# intersection-v0 routes: destination o{(a + k) % 4} from origin o{a} is a left/straight/right turn
_TURN_BY_OFFSET = {1: LEFT, 2: STRAIGHT, 3: RIGHT}
_CAR = AGENT_TYPES.index("car")
_CENTERLINE, _EDGE, _DIVIDER = (MAP_TYPES.index(n) for n in ("lane_centerline", "road_edge", "lane_divider"))


@dataclass(frozen=True)
class HighwayConfig:
    """How episodes are simulated and how the AV is driven."""

    env_id: str = "intersection-v0"
    seed: int = 0
    # [Hz] physics; equal to the record rate by default (collisions are checked with look-ahead, and
    # 20 Hz doubles the generation time for no visible difference in the tracks)
    simulation_frequency: int = 10
    max_duration_s: float = 30.0  # hard cap on an episode's length
    post_terminal_s: float = 5.0  # keep simulating after the AV arrives or crashes, so samples have futures
    initial_vehicle_count: int = 10
    spawn_probability: float = 0.8  # highway-env's default is 0.6; denser traffic gives more crashes
    # policy name -> weight; drawn once per episode for the AV
    # (tuned so that >= 15 % of the intersection samples are accident samples, see the README)
    policy_mix: dict[str, float] = field(default_factory=lambda: {"yield": 0.35, "aggressive": 0.15, "idle": 0.15,
                                                                   "random": 0.35})
    # [m] the yield policy brakes when a predicted centre gap falls below this; under the 4 m of two cars
    # passing in adjacent lanes, else oncoming traffic would stop the AV for good
    yield_distance: float = 3.5
    yield_horizon_s: float = 3.0  # [s] constant-velocity look-ahead of the yield policy
    random_hold_steps: int = 10  # the random policy holds each action this many steps

    def __post_init__(self) -> None:
        if self.env_id not in SUPPORTED_ENVS:
            raise ConfigError(f"HighwayConfig.env_id must be one of {SUPPORTED_ENVS}, got {self.env_id!r}")
        unknown = sorted(set(self.policy_mix) - set(POLICIES))
        if unknown:
            raise ConfigError(f"HighwayConfig.policy_mix: unknown policies {unknown}; known: {POLICIES}")
        weights = list(self.policy_mix.values())
        if not weights or any(not np.isfinite(w) or w < 0 for w in weights) or sum(weights) <= 0:
            raise ConfigError("HighwayConfig.policy_mix weights must be >= 0 with a positive sum, "
                              f"got {self.policy_mix}")
        for name in ("max_duration_s", "post_terminal_s", "yield_distance", "yield_horizon_s"):
            if not 0 < getattr(self, name) < np.inf:  # inf: an episode that never ends
                raise ConfigError(f"HighwayConfig.{name} must be > 0 and finite, got {getattr(self, name)!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            # SeedSequence([seed, episode]) takes only non-negative integers
            raise ConfigError(f"HighwayConfig.seed must be an integer >= 0, got {self.seed!r}")
        if self.simulation_frequency < 1 or self.random_hold_steps < 1 or self.initial_vehicle_count < 1:
            raise ConfigError("HighwayConfig.simulation_frequency, random_hold_steps and initial_vehicle_count "
                              "must be >= 1")
        if not 0.0 <= self.spawn_probability <= 1.0:
            raise ConfigError(f"HighwayConfig.spawn_probability must lie in [0, 1], got {self.spawn_probability}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class EpisodeSummary:
    """What happened in one episode (for the accident-episode share in the stats)."""

    episode: int
    policy: str
    steps: int
    vehicles: int
    av_crashed: bool
    any_crash: bool


def parse_policy_mix(text: str) -> dict[str, float]:
    """Parse ``"yield=0.4,aggressive=0.3"`` into a dict; raises ConfigError naming the bad item."""
    mix: dict[str, float] = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, weight = item.partition("=")
        if not sep:
            raise ConfigError(f"--policy-mix item {item!r} must read NAME=WEIGHT")
        try:
            mix[name.strip()] = float(weight)
        except ValueError:
            raise ConfigError(f"--policy-mix item {item!r}: weight {weight!r} is not a number") from None
    return mix


def check_versions() -> dict[str, str]:
    """The installed simulator versions; refuses to run on other versions than the pinned ones."""
    found = {name: importlib.metadata.version(name) for name in PINNED_VERSIONS}
    wrong = {n: v for n, v in found.items() if v != PINNED_VERSIONS[n]}
    if wrong:
        raise RuntimeError(f"highway benchmark needs {PINNED_VERSIONS} for reproducible data, found {found}")
    return found


def make_env(hcfg: HighwayConfig, scfg: SceneConfig) -> Any:
    """The unwrapped highway-env environment, stepping at the scene rate."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    policy_frequency = int(round(1.0 / scfg.dt))
    if abs(policy_frequency * scfg.dt - 1.0) > 1e-9 or hcfg.simulation_frequency % policy_frequency:
        raise ConfigError(f"highway-env needs 1/dt ({1 / scfg.dt}) to be an integer dividing "
                          f"simulation_frequency ({hcfg.simulation_frequency})")
    config: dict[str, Any] = {
        "policy_frequency": policy_frequency,
        "simulation_frequency": hcfg.simulation_frequency,
        "duration": hcfg.max_duration_s + hcfg.post_terminal_s + 1.0,  # we end episodes ourselves
    }
    if hcfg.env_id == "intersection-v0":
        config.update(destination=None, initial_vehicle_count=hcfg.initial_vehicle_count,
                      spawn_probability=hcfg.spawn_probability)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # roundabout-v0/merge-v0 "out of date" notices
        return gym.make(hcfg.env_id, config=config).unwrapped


def map_polylines(env: Any, scfg: SceneConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lane centrelines, road edges (continuous side lines) and dividers (striped) as world chunks."""
    from highway_env.road.lane import LineType

    lines: list[np.ndarray] = []
    kinds: list[int] = []
    spacing = scfg.map_point_spacing
    for to_dict in env.road.network.graph.values():
        for lanes in to_dict.values():
            for lane in lanes:
                s = np.linspace(0.0, lane.length, max(2, int(np.ceil(lane.length / 0.5)) + 1))
                for lateral, kind in ((0.0, _CENTERLINE), *(
                        ((side - 0.5) * lane.width_at(0.0), _EDGE if lt in (LineType.CONTINUOUS,
                                                                            LineType.CONTINUOUS_LINE) else _DIVIDER)
                        for side, lt in enumerate(lane.line_types) if lt != LineType.NONE)):
                    pts = np.array([lane.position(si, lateral) for si in s])
                    pts[:, 1] *= -1.0  # mirror to right-handed (module docstring)
                    line = resample_polyline(pts, spacing)
                    if len(line):
                        lines.append(line)
                        kinds.append(kind)
    return chunk_polylines(lines, kinds, scfg.points_per_polyline)


def _route_turn(vehicle: Any, origin_node: str) -> int:
    """The lateral class of an intersection route from its origin ``o{a}``/``ir{a}`` to ``o{b}``."""
    route = getattr(vehicle, "route", None) or []
    if not route or not origin_node[-1:].isdigit():
        return -1
    destination = route[-1][1]
    if not (destination.startswith("o") and destination[1:].isdigit()):
        return -1
    return _TURN_BY_OFFSET.get((int(destination[1:]) - int(origin_node[-1])) % 4, -1)


def _policy(name: str, env: Any, rng: np.random.Generator, hcfg: HighwayConfig
            ) -> Callable[[int], int]:
    actions = env.action_type.actions_indexes
    slower, idle, faster = actions["SLOWER"], actions["IDLE"], actions["FASTER"]
    if name == "aggressive":
        return lambda step: faster
    if name == "idle":
        return lambda step: idle
    if name == "random":
        choices = (slower, idle, faster)
        held = {"action": idle}

        def random_policy(step: int) -> int:
            if step % hcfg.random_hold_steps == 0:
                held["action"] = int(choices[rng.integers(len(choices))])
            return held["action"]
        return random_policy

    horizons = np.linspace(0.0, hcfg.yield_horizon_s, 13)

    def yield_policy(step: int) -> int:
        # brake when any vehicle not behind us is predicted (constant velocity) to come too close
        av = env.vehicle
        heading = np.array([np.cos(av.heading), np.sin(av.heading)])
        for other in env.road.vehicles:
            if other is av:
                continue
            rel = other.position - av.position
            if rel @ heading < -2.0 or np.hypot(*rel) > 40.0:
                continue
            rel_vel = other.velocity - av.velocity
            if rel @ rel_vel >= 0.0:  # not closing in: waiting behind a stopped car would never end
                continue
            gap = rel[None] + horizons[:, None] * rel_vel[None]
            if np.hypot(gap[:, 0], gap[:, 1]).min() < hcfg.yield_distance:
                return slower
        return faster
    return yield_policy


def simulator_state(vehicle: Any) -> np.ndarray:
    """A vehicle's world state (x, y, yaw, vx, vy, length, width), mirrored to right-handed axes; vx, vy
    hold highway-env's own velocity (see :func:`causal_velocity`)."""
    return np.array([vehicle.position[0], -vehicle.position[1], -vehicle.heading, vehicle.velocity[0],
                     -vehicle.velocity[1], vehicle.LENGTH, vehicle.WIDTH])


def causal_velocity(states: np.ndarray, valid: np.ndarray, dt: float) -> np.ndarray:
    """Velocities (F, 2) of one track of :func:`simulator_state` rows, from the past only.

    highway-env's own ``velocity`` ignores the slip angle (its source says so), so it disagrees with
    the recorded motion by up to ~4 m/s in turns: velocities are backward differences of the positions,
    and the simulator's velocity stands in only at a track's first frame (no earlier position). Both the
    recorder and the live scene builder of the planning loop use this, so training and driving see the
    same features."""
    return backward_difference_velocity(states[:, :2], valid, dt, fallback=states[:, 3:5])


def _no_observation() -> None:
    return None


#: The class attributes of highway-env's IDMVehicle (the other vehicles of every supported env) that
#: ``IntersectionEnv._make_vehicles`` overwrites for the whole process (7, 6, -3), as the pinned
#: highway-env 1.12.1 defines them: roundabout-v0 and merge-v0 episodes simulated after an
#: intersection-v0 episode in the same process drove with the intersection's gaps and accelerations,
#: so a benchmark generated with ``--workers 1`` (every environment in one process) had 547 / 1,097
#: held-out roundabout-v0 / merge-v0 samples where one generated with 2 workers (a fresh process per
#: environment) had 554 / 1,137 (session 38). :func:`generate_episode` sets them back before each reset.
IDM_CLASS_DEFAULTS: dict[str, float] = {"DISTANCE_WANTED": 10.0, "COMFORT_ACC_MAX": 3.0, "COMFORT_ACC_MIN": -5.0}


def restore_idm_defaults() -> None:
    """Undo what an intersection-v0 reset did to highway-env's IDMVehicle class (see
    :data:`IDM_CLASS_DEFAULTS`); intersection-v0 sets its own values again at its next reset."""
    from highway_env.vehicle.behavior import IDMVehicle

    for name, value in IDM_CLASS_DEFAULTS.items():
        setattr(IDMVehicle, name, value)


def generate_episode(env: Any, episode: int, hcfg: HighwayConfig, scfg: SceneConfig
                     ) -> tuple[Recording, EpisodeSummary]:
    """Simulate one episode and record it."""
    seed_seq = np.random.SeedSequence([hcfg.seed, episode])
    env_seed = int(seed_seq.generate_state(1)[0])
    rng = np.random.default_rng(seed_seq)
    restore_idm_defaults()  # the episode must not depend on what this process simulated before
    env.reset(seed=env_seed)
    # nothing reads the agent observation; computing it is ~20 % of the generation time
    env.observation_type.observe = _no_observation
    names = list(hcfg.policy_mix)
    weights = np.array([hcfg.policy_mix[n] for n in names], dtype=np.float64)
    policy_name = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    policy = _policy(policy_name, env, rng, hcfg)
    is_intersection = hcfg.env_id == "intersection-v0"

    index_of: dict[int, int] = {}
    alive: list[Any] = []  # keeps vehicle objects referenced so id() stays unique within the episode
    turn_of: list[int] = []
    rows: list[list[tuple[int, np.ndarray, int, bool]]] = []  # per frame: (track, state, lateral, crashed)

    def record() -> None:
        frame: list[tuple[int, np.ndarray, int, bool]] = []
        vehicles = [env.vehicle] + [v for v in env.road.vehicles if v is not env.vehicle]
        for v in vehicles:
            key = id(v)
            if key not in index_of:
                index_of[key] = len(alive)
                alive.append(v)
                turn_of.append(_route_turn(v, v.lane_index[0]) if is_intersection else -1)
            track = index_of[key]
            state = simulator_state(v)
            lateral = turn_of[track]
            if lateral >= 0 and str(v.lane_index[0]).startswith("il"):
                lateral = STRAIGHT  # past the junction: the remaining manoeuvre is straight on
            frame.append((track, state, lateral, bool(v.crashed)))
        rows.append(frame)

    record()
    max_steps = int(round(hcfg.max_duration_s / scfg.dt))
    post_steps = int(round(hcfg.post_terminal_s / scfg.dt))
    terminal_at: int | None = None
    for step in range(max_steps + post_steps):
        _, _, terminated, _, _ = env.step(policy(step))
        record()
        if terminal_at is None and (terminated or env.vehicle.crashed or step + 1 >= max_steps):
            terminal_at = step
        if terminal_at is not None and step - terminal_at >= post_steps:
            break

    n_frames, n_tracks = len(rows), len(alive)
    states = np.zeros((n_tracks, n_frames, 7))
    valid = np.zeros((n_tracks, n_frames), dtype=np.bool_)
    lateral = np.full((n_tracks, n_frames), -1, dtype=np.int64)
    crash_frame = np.full(n_tracks, -1, dtype=np.int64)
    for f, frame in enumerate(rows):
        for track, state, lat, crashed in frame:
            states[track, f] = state
            valid[track, f] = True
            lateral[track, f] = lat
            if crashed and crash_frame[track] < 0:
                crash_frame[track] = f
    for track in range(n_tracks):
        states[track, :, 3:5] = causal_velocity(states[track], valid[track], scfg.dt)
    chunks, chunk_mask, chunk_type = map_polylines(env, scfg)
    scenario_id = f"highway:{hcfg.env_id}:seed{hcfg.seed}:ep{episode:06d}"
    recording = Recording(
        source=f"highway:{hcfg.env_id}", scenario_id=scenario_id, group=scenario_id, dt=scfg.dt,
        frames=np.arange(n_frames, dtype=np.int64), states=states, valid=valid,
        agent_type=np.full(n_tracks, _CAR, dtype=np.int64), agent_id=np.arange(n_tracks, dtype=np.int64),
        av_index=0, lateral_source=lateral, crash_frame=crash_frame, map_chunks=chunks,
        map_chunk_mask=chunk_mask, map_chunk_type=chunk_type,
    )
    summary = EpisodeSummary(episode=episode, policy=policy_name, steps=n_frames, vehicles=n_tracks,
                             av_crashed=bool(crash_frame[0] >= 0), any_crash=bool((crash_frame >= 0).any()))
    return recording, summary
