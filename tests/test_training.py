"""Training: overfit a tiny set, exact resume after a kill, DDP with 2 gloo processes, checkpoints, CLI."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

from irpred.cli import main as cli_main
from irpred.model import ExperimentConfig, IRPred, LossConfig, ModelConfig, load_config
from irpred.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from irpred.training.losses import compute_loss
from irpred.training.metrics import TrajectoryMetrics, constant_velocity
from irpred.training.synthetic import synthetic_batch
from irpred.training.trainer import train

torch.set_num_threads(1)

TINY_MODEL = {"num_modes": 3, "hidden_dim": 16, "num_heads": 2, "ff_dim": 32, "dropout": 0.1, "lstm_layers": 1,
              "map_point_dims": [16], "category_dim": 4, "num_agent_layers": 1, "intention_dim": 8,
              "decoder_dim": 16}


def write_config(path: Path, *, epochs: int, num_train: int, batch_size: int = 8, use_risk: bool = False,
                 risk_start_epoch: int = 6, **loss: float) -> Path:
    raw = {"model": TINY_MODEL,
           "loss": {"use_risk": use_risk, "risk_start_epoch": risk_start_epoch, **loss},
           "train": {"epochs": epochs, "batch_size": batch_size, "lr": 2e-3, "num_threads": 1, "seed": 7},
           "data": {"source": "synthetic", "num_train": num_train, "num_val": 8, "num_agents": 6,
                    "num_polylines": 4, "polyline_points": 6}}
    path.write_text(yaml.safe_dump(raw), encoding="utf-8")
    return path


def subprocess_env() -> dict[str, str]:
    import irpred

    env = dict(os.environ)
    src = str(Path(irpred.__file__).resolve().parents[1])  # the irpred this test process imports
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OMP_NUM_THREADS"] = "1"
    return env


def test_overfits_a_tiny_set() -> None:
    """A small model drives the joint-winner error on 4 scenes far below constant velocity."""
    torch.manual_seed(0)
    batch = synthetic_batch(4, seed=11, num_agents=5, num_polylines=4, polyline_points=6)
    cfg = ModelConfig(num_modes=2, hidden_dim=32, num_heads=2, ff_dim=64, dropout=0.0, lstm_layers=1,
                      map_point_dims=(32,), category_dim=4, num_agent_layers=1, intention_dim=8, decoder_dim=64)
    model = IRPred(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    loss_cfg = LossConfig(use_risk=False)
    first = None
    for _ in range(300):
        terms = compute_loss(model(batch), batch, loss_cfg, stage=1, dt=0.1)
        opt.zero_grad()
        terms.total.backward()
        opt.step()
        first = first if first is not None else float(terms.total.detach())
    model.eval()
    with torch.no_grad():
        pred = model(batch)
    m, cv = TrajectoryMetrics(), TrajectoryMetrics()
    m.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid,
             lateral_logits=pred.lateral_logits, longitudinal_logits=pred.longitudinal_logits,
             intention=batch["intention"])
    base = constant_velocity(batch["history"], batch["history_mask"], 50, 0.1)
    cv.update(base, torch.ones(4, 1), batch["future"], batch["future_mask"], pred.valid)
    ours, theirs = m.compute(), cv.compute()
    assert float(terms.total.detach()) < 0.2 * first
    assert ours["min_ade_5s"] < 0.5, ours
    assert ours["min_ade_5s"] < 0.25 * theirs["ade_5s"], (ours, theirs)
    assert ours["lat_acc"] == 1.0 and ours["lon_acc"] == 1.0


def test_train_writes_checkpoints_logs_and_runs_stage_two(tmp_path: Path) -> None:
    cfg = load_config(write_config(tmp_path / "c.yaml", epochs=2, num_train=8, batch_size=4, use_risk=True,
                                   risk_start_epoch=2, top1_weight=1.0, top1_start_epoch=2))
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs_run == 2
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").open()))
    assert [r["stage"] for r in rows] == ["1", "2"]
    assert float(rows[0]["train_risk"]) == 0.0 and float(rows[1]["train_risk"]) > 0.0
    assert float(rows[0]["train_top1"]) == 0.0 and float(rows[1]["train_top1"]) > 0.0
    for key in ("val_ade_1s", "val_ade_5s", "val_min_ade_5s", "val_fde_5s", "val_min_fde_5s", "val_mr_2m",
                "val_lat_acc", "val_lon_acc", "train_samples_per_s"):
        assert key in rows[0]
    for name in ("last.safetensors", "last.json", "best.safetensors", "best.json", "config.json"):
        assert (tmp_path / "run" / name).is_file()
    ckpt = load_checkpoint(tmp_path / "run" / "last.safetensors")
    assert ckpt.state["epoch"] == 2 and ckpt.config == cfg and ckpt.optim_tensors
    assert json.loads((tmp_path / "run" / "config.json").read_text()) == cfg.to_dict()
    # a second run into the same folder without --resume is refused
    with pytest.raises(FileExistsError, match="--resume"):
        train(cfg, tmp_path / "run", progress=False)


def _tensors(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path))


def test_resume_after_kill_is_exact(tmp_path: Path) -> None:
    epochs = 5
    cfg_path = write_config(tmp_path / "c.yaml", epochs=epochs, num_train=160, batch_size=8)
    cmd = [sys.executable, "-m", "irpred", "train", "--config", str(cfg_path), "--no-progress"]
    env = subprocess_env()
    ref = subprocess.run([*cmd, "--out", str(tmp_path / "ref")], env=env, capture_output=True, text=True, timeout=300)
    assert ref.returncode == 0, ref.stderr

    out = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(out)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            side = out / "last.json"
            if side.is_file():
                try:
                    if json.loads(side.read_text())["state"]["epoch"] >= 2:
                        break
                except (json.JSONDecodeError, KeyError):
                    pass
            if proc.poll() is not None:
                break
            time.sleep(0.02)
        finished_early = proc.poll() is not None
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert not finished_early, "training ended before it could be killed; the test needs longer epochs"
    killed_at = load_checkpoint(out / "last.safetensors").state["epoch"]
    assert 2 <= killed_at < epochs, "the kill must land in the middle of training"

    res = subprocess.run([*cmd, "--out", str(out), "--resume"], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    a, b = _tensors(tmp_path / "ref" / "last.safetensors"), _tensors(out / "last.safetensors")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), f"{key} differs after resume"
    rows_a = list(csv.DictReader((tmp_path / "ref" / "metrics.csv").open()))
    rows_b = list(csv.DictReader((out / "metrics.csv").open()))
    assert len(rows_a) == len(rows_b) == epochs
    # Regression (session 32): the resumed file had its columns sorted (the restored rows' JSON order)
    assert list(rows_a[0]) == list(rows_b[0])
    timing = {"train_samples_per_s", "epoch_seconds"}
    for ra, rb in zip(rows_a, rows_b, strict=True):
        assert {k: v for k, v in ra.items() if k not in timing} == {k: v for k, v in rb.items() if k not in timing}


def test_ddp_two_gloo_processes(tmp_path: Path) -> None:
    cfg_path = write_config(tmp_path / "c.yaml", epochs=2, num_train=16, batch_size=4)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "irpred", "train", "--config", str(cfg_path), "--out", str(tmp_path / "ddp"), "--no-progress"]
    res = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = load_checkpoint(tmp_path / "ddp" / "last.safetensors")
    assert ckpt.state["world_size"] == 2 and ckpt.state["epoch"] == 2
    rows = list(csv.DictReader((tmp_path / "ddp" / "metrics.csv").open()))
    assert len(rows) == 2
    # validation is all-reduced: 8 val scenes split over 2 ranks are all scored
    single = train(load_config(cfg_path), tmp_path / "single", progress=False)
    assert float(rows[0]["val_num_agents"]) == pytest.approx(single.history[0]["val_num_agents"])
    # the DDP run really trained: its weights moved away from the initialisation
    torch.manual_seed(7)  # the trainer seeds with train.seed before building the model
    init = IRPred(load_config(cfg_path).model)
    moved = [not torch.equal(init.state_dict()[k], v) for k, v in ckpt.model_state.items() if v.is_floating_point()]
    assert any(moved)


def test_ddp_validation_scores_every_scene_once_session_39(tmp_path: Path) -> None:
    """Regression (session 39): under torchrun the validation split was sharded by DistributedSampler,
    which pads it to a multiple of the process count with repeated scenes: 9 validation scenes on 2
    processes scored 10 (47 agents against 43), and the best epoch was chosen on those figures."""
    from irpred.training.trainer import evaluate_checkpoint

    cfg_path = write_config(tmp_path / "c.yaml", epochs=1, num_train=8, batch_size=4)
    raw = yaml.safe_load(cfg_path.read_text())
    raw["data"]["num_val"] = 9
    cfg_path.write_text(yaml.safe_dump(raw))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "irpred", "train", "--config", str(cfg_path), "--out", str(tmp_path / "ddp"), "--no-progress"]
    res = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    row = next(csv.DictReader((tmp_path / "ddp" / "metrics.csv").open()))
    # the DDP run's validation row is the one-process evaluation of its weights on the 9 scenes
    alone = evaluate_checkpoint(tmp_path / "ddp" / "last.safetensors", split="val", progress=False)["irpred"]
    assert float(row["val_num_agents"]) == alone["num_agents"]
    for key in ("ade_1s", "ade_5s", "fde_5s", "min_ade_5s"):
        assert float(row[f"val_{key}"]) == pytest.approx(alone[key], rel=1e-5), key


def test_ddp_trains_a_model_with_an_auxiliary_loss(tmp_path: Path) -> None:
    """Regression: the GAN's discriminator runs outside forward, which DDP's unused-parameter search failed
    on ("Expected to mark a variable ready only once"); such models train with a static graph."""
    cfg_path = write_config(tmp_path / "c.yaml", epochs=1, num_train=16, batch_size=4)
    raw = yaml.safe_load(cfg_path.read_text())
    raw["model"]["arch"] = "sgan-p"
    cfg_path.write_text(yaml.safe_dump(raw))
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "irpred", "train", "--config", str(cfg_path), "--out", str(tmp_path / "ddp"), "--no-progress"]
    res = subprocess.run(cmd, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    ckpt = load_checkpoint(tmp_path / "ddp" / "last.safetensors")
    assert ckpt.state["world_size"] == 2 and ckpt.config.model.arch == "sgan-p"


def test_checkpoint_errors_are_clear(tmp_path: Path) -> None:
    cfg = ExperimentConfig(model=ModelConfig(**{**TINY_MODEL, "map_point_dims": (16,)}))  # type: ignore[arg-type]
    model = IRPred(cfg.model)
    path = save_checkpoint(tmp_path / "m.safetensors", model.state_dict(), cfg)
    assert load_checkpoint(path).config == cfg
    data = path.read_bytes()
    (tmp_path / "trunc.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated|corrupt"):
        load_checkpoint(tmp_path / "trunc.safetensors")
    (tmp_path / "tiny.safetensors").write_bytes(data[:5])
    with pytest.raises(CheckpointError, match="truncated"):
        load_checkpoint(tmp_path / "tiny.safetensors")
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(CheckpointError, match="not an irpred checkpoint"):
        load_checkpoint(tmp_path / "foreign.safetensors")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "absent.safetensors")
    # no temporary files are left behind by the atomic writes
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_cli_train_bad_config_exit_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  hidden_dim: 30\n  num_heads: 8\n", encoding="utf-8")
    assert cli_main(["train", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "hidden_dim" in capsys.readouterr().err
    assert cli_main(["train", "--config", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    good = write_config(tmp_path / "c.yaml", epochs=1, num_train=8)
    assert cli_main(["train", "--config", str(good), "--out", str(tmp_path / "o"), "--no-progress"]) == 0
    assert cli_main(["train", "--config", str(good), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert cli_main(["evaluate", "--checkpoint", str(tmp_path / "o"), "--split", "val", "--no-progress",
                     "--json", str(tmp_path / "e.json")]) == 0
    result = json.loads((tmp_path / "e.json").read_text())
    assert set(result) >= {"irpred", "constant_velocity"} and "ade_5s" in result["constant_velocity"]


def _synthetic_shard(items: list[int], shard: int) -> tuple[list, dict]:
    from irpred.training.synthetic import SyntheticScenes

    data = SyntheticScenes(6, seed=100 + shard, num_agents=5, num_polylines=3, polyline_points=6)
    scenes = [data[i] for i in range(6)]
    for i, s in enumerate(scenes):
        s.meta.split = "val" if shard == 1 else "train"
        s.meta.scenario_id = f"s{shard}-{i}"
    return scenes, {}


def test_trains_from_a_scene_cache(tmp_path: Path) -> None:
    """The cache path of data.source (the data engineer's SceneDataset), with a capped split."""
    from irpred.data.cache import CachePlan, build_cache
    from irpred.data.config import SceneConfig

    plan = CachePlan(source="synthetic", scene_config=SceneConfig().to_dict(), source_config={},
                     shards=[[0], [1], [2]])
    build_cache(tmp_path / "cache", plan, _synthetic_shard, workers=1, progress=False)
    raw = yaml.safe_load(write_config(tmp_path / "c.yaml", epochs=1, num_train=8).read_text())
    raw["data"] = {"source": "cache", "path": str(tmp_path / "cache"), "max_samples": 10, "max_eval_samples": 4}
    cfg = ExperimentConfig.from_dict(raw)
    result = train(cfg, tmp_path / "run", progress=False)
    assert result.epochs_run == 1
    assert result.history[0]["val_num_agents"] > 0
    from irpred.training.trainer import build_datasets

    sets = build_datasets(cfg)
    assert len(sets["train"]) == 10 and len(sets["val"]) == 4  # type: ignore[arg-type]


def test_resume_with_more_epochs_extends_a_finished_run_exactly(tmp_path: Path) -> None:
    """Training 2 epochs, then resuming with train.epochs = 3, equals training 3 epochs in one go; any
    other config change, or fewer epochs than already run, is refused."""
    three = load_config(write_config(tmp_path / "c3.yaml", epochs=3, num_train=32, batch_size=8))
    two = load_config(write_config(tmp_path / "c2.yaml", epochs=2, num_train=32, batch_size=8))
    one = load_config(write_config(tmp_path / "c1.yaml", epochs=1, num_train=32, batch_size=8))
    train(three, tmp_path / "once", progress=False)
    train(two, tmp_path / "ext", progress=False)
    with pytest.raises(CheckpointError, match="train.epochs"):
        train(one, tmp_path / "ext", resume=True, progress=False)
    other = load_config(write_config(tmp_path / "cx.yaml", epochs=3, num_train=32, batch_size=4))
    with pytest.raises(CheckpointError, match="different config"):
        train(other, tmp_path / "ext", resume=True, progress=False)
    train(three, tmp_path / "ext", resume=True, progress=False)
    a, b = _tensors(tmp_path / "once" / "last.safetensors"), _tensors(tmp_path / "ext" / "last.safetensors")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), f"{key} differs after extending the run"


def test_evaluate_checkpoint_pools_several_splits_session_38(tmp_path: Path) -> None:
    # Regression (session 38): figures of several splits could only be had per split and averaged
    # (benches/evaluate_predictor.py weighted every metric, medians and recalls too, by the agents valid
    # within 1 s); a sequence of splits is now evaluated as one set of scenes
    from irpred.model import DataConfig, ExperimentConfig, IRPred, ModelConfig
    from irpred.training.checkpoint import save_checkpoint
    from irpred.training.trainer import evaluate_checkpoint

    torch.manual_seed(0)
    model = ModelConfig(**{**TINY_MODEL, "map_point_dims": (16,)})
    cfg = ExperimentConfig(model=model, data=DataConfig(source="synthetic", num_val=6, num_agents=6,
                                                        num_polylines=4, polyline_points=6))
    path = save_checkpoint(tmp_path / "m.safetensors", IRPred(model).state_dict(), cfg)
    val, test = (evaluate_checkpoint(path, split=s, progress=False) for s in ("val", "test"))
    assert evaluate_checkpoint(path, split=("val",), progress=False) == val
    both = evaluate_checkpoint(path, split=("val", "test"), progress=False)
    assert both["samples"]["count"] == 12
    ours, a, b = both["irpred"], val["irpred"], test["irpred"]
    assert ours["num_agents"] == a["num_agents"] + b["num_agents"]
    # ade_1s is a mean over exactly the num_agents agents: the pooled one is their weighted mean
    assert ours["ade_1s"] == pytest.approx((a["ade_1s"] * a["num_agents"] + b["ade_1s"] * b["num_agents"])
                                           / ours["num_agents"], rel=1e-12)
    for i in range(3):
        assert ours[f"lat_cm_{i}_{i}"] == a[f"lat_cm_{i}_{i}"] + b[f"lat_cm_{i}_{i}"]
    for bad in ((), ("val", "val")):
        with pytest.raises(ValueError, match="split must be a split name or a sequence of distinct ones"):
            evaluate_checkpoint(path, split=bad, progress=False)


def test_session_39_progress_lines_go_to_stderr(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """Session 39: with progress on, the per-epoch lines went to stdout (``tqdm.write``'s default), so
    ``irpred train ... > summary.json`` wrote them before the summary JSON and the file was no JSON;
    they go to stderr with the bars now."""
    cfg_path = write_config(tmp_path / "c.yaml", epochs=1, num_train=4, batch_size=4)
    assert cli_main(["train", "--config", str(cfg_path), "--out", str(tmp_path / "run")]) == 0
    out, err = capfd.readouterr()
    json.loads(out)  # stdout holds the summary alone
    assert "epoch 1: train loss" in err
