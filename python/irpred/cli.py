"""The ``irpred`` command line.

Each concern registers its own sub-command: a module listed in ``_COMMAND_MODULES`` exposes
``register(subparsers)``, which adds a parser whose ``func`` attribute takes the parsed namespace and
returns an exit code. Exit codes: 0 success, 1 failure of the work itself, 2 bad usage or bad input
(argparse's convention), 130 interrupted, 141 the reader of stdout went away (``irpred ... | head``,
as a tool killed by SIGPIPE). An error is one line on stderr, never a traceback unless ``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# One module per sub-command family, imported only to register its parser (cheap: heavy imports live
# inside the command functions).
_COMMAND_MODULES: tuple[str, ...] = (
    "irpred.demo.cli",
    "irpred.data.cli",
    "irpred.training.cli",
    "irpred.planning.cli",
    "irpred.report.cli",
)


class UsageError(Exception):
    """Bad arguments or bad input that argparse could not catch; reported with exit code 2."""


# Exceptions that mean "the input or the arguments are wrong" (exit 2); any other one is a failure of
# the work (exit 1). The package's input errors (RiskInputError, SceneError, CheckpointError, ...) are
# ValueErrors.
_USAGE_ERRORS: tuple[type[BaseException], ...] = (UsageError, ValueError, TypeError, FileNotFoundError)

EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a tool killed by a closed pipe


def build_parser() -> argparse.ArgumentParser:
    from irpred import __version__

    parser = argparse.ArgumentParser(
        prog="irpred",
        description="Intention-based, risk-aware trajectory prediction with a Rust ethical-risk core.",
    )
    parser.add_argument("--version", action="version", version=f"irpred {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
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


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so the interpreter's final flush does not fail on the closed pipe."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows up here, inside the handler, not at interpreter exit
        return code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except Exception as exc:
        if args.debug:
            raise
        message = str(exc) or type(exc).__name__
        print(f"irpred {args.command}: error: {message}", file=sys.stderr)
        return 2 if isinstance(exc, _USAGE_ERRORS) else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
