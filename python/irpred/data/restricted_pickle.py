"""A pickle loader for DeepAccident calib files that admits only plain data.

Unpickling runs code named by the file, so an arbitrary ``.pkl`` is a program. Calib files hold a dict
of 4x4 / 3x3 float matrices; this loader resolves only the NumPy globals needed to rebuild float arrays
and numeric scalars, refuses every other global, and then checks that the result is made of dicts,
lists, tuples, strings (as keys), numbers and float arrays alone.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np
from numpy._core import multiarray as _multiarray
from numpy._core import numeric as _numeric

_NUMERIC_KINDS = frozenset("fiub")  # dtypes allowed while rebuilding; arrays must end up float ("f")


class RestrictedPickleError(ValueError):
    """The pickle names a forbidden global, holds a forbidden value, or is truncated/corrupt."""


def _checked_dtype(spec: Any, align: bool = False, copy: bool = False) -> np.dtype[Any]:
    dtype = np.dtype(spec, align, copy)
    if dtype.kind not in _NUMERIC_KINDS or dtype.fields is not None or dtype.subdtype is not None:
        raise RestrictedPickleError(f"dtype {dtype!r} is not a plain numeric dtype")
    return dtype


def _latin1_bytes(text: Any, encoding: str = "utf-8") -> bytes:
    # pickle protocols 0-2 store an array's raw bytes as _codecs.encode(text, "latin1")
    if not isinstance(text, str) or encoding != "latin1":
        raise RestrictedPickleError("refuses _codecs.encode other than (str, 'latin1')")
    return text.encode("latin1")


def _frombuffer(buffer: Any, dtype: Any, shape: Any, order: str) -> np.ndarray:
    # pickle protocol 5 rebuilds arrays from a raw buffer
    # a private NumPy function, not in its type stubs (hence getattr)
    return getattr(_numeric, "_frombuffer")(buffer, _checked_dtype(dtype), shape, order)  # noqa: B009


class _Unpickler(pickle.Unpickler):
    _ALLOWED: dict[tuple[str, str], Any] = {
        ("numpy.core.multiarray", "_reconstruct"): _multiarray._reconstruct,
        ("numpy._core.multiarray", "_reconstruct"): _multiarray._reconstruct,
        ("numpy.core.multiarray", "scalar"): _multiarray.scalar,
        ("numpy._core.multiarray", "scalar"): _multiarray.scalar,
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): _checked_dtype,
        ("_codecs", "encode"): _latin1_bytes,
        ("numpy.core.numeric", "_frombuffer"): _frombuffer,
        ("numpy._core.numeric", "_frombuffer"): _frombuffer,
    }

    def find_class(self, module: str, name: str) -> Any:
        try:
            return self._ALLOWED[(module, name)]
        except KeyError:
            raise RestrictedPickleError(
                f"refuses global {module}.{name}: only dicts, lists, numbers and float arrays are allowed") from None

    def persistent_load(self, pid: Any) -> Any:
        raise RestrictedPickleError("refuses persistent ids")


# Calib files nest two or three levels; anything far deeper is an attack on the checker (a list
# nested 200k deep once blew Python's recursion limit here).
MAX_DEPTH = 32
# ... and as many values in all: lists that share their children (x = [x, x], nested) unpickle from a few
# hundred bytes into 2^depth values to walk (about an hour at the depth allowed, session 32); a calib
# file holds a few dozen.
MAX_VALUES = 100_000


def _check_value(value: Any, where: str) -> None:
    """Walk the unpickled value (iteratively: depth is data, not call stack) and refuse what is not
    plain data."""
    stack: list[tuple[Any, str, int]] = [(value, where, 0)]
    visited = 0
    while stack:
        item, path, depth = stack.pop()
        visited += 1
        if visited > MAX_VALUES:
            raise RestrictedPickleError(f"{where}: more than {MAX_VALUES} values (shared or repeated containers?)")
        if isinstance(item, (dict, list, tuple)) and depth >= MAX_DEPTH:
            raise RestrictedPickleError(f"{where}: containers nested deeper than {MAX_DEPTH} levels")
        if isinstance(item, dict):
            for key, child in item.items():
                if not isinstance(key, (str, int)):
                    raise RestrictedPickleError(f"{path}: dict key {key!r} is not a string or integer")
                stack.append((child, f"{path}[{key!r}]", depth + 1))
        elif isinstance(item, (list, tuple)):
            stack.extend((child, f"{path}[{i}]", depth + 1) for i, child in enumerate(item))
        elif isinstance(item, np.ndarray):
            if item.dtype.kind != "f":
                raise RestrictedPickleError(f"{path}: array of dtype {item.dtype} (only float arrays are allowed)")
        elif isinstance(item, (bool, int, float, np.number, np.bool_)) or item is None:
            continue
        else:
            raise RestrictedPickleError(f"{path}: value of type {type(item).__name__} is not allowed")


def loads(data: bytes, source: str = "<bytes>") -> Any:
    """Unpickle ``data`` under the restrictions above; errors name ``source``."""
    try:
        value = _Unpickler(io.BytesIO(data)).load()
    except RestrictedPickleError as exc:
        raise RestrictedPickleError(f"{source}: {exc}") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError, MemoryError,
            RecursionError) as exc:
        raise RestrictedPickleError(f"{source}: truncated or corrupt pickle ({type(exc).__name__}: {exc})") from None
    _check_value(value, source)
    return value


def load(path: str | Path) -> Any:
    """Unpickle the file at ``path`` under the restrictions above."""
    path = Path(path)
    return loads(path.read_bytes(), source=str(path))
