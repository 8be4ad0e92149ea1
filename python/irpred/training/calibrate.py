"""Post-hoc calibration of the predicted covariances (``irpred calibrate``).

The top-1 joint mode's Gaussians are what the evaluation's coverage and the planner's risk read. After
training, a factor on sigma is fitted per history-encoder group (agent type), speed band (the agent's
current speed) and future step on the *validation* split: for each cell the factor s minimises
(c1(s) - 0.393)^2 + (c2(s) - 0.865)^2, where c1 and c2 are the shares of ground-truth points inside the
1- and 2-sigma ellipses of the top-1 Gaussian scaled by s (the chi-square(2) values of an ideal fit).
Cells with fewer than ``min_points`` points take the fit of their group over all speeds at that step.
The table is written into the checkpoint as the model buffer ``sigma_calibration`` (the model config
gains ``sigma_calibration: true``), so every consumer of the checkpoint gets calibrated covariances.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader
from tqdm import tqdm

from irpred.model import IRPred
from irpred.scene import collate_scenes
from irpred.training.checkpoint import load_checkpoint, save_checkpoint

__all__ = ["COVERAGE_TARGETS", "fit_scale", "calibrate_checkpoint"]

COVERAGE_TARGETS = (1.0 - np.exp(-0.5), 1.0 - np.exp(-2.0))  # 0.393, 0.865: chi-square(2) at 1 and 4
_GRID = np.geomspace(0.05, 20.0, 600)


def fit_scale(maha2: np.ndarray) -> float:
    """The sigma factor that brings the 1- and 2-sigma coverage of squared Mahalanobis distances
    ``maha2`` (of the unscaled Gaussians) closest to the ideal (least squares over a log grid)."""
    if maha2.size == 0:
        return 1.0
    values = np.sort(maha2)
    c1 = np.searchsorted(values, _GRID ** 2, side="right") / values.size
    c2 = np.searchsorted(values, 4.0 * _GRID ** 2, side="right") / values.size
    cost = (c1 - COVERAGE_TARGETS[0]) ** 2 + (c2 - COVERAGE_TARGETS[1]) ** 2
    return float(_GRID[int(np.argmin(cost))])


def _top1_mahalanobis(model: IRPred, loader: DataLoader[Any], progress: bool
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Squared Mahalanobis distances of the ground truth under the top-1 Gaussians, with each point's
    group, speed band and step."""
    maha_all, groups, bands, steps = [], [], [], []
    with torch.no_grad():
        for batch in tqdm(loader, desc="calibrate", leave=False, disable=not progress):
            pred = model(batch)
            b, n, k, t, _ = pred.loc.shape
            top = pred.mode_probs().argmax(-1)
            idx = top.view(b, 1, 1, 1, 1).expand(b, n, 1, t, 2)
            mean = pred.means().gather(2, idx).squeeze(2).double()
            cov = pred.covariances().gather(2, idx[..., None].expand(b, n, 1, t, 2, 2)).squeeze(2).double()
            diff = (batch["future"][..., :2].double() - mean)[..., None]
            maha = (diff.transpose(-1, -2) @ torch.linalg.solve(cov, diff)).squeeze(-1).squeeze(-1)
            mask = batch["future_mask"] & pred.valid[..., None]
            hist = batch["history"]
            anchor = hist[:, :, -1, 2]
            c, s = torch.cos(anchor), torch.sin(anchor)
            v = hist[:, :, -1, 3:5]
            v_local = torch.stack((c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]), -1)
            group, band = model.calibration_cells(batch["agent_type"].clamp_min(0), v_local)
            maha_all.append(maha[mask].numpy())
            groups.append(group[:, :, None].expand(b, n, t)[mask].numpy())
            bands.append(band[:, :, None].expand(b, n, t)[mask].numpy())
            steps.append(torch.arange(t)[None, None].expand(b, n, t)[mask].numpy())
    return (np.concatenate(maha_all), np.concatenate(groups), np.concatenate(bands), np.concatenate(steps))


def calibrate_checkpoint(path: str | Path, out: str | Path, *, split: str = "val", min_points: int = 300,
                         progress: bool = True, data: str | Path | None = None) -> dict[str, Any]:
    """Fit the sigma table of the checkpoint at ``path`` on ``split`` of its data (or of the scene cache
    ``data``) and write the calibrated checkpoint to ``out`` (``.safetensors``). The written config keeps
    the checkpoint's own data section (what it was trained on); the summary, also stored in the
    checkpoint's state, names the cache the fit read. Returns the summary of the fit."""
    from irpred.training.trainer import build_datasets

    if min_points < 1:
        raise ValueError(f"min_points must be >= 1, got {min_points}")
    ckpt = load_checkpoint(path)
    if ckpt.config.model.arch != "irpred":
        raise ValueError(f"{path}: the sigma table is IR-Pred's; model.arch is {ckpt.config.model.arch!r}")
    model_cfg = dataclasses.replace(ckpt.config.model, sigma_calibration=True)
    config = dataclasses.replace(ckpt.config, model=model_cfg)
    model = IRPred(model_cfg)
    weights = {k: v for k, v in ckpt.model_state.items() if k != "sigma_calibration"}
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if unexpected or set(missing) - {"sigma_calibration"}:
        raise ValueError(f"{path}: weights do not match its config (missing {missing[:5]}, unexpected "
                         f"{unexpected[:5]})")
    model.eval()
    fit_config = config
    if data is not None:
        fit_config = dataclasses.replace(config, data=dataclasses.replace(config.data, source="cache",
                                                                          path=str(data)))
    ds = build_datasets(fit_config, splits=(split,), progress=progress)[split]
    loader = DataLoader(ds, batch_size=config.train.batch_size, shuffle=False, collate_fn=collate_scenes)
    maha, group, band, step = _top1_mahalanobis(model, loader, progress)
    table = model.sigma_calibration.clone()
    g_count, b_count, t_count = table.shape
    fitted = fallback = 0
    for g in range(g_count):
        in_group = group == g
        if not in_group.any():
            continue
        for t in range(t_count):
            at = in_group & (step == t)
            pooled = fit_scale(maha[at]) if at.sum() >= min_points else 1.0
            for b in range(b_count):
                cell = at & (band == b)
                if cell.sum() >= min_points:
                    table[g, b, t] = fit_scale(maha[cell])
                    fitted += 1
                else:
                    table[g, b, t] = pooled
                    fallback += 1
    model.sigma_calibration.copy_(table)
    state = dict(ckpt.state)
    state["calibration"] = {"split": split, "points": int(maha.size), "cells_fitted": fitted,
                            "cells_pooled": fallback, "min_points": min_points,
                            "source": str(ckpt.path),
                            "data": str(fit_config.data.path) if fit_config.data.source == "cache" else "synthetic"}
    save_checkpoint(out, model.state_dict(), config, state=state)
    return state["calibration"] | {"scale_min": float(table.min()), "scale_max": float(table.max())}
