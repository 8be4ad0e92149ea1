"""How far off are the forecasts of restarting agents (standing now, about to drive off)?

    python benches/restart_errors.py --checkpoint reference --benchmark data_cache/highway --split val

For every environment of the benchmark, the agents (not the AV) with a complete 5 s future are grouped
into *restarting* (slower than --restart-speed now and labelled "accelerate" by the heading/acceleration
rule: ``irpred.training.losses.restarting_agents``, the agents ``loss.restart_weight`` weights), the
other slow agents and the rest; per group the script prints the top-1 ADE and FDE, the best-of-K FDE,
and how far the agents move in truth and in the top-1 forecast (straight-line distance over the horizon).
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
from irpred.training.losses import restarting_agents

ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")


def collect(model: torch.nn.Module, cache: Path, split: str, speed: float) -> dict[str, np.ndarray]:
    """Per agent: group (0 restarting, 1 other slow, 2 the rest), top-1 ADE / FDE, best-of-K FDE, and
    the distance moved in truth and in the top-1 forecast."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("group", "ade", "fde", "min_fde", "moved", "forecast")}
    for batch in DataLoader(SceneDataset(cache, split), batch_size=64, collate_fn=collate_scenes):
        with torch.no_grad():
            pred = model(batch)
        means = pred.means()  # (B, N, K, T, 2), batch frame
        b = torch.arange(means.shape[0])
        top = means[b, :, pred.mode_logits.argmax(-1)]  # (B, N, T, 2)
        truth = batch["future"][..., :2]
        now = batch["history"][:, :, -1]
        err = torch.linalg.vector_norm(top - truth, dim=-1)
        keep = (batch["future_mask"] & pred.valid[..., None]).all(-1)
        keep[:, 0] = False  # the AV
        slow = torch.linalg.vector_norm(now[..., 3:5], dim=-1) < speed
        group = torch.where(restarting_agents(batch, "intention_rule", speed), 0, torch.where(slow, 1, 2))
        min_fde = torch.linalg.vector_norm(means[:, :, :, -1] - truth[:, :, None, -1], dim=-1).min(-1).values
        for key, value in (("group", group), ("ade", err.mean(-1)), ("fde", err[..., -1]), ("min_fde", min_fde),
                           ("moved", torch.linalg.vector_norm(truth[:, :, -1] - now[..., :2], dim=-1)),
                           ("forecast", torch.linalg.vector_norm(top[:, :, -1] - now[..., :2], dim=-1))):
            cols[key].append(value[keep].numpy())
    return {k: np.concatenate(v) for k, v in cols.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="reference")
    ap.add_argument("--benchmark", type=Path, default=Path("data_cache/highway"))
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--restart-speed", type=float, default=2.0, help="m/s (loss.restart_speed's default)")
    args = ap.parse_args()
    torch.set_num_threads(2)
    model = Predictor.from_checkpoint(args.checkpoint).model.eval()
    print("| env | agents | group | n | top-1 ADE [m] | top-1 FDE [m] | best-of-K FDE [m] | moved [m] | forecast [m] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for env in ENVS:
        cache = args.benchmark / env
        if not cache.exists():
            continue
        a = collect(model, cache, args.split, args.restart_speed)
        for g, name in enumerate(("restarting", "other slow", "moving")):
            sel = a["group"] == g
            if not sel.any():
                continue
            print(f"| {env} | {len(sel)} | {name} | {int(sel.sum())} | {a['ade'][sel].mean():.2f} | "
                  f"{a['fde'][sel].mean():.2f} | {a['min_fde'][sel].mean():.2f} | {a['moved'][sel].mean():.1f} | "
                  f"{a['forecast'][sel].mean():.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
