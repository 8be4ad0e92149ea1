"""The dense workload has one definition: `benches/workloads.py` and `crates/riskcore-bench` both build
the scene that `benches/fixtures/dense_quick.npz` pins (the Rust side checks it in
`crates/riskcore-bench/tests/workloads.rs`). Regenerate the file after a deliberate change with
``python -c "import workloads; workloads.export_dense_quick()"`` from benches/."""

from __future__ import annotations

import numpy as np
import workloads

KEYS = ("ego_states", "agent_means", "agent_covs", "agent_yaws", "agent_speeds", "agent_sizes", "mode_probs")


def test_python_dense_quick_equals_the_pinned_scene() -> None:
    w = workloads.dense(quick=True)
    with np.load(workloads.DENSE_QUICK_FIXTURE) as z:
        for key in KEYS:
            np.testing.assert_allclose(getattr(w, key), z[key], rtol=1e-12, atol=1e-12, err_msg=key)
        from irpred.risk import AGENT_TYPES

        assert [AGENT_TYPES[c] for c in z["agent_types"]] == list(w.agent_types)


def test_dense_spans_the_correlations_of_every_kernel_branch() -> None:
    # the point of the definition: |rho| in the ego frame up to about 0.5, not a near-zero one
    w = workloads.dense(quick=True)
    yaw = w.ego_states[:, None, :, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    cov = w.agent_covs[None, :, 0]
    xx, xy, yy = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    ex = c * c * xx + 2 * c * s * xy + s * s * yy
    ey = s * s * xx - 2 * c * s * xy + c * c * yy
    exy = c * s * (yy - xx) + (c * c - s * s) * xy
    rho = np.abs(exy / np.sqrt(ex * ey))
    assert rho.max() > 0.3 and rho.min() < 0.05
