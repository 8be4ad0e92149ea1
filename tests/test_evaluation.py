"""irpred.evaluation (issue 12, section 3): per-agent records, subsets, bootstrap intervals, tables, plots."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from irpred.evaluation.records import EvaluationRecords, Metric, compare, nominal_radius2
from irpred.model.net import Prediction
from irpred.scene import AGENT_TYPES
from irpred.training.metrics import TrajectoryMetrics, current_boxes
from irpred.training.synthetic import synthetic_batch

torch.set_num_threads(1)

T = 50  # 5 s at dt = 0.1


def hand_batch(offsets: np.ndarray, *, accident: list[bool] | None = None, lat: np.ndarray | None = None,
               types: np.ndarray | None = None, future_mask: np.ndarray | None = None,
               second_mode: float = 0.5, sigma: float = 1.0) -> tuple[Prediction, dict[str, torch.Tensor]]:
    """B scenes x N agents moving along x at 10 m/s; mode 0 (the likely one) is the truth shifted by
    ``offsets[b, n]`` metres along x, mode 1 by ``second_mode`` times that; isotropic ``sigma``."""
    b, n = offsets.shape
    steps = torch.arange(1, T + 1, dtype=torch.float64) * 0.1
    truth = torch.zeros(b, n, T, 5, dtype=torch.float64)
    truth[..., 0] = steps * 10.0 + torch.arange(n, dtype=torch.float64)[None, :, None]
    truth[..., 1] = torch.arange(n, dtype=torch.float64)[None, :, None] * 5.0
    off = torch.as_tensor(offsets, dtype=torch.float64)
    loc = truth[:, :, None, :, :2].repeat(1, 1, 2, 1, 1)
    loc[:, :, 0, :, 0] += off[..., None]
    loc[:, :, 1, :, 0] += second_mode * off[..., None]
    pred = Prediction(
        loc=loc, scale=torch.full((b, n, 2, T, 2), sigma, dtype=torch.float64),
        rho=torch.zeros(b, n, 2, T, dtype=torch.float64), yaw=torch.zeros(b, n, 2, T, dtype=torch.float64),
        mode_logits=torch.tensor([[2.0, 0.0]] * b, dtype=torch.float64),
        lateral_logits=None, longitudinal_logits=None,
        anchor=torch.zeros(b, n, 3, dtype=torch.float64), valid=torch.ones(b, n, dtype=torch.bool))
    labels = torch.full((b, n, 2), -1, dtype=torch.long)
    if lat is not None:
        labels[..., 0] = torch.as_tensor(lat)
    batch = {
        "future": truth.float(),
        "future_mask": torch.ones(b, n, T, dtype=torch.bool) if future_mask is None else torch.as_tensor(future_mask),
        "agent_type": torch.zeros(b, n, dtype=torch.long) if types is None else torch.as_tensor(types),
        "accident": torch.tensor(accident if accident is not None else [False] * b),
        "intention_rule": labels,
    }
    return pred, batch


def test_known_offsets_give_known_errors_and_coverage() -> None:
    # agent 0: 0.5 m (inside 1 sigma), agent 1: 1.5 m (inside 2 sigma only), agent 2: 3 m (outside, a miss)
    pred, batch = hand_batch(np.array([[0.5, 1.5, 3.0]]))
    rec = EvaluationRecords()
    rec.update(pred, batch)
    res = rec.compute(bootstrap=0)["all"]
    for h in (1, 2, 3, 4, 5):
        assert res[f"ade_{h}s"].value == pytest.approx(5.0 / 3.0, abs=1e-5)
        assert res[f"min_ade_{h}s"].value == pytest.approx(2.5 / 3.0, abs=1e-5)
    assert res["fde_5s"].value == pytest.approx(5.0 / 3.0, abs=1e-5)
    assert res["min_fde_5s"].value == pytest.approx(2.5 / 3.0, abs=1e-5)
    assert res["mr_2m"].value == pytest.approx(1.0 / 3.0)
    assert res["min_mr_2m"].value == 0.0  # the 3 m agent's second mode is 1.5 m off
    assert res["cal_1sigma"].value == pytest.approx(1.0 / 3.0)
    assert res["cal_2sigma"].value == pytest.approx(2.0 / 3.0)
    assert res["cal_2sigma_5s"].value == pytest.approx(2.0 / 3.0)
    expected_nll = np.mean([0.5 * d * d + math.log(2 * math.pi) for d in (0.5, 1.5, 3.0)])
    assert res["nll"].value == pytest.approx(expected_nll, abs=1e-4)
    assert res["num_agents"].value == 3 and res["num_scenes"].value == 1
    assert math.isnan(res["ade_5s"].low)  # bootstrap=0: no interval
    assert "lat_acc" not in res  # no intention heads
    assert len(rec) == 3


def test_masked_steps_and_agents_follow_the_conventions() -> None:
    mask = np.ones((1, 3, T), bool)
    mask[0, 1, 20:] = False  # agent 1 leaves after 2 s: no FDE, ADE up to 2 s only
    pred, batch = hand_batch(np.array([[0.8, 2.2, 4.0]]), future_mask=mask)
    pred = pred._replace(valid=torch.tensor([[True, True, False]]))  # agent 2 is not predicted
    rec = EvaluationRecords()
    rec.update(pred, batch)
    res = rec.compute(bootstrap=0)["all"]
    assert res["ade_5s"].value == pytest.approx(1.5, abs=1e-5) and res["ade_5s"].n == 2
    assert res["fde_5s"].value == pytest.approx(0.8, abs=1e-5) and res["fde_5s"].n == 1
    # FDE at each horizon: at 2 s both agents are still valid, at 3 s only agent 0
    assert res["fde_2s"].value == pytest.approx(1.5, abs=1e-5) and res["fde_2s"].n == 2
    assert res["fde_3s"].value == pytest.approx(0.8, abs=1e-5) and res["fde_3s"].n == 1
    assert res["min_fde_2s"].n == 2
    assert res["cal_1sigma"].value == pytest.approx(50 / 70)  # agent 0's 50 steps in, agent 1's 20 out
    assert len(rec) == 2


def test_subsets_select_the_right_agents() -> None:
    offsets = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    car, ped = AGENT_TYPES.index("car"), AGENT_TYPES.index("pedestrian")
    pred, batch = hand_batch(offsets, accident=[False, True], lat=np.array([[0, 1, 2], [1, -1, 1]]),
                             types=np.array([[car, car, ped], [car, ped, ped]]))
    rec = EvaluationRecords()
    rec.update(pred, batch, env="a")
    res = rec.compute(bootstrap=0)
    expect = {"all": [1, 2, 3, 4, 5, 6], "normal": [1, 2, 3], "accident": [4, 5, 6], "left": [1],
              "straight": [2, 4, 6], "right": [3], "car": [1, 2, 4], "pedestrian": [3, 5, 6], "av": [1, 4],
              "others": [2, 3, 5, 6]}
    assert set(expect) <= set(res)
    assert not any(s.startswith("env:") for s in res)  # one environment only
    for subset, values in expect.items():
        assert res[subset]["ade_5s"].value == pytest.approx(np.mean(values), abs=1e-4), subset
        assert res[subset]["num_agents"].value == len(values)
    other = EvaluationRecords()
    other.update(*hand_batch(np.array([[10.0]])), env="b")
    rec.merge(other)
    res = rec.compute(bootstrap=0, subsets=["env:a", "env:b"])
    assert res["env:a"]["ade_5s"].value == pytest.approx(3.5, abs=1e-4)
    assert res["env:b"]["ade_5s"].value == pytest.approx(10.0, abs=1e-4)
    assert "env:b" in rec.available_subsets()
    with pytest.raises(ValueError, match="subset 'bogus'"):
        rec.compute(subsets=["bogus"])


def test_regression_the_normal_accident_split_uses_deepaccidents_folder_family() -> None:
    """Session 37: the split read only ``accident`` (a window ending within 2 s before a crash), so the
    scenes of a DeepAccident ``*_accident`` folder before its collision window counted as normal; the
    paper splits by the folder family (spec section 2.1). Scenes without one (-1: highway-env) keep the
    window flag."""
    offsets = np.array([[1.0], [2.0], [3.0], [4.0]])
    pred, batch = hand_batch(offsets, accident=[False, True, False, True])
    batch["accident_folder"] = torch.tensor([1, 0, 0, -1])
    rec = EvaluationRecords()
    rec.update(pred, batch)
    res = rec.compute(bootstrap=0, subsets=["normal", "accident"])
    assert res["accident"]["ade_5s"].value == pytest.approx(np.mean([1.0, 4.0]), abs=1e-4)  # folder 1; window, -1
    assert res["normal"]["ade_5s"].value == pytest.approx(np.mean([2.0, 3.0]), abs=1e-4)  # folder 0 wins over the flag


def _noisy_records(scenes: int, seed: int, scale: float = 1.0) -> EvaluationRecords:
    rng = np.random.default_rng(seed)
    rec = EvaluationRecords()
    for _ in range(0, scenes, 25):
        rec.update(*hand_batch(scale * rng.uniform(0.0, 2.0, (25, 3))))
    return rec


def test_bootstrap_interval_contains_the_estimate_shrinks_and_is_seeded() -> None:
    small, large = _noisy_records(25, 0), _noisy_records(400, 0)
    widths = []
    for rec in (small, large):
        res = rec.compute(bootstrap=500, seed=3, subsets=["all"])["all"]
        for name in ("ade_5s", "fde_5s", "mr_2m", "cal_2sigma", "nll"):
            m = res[name]
            assert m.low <= m.value <= m.high, name
        widths.append(res["ade_5s"].high - res["ade_5s"].low)
    assert widths[1] < 0.5 * widths[0]  # 16x the scenes: about a quarter of the width
    a = small.compute(bootstrap=200, seed=1, subsets=["all"])["all"]["ade_3s"]
    b = small.compute(bootstrap=200, seed=1, subsets=["all"])["all"]["ade_3s"]
    c = small.compute(bootstrap=200, seed=2, subsets=["all"])["all"]["ade_3s"]
    assert a == b and (a.low, a.high) != (c.low, c.high)


def test_bootstrap_resamples_whole_scenes() -> None:
    # every scene's agents share one offset: resampling agents would narrow the interval sqrt(3) times
    rng = np.random.default_rng(0)
    per_scene = rng.uniform(0.0, 2.0, (200, 1))
    rec = EvaluationRecords()
    rec.update(*hand_batch(np.repeat(per_scene, 3, axis=1)))
    scene_rec = EvaluationRecords()
    scene_rec.update(*hand_batch(per_scene))
    wide = rec.compute(bootstrap=2000, seed=0, subsets=["all"])["all"]["ade_5s"]
    single = scene_rec.compute(bootstrap=2000, seed=0, subsets=["all"])["all"]["ade_5s"]
    assert wide.value == pytest.approx(single.value)
    assert (wide.low, wide.high) == pytest.approx((single.low, single.high), abs=1e-6)


def test_compare_is_paired_and_relative() -> None:
    base = _noisy_records(100, 5)
    better = _noisy_records(100, 5, scale=0.5)  # same scenes, every error halved
    m = compare(base, better, "ade_5s", "all", bootstrap=300, seed=0)
    assert m.value == pytest.approx(-0.5, abs=1e-5)
    assert m.high < 0 and m.high - m.low < 1e-4  # paired: the scene noise cancels
    other = _noisy_records(100, 6)
    m = compare(base, other, "ade_5s", "all", bootstrap=300, seed=0)
    assert m.low < m.value < m.high and m.low < 0 < m.high  # two draws of the same model: not beyond the CI
    with pytest.raises(ValueError, match="same scenes"):
        compare(base, _noisy_records(50, 5), "ade_5s")
    with pytest.raises(ValueError, match="metric 'nope'"):
        compare(base, better, "nope")


def _plain(res: dict[str, dict[str, Metric]]) -> dict[str, dict[str, dict[str, float | int | None]]]:
    return {s: {k: m.to_dict() for k, m in metrics.items()} for s, metrics in res.items()}  # NaN -> None


def test_save_load_and_merge_round_trip(tmp_path) -> None:  # type: ignore[no-untyped-def]
    whole = EvaluationRecords()
    first, second = EvaluationRecords(), EvaluationRecords()
    rng = np.random.default_rng(2)
    for i in range(4):
        args = hand_batch(rng.uniform(0, 3, (5, 4)), accident=list(rng.random(5) < 0.5))
        whole.update(*args, env=f"e{i % 2}")
        (first if i < 2 else second).update(*args, env=f"e{i % 2}")
    first.merge(EvaluationRecords.load(second.save(tmp_path / "second.npz")))
    loaded = EvaluationRecords.load(whole.save(tmp_path / "sub" / "whole.npz"))
    for rec in (first, loaded):
        assert len(rec) == len(whole) and rec.num_scenes == whole.num_scenes == 20
        for name, col in whole.columns.items():
            np.testing.assert_array_equal(rec.columns[name], col, err_msg=name)
        assert _plain(rec.compute(bootstrap=100)) == _plain(whole.compute(bootstrap=100))
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(Exception):  # noqa: B017 - numpy's own error for a broken file
        EvaluationRecords.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a saved EvaluationRecords"):
        EvaluationRecords.load(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="settings differ"):
        whole.merge(EvaluationRecords(miss_threshold=1.0))


def test_coverage_of_samples_from_the_predicted_gaussian_matches_the_level() -> None:
    rng = np.random.default_rng(0)
    b, n = 40, 5
    pred, batch = hand_batch(np.zeros((b, n)), sigma=2.0)
    noise = rng.normal(0.0, 2.0, (b, n, T, 2))
    batch["future"][..., :2] += torch.as_tensor(noise, dtype=torch.float32)
    rec = EvaluationRecords()
    rec.update(pred, batch)
    levels = np.array([0.1, 0.39346934, 0.5, 0.86466472, 0.99])
    np.testing.assert_allclose(rec.coverage(levels), levels, atol=0.015)
    res = rec.compute(bootstrap=0, subsets=["all"])["all"]
    assert res["cal_1sigma"].value == pytest.approx(rec.coverage([1 - math.exp(-0.5)])[0], abs=1e-3)
    assert nominal_radius2(np.array([1 - math.exp(-0.5), 1 - math.exp(-2)])) == pytest.approx([1.0, 4.0])
    with pytest.raises(ValueError, match="level"):
        nominal_radius2(1.0)


def _tiny_model():  # type: ignore[no-untyped-def]
    from test_model_shapes import tiny_model

    return tiny_model()


def test_all_subset_equals_trajectory_metrics_on_a_tiny_irpred() -> None:
    model = _tiny_model()
    tm = TrajectoryMetrics()
    rec = EvaluationRecords(intention_key="intention_rule")
    for seed in range(3):
        batch = synthetic_batch(4, seed=seed, num_agents=6, num_polylines=5, polyline_points=8)
        with torch.no_grad():
            pred = model(batch)
        tm.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid,
                  covariances=pred.covariances(), lateral_logits=pred.lateral_logits,
                  longitudinal_logits=pred.longitudinal_logits, intention=batch["intention_rule"],
                  current=batch["history"][:, :, -1, :2], boxes=current_boxes(batch["history"]))
        rec.update(pred, batch)
    expected = tm.compute()
    got = rec.compute(bootstrap=50, subsets=["all"])["all"]
    names = [k for k in got if k != "num_scenes"]
    assert {"lat_acc", "lon_acc", "nll", "cal_2sigma_5s", "min_mr_2m", "brier_min_fde_5s", "collision_rate",
            "collision_rate_true"} <= set(names)
    intermediate_fde = {f"{kind}_{h}s" for kind in ("fde", "min_fde") for h in (1, 2, 3, 4)}  # not in TrajectoryMetrics
    for name in names:
        if name not in intermediate_fde:
            assert got[name].value == pytest.approx(expected[name], rel=1e-9, abs=1e-12), name
    assert got["fde_4s"].value < got["fde_5s"].value  # untrained: the error grows with the horizon
    cm = rec.confusion("lat")
    for i in range(3):
        for j in range(3):
            assert cm[i, j] == expected[f"lat_cm_{i}_{j}"]
    assert got["num_scenes"].value == 12
    with pytest.raises(ValueError, match="head"):
        rec.confusion("yaw")


def test_update_rejects_bad_input() -> None:
    pred, batch = hand_batch(np.ones((2, 3)))
    rec = EvaluationRecords()
    with pytest.raises(KeyError, match="intention_rule"):
        rec.update(pred, {k: v for k, v in batch.items() if k != "intention_rule"})
    with pytest.raises(ValueError, match="shapes disagree"):
        rec.update(pred._replace(valid=torch.ones(2, 4, dtype=torch.bool)), batch)
    with pytest.raises(ValueError, match="horizons_s"):
        EvaluationRecords(horizons_s=(2, 1))
    with pytest.raises(ValueError, match="bootstrap"):
        rec.compute(bootstrap=-1)
    assert len(rec) == 0 and rec.num_scenes == 0
    assert Metric(1.0, math.nan, 2.0, 3).to_dict() == {"value": 1.0, "low": None, "high": 2.0, "n": 3}


def test_a_nan_at_a_masked_step_changes_no_figure() -> None:
    # Regression (session 32): Scene.validate checks values only where the mask is set, so padding may
    # be NaN; NaN * 0 is NaN, and one such step made TrajectoryMetrics' ade_5s and joint figures NaN
    # and dropped the agent from EvaluationRecords' ade_5s (its nll NaN)
    mask = np.ones((1, 3, T), bool)
    mask[0, 1, 45] = False
    figures = []
    for fill in (0.0, math.nan):
        pred, batch = hand_batch(np.array([[0.5, 1.5, 3.0]]), future_mask=mask)
        batch["future"][0, 1, 45] = fill
        rec = EvaluationRecords()
        rec.update(pred, batch)
        res = rec.compute(bootstrap=0)["all"]
        tm = TrajectoryMetrics()
        tm.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid,
                  covariances=pred.covariances())
        figures.append(({k: (m.value, m.n) for k, m in res.items()}, tm.compute()))
    assert figures[0] == figures[1]
    assert figures[1][0]["ade_5s"][1] == 3 and math.isfinite(figures[1][0]["nll"][0])


def test_a_horizon_beyond_the_future_is_refused_not_relabelled() -> None:
    # Regression (session 32): with a 3 s future the 1-5 s horizons were clamped to step 30, so ade_4s
    # and ade_5s were ade_3s under other names; a horizon under half a step read its FDE at the last step
    from irpred.evaluation.horizons import horizons_within

    short = 30
    pred, batch = hand_batch(np.ones((1, 2)))
    cut = pred._replace(loc=pred.loc[..., :short, :], scale=pred.scale[..., :short, :], rho=pred.rho[..., :short],
                        yaw=pred.yaw[..., :short])
    cut_batch = {**batch, "future": batch["future"][:, :, :short], "future_mask": batch["future_mask"][:, :, :short]}
    for update in (lambda: EvaluationRecords().update(cut, cut_batch),
                   lambda: TrajectoryMetrics().update(cut.means(), cut.mode_probs(), cut_batch["future"],
                                                      cut_batch["future_mask"], cut.valid)):
        with pytest.raises(ValueError, match=r"horizons_s: 4 s is 40 steps, beyond the T = 30 future steps"):
            update()
    assert horizons_within(short, 0.1) == (1.0, 2.0, 3.0) and horizons_within(7, 0.1) == (0.7,)
    rec = EvaluationRecords(horizons_s=horizons_within(short, 0.1))
    rec.update(cut, cut_batch)
    assert "ade_3s" in rec.compute(bootstrap=0)["all"] and "ade_5s" not in rec.compute(bootstrap=0)["all"]
    for make in (EvaluationRecords, TrajectoryMetrics):
        with pytest.raises(ValueError, match="every horizon must be finite and at least one step"):
            make(horizons_s=(0.04,))


def test_trajectory_metrics_name_a_wrong_input() -> None:
    # Regression (session 32): only three shapes were checked; a wrong future length or current failed
    # deep in torch, a float mask as a bitwise_and error, K = 2 covariances against 4 modes and a label
    # 5 went through
    pred, batch = hand_batch(np.ones((1, 2)))
    args = (pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid)
    cases = [(dict(future=batch["future"][:, :, :10]), "future must be"),
             (dict(future_mask=batch["future_mask"].float()), "future_mask must be a bool tensor"),
             (dict(covariances=pred.covariances()[:, :, :1]), "covariances must be"),
             (dict(current=torch.zeros(1, 2, 3)), "current must be"),
             (dict(lateral_logits=torch.zeros(1, 2, 7)), "lateral_logits must be"),
             (dict(intention=torch.full((1, 2, 2), 5)), r"intention: labels must lie in \[-1, 3\)")]
    for change, says in cases:
        positional = dict(zip(("means", "mode_probs", "future", "future_mask", "valid"), args, strict=True))
        keywords = {k: v for k, v in change.items() if k not in positional}
        positional.update({k: v for k, v in change.items() if k in positional})
        with pytest.raises(ValueError, match=says):
            TrajectoryMetrics().update(*positional.values(), **keywords)


def test_loading_something_else_is_a_value_error_naming_the_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # Regression (session 32): a truncated file was zipfile.BadZipFile, a text file numpy's "pickled
    # data" message, a .npy a TypeError, bad settings a KeyError / TypeError
    pred, batch = hand_batch(np.ones((1, 2)))
    rec = EvaluationRecords()
    rec.update(pred, batch)
    good = rec.save(tmp_path / "good.npz")
    (tmp_path / "trunc.npz").write_bytes(good.read_bytes()[:200])
    (tmp_path / "text.npz").write_text("hello")
    np.save(tmp_path / "arr.npy", np.zeros(3))
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["__meta__"]))
    del meta["dt"]
    np.savez(tmp_path / "nodt.npz", **{**arrays, "__meta__": np.array(json.dumps(meta))})
    for name in ("trunc.npz", "text.npz", "arr.npy", "nodt.npz"):
        with pytest.raises(ValueError, match=rf"EvaluationRecords.load: {tmp_path / name}"):
            EvaluationRecords.load(tmp_path / name)
    assert len(EvaluationRecords.load(good)) == 2
    with pytest.raises(ValueError, match=r"level must lie in \(0, 1\), got nan"):  # NaN passed before
        nominal_radius2(math.nan)


# -- tables and plots


def _model_records(scale: float, seed: int = 0) -> EvaluationRecords:
    """The same 60 scenes (half accidents, lateral labels cycling) with errors ``scale`` times a draw."""
    rng = np.random.default_rng(seed)
    rec = EvaluationRecords()
    for _ in range(3):
        base = rng.uniform(0.5, 1.5, (20, 3))
        lat = rng.integers(0, 3, (20, 3))
        rec.update(*hand_batch(scale * base, accident=[bool(i % 2) for i in range(20)], lat=lat))
    return rec


@pytest.fixture(scope="module")
def report() -> tuple[dict[str, EvaluationRecords], dict[str, dict[str, dict[str, Metric]]]]:
    scales = {"s-lstm": 3.0, "sgan": 2.0, "irpred": 1.0, "abl-a": 1.5, "abl-b": 1.2, "abl-c": 1.01}
    records = {name: _model_records(s) for name, s in scales.items()}
    return records, {name: rec.compute(bootstrap=200, seed=0) for name, rec in records.items()}


ABLATIONS = {"A": "abl-a", "B": "abl-b", "C": "abl-c", "D": "irpred"}
LABELS = {"s-lstm": "S-LSTM", "sgan": "SGAN", "irpred": "IR-Pred"}


def test_tables_markdown_shows_the_numbers_and_bolds_the_best(report) -> None:  # type: ignore[no-untyped-def]
    from irpred.evaluation.tables import results_json, tables_markdown

    _, results = report
    text = tables_markdown(results, labels=LABELS, baselines=["s-lstm", "sgan"], ours="irpred",
                           ablations=ABLATIONS, budget="6 epochs on half the train split")
    assert "6 epochs on half the train split" in text
    for title in ("Table I", "Table II", "Table III", "Extra"):
        assert title in text
    table1 = text.split("### Table I (FDE)")[0]
    fde_table = text.split("### Table I (FDE)")[1].split("### Table II")[0]
    fde = results["irpred"]["all"]["fde_3s"]
    assert f"{fde.value:.2f}" in fde_table
    rows = {line.split("|")[1].strip(): line for line in table1.splitlines() if line.startswith("| ")}
    ours = results["irpred"]
    m = ours["normal"]["ade_1s"]
    cell = f"**{m.value:.2f}** ±{(m.high - m.low) / 2:.2f}"
    assert cell in rows["IR-Pred"]
    sgan = results["sgan"]["accident"]["ade_5s"]
    assert f" {sgan.value:.2f} ±{(sgan.high - sgan.low) / 2:.2f} " in rows["SGAN"]
    assert table1.count("**") == 2 * 15  # one bold cell per column: 3 blocks x 5 horizons, all IR-Pred
    assert "**" not in [r for r in table1.splitlines() if r.startswith("| S-LSTM")][0]
    assert "| D: IR-Pred |" in text and "| A: abl-a |" in text
    fde = ours["accident"]["fde_5s"]
    assert f"**{fde.value:.2f}**" in text.split("### Table III")[1].split("### Extra")[0]
    assert "Scored agents: all 180 agents / 60 scenes" in text
    with pytest.raises(ValueError, match="lack the models"):
        tables_markdown(results, labels=LABELS, baselines=["dipp"], ours="irpred", ablations={}, budget="x")
    import json

    plain = json.loads(json.dumps(results_json(results), allow_nan=False))
    assert plain["irpred"]["normal"]["ade_1s"]["value"] == pytest.approx(m.value)
    assert plain["irpred"]["all"]["num_agents"]["n"] == 180


def test_margin_lines_state_the_targets_and_the_ablation_ordering(report) -> None:  # type: ignore[no-untyped-def]
    from irpred.evaluation.tables import margin_lines, report_comparisons

    records, results = report
    cmp = report_comparisons(records, results, baselines=["s-lstm", "sgan"], ours="irpred", ablations=ABLATIONS,
                             bootstrap=200)
    assert ("sgan", "irpred", "ade_5s", "normal") in cmp and ("irpred", "abl-c", "fde_5s", "accident") in cmp
    lines = margin_lines(results, cmp, labels=LABELS, baselines=["s-lstm", "sgan"], ours="irpred",
                         ablations=ABLATIONS)
    text = "\n".join(lines)
    assert "best baseline SGAN" in lines[0] and "margin 50.0 %" in lines[0] and "**met**" in lines[0]
    assert "target >= 26.5 %" in lines[1]
    assert "Ablation ordering" in text and "**holds**" in text  # A, B, C are 50 %, 20 %, 1 % worse, paired
    assert text.count("worse beyond its CI") == 12
    # a model only 20 % better than the best baseline misses the 28.9 % target
    close = dict(results, irpred=_model_records(1.6).compute(bootstrap=0))
    lines = margin_lines(close, {}, labels=LABELS, baselines=["s-lstm", "sgan"], ours="irpred",
                         ablations={"A": "abl-a", "D": "irpred"})
    assert "margin 20.0 %" in lines[0] and "**missed** by 8.9 points" in lines[0]
    assert "**does not hold**" in "\n".join(lines)  # the "full" model is now worse than A


def _is_png(path) -> bool:  # type: ignore[no-untyped-def]
    return path.stat().st_size > 2000 and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_write_pngs(report, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from irpred.evaluation.plots import plot_ade_vs_horizon, plot_calibration, plot_confusion, plot_examples
    from irpred.scene import collate_scenes
    from irpred.training.synthetic import SyntheticScenes

    records, results = report
    assert _is_png(plot_ade_vs_horizon(results, tmp_path / "ade.png", labels=LABELS))
    assert _is_png(plot_calibration(records, tmp_path / "cal.png", labels=LABELS))
    with pytest.raises(ValueError, match="no model has a lateral"):
        plot_confusion(records, tmp_path / "cm.png")
    model = _tiny_model()
    scenes = [SyntheticScenes(4, seed=9, num_agents=5, num_polylines=4, polyline_points=8)[i] for i in range(4)]
    rec = EvaluationRecords()
    preds = []
    with torch.no_grad():
        for scene in scenes:
            batch = collate_scenes([scene])
            preds.append(model(batch))
            rec.update(preds[-1], batch)
    assert _is_png(plot_confusion({"tiny": rec, "no heads": records["sgan"]}, tmp_path / "sub" / "cm.png"))
    assert _is_png(plot_examples(scenes[:2], {"tiny": preds[:2], "again": preds[:2]}, tmp_path / "ex.png"))
    with pytest.raises(ValueError, match="entries for 2 scenes"):
        plot_examples(scenes[:2], {"tiny": preds[:1]}, tmp_path / "ex2.png")


def _split_shard(items: list[int], shard: int) -> tuple[list, dict]:
    from irpred.training.synthetic import SyntheticScenes

    data = SyntheticScenes(5, seed=300 + shard, num_agents=5, num_polylines=3, polyline_points=6)
    scenes = [data[i] for i in range(5)]
    for i, s in enumerate(scenes):
        s.meta.split = ("train", "test")[shard]  # no val split: a small held-out cache may lack one
        s.meta.scenario_id = f"s{shard}-{i}"
    return scenes, {}


def test_evaluate_predictor_pools_splits_and_raises_what_is_not_an_empty_split_session_38(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # Regression (session 38): benches/evaluate_predictor.py skipped a split on *any* ValueError (a cache
    # on another clock than the model's, for one), and with every split skipped failed in _merge with
    # "descriptor 'intersection' of 'set' object needs an argument"; the splits' scenes are now scored
    # together (the per-split means it took before weighted medians and recalls by num_agents too)
    import evaluate_predictor  # benches/, on pytest's pythonpath

    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig
    from irpred.model import DataConfig, ExperimentConfig, IRPred, ModelConfig
    from irpred.training.checkpoint import save_checkpoint
    from irpred.training.trainer import evaluate_checkpoint

    torch.manual_seed(0)
    model = ModelConfig(num_modes=2, hidden_dim=16, num_heads=2, ff_dim=16, dropout=0.0, lstm_layers=1,
                        map_point_dims=(16,), category_dim=4, num_agent_layers=1, intention_dim=8, decoder_dim=16)
    ckpt = save_checkpoint(tmp_path / "m.safetensors", IRPred(model).state_dict(), ExperimentConfig(model=model))
    for name, scene_config in (("cache", SceneConfig()), ("slow", SceneConfig(dt=0.2, sample_stride_s=0.6,
                                                                             future_steps=50))):
        build_cache(tmp_path / name, CachePlan(source="synthetic", scene_config=scene_config.to_dict(),
                                               source_config={}, shards=[[0], [1]]),
                    _split_shard, workers=1, progress=False)
    splits = ("train", "val", "test")
    pooled = evaluate_predictor.evaluate_env(ckpt, tmp_path / "cache", splits)
    cfg = ExperimentConfig(model=model, data=DataConfig(source="cache", path=str(tmp_path / "cache")))
    assert pooled == evaluate_checkpoint(ckpt, split=("train", "test"), config=cfg, progress=False)
    assert pooled["samples"]["count"] == 10
    with pytest.raises(ValueError, match=r"the cache's scenes have dt = 0.2 but model.dt is 0.1"):
        evaluate_predictor.evaluate_env(ckpt, tmp_path / "slow", splits)
    with pytest.raises(ValueError, match="none of the splits val holds scenes"):
        evaluate_predictor.evaluate_env(ckpt, tmp_path / "cache", ("val",))


def test_evaluate_checkpoint_checks_the_cache_against_the_checkpoints_model_session_38(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # Regression (session 38): evaluate_checkpoint(config=X) checked the cache's clock against X.model,
    # not against the model it evaluates (the checkpoint's): a config with another model section
    # refused a cache that fits the checkpoint, and accepted one that does not
    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig
    from irpred.model import DataConfig, ExperimentConfig, IRPred, ModelConfig
    from irpred.training.checkpoint import save_checkpoint
    from irpred.training.trainer import evaluate_checkpoint

    torch.manual_seed(0)
    model = ModelConfig(num_modes=2, hidden_dim=16, num_heads=2, ff_dim=16, dropout=0.0, lstm_layers=1,
                        map_point_dims=(16,), category_dim=4, num_agent_layers=1, intention_dim=8, decoder_dim=16)
    ckpt = save_checkpoint(tmp_path / "m.safetensors", IRPred(model).state_dict(), ExperimentConfig(model=model))
    plan = CachePlan(source="synthetic", scene_config=SceneConfig().to_dict(), source_config={}, shards=[[0], [1]])
    build_cache(tmp_path / "cache", plan, _split_shard, workers=1, progress=False)
    data = DataConfig(source="cache", path=str(tmp_path / "cache"))
    other_model = ExperimentConfig(model=dataclasses.replace(model, future_steps=30), data=data)
    out = evaluate_checkpoint(ckpt, split="test", config=other_model, progress=False)
    assert out == evaluate_checkpoint(ckpt, split="test", config=ExperimentConfig(model=model, data=data),
                                      progress=False)


def test_session_39_records_carry_brier_min_fde_and_the_collision_rates() -> None:
    """Session 39: brier-minFDE and the predicted / true collision rates were in ``irpred evaluate``
    (TrajectoryMetrics) but not in the per-agent records, so ``irpred report`` had none of them. The
    records reproduce TrajectoryMetrics' figures on the whole set (above); a scene's collision counts
    are scored on subsets of whole scenes only, NaN on agent subsets; a batch without a history tests no
    scene; the report's tables gain one table of them and keep every other table as it was."""
    from irpred.evaluation.tables import table_specs, tables_csv_rows, tables_markdown

    # scene 0: agent 1's top-1 mode drives into agent 0 (truth: 5 m apart); scene 1: no collision
    pred, batch = hand_batch(np.array([[0.0, 0.0], [0.0, 0.0]]))
    loc = pred.loc.clone()
    loc[0, 1, :, :, 1] = loc[0, 0, :, :, 1]  # the same lane as agent 0
    loc[0, 1, :, :, 0] = loc[0, 0, :, :, 0] + 1.0  # and 1 m ahead: the boxes overlap
    pred = pred._replace(loc=loc)
    history = torch.zeros(2, 2, 3, 7)
    features = ("yaw", "length", "width")
    from irpred.scene import HISTORY_FEATURES

    history[..., -1, :2] = batch["future"][:, :, 0, :2] - torch.tensor([1.0, 0.0])
    for name, value in zip(features, (0.0, 4.5, 1.8), strict=True):
        history[..., HISTORY_FEATURES.index(name)] = value
    rec = EvaluationRecords()
    rec.update(pred, {**batch, "history": history, "accident": torch.tensor([True, False])})
    res = rec.compute(bootstrap=0)
    assert res["all"]["collision_rate"].value == 0.5 and res["all"]["collision_rate"].n == 2
    assert res["all"]["collision_rate_true"].value == 0.0
    assert res["accident"]["collision_rate"].value == 1.0 and res["normal"]["collision_rate"].value == 0.0
    for subset in ("av", "others", "car"):  # agent subsets: a scene's count is not theirs
        assert math.isnan(res[subset]["collision_rate"].value) and res[subset]["collision_rate"].n == 0
    # brier: min FDE + (1 - p)^2, p the min-FDE mode's probability (mode 0 here, softmax(2, 0)); the
    # moved agent is 5 m off in both modes, the three others on their truth
    p0 = 1.0 / (1.0 + math.exp(-2.0))
    assert res["all"]["brier_min_fde_5s"].value == pytest.approx((4 * (1.0 - p0) ** 2 + 5.0) / 4, rel=1e-6)
    bare = EvaluationRecords()
    bare.update(*hand_batch(np.ones((2, 2))))
    assert "collision_rate" not in bare.compute(bootstrap=0)["all"]  # as TrajectoryMetrics: nothing tested
    # the tables: one more, and the others' cells as before
    results = {"cv": res, "irpred": res}
    specs = table_specs(results, labels={}, baselines=["cv"], ours="irpred", ablations={})
    assert [spec.key for spec in specs] == ["I", "I-FDE", "II", "extra", "collisions"]
    assert [c[2] for c in specs[-1].columns] == ["brier_min_fde_5s", "collision_rate", "collision_rate_true"]
    text = tables_markdown(results, labels={}, baselines=["cv"], ours="irpred", ablations={}, budget="b")
    section = text.split("### Extra: brier-minFDE and predicted collision rates (all scenes)")[1]
    assert "| irpred | " in section and " 0.50 | 0.00 |" in section and "**0.50**" not in section
    cells = [r for r in tables_csv_rows(results, labels={}, baselines=["cv"], ours="irpred", ablations={})
             if r["table"] == "collisions"]
    assert len(cells) == 6 and {r["metric"] for r in cells} == {"brier_min_fde_5s", "collision_rate",
                                                                 "collision_rate_true"}
