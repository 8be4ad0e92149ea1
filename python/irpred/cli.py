"""The ``irpred`` command line.

Each concern registers its own sub-command: a module listed in ``_COMMAND_MODULES`` exposes
``register(subparsers)``, which adds a parser whose ``func`` attribute takes the parsed namespace and
returns an exit code. Exit codes: 0 success, 1 failure of the work itself, 2 bad usage or bad input
(argparse's convention), 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# One module per sub-command family, imported only to register its parser (cheap: heavy imports live
# inside the command functions).
_COMMAND_MODULES: tuple[str, ...] = (
    "irpred.demo",
    "irpred.data.cli",
    "irpred.training.cli",
    "irpred.planning.cli",
)


class UsageError(Exception):
    """Bad arguments or bad input that argparse could not catch; reported with exit code 2."""


def build_parser() -> argparse.ArgumentParser:
    from irpred import __version__

    parser = argparse.ArgumentParser(
        prog="irpred",
        description="Intention-based, risk-aware trajectory prediction with a Rust ethical-risk core.",
    )
    parser.add_argument("--version", action="version", version=f"irpred {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that family is not part of this build yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"irpred {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"irpred {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
