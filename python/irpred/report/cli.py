"""``irpred report``: the seed paper's Tables I-III (and more) for every model, from one command.

Trains the rows that are missing under one budget (resumable: run it again after an interruption),
evaluates every model on each environment's test split (and on held-out episodes with --heldout),
and writes OUT/tables.md, OUT/results.json and OUT/plots/*.png.

Models (--models, comma-separated; default all): reference (the shipped checkpoint), irpred (ablation
D: the full model), ablation-A (no interaction), ablation-B (no intention), ablation-C (no risk
stage), ablation-rel (absolute instead of relative encoding), dipp, s-lstm, sgan, sgan-p, pishgu, cv,
ca, ctrv.

The budget (the same for every trained row) comes from --budget FILE (YAML keys epochs,
train_samples, val_samples, test_samples, risk_epochs, seed) and the flags below, flags last.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from irpred._argtypes import non_negative_int, output_path, positive_int

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("report", help="train and evaluate every model: the paper's Tables I-III, plots",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, required=True, metavar="DIR",
                   help="a benchmark folder (one scene cache per environment) or one scene cache")
    p.add_argument("--out", type=output_path, required=True, metavar="DIR", help="report folder (reports/NAME)")
    p.add_argument("--models", default=None, help="comma-separated rows (default: all)")
    p.add_argument("--heldout", type=Path, default=None, metavar="DIR",
                   help="also evaluate on these caches (episodes generated with another seed)")
    p.add_argument("--config", default=None,
                   help="base experiment config of every trained row (default: the packaged 'reference')")
    p.add_argument("--budget", type=Path, default=None, metavar="FILE",
                   help="YAML, JSON or TOML file of budget keys (the flags below override it)")
    # the budget flags' defaults: the --budget file's, else irpred.report.rows.Budget's (stated below; a
    # test ties them to Budget, which imports torch and so is not imported to build the parser)
    p.add_argument("--epochs", type=positive_int, default=None, metavar="N",
                   help="training epochs of every trained row (default: the budget file's, else 3)")
    p.add_argument("--train-samples", type=positive_int, default=None, metavar="N",
                   help="training samples per environment (default: the budget file's, else 1500)")
    p.add_argument("--val-samples", type=positive_int, default=None, metavar="N",
                   help="validation samples per environment (default: the budget file's, else 300)")
    p.add_argument("--test-samples", type=non_negative_int, default=None, metavar="N",
                   help="test samples per environment, 0 = whole test split (default: the budget file's, else 0)")
    p.add_argument("--risk-epochs", type=non_negative_int, default=None, metavar="N",
                   help="the full model's last epochs in the risk stage (default: the budget file's, else 1)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the trained rows and of the bootstrap (default: the budget file's, else 42)")
    p.add_argument("--jobs", type=positive_int, default=1,
                   help="rows trained side by side (one thread each; default: %(default)s)")
    p.add_argument("--bootstrap", type=positive_int, default=1000,
                   help="bootstrap resamples of the CIs (default: %(default)s)")
    p.add_argument("--examples", type=non_negative_int, default=6,
                   help="example scenes drawn (0: none; default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_report)


def _report(args: argparse.Namespace) -> int:
    from irpred.cli import UsageError
    from irpred.config_files import ConfigFileError, read_config_file
    from irpred.model.config import load_config
    from irpred.report.run import budget_from, run_report

    values: dict[str, Any] = {}
    if args.budget is not None:
        if not args.budget.is_file():
            raise UsageError(f"--budget {args.budget}: no such file")
        try:
            loaded = read_config_file(args.budget)
        except ConfigFileError as exc:
            raise UsageError(f"--budget {exc}") from None
        if not isinstance(loaded, dict):
            raise UsageError(f"--budget {args.budget}: must be a mapping of budget keys")
        values.update(loaded)
    for key in ("epochs", "train_samples", "val_samples", "test_samples", "risk_epochs", "seed"):
        if getattr(args, key) is not None:
            values[key] = getattr(args, key)
    if args.out.exists() and not args.out.is_dir():  # "[Errno 17] File exists" (exit 1) before
        raise UsageError(f"--out {args.out}: is a file, not a folder for the report")
    budget = budget_from(values)
    models = None if args.models is None else [m.strip() for m in args.models.split(",") if m.strip()]
    base = load_config(args.config) if args.config else None
    result = run_report(args.data, args.out, models=models, budget=budget, base_config=base, heldout=args.heldout,
                        jobs=args.jobs, bootstrap=args.bootstrap, examples=args.examples,
                        progress=not args.no_progress)
    print(result.tables)
    return 0
