"""Keep freed memory in the process during the planning loop (glibc's malloc).

Entry point: :func:`keep_freed_memory`.

A planning cycle allocates and frees the same few megabytes every 0.1 s: the candidates' states (1.8 MB
for the 1,000-candidate lattice), the (points, vertices) table of projecting IR-Pred's AV futures onto
the route, the scorer's inputs. glibc serves each block above its mmap threshold (128 KiB to start,
raised dynamically only after a free) with a fresh mapping and hands it back to the kernel on ``free``,
so a cycle page-faults those megabytes in again and again. On the 2-vCPU guest of our benchmarks the
faults were 1.9 of the 2.3 ms that the futures' projection took, and the build stage at 1,130
candidates took 9.5-10.0 ms median, 12.4-13.0 ms p99 with glibc's defaults against 6.3-7.1 and 8.4-9.0
ms with the settings below (``benches/bench_planning.py`` with and without ``--system-malloc``; README,
"Cycle latency"). The settings change where memory comes from, never a computed value.

The setting is process-wide, so the package never applies it on import: ``irpred drive``,
``irpred demo`` and the planning benchmark call it; a library user calls it once in the application
(or leaves glibc's defaults).
"""

from __future__ import annotations

import ctypes
import sys

__all__ = ["MAX_MMAP_THRESHOLD", "keep_freed_memory"]

# mallopt(3) parameters (glibc's malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

#: glibc's ceiling for the mmap threshold on 64-bit systems (``DEFAULT_MMAP_THRESHOLD_MAX``: 32 MiB);
#: above it ``mallopt`` refuses the setting.
MAX_MMAP_THRESHOLD = 32 << 20


def keep_freed_memory(mmap_threshold: int = MAX_MMAP_THRESHOLD, trim_threshold: int = 256 << 20) -> bool:
    """Serve blocks below ``mmap_threshold`` bytes from the heap and keep up to ``trim_threshold``
    bytes of freed heap instead of returning them to the kernel (glibc's ``mallopt``).

    Returns True when both settings took effect, False where the C library is not glibc (macOS,
    musl, Windows: nothing is changed). Raises ``ValueError`` for thresholds outside
    1 <= mmap_threshold <= :data:`MAX_MMAP_THRESHOLD` and 1 <= trim_threshold < 2**31."""
    for name, value, high in (("mmap_threshold", mmap_threshold, MAX_MMAP_THRESHOLD),
                              ("trim_threshold", trim_threshold, 2**31 - 1)):
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= high:
            raise ValueError(f"keep_freed_memory: {name} must be an integer in [1, {high}] bytes, got {value!r}")
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018 - glibc only: musl has mallopt as a no-op
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, mmap_threshold) == 1 and mallopt(_M_TRIM_THRESHOLD, trim_threshold) == 1)
