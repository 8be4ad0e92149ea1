"""Regression tests of issue 11 on the data path: each test is named after the failure it pins."""

from __future__ import annotations

import os
import pickle
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

import irpred
from irpred.data import restricted_pickle
from irpred.data.config import SceneConfig
from irpred.data.deepaccident import DeepAccidentFormatError, ScenarioRef, load_scenario

from test_deepaccident import SCENARIO, _cli, write_scenario

PACKAGE_ROOT = str(Path(irpred.__file__).resolve().parents[1])
TESTS = str(Path(__file__).resolve().parent)


def _bad_label(root: Path, scenario_type: str, name: str, k: int = 4) -> Path:
    return root / scenario_type / "ego_vehicle/label" / name / f"{name}_{k:03d}.txt"


def _two_scenarios(root: Path) -> tuple[str, str]:
    good, bad = SCENARIO, "Town01_type001_subtype0001_scenario00001"
    write_scenario(root, "type1_subtype1_accident", name=good)
    write_scenario(root, "type1_subtype2_normal", name=bad, collision=False, frames=32)
    return good, bad


# ----------------------------------------------------------------------- row 1: errors from workers


def test_format_error_survives_the_trip_from_a_worker_process() -> None:
    err = DeepAccidentFormatError("a/b.txt", 7, "field 3 'x' is not a number")
    copy = pickle.loads(pickle.dumps(err))
    assert str(copy) == str(err) == "a/b.txt:7: field 3 'x' is not a number"
    assert (copy.path, copy.line, copy.message) == (Path("a/b.txt"), 7, "field 3 'x' is not a number")


def test_convert_with_several_workers_reports_the_file_and_line_not_a_broken_pool(tmp_path: Path) -> None:
    root = tmp_path / "da"
    _, bad = _two_scenarios(root)
    path = _bad_label(root, "type1_subtype2_normal", bad)
    path.write_text(path.read_text().replace(" True\n", " maybe\n", 1))
    out = _cli("convert", "deepaccident", str(root), "--out", str(tmp_path / "c"), "--workers", "2",
               "--scenarios-per-shard", "1", "--quiet")
    assert out.returncode == 2, out.stderr
    assert f"{path.name}:2: field 12 (camera_visible)" in out.stderr
    assert "BrokenProcessPool" not in out.stderr and "Traceback" not in out.stderr


# ----------------------------------------------------------------------- row 2: no orphans


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in state  # a zombie has exited; only its reaper is late


def test_workers_exit_when_the_parent_is_killed(tmp_path: Path) -> None:
    pid_dir = tmp_path / "pids"
    pid_dir.mkdir()
    code = textwrap.dedent(f"""
        import functools
        from irpred.data.cache import CachePlan, build_cache
        from irpred.data.config import SceneConfig
        from _hardening_builders import sleepy_shard
        plan = CachePlan(source="sleepy", scene_config=SceneConfig().to_dict(), source_config={{}},
                         shards=[[0], [1], [2], [3]])
        build_cache({str(tmp_path / 'cache')!r}, plan, functools.partial(sleepy_shard, pid_dir={str(pid_dir)!r}),
                    workers=2, progress=False)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([PACKAGE_ROOT, TESTS])}
    parent = subprocess.Popen([sys.executable, "-c", code], env=env)
    workers: list[int] = []
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(workers) < 2:
            workers = [int(p.stem) for p in pid_dir.glob("*.pid")]
            time.sleep(0.05)
        assert len(workers) == 2, "the workers did not start"
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        deadline = time.time() + 10
        while time.time() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.1)
        assert not [p for p in workers if _alive(p)], "workers outlived their parent"
    finally:
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()


# ----------------------------------------------------------------------- row 3: deep pickles


def _nested_list_pickle(depth: int) -> bytes:
    # protocol 2 opcodes: `depth` EMPTY_LISTs, then APPEND each into the one below, STOP
    return b"\x80\x02" + b"]" * depth + b"a" * (depth - 1) + b"."


def test_calib_pickle_nested_200k_deep_is_refused_not_a_recursion_error() -> None:
    with pytest.raises(restricted_pickle.RestrictedPickleError, match="nested deeper than"):
        restricted_pickle.loads(_nested_list_pickle(200_000), source="calib.pkl")
    shallow = restricted_pickle.loads(_nested_list_pickle(5))
    assert shallow == [[[[[]]]]]


def test_skip_bad_skips_a_scenario_with_a_deeply_nested_calib(tmp_path: Path) -> None:
    root = tmp_path / "da"
    _, bad = _two_scenarios(root)
    calib = root / "type1_subtype2_normal/ego_vehicle/calib" / bad / f"{bad}_003.pkl"
    calib.write_bytes(_nested_list_pickle(200_000))
    out = _cli("convert", "deepaccident", str(root), "--out", str(tmp_path / "c"), "--workers", "1", "--quiet",
               "--skip-bad")
    assert out.returncode == 0, out.stderr
    assert "skipped 1 scenario" in out.stderr and f"{calib.name}: " in out.stderr and "nested deeper" in out.stderr


# ----------------------------------------------------------------------- row 4: float32 overflow


def test_label_field_1e308_is_refused_naming_the_file_and_line(tmp_path: Path) -> None:
    write_scenario(tmp_path)
    path = _bad_label(tmp_path, "type1_subtype1_accident", SCENARIO, k=5)
    lines = path.read_text().splitlines()
    tokens = lines[2].split()
    tokens[1] = "1e308"  # x of the box centre: finite in float64, inf in the float32 cache
    lines[2] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DeepAccidentFormatError, match=rf"{path.name}:3: field 1 '1e308' is out of range"):
        load_scenario(tmp_path, ScenarioRef("type1_subtype1_accident", SCENARIO), SceneConfig())
    out = _cli("convert", "deepaccident", str(tmp_path), "--out", str(tmp_path / "c"), "--workers", "1", "--quiet",
               "--skip-bad")
    assert out.returncode == 0 and "skipped 1 scenario" in out.stderr and "out of range" in out.stderr, out.stderr


# ----------------------------------------------------------------------- row 5: finishing a failed run


def test_failed_convert_can_be_finished_with_skip_bad_into_the_same_out(tmp_path: Path) -> None:
    root = tmp_path / "da"
    _, bad = _two_scenarios(root)
    path = _bad_label(root, "type1_subtype2_normal", bad)
    path.write_text(path.read_text().replace(" True\n", " maybe\n", 1))
    out = tmp_path / "c"
    failed = _cli("convert", "deepaccident", str(root), "--out", str(out), "--workers", "1", "--quiet")
    assert failed.returncode == 2
    stats = _cli("stats", str(out))  # the cache the failed run left is incomplete
    assert stats.returncode == 1 and "Traceback" not in stats.stderr, stats.stderr
    assert len(stats.stderr.strip().splitlines()) == 1 and "incomplete" in stats.stderr
    again = _cli("convert", "deepaccident", str(root), "--out", str(out), "--workers", "1", "--quiet", "--skip-bad")
    assert again.returncode == 0, again.stderr
    assert "skipped 1 scenario" in again.stderr
    assert _cli("stats", str(out)).returncode == 0


# ----------------------------------------------------------------------- row 8: digests are checked


def _flip_inside_member(npz: Path, member: str, count: int = 10) -> None:
    with zipfile.ZipFile(npz) as zf:
        info = zf.getinfo(member)
    data = bytearray(npz.read_bytes())
    name_len = int.from_bytes(data[info.header_offset + 26:info.header_offset + 28], "little")
    extra_len = int.from_bytes(data[info.header_offset + 28:info.header_offset + 30], "little")
    start = info.header_offset + 30 + name_len + extra_len + info.compress_size // 2
    for i in range(start, start + count):
        data[i] ^= 0xFF
    npz.write_bytes(bytes(data))


def test_flipped_bytes_in_a_shard_are_found_by_verify_and_stats_verify(small_highway_cache: Path,
                                                                      tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    shutil.copytree(small_highway_cache, cache)
    ok = _cli("verify", str(cache))
    assert ok.returncode == 0 and "match their SHA-256 digests" in ok.stdout, ok.stderr
    victim = cache / "shard_00001.npz"
    _flip_inside_member(victim, "future.npy")
    bad = _cli("verify", str(cache))
    assert bad.returncode == 1 and f"{victim}: SHA-256 digest does not match" in bad.stderr, bad.stderr
    stats = _cli("stats", str(cache), "--verify")
    assert stats.returncode == 1 and str(victim) in stats.stderr and "SHA-256" in stats.stderr, stats.stderr
    assert "Traceback" not in stats.stderr


# ----------------------------------------------------------------------- row 17: progress per item


def test_progress_ticks_once_per_scenario_not_once_per_shard(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    from irpred.data.convert import convert_deepaccident

    for i in range(4):
        write_scenario(tmp_path / "da", "type1_subtype1_accident", name=f"Town02_type001_subtype0001_scenario{i:05d}",
                       frames=31)
    for workers in (1, 2):
        convert_deepaccident(tmp_path / "da", tmp_path / f"c{workers}", SceneConfig(), workers=workers,
                             scenarios_per_shard=2, split_source="hash", progress=True)
        err = capsys.readouterr().err
        assert "4/4" in err and "item" in err, err  # 4 scenarios in 2 shards


def test_highway_episodes_do_not_depend_on_what_the_process_simulated_before_session_38(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Regression (session 38): highway-env's IntersectionEnv sets IDMVehicle's DISTANCE_WANTED and
    COMFORT_ACC_MAX / MIN for the whole process, so a merge-v0 episode simulated after an intersection-v0
    one (``irpred data generate benchmark --workers 1``) was another episode (95 frames instead of 98
    for seed 1, episode 0), and the held-out benchmark had 547 / 1,097 roundabout-v0 / merge-v0 samples
    with one worker and 554 / 1,137 with two."""
    import numpy as np

    from irpred.data.highway import IDM_CLASS_DEFAULTS, HighwayConfig, generate_episode, make_env

    # the defaults restored are the pinned highway-env's own, as a fresh interpreter has them
    code = ("from highway_env.vehicle.behavior import IDMVehicle as V; "
            "print(repr({k: getattr(V, k) for k in ('DISTANCE_WANTED', 'COMFORT_ACC_MAX', 'COMFORT_ACC_MIN')}))")
    fresh = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert eval(fresh.stdout) == IDM_CLASS_DEFAULTS  # noqa: S307 - our own child's repr of a dict of floats
    scfg = SceneConfig()

    def episode(env_id: str) -> np.ndarray:
        hcfg = HighwayConfig(env_id=env_id, seed=1)
        return generate_episode(make_env(hcfg, scfg), 0, hcfg, scfg)[0].states

    # start from highway-env's own values, whatever earlier tests of this process left (without this
    # the test passed with the fix removed after any intersection-v0 test: session 38's review)
    from highway_env.vehicle.behavior import IDMVehicle

    for name, value in IDM_CLASS_DEFAULTS.items():
        monkeypatch.setattr(IDMVehicle, name, value)
    before = episode("merge-v0")
    episode("intersection-v0")
    after = episode("merge-v0")
    assert before.shape == after.shape and np.array_equal(before, after)
