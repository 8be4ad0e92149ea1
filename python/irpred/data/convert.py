"""``irpred data convert deepaccident``: DeepAccident scenarios into a scene cache, in parallel."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from irpred.data.cache import CachePlan, build_cache
from irpred.data.config import SceneConfig
from irpred.data.deepaccident import (
    SOURCE,
    VELOCITY_MODES,
    DeepAccidentFormatError,
    ScenarioRef,
    check_frame_dt,
    find_scenarios,
    load_scenario,
    read_split_files,
)
from irpred.data.sampling import recording_to_scenes
from irpred.data.splits import assign_splits
from irpred.scene import Scene, SceneError

SPLIT_SOURCES = ("auto", "files", "hash")


def build_deepaccident_shard(items: Sequence[Any], shard_index: int, root: str, scfg: dict[str, Any],
                             velocity: str, skip_bad: bool, on_item: Callable[[], None] | None = None
                             ) -> tuple[list[Scene], dict[str, Any]]:
    """Convert the shard's scenarios ([scenario_type, name, split] triples); ``on_item`` is called
    after each scenario (progress). With ``skip_bad`` every per-scenario failure (a format error, a
    scene rule, a refused pickle) is recorded and skipped; without it, it stops the run naming the
    scenario."""
    config = SceneConfig.from_dict(scfg)
    scenes: list[Scene] = []
    scenarios, skipped = [], []
    for scenario_type, name, split in items:
        ref = ScenarioRef(scenario_type, name)
        try:
            recording, info = load_scenario(Path(root), ref, config, velocity=velocity, split=split)
            samples = recording_to_scenes(recording, config)
        except DeepAccidentFormatError as exc:
            if not skip_bad:
                raise
            skipped.append({"scenario": ref.scenario_id, "error": str(exc)})
        except (SceneError, ValueError) as exc:  # a rule of the scene format, past the file checks
            if not skip_bad:
                raise SceneError(f"{ref.scenario_id}: {exc}") from None
            skipped.append({"scenario": ref.scenario_id, "error": f"{type(exc).__name__}: {exc}"})
        else:
            scenes.extend(samples)
            scenarios.append({**info, "split": split, "samples": len(samples),
                              "accident_samples": sum(s.meta.accident for s in samples)})
        if on_item is not None:
            on_item()
    return scenes, {"scenarios": scenarios, "skipped": skipped}


def convert_deepaccident(root: str | Path, out: str | Path, scene: SceneConfig, workers: int = 1,
                         scenarios_per_shard: int = 4, velocity: str = "undo_quirk", split_source: str = "auto",
                         skip_bad: bool = False, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Convert every scenario under ``root``; ``split_source`` "files" uses the official split files,
    "hash" the project's 0.7/0.15/0.15 split by scenario name (twins together), "auto" files if present."""
    if velocity not in VELOCITY_MODES:
        raise ValueError(f"--velocity must be one of {VELOCITY_MODES}, got {velocity!r}")
    if split_source not in SPLIT_SOURCES:
        raise ValueError(f"--split-source must be one of {SPLIT_SOURCES}, got {split_source!r}")
    if scenarios_per_shard < 1:
        raise ValueError(f"--scenarios-per-shard must be >= 1, got {scenarios_per_shard}")
    check_frame_dt(scene)  # before anything is written: per scenario, --skip-bad would skip every one
    root = Path(root)
    refs = find_scenarios(root)
    official = read_split_files(root) if split_source in ("auto", "files") else {}
    if split_source == "files" and not official:
        raise FileNotFoundError(f"{root}: --split-source files needs train.txt/val.txt/test.txt at the root")
    if official:
        missing = [r.scenario_id for r in refs if r not in official]
        if missing:
            raise DeepAccidentFormatError(root / "train.txt", None, f"{len(missing)} scenario(s) are in no split "
                                          f"file, e.g. {missing[:3]}; use --split-source hash")
        split_of = {r: official[r] for r in refs}
        # twins (one name, a normal and an accident folder) share their first frames: apart, the same
        # scenario was trained on and tested on without a word (session 33; the official files keep
        # them together, spec section 1)
        by_name: dict[str, dict[str, str]] = {}
        for r in refs:
            by_name.setdefault(r.name, {})[r.scenario_type] = split_of[r]
        for name, where in by_name.items():
            if len(set(where.values())) > 1:
                listed = ", ".join(f"{t} in {s}.txt" for t, s in sorted(where.items()))
                raise DeepAccidentFormatError(root / f"{sorted(where.values())[0]}.txt", None,
                                              f"the normal/accident twins of {name} are in different splits "
                                              f"({listed}); twins must share a split: fix the split files or "
                                              "use --split-source hash")
        used = "files"
    else:
        by_group = assign_splits((r.name for r in refs), seed=seed)  # twins share a name, hence a split
        split_of = {r: by_group[r.name] for r in refs}
        used = "hash"
    items = [[r.scenario_type, r.name, split_of[r]] for r in refs]
    shards = [items[i:i + scenarios_per_shard] for i in range(0, len(items), scenarios_per_shard)]
    # skip_bad is not part of the plan: it decides whether a bad scenario fails the run, not what a
    # finished shard holds, so a failed run can be finished with --skip-bad into the same --out
    source_config = {"root": str(root.resolve()), "velocity": velocity, "split_source": used, "seed": seed}
    plan = CachePlan(source=SOURCE, scene_config=scene.to_dict(), source_config=source_config, shards=shards)
    build = functools.partial(build_deepaccident_shard, root=str(root), scfg=scene.to_dict(), velocity=velocity,
                              skip_bad=skip_bad)
    return build_cache(out, plan, build, workers=workers, progress=progress)
