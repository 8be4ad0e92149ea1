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
from pathlib import Path
from typing import Any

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

# The option of a sub-command that reads its other options from a file (add_options_file).
OPTIONS_FILE = "--config"


def add_options_file(parser: argparse.ArgumentParser) -> None:
    """Give a sub-command ``--config FILE``: a YAML, JSON or TOML mapping of its own long options
    (``cv-hedge: 0.2`` or ``cv_hedge: 0.2``; flags as true / false, lists as lists, repeatable
    options as lists or, for KEY=VALUE options, a mapping), read as if they came first on the command
    line, so that the command line overrides the file. :func:`main` applies it."""
    parser.add_argument(OPTIONS_FILE, dest="options_file", type=Path, default=None, metavar="FILE",
                        help="YAML, JSON or TOML file of this command's options (keys: the long option names; "
                             "the command line overrides it)")
    parser.set_defaults(command_parser=parser)


def _option_token(opt: str, value: Any) -> str:
    if isinstance(value, (list, tuple)):
        # only scalars: str() of a nested list expanded every YAML alias in it (a 1 kB file ran out of
        # memory) and "[[idm, yield]]" named the planners "['idm'" and "'yield']" (session 32)
        if any(isinstance(v, (list, tuple, dict)) for v in value):
            raise UsageError(f"{opt}: expected a list of values, got a nested list or mapping")
        return f"{opt}={','.join(str(v) for v in value)}"
    if isinstance(value, dict):
        raise UsageError(f"{opt}: expected a value or a list of values, got a mapping")
    return f"{opt}={value}"


def options_file_argv(path: Path, parser: argparse.ArgumentParser) -> list[str]:
    """The command-line tokens the options file ``path`` stands for (:func:`add_options_file`).
    Raises :class:`UsageError` naming the file and the key for an unreadable file, an unknown option
    or a value of the wrong kind; argparse then checks the values themselves."""
    from irpred.config_files import ConfigFileError, read_config_file

    where = f"{OPTIONS_FILE} {path}"
    try:
        data = read_config_file(path)
    except ConfigFileError as exc:
        raise UsageError(f"{OPTIONS_FILE} {exc}") from None
    if not isinstance(data, dict):
        raise UsageError(f"{where}: expected a mapping of option names to values, got {type(data).__name__}")
    actions = {s: a for s, a in parser._option_string_actions.items()  # argparse has no public map of them
               if s.startswith("--") and s not in ("--help", OPTIONS_FILE)
               and not (isinstance(a, argparse.BooleanOptionalAction) and s.startswith("--no-"))}
    argv: list[str] = []
    keys: dict[str, Any] = {}  # dest -> the key that set it
    for key, value in data.items():
        opt = "--" + str(key).replace("_", "-")
        action = actions.get(opt)
        if action is None:
            raise UsageError(f"{where}: unknown option {key!r}; known: {', '.join(o[2:] for o in sorted(actions))}")
        # one option under two spellings (max-duration and max_duration, video and its alias gif): the
        # last one was used without a word before session 39
        other = keys.setdefault(action.dest, key)
        if other != key:
            raise UsageError(f"{where}: {other!r} and {key!r} both set {action.option_strings[0]}: give one")
        if value is None:
            continue  # the option's default
        if isinstance(action, (argparse._StoreTrueAction, argparse.BooleanOptionalAction)):
            if not isinstance(value, bool):
                raise UsageError(f"{where}: {key} is a flag: expected true or false, got {value!r}")
            if isinstance(action, argparse.BooleanOptionalAction):  # --flag / --no-flag
                argv.append(opt if value else "--no-" + opt[2:])
            else:
                argv += [opt] if value else []
        elif isinstance(action, argparse._AppendAction):  # repeatable
            items = [f"{k}={v}" for k, v in value.items()] if isinstance(value, dict) else \
                value if isinstance(value, list) else [value]
            argv += [_option_token(opt, str(v).lower() if isinstance(v, bool) else v) for v in items]
        elif action.nargs in ("+", "*"):
            argv += [opt, *(str(v) for v in (value if isinstance(value, list) else [value]))]
        elif isinstance(value, bool):
            choices = set(action.choices or ())
            if not {"on", "off"} <= choices:
                raise UsageError(f"{where}: {key}: expected a value, got {value!r}")
            argv.append(_option_token(opt, "on" if value else "off"))  # YAML reads on / off as booleans
        elif isinstance(value, dict):
            raise UsageError(f"{where}: {key}: expected a value or a list, got a mapping")
        else:
            argv.append(_option_token(opt, value))
    return argv


def _apply_options_file(args: argparse.Namespace, argv: list[str]) -> argparse.Namespace:
    """Parse the command again with its options file's tokens before its own (the command line wins)."""
    parser: argparse.ArgumentParser = args.command_parser
    path: Path = args.options_file
    file_argv = options_file_argv(path, parser)

    def fail(message: str) -> Any:  # the file's own values: say where they came from
        raise UsageError(f"{OPTIONS_FILE} {path}: {message}")

    parser.error = fail  # type: ignore[method-assign]
    try:
        from_file = parser.parse_args(file_argv)
    finally:
        del parser.error
    command_argv = argv[argv.index(args.command) + 1:]
    merged = parser.parse_args(file_argv + command_argv)
    merged.command, merged.debug = args.command, args.debug
    # what the file set that the command line did not (args holds the command line alone): a value the
    # command checks after parsing is then reported as the file's (from_options_file, option_error)
    merged.options_file_values = {dest: getattr(from_file, dest) for dest, value in vars(merged).items()
                                  if dest not in ("command", "debug") and getattr(args, dest, None) != value}
    return merged


def from_options_file(args: argparse.Namespace, dest: str) -> bool:
    """Whether the value of ``dest`` in ``args`` came from the command's ``--config FILE`` (not from its
    default or the command line)."""
    return dest in getattr(args, "options_file_values", {})


def option_error(args: argparse.Namespace, dests: str | Sequence[str], message: str) -> UsageError:
    """A :class:`UsageError` for a value a command checks after parsing: ``message`` (which names the
    option), after ``--config FILE: `` when the value of (one of) ``dests`` came from that file, as
    argparse's own errors of the file's values read (the README: a bad key or value exits 2 naming the
    file; "--cv-hedge must lie in [0, 1)" of a file's `cv-hedge: 1.5` named none before session 37)."""
    names = [dests] if isinstance(dests, str) else list(dests)
    if any(from_options_file(args, d) for d in names):
        return UsageError(f"{OPTIONS_FILE} {args.options_file}: {message}")
    return UsageError(message)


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
    tokens = list(sys.argv[1:] if argv is None else argv)
    try:
        # building the parser imports every command family (about 0.5 s): a Ctrl-C in it was a
        # traceback and exit 1 before session 39
        parser = build_parser()
        args = parser.parse_args(tokens)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    try:
        if getattr(args, "options_file", None) is not None:
            args = _apply_options_file(args, tokens)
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
