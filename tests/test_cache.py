"""The sharded cache: pickle-free shards, splits by scenario, the Dataset, resume after a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import irpred
from irpred.cli import main as cli_main
from irpred.data.cache import CacheError, read_index, shard_path
from irpred.data.config import SceneConfig
from irpred.data.dataset import SceneDataset
from irpred.data.generate import generate_highway
from irpred.data.highway import HighwayConfig
from irpred.data.shards import decode_scenes, load_shard, read_record
from irpred.data.splits import assign_splits
from irpred.scene import collate_scenes

REPO = Path(__file__).resolve().parents[1]


def test_assign_splits_proportions_and_determinism() -> None:
    groups = [f"g{i}" for i in range(200)]
    splits = assign_splits(groups, seed=3)
    counts = {s: list(splits.values()).count(s) for s in ("train", "val", "test")}
    assert counts == {"train": 140, "val": 30, "test": 30}
    assert assign_splits(reversed(groups), seed=3) == splits
    assert assign_splits(groups, seed=4) != splits
    with pytest.raises(ValueError, match="summing to 1"):
        assign_splits(groups, fractions={"train": 0.5, "val": 0.1, "test": 0.1})
    # Regression (session 32): a NaN share passed the sum test (then "cannot convert float NaN to
    # integer"); a share of 0 still got one group; names with undecodable bytes failed to hash
    with pytest.raises(ValueError, match="summing to 1"):
        assign_splits(groups, fractions={"train": float("nan"), "val": 0.5, "test": 0.5})
    only_train = assign_splits(groups[:10], fractions={"train": 1.0, "val": 0.0, "test": 0.0})
    assert set(only_train.values()) == {"train"}
    assert len(assign_splits(["caf\udce9", "b", "c"])) == 3


def test_dataset_scenes_are_read_only_and_indices_integers(small_highway_cache: Path) -> None:
    # Regression (session 32): the dataset returned its cached scene, so an in-place augmentation
    # (s.history += 100) changed every later read; ds[0:2] was a TypeError on '<='
    ds = SceneDataset(small_highway_cache)
    scene = ds[0]
    before = scene.history.copy()
    with pytest.raises(ValueError, match="read-only"):
        scene.history[..., :2] += 100.0
    np.testing.assert_array_equal(ds[0].history, before)
    with pytest.raises(TypeError, match="index must be an integer, got slice"):
        ds[0:2]  # type: ignore[call-overload]
    assert collate_scenes([ds[0], ds[1]])["history"].shape[0] == 2


def test_dataset_splits_and_collate(small_highway_cache: Path) -> None:
    total = len(SceneDataset(small_highway_cache))
    parts = {s: SceneDataset(small_highway_cache, s) for s in ("train", "val", "test")}
    assert sum(len(d) for d in parts.values()) == total and all(len(d) for d in parts.values())
    seen: dict[str, str] = {}
    for split, dataset in parts.items():
        for scene in dataset:
            scene.validate()
            assert seen.setdefault(scene.meta.scenario_id, split) == split  # an episode never straddles splits
    loader = torch.utils.data.DataLoader(parts["train"], batch_size=8, shuffle=True, collate_fn=collate_scenes)
    batch = next(iter(loader))
    assert batch["history"].shape[0] == 8 and batch["history"].dtype == torch.float32
    assert batch["agent_mask"][:, 0].all()


def test_shards_load_without_pickle(small_highway_cache: Path) -> None:
    path = shard_path(small_highway_cache, 0)
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
    scenes = decode_scenes(load_shard(path))
    assert len(scenes) == read_record(path)["num_samples"]


def _shard_hashes(root: Path) -> dict[str, str]:
    return {p.name: json.loads(p.with_suffix(".json").read_text())["sha256"] for p in sorted(root.glob("*.npz"))}


def test_resume_after_kill(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "irpred", "data", "generate", "highway", "--episodes", "4", "--episodes-per-shard",
           "1", "--workers", "1", "--quiet", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(irpred.__file__).resolve().parents[1])}  # this very package
    proc = subprocess.Popen(cmd, env=env, cwd=REPO)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("shard_*.json"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = {p.name: p.stat().st_mtime_ns for p in out.glob("shard_*.json")}
    assert 2 <= len(done_before) < 4, "the kill came too late to test resuming"
    assert not read_index(out)["complete"]
    with pytest.raises(CacheError, match="incomplete"):
        SceneDataset(out)

    rerun = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert rerun.returncode == 0, rerun.stderr
    index = read_index(out)
    assert index["complete"] and index["runs"] == 2
    for name, mtime in done_before.items():  # done shards were not redone
        assert (out / name).stat().st_mtime_ns == mtime
    assert not list(out.glob("*.tmp*"))
    fresh = tmp_path / "fresh"
    generate_highway(fresh, 4, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    assert _shard_hashes(fresh) == _shard_hashes(out)  # the resumed cache equals an uninterrupted one


def test_corrupt_shard_is_rebuilt_and_other_plans_refused(tmp_path: Path) -> None:
    out = tmp_path / "c"
    generate_highway(out, 2, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    victim = shard_path(out, 1)
    good = victim.read_bytes()
    victim.write_bytes(good[: len(good) // 2])
    assert read_record(victim) is None
    untouched = shard_path(out, 0).stat().st_mtime_ns
    generate_highway(out, 2, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    assert victim.read_bytes() == good and shard_path(out, 0).stat().st_mtime_ns == untouched
    with pytest.raises(CacheError, match="other settings"):
        generate_highway(out, 3, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)


def test_shards_of_another_plan_are_rebuilt_when_the_index_is_gone(tmp_path: Path) -> None:
    # Regression (session 32): with index.json deleted, a rebuild into the same folder with H=10 / T=30
    # adopted the H=20 / T=50 shards (their records only checked the file's size and digest), and the
    # dataset served (3, 20, 7) histories under a config that said 10 steps
    out = tmp_path / "c"
    generate_highway(out, 1, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    (out / "index.json").unlink()
    short = SceneConfig(history_steps=10, future_steps=30)
    generate_highway(out, 1, HighwayConfig(), short, workers=1, episodes_per_shard=1, progress=False)
    scene = SceneDataset(out, "train")[0] if len(SceneDataset(out, "train")) else SceneDataset(out, "val")[0]
    assert scene.history.shape[1] == 10 and scene.future.shape[1] == 30
    assert read_record(shard_path(out, 0))["plan_sha256"]  # type: ignore[index]


def test_a_folder_with_another_index_json_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): another tool's index.json was KeyError 'plan' in every reader
    # (`irpred data verify DIR` printed "irpred data: error: 'plan'"), a JSON list an AttributeError
    for text in ('{"name": "x", "complete": true}', "[1, 2]", '{"plan": {"shards": 3}}'):
        (tmp_path / "index.json").write_text(text)
        with pytest.raises(CacheError, match="not a scene-cache index"):
            SceneDataset(tmp_path, "train")
        assert cli_main(["data", "verify", str(tmp_path)]) != 0
        assert "not a scene-cache index" in capsys.readouterr().err
    (tmp_path / "index.json").write_bytes(b'{"plan": "\xff"}')
    with pytest.raises(CacheError, match="corrupt index"):
        read_index(tmp_path)


def test_swapped_or_foreign_shards_are_found_by_verify_and_refused_by_readers(tmp_path: Path) -> None:
    """Regression (session 33): a shard pair (.npz and .json) swapped with another, or a folder whose
    index.json no longer describes the plan its shards were written under (edited settings, a shorter
    shard list, shards copied from another cache), passed ``irpred data verify`` ("all shards match") and
    every reader: the dataset served the scenes out of order, or H=20 scenes under an index saying H=10.
    Now verify names each such shard, the readers refuse the cache, and a rerun rebuilds swapped shards."""
    from irpred.data.cache import verify_cache

    out = tmp_path / "c"
    generate_highway(out, 2, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    assert verify_cache(out) == []
    good = [shard_path(out, i).read_bytes() for i in range(2)]
    for suffix in (".npz", ".json"):
        a, b = shard_path(out, 0).with_suffix(suffix), shard_path(out, 1).with_suffix(suffix)
        tmp = out / f"swap{suffix}"
        a.rename(tmp), b.rename(a), tmp.rename(b)
    problems = verify_cache(out)
    assert len(problems) == 2 and all("swapped" in p for p in problems)
    with pytest.raises(CacheError, match="not shard 0"):
        SceneDataset(out)
    generate_highway(out, 2, HighwayConfig(), SceneConfig(), workers=1, episodes_per_shard=1, progress=False)
    assert [shard_path(out, i).read_bytes() for i in range(2)] == good and verify_cache(out) == []

    index = json.loads((out / "index.json").read_text())
    index["plan"]["scene_config"]["history_steps"] = 10
    (out / "index.json").write_text(json.dumps(index))
    problems = verify_cache(out)
    assert len(problems) == 2 and all("other settings" in p for p in problems)
    with pytest.raises(CacheError, match="other settings"):
        SceneDataset(out)
    assert cli_main(["data", "verify", str(out)]) == 1
