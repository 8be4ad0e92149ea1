"""The package layout of issue 11's "clearer house": the risk model is one package, the old module paths
still work, the oracles import by name, and importing the risk API does not load torch."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import irpred


def test_old_module_paths_are_thin_shims_of_the_risk_package() -> None:
    import irpred.risk_tables as old_tables
    import irpred.torch_risk as old_twin
    from irpred.risk import tables, torch_twin

    assert old_twin.risk_loss is torch_twin.risk_loss is irpred.risk_loss
    assert old_twin.RiskTerms is torch_twin.RiskTerms
    assert old_tables.harm_tables is tables.harm_tables and old_tables.agent_mass is tables.agent_mass
    assert irpred.risk.RiskConfig is irpred.RiskConfig and irpred.risk.score_candidates is irpred.score_candidates


def _run_bare(code: str) -> subprocess.CompletedProcess[str]:
    """``python -c code`` with only the package's own folder on the path (no tests/, no benches/)."""
    package_root = str(Path(irpred.__file__).resolve().parents[1])
    env = dict(os.environ, PYTHONPATH=package_root)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env,
                          cwd=Path(irpred.__file__).resolve().parent)


def test_the_oracles_import_by_name_and_the_risk_api_without_torch() -> None:
    out = _run_bare(
        "import sys\n"
        "import irpred.risk, irpred.demo.scenes\n"
        "assert 'torch' not in sys.modules, 'irpred.risk imported torch'\n"
        "from irpred.testing import bvn_numpy, reference_numpy, reference_scipy\n"
        "print(reference_numpy.score.__module__, bvn_numpy.__name__)\n"
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "irpred.testing.reference_numpy irpred.testing.bvn_numpy" in out.stdout
