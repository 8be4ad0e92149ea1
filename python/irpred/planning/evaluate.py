"""Many seeded closed-loop episodes: running, resuming, sharding, merging, summarising, tables, plots.

The JSON file of ``irpred drive`` is ``{"config": {...}, "summary": {...}, "paired": [...],
"episodes": [...]}``; each episode record is :meth:`irpred.planning.highway.EpisodeResult.to_json`
(seed, planner, env, crashed, partner, crash_harm, arrived, duration_s, mean_speed, max_abs_jerk, min_ttc,
cycle_ms, families, traffic_crashes). The summary holds, per (planner, env): episodes, crash rate with its 95 % Wilson
interval, mean crash harm per episode with a 95 % bootstrap interval, arrival rate, time-outs (neither
crashed nor arrived) and how many of them had a crash among the other vehicles (records written
before ``traffic_crashes`` existed count as unknown), mean speed, mean duration, median max |jerk|,
median min TTC (an episode whose ``min_ttc`` is null, no vehicle within the TTC horizon, counts as
infinite; null when that is the median), and cycle latency median / p99. ``"paired"``
(:func:`paired_comparisons`) compares every planner with ``irpred-risk`` on the seeds both ran:
crashes by an exact McNemar test on the discordant seeds, crash harm by a paired bootstrap interval
of the per-seed difference.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from irpred._argtypes import check_output_file  # the rule every command's output options share
from irpred._atomic import atomic_write

__all__ = ["merge_results", "run_episodes", "shard_seeds", "summarize", "markdown_table", "bar_plot",
           "wilson_interval", "write_results", "paired_comparisons", "paired_table", "mcnemar_p",
           "settings_differences", "joined_config", "results_file_lock", "OUTCOMES", "VIDEO_FIELDS", "episode_outcome",
           "check_video_template", "check_output_file", "video_path"]

# The planner every other one is compared with, seed by seed.
PAIRED_REFERENCE = "irpred-risk"

# How an episode ends: the AV crashed, it arrived, or the time limit came first.
OUTCOMES = ("crashed", "arrived", "timed-out")
# The fields a video path may name ("runs/{planner}_{seed}_{outcome}.mp4"), so that one run records
# many episodes, one file each.
VIDEO_FIELDS = ("planner", "env", "seed", "outcome")


def episode_outcome(crashed: bool, arrived: bool) -> str:
    """The episode's entry of :data:`OUTCOMES` (a crash counts even if the AV also reached its exit)."""
    return "crashed" if crashed else "arrived" if arrived else "timed-out"


def _template_fields(video: Path, what: str) -> set[str]:
    import string

    try:
        fields = {name for _, name, spec, conv in string.Formatter().parse(str(video)) if name is not None}
    except ValueError as err:  # an unmatched brace
        raise ValueError(f"{what}: {video} is not a valid path template ({err}); write {{{{ }}}} for a brace") from None
    unknown = sorted(fields - set(VIDEO_FIELDS))
    if unknown:
        raise ValueError(f"{what}: {video} names unknown field(s) {', '.join(map(repr, unknown))}; "
                         f"known: {', '.join('{' + f + '}' for f in VIDEO_FIELDS)}")
    return fields


def video_path(video: Path, *, planner: str, env: str, seed: int, outcome: str) -> Path:
    """The file an episode's video goes to: ``video`` with its fields (:data:`VIDEO_FIELDS`) filled in."""
    return Path(str(video).format(planner=planner, env=env, seed=seed, outcome=outcome))


def check_video_template(video: Path, planners: Sequence[str], seeds: Sequence[int], what: str = "video") -> None:
    """Raise ``ValueError`` naming ``what`` unless ``video`` can hold the videos of these episodes:
    only known fields (:data:`VIDEO_FIELDS`); ``{planner}`` when several planners run and ``{seed}``
    when several seeds do, so that no episode's video overwrites another's; a suffix the writers take
    (:func:`irpred.planning.render.check_video_path`, which also checks that ``.mp4`` can be written)."""
    from irpred.planning.render import check_video_path

    fields = _template_fields(video, what)
    if len(set(planners)) > 1 and "planner" not in fields:
        raise ValueError(f"{what}: {len(set(planners))} planners would write one file: name {{planner}} in {video}")
    if len(set(seeds)) > 1 and "seed" not in fields:
        raise ValueError(f"{what}: {len(set(seeds))} seeds would write one file: name {{seed}} in {video}")
    # every file the run could write: a format spec such as {seed:s} was Python's bare "Unknown format
    # code", and {planner:.6} let irpred-prob and irpred-risk share one file (session 32)
    written: dict[Path, tuple[str, int]] = {}
    for planner in dict.fromkeys(planners or ["planner"]):
        for seed in dict.fromkeys(seeds or [0]):
            try:
                paths = {video_path(video, planner=planner, env="env", seed=int(seed), outcome=o) for o in OUTCOMES}
            except (ValueError, TypeError, KeyError, IndexError) as err:
                raise ValueError(f"{what}: {video} is not a valid path template ({err})") from None
            for path in paths:
                other = written.setdefault(path, (planner, int(seed)))
                if other != (planner, int(seed)):
                    raise ValueError(f"{what}: {video} gives {other[0]} seed {other[1]} and {planner} seed {seed} "
                                     f"the same file {path}")
    for path in written:
        check_output_file(path, what)
    check_video_path(next(iter(written)), what)


# Config keys that say which episodes a file covers, not how they were driven: files that differ only
# in these can be resumed into and merged (every episode record names its planner, env and seed, and
# the summary is per planner and env).
_SCOPE_KEYS = frozenset({"planners", "env", "first_seed", "episodes", "shard", "merged_from"})
# What an absent key of a written config means: ``irpred drive`` writes "risk_overrides" only when
# --risk is given; a file without "harm_floor" predates the floor (none, on every env: a merge-v0 file of
# session 34 must not be resumed or merged into one driven with the merge floor). Any other key absent on
# one side is not compared: the file predates the option.
# A file without "checkpoint_sha256" predates the digest or ran no irpred-* planner: unknown, as None.
_ABSENT_MEANS: dict[str, Any] = {"risk_overrides": {}, "harm_floor": 0.0, "side_pass": False,
                                 "checkpoint_sha256": None}
# Settings that only some planners use, recorded as None by a run that had none of them (``harm_floor``
# of a run of the rule policies alone, ``checkpoint_sha256`` of one without an irpred-* planner): not
# compared with the other file's, whose value stands for the joined file (:func:`joined_config`). The
# harm floor is one value per file, so files of two environments share one only where their floors agree
# (an intersection-v0 and a merge-v0 file of the default floors do not: the joined config could not say
# which episodes drove with which).
_UNUSED_IS_NONE = frozenset({"harm_floor", "side_pass", "checkpoint_sha256"})


def settings_differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """``"key: old -> new"`` for every setting in which two result-file configs differ: the keys
    outside the scope of a run (planners, env, seeds, episodes, shard, merge sources), where both configs
    have them (``risk_overrides`` absent means none). Empty when the episodes of both were driven
    alike, so that one file may hold them all."""
    out = []
    for key in sorted((set(old) | set(new)) - _SCOPE_KEYS):
        if key in old and key in new:
            a, b = old[key], new[key]
        elif key in _ABSENT_MEANS:
            a, b = old.get(key, _ABSENT_MEANS[key]), new.get(key, _ABSENT_MEANS[key])
        else:
            continue
        if key in _UNUSED_IS_NONE and (a is None or b is None):
            continue
        if a != b:
            out.append(f"{key}: {json.dumps(a)} -> {json.dumps(b)}")
    return out


def joined_config(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """``new`` as the config of a file that also holds ``old``'s episodes (``settings_differences``
    empty): a setting ``new`` records as unused (None) keeps ``old``'s value, so that a run of the rule
    policies resumed into or merged with a lattice planners' file does not erase their harm floor, nor
    one without an irpred-* planner the checkpoint digest of a file that has one (it did before session
    37, and a checkpoint retrained at the same path was then taken for the same setting). A setting that
    ``new`` lacks counts as its absent meaning (``_ABSENT_MEANS``: None only for the digest)."""
    out = dict(new)
    for key in _UNUSED_IS_NONE:
        if out.get(key, _ABSENT_MEANS[key]) is None:
            kept = old.get(key, _ABSENT_MEANS[key])  # a file without the key drove with its absent meaning
            if kept is not None:
                out[key] = kept
    return out


def shard_seeds(seeds: Sequence[int], shard: tuple[int, int] | None) -> list[int]:
    """Every N-th seed starting at I (``shard = (I, N)``, 0 <= I < N)."""
    if shard is None:
        return list(seeds)
    i, n = shard
    return [s for k, s in enumerate(seeds) if k % n == i]


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def _bootstrap_mean(values: np.ndarray, seed: int = 0, reps: int = 2000) -> tuple[float, float]:
    if len(values) == 0:
        return (0.0, 0.0)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), size=(reps, len(values)))].mean(axis=1)
    return (float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5)))


def summarize(episodes: Iterable[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per ``planner/env`` key: the figures of the module docstring. The same episodes in any order
    give the same summary: each group is taken in seed order (the bootstrap draws index positions, so
    the table ``irpred drive --merge`` printed, of the shards' episodes one shard after another, had
    other harm intervals than its file's summary and than one run of all the seeds, session 33)."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for ep in episodes:
        groups.setdefault(f"{ep['planner']}/{ep['env']}", []).append(ep)
    out: dict[str, dict[str, Any]] = {}
    for key, group in sorted(groups.items()):
        eps = sorted(group, key=lambda e: int(e.get("seed", 0)))  # stable: records without one keep their order
        n = len(eps)
        crashes = sum(bool(e["crashed"]) for e in eps)
        harm = np.array([float(e["crash_harm"]) for e in eps])
        cycles = np.array([c for e in eps for c in e.get("cycle_ms", [])], dtype=np.float64)
        # null: no vehicle came within the TTC horizon all episode, an infinite TTC (leaving those, the
        # calmest, out pulled the median down: idm 0.47 s instead of 0.57 s on seeds 1000-1299); a
        # record without the field (older files) is unknown and left out
        ttc = np.array([math.inf if e["min_ttc"] is None else e["min_ttc"] for e in eps if "min_ttc" in e],
                       dtype=np.float64)
        lo, hi = wilson_interval(crashes, n)
        hlo, hhi = _bootstrap_mean(harm)
        timeouts = [e for e in eps if not e["crashed"] and not e["arrived"]]
        out[key] = {
            "planner": eps[0]["planner"], "env": eps[0]["env"], "episodes": n,
            "crash_rate": crashes / n, "crash_rate_ci95": [lo, hi],
            "crash_harm": float(harm.mean()), "crash_harm_ci95": [hlo, hhi],
            "harm_per_crash": float(harm[harm > 0].mean()) if (harm > 0).any() else 0.0,
            "arrival_rate": sum(bool(e["arrived"]) for e in eps) / n,
            "timeouts": len(timeouts),
            "timeouts_after_traffic_crash": (sum(1 for e in timeouts if e["traffic_crashes"] > 0)
                                             if all("traffic_crashes" in e for e in timeouts) else None),
            "mean_speed": float(np.mean([e["mean_speed"] for e in eps])),
            "mean_duration_s": float(np.mean([e["duration_s"] for e in eps])),
            "max_abs_jerk_median": float(np.median([e["max_abs_jerk"] for e in eps])),
            "min_ttc_median": float(np.median(ttc)) if len(ttc) and np.isfinite(np.median(ttc)) else None,
            "crash_kinds": {k: sum(1 for e in eps if e["crashed"] and (e.get("partner") or {}).get("kind") == k)
                            for k in ("rear-end", "front", "crossing", "head-on")},
            "cycle_ms_median": float(np.median(cycles)) if len(cycles) else None,
            "cycle_ms_p99": float(np.percentile(cycles, 99)) if len(cycles) else None,
        }
    return out


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value: the discordant pairs under H0 are Binomial(n, 1/2)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def paired_comparisons(episodes: Iterable[dict[str, Any]], reference: str = PAIRED_REFERENCE,
                       seed: int = 0, reps: int = 2000) -> list[dict[str, Any]]:
    """Every other planner against ``reference``, per env, on the seeds both ran. Per pair: the common
    episodes, crashes of each, the seeds only one of them crashed on, the exact McNemar p of that
    split, and the per-seed crash-harm difference (other minus reference) with a 95 % paired bootstrap
    interval. ``[]`` when ``reference`` did not run."""
    by: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for ep in episodes:
        by.setdefault((ep["planner"], ep["env"]), {})[int(ep["seed"])] = ep
    out: list[dict[str, Any]] = []
    for (planner, env), eps in sorted(by.items()):
        ref = by.get((reference, env))
        if planner == reference or ref is None:
            continue
        seeds = sorted(set(eps) & set(ref))
        if not seeds:
            continue
        a = np.array([bool(ref[s]["crashed"]) for s in seeds])
        b = np.array([bool(eps[s]["crashed"]) for s in seeds])
        only_ref, only_other = int((a & ~b).sum()), int((b & ~a).sum())
        diff = np.array([float(eps[s]["crash_harm"]) - float(ref[s]["crash_harm"]) for s in seeds])
        lo, hi = _bootstrap_mean(diff, seed=seed, reps=reps)
        out.append({"env": env, "reference": reference, "planner": planner, "episodes": len(seeds),
                    "reference_crashes": int(a.sum()), "planner_crashes": int(b.sum()),
                    "only_reference_crashed": only_ref, "only_planner_crashed": only_other,
                    "crash_p_mcnemar": mcnemar_p(only_ref, only_other),
                    "harm_difference": float(diff.mean()), "harm_difference_ci95": [lo, hi]})
    return out


def paired_table(paired: Sequence[dict[str, Any]]) -> str:
    """The paired comparisons as Markdown (empty when there are none)."""
    if not paired:
        return ""
    lines = ["| env | planner vs reference | common seeds | crashes (planner / reference) | seeds only one crashed "
             "on (planner / reference) | McNemar p | crash harm difference per episode (95 % paired CI) |",
             "|" + "---|" * 7]
    for r in paired:
        lo, hi = r["harm_difference_ci95"]
        lines.append(f"| {r['env']} | {r['planner']} vs {r['reference']} | {r['episodes']} | "
                     f"{r['planner_crashes']} / {r['reference_crashes']} | {r['only_planner_crashed']} / "
                     f"{r['only_reference_crashed']} | {r['crash_p_mcnemar']:.3g} | "
                     f"{r['harm_difference']:+.4f} ({lo:+.4f} to {hi:+.4f}) |")
    return "\n".join(lines) + "\n"


def write_results(path: Path, config: dict[str, Any], episodes: list[dict[str, Any]]) -> None:
    """Write the JSON atomically (a killed run never leaves a half-written file)."""
    episodes = sorted(episodes, key=lambda e: (e["planner"], e["env"], e["seed"]))
    data = {"config": config, "summary": summarize(episodes), "paired": paired_comparisons(episodes),
            "episodes": episodes}
    # flushed and fsynced before the rename (a power cut right after could leave an empty file
    # before session 37), its temporary file removed on failure
    atomic_write(path, lambda fh: fh.write(json.dumps(data, indent=1).encode()))


def _load(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not an irpred drive result file ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise ValueError(f"{path}: not an irpred drive result file (no 'episodes' list)")
    for i, ep in enumerate(data["episodes"]):
        _check_episode(ep, f"{path}: episodes[{i}]")
    return data


# The fields an episode record must have (the summary, the pairing and the merge read them); the
# others (partner, min_ttc, cycle_ms, families, traffic_crashes) may be missing or null.
_EPISODE_FIELDS: dict[str, tuple[type, ...]] = {
    "seed": (int,), "planner": (str,), "env": (str,), "crashed": (bool,), "arrived": (bool,),
    "crash_harm": (int, float), "duration_s": (int, float), "mean_speed": (int, float),
    "max_abs_jerk": (int, float)}


def _check_episode(ep: Any, where: str) -> None:
    """A record from a file: a malformed one failed later as a bare KeyError ("irpred drive: error:
    'planner'") or a TypeError, naming neither the file nor the record."""
    if not isinstance(ep, dict):
        raise ValueError(f"{where}: an episode record must be a JSON object, got {type(ep).__name__}")
    for name, types in _EPISODE_FIELDS.items():
        if name not in ep:
            raise ValueError(f"{where}: the episode record has no {name!r} (not an irpred drive result file)")
        value = ep[name]
        # bool is an int in Python: a seed or a number given as true/false is refused, a flag must be one
        if (bool not in types and isinstance(value, bool)) or not isinstance(value, types):
            raise ValueError(f"{where}: {name!r} must be {' or '.join(t.__name__ for t in types)}, "
                             f"got {value!r}")


def _outcome_fields(ep: dict[str, Any]) -> dict[str, Any]:
    """An episode record without its timings: the same episode driven twice by the same code on the
    same settings has the same outcome, speed, jerk, TTC and families, but not the same cycle times."""
    return {k: v for k, v in ep.items() if k != "cycle_ms"}


def _first_difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    for k in sorted(set(_outcome_fields(a)) | set(_outcome_fields(b))):
        if a.get(k) != b.get(k):
            return f"{k}: {a.get(k)!r} -> {b.get(k)!r}"
    return "none"


def merge_results(paths: Sequence[Path]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Join result files (shards); an episode (planner, env, seed) present twice is kept once, and
    refused (``ValueError``) where the two records differ in more than their cycle times. Files
    whose episodes were driven with other settings (:func:`settings_differences`) are refused with a
    ``ValueError`` naming both files and the settings: their episodes cannot share one config."""
    seen: dict[tuple[str, str, int], dict[str, Any]] = {}
    origin: dict[tuple[str, str, int], Path] = {}
    config: dict[str, Any] = {}
    first: Path | None = None
    for p in paths:
        data = _load(Path(p))
        if first is None:
            first, config = Path(p), data.get("config", {})
        else:
            differ = settings_differences(config, data.get("config", {}))
            if differ:
                raise ValueError(f"{p}: its episodes were driven with other settings than those of {first} "
                                 f"({'; '.join(differ)}): merge only files of one setting")
            config = joined_config(data.get("config", {}), config)
        for ep in data["episodes"]:
            key = (ep["planner"], ep["env"], int(ep["seed"]))
            if key in seen and _outcome_fields(seen[key]) != _outcome_fields(ep):
                raise ValueError(f"{p}: episode {key[0]} / {key[1]} / seed {key[2]} differs from the same "
                                 f"episode in {origin[key]} ({_first_difference(seen[key], ep)}): the files "
                                 "were driven by different code or data; merge only files of one run")
            seen[key], origin[key] = ep, Path(p)
    config = {**config, "merged_from": [str(p) for p in paths]}
    config.pop("shard", None)
    return config, list(seen.values())


@contextlib.contextmanager
def results_file_lock(out: Path | None) -> Iterator[None]:
    """Hold ``<out>.lock`` (an exclusive, non-blocking ``flock``) while a run reads and rewrites
    ``out``: a second run on the same file fails at once instead of overwriting the first one's
    episodes with its own. The lock ends with the process (a killed run leaves none behind); the file
    is removed when the run ends, and a lock that landed on a file just removed so is taken again on
    the one the path names. Where there is no ``fcntl`` (Windows) the file is not guarded."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - POSIX here
        yield
        return
    if out is None:
        yield
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    lock = out.with_name(out.name + ".lock")
    while True:
        handle = open(lock, "a")  # closed below on every path
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            raise ValueError(f"{out}: another process is writing it (it holds {lock}): give each process its "
                             "own results file (--shard I/N with one file per shard, then --merge)") from None
        # The holder before us removes the file when it ends: if we opened it just before that, our lock
        # is on a file no longer at the path, and a third run could lock a new one there. Only a lock on
        # the file the path names counts; else open again.
        try:
            held = os.fstat(handle.fileno()).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            held = False
        if held:
            break
        handle.close()
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)  # before the lock ends, so a waiting run's check above sees it gone
        handle.close()


def run_episodes(planners: Sequence[str], env_id: str, seeds: Sequence[int], *, out: Path | None = None,
                 config: dict[str, Any] | None = None, progress: bool = True, build: dict[str, Any] | None = None,
                 max_duration_s: float = 30.0, video: Path | None = None,
                 video_outcomes: Sequence[str] = OUTCOMES, trace: Path | None = None,
                 before_build: Callable[[str], None] | None = None,
                 on_video: Callable[[Path], None] | None = None) -> list[dict[str, Any]]:
    """Run every planner on every seed (resuming from ``out`` if it exists) and return the records.
    The file is rewritten after every episode, so an interrupted run continues where it stopped.
    An ``out`` written with other settings than ``config`` (:func:`settings_differences`) is refused
    with a ``ValueError`` before any episode runs: its episodes and the new ones would be summarised
    as one setting. ``trace``: append every episode's per-cycle decision records to this JSON Lines
    file when the episode ends (:mod:`irpred.planning.trace`; episodes resumed from ``out`` are not
    traced again). ``video``: record every episode that ends as one of ``video_outcomes``
    (:data:`OUTCOMES`) to this path (``.gif`` or ``.mp4``), its fields filled in per episode
    (:func:`video_path`: ``runs/{planner}_{seed}_{outcome}.mp4``); checked before any episode runs
    (:func:`check_video_template`); ``on_video(path)`` is called after each video is written.
    Episodes are recorded as they run (snapshots, cheap); only the kept ones are drawn; episodes
    resumed from ``out`` are not driven again, so they get no video.
    ``before_build(planner)`` is called before a planner is built, only for planners with an
    episode left to run.
    Only one run at a time may write ``out`` (``<out>.lock``; a second one raises ``ValueError``)."""
    if trace is not None:
        check_output_file(trace, "trace")
    if video is not None:  # before anything runs: a long episode should not end in an unwritable video
        check_video_template(video, planners, seeds, "video")
        bad = sorted(set(video_outcomes) - set(OUTCOMES))
        if bad or not video_outcomes:
            raise ValueError(f"video_outcomes: expected some of {', '.join(OUTCOMES)}, got {list(video_outcomes)}")
    with results_file_lock(out):
        return _run_episodes(planners, env_id, seeds, out=out, config=config, progress=progress, build=build,
                             max_duration_s=max_duration_s, video=video, video_outcomes=tuple(video_outcomes),
                             trace=trace, before_build=before_build, on_video=on_video)


def _run_episodes(planners: Sequence[str], env_id: str, seeds: Sequence[int], *, out: Path | None,
                  config: dict[str, Any] | None, progress: bool, build: dict[str, Any] | None,
                  max_duration_s: float, video: Path | None, video_outcomes: tuple[str, ...],
                  trace: Path | None, before_build: Callable[[str], None] | None,
                  on_video: Callable[[Path], None] | None) -> list[dict[str, Any]]:
    from tqdm import tqdm

    from irpred.planning.highway import DriveConfig, make_drive_env, run_episode
    from irpred.planning.registry import build_policy

    cfg = DriveConfig(env_id=env_id, max_duration_s=max_duration_s)
    done: dict[tuple[str, str, int], dict[str, Any]] = {}
    if out is not None and out.exists():
        data = _load(out)
        differ = [] if config is None else settings_differences(data.get("config", {}), config)
        # rewritten with the file's own config, or the run's joined with it
        config = data.get("config", {}) if config is None else joined_config(data.get("config", {}), config)
        if differ:
            raise ValueError(f"{out}: its episodes were driven with other settings ({'; '.join(differ)}): "
                             "resume it with the same settings, or write to another file")
        for ep in data["episodes"]:
            done[(ep["planner"], ep["env"], int(ep["seed"]))] = ep
        if "planners" in config:  # the file holds them all: its config says so
            config = {**config, "planners": list(dict.fromkeys(
                [*(ep["planner"] for ep in done.values()), *config["planners"]]))}
    records = list(done.values())
    todo = [(p, s) for p in planners for s in seeds if (p, env_id, int(s)) not in done]
    bar = tqdm(total=len(todo), desc=f"drive {env_id}", unit="episode", disable=not progress, dynamic_ncols=True)
    envs: dict[bool, Any] = {}
    policies: dict[str, Any] = {}
    for planner, seed in todo:
        policy = policies.get(planner)
        if policy is None:
            if before_build is not None:
                before_build(planner)
            policy = policies[planner] = build_policy(planner, cfg, **(build or {}))
        env = envs.get(policy.continuous)
        if env is None:
            env = envs[policy.continuous] = make_drive_env(cfg, continuous=policy.continuous)
        recorder = None
        if video is not None:
            from irpred.planning.render import EpisodeRecorder

            recorder = EpisodeRecorder()
        tracer = None
        if trace is not None:
            from irpred.planning.trace import EpisodeTracer

            tracer = EpisodeTracer(seed=int(seed), planner=planner, dt=cfg.dt)
        hooks = [h.on_step for h in (recorder, tracer) if h is not None]

        def on_step(env: Any, policy: Any, hooks: list[Any] = hooks) -> None:
            for hook in hooks:
                hook(env, policy)

        result = run_episode(env, policy, int(seed), planner_name=planner, drive_config=cfg,
                             on_step=on_step if hooks else None)
        outcome = episode_outcome(result.crashed, result.arrived)
        # the record first: a trace or video that cannot be written must not lose the episode
        records.append(result.to_json())
        if out is not None:
            write_results(out, config or {}, records)
        if tracer is not None and trace is not None:
            tracer.write(trace)
        if recorder is not None and video is not None and outcome in video_outcomes:
            path = video_path(video, planner=planner, env=env_id, seed=int(seed), outcome=outcome)
            recorder.write_video(path, title=f"{planner} on {env_id}, seed {seed} ({outcome})")
            if on_video is not None:
                on_video(path)
        n = sum(1 for r in records if r["planner"] == planner)
        crashes = sum(1 for r in records if r["planner"] == planner and r["crashed"])
        bar.set_postfix_str(f"{planner}: {crashes}/{n} crashed")
        bar.update(1)
    bar.close()
    if out is not None and not out.exists():
        # nothing to drive and no file to resume (a shard with no seed: `--shard 1/2` of one episode):
        # a file without episodes, so that `--merge` of every shard's file works (it printed "wrote
        # FILE" and wrote nothing before session 37)
        write_results(out, config or {}, records)
    return records


_ROWS = (("crash rate (95 % CI)", "crash"), ("crash harm / episode (95 % CI)", "harm"), ("arrived", "arrival_rate"),
         ("mean speed [m/s]", "mean_speed"), ("mean time [s]", "mean_duration_s"),
         ("max jerk, median [m/s^3]", "max_abs_jerk_median"), ("min TTC, median [s]", "min_ttc_median"),
         ("cycle median / p99 [ms]", "latency"))


def markdown_table(summary: dict[str, dict[str, Any]]) -> str:
    """One row per (planner, env)."""
    head = "| planner | env | episodes | crash rate (95 % CI) | crash harm / episode (95 % CI) | arrived | " \
           "mean speed [m/s] | mean time [s] | max jerk, median [m/s^3] | min TTC, median [s] | " \
           "cycle median / p99 [ms] |"
    from irpred.planning.highway import RULE_POLICIES

    lines = [head, "|" + "---|" * 11]
    for s in summary.values():
        lo, hi = s["crash_rate_ci95"]
        hlo, hhi = s["crash_harm_ci95"]
        lat = "—" if s["cycle_ms_median"] is None or s["planner"] in RULE_POLICIES else \
            f"{s['cycle_ms_median']:.0f} / {s['cycle_ms_p99']:.0f}"
        ttc = "—" if s["min_ttc_median"] is None else f"{s['min_ttc_median']:.2f}"
        # rates to three places, as the crash rate: 254 of 300 arrivals showed as 0.85, an 85 % target met
        lines.append(
            f"| {s['planner']} | {s['env']} | {s['episodes']} | {s['crash_rate']:.3f} ({lo:.2f}-{hi:.2f}) | "
            f"{s['crash_harm']:.4f} ({hlo:.4f}-{hhi:.4f}) | {s['arrival_rate']:.3f} | {s['mean_speed']:.2f} | "
            f"{s['mean_duration_s']:.1f} | {s['max_abs_jerk_median']:.1f} | {ttc} | {lat} |")
    return "\n".join(lines) + "\n"


def bar_plot(summary: dict[str, dict[str, Any]], out: Path) -> None:
    """Crash rate, crash harm, arrival and mean speed per planner (one group per env), with 95 % CIs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(summary.values())
    labels = [f"{r['planner']}\n{r['env'].replace('-v0', '')}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 4, figsize=(4.2 * 4, 4.2), dpi=100)
    panels = (("crash rate", "crash_rate", "crash_rate_ci95"), ("crash harm per episode", "crash_harm",
              "crash_harm_ci95"), ("arrival rate", "arrival_rate", None), ("mean speed [m/s]", "mean_speed", None))
    colors = plt.get_cmap("tab10")(np.arange(len(rows)) % 10)
    for ax, (title, key, ci) in zip(axes, panels, strict=True):
        vals = np.array([r[key] for r in rows])
        err = None
        if ci is not None:
            lo = np.array([r[ci][0] for r in rows])
            hi = np.array([r[ci][1] for r in rows])
            err = np.vstack([vals - lo, hi - vals])
        ax.bar(x, vals, yerr=err, color=colors, capsize=4)
        ax.set_xticks(x, labels, rotation=45, ha="right", fontsize=8)
        ax.set_title(title)
        ax.grid(axis="y", alpha=0.3)
    n = ", ".join(sorted({str(r["episodes"]) for r in rows}))
    fig.suptitle(f"closed loop in highway-env ({n} seeded episodes per bar; error bars: 95 % intervals)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
