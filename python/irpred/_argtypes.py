"""Argument types shared by the ``irpred`` subcommands (one definition of each rule)."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

__all__ = ["check_output_file", "check_output_folder", "file_identity", "non_negative_int", "output_path",
           "output_text", "positive_float", "positive_int", "thread_count"]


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


def thread_count(value: str) -> int:
    """A thread-pool size: an integer in [1, MAX_NUM_THREADS] (the risk core's limit, 256), so that
    ``--threads 1000`` is refused before any work instead of at the first scoring call."""
    from irpred._riskcore import MAX_NUM_THREADS

    count = positive_int(value)
    if count > MAX_NUM_THREADS:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_NUM_THREADS} (the risk core's limit), got {count}")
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


def output_text(value: str) -> str:
    """A path to write, as text: not empty. "" is the current folder, so ``--out "$DIR"`` with DIR unset
    built a cache or wrote a report there, and ``evaluate --json ""`` wrote nothing (session 39)."""
    if not value.strip():
        raise argparse.ArgumentTypeError("empty path (an unset shell variable?)")
    return value


def output_path(value: str) -> Path:
    """A path to write (:func:`output_text`) as a :class:`~pathlib.Path`."""
    return Path(output_text(value))


def _file_in_the_way(path: Path) -> Path | None:
    """The nearest existing parent of ``path`` when it is a file, not a folder (else None)."""
    for parent in path.parents:
        if parent.exists():
            return None if parent.is_dir() else parent
    return None


def _check_can_create(path: Path, what: str) -> None:
    """A file can be created in the nearest existing folder of ``path`` (``path`` itself when it is a
    folder), which is where ``path`` and any missing folders above it would be made: tried with a
    nameless temporary file, so that root, read-only mounts and pseudo file systems all answer as
    the real write will. Unwritable places (``--out-dir /proc/x``, a read-only mount, a folder without
    write permission) failed after the work before session 39, as a bare "[Errno 2] No such file or
    directory" (exit 2) or "[Errno 13] Permission denied" (exit 1); ``drive --compare ... --out-dir``
    without ``--json`` lost every episode driven."""
    folder = path if path.is_dir() else next((p for p in path.parents if p.exists()), Path("."))
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ValueError(f"{what}: {path}: cannot write in {folder} ({exc.strerror or exc})") from None


def check_output_file(path: str | Path, what: str) -> None:
    """``path`` can be written as a file: not an existing folder, no parent is a file, and a file can
    be created where it goes (:func:`_check_can_create`). Raises
    ``ValueError`` naming ``what`` (the option), checked before the work: a destination under a file
    failed with a bare "[Errno 20] Not a directory" or "[Errno 17] File exists" (exit 1), often after
    all the work (session 37)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what}: {path} is a folder, not a file")
    blocker = _file_in_the_way(path)
    if blocker is not None:
        raise ValueError(f"{what}: {path}: {blocker} is a file, not a folder")
    _check_can_create(path, what)


def check_output_folder(path: str | Path, what: str) -> None:
    """``path`` can be (or already is) a folder: not an existing file, no parent is a file, and files
    can be created in it (or where it would be made). Raises ``ValueError`` naming ``what`` (the
    option), as :func:`check_output_file`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what}: {path} is a file, not a folder")
    blocker = _file_in_the_way(path)
    if blocker is not None:
        raise ValueError(f"{what}: {path}: {blocker} is a file, not a folder")
    _check_can_create(path, what)


def file_identity(path: str | Path) -> tuple[object, ...]:
    """Two paths with one identity name one file: an existing file by its device and inode (hard and
    symbolic links alike), one still to be written by its resolved path (``..`` and links resolved)."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return ("path", str(path.resolve()))
    return ("inode", st.st_dev, st.st_ino)
