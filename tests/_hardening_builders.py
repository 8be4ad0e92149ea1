"""Shard builders for tests/test_data_hardening.py (importable by worker processes of a child)."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any


def sleepy_shard(items: Sequence[Any], shard_index: int, pid_dir: str) -> tuple[list[Any], dict[str, Any]]:
    """Note this worker's pid, then work "forever" (a minute)."""
    Path(pid_dir, f"{os.getpid()}.pid").write_text(str(os.getpid()))
    time.sleep(60)
    return [], {}
