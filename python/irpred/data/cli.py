"""``irpred data ...``: generate the highway benchmark, convert DeepAccident, print stats, verify, draw a scene.

Heavy imports (highway-env, torch, matplotlib) happen inside the command functions, so ``irpred --help``
stays fast.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from irpred._argtypes import check_output_file, check_output_folder, non_negative_int, output_path, positive_int
from irpred.data.config import SceneConfig


def _scene_config(args: argparse.Namespace) -> SceneConfig:
    return SceneConfig.load(args.config) if args.config else SceneConfig()


def _check_out(path: Path, *, folder: bool) -> None:
    """``--out`` can be written (a folder, or a file for ``show``), checked before any work: under a file
    it failed with a bare "[Errno 20] Not a directory" (exit 1; session 37)."""
    from irpred.cli import UsageError

    if folder and path.is_file():
        return  # the cache builders refuse it themselves, in their own words ("not a folder for the cache")
    try:
        (check_output_folder if folder else check_output_file)(path, "--out")
    except ValueError as exc:
        raise UsageError(str(exc)) from None


# The HighwayConfig fields `data generate highway` sets from its options, by option
_HIGHWAY_OPTIONS = {"env_id": "--env", "seed": "--seed", "spawn_probability": "--spawn-probability",
                    "policy_mix": "--policy-mix"}


def _cmd_generate_highway(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.data.config import ConfigError
    from irpred.data.generate import generate_highway
    from irpred.data.highway import HighwayConfig, parse_policy_mix

    if args.spawn_probability is not None and args.env != "intersection-v0":
        # only intersection-v0 spawns traffic: the value was ignored without a word (and recorded in the
        # cache's index as if it had been used) before session 39
        raise UsageError(f"--spawn-probability has no effect with --env {args.env} (only intersection-v0 "
                         "spawns traffic)")
    _check_out(args.out, folder=True)
    kwargs: dict[str, object] = {"env_id": args.env, "seed": args.seed}
    if args.policy_mix:
        kwargs["policy_mix"] = parse_policy_mix(args.policy_mix)
    if args.spawn_probability is not None:
        kwargs["spawn_probability"] = args.spawn_probability
    try:
        hcfg = HighwayConfig(**kwargs)  # type: ignore[arg-type]
    except ConfigError as exc:  # "HighwayConfig.spawn_probability must ..." named no option before session 39
        message = str(exc)
        for field, option in _HIGHWAY_OPTIONS.items():
            message = message.replace(f"HighwayConfig.{field}", option)
        raise UsageError(message) from None
    index = generate_highway(args.out, args.episodes, hcfg, _scene_config(args),
                             workers=args.workers, episodes_per_shard=args.episodes_per_shard,
                             progress=not args.quiet)
    print(f"{args.out}: {index['num_samples']} samples in {len(index['shards'])} shards "
          f"({index['last_run_wall_seconds']:.0f} s this run, {args.workers} worker(s))")
    return 0


def _cmd_convert_deepaccident(args: argparse.Namespace) -> int:
    from irpred.data.convert import convert_deepaccident

    _check_out(args.out, folder=True)
    index = convert_deepaccident(args.root, args.out, _scene_config(args), workers=args.workers,
                                 scenarios_per_shard=args.scenarios_per_shard, velocity=args.velocity,
                                 split_source=args.split_source, skip_bad=args.skip_bad, seed=args.seed,
                                 progress=not args.quiet)
    print(f"{args.out}: {index['num_samples']} samples in {len(index['shards'])} shards")
    if index["skipped"]:
        print(f"skipped {len(index['skipped'])} scenario(s):", file=sys.stderr)
        for item in index["skipped"]:
            print(f"  {item['scenario']}: {item['error']}", file=sys.stderr)
    return 0


def _cmd_stats(args: argparse.Namespace) -> int:
    from irpred.data.stats import balance_targets_met, compute_stats, format_stats

    stats = compute_stats(args.dir, verify=args.verify)
    print(json.dumps(stats, indent=1, sort_keys=True) if args.json else format_stats(stats))
    if args.check_targets and not balance_targets_met(stats):
        print("class-balance targets NOT met (accident >= 15 %, each lateral class >= 15 %)", file=sys.stderr)
        return 1
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from irpred.data.cache import read_index, verify_cache

    problems = verify_cache(args.dir)
    shards = len(read_index(args.dir)["plan"]["shards"])
    if problems:
        for line in problems:
            print(line, file=sys.stderr)
        print(f"{args.dir}: {len(problems)} problem(s) in {shards} shards; rerun the command that built it "
              "(it rebuilds exactly the damaged shards; where index.json itself was edited, that command "
              "refuses the folder: build into a new one)", file=sys.stderr)
        return 1
    print(f"{args.dir}: all {shards} shards match their SHA-256 digests")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.data.dataset import SceneDataset
    from irpred.data.plot import plot_scene
    from irpred.demo.cli import check_image_path

    _check_out(args.out, folder=False)
    check_image_path(args.out)  # the suffix too, before the work (and the picture is drawn to a file beside it)
    dataset = SceneDataset(args.dir, split=args.split)
    if not 0 <= args.index < len(dataset):
        raise UsageError(f"--index {args.index} is out of range: {args.dir} has {len(dataset)} scenes"
                         f"{' in split ' + args.split if args.split else ''}")
    scene = dataset[args.index]
    prediction = None
    if args.checkpoint is not None:
        from irpred.predictor import Predictor

        prediction = Predictor.from_checkpoint(args.checkpoint).predict(scene)[0]
    from irpred._atomic import replace_atomically

    # beside it, then moved over it: a Ctrl-C mid-write left a truncated picture before session 39
    replace_atomically(args.out, lambda tmp: plot_scene(
        scene, tmp, prediction=prediction, prediction_label="" if args.checkpoint is None else str(args.checkpoint)))
    print(args.out)
    return 0


def _cmd_generate_benchmark(args: argparse.Namespace) -> int:
    from irpred.data.generate import BENCHMARK_EPISODES, MAX_EPISODES, generate_benchmark

    limit = MAX_EPISODES / max(BENCHMARK_EPISODES.values())
    if not 0 < args.scale <= limit:  # written so that NaN fails
        raise ValueError(f"--scale must be > 0 and <= {limit:g} (at most {MAX_EPISODES:,} episodes per "
                         f"environment), got {args.scale}")
    _check_out(args.out, folder=True)

    indexes = generate_benchmark(args.out, _scene_config(args), seed=args.seed, scale=args.scale,
                                 workers=args.workers, progress=not args.quiet)
    for env, index in indexes.items():
        print(f"{args.out}/{env}: {index['num_samples']} samples in {len(index['shards'])} shards "
              f"({index['last_run_wall_seconds']:.0f} s this run, {index['build_seconds_total']:.0f} s of worker time)")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    data = subparsers.add_parser("data", help="scene datasets: generate, convert, stats, verify, show",
                                 description="Build and inspect scene caches (the format of irpred.scene).")
    sub = data.add_subparsers(dest="data_command", metavar="ACTION")
    sub.required = True
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--config", type=Path, help="scene config (.yaml/.toml/.json; keys of irpred.data.config."
                        "SceneConfig, optionally under a 'scene' table)")
    common.add_argument("--workers", type=positive_int, default=max(1, min(4, os.cpu_count() or 1)),
                        help="worker processes (default: min(4, CPUs))")
    common.add_argument("--quiet", action="store_true", help="no progress bar")

    gen = sub.add_parser("generate", help="simulate a benchmark into a cache")
    gen_sub = gen.add_subparsers(dest="generator", metavar="SOURCE")
    gen_sub.required = True
    hw = gen_sub.add_parser("highway", parents=[common], help="highway-env episodes (intersection-v0 by default)",
                            description="Simulate highway-env episodes at 10 Hz into a resumable scene cache. "
                            "Running the same command again finishes an interrupted run.")
    hw.add_argument("--episodes", type=int, required=True, help="number of episodes")
    hw.add_argument("--out", type=output_path, required=True, help="output cache folder")
    hw.add_argument("--env", default="intersection-v0", choices=("intersection-v0", "roundabout-v0", "merge-v0"),
                    help="highway-env environment (default: %(default)s)")
    hw.add_argument("--seed", type=int, default=0,
                    help="base seed (episode e uses seed (seed, e); default: %(default)s)")
    hw.add_argument("--policy-mix",
                    help="AV policy weights, default 'yield=0.35,aggressive=0.15,idle=0.15,random=0.35'")
    hw.add_argument("--spawn-probability", type=float, help="traffic density of intersection-v0 (default 0.8)")
    hw.add_argument("--episodes-per-shard", type=int, default=10,
                    help="episodes per shard file of the cache (default: %(default)s)")
    hw.set_defaults(func=_cmd_generate_highway)
    bm = gen_sub.add_parser("benchmark", parents=[common],
                            help="the built-in benchmark: intersection-v0, roundabout-v0 and merge-v0",
                            description="One resumable cache per environment under --out (episode counts in "
                            "irpred.data.generate.BENCHMARK_EPISODES, times --scale).")
    bm.add_argument("--out", type=output_path, required=True, help="output folder (one cache per environment)")
    bm.add_argument("--seed", type=non_negative_int, default=0,
                    help="base seed (another seed gives held-out episodes; default: %(default)s)")
    bm.add_argument("--scale", type=float, default=1.0, help="multiplies every episode count (default 1)")
    bm.set_defaults(func=_cmd_generate_benchmark)

    conv = sub.add_parser("convert", help="convert a dataset into a cache")
    conv_sub = conv.add_subparsers(dest="converter", metavar="SOURCE")
    conv_sub.required = True
    da = conv_sub.add_parser("deepaccident", parents=[common], help="DeepAccident (labels, calib, meta, splits)",
                             description="Convert a DeepAccident root (<root>/<scenario_type>/...) into a cache.")
    da.add_argument("root", type=Path, help="DeepAccident data root")
    da.add_argument("--out", type=output_path, required=True, help="output cache folder")
    da.add_argument("--skip-bad", action="store_true", help="skip malformed scenarios and list them")
    da.add_argument("--velocity", choices=("undo_quirk", "backward_difference"), default="undo_quirk",
                    help="undo the label velocity rotation, or recompute velocities from positions "
                         "(default: %(default)s)")
    da.add_argument("--split-source", choices=("auto", "files", "hash"), default="auto",
                    help="official split files, or the project's 0.7/0.15/0.15 by scenario (twins together; "
                         "default: %(default)s)")
    da.add_argument("--seed", type=int, default=0, help="seed of the hash split (default: %(default)s)")
    da.add_argument("--scenarios-per-shard", type=int, default=4,
                    help="scenarios per shard file of the cache (default: %(default)s)")
    da.set_defaults(func=_cmd_convert_deepaccident)

    st = sub.add_parser("stats", help="class balance per split", description="Counts of normal/accident samples, "
                        "intentions and agent types, per split.")
    st.add_argument("dir", type=Path, help="cache folder")
    st.add_argument("--json", action="store_true", help="machine-readable output")
    st.add_argument("--check-targets", action="store_true",
                    help="exit 1 unless accident samples and each lateral class are >= 15 %%")
    st.add_argument("--verify", action="store_true", help="first check every shard's SHA-256 digest")
    st.set_defaults(func=_cmd_stats)

    ver = sub.add_parser("verify", help="check every shard against its SHA-256 digest",
                         description="Check every shard of a cache against the SHA-256 digest written with it; "
                         "exit 1 and name each damaged file if any.")
    ver.add_argument("dir", type=Path, help="cache folder")
    ver.set_defaults(func=_cmd_verify)

    show = sub.add_parser("show", help="draw one scene", description="Draw a scene: map, histories, futures, "
                          "agent types and intention labels.")
    show.add_argument("dir", type=Path, help="cache folder")
    show.add_argument("--index", type=int, required=True, help="scene index (within --split if given)")
    show.add_argument("--split", choices=("train", "val", "test"),
                      help="count --index within this split (default: every scene of the cache)")
    show.add_argument("--out", type=output_path, required=True, help="image file (.png, .pdf, .svg)")
    show.add_argument("--checkpoint", help="also draw this model's prediction (a checkpoint, a run folder or "
                                           "'reference'): each mode and the top mode's 2-sigma ellipses")
    show.set_defaults(func=_cmd_show)
