"""One way to write a file so that a crash or a kill never leaves it half-written.

:func:`atomic_write` writes through a temporary file in the destination's folder (a unique name, so
that two processes never share one), flushes and fsyncs it, then renames it into place; on any failure
the temporary file is removed and the destination is left as it was. :func:`replace_atomically` does
the same for writers that take a path (matplotlib's ``savefig``, video encoders). Torch-free, so that
the CLI's rule-planner runs and the closed-loop results writer need not import torch for it.
"""

from __future__ import annotations

import os
import secrets
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["atomic_write", "replace_atomically"]


def atomic_write(path: Path, write: Callable[[Any], None], *, binary: bool = True) -> None:
    """Write ``path`` through a temporary file in the same folder, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def replace_atomically(path: Path, write: Callable[[Path], Any]) -> None:
    """Call ``write(tmp)`` on a new file beside ``path`` (same suffix, for the encoders), then move
    it over ``path``: a failed or interrupted write leaves no partial file (and keeps an older
    one). The file is created by ``open``, so it gets the usual permissions (umask), not
    ``mkstemp``'s 0600."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        with open(tmp, "xb"):
            pass
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
