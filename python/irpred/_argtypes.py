"""Argument types shared by the ``irpred`` subcommands (one definition of each rule)."""

from __future__ import annotations

import argparse

__all__ = ["non_negative_int", "positive_float", "positive_int"]


def _int(value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid int value: {value!r}") from None


def positive_int(value: str) -> int:
    """An integer >= 1 (counts, periods, thread numbers): argparse reports a bad value as a usage
    error, exit code 2, before any work starts."""
    count = _int(value)
    if count < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {count}")
    return count


def non_negative_int(value: str) -> int:
    """An integer >= 0 (where 0 means none or all, as the option says)."""
    count = _int(value)
    if count < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {count}")
    return count


def positive_float(value: str) -> float:
    """A finite number > 0 (durations, in the unit the option names)."""
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number: {value!r}") from None
    if not 0 < number < float("inf"):
        raise argparse.ArgumentTypeError(f"must be > 0 and finite, got {value}")
    return number
