"""The scorer's input errors raised from Python, with the attributes the core's errors carry.

The extension's errors (:class:`irpred.RiskInputError` and its subclasses) carry ``arg`` (the argument's
name), ``index`` (a tuple, empty for the whole argument) and ``rule`` (what was broken) besides their
message ``"arg[index]: rule"``; :func:`input_error` builds the same for the checks made in Python, so
that a program can read any of them alike.
"""

from __future__ import annotations

import re
from typing import TypeVar

E = TypeVar("E", bound=Exception)


def input_error(cls: type[E], arg: str | tuple[str, int], rule: str) -> E:
    """``cls("arg: rule")`` (or ``"arg[i]: rule"`` for ``arg = (name, i)``) with ``arg``, ``index`` and
    ``rule`` set as on the core's errors."""
    name, index = (arg, ()) if isinstance(arg, str) else (arg[0], (arg[1],))
    where = f"{name}[{', '.join(map(str, index))}]" if index else name
    exc = cls(f"{where}: {rule}")
    # the extension's classes accept attributes; plain Python ones do too
    exc.arg = name  # type: ignore[attr-defined]
    exc.index = index  # type: ignore[attr-defined]
    exc.rule = rule  # type: ignore[attr-defined]
    return exc


# "arg: rule", "arg[i, j]: rule" or "config.field: rule" (the core's message forms)
_WHERE = re.compile(r"^(?P<arg>[A-Za-z_][\w., ]*?)(?:\[(?P<index>[\d, ]+)\])?: (?P<rule>.*)$", re.S)


def named_error(cls: type[E], message: str) -> E:
    """``cls(message)`` with ``arg``, ``index`` and ``rule`` read from a message in the core's form
    (``"arg[i, j]: rule"``; ``"config.field: ..."`` names the field): for checks whose messages are
    already written that way (the torch twin's, whose errors carried none of the three before session 38)."""
    exc = cls(message)
    found = _WHERE.match(message)
    index: tuple[int, ...]
    if found is None:
        arg, index, rule = "", (), message
    else:
        arg, rule = found["arg"], found["rule"]
        index = tuple(int(v) for v in found["index"].split(",")) if found["index"] else ()
    exc.arg = arg.removeprefix("config.")  # type: ignore[attr-defined]
    exc.index = index  # type: ignore[attr-defined]
    exc.rule = rule  # type: ignore[attr-defined]
    return exc
