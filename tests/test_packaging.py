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


def test_package_ships_py_typed_configs_and_the_reference_checkpoint() -> None:
    """What the wheel must carry: a missing file here would otherwise only make other tests skip."""
    from importlib.resources import files

    pkg = files("irpred")
    assert pkg.joinpath("py.typed").is_file()
    assert pkg.joinpath("_riskcore.pyi").is_file()
    for name in ("default.yaml", "reference.yaml", "smoke.yaml"):
        assert pkg.joinpath("configs", name).is_file(), name
    for name in ("model.safetensors", "model.json"):
        assert pkg.joinpath("checkpoints", "reference", name).is_file(), name
