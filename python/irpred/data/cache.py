"""Preprocessing into a sharded cache: parallel, resumable, never leaving a corrupt shard.

A :class:`CachePlan` fixes what every shard holds (its work items) before any work starts, and is
written to ``index.json``. Worker processes end themselves when the parent dies (no orphans), and
:func:`verify_cache` checks every shard against its SHA-256 digest (``irpred data verify``). A shard
counts as done when its ``.npz`` and its JSON record both exist and
the checksum matches (see :mod:`irpred.data.shards`), so running the same command again after a kill
redoes only the missing shards. Running it into a folder that holds another plan is refused.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import multiprocessing
import os
import pickle
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from irpred.data.config import SceneConfig
from irpred.data.shards import _atomic_write, read_record, record_path, sha256_file, write_shard
from irpred.scene import Scene

INDEX_FILE = "index.json"

# build(items, shard_index) -> (scenes, extra record fields); must be picklable (a module-level
# function, or functools.partial of one) so that worker processes can run it. A builder that takes
# a keyword argument ``on_item`` gets a callable to call once per finished item (the progress bar
# then ticks per episode or scenario instead of per shard).
ShardBuilder = Callable[..., tuple[list[Scene], dict[str, Any]]]

# [s] how often a worker checks that the process that started it is still alive
PARENT_POLL_S = 0.5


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
        index = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CacheError(f"{path}: corrupt index: {exc}") from None
    # another tool's index.json (or a list) was a KeyError 'plan' / AttributeError in every reader
    # (`irpred data verify` printed "error: 'plan'"; session 32)
    plan = index.get("plan") if isinstance(index, dict) else None
    if not (isinstance(plan, dict) and isinstance(plan.get("shards"), list) and isinstance(plan.get("source"), str)
            and isinstance(plan.get("scene_config"), dict)):
        raise CacheError(f"{path}: not a scene-cache index (no 'plan' mapping with source, scene_config and "
                         "shards); was the folder written by `irpred data generate` / `convert`?")
    return dict(index)


def _write_index(root: Path, index: dict[str, Any]) -> None:
    # through the shards' writer, whose temporary name is per process: two runs into one folder shared
    # "index.json.tmp", and one of them failed renaming the file the other had just moved (session 32)
    text = json.dumps(index, indent=1, sort_keys=True).encode()
    _atomic_write(root / INDEX_FILE, lambda handle: handle.write(text))


class ShardBuildError(RuntimeError):
    """A worker failed with an exception that cannot travel back to the parent process (it does not
    pickle); this one carries its type and message instead."""


# set in each worker process by _init_worker: where per-item progress goes
_PROGRESS: Any = None


def _exit_with_parent(parent: int) -> None:
    """End this worker when the process that started it dies (kill -9 of ``irpred data ...``)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            pr_set_pdeathsig = 1
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still notices
    if os.getppid() != parent:  # it died before prctl took effect
        os._exit(1)

    def watchdog() -> None:  # portable fallback: a dead parent makes us a child of another process
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watchdog, name="irpred-parent-watchdog", daemon=True).start()


def _init_worker(parent: int, progress: Any) -> None:
    global _PROGRESS
    _PROGRESS = progress
    _exit_with_parent(parent)


def _takes_on_item(build: ShardBuilder) -> bool:
    try:
        return "on_item" in inspect.signature(build).parameters
    except (TypeError, ValueError):
        return False


def plan_digest(plan: CachePlan) -> str:
    """SHA-256 of the plan's identity (what determines a shard's content), stored in each shard record;
    ``skip_bad`` left out, as :func:`_same_plan` leaves it out."""
    identity = plan.identity()
    identity = {**identity, "source_config": {k: v for k, v in identity["source_config"].items() if k != "skip_bad"}}
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _run_shard(build: ShardBuilder, root: str, index: int, items: Sequence[Any], config: dict[str, Any],
               on_item: Callable[[], None] | None = None, digest: str | None = None) -> dict[str, Any]:
    start = time.perf_counter()
    if on_item is None and _PROGRESS is not None:
        progress = _PROGRESS
        on_item = lambda: progress.put(1)  # noqa: E731
    takes = _takes_on_item(build)
    try:
        scenes, extra = build(items, index, on_item=on_item) if takes else build(items, index)
    except Exception as exc:
        if _PROGRESS is None:
            raise
        try:  # will it survive the trip to the parent?
            pickle.loads(pickle.dumps(exc))
        except Exception:
            raise ShardBuildError(f"shard {index}: {type(exc).__name__}: {exc}") from None
        raise
    if not takes and on_item is not None:
        for _ in items:
            on_item()
    info = {"shard": index, "items": list(items), "seconds": round(time.perf_counter() - start, 3), **extra}
    if digest is not None:
        info["plan_sha256"] = digest
    return write_shard(shard_path(Path(root), index), scenes, SceneConfig.from_dict(config), info)


def index_plan_digest(index: dict[str, Any]) -> str:
    """:func:`plan_digest` of the plan an index (:func:`read_index`) describes."""
    plan = index["plan"]
    return plan_digest(CachePlan(source=plan["source"], scene_config=plan["scene_config"],
                                 source_config=plan.get("source_config") or {}, shards=plan["shards"]))


def record_mismatch(record: dict[str, Any], index: int, npz_name: str, digest: str) -> str | None:
    """Why a shard record that is intact on its own does not belong at slot ``index`` of the plan with
    ``digest``, or None. A pair of shards swapped (or copied in from another cache) passed every check,
    since each file still matched its own record: ``data verify`` said all was well and the dataset served
    the scenes out of order, or scenes of other settings under this index's (session 33). Records
    written before a field existed are not judged by it."""
    if record.get("file", npz_name) != npz_name or record.get("shard", index) != index:
        return (f"holds shard {record.get('shard')} ({record.get('file')}), not shard {index} ({npz_name}); "
                "were shard files renamed or swapped?")
    if record.get("plan_sha256", digest) != digest:
        return ("was written under other settings than this folder's index.json (its plan digest differs); "
                "was it copied from another cache, or index.json edited?")
    return None


def _same_plan(old: dict[str, Any] | None, new: dict[str, Any]) -> bool:
    """Whether a folder's plan is this one. ``skip_bad`` (written into plans before it left them) does
    not count: it only decides whether a bad item fails the run, never what a finished shard holds."""
    if old is None:
        return False
    old = {**old, "source_config": {k: v for k, v in old.get("source_config", {}).items() if k != "skip_bad"}}
    return old == new


def build_cache(root: str | Path, plan: CachePlan, build: ShardBuilder, workers: int = 1,
                progress: bool = True) -> dict[str, Any]:
    """Build (or finish building) the cache at ``root``; returns the final index."""
    from tqdm import tqdm

    root = Path(root)
    if root.exists() and not root.is_dir():  # "[Errno 17] File exists", exit 1, before session 32
        raise ValueError(f"--out {root}: is a file, not a folder for the cache")
    root.mkdir(parents=True, exist_ok=True)
    indexed = (root / INDEX_FILE).exists()
    if indexed:
        old = read_index(root)
        if not _same_plan(old.get("plan"), plan.identity()):
            raise CacheError(f"{root} holds a cache built with other settings; use a new --out folder "
                             "(or delete this one) — resuming only continues the same command")
        runs = int(old.get("runs", 0))
    else:
        runs = 0
    index: dict[str, Any] = {"plan": plan.identity(), "versions": plan.versions, "complete": False,
                             "runs": runs + 1}
    if not indexed:  # the plan goes down before any shard is read or written
        _write_index(root, index)

    records: dict[int, dict[str, Any]] = {}
    digest = plan_digest(plan)
    for i in range(len(plan.shards)):
        record = read_record(shard_path(root, i))
        # a shard is reused only if this plan wrote it: with index.json deleted, the shards of another
        # config (H=20 in an H=10 plan) were adopted and served (session 32). Records from before the
        # digest existed count where the index vouched for the plan.
        if record is not None and (record.get("plan_sha256") == digest
                                   or (indexed and "plan_sha256" not in record)) \
                and record_mismatch(record, i, shard_path(root, i).name, digest) is None:
            records[i] = record
    pending = [i for i in range(len(plan.shards)) if i not in records]
    # a rerun on a complete cache wrote complete: False before hashing the shards, so a Ctrl-C there
    # left an intact cache that every reader refused (session 37): the old index stands until there
    # is work to do (a cache with nothing pending goes straight to its final index below)
    if indexed and pending:
        _write_index(root, index)
    start = time.perf_counter()
    # one tick per item (episode, scenario), not per shard: a shard can take half a minute
    bar = tqdm(total=sum(len(items) for items in plan.shards), initial=sum(len(plan.shards[i]) for i in records),
               unit="item", desc=f"{plan.source} -> {root.name}", disable=not progress)
    try:
        if workers <= 1 or len(pending) <= 1:
            for i in pending:
                records[i] = _run_shard(build, str(root), i, plan.shards[i], plan.scene_config,
                                        on_item=lambda: bar.update(1), digest=digest)
        else:
            ticks: Any = multiprocessing.get_context().Queue()
            with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker,
                                     initargs=(os.getpid(), ticks)) as pool:
                running: dict[Future[dict[str, Any]], int] = {}
                todo = list(pending)
                while todo or running:
                    while todo and len(running) < 2 * workers:  # bounded: a kill loses little work
                        i = todo.pop(0)
                        running[pool.submit(_run_shard, build, str(root), i, plan.shards[i], plan.scene_config,
                                            digest=digest)] = i
                    done, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
                    _drain(ticks, bar)
                    for fut in done:
                        i = running.pop(fut)
                        records[i] = fut.result()  # a failing shard stops the run; done shards stay
                _drain(ticks, bar)
            ticks.close()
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


def _drain(ticks: Any, bar: Any) -> None:
    while True:
        try:
            bar.update(ticks.get_nowait())
        except queue.Empty:
            return


def verify_cache(root: str | Path) -> list[str]:
    """Check every shard of the cache at ``root`` against the SHA-256 digest in its record; the
    problems found (one line each, naming the file), empty when every shard is intact."""
    root = Path(root)
    index = read_index(root)
    problems = [] if index.get("complete") else [f"{root / INDEX_FILE}: the cache is incomplete"]
    digest = index_plan_digest(index)
    for i in range(len(index["plan"]["shards"])):
        npz = shard_path(root, i)
        rec = record_path(npz)
        if not npz.exists() or not rec.exists():
            if index.get("complete"):
                problems.append(f"{npz if not npz.exists() else rec}: missing")
            continue
        try:
            record = json.loads(rec.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            problems.append(f"{rec}: unreadable record ({exc})")
            continue
        if not isinstance(record, dict) or "sha256" not in record:
            problems.append(f"{rec}: record holds no sha256 digest")
        elif record.get("bytes") != npz.stat().st_size:
            problems.append(f"{npz}: {npz.stat().st_size} bytes, its record says {record.get('bytes')}")
        elif sha256_file(npz) != record["sha256"]:
            problems.append(f"{npz}: SHA-256 digest does not match its record (the file changed after it "
                            "was written)")
        elif (why := record_mismatch(record, i, npz.name, digest)) is not None:
            problems.append(f"{npz}: {why}")
    return problems


def load_records(root: str | Path, verify: bool = False) -> list[dict[str, Any]]:
    """The records of every shard of a complete cache, in order."""
    root = Path(root)
    index = read_index(root)
    if not index.get("complete"):
        raise CacheError(f"{root}: the cache is incomplete; run the same generate/convert command again to finish it")
    records = []
    digest = index_plan_digest(index)
    for i in range(len(index["plan"]["shards"])):
        record = read_record(shard_path(root, i), verify=verify)
        if record is None:
            what = "missing, corrupt or not matching its SHA-256 digest" if verify else "missing or corrupt"
            raise CacheError(f"{shard_path(root, i)}: shard {what}; rerun the command that built {root}")
        why = record_mismatch(record, i, shard_path(root, i).name, digest)
        if why is not None:
            raise CacheError(f"{shard_path(root, i)}: shard {why} (`irpred data verify {root}` lists every such "
                             f"shard; rerun the command that built {root})")
        records.append(record)
    return records

