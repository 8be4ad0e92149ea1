"""``irpred train`` and ``irpred evaluate``.

    irpred train --config reference --out runs/ref            # packaged config by name, or a YAML path
    irpred train --config my.yaml --out runs/x --resume       # continue an interrupted run exactly
    torchrun --nproc_per_node 2 -m irpred train --config ...  # DistributedDataParallel (gloo on CPU)
    irpred evaluate --checkpoint runs/ref --split test        # IR-Pred vs constant velocity
    irpred calibrate --checkpoint runs/ref/best.safetensors --out runs/ref/calibrated.safetensors
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = subparsers.add_parser("train", help="train IR-Pred (staged; checkpoints, metrics.csv, --resume)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True,
                   help="YAML config file, or a packaged config name (default, reference, smoke)")
    p.add_argument("--out", default="runs/irpred", help="output folder (default: runs/irpred)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.safetensors")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_train)

    e = subparsers.add_parser("evaluate", help="metrics of a checkpoint and of constant velocity on a split")
    e.add_argument("--checkpoint", required=True, help="a .safetensors checkpoint, a run folder, or 'reference' (the shipped one)")
    e.add_argument("--split", default="test", choices=("train", "val", "test"))
    e.add_argument("--config", default=None,
                   help="take the data section from this config instead of the checkpoint's")
    e.add_argument("--max-samples", type=int, default=None, metavar="N",
                   help="evaluate at most N evenly spaced samples of the split (0 = the whole split; "
                   "default: the checkpoint's data.max_eval_samples)")
    e.add_argument("--json", default=None, help="also write the metrics to this JSON file")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=_evaluate)

    c = subparsers.add_parser("calibrate", help="fit the per-type, per-speed, per-step sigma scale on the "
                              "validation split and write a calibrated checkpoint")
    c.add_argument("--checkpoint", required=True, help="a .safetensors checkpoint or a run folder")
    c.add_argument("--out", required=True, help="the calibrated checkpoint (.safetensors)")
    c.add_argument("--split", default="val", choices=("train", "val"), help="split to fit on (default val)")
    c.add_argument("--min-points", type=int, default=300, help="points a cell needs for its own fit")
    c.add_argument("--no-progress", action="store_true")
    c.set_defaults(func=_calibrate)


def _train(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.model.config import ConfigError, load_config
    from irpred.training.checkpoint import CheckpointError
    from irpred.training.trainer import summary_json, train

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    try:
        result = train(config, Path(args.out), resume=args.resume, progress=not args.no_progress)
    except (CheckpointError, FileExistsError) as exc:
        raise UsageError(str(exc)) from None
    import os

    if os.environ.get("RANK", "0") == "0":
        print(summary_json(result))
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.model.config import ExperimentConfig, load_config
    from irpred.training.checkpoint import CheckpointError, load_checkpoint
    from irpred.training.trainer import evaluate_checkpoint

    if args.checkpoint == "reference":  # the checkpoint shipped in the package
        from irpred.predictor import reference_checkpoint_path

        args.checkpoint = str(reference_checkpoint_path() / "model.safetensors")
    try:
        config = None
        if args.config:
            data = load_config(args.config).data
            base = load_checkpoint(args.checkpoint).config
            config = ExperimentConfig(model=base.model, loss=base.loss, train=base.train, data=data)
        if args.max_samples is not None:
            if args.max_samples < 0:
                raise UsageError(f"--max-samples: must be >= 0 (got {args.max_samples})")
            base_config = config if config is not None else load_checkpoint(args.checkpoint).config
            config = dataclasses.replace(
                base_config, data=dataclasses.replace(base_config.data, max_eval_samples=args.max_samples)
            )
        result = evaluate_checkpoint(args.checkpoint, split=args.split, config=config,
                                     progress=not args.no_progress)
    except CheckpointError as exc:
        raise UsageError(str(exc)) from None
    text = json.dumps(result, indent=2, sort_keys=True)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    sys.stdout.write(text + "\n")
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.training.calibrate import calibrate_checkpoint
    from irpred.training.checkpoint import CheckpointError

    if not str(args.out).endswith(".safetensors"):
        raise UsageError(f"--out must end in .safetensors, got {args.out}")
    if args.min_points < 1:
        raise UsageError(f"--min-points must be >= 1, got {args.min_points}")
    try:
        summary = calibrate_checkpoint(args.checkpoint, args.out, split=args.split, min_points=args.min_points,
                                       progress=not args.no_progress)
    except CheckpointError as exc:
        raise UsageError(str(exc)) from None
    sys.stdout.write(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return 0
