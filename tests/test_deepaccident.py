"""DeepAccident reader on synthetic fixtures written in the exact on-disk format (data-reference 1.2-1.6).

The fixture's ground truth lives in CARLA's left-handed world; labels are written per sensor exactly as
DeepAccident stores them (box centre in the sensor's lidar frame, yaw relative to it, velocity rotated
by R(yaw_label)), so the reader must undo each step to get the truth back, mirrored to right-handed.
"""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import irpred
from irpred.data import restricted_pickle
from irpred.data.config import SceneConfig
from irpred.data.deepaccident import (
    DeepAccidentFormatError,
    ScenarioRef,
    find_scenarios,
    load_scenario,
    read_calib,
    read_label,
    read_meta,
)
from irpred.data.intention import LEFT, STRAIGHT
from irpred.data.sampling import recording_to_scenes
from irpred.scene import AGENT_TYPES

FRAMES = 40
DT = 0.1
EGO_ID, OTHER_ID, PED_ID = 500, 7255, 900
SCENARIO = "Town03_type001_subtype0001_scenario00024"
REPO = Path(__file__).resolve().parents[1]


def _pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    m = np.eye(4)
    m[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    m[:3, 3] = (x, y, z)
    return m


def truth(t: float) -> dict[int, tuple[str, np.ndarray, float, np.ndarray, tuple[float, float, float]]]:
    """CARLA-world (left-handed) state per actor: class, centre (3,), yaw, velocity (2,), size."""
    ego_yaw = 0.1
    return {
        EGO_ID: ("car", np.array([8 * t * math.cos(ego_yaw), 2 + 8 * t * math.sin(ego_yaw), 0.76]), ego_yaw,
                 8 * np.array([math.cos(ego_yaw), math.sin(ego_yaw)]), (4.6, 1.93, 1.52)),
        OTHER_ID: ("car", np.array([40 - 5 * t, 20 + 1 * t, 0.76]), math.atan2(1, -5), np.array([-5.0, 1.0]),
                   (4.48, 1.99, 2.04)),
        PED_ID: ("pedestrian", np.array([30.0, 5.0, 0.93]), 1.0, np.zeros(2), (0.38, 0.38, 1.86)),
    }


def _label_line(cls: str, to_world: np.ndarray, centre: np.ndarray, yaw: float, vel: np.ndarray,
                size: tuple[float, float, float], actor: int) -> str:
    local = np.linalg.inv(to_world) @ np.array([*centre, 1.0])
    yaw_l = yaw - math.atan2(to_world[1, 0], to_world[0, 0])
    c, s = math.cos(yaw_l), math.sin(yaw_l)
    v = np.array([[c, -s], [s, c]]) @ vel  # DeepAccident's stored velocity: R(yaw_label) v_world
    return (f"{cls} {local[0]:.6f} {local[1]:.6f} {local[2]:.6f} {size[0]} {size[1]} {size[2]} {yaw_l:.6f} "
            f"{v[0]:.6f} {v[1]:.6f} {actor} 120 True")


def write_scenario(root: Path, scenario_type: str = "type1_subtype1_accident", name: str = SCENARIO,
                   collision: bool = True, frames: int = FRAMES) -> Path:
    """Write ego_vehicle + infrastructure labels/calib and the meta file of one scenario."""
    base = root / scenario_type
    (base / "meta").mkdir(parents=True, exist_ok=True)
    head = f"HardRainNoon {EGO_ID} car {OTHER_ID} car 6790.17 same front_side {frames + 10}" if collision \
        else f"ClearNoon -1 -1 -1 -1 -1 -1 -1 {frames + 10}"
    (base / "meta" / f"{name}.txt").write_text(
        f"{head}\n colliding agents: ego other\n agents id: {EGO_ID} -1 {OTHER_ID} -1\n"
        " road_type: four-way junction\n another_vehicle_spawn_side: left\n ego_vehicle_direction: left\n"
        " other_vehicle_direction: straight\n")
    infra_pose = _pose(30.0, -10.0, 3.679, 0.7)
    for agent in ("ego_vehicle", "infrastructure"):
        (base / agent / "label" / name).mkdir(parents=True, exist_ok=True)
        (base / agent / "calib" / name).mkdir(parents=True, exist_ok=True)
    for k in range(1, frames + 1):
        t = (k - 1) * DT
        actors = truth(t)
        ego_centre, ego_yaw = actors[EGO_ID][1], actors[EGO_ID][2]
        ego_to_world = _pose(ego_centre[0], ego_centre[1], 0.0, ego_yaw)
        lidar_to_ego = _pose(0.0, 0.0, 1.942, 0.0)
        for agent, e2w, l2e in (("ego_vehicle", ego_to_world, lidar_to_ego),
                                ("infrastructure", infra_pose, np.eye(4))):
            to_world = e2w @ l2e
            own = actors[EGO_ID][3] if agent == "ego_vehicle" else np.zeros(2)
            lines = [f"{own[0]:.6f} {own[1]:.6f}"]
            for actor, (cls, centre, yaw, vel, size) in actors.items():
                row_id = -100 if (agent == "ego_vehicle" and actor == EGO_ID) else actor
                lines.append(_label_line(cls, to_world, centre, yaw, vel, size, row_id))
            lines.append(_label_line("car", to_world, np.array([60.0, 60.0, 0.7]), 0.0, np.zeros(2),
                                     (4.0, 2.0, 1.5), -1))  # an untracked box: dropped
            stem = f"{name}_{k:03d}"
            (base / agent / "label" / name / f"{stem}.txt").write_text("\n".join(lines) + "\n")
            calib = {"ego_to_world": e2w, "lidar_to_ego": l2e, "lidar_to_Camera_Front": np.eye(4),
                     "intrinsic_Camera_Front": np.eye(3)}
            (base / agent / "calib" / name / f"{stem}.pkl").write_bytes(pickle.dumps(calib, protocol=4))
    return base


@pytest.fixture()
def root(tmp_path: Path) -> Path:
    write_scenario(tmp_path)
    return tmp_path


def _flip(centre: np.ndarray, yaw: float, vel: np.ndarray) -> np.ndarray:
    """CARLA left-handed -> the project's right-handed world."""
    return np.array([centre[0], -centre[1], -yaw, vel[0], -vel[1]])


def test_actor_seen_by_two_agents_lands_on_one_world_point(root: Path) -> None:
    ref = ScenarioRef("type1_subtype1_accident", SCENARIO)
    rec, info = load_scenario(root, ref, SceneConfig())
    ids = rec.agent_id.tolist()
    assert ids[0] == EGO_ID and sorted(ids) == sorted([EGO_ID, OTHER_ID, PED_ID])  # -1 box dropped, one track each
    assert info["merged_observations"] > 0 and info["merge_max_spread_m"] < 1e-4
    for actor in (EGO_ID, OTHER_ID, PED_ID):
        i = ids.index(actor)
        assert rec.valid[i].all()
        for k in (0, 17, FRAMES - 1):
            _, centre, yaw, vel, size = truth(k * DT)[actor]
            np.testing.assert_allclose(rec.states[i, k, :5], _flip(centre, yaw, vel), atol=1e-4)
            np.testing.assert_allclose(rec.states[i, k, 5:], size[:2])
    assert AGENT_TYPES[rec.agent_type[ids.index(PED_ID)]] == "pedestrian"


def test_velocity_quirk_undone_matches_backward_differences(root: Path) -> None:
    ref = ScenarioRef("type1_subtype1_accident", SCENARIO)
    quirk, _ = load_scenario(root, ref, SceneConfig(), velocity="undo_quirk")
    diff, _ = load_scenario(root, ref, SceneConfig(), velocity="backward_difference")
    np.testing.assert_allclose(quirk.states[..., 3:5], diff.states[..., 3:5], atol=1e-3)
    # and the stored values themselves are NOT world velocities (the quirk is real in the fixture)
    _, rows = read_label(root / "type1_subtype1_accident/infrastructure/label" / SCENARIO / f"{SCENARIO}_001.txt")
    other = next(r for r in rows if r.actor_id == OTHER_ID)
    assert np.abs(other.velocity - truth(0.0)[OTHER_ID][3]).max() > 1.0


def test_intentions_accident_and_folder_flags(root: Path) -> None:
    config = SceneConfig()
    rec, _ = load_scenario(root, ScenarioRef("type1_subtype1_accident", SCENARIO), config)
    scenes = recording_to_scenes(rec, config)
    assert scenes and all(s.meta.accident_folder is True for s in scenes)
    av_lateral = {int(s.intention[0, 0]) for s in scenes}
    assert av_lateral == {LEFT} and all(s.intention_source[0] for s in scenes)  # meta ego_vehicle_direction
    for s in scenes:
        j = s.agent_id.tolist().index(OTHER_ID)
        assert s.intention[j, 0] == STRAIGHT  # meta other_vehicle_direction
    accident = [s for s in scenes if s.meta.accident]
    last = int(rec.frames[-1])
    assert accident and all(0 < last - s.meta.frame <= 20 for s in accident)
    assert set(accident[0].meta.collision_ids) == {EGO_ID, OTHER_ID}
    assert len(accident) == len([s for s in scenes if 0 < last - s.meta.frame <= 20])


def test_normal_scenario_has_no_collision(tmp_path: Path) -> None:
    write_scenario(tmp_path, "type1_subtype1_normal", collision=False)
    config = SceneConfig()
    rec, info = load_scenario(tmp_path, ScenarioRef("type1_subtype1_normal", SCENARIO), config)
    assert not info["collision"] and (rec.crash_frame < 0).all()
    assert not any(s.meta.accident or s.meta.accident_folder for s in recording_to_scenes(rec, config))


def _label_path(root: Path, k: int = 5) -> Path:
    return root / "type1_subtype1_accident/ego_vehicle/label" / SCENARIO / f"{SCENARIO}_{k:03d}.txt"


def test_wrong_column_count_names_file_and_line(root: Path) -> None:
    path = _label_path(root)
    lines = path.read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:12])
    path.write_text("\n".join(lines))
    with pytest.raises(DeepAccidentFormatError, match=rf"{path.name}:3: expected 13 fields .* got 12") as err:
        load_scenario(root, ScenarioRef("type1_subtype1_accident", SCENARIO), SceneConfig())
    assert err.value.path == path and err.value.line == 3


def test_non_numeric_field_names_file_and_line(root: Path) -> None:
    path = _label_path(root)
    lines = path.read_text().splitlines()
    tokens = lines[3].split()
    tokens[4] = "wide"
    lines[3] = " ".join(tokens)
    path.write_text("\n".join(lines))
    with pytest.raises(DeepAccidentFormatError, match=rf"{path.name}:4: field 4 'wide' is not a number"):
        read_label(path)


def test_missing_calib(root: Path) -> None:
    calib = root / "type1_subtype1_accident/infrastructure/calib" / SCENARIO / f"{SCENARIO}_007.pkl"
    calib.unlink()
    with pytest.raises(DeepAccidentFormatError, match=rf"{calib.name}: missing calib file"):
        load_scenario(root, ScenarioRef("type1_subtype1_accident", SCENARIO), SceneConfig())


def test_truncated_pickle(root: Path) -> None:
    calib = root / "type1_subtype1_accident/ego_vehicle/calib" / SCENARIO / f"{SCENARIO}_002.pkl"
    calib.write_bytes(calib.read_bytes()[:100])
    with pytest.raises(DeepAccidentFormatError, match=rf"{calib.name}: truncated or corrupt pickle"):
        read_calib(calib)


class _Evil:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (print, ("the unpickler ran code",))


def test_restricted_unpickler_refuses_code_and_non_float_arrays(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                                ) -> None:
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"ego_to_world": _Evil()}))
    with pytest.raises(DeepAccidentFormatError, match="refuses global builtins.print"):
        read_calib(path)
    assert "ran code" not in capsys.readouterr().out
    with pytest.raises(restricted_pickle.RestrictedPickleError, match="dtype int64"):
        restricted_pickle.loads(pickle.dumps({"a": np.arange(3)}))
    with pytest.raises(restricted_pickle.RestrictedPickleError, match="not a plain numeric dtype"):
        restricted_pickle.loads(pickle.dumps([np.array([object()], dtype=object)]))
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):  # every protocol's float-array encoding is admitted
        data = {"m": np.eye(4), "l": [1, 2.5, np.float32(3)], "n": None}
        assert np.array_equal(restricted_pickle.loads(pickle.dumps(data, protocol=protocol))["m"], np.eye(4))


def test_meta_errors(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    path.write_text("ClearNoon -1 -1 -1\n")
    with pytest.raises(DeepAccidentFormatError, match=r"m\.txt:1: line 1 must hold 9 fields"):
        read_meta(path)
    path.write_text("ClearNoon -1 -1 -1 -1 -1 -1 -1 110\n ego_vehicle_direction: sideways\n")
    with pytest.raises(DeepAccidentFormatError, match=r"m\.txt:2: ego_vehicle_direction must be one of"):
        read_meta(path)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = {"PYTHONPATH": str(Path(irpred.__file__).resolve().parents[1]), "PATH": "/usr/bin:/bin"}  # this package
    return subprocess.run([sys.executable, "-m", "irpred", "data", *args], capture_output=True, text=True,
                          env=env, cwd=REPO, timeout=120)


def test_convert_skip_bad_and_split_files(tmp_path: Path) -> None:
    root = tmp_path / "da"
    write_scenario(root, "type1_subtype1_accident")
    write_scenario(root, "type1_subtype1_normal", collision=False)  # the twin
    bad = "Town01_type001_subtype0001_scenario00001"
    write_scenario(root, "type1_subtype2_normal", name=bad, collision=False, frames=32)
    path = root / "type1_subtype2_normal/ego_vehicle/label" / bad / f"{bad}_004.txt"
    path.write_text(path.read_text().replace(" True\n", " maybe\n", 1))
    (root / "train.txt").write_text(f"type1_subtype1_accident {SCENARIO}\ntype1_subtype1_normal {SCENARIO}\n")
    (root / "test.txt").write_text(f"type1_subtype2_normal {bad}\n")
    assert len(find_scenarios(root)) == 3

    failed = _cli("convert", "deepaccident", str(root), "--out", str(tmp_path / "c1"), "--workers", "1", "--quiet")
    assert failed.returncode != 0 and f"{path.name}:2: field 12 (camera_visible)" in failed.stderr

    ok = _cli("convert", "deepaccident", str(root), "--out", str(tmp_path / "c2"), "--workers", "1", "--quiet",
              "--skip-bad")
    assert ok.returncode == 0, ok.stderr
    assert f"type1_subtype2_normal/{bad}" in ok.stderr and "skipped 1 scenario" in ok.stderr
    stats = _cli("stats", str(tmp_path / "c2"))
    assert stats.returncode == 0 and "folder family" in stats.stdout and "pedestrian" in stats.stdout
    assert "[train] samples 0" not in stats.stdout and "skipped 1 scenario" in stats.stdout
    assert "with any crash 1 (50.0 %), AV crash 1 (50.0 %)" in stats.stdout  # the twins: one collided


def test_hash_split_keeps_twins_together(tmp_path: Path) -> None:
    from irpred.data.convert import convert_deepaccident
    from irpred.data.dataset import SceneDataset

    for i in range(4):
        name = f"Town02_type001_subtype0001_scenario{i:05d}"
        write_scenario(tmp_path, "type1_subtype1_accident", name=name, frames=31)
        write_scenario(tmp_path, "type1_subtype1_normal", name=name, collision=False, frames=31)
    convert_deepaccident(tmp_path, tmp_path / "cache", SceneConfig(), split_source="hash", progress=False)
    split_of: dict[str, set[str]] = {}
    for scene in SceneDataset(tmp_path / "cache"):
        split_of.setdefault(scene.meta.group, set()).add(scene.meta.split)
    assert len(split_of) == 4 and all(len(s) == 1 for s in split_of.values())


def test_split_files_that_part_twins_are_refused(tmp_path: Path) -> None:
    """Regression (session 33): split files listing a normal/accident twin pair in train.txt and test.txt
    converted without a word, so the same scenario was trained on and tested on (the spec keeps twins in
    one split, as the official files do). Now the converter names the pair and the files."""
    from irpred.data.convert import convert_deepaccident

    write_scenario(tmp_path, "type1_subtype1_accident")
    write_scenario(tmp_path, "type1_subtype1_normal", collision=False)
    (tmp_path / "train.txt").write_text(f"type1_subtype1_accident {SCENARIO}\n")
    (tmp_path / "test.txt").write_text(f"type1_subtype1_normal {SCENARIO}\n")
    with pytest.raises(DeepAccidentFormatError, match=f"twins of {SCENARIO} are in different splits "
                       r"\(type1_subtype1_accident in train.txt, type1_subtype1_normal in test.txt\)"):
        convert_deepaccident(tmp_path, tmp_path / "cache", SceneConfig(), progress=False)
    assert not (tmp_path / "cache").exists()
    convert_deepaccident(tmp_path, tmp_path / "cache", SceneConfig(), split_source="hash", progress=False)


# -- regressions found by probing the reader with bad files (session 32)


def test_bad_calib_content_is_a_format_error_that_skip_bad_skips(root: Path, tmp_path: Path) -> None:
    # ragged lists, dicts, huge ints were numpy's ValueError / TypeError / OverflowError (the TypeError
    # stopped `--skip-bad` conversions), a folder a bare IsADirectoryError, a 1e40 translation passed
    calib = root / "type1_subtype1_accident/ego_vehicle/calib" / SCENARIO / f"{SCENARIO}_002.pkl"
    huge = np.eye(4)
    huge[0, 3] = 1e40
    for value, says in (([[1.0, 0.0], [0.0, 1.0, 2.0]], "must be a finite 4x4 matrix of numbers"),
                        ({"a": 1.0}, "must be a finite 4x4 matrix of numbers"),
                        ([[10**400] * 4] * 4, "must be a finite 4x4 matrix of numbers"),
                        (huge, r"has a value out of range \(\|value\| <= 1e\+09\)")):
        calib.write_bytes(pickle.dumps({"ego_to_world": value, "lidar_to_ego": np.eye(4)}))
        with pytest.raises(DeepAccidentFormatError, match=rf"{calib.name}: calib\['ego_to_world'\] {says}"):
            read_calib(calib)
    from irpred.data.convert import convert_deepaccident

    calib.write_bytes(pickle.dumps({"ego_to_world": {"a": 1.0}, "lidar_to_ego": np.eye(4)}))
    index = convert_deepaccident(root, tmp_path / "out", SceneConfig(), skip_bad=True, progress=False)
    assert [s["scenario"] for s in index["skipped"]] == [f"type1_subtype1_accident/{SCENARIO}"]
    calib.unlink()
    calib.mkdir()
    with pytest.raises(DeepAccidentFormatError, match=rf"{calib.name}: cannot read the calib file"):
        read_calib(calib)


def test_stray_and_duplicate_frame_files_are_named(root: Path) -> None:
    # a stray ..._1002.txt moved the accident's last (crash) frame and removed every accident sample; a
    # ..._02.txt beside ..._002.txt was merged into frame 2
    ref = ScenarioRef("type1_subtype1_accident", SCENARIO)
    labels = root / "type1_subtype1_accident/ego_vehicle/label" / SCENARIO
    calibs = root / "type1_subtype1_accident/ego_vehicle/calib" / SCENARIO
    for stem, says in ((f"{SCENARIO}_1002", r"frame 1002 is 962 frames after the previous one"),
                       (f"{SCENARIO}_02", r"frame 2 again \(also")):
        (labels / f"{stem}.txt").write_text((labels / f"{SCENARIO}_030.txt").read_text())
        (calibs / f"{stem}.pkl").write_bytes((calibs / f"{SCENARIO}_030.pkl").read_bytes())
        with pytest.raises(DeepAccidentFormatError, match=says):
            load_scenario(root, ref, SceneConfig())
        (labels / f"{stem}.txt").unlink()
        (calibs / f"{stem}.pkl").unlink()
    # a few missing frames are masked steps, as before
    for k in (11, 12, 13):
        (labels / f"{SCENARIO}_{k:03d}.txt").unlink()
    load_scenario(root, ref, SceneConfig())


def test_class_names_and_box_sizes_are_checked(root: Path) -> None:
    # "Car" (a typo) made every track, the AV's too, type unknown; a negative length reached the scene
    path = _label_path(root)
    original = path.read_text().splitlines()
    for field, value, says in ((0, "Car", r"field 0 \(class\) must be one of car, van"),
                               (4, "-4.48", r"fields 4-5 \(length, width\) must be > 0, got -4.48"),
                               (5, "0", r"fields 4-5 \(length, width\) must be > 0")):
        lines = list(original)
        tokens = lines[2].split()
        tokens[field] = value
        lines[2] = " ".join(tokens)
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(DeepAccidentFormatError, match=rf"{path.name}:3: {says}"):
            read_label(path)


def test_split_files_that_are_not_utf8_are_named(tmp_path: Path) -> None:
    from irpred.data.deepaccident import read_split_files

    (tmp_path / "train.txt").write_bytes(b"type1_subtype1_accident Town03_caf\xe9\n")
    with pytest.raises(DeepAccidentFormatError, match=r"train.txt: not UTF-8 text"):
        read_split_files(tmp_path)


def test_shared_containers_cannot_make_the_checker_walk_for_hours() -> None:
    # x = [x, x] nested 20 levels is 162 bytes of pickle and 2^20 values to walk (2 s; an hour at 31
    # levels); the walk now stops at MAX_VALUES
    x: list[object] = [0.0]
    for _ in range(30):
        x = [x, x]
    data = pickle.dumps({"ego_to_world": x}, protocol=4)
    assert len(data) < 300
    with pytest.raises(restricted_pickle.RestrictedPickleError,
                       match=rf"calib.pkl: more than {restricted_pickle.MAX_VALUES} values"):
        restricted_pickle.loads(data, "calib.pkl")


def test_plot_scene_checks_its_suffix_before_writing(root: Path, tmp_path: Path) -> None:
    # "pic" came back as a path that did not exist (matplotlib wrote pic.png); ".xyz" failed after making
    # the folders and left the figure open
    import matplotlib.pyplot as plt

    from irpred.data.plot import plot_scene

    rec, _ = load_scenario(root, ScenarioRef("type1_subtype1_accident", SCENARIO), SceneConfig())
    scene = recording_to_scenes(rec, SceneConfig())[0]
    open_before = len(plt.get_fignums())
    for name in ("pic", "new/sub/pic.xyz"):
        with pytest.raises(ValueError, match="must end in an image suffix"):
            plot_scene(scene, tmp_path / name)
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob("pic*"))
    assert plot_scene(scene, tmp_path / "pic.png").is_file() and len(plt.get_fignums()) == open_before


def test_session_38_a_split_with_a_zero_share_gets_no_group() -> None:
    """Regression (session 38): test took whatever the train and val roundings left, so with a test share
    of 0 ({"train": 0.5, "val": 0.5, "test": 0}) 1 of 5 groups (the only one of 1) landed in test. The
    groups left over now go to the split further below its share; the default shares are unchanged."""
    from collections import Counter

    from irpred.data.splits import assign_splits

    half = {"train": 0.5, "val": 0.5, "test": 0.0}
    for n, want in ((1, {"train": 1}), (5, {"train": 3, "val": 2}), (9, {"train": 5, "val": 4})):
        assert Counter(assign_splits([f"g{i}" for i in range(n)], fractions=half).values()) == want
    tenth = Counter(assign_splits([f"g{i}" for i in range(25)],
                                  fractions={"train": 0.1, "val": 0.9, "test": 0.0}).values())
    assert tenth == {"train": 3, "val": 22}
    for n in range(1, 60):  # the default 0.7 / 0.15 / 0.15 as before: test takes the rest
        counts = Counter(assign_splits([f"g{i}" for i in range(n)]).values())
        n_train, n_val = round(0.7 * n), round(0.15 * n)
        if n >= 3:
            n_train = min(max(n_train, 1), n - 2)
            n_val = min(max(n_val, 1), n - n_train - 1)
        assert (counts["train"], counts["val"], counts["test"]) == (n_train, n_val, n - n_train - n_val)


def test_session_38_meta_giving_two_agents_one_id_is_refused(root: Path) -> None:
    """Regression (session 38): 'agents id: 500 500 ...' mapped the own rows (id -100) of ego_vehicle and
    ego_vehicle_behind to one actor, so their boxes merged into one track (in a frame the AV's own row
    missed, the AV took the other vehicle's position). Now the meta file and line are named; -1 (untracked)
    may repeat."""
    meta = root / "type1_subtype1_accident/meta" / f"{SCENARIO}.txt"
    text = meta.read_text()
    assert f" agents id: {EGO_ID} -1 {OTHER_ID} -1\n" in text  # two -1: still read
    assert read_meta(meta).agent_ids["ego_vehicle_behind"] == -1
    meta.write_text(text.replace(f" agents id: {EGO_ID} -1 ", f" agents id: {EGO_ID} {EGO_ID} "))
    with pytest.raises(DeepAccidentFormatError, match=rf"{meta.name}:3: 'agents id' gives two agents one actor id: "
                       rf"ego_vehicle {EGO_ID}, ego_vehicle_behind {EGO_ID}"):
        load_scenario(root, ScenarioRef("type1_subtype1_accident", SCENARIO), SceneConfig())
