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


def test_session_39_top_level_type_checking_imports_are_explicit_re_exports() -> None:
    """Session 39: ``irpred/__init__.py`` imported its typed names for type checkers with plain imports, which
    mypy's ``no_implicit_reexport`` (part of ``--strict``) does not count as exports, and its ``__all__`` is
    built at run time, so a user's ``mypy --strict`` refused ``irpred.score_candidates(...)`` and ``from
    irpred import RiskConfig`` ("Module "irpred" does not explicitly export attribute"). Each must be
    ``from M import X as X`` and a public name the module resolves at run time."""
    import ast
    import importlib
    from importlib.resources import files

    # the top level and the subpackages that export their names lazily (irpred.evaluation and
    # irpred.training had the same plain imports: the review's follow-up)
    for package in ("irpred", "irpred.evaluation", "irpred.training"):
        module = importlib.import_module(package)
        tree = ast.parse(files(package).joinpath("__init__.py").read_text())
        block = next(node for node in tree.body
                     if isinstance(node, ast.If) and ast.unparse(node.test) == "TYPE_CHECKING")
        names = [alias for node in block.body if isinstance(node, ast.ImportFrom) for alias in node.names]
        assert names and all(isinstance(node, ast.ImportFrom) for node in block.body)
        for alias in names:
            assert alias.asname == alias.name, f"{package}.{alias.name}: write it 'import {alias.name} as {alias.name}'"
            assert alias.name in module.__all__ and getattr(module, alias.name) is not None
        if package != "irpred":  # the top level imports its error classes and tables eagerly
            assert sorted(alias.name for alias in names) == sorted(module.__all__), package
