"""``irpred data generate highway``: highway-env episodes into a scene cache, in parallel."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from irpred.data.cache import CachePlan, build_cache
from irpred.data.config import SceneConfig
from irpred.data.highway import HighwayConfig, check_versions, generate_episode, make_env
from irpred.data.sampling import recording_to_scenes
from irpred.data.splits import assign_splits
from irpred.scene import Scene

#: The most episodes one cache may hold (the built-in benchmark has 1,250; a billion ran out of memory
#: listing the plan, after a minute, as a bare "MemoryError", session 33).
MAX_EPISODES = 1_000_000

# cached per worker process: building the env once per shard, not per episode
_ENV_CACHE: dict[str, Any] = {}


def build_highway_shard(items: Sequence[Any], shard_index: int, hcfg: dict[str, Any], scfg: dict[str, Any],
                        on_item: Callable[[], None] | None = None) -> tuple[list[Scene], dict[str, Any]]:
    """Simulate the shard's episodes ([episode, split] pairs) and sample them; ``on_item`` is called
    after each episode (progress)."""
    highway, scene = HighwayConfig(**hcfg), SceneConfig.from_dict(scfg)
    key = repr((hcfg, scfg))
    if key not in _ENV_CACHE:
        _ENV_CACHE.clear()
        _ENV_CACHE[key] = make_env(highway, scene)
    env = _ENV_CACHE[key]
    scenes: list[Scene] = []
    episodes = []
    for episode, split in items:
        recording, summary = generate_episode(env, int(episode), highway, scene)
        recording.split = split
        samples = recording_to_scenes(recording, scene)
        scenes.extend(samples)
        episodes.append({**asdict(summary), "split": split, "samples": len(samples),
                         "accident_samples": sum(s.meta.accident for s in samples)})
        if on_item is not None:
            on_item()
    return scenes, {"episodes": episodes}


def generate_highway(out: str | Path, episodes: int, highway: HighwayConfig, scene: SceneConfig,
                     workers: int = 1, episodes_per_shard: int = 10, progress: bool = True) -> dict[str, Any]:
    """Generate ``episodes`` episodes into the cache at ``out`` (resumes a killed run of the same command)."""
    if episodes < 1 or episodes_per_shard < 1:
        raise ValueError(f"--episodes ({episodes}) and --episodes-per-shard ({episodes_per_shard}) must be >= 1")
    if episodes > MAX_EPISODES:
        raise ValueError(f"--episodes ({episodes}) must be <= {MAX_EPISODES:,}")
    versions = check_versions()
    groups = [f"highway:{highway.env_id}:seed{highway.seed}:ep{e:06d}" for e in range(episodes)]
    split_of = assign_splits(groups, seed=highway.seed)
    items = [[e, split_of[g]] for e, g in enumerate(groups)]
    shards = [items[i:i + episodes_per_shard] for i in range(0, episodes, episodes_per_shard)]
    plan = CachePlan(source=f"highway:{highway.env_id}", scene_config=scene.to_dict(),
                     source_config=highway.to_dict(), shards=shards, versions=versions)
    build = functools.partial(build_highway_shard, hcfg=highway.to_dict(), scfg=scene.to_dict())
    return build_cache(out, plan, build, workers=workers, progress=progress)


# The built-in benchmark: one cache per environment under one folder, episodes chosen so that each
# environment gives a comparable share of the about 25k samples (intersection-v0 episodes are short
# and crowded, roundabout-v0 episodes run the full 30 s with 5 vehicles, merge-v0 episodes end at the
# merge after about 12 s); each environment keeps highway-env's own speeds (intersection about 7 m/s,
# roundabout about 16 m/s, merge about 20-30 m/s).
BENCHMARK_EPISODES = {"intersection-v0": 400, "roundabout-v0": 150, "merge-v0": 700}


def benchmark_paths(out: str | Path) -> dict[str, Path]:
    """The cache folder of each benchmark environment under ``out``."""
    return {env: Path(out) / env for env in BENCHMARK_EPISODES}


def generate_benchmark(out: str | Path, scene: SceneConfig, seed: int = 0, scale: float = 1.0,
                       workers: int = 1, progress: bool = True) -> dict[str, dict[str, Any]]:
    """Generate (or resume) the multi-environment benchmark; ``scale`` multiplies every episode count
    (a held-out check uses another ``seed`` and a small ``scale``). Returns each cache's index."""
    # finite and bounded up front: inf was "cannot convert float infinity to integer" (exit 1), and a
    # count too large for the last environment failed only after the first ones were generated
    limit = MAX_EPISODES / max(BENCHMARK_EPISODES.values())
    if not (isinstance(scale, (int, float)) and 0 < scale <= limit):
        raise ValueError(f"scale must be > 0 and <= {limit:g} (at most {MAX_EPISODES:,} episodes per "
                         f"environment), got {scale}")
    counts = {env: max(1, int(round(BENCHMARK_EPISODES[env] * scale))) for env in BENCHMARK_EPISODES}
    indexes = {}
    for env, path in benchmark_paths(out).items():
        indexes[env] = generate_highway(path, counts[env], HighwayConfig(env_id=env, seed=seed), scene,
                                        workers=workers, episodes_per_shard=10, progress=progress)
    return indexes
