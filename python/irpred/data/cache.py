"""Preprocessing into a sharded cache: parallel, resumable, never leaving a corrupt shard.

A :class:`CachePlan` fixes what every shard holds (its work items) before any work starts, and is
written to ``index.json``. A shard counts as done when its ``.npz`` and its JSON record both exist and
the checksum matches (see :mod:`irpred.data.shards`), so running the same command again after a kill
redoes only the missing shards. Running it into a folder that holds another plan is refused.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from irpred.data.config import SceneConfig
from irpred.data.shards import read_record, write_shard
from irpred.scene import Scene

INDEX_FILE = "index.json"

# build(items, shard_index) -> (scenes, extra record fields); must be picklable (a module-level
# function, or functools.partial of one) so that worker processes can run it
ShardBuilder = Callable[[Sequence[Any], int], tuple[list[Scene], dict[str, Any]]]


class CacheError(RuntimeError):
    """The output folder cannot be used for this plan; the message says why and what to do."""


@dataclass
class CachePlan:
    """Everything that determines the cache's content."""

    source: str
    scene_config: dict[str, Any]
    source_config: dict[str, Any]
    shards: list[list[Any]]  # work items (JSON values) per shard
    versions: dict[str, str] = field(default_factory=dict)

    def identity(self) -> dict[str, Any]:
        return {"source": self.source, "scene_config": self.scene_config, "source_config": self.source_config,
                "shards": self.shards}


def shard_path(root: Path, index: int) -> Path:
    return root / f"shard_{index:05d}.npz"


def read_index(root: Path) -> dict[str, Any]:
    path = Path(root) / INDEX_FILE
    if not path.exists():
        raise FileNotFoundError(f"{root}: not a scene cache (no {INDEX_FILE}); create one with `irpred data generate` "
                                "or `irpred data convert`")
    try:
        index = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CacheError(f"{path}: corrupt index: {exc}") from None
    return index


def _write_index(root: Path, index: dict[str, Any]) -> None:
    tmp = root / (INDEX_FILE + ".tmp")
    tmp.write_text(json.dumps(index, indent=1, sort_keys=True))
    os.replace(tmp, root / INDEX_FILE)


def _run_shard(build: ShardBuilder, root: str, index: int, items: Sequence[Any], config: dict[str, Any]
               ) -> dict[str, Any]:
    start = time.perf_counter()
    scenes, extra = build(items, index)
    info = {"shard": index, "items": list(items), "seconds": round(time.perf_counter() - start, 3), **extra}
    return write_shard(shard_path(Path(root), index), scenes, SceneConfig.from_dict(config), info)


def build_cache(root: str | Path, plan: CachePlan, build: ShardBuilder, workers: int = 1,
                progress: bool = True) -> dict[str, Any]:
    """Build (or finish building) the cache at ``root``; returns the final index."""
    from tqdm import tqdm

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    if (root / INDEX_FILE).exists():
        old = read_index(root)
        if old.get("plan") != plan.identity():
            raise CacheError(f"{root} holds a cache built with other settings; use a new --out folder "
                             "(or delete this one) — resuming only continues the same command")
        runs = int(old.get("runs", 0))
    else:
        runs = 0
    index: dict[str, Any] = {"plan": plan.identity(), "versions": plan.versions, "complete": False,
                             "runs": runs + 1}
    _write_index(root, index)

    records: dict[int, dict[str, Any]] = {}
    for i in range(len(plan.shards)):
        record = read_record(shard_path(root, i))
        if record is not None:
            records[i] = record
    pending = [i for i in range(len(plan.shards)) if i not in records]
    start = time.perf_counter()
    bar = tqdm(total=len(plan.shards), initial=len(records), unit="shard", desc=f"{plan.source} -> {root.name}",
               disable=not progress)
    try:
        if workers <= 1 or len(pending) <= 1:
            for i in pending:
                records[i] = _run_shard(build, str(root), i, plan.shards[i], plan.scene_config)
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                running: dict[Future[dict[str, Any]], int] = {}
                queue = list(pending)
                while queue or running:
                    while queue and len(running) < 2 * workers:  # bounded: a kill loses little work
                        i = queue.pop(0)
                        running[pool.submit(_run_shard, build, str(root), i, plan.shards[i], plan.scene_config)] = i
                    done, _ = wait(running, return_when=FIRST_COMPLETED)
                    for fut in done:
                        i = running.pop(fut)
                        records[i] = fut.result()  # a failing shard stops the run; done shards stay
                        bar.update(1)
    finally:
        bar.close()
    wall = time.perf_counter() - start
    ordered = [records[i] for i in range(len(plan.shards))]
    skipped = [s for r in ordered for s in r.get("skipped", [])]
    index.update(
        complete=True,
        num_samples=sum(r["num_samples"] for r in ordered),
        shards=[{"file": r["file"], "num_samples": r["num_samples"]} for r in ordered],
        build_seconds_total=round(sum(r["seconds"] for r in ordered), 2),  # per-shard work, summed over workers
        last_run_wall_seconds=round(wall, 2),
        last_run_workers=workers,
        skipped=skipped,
    )
    _write_index(root, index)
    return index


def load_records(root: str | Path, verify: bool = False) -> list[dict[str, Any]]:
    """The records of every shard of a complete cache, in order."""
    root = Path(root)
    index = read_index(root)
    if not index.get("complete"):
        raise CacheError(f"{root}: the cache is incomplete; run the same generate/convert command again to finish it")
    records = []
    for i in range(len(index["plan"]["shards"])):
        record = read_record(shard_path(root, i), verify=verify)
        if record is None:
            raise CacheError(f"{shard_path(root, i)}: shard missing or corrupt; rerun the command that built {root}")
        records.append(record)
    return records

