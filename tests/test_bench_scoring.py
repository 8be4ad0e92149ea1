"""benches/bench_scoring.py runs end to end on tiny workloads (``--quick``); the Rust rows are measured
when the extension is built, "n/a" otherwise."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import workloads  # (benches/, on pytest's pythonpath)

import irpred

REPO = Path(__file__).resolve().parents[1]
BENCHES = REPO / "benches"


def has_core_module() -> bool:
    return importlib.util.find_spec("irpred._riskcore") is not None


def test_bench_script_runs_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "bench.md"
    # the subprocess must import the very irpred package this test process imports (installed or in-tree)
    package_root = str(Path(irpred.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run(
        [sys.executable, str(BENCHES / "bench_scoring.py"), "--quick", "--markdown", str(out)],
        capture_output=True, text=True, timeout=300, env=env, cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = out.read_text()
    for name in workloads.WORKLOADS:
        assert f"| {name} |" in text
    assert "x NumPy reference" in text and "EXTRAPOLATED" in proc.stdout
    assert "CPU time of the whole process" in text  # the interleaved runs' CPU-time table
    if importlib.util.find_spec("frenetix") is not None and has_core_module():
        # the Frenetix ratio is on identical inputs: the core scoring Frenetix's own trajectories
        assert "same trajectories" in text and "rust on Frenetix's trajectories" in proc.stdout
    has_core = has_core_module()
    assert ("irpred._riskcore not built" in proc.stdout) != has_core
    if has_core:  # the planner's own call on the recorded cycles, beside full scoring
        assert "| planning/cycle_00 | " in text and "only_best (the planner's call)" in text


def test_session_38_frenetix_is_timed_on_the_cores_predictions() -> None:
    """Regression (session 38): Frenetix's poses came from the workload built T + 1 steps long, whose
    multimodal drift modes spread their lateral offset over the longer horizon, so Frenetix and the
    core were compared on predictions up to 2.6 cm apart. Poses 0..T-1 (the ones Frenetix reads) are
    now the workload's own; one pose more closes the list."""
    import numpy as np
    from bench_scoring import frenetix_poses

    for name, factory in workloads.WORKLOADS.items():
        w = factory(quick=True)
        means, yaws, covs = frenetix_poses(w, factory)
        n, m, t = w.agent_yaws.shape
        assert means.shape == (n, m, t + 1, 2) and yaws.shape == (n, m, t + 1) and covs.shape == (n, m, t + 1, 2, 2)
        for got, want in ((means, w.agent_means), (yaws, w.agent_yaws), (covs, w.agent_covs)):
            assert np.array_equal(got[:, :, :t], want), name
