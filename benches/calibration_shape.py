"""The shape of IR-Pred's top-1 errors under its own Gaussians, and what a sigma table can still fix.

    python benches/calibration_shape.py --checkpoint reference --benchmark data_cache/highway [--split val]

For every environment cache under ``--benchmark``, each ground-truth point of the top-1 joint mode is
written in its agent's frame (along / across the agent's current heading, the frame the decoder's
sigma_x, sigma_y and rho live in) and whitened by that Gaussian. Per horizon (1, 3, 5 s) the script
prints the 1- and 2-sigma coverage as shipped (ideal 0.393 / 0.865), the kurtosis of the two whitened
components (3 for a Gaussian), and the coverage reached by the best extra factor on both sigmas
("one-axis", what ``irpred calibrate`` fits per cell) and by the best pair of factors on sigma_along and
sigma_across ("two-axis"), both fitted on the split itself and pooled over types and speeds, so the
figures are an upper bound of what either kind of table could reach there. If even the two-axis fit
leaves the coverage out of band, the errors are not Gaussian in shape (heavy tails) and no scaling of
the covariance can calibrate both the 1- and the 2-sigma ellipse.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from irpred._argtypes import positive_int
from irpred.data.dataset import SceneDataset
from irpred.predictor import Predictor
from irpred.scene import collate_scenes
from irpred.training.calibrate import COVERAGE_TARGETS

ENVS = ("intersection-v0", "roundabout-v0", "merge-v0")
HORIZON_STEPS = {"1 s": 9, "3 s": 29, "5 s": 49}
_GRID = np.geomspace(0.4, 2.5, 41)


def agent_frame_errors(predictor: Predictor, cache: Path, split: str) -> np.ndarray:
    """(P, 4): along / sigma_along, across / sigma_across, rho and the future step of every valid
    ground-truth point under the top-1 joint mode's Gaussians."""
    model = predictor.model.eval()
    loader = DataLoader(SceneDataset(cache, split), batch_size=32, shuffle=False, collate_fn=collate_scenes)
    rows = []
    with torch.no_grad():
        for batch in loader:
            pred = model(batch)
            b, n, _, t, _ = pred.loc.shape
            idx = pred.mode_probs().argmax(-1).view(b, 1, 1, 1, 1).expand(b, n, 1, t, 2)
            scale = pred.scale.gather(2, idx).squeeze(2).double()
            rho = pred.rho.gather(2, idx[..., 0]).squeeze(2).double()
            d = batch["future"][..., :2].double() - pred.means().gather(2, idx).squeeze(2).double()
            yaw = pred.anchor[..., 2].double()[..., None]
            c, s = torch.cos(yaw), torch.sin(yaw)
            u = (c * d[..., 0] + s * d[..., 1]) / scale[..., 0]
            v = (-s * d[..., 0] + c * d[..., 1]) / scale[..., 1]
            mask = batch["future_mask"] & pred.valid[..., None]
            step = torch.arange(t)[None, None].expand(b, n, t)
            rows.append(np.stack([u[mask].numpy(), v[mask].numpy(), rho[mask].numpy(), step[mask].numpy()], 1))
    return np.concatenate(rows).astype(np.float64)


def coverage(u: np.ndarray, v: np.ndarray, rho: np.ndarray, f_along: float, f_across: float) -> tuple[float, float]:
    a, b = u / f_along, v / f_across
    m2 = (a * a - 2.0 * rho * a * b + b * b) / (1.0 - rho * rho)
    return float(np.mean(m2 <= 1.0)), float(np.mean(m2 <= 4.0))


def _miss(c: tuple[float, float]) -> float:
    return (c[0] - COVERAGE_TARGETS[0]) ** 2 + (c[1] - COVERAGE_TARGETS[1]) ** 2


def fit_factors(u: np.ndarray, v: np.ndarray, rho: np.ndarray) -> tuple[float, tuple[float, float]]:
    """The best single factor on both sigmas and the best (along, across) pair, each minimising the
    squared misses of the 1- and 2-sigma coverage (what ``irpred calibrate`` minimises per cell)."""
    one = min(_GRID, key=lambda f: _miss(coverage(u, v, rho, f, f)))
    two = min(((fa, fx) for fa in _GRID for fx in _GRID), key=lambda p: _miss(coverage(u, v, rho, *p)))
    return float(one), (float(two[0]), float(two[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="reference")
    ap.add_argument("--benchmark", type=Path, default=Path("data_cache/highway"))
    ap.add_argument("--split", default="val", choices=("train", "val", "test"))
    ap.add_argument("--fit-points", type=positive_int, default=20000, help="points per horizon the grid fits use")
    args = ap.parse_args()
    torch.set_num_threads(1)
    predictor = Predictor.from_checkpoint(args.checkpoint)
    print(f"checkpoint {args.checkpoint}, split {args.split}; coverage as (inside 1 sigma, inside 2 sigma), "
          f"ideal ({COVERAGE_TARGETS[0]:.3f}, {COVERAGE_TARGETS[1]:.3f})\n")
    print("| env | horizon | points | shipped | kurtosis along / across | one-axis factor -> coverage | "
          "two-axis factors (along, across) -> coverage |")
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for env in ENVS:
        cache = args.benchmark / env
        if not cache.exists():
            continue
        err = agent_frame_errors(predictor, cache, args.split)
        for label, step in HORIZON_STEPS.items():
            r = err[err[:, 3] == step]
            u, v, rho = r[:, 0], r[:, 1], r[:, 2]
            z2 = (v - rho * u) / np.sqrt(1.0 - rho * rho)  # the whitened across component
            kurt = [float(np.mean(x**4) / np.mean(x**2) ** 2) for x in (u, z2)]
            fit = r[rng.permutation(len(r))[: args.fit_points]]
            one, two = fit_factors(fit[:, 0], fit[:, 1], fit[:, 2])
            now, c1, c2 = coverage(u, v, rho, 1, 1), coverage(u, v, rho, one, one), coverage(u, v, rho, *two)
            print(f"| {env} | {label} | {len(r):,} | {now[0]:.3f} / {now[1]:.3f} | {kurt[0]:.0f} / {kurt[1]:.0f} | "
                  f"{one:.2f} -> {c1[0]:.3f} / {c1[1]:.3f} | ({two[0]:.2f}, {two[1]:.2f}) -> "
                  f"{c2[0]:.3f} / {c2[1]:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
