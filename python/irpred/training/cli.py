"""``irpred train`` and ``irpred evaluate``.

    irpred train --config reference --out runs/ref            # packaged config by name, or a YAML path
    irpred train --config default --data my_cache --epochs 3  # your own cache, fewer epochs
    irpred train --config my.yaml --out runs/x --resume       # continue an interrupted run exactly
    irpred train --config default --checkpoint-every 200      # also checkpoint every 200 steps
    torchrun --nproc_per_node 2 -m irpred train --config ...  # DistributedDataParallel (gloo on CPU)
    irpred evaluate --checkpoint runs/ref --split test        # a table: IR-Pred vs constant velocity
    irpred evaluate --checkpoint reference --json m.json      # the table, and the metrics as JSON
    irpred calibrate --checkpoint runs/ref/best.safetensors --out runs/ref/calibrated.safetensors
    irpred calibrate --checkpoint runs/ref --out cal.safetensors --data my_cache   # fit on another cache
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

from irpred._argtypes import output_text, positive_int

__all__ = ["format_metrics_table", "register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("train", help="train IR-Pred (staged; checkpoints, metrics.csv, --resume)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True,
                   help="YAML config file, or a packaged config name (default, reference, smoke)")
    p.add_argument("--out", type=output_text, default="runs/irpred", help="output folder (default: runs/irpred)")
    p.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help="train on this scene cache (irpred data generate/convert) instead of the config's data.path")
    p.add_argument("--epochs", type=positive_int, default=None, metavar="N",
                   help="train N epochs (overrides train.epochs)")
    p.add_argument("--checkpoint-every", type=positive_int, default=None, metavar="STEPS",
                   help="also write last.safetensors every STEPS optimiser steps inside an epoch (resumable "
                   "exactly with --resume; one process only)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.safetensors")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_train)

    e = subparsers.add_parser("evaluate", help="metrics of a checkpoint and of constant velocity on a split (a table)")
    e.add_argument("--checkpoint", required=True,
                   help="a .safetensors checkpoint, a run folder, or 'reference' (the shipped one)")
    e.add_argument("--split", default="test", choices=("train", "val", "test"),
                   help="split to evaluate (default: test)")
    e.add_argument("--config", default=None,
                   help="take the data section from this config instead of the checkpoint's")
    e.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help="evaluate on this scene cache instead of the data.path of the checkpoint (or --config)")
    e.add_argument("--max-samples", type=int, default=None, metavar="N",
                   help="evaluate at most N evenly spaced samples of the split (0 = the whole split; "
                   "default: the checkpoint's data.max_eval_samples, on the train split data.max_samples)")
    e.add_argument("--json", type=output_text, default=None, metavar="FILE",
                   help="also write the metrics to this JSON file ('-': print JSON instead of the table)")
    e.add_argument("--no-progress", action="store_true", help="no progress bars")
    e.set_defaults(func=_evaluate)

    c = subparsers.add_parser("calibrate", help="fit the per-type, per-speed, per-step sigma scale on the "
                              "validation split and write a calibrated checkpoint")
    c.add_argument("--checkpoint", required=True, help="a .safetensors checkpoint or a run folder")
    c.add_argument("--out", type=output_text, required=True, help="the calibrated checkpoint (.safetensors)")
    c.add_argument("--split", default="val", choices=("train", "val"), help="split to fit on (default val)")
    c.add_argument("--data", type=Path, default=None, metavar="DIR",
                   help="fit on this scene cache instead of the checkpoint's data.path")
    c.add_argument("--min-points", type=int, default=300, help="points a cell needs for its own fit (default 300)")
    c.add_argument("--no-progress", action="store_true", help="no progress bars")
    c.set_defaults(func=_calibrate)


def _with_data_dir(config: Any, data: Path | None) -> Any:
    """``config`` reading the scene cache at ``data`` (when given); a missing cache is a usage error."""
    from irpred.cli import UsageError

    if data is not None:
        if "," in str(data):  # it was split into two missing caches ("--data my: no scene cache there")
            raise UsageError(f"--data {data}: a path with a comma cannot be used (data.path lists caches "
                             "separated by commas); rename or link the folder")
        config = dataclasses.replace(config, data=dataclasses.replace(config.data, source="cache", path=str(data)))
    # data.path may list several caches separated by commas (the three-environment benchmark)
    missing = [p for p in str(config.data.path).split(",") if not (Path(p) / "index.json").is_file()]
    if config.data.source == "cache" and missing:
        where = "--data" if data is not None else "data.path"
        raise UsageError(f"{where} {missing[0]}: no scene cache there (no index.json; relative paths are "
                         f"taken from the current folder {Path.cwd()}); build one with `irpred data generate` "
                         "and pass it with --data DIR")
    return config


def _check_folder(path: Path, what: str) -> None:
    """``path`` can be a folder (no parent of it is a file), a usage error naming ``what`` otherwise."""
    from irpred._argtypes import check_output_folder
    from irpred.cli import UsageError

    try:
        check_output_folder(path, what)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _train(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.model.config import ConfigError, load_config
    from irpred.training.checkpoint import CheckpointError
    from irpred.training.trainer import summary_json, train

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if args.epochs is not None:
        try:
            config = dataclasses.replace(config, train=dataclasses.replace(config.train, epochs=args.epochs))
        except ConfigError as exc:
            raise UsageError(f"--epochs: {exc}") from None
    config = _with_data_dir(config, args.data)
    if Path(args.out).exists() and not Path(args.out).is_dir():  # "[Errno 17] File exists: 'X'" before
        raise UsageError(f"--out {args.out}: is a file, not a folder for the run")
    _check_folder(Path(args.out), "--out")  # a parent that is a file: "[Errno 20] Not a directory" before
    try:
        result = train(config, Path(args.out), resume=args.resume, progress=not args.no_progress,
                       checkpoint_every=args.checkpoint_every or 0)
    except (CheckpointError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    import os

    if os.environ.get("RANK", "0") == "0":
        print(summary_json(result))
    return 0


def _number(value: float) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4f}"


def _count(value: float | None) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{int(value):d}"


def format_metrics_table(result: dict[str, dict[str, float]], split: str) -> str:
    """The metrics of ``evaluate_checkpoint`` as an aligned text table: one row per metric."""
    ours, base = result["irpred"], result["constant_velocity"]
    names = list(ours) + [k for k in base if k not in ours]
    width = max(len(n) for n in names)
    count = int(result.get("samples", {}).get("count", 0))
    # which way each metric is better (the caption said "lower" of the recalls and the collision rate too)
    lines = [f"{split} split, {count} samples (errors: lower is better; *_acc, *_recall_*, joint_best_share: "
             "higher; cal_*: ideal 0.393 / 0.865; collision_rate, accel_median_pred: near *_true; *_cm_*, "
             "num_agents: counts)",
             f"{'metric':<{width}}  {'IR-Pred':>10}  {'const. vel.':>11}", "-" * (width + 25)]
    for name in names:
        if name == "num_agents" or "_cm_" in name:  # counts (agents, confusion-matrix cells), not rates
            lines.append(f"{name:<{width}}  {_count(ours.get(name)):>10}  {_count(base.get(name)):>11}")
        else:
            lines.append(f"{name:<{width}}  {_number(ours.get(name, float('nan'))):>10}  "
                         f"{_number(base.get(name, float('nan'))):>11}")
    return "\n".join(lines)


def _check_json_out(out: Path) -> None:
    """``evaluate --json FILE`` can be written, checked before the evaluation: a folder failed after it
    ("[Errno 21] Is a directory", exit 1), and a checkpoint (its .safetensors, or the .json config beside
    it, the one being evaluated included) was overwritten without a word (session 33)."""
    from irpred.cli import UsageError

    if out.is_dir():
        raise UsageError(f"--json {out}: is a folder, not a file")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"--json {out}: {parent} is a file, not a folder")
            break
    if out.suffix == ".safetensors" or (out.suffix == ".json" and out.with_suffix(".safetensors").is_file()):
        raise UsageError(f"--json {out}: would overwrite a checkpoint ({out.with_suffix('.safetensors').name} "
                         "and its .json config); write the metrics to another file")
    from irpred._argtypes import check_output_file

    try:  # an unwritable place failed after the evaluation before session 39 (exit 1)
        check_output_file(out, "--json")
    except ValueError as err:
        raise UsageError(str(err)) from None


def _check_json_not_in_cache(out: Path, config: Any) -> None:
    """``evaluate --json`` is no file of a scene cache it reads: ``--data DIR --json DIR/index.json``
    replaced the cache's index with the metrics (the cache could no longer be read: build it again), and a
    shard's name its shard (session 39)."""
    from irpred._argtypes import file_identity
    from irpred.cli import UsageError
    from irpred.data.cache import INDEX_FILE

    if config.data.source != "cache" or not (out.name == INDEX_FILE or out.name.startswith("shard_")):
        return
    for root in str(config.data.path).split(","):
        if Path(root).is_dir() and file_identity(out.parent) == file_identity(root):
            raise UsageError(f"--json {out}: would overwrite a file of the scene cache {root} being evaluated; "
                             "write the metrics to another file")


def _evaluate(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.model.config import ExperimentConfig, load_config
    from irpred.training.checkpoint import CheckpointError, load_checkpoint
    from irpred.training.trainer import evaluate_checkpoint

    if args.checkpoint == "reference":  # the checkpoint shipped in the package
        from irpred.predictor import reference_checkpoint_path

        args.checkpoint = str(reference_checkpoint_path() / "model.safetensors")
    if args.max_samples is not None and args.max_samples < 0:
        raise UsageError(f"--max-samples: must be >= 0 (got {args.max_samples})")
    if args.json and args.json != "-":
        _check_json_out(Path(args.json))
    try:
        base = load_checkpoint(args.checkpoint).config
        config = base
        if args.config:
            data = load_config(args.config).data
            config = ExperimentConfig(model=base.model, loss=base.loss, train=base.train, data=data)
        if args.max_samples is not None:
            # the train split is capped by data.max_samples, the others by data.max_eval_samples: set both,
            # or `--split train --max-samples N` read the whole capped training split (session 37)
            config = dataclasses.replace(config, data=dataclasses.replace(
                config.data, max_eval_samples=args.max_samples, max_samples=args.max_samples))
        config = _with_data_dir(config, args.data)
        if args.json and args.json != "-":
            _check_json_not_in_cache(Path(args.json), config)
        result = evaluate_checkpoint(args.checkpoint, split=args.split, config=config,
                                     progress=not args.no_progress)
    except CheckpointError as exc:
        raise UsageError(str(exc)) from None
    text = json.dumps(result, indent=2, sort_keys=True)
    if args.json == "-":
        sys.stdout.write(text + "\n")
        return 0
    if args.json:
        from irpred.training.checkpoint import atomic_write

        atomic_write(Path(args.json), lambda fh: fh.write((text + "\n").encode()))
    sys.stdout.write(format_metrics_table(result, args.split) + "\n")
    if args.json:
        print(f"wrote {args.json}")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.training.calibrate import calibrate_checkpoint
    from irpred.training.checkpoint import CheckpointError, load_checkpoint

    if not str(args.out).endswith(".safetensors"):
        raise UsageError(f"--out must end in .safetensors, got {args.out}")
    out = Path(args.out)
    if out.is_dir():  # it ran the whole fit, then failed renaming its temporary file onto the folder
        raise UsageError(f"--out {out}: is a folder, not a file")
    from irpred._argtypes import check_output_file

    try:  # a parent that is a file: "[Errno 17] File exists" after loading the checkpoint before session 37
        check_output_file(out, "--out")
    except ValueError as err:
        raise UsageError(str(err)) from None
    source = Path(args.checkpoint)
    if out.exists() and source.exists() and out.resolve() == source.resolve():
        # the calibrated copy has no optimiser state: a run's last.safetensors overwritten by it could no
        # longer be resumed (session 32)
        raise UsageError(f"--out {out}: is the checkpoint being calibrated; write the copy to another file")
    if out.name in ("last.safetensors", "best.safetensors") and (out.parent / "metrics.csv").is_file():
        raise UsageError(f"--out {out}: would replace a training run's {out.name}; write the copy elsewhere")
    if args.min_points < 1:
        raise UsageError(f"--min-points must be >= 1, got {args.min_points}")
    try:
        # a missing cache (the checkpoint's relative data.path read from another folder, or --data) is a
        # usage error naming --data, as in train / evaluate, before the model is built
        _with_data_dir(load_checkpoint(args.checkpoint).config, args.data)
        summary = calibrate_checkpoint(args.checkpoint, args.out, split=args.split, min_points=args.min_points,
                                       progress=not args.no_progress, data=args.data)
    except CheckpointError as exc:
        raise UsageError(str(exc)) from None
    sys.stdout.write(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return 0
