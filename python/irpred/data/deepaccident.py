"""An exact reader of DeepAccident's on-disk format (data-reference section 1) into recordings.

Layout: ``<root>/<scenario_type>/meta/<scenario>.txt`` and
``<root>/<scenario_type>/<agent>/{label,calib}/<scenario>/<scenario>_NNN.{txt,pkl}``, split files
``<root>/{train,val,test}.txt``. Geometry (all checked on a real scenario, see the reference):

- world position = ``ego_to_world @ lidar_to_ego @ [x, y, z, 1]``; world yaw = label yaw + yaw of that
  transform; CARLA's axes are left-handed, so y, yaw and vy are negated once, after moving to world;
- label velocities are stored as ``R(yaw_label) v_world``; undone as ``v_world = R(-yaw_label) (vx, vy)``
  (``velocity="undo_quirk"``, the labels' own per-frame velocities), or recomputed from world positions by
  backward differences (``velocity="backward_difference"``; causal: no frame uses a later one);
- one actor seen by several agents becomes one track: the actor's own row (id -100) wins, else the
  observation from the nearest sensor.

Every malformed input raises :class:`DeepAccidentFormatError` naming the file (and line).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from irpred.data import restricted_pickle
from irpred.data.config import SceneConfig, SceneConfigError
from irpred.data.intention import LEFT, RIGHT, STRAIGHT
from irpred.data.recording import Recording, backward_difference_velocity
from irpred.scene import AGENT_TYPES, SPLITS, rotation, wrap_angle

AGENTS = ("ego_vehicle", "ego_vehicle_behind", "other_vehicle", "other_vehicle_behind", "infrastructure")
META_AGENT_ORDER = ("ego_vehicle", "ego_vehicle_behind", "other_vehicle", "other_vehicle_behind")  # meta line 2
SCENARIO_TYPE = re.compile(r"^type\d+_subtype\d+_(accident|normal)$")
SELF_ID = -100  # the recording agent's own row
UNTRACKED_ID = -1
LABEL_FIELDS = 13
DIRECTIONS = {"left": LEFT, "straight": STRAIGHT, "right": RIGHT}
VELOCITY_MODES = ("undo_quirk", "backward_difference")
_TYPE_CODE = {name: AGENT_TYPES.index(name) for name in AGENT_TYPES}
SOURCE = "deepaccident"
#: [s] DeepAccident's frame step: its labels are recorded at 10 Hz (data-reference 1.7)
FRAME_DT = 0.1


class DeepAccidentFormatError(ValueError):
    """A DeepAccident file breaks the format; ``path`` and ``line`` (1-based, or None) say where."""

    def __init__(self, path: Path | str, line: int | None, message: str) -> None:
        self.path, self.line, self.message = Path(path), line, message
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple[type[DeepAccidentFormatError], tuple[Path, int | None, str]]:
        # rebuilt from the constructor's own arguments: a worker process sends its errors pickled, and
        # the default (self.args = the formatted message alone) does not fit this __init__
        return type(self), (self.path, self.line, self.message)


@dataclass(frozen=True)
class ScenarioRef:
    scenario_type: str  # e.g. type1_subtype1_accident
    name: str  # e.g. Town03_type001_subtype0001_scenario00024

    @property
    def scenario_id(self) -> str:
        return f"{self.scenario_type}/{self.name}"

    @property
    def accident_folder(self) -> bool:
        return self.scenario_type.endswith("_accident")


@dataclass
class ScenarioMeta:
    weather: str
    collision_ids: tuple[int, int] | None  # None: no recorded collision (tokens 1-7 all -1)
    collision_classes: tuple[str, str] | None
    intensity: float | None
    n_sim: int
    agent_ids: dict[str, int] = field(default_factory=dict)
    agent_ids_line: int | None = None  # the 'agents id' line (1-based); None: the file has none
    road_type: str | None = None
    spawn_side: str | None = None
    ego_direction: str | None = None
    other_direction: str | None = None


@dataclass
class LabelRow:
    cls: str
    center: np.ndarray  # (3,) in the sensor's lidar frame (CARLA axes)
    size: np.ndarray  # (3,) l, w, h
    yaw: float
    velocity: np.ndarray  # (2,) as stored (quirk not undone)
    actor_id: int
    lidar_points: int
    camera_visible: bool


# No label quantity (m, m/s, rad, counts) of a road scene comes near this; a larger value is a corrupt
# file, and would overflow the float32 arrays of the cache further down the pipeline.
LABEL_MAX_ABS = 1e9
# The most frames one agent's label folder may skip between two files. Short drop-outs are masked steps;
# a file far past the others is a stray one (an accident's last frame is its crash frame, so a stray
# ..._1002.txt moved the crash and removed every accident sample, and the state arrays grew with it).
MAX_FRAME_GAP = 10


def check_frame_dt(config: SceneConfig) -> None:
    """Refuse a scene config whose ``dt`` is not DeepAccident's 0.1 s frame step: the frames were
    labelled at ``config.dt`` as they came, so ``dt=0.2`` halved every speed and doubled every time
    (session 37); subsampling is not offered."""
    if not math.isclose(config.dt, FRAME_DT, rel_tol=0.0, abs_tol=1e-9):
        raise SceneConfigError(f"SceneConfig.dt must be {FRAME_DT} for DeepAccident (its frames are 10 Hz, one every "
                               f"{FRAME_DT} s), got dt={config.dt!r}")


def _float(token: str, path: Path, line: int, what: str) -> float:
    try:
        value = float(token)
    except ValueError:
        raise DeepAccidentFormatError(path, line, f"{what} {token!r} is not a number") from None
    if not math.isfinite(value):
        raise DeepAccidentFormatError(path, line, f"{what} {token!r} is not finite")
    if abs(value) > LABEL_MAX_ABS:
        raise DeepAccidentFormatError(path, line, f"{what} {token!r} is out of range (|value| <= {LABEL_MAX_ABS:g})")
    return value


def _int(token: str, path: Path, line: int, what: str) -> int:
    value = _float(token, path, line, what)
    if value != int(value):
        raise DeepAccidentFormatError(path, line, f"{what} {token!r} is not an integer")
    return int(value)


def read_label(path: Path) -> tuple[np.ndarray, list[LabelRow]]:
    """Line 1: the agent's own (vx, vy); lines 2..: 13 fields per box (reference section 1.3)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DeepAccidentFormatError(path, None, f"cannot read label file: {exc}") from None
    if not lines or not lines[0].strip():
        raise DeepAccidentFormatError(path, 1, "empty label file (line 1 must hold the agent's 'vx vy')")
    head = lines[0].split()
    if len(head) != 2:
        raise DeepAccidentFormatError(path, 1, f"line 1 must hold 2 fields 'vx vy', got {len(head)}")
    own_velocity = np.array([_float(t, path, 1, "velocity") for t in head])
    rows = []
    for number, text in enumerate(lines[1:], start=2):
        tokens = text.split()
        if not tokens:
            continue
        if len(tokens) != LABEL_FIELDS:
            raise DeepAccidentFormatError(path, number, f"expected {LABEL_FIELDS} fields "
                                          f"(class x y z l w h yaw vx vy id points visible), got {len(tokens)}")
        if tokens[0] not in _TYPE_CODE:  # a typo ("Car") made every track, the AV's too, type unknown
            raise DeepAccidentFormatError(path, number, f"field 0 (class) must be one of {', '.join(AGENT_TYPES)}, "
                                          f"got {tokens[0]!r}")
        num = [_float(t, path, number, f"field {i}") for i, t in enumerate(tokens[1:10], start=1)]
        if not (num[3] > 0 and num[4] > 0):  # a negative length reached the scene's history as it was
            raise DeepAccidentFormatError(path, number, f"fields 4-5 (length, width) must be > 0, "
                                          f"got {num[3]:g}, {num[4]:g}")
        if tokens[12] not in ("True", "False"):
            raise DeepAccidentFormatError(path, number, f"field 12 (camera_visible) must be True or False, "
                                          f"got {tokens[12]!r}")
        rows.append(LabelRow(cls=tokens[0], center=np.array(num[0:3]), size=np.array(num[3:6]), yaw=num[6],
                             velocity=np.array(num[7:9]), actor_id=_int(tokens[10], path, number, "field 10 (id)"),
                             lidar_points=_int(tokens[11], path, number, "field 11 (num_lidar_pts)"),
                             camera_visible=tokens[12] == "True"))
    return own_velocity, rows


def read_calib(path: Path) -> np.ndarray:
    """``ego_to_world @ lidar_to_ego`` (4x4) from a calib pickle, loaded with the restricted unpickler."""
    if not path.exists():
        raise DeepAccidentFormatError(path, None, "missing calib file for this label frame")
    try:
        calib = restricted_pickle.load(path)
    except restricted_pickle.RestrictedPickleError as exc:
        raise DeepAccidentFormatError(path, None, str(exc).removeprefix(f"{path}: ")) from None
    except OSError as exc:  # a folder or an unreadable file: a bare IsADirectoryError before session 32
        raise DeepAccidentFormatError(path, None, f"cannot read the calib file ({exc.strerror or exc})") from None
    if not isinstance(calib, dict):
        raise DeepAccidentFormatError(path, None, f"calib must be a dict, got {type(calib).__name__}")
    matrices = []
    for key in ("ego_to_world", "lidar_to_ego"):
        if key not in calib:
            raise DeepAccidentFormatError(path, None, f"calib lacks key {key!r} (has {sorted(map(str, calib))})")
        # ragged lists, dicts and huge ints were numpy's ValueError / TypeError / OverflowError (which
        # --skip-bad did not skip), a 1e40 translation passed (session 32): the labels' bound applies
        try:
            matrix = np.asarray(calib[key], dtype=np.float64)
        except (TypeError, ValueError, OverflowError) as exc:
            raise DeepAccidentFormatError(path, None, f"calib[{key!r}] must be a finite 4x4 matrix of numbers "
                                          f"({exc})") from None
        if matrix.shape != (4, 4) or not np.all(np.isfinite(matrix)):
            raise DeepAccidentFormatError(path, None, f"calib[{key!r}] must be a finite 4x4 matrix, "
                                          f"got shape {matrix.shape}")
        if np.abs(matrix).max() > LABEL_MAX_ABS:
            raise DeepAccidentFormatError(path, None, f"calib[{key!r}] has a value out of range "
                                          f"(|value| <= {LABEL_MAX_ABS:g})")
        matrices.append(matrix)
    return matrices[0] @ matrices[1]


def read_meta(path: Path) -> ScenarioMeta:
    """The scenario meta file (reference section 1.5)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DeepAccidentFormatError(path, None, f"cannot read meta file: {exc}") from None
    if not lines:
        raise DeepAccidentFormatError(path, 1, "empty meta file")
    head = lines[0].split()
    if len(head) != 9:
        raise DeepAccidentFormatError(path, 1, "line 1 must hold 9 fields 'weather id1 cls1 id2 cls2 intensity "
                                      f"spawn_relation collision_position n_sim', got {len(head)}")
    collided = any(t != "-1" for t in head[1:8])  # the official collision_status test
    meta = ScenarioMeta(
        weather=head[0],
        collision_ids=(_int(head[1], path, 1, "id1"), _int(head[3], path, 1, "id2")) if collided else None,
        collision_classes=(head[2], head[4]) if collided else None,
        intensity=_float(head[5], path, 1, "intensity") if collided else None,
        n_sim=_int(head[8], path, 1, "n_sim"),
    )
    for number, text in enumerate(lines[1:], start=2):
        if not text.strip():
            continue
        key, sep, value = text.strip().partition(":")
        if not sep:
            raise DeepAccidentFormatError(path, number, f"expected 'key: value', got {text.strip()!r}")
        key, values = key.strip(), value.split()
        if key == "agents id":
            if len(values) != len(META_AGENT_ORDER):
                raise DeepAccidentFormatError(path, number, f"'agents id' needs {len(META_AGENT_ORDER)} ids "
                                              f"({' '.join(META_AGENT_ORDER)}), got {len(values)}")
            meta.agent_ids = {a: _int(v, path, number, f"{a} id") for a, v in zip(META_AGENT_ORDER, values)}
            meta.agent_ids_line = number
            # two agents with one actor id merged their own rows into one track without a word (session 38: in
            # a frame the AV's own row missed, the AV took ego_vehicle_behind's position, 13.6 m off in a probe)
            tracked = [i for i in meta.agent_ids.values() if i != UNTRACKED_ID]
            if len(set(tracked)) < len(tracked):
                raise DeepAccidentFormatError(path, number, "'agents id' gives two agents one actor id: "
                                              + ", ".join(f"{a} {i}" for a, i in meta.agent_ids.items()))
        elif key in ("ego_vehicle_direction", "other_vehicle_direction"):
            if len(values) != 1 or values[0] not in DIRECTIONS:
                raise DeepAccidentFormatError(path, number, f"{key} must be one of {sorted(DIRECTIONS)}, "
                                              f"got {value.strip()!r}")
            setattr(meta, "ego_direction" if key.startswith("ego") else "other_direction", values[0])
        elif key == "road_type":
            meta.road_type = value.strip()
        elif key == "another_vehicle_spawn_side":
            meta.spawn_side = value.strip()
        # "colliding agents" is unreliable (reference 1.5) and not used
    return meta


def read_split_files(root: Path) -> dict[ScenarioRef, str]:
    """``train.txt``/``val.txt``/``test.txt`` at the root: lines ``<scenario_type> <scenario_name>``."""
    splits: dict[ScenarioRef, str] = {}
    for split in SPLITS:
        path = root / f"{split}.txt"
        if not path.exists():
            continue
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError as exc:  # a bare UnicodeDecodeError, naming no file, before session 32
            raise DeepAccidentFormatError(path, None, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
        for number, text in enumerate(lines, start=1):
            tokens = text.split()
            if not tokens:
                continue
            if len(tokens) != 2 or not SCENARIO_TYPE.match(tokens[0]):
                raise DeepAccidentFormatError(path, number, f"expected '<scenario_type> <scenario_name>', "
                                              f"got {text.strip()!r}")
            ref = ScenarioRef(tokens[0], tokens[1])
            if ref in splits and splits[ref] != split:
                raise DeepAccidentFormatError(path, number, f"{ref.scenario_id} is also listed in {splits[ref]}.txt")
            splits[ref] = split
    return splits


def find_scenarios(root: Path) -> list[ScenarioRef]:
    """Every scenario with a meta file under ``<root>/<scenario_type>/meta/``, sorted."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"DeepAccident root {root} is not a directory")
    refs: list[ScenarioRef] = []
    for type_dir in sorted(p for p in root.iterdir() if p.is_dir() and SCENARIO_TYPE.match(p.name)):
        meta_dir = type_dir / "meta"
        if meta_dir.is_dir():
            refs.extend(ScenarioRef(type_dir.name, m.stem) for m in sorted(meta_dir.glob("*.txt")))
    if not refs:
        raise FileNotFoundError(f"{root}: no DeepAccident scenarios (expected <root>/typeK_subtypeL_"
                                "accident|normal/meta/<scenario>.txt)")
    return refs


def _frame_number(path: Path, scenario: str) -> int:
    stem = path.stem
    prefix, _, digits = stem.rpartition("_")
    if prefix != scenario or not digits.isdigit():
        raise DeepAccidentFormatError(path, None, f"frame file name must read {scenario}_NNN{path.suffix}")
    return int(digits)


@dataclass
class _Observation:
    priority: int  # 0: the actor's own row, 1: seen by another agent
    distance: float  # from the sensor
    state: np.ndarray  # world x, y, yaw, vx, vy, l, w (right-handed)
    cls: str


# actor -> frame -> every observation of that actor in that frame (its own row and other agents' views)
_Observations = dict[int, dict[int, list[_Observation]]]


def _untracked_agent_error(type_dir: Path, ref: ScenarioRef, meta: ScenarioMeta, agent: str) -> DeepAccidentFormatError:
    """The error for a recording agent whose own rows (id -100) have no actor id in the meta file."""
    given = "-1 (untracked)" if agent in meta.agent_ids else "no id (no 'agents id' line)"
    return DeepAccidentFormatError(
        type_dir / "meta" / f"{ref.name}.txt", meta.agent_ids_line,
        f"'agents id' gives {agent} {given}, but its labels hold its own rows (id {SELF_ID}): without its actor id "
        f"they cannot join the rows other agents label it with (a stand-in id made two tracks of one vehicle, for "
        f"the ego_vehicle a phantom agent on the AV)")


def _read_observations(type_dir: Path, ref: ScenarioRef, meta: ScenarioMeta) -> tuple[_Observations, list[str]]:
    """Every labelled box of every recording agent of the scenario, in the world frame (right-handed),
    grouped by actor and frame; and the recording agents that have labels."""
    observations: _Observations = {}
    agents_found = []
    for agent in AGENTS:
        label_dir = type_dir / agent / "label" / ref.name
        if not label_dir.is_dir():
            continue
        agents_found.append(agent)
        own_id = meta.agent_ids.get(agent, UNTRACKED_ID)
        numbered = sorted((_frame_number(p, ref.name), p) for p in label_dir.glob("*.txt"))
        for (prev, prev_path), (frame, label_path) in zip(numbered, numbered[1:], strict=False):
            if frame == prev:  # ..._02.txt beside ..._002.txt: merged into one frame silently before
                raise DeepAccidentFormatError(label_path, None, f"frame {frame} again (also {prev_path.name})")
            if frame - prev > MAX_FRAME_GAP + 1:
                raise DeepAccidentFormatError(label_path, None, f"frame {frame} is {frame - prev} frames after the "
                                              f"previous one ({prev_path.name}); at most {MAX_FRAME_GAP} may be "
                                              "missing in between (a stray file?)")
        for frame, label_path in numbered:
            _, rows = read_label(label_path)
            calib_path = type_dir / agent / "calib" / ref.name / f"{label_path.stem}.pkl"
            to_world = read_calib(calib_path)
            sensor_yaw = math.atan2(to_world[1, 0], to_world[0, 0])
            for row in rows:
                if row.actor_id == UNTRACKED_ID:
                    continue  # untracked boxes cannot join a track
                if row.actor_id == SELF_ID and own_id == UNTRACKED_ID:
                    if agent not in META_AGENT_ORDER:  # infrastructure (reference 1.3): was a track of id -1
                        raise DeepAccidentFormatError(label_path, None, f"{agent} labels hold no row of their own "
                                                      f"(id {SELF_ID}), but this file has one")
                    # a stand-in id (session 36 and before) duplicated the vehicle's track (session 37)
                    raise _untracked_agent_error(type_dir, ref, meta, agent)
                actor = own_id if row.actor_id == SELF_ID else row.actor_id
                pos = to_world @ np.array([*row.center, 1.0])
                yaw = row.yaw + sensor_yaw
                v_world = rotation(-row.yaw) @ row.velocity  # undo the stored R(yaw_label) v_world
                state = np.array([pos[0], -pos[1], -yaw, v_world[0], -v_world[1], row.size[0], row.size[1]])
                state[2] = float(wrap_angle(state[2]))
                obs = _Observation(0 if row.actor_id == SELF_ID else 1, float(np.hypot(*row.center[:2])), state,
                                   row.cls)
                observations.setdefault(actor, {}).setdefault(frame, []).append(obs)
    return observations, agents_found


def _av_actor(type_dir: Path, ref: ScenarioRef, meta: ScenarioMeta, observations: _Observations,
              agents_found: list[str]) -> int:
    """The actor id of the AV (the ego_vehicle agent); a format error when it has no labels or rows."""
    if "ego_vehicle" not in agents_found:
        raise DeepAccidentFormatError(type_dir / "ego_vehicle" / "label" / ref.name, None,
                                      "scenario has no ego_vehicle labels (the AV)")
    av_actor = meta.agent_ids.get("ego_vehicle", UNTRACKED_ID)
    if av_actor == UNTRACKED_ID:
        raise _untracked_agent_error(type_dir, ref, meta, "ego_vehicle")
    if av_actor not in observations:
        raise DeepAccidentFormatError(type_dir / "ego_vehicle" / "label" / ref.name, None,
                                      f"no row for the ego vehicle (id {SELF_ID} or {av_actor})")
    return int(av_actor)


def _merge_tracks(observations: _Observations, actors: list[int], first: int, num_frames: int, velocity: str,
                  dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """One track per actor: per frame the best observation (the actor's own row, else the nearest
    sensor's), the majority class as its type, backward-difference (causal) velocities if asked. Returns states
    (N, F, 7), valid (N, F), type codes (N,) and the position spread of each merged observation."""
    n = len(actors)
    states = np.zeros((n, num_frames, 7))
    valid = np.zeros((n, num_frames), dtype=np.bool_)
    agent_type = np.full(n, _TYPE_CODE["unknown"], dtype=np.int64)
    spreads = []
    for i, actor in enumerate(actors):
        classes: dict[str, int] = {}
        for frame, seen in observations[actor].items():
            best = min(seen, key=lambda o: (o.priority, o.distance))
            states[i, frame - first] = best.state
            valid[i, frame - first] = True
            classes[best.cls] = classes.get(best.cls, 0) + 1
            if len(seen) > 1:
                spreads.append(max(float(np.hypot(*(o.state[:2] - best.state[:2]))) for o in seen))
        majority = max(classes, key=lambda c: classes[c])
        agent_type[i] = _TYPE_CODE.get(majority, _TYPE_CODE["unknown"])
        if velocity == "backward_difference":
            # a run's first frame has no earlier position: the label's own velocity stands in
            v = backward_difference_velocity(states[i, :, :2], valid[i], dt, fallback=states[i, :, 3:5])
            states[i, :, 3:5] = np.where(valid[i, :, None], v, 0.0)
    return states, valid, agent_type, spreads


def _scenario_labels(meta: ScenarioMeta, actors: list[int], av_actor: int,
                     valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The meta file's labels per track: the lateral direction of the AV and the other vehicle (-1:
    unknown) and the crash frame of each colliding actor (-1: none)."""
    n, f = valid.shape
    lateral = np.full((n, f), -1, dtype=np.int64)
    for agent_key, direction in (("ego_vehicle", meta.ego_direction), ("other_vehicle", meta.other_direction)):
        actor = av_actor if agent_key == "ego_vehicle" else meta.agent_ids.get(agent_key, UNTRACKED_ID)
        if direction is not None and actor in actors:
            lateral[actors.index(actor)] = DIRECTIONS[direction]
    crash_frame = np.full(n, -1, dtype=np.int64)
    if meta.collision_ids is not None:
        # recordings stop at the impact, so the last frame stands for the collision (reference 1.6)
        for actor in meta.collision_ids:
            if actor in actors:
                i = actors.index(actor)
                crash_frame[i] = int(np.flatnonzero(valid[i])[-1])
    return lateral, crash_frame


def load_scenario(root: Path, ref: ScenarioRef, config: SceneConfig, velocity: str = "undo_quirk",
                  split: str = "train") -> tuple[Recording, dict[str, Any]]:
    """Read one scenario of every agent into a world-frame recording; also returns merge statistics."""
    if velocity not in VELOCITY_MODES:
        raise ValueError(f"velocity must be one of {VELOCITY_MODES}, got {velocity!r}")
    check_frame_dt(config)
    root = Path(root)
    type_dir = root / ref.scenario_type
    meta = read_meta(type_dir / "meta" / f"{ref.name}.txt")
    observations, agents_found = _read_observations(type_dir, ref, meta)
    av_actor = _av_actor(type_dir, ref, meta, observations, agents_found)

    all_frames = sorted({f for per_frame in observations.values() for f in per_frame})
    first, last = all_frames[0], all_frames[-1]
    frames = np.arange(first, last + 1, dtype=np.int64)
    actors = [av_actor] + sorted(a for a in observations if a != av_actor)
    n, f = len(actors), len(frames)
    states, valid, agent_type, spreads = _merge_tracks(observations, actors, first, f, velocity, config.dt)
    lateral, crash_frame = _scenario_labels(meta, actors, av_actor, valid)
    recording = Recording(
        source=SOURCE, scenario_id=ref.scenario_id, group=ref.name, dt=config.dt, frames=frames, states=states,
        valid=valid, agent_type=agent_type, agent_id=np.asarray(actors, dtype=np.int64), av_index=0,
        lateral_source=lateral, crash_frame=crash_frame, accident_folder=ref.accident_folder, split=split,
    )
    info = {"scenario": ref.scenario_id, "agents": agents_found, "tracks": n, "frames": f,
            "collision": meta.collision_ids is not None,
            "av_crashed": meta.collision_ids is not None and av_actor in meta.collision_ids,
            "merged_observations": len(spreads), "merge_max_spread_m": round(max(spreads, default=0.0), 4)}
    return recording, info
