"""The hand-written stub of the extension matches the compiled module (mypy's stubtest)."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_extension_stub_matches_runtime() -> None:
    pytest.importorskip("mypy")
    out = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "irpred._riskcore"], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stdout + out.stderr


def test_package_ships_py_typed() -> None:
    from importlib.resources import files

    assert files("irpred").joinpath("py.typed").is_file()
