"""Regression tests of issue 11 on the command line and the package surface, named after the failures."""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import irpred
from irpred.cli import main

PACKAGE_ROOT = str(Path(irpred.__file__).resolve().parents[1])


def _run(*argv: str, **kwargs: object) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": PACKAGE_ROOT}
    return subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env, timeout=300,
                          **kwargs)  # type: ignore[call-overload]


# ----------------------------------------------------------------------- row 6: torch only where needed


def test_help_does_not_import_torch() -> None:
    code = ("import sys\nfrom irpred.cli import build_parser\nbuild_parser().format_help()\n"
            "print(sorted(m for m in ('torch', 'gymnasium', 'highway_env', 'matplotlib', 'scipy') "
            "if m in sys.modules))")
    out = _run("-c", code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_static_demo_does_not_import_torch(tmp_path: Path) -> None:
    code = ("import sys\nfrom irpred.cli import main\n"
            f"assert main(['demo', '--static', '--out', {str(tmp_path / 'd.png')!r}]) == 0\n"
            "print('torch' in sys.modules, 'gymnasium' in sys.modules)")
    out = _run("-c", code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1] == "False False"


# ----------------------------------------------------------------------- row 7: demo --config errors


@pytest.mark.parametrize(("name", "content", "expected"), [
    ("risk.yaml", "w_care: [1, 2\nharm_model: x\n", r"risk\.yaml: not valid YAML: .*\(line 2, column \d+\)"),
    ("risk.toml", "w_care = \n", r"risk\.toml: not valid TOML: Invalid value \(at line 1"),
    ("risk.toml", "risk = 3\n", r"risk\.toml: the 'risk' section must be a mapping"),
    ("risk.yaml", "w_sefety: 1\n", r"risk\.yaml: config: unknown field\(s\) \['w_sefety'\]"),
])
def test_malformed_demo_config_is_one_line_naming_the_file(tmp_path: Path, name: str, content: str, expected: str,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / name
    path.write_text(content)
    assert main(["demo", "--static", "--config", str(path), "--out", str(tmp_path / "d.png")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err
    import re

    assert re.search(expected, err), err


# ----------------------------------------------------------------------- row 12: every error exported


def _error_classes() -> dict[str, type[BaseException]]:
    """Every exception class defined in the package (module path -> class)."""
    found: dict[str, type[BaseException]] = {}
    modules = [importlib.import_module("irpred._riskcore")]
    for info in pkgutil.walk_packages(irpred.__path__, "irpred."):
        if info.name.endswith("__main__"):
            continue
        modules.append(importlib.import_module(info.name))
    for module in modules:
        for _, value in inspect.getmembers(module, inspect.isclass):
            if issubclass(value, BaseException) and value.__module__.startswith("irpred"):
                found[f"{value.__module__}.{value.__qualname__}"] = value
    return found


def test_every_error_class_is_exported_at_the_top_level() -> None:
    for name in ("ShapeError", "RiskTypeError", "CheckpointError"):  # the README names these
        assert issubclass(getattr(irpred, name), Exception)
    exported = {id(getattr(irpred, name)) for name in irpred.__all__ if name[0].isupper()}
    # UsageError is the CLI's internal signal for exit code 2, not an error the library raises
    missing = sorted(name for name, cls in _error_classes().items()
                     if id(cls) not in exported and name != "irpred.cli.UsageError")
    assert not missing, f"not exported at the top level: {missing}"


# ----------------------------------------------------------------------- row 13: closed pipe


def test_stats_json_into_a_closed_pipe_exits_quietly(small_highway_cache: Path) -> None:
    env = {**os.environ, "PYTHONPATH": PACKAGE_ROOT}
    proc = subprocess.Popen([sys.executable, "-m", "irpred", "data", "stats", str(small_highway_cache), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the first byte (`| head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "BrokenPipeError" not in err, err


def test_debug_shows_the_traceback_that_is_hidden_otherwise(tmp_path: Path) -> None:
    quiet = _run("-m", "irpred", "data", "stats", str(tmp_path))
    assert quiet.returncode == 2 and "Traceback" not in quiet.stderr
    assert len(quiet.stderr.strip().splitlines()) == 1, quiet.stderr
    loud = _run("-m", "irpred", "--debug", "data", "stats", str(tmp_path))
    assert loud.returncode == 1 and "Traceback" in loud.stderr


# ----------------------------------------------------------------------- row 19: the demo picture


def test_demo_picture_axes_hold_every_agent_including_the_crossing_car() -> None:
    from irpred.demo.cli import scene_limits
    from irpred.demo.scenes import junction_scene

    scene = junction_scene()
    (x0, x1), (y0, y1) = scene_limits(scene)
    tracks = scene.agent_means.reshape(-1, 2)
    assert (tracks[:, 0] > x0).all() and (tracks[:, 0] < x1).all()
    assert (tracks[:, 1] > y0).all() and (tracks[:, 1] < y1).all()
    crossing = scene.agent_names.index("crossing car")
    half_length = scene.agent_sizes[crossing, 0] / 2
    assert y0 < scene.agent_means[crossing, 0, 0, 1] - half_length  # its box, not only its centre


def test_an_out_folder_that_is_a_file_is_a_usage_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): "[Errno 17] File exists: 'X'", naming no option (report: exit 1)
    from irpred.cli import main

    taken = tmp_path / "taken"
    taken.write_text("x")
    for argv in (["train", "--config", "smoke", "--out", str(taken)],
                 ["report", "--data", str(tmp_path), "--out", str(taken)]):
        assert main(argv) == 2
        assert f"--out {taken}: is a file" in capsys.readouterr().err
    assert taken.read_text() == "x"


def test_config_values_that_would_fail_deep_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): a nested list in an options file was expanded by str() (a 1 kB file of
    # YAML aliases ran out of memory); 10**29 counts failed inside torch or itertools; a --data path
    # with a comma was split into two missing caches; `data generate --out FILE` was "[Errno 17]"
    from irpred.cli import main
    from irpred.data.config import SceneConfig, SceneConfigError
    from irpred.model.config import ExperimentConfigError, TrainConfig

    opts = tmp_path / "o.yaml"
    opts.write_text("compare: [[idm, yield]]\n")
    assert main(["drive", "--config", str(opts)]) == 2
    assert "compare: expected a list of values, got a nested list" in capsys.readouterr().err
    with pytest.raises(ExperimentConfigError, match="train.batch_size must be a positive integer <= 2147483647"):
        TrainConfig(batch_size=10**29)
    with pytest.raises(SceneConfigError, match=r"SceneConfig.history_steps must be an integer in \[1, 100000\]"):
        SceneConfig(history_steps=10**29)
    (tmp_path / "my,cache").mkdir()
    assert main(["train", "--config", "smoke", "--data", str(tmp_path / "my,cache"), "--out", str(tmp_path / "r")]) == 2
    assert "a path with a comma cannot be used" in capsys.readouterr().err
    (tmp_path / "afile").write_text("x")
    assert main(["data", "generate", "highway", "--episodes", "1", "--out", str(tmp_path / "afile")]) == 2
    assert "is a file, not a folder for the cache" in capsys.readouterr().err


def test_calibrate_does_not_overwrite_its_input_or_a_runs_checkpoint(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 32): --out equal to --checkpoint replaced a run's last.safetensors by a copy
    # without optimiser state (the run could not be resumed); --out a folder failed after the whole fit
    from irpred.cli import main

    run = tmp_path / "run"
    run.mkdir()
    (run / "last.safetensors").write_bytes(b"weights")
    (run / "metrics.csv").write_text("epoch\n")
    (tmp_path / "d.safetensors").mkdir()
    for out, says in ((run / "last.safetensors", "is the checkpoint being calibrated"),
                      (run / "best.safetensors", "would replace a training run's best.safetensors"),
                      (tmp_path / "d.safetensors", "is a folder, not a file")):
        assert main(["calibrate", "--checkpoint", str(run / "last.safetensors"), "--out", str(out)]) == 2
        assert says in capsys.readouterr().err
    assert (run / "last.safetensors").read_bytes() == b"weights"
