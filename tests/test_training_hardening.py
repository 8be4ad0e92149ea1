"""Regression tests of issue 11 on training and checkpoints: each test is named after the failure."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from safetensors.torch import save as st_save

from irpred.cli import main as cli_main
from irpred.model import load_config
from irpred.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint

from test_training import _synthetic_shard, subprocess_env, write_config

# ----------------------------------------------------------------------- row 9: weight digest


def _tiny_checkpoint(tmp_path: Path) -> Path:
    config = load_config(write_config(tmp_path / "c.yaml", epochs=1, num_train=8))
    weights = {"a": torch.arange(1000, dtype=torch.float32), "b": torch.ones(3, 4)}
    return save_checkpoint(tmp_path / "m.safetensors", weights, config)


def test_flipped_bytes_in_a_checkpoint_weight_are_refused(tmp_path: Path) -> None:
    path = _tiny_checkpoint(tmp_path)
    assert torch.equal(load_checkpoint(path).model_state["a"], torch.arange(1000, dtype=torch.float32))
    data = bytearray(path.read_bytes())
    data[-2000] ^= 0x01  # inside the float data of "a": still a valid safetensors file
    data[-1999] ^= 0x40
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="do not match the SHA-256 digest saved with them"):
        load_checkpoint(path)


def test_shipped_reference_checkpoint_carries_a_weight_digest() -> None:
    from irpred.predictor import reference_checkpoint_path

    data = (reference_checkpoint_path() / "model.safetensors").read_bytes()
    header = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])
    assert len(header["__metadata__"]["weights_sha256"]) == 64
    assert load_checkpoint(reference_checkpoint_path() / "model.safetensors").model_state


def test_checkpoint_written_before_digests_still_loads(tmp_path: Path) -> None:
    path = _tiny_checkpoint(tmp_path)
    data = path.read_bytes()
    meta = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])["__metadata__"]
    del meta["weights_sha256"]
    legacy = tmp_path / "legacy.safetensors"
    legacy.write_bytes(st_save(load_file(str(path)), metadata=meta))
    assert torch.equal(load_checkpoint(legacy).model_state["b"], torch.ones(3, 4))


# ----------------------------------------------------------------------- row 15: evaluate


def test_evaluate_prints_a_table_not_json_by_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    capsys.readouterr()
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--split", "val", "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert not table.lstrip().startswith("{")
    header = next(line for line in table.splitlines() if line.startswith("metric"))
    assert "IR-Pred" in header and "const. vel." in header
    assert any(line.split()[0] == "ade_5s" and len(line.split()) == 3 for line in table.splitlines())

    out = tmp_path / "m.json"
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--split", "val", "--no-progress",
                     "--json", str(out)]) == 0
    assert "ade_5s" in json.loads(out.read_text())["irpred"] and "IR-Pred" in capsys.readouterr().out
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--split", "val", "--no-progress",
                     "--json", "-"]) == 0
    assert "constant_velocity" in json.loads(capsys.readouterr().out)


def test_evaluate_with_a_missing_data_path_says_pass_data(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # a folder that holds no cache
    cfg = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    capsys.readouterr()
    # the packaged default config's data.path, relative to the current folder
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "run"), "--config", "default",
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "data.path data_cache/highway/intersection-v0: no scene cache there" in err and "--data DIR" in err
    assert len(err.strip().splitlines()) == 1


# ----------------------------------------------------------------------- row 16: train on one's own cache


def test_train_takes_data_dir_and_epochs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig

    plan = CachePlan(source="synthetic", scene_config=SceneConfig().to_dict(), source_config={},
                     shards=[[0], [1], [2]])
    build_cache(tmp_path / "cache", plan, _synthetic_shard, workers=1, progress=False)
    cfg = write_config(tmp_path / "c.yaml", epochs=3, num_train=8)  # synthetic data, 3 epochs
    run = tmp_path / "run"
    assert cli_main(["train", "--config", str(cfg), "--out", str(run), "--no-progress", "--data",
                     str(tmp_path / "cache"), "--epochs", "1"]) == 0
    used = json.loads((run / "config.json").read_text())
    assert used["data"]["source"] == "cache" and used["data"]["path"] == str(tmp_path / "cache")
    assert used["train"]["epochs"] == 1 and len(list(csv.DictReader((run / "metrics.csv").open()))) == 1
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "r2"), "--data",
                     str(tmp_path / "nothing")]) == 2
    assert "--data" in capsys.readouterr().err


def test_mid_epoch_checkpoint_resumes_exactly(tmp_path: Path) -> None:
    epochs = 3
    cfg_path = write_config(tmp_path / "c.yaml", epochs=epochs, num_train=160, batch_size=8)  # 20 steps/epoch
    cmd = [sys.executable, "-m", "irpred", "train", "--config", str(cfg_path), "--no-progress"]
    env = subprocess_env()
    ref = subprocess.run([*cmd, "--out", str(tmp_path / "ref")], env=env, capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr

    out = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(out), "--checkpoint-every", "3"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    try:
        while time.time() < deadline and proc.poll() is None:
            try:
                state = json.loads((out / "last.json").read_text())["state"]
                if state.get("partial_epoch", {}).get("epoch", 0) >= 2:  # inside the second epoch
                    break
            except (OSError, json.JSONDecodeError, KeyError):
                pass
            time.sleep(0.01)
        finished_early = proc.poll() is not None
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert not finished_early, "training ended before it could be killed"
    partial = load_checkpoint(out / "last.safetensors").state["partial_epoch"]
    assert partial["epoch"] == 2 and 0 < partial["step"] < 20, partial

    res = subprocess.run([*cmd, "--out", str(out), "--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    a, b = load_file(str(tmp_path / "ref" / "last.safetensors")), load_file(str(out / "last.safetensors"))
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), f"{key} differs after resuming mid-epoch"
    timing = {"train_samples_per_s", "epoch_seconds"}
    rows_a = list(csv.DictReader((tmp_path / "ref" / "metrics.csv").open()))
    rows_b = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows_a) == len(rows_b) == epochs
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert {k: v for k, v in ra.items() if k not in timing} == {k: v for k, v in rb.items() if k not in timing}


def test_a_cache_on_another_clock_than_the_model_is_refused_by_name(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    # Regression (session 31): a cache of 0.2 s scenes failed inside the metrics ("TrajectoryMetrics.update:
    # shapes disagree"); with the model's T it would have been read as 0.1 s steps without a word.
    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig

    plan = CachePlan(source="synthetic", scene_config=SceneConfig(dt=0.2, sample_stride_s=0.4).to_dict(),
                     source_config={}, shards=[[0], [1], [2]])
    build_cache(tmp_path / "cache", plan, _synthetic_shard, workers=1, progress=False)
    cfg = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress", "--data",
                     str(tmp_path / "cache")]) == 2
    err = capsys.readouterr().err
    assert "the cache's scenes have dt = 0.2 but model.dt is 0.1" in err
    assert not (tmp_path / "run" / "metrics.csv").exists()
    assert cli_main(["evaluate", "--checkpoint", "reference", "--data", str(tmp_path / "cache"), "--split", "val",
                     "--no-progress"]) == 2
    assert "the cache's scenes have dt = 0.2 but model.dt is 0.1" in capsys.readouterr().err


def test_a_select_metric_beyond_the_future_is_refused_before_training() -> None:
    # Regression (session 32): with model.future_steps 30 the validation's ade_5s was the 3 s ADE under
    # the 5 s name; now the validation has the 1-3 s horizons and ade_5s is refused up front
    import dataclasses

    from irpred.training.trainer import _check_select_metric, validation_metrics

    base = load_config("smoke")
    short = dataclasses.replace(base, model=dataclasses.replace(base.model, future_steps=30))
    assert validation_metrics(short).horizons_s == (1.0, 2.0, 3.0)
    with pytest.raises(ValueError, match=r"train.select_metric 'ade_5s': the validation's horizons are 1, 2, 3 s "
                                         r"\(model.future_steps 30 x dt 0.1 s\)"):
        _check_select_metric(short)
    _check_select_metric(dataclasses.replace(short, train=dataclasses.replace(short.train, select_metric="ade_3s")))
    _check_select_metric(dataclasses.replace(short, train=dataclasses.replace(short.train, select_metric="loss")))
    _check_select_metric(base)


def test_training_refuses_what_it_cannot_train_on_before_writing(tmp_path: Path) -> None:
    # Regression (session 32): an empty train split was a bare IndexError, an empty validation split
    # trained with NaN metrics and wrote no best.safetensors, a folder holding only a kept model's
    # best.safetensors was overwritten, use_risk with one future step failed only in stage 2
    import dataclasses

    from irpred.training import train
    from irpred.training.synthetic import SyntheticScenes

    config = load_config(write_config(tmp_path / "c.yaml", epochs=1, num_train=8))
    scenes = SyntheticScenes(4, seed=1, num_agents=4, num_polylines=2, polyline_points=6)
    data = {"train": [scenes[i] for i in range(4)], "val": []}
    with pytest.raises(ValueError, match="the validation split holds no scenes"):
        train(config, tmp_path / "a", datasets=data, progress=False)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="the train split holds no scenes"):
        train(config, tmp_path / "a", datasets={"train": [], "val": data["train"]}, progress=False)  # type: ignore[arg-type]
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "best.safetensors").write_bytes(b"a kept model")
    with pytest.raises(FileExistsError, match=r"already holds a run \(best.safetensors\)"):
        train(config, kept, datasets={"train": data["train"], "val": data["train"]}, progress=False)  # type: ignore[arg-type]
    assert (kept / "best.safetensors").read_bytes() == b"a kept model"
    one = dataclasses.replace(config, model=dataclasses.replace(config.model, future_steps=1),
                              loss=dataclasses.replace(config.loss, use_risk=True))
    with pytest.raises(ValueError, match=r"loss.use_risk needs model.future_steps >= 2"):
        train(one, tmp_path / "b", progress=False)


def test_a_nan_yaw_at_a_masked_future_step_leaves_the_loss_finite() -> None:
    # Regression (session 32): Scene.validate allows NaN where the mask is off; the yaw target was not
    # masked, so the loss was NaN (the positions were)
    from irpred.baselines import build_model
    from irpred.scene import collate_scenes
    from irpred.training.losses import compute_loss
    from irpred.training.synthetic import SyntheticScenes

    config = load_config("smoke")
    scenes = [SyntheticScenes(2, seed=5, num_agents=4, num_polylines=2, polyline_points=6)[i] for i in range(2)]
    model = build_model(config.model).eval()
    losses = []
    for fill in (0.0, float("nan")):
        for s in scenes:
            s.future_mask[1, -3:] = False
            s.future[1, -3:] = fill
        batch = collate_scenes(scenes)
        with torch.no_grad():
            losses.append(compute_loss(model(batch), batch, config.loss, stage=1, dt=config.model.dt).scalars())
    assert losses[0] == losses[1] and math.isfinite(losses[1]["total"])


def test_synthetic_scenes_with_one_future_step() -> None:
    # Regression (session 32): the random cut removed the whole one-step future, then an IndexError
    from irpred.data.config import SceneConfig
    from irpred.training.synthetic import make_scene

    cfg = SceneConfig(future_steps=1, min_future_steps=1, min_label_steps=1)
    scene = make_scene(np.random.default_rng(0), num_agents=8, num_polylines=2, polyline_points=6,
                       scene_config=cfg)
    scene.validate()
    assert scene.future.shape[1] == 1


def test_evaluate_json_onto_a_checkpoint_or_a_folder_is_refused_before_evaluating(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 33): ``evaluate --json`` onto the checkpoint being evaluated replaced it with
    the metrics (exit 0; the next load failed "truncated or not a safetensors file"), onto its .json config
    likewise; a folder failed after the whole evaluation ("[Errno 21] Is a directory", exit 1). Now each
    is a usage error before anything is loaded (here --data names no cache: the --json check comes first)."""
    import shutil

    from irpred.predictor import reference_checkpoint_path

    ref = tmp_path / "ref"
    shutil.copytree(reference_checkpoint_path(), ref)
    before = (ref / "model.safetensors").read_bytes(), (ref / "model.json").read_bytes()
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("x")
    cases = {str(ref / "model.safetensors"): "would overwrite a checkpoint",
             str(ref / "model.json"): "would overwrite a checkpoint",
             str(tmp_path / "dir"): "is a folder, not a file",
             str(tmp_path / "file" / "m.json"): "is a file, not a folder"}
    for out, message in cases.items():
        assert cli_main(["evaluate", "--checkpoint", str(ref / "model.safetensors"), "--data",
                         str(tmp_path / "nocache"), "--no-progress", "--json", out]) == 2
        err = capsys.readouterr().err
        assert f"--json {out}: " in err and message in err, err
    assert ((ref / "model.safetensors").read_bytes(), (ref / "model.json").read_bytes()) == before


def test_evaluate_table_prints_counts_as_integers() -> None:
    """Regression (session 33): the evaluate table printed confusion-matrix cells as rates ('8.0000');
    counts are integers, and a cell only one model has is '-' for the other."""
    from irpred.training.cli import format_metrics_table

    result = {"irpred": {"ade_1s": 0.5, "lat_cm_left_left": 8.0, "num_agents": 12},
              "constant_velocity": {"ade_1s": 0.75, "num_agents": 12}, "samples": {"count": 3}}
    rows = {line.split()[0]: line.split()[1:] for line in format_metrics_table(result, "test").splitlines()[3:]}
    assert rows["lat_cm_left_left"] == ["8", "-"]
    assert rows["num_agents"] == ["12", "12"]
    assert rows["ade_1s"] == ["0.5000", "0.7500"]


def test_evaluate_table_caption_says_which_way_each_metric_is_better_session_39() -> None:
    """Regression (session 39): the caption said "lower is better, except cal_* and *_acc", also of the
    recalls and joint_best_share (higher is better) and of the predicted collision rate and acceleration
    median (to be compared with the truth's)."""
    from irpred.training.cli import format_metrics_table

    result = {"irpred": {"ade_1s": 0.5}, "constant_velocity": {"ade_1s": 0.75}, "samples": {"count": 3}}
    caption = format_metrics_table(result, "test").splitlines()[0]
    assert caption.startswith("test split, 3 samples (errors: lower is better; ")
    for said in ("*_acc, *_recall_*, joint_best_share: higher", "cal_*: ideal 0.393 / 0.865",
                 "collision_rate, accel_median_pred: near *_true"):
        assert said in caption, caption


def test_calibrate_reads_another_cache_with_data(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """`irpred calibrate --data DIR` (session 34): a checkpoint trained on a relative data.path could be
    calibrated only from the folder it was trained in; a missing cache is now a usage error naming
    --data, as in train and evaluate."""
    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig

    plan = CachePlan(source="synthetic", scene_config=SceneConfig().to_dict(), source_config={},
                     shards=[[0], [1], [2]])
    build_cache(tmp_path / "cache", plan, _synthetic_shard, workers=1, progress=False)
    monkeypatch.chdir(tmp_path)
    cfg = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    assert cli_main(["train", "--config", str(cfg), "--out", "run", "--no-progress", "--data", "cache"]) == 0
    assert load_checkpoint(tmp_path / "run" / "best.safetensors").config.data.path == "cache"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the relative "cache" is not here
    capsys.readouterr()
    run = tmp_path / "run" / "best.safetensors"
    assert cli_main(["calibrate", "--checkpoint", str(run), "--out", "cal.safetensors", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "data.path cache: no scene cache there" in err and "--data DIR" in err
    assert cli_main(["calibrate", "--checkpoint", str(run), "--out", "cal.safetensors", "--no-progress",
                     "--data", str(tmp_path / "nocache")]) == 2
    assert f"--data {tmp_path / 'nocache'}: no scene cache there" in capsys.readouterr().err
    assert not (elsewhere / "cal.safetensors").exists()
    assert cli_main(["calibrate", "--checkpoint", str(run), "--out", "cal.safetensors", "--no-progress",
                     "--min-points", "5", "--data", str(tmp_path / "cache")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["data"] == str(tmp_path / "cache") and summary["points"] > 0
    calibrated = load_checkpoint(elsewhere / "cal.safetensors")
    assert calibrated.config.data.path == "cache"  # the training data, as trained
    assert calibrated.state["calibration"]["data"] == str(tmp_path / "cache")


def test_regression_evaluate_max_samples_caps_the_train_split_too(monkeypatch: pytest.MonkeyPatch) -> None:
    """Session 37: ``--max-samples`` set only ``data.max_eval_samples``, while the train split is capped
    by ``data.max_samples``, so ``--split train --max-samples N`` read the whole (capped) training split."""
    import irpred.training.trainer as trainer

    seen: dict[str, object] = {}

    def record(checkpoint: str, *, split: str, config: object, progress: bool) -> dict[str, object]:
        seen["split"], seen["data"] = split, config.data  # type: ignore[attr-defined]
        raise SystemExit(0)  # stop before any data is read

    monkeypatch.setattr(trainer, "evaluate_checkpoint", record)
    import irpred.training.cli as training_cli

    # the checkpoint's data.path need not exist here (a fresh clone has no cache): only the config counts
    monkeypatch.setattr(training_cli, "_with_data_dir", lambda config, data: config)
    with pytest.raises(SystemExit):
        cli_main(["evaluate", "--checkpoint", "reference", "--split", "train", "--max-samples", "3", "--no-progress"])
    data = seen["data"]
    assert seen["split"] == "train"
    assert (data.max_samples, data.max_eval_samples) == (3, 3)  # type: ignore[attr-defined]


# ----------------------------------------------------------------------- session 39: what --resume takes


def test_resume_refuses_a_weights_only_checkpoint_another_config_or_process_count_by_name_session_39(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 39): resuming from a last.safetensors without training state (a best or
    calibrated copy put in its place) failed with "irpred train: error: 'param_groups'" (exit 1); a run of
    2 torchrun processes resumed in one went on silently as another run (its saved world_size unread);
    and a changed config was refused without naming what changed."""
    from irpred.training.trainer import train

    cfg_path = write_config(tmp_path / "c.yaml", epochs=1, num_train=8, batch_size=4)
    cfg = load_config(cfg_path)
    train(cfg, tmp_path / "run", progress=False)
    last = tmp_path / "run" / "last.safetensors"
    good = last.read_bytes()

    (tmp_path / "run" / "best.safetensors").replace(last)  # weights only
    capsys.readouterr()
    assert cli_main(["train", "--config", str(cfg_path), "--out", str(tmp_path / "run"), "--resume",
                     "--epochs", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "holds no training state" in err and "param_groups" in err and "last.safetensors" in err, err

    last.write_bytes(good)
    ckpt = load_checkpoint(last)
    save_checkpoint(last, ckpt.model_state, ckpt.config, state={**ckpt.state, "world_size": 2},
                    optim_tensors=ckpt.optim_tensors)  # as the run of 2 processes writes it
    more = load_config(write_config(tmp_path / "c2.yaml", epochs=2, num_train=8, batch_size=4))
    with pytest.raises(CheckpointError, match=r"trained by 2 process\(es\) and this run has 1"):
        train(more, tmp_path / "run", resume=True, progress=False)

    last.write_bytes(good)
    other = load_config(write_config(tmp_path / "c3.yaml", epochs=2, num_train=8, batch_size=2))
    with pytest.raises(CheckpointError, match=r"different config \(train\.batch_size differ\)"):
        train(other, tmp_path / "run", resume=True, progress=False)
    assert train(more, tmp_path / "run", resume=True, progress=False).epochs_run == 1  # the same config resumes


def _train_refused_with_select_metric(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> str:
    """``irpred train`` of a tiny config with ``train.select_metric: name``: exit 2 before any run folder
    is made; its stderr."""
    import yaml

    cfg = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    raw = yaml.safe_load(cfg.read_text())
    raw["train"]["select_metric"] = name
    cfg.write_text(yaml.safe_dump(raw))
    capsys.readouterr()
    assert cli_main(["train", "--config", str(cfg), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert not (tmp_path / "run").exists()
    return capsys.readouterr().err


def test_a_select_metric_that_is_not_minimised_is_refused_before_training_session_39(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 39): the best epoch is the one of the lowest train.select_metric, so
    ``select_metric: lat_acc`` kept the least accurate epoch as best.safetensors (accuracies 0.44, 0.44,
    0.21, 0.21 on a tiny cache: "best" epoch 3); such metrics are refused before anything is written."""
    import dataclasses

    from irpred.training.trainer import _check_select_metric

    base = load_config("smoke")
    for name in ("lat_acc", "lon_acc", "lat_recall_left", "cal_1sigma", "cal_2sigma_5s", "num_agents",
                 "joint_best_share", "lat_cm_0_1", "collision_rate", "accel_median_pred"):
        with pytest.raises(ValueError, match=f"train.select_metric '{name}': the best epoch is the one with the "
                                             "lowest value"):
            _check_select_metric(dataclasses.replace(base, train=dataclasses.replace(base.train, select_metric=name)))
    for name in ("ade_5s", "min_ade_5s", "fde_5s", "min_fde_5s", "mr_2m", "min_mr_2m", "brier_min_fde_5s",
                 "nll", "loss", "av_ade_5s", "other_ade_5s", "joint_min_ade_5s"):
        _check_select_metric(dataclasses.replace(base, train=dataclasses.replace(base.train, select_metric=name)))
    assert "train.select_metric 'lat_acc'" in _train_refused_with_select_metric(tmp_path, capsys, "lat_acc")


def test_a_select_metric_the_validation_does_not_report_is_refused_before_training_session_39(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Regression (session 39): a name the validation does not report (``ade5s``) trained a whole epoch
    (10 minutes of the reference config on the CPU host) before "is not a validation metric"."""

    err = _train_refused_with_select_metric(tmp_path, capsys, "ade5s")
    assert "train.select_metric 'ade5s' is not a validation metric to minimise; choose one of" in err, err
    assert "'ade_5s'" in err and "'loss'" in err and "'nll'" in err and "lat_acc" not in err
