"""`irpred report` end to end on the small benchmark with a tiny budget: every row trained (the full
model through its risk stage), every model evaluated, the tables, JSON and plots written; a second run
trains and evaluates nothing again (resumable)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from irpred.report.rows import ROWS, Budget, row_config

TINY_BUDGET = ["--epochs", "2", "--train-samples", "6", "--val-samples", "4", "--test-samples", "10",
               "--risk-epochs", "1", "--bootstrap", "50", "--examples", "2"]


def _report(args: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "irpred", "report", "--no-progress", *args],
                          capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def report(small_highway_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("report") / "small"
    run = _report(["--data", str(small_highway_cache), "--out", str(out), "--config", "smoke", "--jobs", "2",
                   *TINY_BUDGET])
    assert run.returncode == 0, run.stderr[-3000:]
    return small_highway_cache, out


def test_report_writes_every_table_row_and_plot(report: tuple[Path, Path]) -> None:
    _, out = report
    text = (out / "tables.md").read_text()
    for title in ("Table I", "Table II", "Table III"):
        assert title in text
    for row in ROWS.values():
        assert row.label in text, row.label
    payload = json.loads((out / "results.json").read_text())
    bench = payload["results"]["benchmark"]
    assert set(bench) == set(ROWS)
    for name in ROWS:
        ade = bench[name]["all"]["ade_5s"]
        assert ade["low"] <= ade["value"] <= ade["high"] and ade["n"] > 0
    for png in ("ade_vs_horizon.png", "calibration.png", "confusion.png", "examples.png"):
        assert (out / "plots" / png).stat().st_size > 10_000, png
    # the full model went through its risk stage in its last epoch, the others never did
    metrics = (out / "models" / "irpred" / "metrics.csv").read_text().splitlines()
    assert [line.split(",")[1] for line in metrics[1:]] == ["1", "2"]
    c_rows = (out / "models" / "ablation-C" / "metrics.csv").read_text().splitlines()
    assert [line.split(",")[1] for line in c_rows[1:]] == ["1", "1"]


def test_session_38_the_report_writes_the_tables_as_csv_too(report: tuple[Path, Path]) -> None:
    # Regression (session 38): the spec asks for Tables I-III "as Markdown and CSV"; the report wrote
    # Markdown only. tables.csv holds every cell of the Markdown's tables, one row each, at full precision
    # (results.json rounds to 6 digits), with the Markdown's bold as `best`.
    import csv

    _, out = report
    rows = list(csv.DictReader((out / "tables.csv").open()))
    payload = json.loads((out / "results.json").read_text())["results"]
    assert {r["table"] for r in rows} >= {"I", "II", "III", "extra"}
    assert {r["set"] for r in rows} == set(payload)
    assert {r["model"] for r in rows if r["table"] == "I"} == set(ROWS) - {"ablation-A", "ablation-B", "ablation-C"}
    for r in rows:
        cell = payload[r["set"]][r["model"]][r["subset"]].get(r["metric"])  # a model without heads: no lat_acc
        if cell is None or cell["value"] is None:
            assert r["value"] == "", r
        else:
            assert float(r["value"]) == pytest.approx(cell["value"], rel=1e-5), r
            assert int(r["n"]) == cell["n"]
    text = (out / "tables.md").read_text()
    best_ade = [r for r in rows if r["set"] == "benchmark" and r["table"] == "I" and r["column"] == "All 5s"
                and r["best"] == "True"]
    assert best_ade and all(f"**{float(r['value']):.2f}**" in text for r in best_ade)


def test_second_run_trains_and_evaluates_nothing(report: tuple[Path, Path]) -> None:
    cache, out = report
    stamps = {p: p.stat().st_mtime for p in (out / "records").rglob("*.npz")}
    run = _report(["--data", str(cache), "--out", str(out), "--config", "smoke", *TINY_BUDGET])
    assert run.returncode == 0, run.stderr[-3000:]
    assert json.loads((out / "results.json").read_text())["train_seconds"] == {}
    assert {p: p.stat().st_mtime for p in (out / "records").rglob("*.npz")} == stamps


def test_a_report_folder_of_another_budget_is_refused(report: tuple[Path, Path]) -> None:
    cache, out = report
    args = [a if a != "2" else "1" for a in TINY_BUDGET]  # --epochs 1 (and 1 risk epoch) against 2 done
    run = _report(["--data", str(cache), "--out", str(out), "--config", "smoke", *args])
    assert run.returncode == 2 and "trained with another config or budget" in run.stderr, run.stderr[-2000:]
    more = [a if a != "6" else "7" for a in TINY_BUDGET]  # --train-samples 7: another data config
    run = _report(["--data", str(cache), "--out", str(out), "--config", "smoke", *more])
    assert run.returncode == 2 and "trained with another config or budget" in run.stderr, run.stderr[-2000:]


def test_a_finished_row_matches_its_environments_in_any_order(report: tuple[Path, Path], tmp_path: Path) -> None:
    """Regression: rows trained from a config listing intersection, roundabout, merge were refused by
    `irpred report`, whose own list is alphabetical; a row still to resume must match exactly."""
    import dataclasses

    from irpred.report.training import RowRun, check_existing
    from irpred.training.checkpoint import load_checkpoint, save_checkpoint

    _, out = report
    saved = load_checkpoint(out / "models" / "ablation-C" / "last.safetensors")
    listed = dataclasses.replace(saved.config, data=dataclasses.replace(saved.config.data, path="env-b,env-a"))
    save_checkpoint(tmp_path / "last.safetensors", saved.model_state, listed, state=saved.state,
                    optim_tensors=saved.optim_tensors)
    alphabetical = dataclasses.replace(listed, data=dataclasses.replace(listed.data, path="env-a,env-b"))
    check_existing(RowRun("ablation-C", alphabetical, tmp_path))  # finished: accepted
    more = dataclasses.replace(alphabetical, train=dataclasses.replace(alphabetical.train, epochs=3))
    with pytest.raises(ValueError, match="another config or budget"):
        check_existing(RowRun("ablation-C", more, tmp_path))  # to resume: refused in another order
    check_existing(RowRun("ablation-C", dataclasses.replace(more, data=listed.data), tmp_path))


def test_the_reference_row_is_stamped_by_its_weights_file(tmp_path: Path) -> None:
    """Regression: the shipped reference's records were stamped with its folder's time, so a new
    model.safetensors copied into the folder did not make the report evaluate it again."""
    from irpred.predictor import reference_checkpoint_path
    from irpred.report.run import _model_stamp

    weights = reference_checkpoint_path() / "model.safetensors"
    if not weights.is_file():
        pytest.skip("no shipped reference checkpoint in this install")
    assert _model_stamp(ROWS["reference"], tmp_path) == weights.stat().st_mtime


def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, small_highway_cache: Path) -> None:
    run = _report(["--data", str(small_highway_cache), "--out", str(tmp_path), "--models", "irpred,gpt"])
    assert run.returncode == 2 and "--models: unknown gpt" in run.stderr and "Traceback" not in run.stderr
    run = _report(["--data", str(tmp_path / "missing"), "--out", str(tmp_path)])
    assert run.returncode == 2 and "no such folder" in run.stderr
    budget = tmp_path / "b.yaml"
    budget.write_text("epoch: 3\n")
    run = _report(["--data", str(small_highway_cache), "--out", str(tmp_path), "--budget", str(budget)])
    assert run.returncode == 2 and "unknown key(s) epoch" in run.stderr
    budget.write_text("epochs: [3,\n")  # not YAML: one line naming the file, exit 2
    run = _report(["--data", str(small_highway_cache), "--out", str(tmp_path), "--budget", str(budget)])
    assert run.returncode == 2 and f"--budget {budget}: not valid YAML" in run.stderr, run.stderr
    assert "Traceback" not in run.stderr


def test_rows_share_one_budget_and_differ_only_in_their_switch() -> None:
    budget = Budget(epochs=4, risk_epochs=2)
    configs = {n: row_config(r, None, "data", budget) for n, r in ROWS.items()}
    assert configs["irpred"].loss.use_risk and configs["irpred"].loss.risk_start_epoch == 3
    assert not any(c.loss.use_risk for n, c in configs.items() if n != "irpred")
    assert not configs["ablation-A"].model.use_interaction and not configs["ablation-B"].model.use_intention
    assert not configs["ablation-rel"].model.use_relative_encoding
    assert {c.train.epochs for c in configs.values()} == {4}
    assert {c.data.max_samples for c in configs.values()} == {budget.train_samples}
    with pytest.raises(ValueError, match="budget.risk_epochs"):
        Budget(epochs=2, risk_epochs=3)


# -- regressions found by probing the report (session 32)


def _cv_report(cache: Path, out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return _report(["--data", str(cache), "--out", str(out), "--config", "smoke", "--examples", "0",
                    "--bootstrap", "20", *extra])


def test_records_are_evaluated_again_for_another_test_budget(small_highway_cache: Path, tmp_path: Path) -> None:
    # a rerun into the same --out with another --test-samples reported the old records' numbers (they
    # were checked against the model's file time only, 0 for a physics row)
    counts = []
    for cap in ("3", "6"):
        run = _cv_report(small_highway_cache, tmp_path / "out", "--models", "cv", "--test-samples", cap)
        assert run.returncode == 0, run.stderr[-2000:]
        counts.append(json.loads((tmp_path / "out" / "results.json").read_text())["results"]["benchmark"]["cv"]
                      ["all"]["ade_5s"]["n"])
    assert counts[0] != counts[1]


def test_model_lists_that_name_no_row_or_one_row_twice_are_refused(small_highway_cache: Path, tmp_path: Path) -> None:
    # "--models ," ran every row; "cv,cv" pooled cv's records twice (every n doubled, intervals narrower)
    for models, says in ((",", "--models: names no model"), ("cv,cv", "--models: cv named more than once")):
        run = _cv_report(small_highway_cache, tmp_path / "out", "--models", models)
        assert run.returncode == 2 and says in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "out").exists()


def test_an_empty_test_split_is_refused_and_no_tables_are_left(tmp_path: Path) -> None:
    # a one-episode cache (every scene in train): exit 0 with empty tables, or exit 2 after tables.md and
    # results.json were written
    from irpred.data.config import SceneConfig
    from irpred.data.generate import generate_highway
    from irpred.data.highway import HighwayConfig

    cache = tmp_path / "one"
    generate_highway(cache / "intersection-v0", 1, HighwayConfig(), SceneConfig(), workers=1, progress=False)
    run = _cv_report(cache, tmp_path / "out", "--models", "cv")
    assert run.returncode == 2 and "the test split holds no scenes" in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "out" / "tables.md").exists() and not (tmp_path / "out" / "results.json").exists()


def test_a_base_config_short_of_the_tables_horizons_is_refused_up_front() -> None:
    import dataclasses

    from irpred.model import load_config
    from irpred.report.run import _check_horizons

    base = load_config("smoke")
    _check_horizons(base)
    with pytest.raises(ValueError, match=r"model.future_steps must be >= 50 at dt 0.1 s, got 30"):
        _check_horizons(dataclasses.replace(base, model=dataclasses.replace(base.model, future_steps=30)))


def test_budget_values_are_integers_not_flags() -> None:
    # "epochs: true" was 1 epoch; a bad seed failed later as train.seed
    for kwargs, says in (({"epochs": True}, "budget.epochs"), ({"test_samples": True}, "budget.test_samples"),
                         ({"seed": "x"}, "budget.seed"), ({"seed": -1}, "budget.seed")):
        with pytest.raises(ValueError, match=says):
            Budget(**kwargs)  # type: ignore[arg-type]
