"""Is the longitudinal intention head limited by its prior or by what it can tell apart?

    python benches/intention_prior.py --checkpoint reference --benchmark data_cache/highway

Over every environment of the benchmark, the head's longitudinal log-probabilities are collected on the
validation and the test split (agents with a rule label). The script prints the head's accuracy, the
majority-class accuracy, the test accuracy after per-class biases on the log-probabilities fitted on
validation (a prior shift: what class weights or a re-balanced loss could at best move), the same biases
fitted on the test split itself (the oracle of any prior shift), and the share of agents whose label is
among the head's two most probable classes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from irpred.data.dataset import SceneDataset
from irpred.predictor import Predictor
from irpred.scene import collate_scenes

ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")
_BIASES = np.linspace(-3.0, 3.0, 61)


def collect(model: torch.nn.Module, benchmark: Path, split: str) -> tuple[np.ndarray, np.ndarray]:
    """Longitudinal log-probabilities (A, 3) and rule labels (A,) of every labelled valid agent."""
    logp, labels = [], []
    for env in ENVS:
        cache = benchmark / env
        if not cache.exists():
            continue
        for batch in DataLoader(SceneDataset(cache, split), batch_size=32, collate_fn=collate_scenes):
            with torch.no_grad():
                pred = model(batch)
            lab = batch["intention_rule"][..., 1]
            ok = pred.valid & (lab >= 0)
            logp.append(torch.log_softmax(pred.longitudinal_logits, -1)[ok].numpy())
            labels.append(lab[ok].numpy())
    return np.concatenate(logp), np.concatenate(labels)


def best_bias(logp: np.ndarray, labels: np.ndarray) -> tuple[float, float, float]:
    """(accuracy, bias on accelerate, bias on decelerate) maximising accuracy (constant's bias 0)."""
    best = (-1.0, 0.0, 0.0)
    for b0 in _BIASES:
        for b2 in _BIASES:
            acc = float(np.mean((logp + np.array([b0, 0.0, b2])).argmax(1) == labels))
            if acc > best[0]:
                best = (acc, float(b0), float(b2))
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="reference")
    ap.add_argument("--benchmark", type=Path, default=Path("data_cache/highway"))
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = Predictor.from_checkpoint(args.checkpoint).model.eval()
    val_p, val_y = collect(model, args.benchmark, "val")
    test_p, test_y = collect(model, args.benchmark, "test")
    acc = float(np.mean(test_p.argmax(1) == test_y))
    _, b0, b2 = best_bias(val_p, val_y)
    shifted = float(np.mean((test_p + np.array([b0, 0.0, b2])).argmax(1) == test_y))
    oracle = best_bias(test_p, test_y)
    top2 = float(np.mean((np.argsort(-test_p, 1)[:, :2] == test_y[:, None]).any(1)))
    print(f"agents: val {len(val_y):,}, test {len(test_y):,}")
    print(f"test accuracy {acc:.4f} (majority class 'constant' {np.mean(test_y == 1):.4f})")
    print(f"biases fitted on val (accelerate {b0:+.2f}, decelerate {b2:+.2f}): test accuracy {shifted:.4f}")
    print(f"biases fitted on test (oracle; {oracle[1]:+.2f}, {oracle[2]:+.2f}): test accuracy {oracle[0]:.4f}")
    print(f"label among the two most probable classes: {top2:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
