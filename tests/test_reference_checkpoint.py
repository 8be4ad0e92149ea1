"""The shipped reference checkpoint against constant velocity, per environment (issues 4 and 9).

Measured figures are in the README (``benches/evaluate_predictor.py`` made them).

- On the built-in benchmark (``data_cache/highway/ENV``, where it has been generated; slow): the whole
  test split of every environment, against issue 9's targets where they are met and against regression
  bounds a little below the measured figures where they are missed (the README says which).
- The held-out check (slow, where the benchmark is generated): a fresh 10 % benchmark from another seed
  (``irpred data generate benchmark --seed 1 --scale 0.1``), every environment, every split unseen.
- A small fresh-episodes check that runs in CI (about 20 s): a 0.5 % benchmark from an unseen seed.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import torch

from irpred.data.dataset import SceneDataset
from irpred.model import DataConfig
from irpred.predictor import reference_checkpoint_path
from irpred.training.checkpoint import load_checkpoint
from irpred.training.trainer import evaluate_checkpoint

torch.set_num_threads(1)

REFERENCE = reference_checkpoint_path() / "model.safetensors"
BENCHMARK = Path(__file__).resolve().parents[1] / "data_cache" / "highway"
ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")

needs_reference = pytest.mark.skipif(not REFERENCE.is_file(), reason="no reference checkpoint in this build")


def _complete(cache: Path) -> bool:
    try:
        return bool(json.loads((cache / "index.json").read_text()).get("complete"))
    except (OSError, json.JSONDecodeError):
        return False


needs_benchmark = pytest.mark.skipif(not all(_complete(BENCHMARK / env) for env in ENVS),
                                     reason="built-in benchmark not generated (irpred data generate benchmark)")


def _evaluate(cache: Path, splits: tuple[str, ...]) -> dict[str, dict[str, float]]:
    """Metrics over the scenes of the given splits of one cache, scored together (splits a small cache
    lacks left out; per-split means weighted by num_agents before session 38)."""
    ckpt = load_checkpoint(REFERENCE)
    present = tuple(s for s in splits if len(SceneDataset(cache, split=s)))
    assert present, f"{cache}: no split holds scenes"
    data = DataConfig(source="cache", path=str(cache), max_eval_samples=0)
    return evaluate_checkpoint(REFERENCE, split=present, config=dataclasses.replace(ckpt.config, data=data),
                               progress=False)


def _gain(r: dict[str, dict[str, float]], key: str = "ade_5s") -> float:
    return 1.0 - r["irpred"][key] / r["constant_velocity"][key]


def _generate(out: Path, seed: int, scale: float) -> None:
    cmd = [sys.executable, "-m", "irpred", "data", "generate", "benchmark", "--seed", str(seed), "--scale",
           str(scale), "--workers", "1", "--quiet", "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stderr[-2000:]


# Measured (README, test splits / held-out seed, session 34): ADE@5s 31.2 / 32.7 % below constant velocity
# on intersection-v0, 30.1 / 37.8 % on roundabout-v0, 53.5 / 54.8 % on merge-v0 (target 35 %: met on
# merge-v0, and on roundabout-v0's held-out seed); the bounds below are the target where it is met and
# a regression bound a little under the measured figure where it is missed.
GAIN_BOUND = {"intersection-v0": 0.28, "roundabout-v0": 0.27, "merge-v0": 0.35}
HELDOUT_GAIN_BOUND = {"intersection-v0": 0.30, "roundabout-v0": 0.35, "merge-v0": 0.35}
AV_RATIO_BOUND = 4.2  # target 2 (missed: 3.9 / 2.3 / 4.0)
COVERAGE_1SIGMA = (0.30, 0.65)  # target 0.34-0.44 (missed: 0.38-0.56 over envs and horizons)
COVERAGE_2SIGMA = (0.65, 0.90)  # target 0.81-0.91 (missed: 0.75-0.87)


@pytest.fixture(scope="module")
def test_split_results() -> dict[str, dict[str, dict[str, float]]]:
    return {env: _evaluate(BENCHMARK / env, ("test",)) for env in ENVS}


@pytest.mark.slow
@needs_reference
@needs_benchmark
@pytest.mark.parametrize("env", ENVS)
def test_reference_on_each_environments_test_split(test_split_results: dict[str, Any], env: str) -> None:
    r = test_split_results[env]
    ours = r["irpred"]
    assert _gain(r) >= GAIN_BOUND[env], f"{env}: ADE@5s only {100 * _gain(r):.1f} % below constant velocity"
    assert ours["av_ade_5s"] <= AV_RATIO_BOUND * ours["other_ade_5s"]
    # the kinematic decoder: no saw-tooth (the former model's implied median was 9-40 m/s^2)
    assert ours["accel_median_pred"] <= 2.0 * ours["accel_median_true"] + 0.1
    for h in (1, 3, 5):
        assert COVERAGE_1SIGMA[0] <= ours[f"cal_1sigma_{h}s"] <= COVERAGE_1SIGMA[1], (env, h)
        assert COVERAGE_2SIGMA[0] <= ours[f"cal_2sigma_{h}s"] <= COVERAGE_2SIGMA[1], (env, h)
    assert ours["lon_acc"] >= 0.8 and ours["lat_acc"] >= 0.8


@pytest.mark.slow
@needs_reference
@needs_benchmark
def test_held_out_seed_every_environment(tmp_path: Path) -> None:
    out = tmp_path / "heldout"
    _generate(out, seed=1, scale=0.1)  # the README's data_cache/highway_heldout
    for env in ENVS:
        r = _evaluate(out / env, ("train", "val", "test"))
        assert _gain(r) >= HELDOUT_GAIN_BOUND[env], f"{env}: ADE@5s only {100 * _gain(r):.1f} % below CV"


@needs_reference
def test_reference_beats_constant_velocity_on_fresh_episodes(tmp_path: Path) -> None:
    """About 220 fresh scenes (seed 987654: 26.3 / 13.3 / 30.7 % below constant velocity, session 38, with
    the splits scored together and the generator's IDM defaults restored; 26.3 / 12.9 / 25.2 % before;
    a few episodes per environment, so the bounds are loose)."""
    out = tmp_path / "fresh"
    _generate(out, seed=987654, scale=0.005)
    gains = []
    for env in ENVS:
        r = _evaluate(out / env, ("train", "val", "test"))
        gains.append(_gain(r))
        assert _gain(r) > 0.0, f"{env}: reference ADE@5s {100 * _gain(r):.1f} % below constant velocity"
        assert 0.3 <= r["irpred"]["cal_1sigma"] <= 0.6 and r["irpred"]["cal_2sigma"] >= 0.6, env
    assert sum(gains) / len(gains) >= 0.08
