"""The shipped reference checkpoint against constant velocity (issue 4, checks 5).

Measured (README): on the full test split of the built-in benchmark the reference's top-1 ADE@5s is
40.8 % below constant velocity's (min-over-6 ADE@5s 55.0 %); the issue's target is 40 % (top-1).

- On the built-in benchmark's test split (``data_cache/highway_intersection``, when it has been
  generated): at least 20 % below on 400 evenly spaced samples (the looser regression bound), and the
  40 % target on the whole split (2,544 scenes, about 15 s; the margin is thin: 40.7 % on a 400-scene
  subset, 39.7 % there for an earlier candidate).
- On a small fresh highway-env set generated here with unseen seeds (about 15 s, so it runs in CI, where
  the built-in benchmark is not generated): at least 15 % below.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from irpred.model import DataConfig
from irpred.predictor import reference_checkpoint_path
from irpred.training.checkpoint import load_checkpoint
from irpred.training.trainer import evaluate_checkpoint

torch.set_num_threads(1)

REFERENCE = reference_checkpoint_path() / "model.safetensors"
BENCHMARK = Path(__file__).resolve().parents[1] / "data_cache" / "highway_intersection"

needs_reference = pytest.mark.skipif(not REFERENCE.is_file(), reason="no reference checkpoint in this build")


def _complete(cache: Path) -> bool:
    try:
        return bool(json.loads((cache / "index.json").read_text()).get("complete"))
    except (OSError, json.JSONDecodeError):
        return False


def _evaluate(cache: Path, max_samples: int) -> dict[str, dict[str, float]]:
    ckpt = load_checkpoint(REFERENCE)
    data = DataConfig(source="cache", path=str(cache), max_eval_samples=max_samples)
    return evaluate_checkpoint(REFERENCE, split="test", config=dataclasses.replace(ckpt.config, data=data),
                               progress=False)


needs_benchmark = pytest.mark.skipif(not _complete(BENCHMARK),
                                     reason="built-in benchmark not generated (irpred data generate ...)")


@pytest.fixture(scope="module")
def benchmark_result() -> dict[str, dict[str, float]]:
    return _evaluate(BENCHMARK, max_samples=400)


@needs_reference
@needs_benchmark
def test_reference_beats_constant_velocity_on_benchmark_test_split(
        benchmark_result: dict[str, dict[str, float]]) -> None:
    ours, cv = benchmark_result["irpred"]["ade_5s"], benchmark_result["constant_velocity"]["ade_5s"]
    assert ours <= 0.8 * cv, f"reference ADE@5s {ours:.3f} m vs constant velocity {cv:.3f} m"
    assert benchmark_result["irpred"]["fde_5s"] < benchmark_result["constant_velocity"]["fde_5s"]


@needs_reference
@needs_benchmark
def test_reference_meets_the_40_percent_target() -> None:
    result = _evaluate(BENCHMARK, max_samples=0)  # the whole test split
    ours, cv = result["irpred"]["ade_5s"], result["constant_velocity"]["ade_5s"]
    assert ours <= 0.6 * cv, f"reference ADE@5s {ours:.3f} m vs constant velocity {cv:.3f} m"


@needs_reference
def test_reference_beats_constant_velocity_on_fresh_episodes(tmp_path: Path) -> None:
    out = tmp_path / "fresh"
    cmd = [sys.executable, "-m", "irpred", "data", "generate", "highway", "--episodes", "6", "--seed", "987654",
           "--episodes-per-shard", "1", "--workers", "1", "--quiet", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    ckpt = load_checkpoint(REFERENCE)
    # every split of the fresh set is unseen: score them all
    from irpred.training.metrics import TrajectoryMetrics, constant_velocity
    from irpred.data.dataset import SceneDataset
    from irpred.model import IRPred
    from irpred.scene import collate_scenes
    from irpred.training.checkpoint import load_model_weights

    model = IRPred(ckpt.config.model)
    load_model_weights(model, ckpt)
    model.eval()
    scenes = [s for s in SceneDataset(out)]
    assert scenes
    ours, cv = TrajectoryMetrics(), TrajectoryMetrics()
    with torch.no_grad():
        for i in range(0, len(scenes), 32):
            batch = collate_scenes(scenes[i:i + 32])
            pred = model(batch)
            ours.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid)
            base = constant_velocity(batch["history"], batch["history_mask"], 50, 0.1)
            cv.update(base, torch.ones(base.shape[0], 1), batch["future"], batch["future_mask"], pred.valid)
    a, b = ours.compute()["ade_5s"], cv.compute()["ade_5s"]
    assert a <= 0.85 * b, f"reference ADE@5s {a:.3f} m vs constant velocity {b:.3f} m on fresh episodes"
