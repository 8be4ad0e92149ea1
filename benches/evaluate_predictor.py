"""IR-Pred against constant velocity per environment of the built-in benchmark (issue 9's targets).

    python benches/evaluate_predictor.py --checkpoint reference --benchmark data_cache/highway \\
        [--heldout data_cache/highway_heldout] [--split test] [--json out.json] [--markdown out.md]

For every environment cache under ``--benchmark`` (and ``--heldout``, a benchmark generated with another
seed, every split of it unseen), the whole split is scored (``irpred.training.trainer.evaluate_checkpoint``)
and one row per (environment, subset) is printed as Markdown. A held-out cache's splits are scored
together, as one set of scenes. (Until session 38 each split was scored on its own and the figures
averaged, weighted by the split's ``num_agents``: exact for ADE@1s only, and no pooled median or recall;
a split without a class gave a NaN recall. The README's held-out rows were measured again pooled.)
The columns: top-1 ADE at 1/3/5 s and its gain over
constant velocity, minADE@5s (marginal, K = 6) and the best joint mode's ADE@5s, the AV's ADE@5s against
the other agents', 1- and 2-sigma coverage at 1/3/5 s, NLL, the implied |acceleration| medians, intention
accuracies and recalls, and the share of scenes whose top-1 joint mode is the scene's best; then the
predicted collision rates (``collision_rate``, ``collision_rate_true``: TrajectoryMetrics). The JSON holds
every metric and the confusion matrices.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from irpred.data.dataset import SceneDataset
from irpred.model import DataConfig
from irpred.predictor import reference_checkpoint_path
from irpred.training.checkpoint import load_checkpoint
from irpred.training.trainer import evaluate_checkpoint

ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")


def evaluate_env(checkpoint: Path, cache: Path, splits: tuple[str, ...]) -> dict[str, Any]:
    """Metrics of the checkpoint and of constant velocity over the scenes of ``splits`` of one cache,
    scored together (a held-out cache passes all three; splits that hold no scenes are left out)."""
    ckpt = load_checkpoint(checkpoint)
    # a small held-out cache may lack a split; every other error is raised (a `except ValueError` here
    # dropped a split that failed for any reason, a cache of another dt for one, from the figures,
    # session 38)
    present = tuple(s for s in splits if len(SceneDataset(cache, split=s)))
    if not present:
        raise ValueError(f"{cache}: none of the splits {', '.join(splits)} holds scenes")
    cfg = dataclasses.replace(ckpt.config, data=DataConfig(source="cache", path=str(cache), max_eval_samples=0))
    return evaluate_checkpoint(checkpoint, split=present, config=cfg, progress=False)


def _row(env: str, subset: str, r: dict[str, Any]) -> str:
    o, c = r["irpred"], r["constant_velocity"]
    gain = 100.0 * (1.0 - o["ade_5s"] / c["ade_5s"])
    cells = [env, subset, f"{int(r['samples']['count']):,}",
             f"{o['ade_1s']:.3f} / {c['ade_1s']:.3f}", f"{o['ade_3s']:.3f} / {c['ade_3s']:.3f}",
             f"{o['ade_5s']:.3f} / {c['ade_5s']:.3f}", f"**{gain:.1f} %**",
             f"{o['min_ade_5s']:.3f} / {o['joint_min_ade_5s']:.3f}",
             f"{o['av_ade_5s']:.2f} / {o['other_ade_5s']:.2f}",
             " / ".join(f"{o[f'cal_1sigma_{h}s']:.2f}" for h in (1, 3, 5)),
             " / ".join(f"{o[f'cal_2sigma_{h}s']:.2f}" for h in (1, 3, 5)),
             f"{o['nll']:.2f}",
             f"{o['accel_median_pred']:.2f} / {o['accel_median_true']:.2f}",
             f"{o.get('lat_acc', float('nan')):.2f} ({o.get('lat_recall_left', float('nan')):.2f}, "
             f"{o.get('lat_recall_right', float('nan')):.2f})",
             f"{o.get('lon_acc', float('nan')):.2f}",
             f"{o['joint_best_share']:.2f}"]
    return "| " + " | ".join(cells) + " |"


HEADER = ("| env | subset | scenes | ADE@1s ours / CV [m] | ADE@3s ours / CV | ADE@5s ours / CV | ADE@5s below CV "
          "| minADE@5s marginal / best joint | AV / other ADE@5s | inside 1σ at 1/3/5 s | inside 2σ at 1/3/5 s "
          "| NLL | median \\|a\\| pred / true [m/s²] | lateral acc. (recall L, R) | longitudinal acc. "
          "| top-1 is best joint mode |\n|" + "---|" * 16)


def confusion_tables(results: list[dict[str, Any]], title: str) -> str:
    """The lateral and longitudinal confusion matrices (rows: label, columns: prediction), summed."""
    out = []
    for head, classes in (("lat", ("left", "straight", "right")), ("lon", ("accelerate", "constant", "decelerate"))):
        cm = [[sum(r["irpred"].get(f"{head}_cm_{i}_{j}", 0.0) for r in results) for j in range(3)] for i in range(3)]
        name = "lateral" if head == "lat" else "longitudinal"
        out.append(f"{name} intention, {title} (rows: rule label, columns: predicted; recall in the last column)\n")
        out.append("| label \\ predicted | " + " | ".join(classes) + " | recall |")
        out.append("|---|---|---|---|---|")
        for i, c in enumerate(classes):
            total = sum(cm[i])
            recall = cm[i][i] / total if total else float("nan")
            out.append(f"| {c} | " + " | ".join(f"{int(v):,}" for v in cm[i]) + f" | {recall:.2f} |")
        correct = sum(cm[i][i] for i in range(3))
        out.append(f"\naccuracy {correct / max(sum(map(sum, cm)), 1):.3f}\n")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="reference")
    ap.add_argument("--benchmark", type=Path, default=Path("data_cache/highway"))
    ap.add_argument("--heldout", type=Path, default=None, help="a benchmark generated with another seed")
    ap.add_argument("--split", default="test", choices=("val", "test"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args(argv)
    ckpt = (reference_checkpoint_path() / "model.safetensors" if args.checkpoint == "reference"
            else Path(args.checkpoint))
    start = time.perf_counter()
    results: dict[str, dict[str, Any]] = {}
    lines = [HEADER]
    for env in ENVS:
        results[f"{env}/{args.split}"] = r = evaluate_env(ckpt, args.benchmark / env, (args.split,))
        lines.append(_row(env, f"{args.split} split", r))
        if args.heldout is not None:
            results[f"{env}/heldout"] = r = evaluate_env(ckpt, args.heldout / env, ("train", "val", "test"))
            lines.append(_row(env, "held-out seed", r))
    lines += ["", "Predicted collision rate: share of scenes in which two agents' boxes overlap at a scored step "
              "up to 5 s (pairs touching now left out), under the top-1 joint mode, constant velocity and the "
              "ground truth", "", "| env | subset | IR-Pred top-1 | constant velocity | ground truth |",
              "|---|---|---|---|---|"]
    for key, r in results.items():
        env, subset = key.split("/")
        o, c = r["irpred"], r["constant_velocity"]
        lines.append(f"| {env} | {'held-out seed' if subset == 'heldout' else f'{subset} split'} | "
                     f"{o.get('collision_rate', float('nan')):.3f} | {c.get('collision_rate', float('nan')):.3f} | "
                     f"{o.get('collision_rate_true', float('nan')):.3f} |")
    lines += ["", confusion_tables([r for k, r in results.items() if k.endswith(f"/{args.split}")],
                                   f"all three environments, {args.split} split")]
    table = "\n".join(lines)
    print(table)
    print(f"({time.perf_counter() - start:.0f} s)", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    if args.markdown:
        args.markdown.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
