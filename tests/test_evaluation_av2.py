"""Cross-check of the evaluation's displacement metrics against av2's published functions (issue 12, 3).

av2 0.3.x keeps them in ``av2.datasets.motion_forecasting.eval.metrics`` (``compute_ade``,
``compute_fde``, ``compute_is_missed_prediction``); they take one agent's K forecasts without a mask, so
the check runs over the agents whose whole future is valid, per agent, on the same arrays.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

from irpred.evaluation.records import EvaluationRecords
from irpred.training.synthetic import synthetic_batch

# `make install` installs av2 (Makefile: AV2_CHECK); outside it, IRPRED_SKIP_AV2=1 skips the check instead of
# failing, so CI can never pass it by skipping
if os.environ.get("IRPRED_SKIP_AV2") == "1":
    av2_metrics = pytest.importorskip("av2.datasets.motion_forecasting.eval.metrics")
else:
    import av2.datasets.motion_forecasting.eval.metrics as av2_metrics

torch.set_num_threads(1)


def test_per_agent_errors_equal_av2() -> None:
    from test_model_shapes import tiny_model

    model = tiny_model()
    batch = synthetic_batch(6, seed=11, num_agents=7, num_polylines=5, polyline_points=8)
    with torch.no_grad():
        pred = model(batch)
    rec = EvaluationRecords(intention_key="intention")
    rec.update(pred, batch)
    cols = rec.columns
    means = pred.means().double().numpy()
    gt_all = batch["future"][..., :2].double().numpy()
    top = pred.mode_probs().argmax(-1).numpy()
    valid = pred.valid.numpy()
    full = batch["future_mask"].numpy().all(-1)
    rows = np.flatnonzero(valid.ravel())  # the records keep the predicted agents in (scene, agent) order
    checked = 0
    for row, flat in enumerate(rows):
        b, n = divmod(int(flat), valid.shape[1])
        if not full[b, n]:
            continue
        for i, h in enumerate(rec.horizons_s):
            steps = int(round(h / rec.dt))
            forecasts, gt = means[b, n, :, :steps], gt_all[b, n, :steps]
            ade = av2_metrics.compute_ade(forecasts, gt)
            assert cols["ade"][row, i] == pytest.approx(ade[top[b]], abs=1e-6)
            assert cols["min_ade"][row, i] == pytest.approx(ade.min(), abs=1e-6)
        fde = av2_metrics.compute_fde(means[b, n], gt_all[b, n])
        missed = av2_metrics.compute_is_missed_prediction(means[b, n], gt_all[b, n], rec.miss_threshold)
        assert cols["fde"][row] == pytest.approx(fde[top[b]], abs=1e-6)
        assert cols["min_fde"][row] == pytest.approx(fde.min(), abs=1e-6)
        assert cols["miss"][row] == float(missed[top[b]])
        assert cols["min_miss"][row] == float(missed.all())  # the min-FDE mode misses iff every mode does
        checked += 1
    assert checked >= 10
