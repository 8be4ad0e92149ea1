"""The report's figures (matplotlib, Agg): ADE vs horizon per subset, calibration curves, intention
confusion matrices and a page of example scenes. Each function writes one PNG (or any format the suffix
names) and returns its path."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from irpred.evaluation.records import EvaluationRecords, Metric
from irpred.scene import LATERAL, LONGITUDINAL, MAP_TYPES, Scene

__all__ = ["plot_ade_vs_horizon", "plot_calibration", "plot_confusion", "plot_examples"]

DEFAULT_SUBSETS: tuple[str, ...] = ("all", "normal", "accident", "left", "straight", "right")
#: nominal probabilities of the calibration curve (central regions of the 2-D Gaussian)
CALIBRATION_LEVELS = np.round(np.concatenate((np.arange(0.05, 0.951, 0.05), [0.97, 0.99])), 4)
_ONE_SIGMA, _TWO_SIGMA = 1 - math.exp(-0.5), 1 - math.exp(-2.0)
_MAP_COLOR = {"road_edge": "0.35", "lane_centerline": "0.8", "lane_divider": "0.65", "unknown": "0.88"}
_DPI = 110


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    plt = _pyplot()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=_DPI, bbox_inches="tight")
    plt.close(fig)
    return out


def _grid(count: int, cols: int, size: tuple[float, float]) -> tuple[Any, list[Any]]:
    plt = _pyplot()
    cols = max(1, min(cols, count))
    rows = max(1, math.ceil(count / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def plot_ade_vs_horizon(results: Mapping[str, Mapping[str, Mapping[str, Metric]]], path: str | Path, *,
                        subsets: Sequence[str] = DEFAULT_SUBSETS, labels: Mapping[str, str] | None = None) -> Path:
    """One panel per subset (those some model has), top-1 ADE against the horizon, a line per model with
    its bootstrap interval as a band."""
    labels = labels or {}
    shown = [s for s in subsets if any(s in subs for subs in results.values())]
    if not results or not shown:
        raise ValueError(f"plot_ade_vs_horizon: no model has any of the subsets {list(subsets)}")
    fig, axes = _grid(len(shown), 3, (4.2, 3.3))
    for ax, subset in zip(axes, shown):
        for model, subs in results.items():
            metrics = subs.get(subset, {})
            hs = sorted((float(n[4:-1]), n) for n in metrics if n.startswith("ade_") and n.endswith("s"))
            if not hs:
                continue
            x = np.array([h for h, _ in hs])
            ms = [metrics[n] for _, n in hs]
            y = np.array([m.value for m in ms])
            if not np.isfinite(y).any():
                continue
            (line,) = ax.plot(x, y, marker="o", ms=3, lw=1.4, label=labels.get(model, model))
            lo, hi = np.array([m.low for m in ms]), np.array([m.high for m in ms])
            ok = np.isfinite(lo) & np.isfinite(hi)
            if ok.any():
                ax.fill_between(x[ok], lo[ok], hi[ok], color=line.get_color(), alpha=0.18, lw=0)
        n = next((subs[subset]["num_agents"].value for subs in results.values()
                  if subset in subs and "num_agents" in subs[subset]), None)
        ax.set_title(subset + (f" ({int(n)} agents)" if n is not None else ""), fontsize=9)
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel("ADE [m]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("Top-1 ADE against the horizon (bands: 95 % bootstrap interval over scenes)", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_calibration(records_by_model: Mapping[str, EvaluationRecords], path: str | Path, *,
                     subset: str = "all", labels: Mapping[str, str] | None = None,
                     levels: Sequence[float] | np.ndarray = CALIBRATION_LEVELS) -> Path:
    """Left: coverage of the top-1 Gaussians against the nominal probability (the diagonal is ideal);
    right: the 1- and 2-sigma coverage at each future step."""
    labels = labels or {}
    if not records_by_model:
        raise ValueError("plot_calibration: records_by_model is empty")
    levels = np.asarray(levels, dtype=np.float64)
    plt = _pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    left.plot([0, 1], [0, 1], color="0.5", ls="--", lw=1, label="ideal")
    for model, rec in records_by_model.items():
        cov = rec.coverage(levels, subset=subset)
        if not np.isfinite(cov).any():
            continue
        (line,) = left.plot(levels, cov, marker=".", lw=1.3, label=labels.get(model, model))
        maha = rec.columns["maha"][rec.subset_mask(subset)]
        valid = np.isfinite(maha)
        count = valid.sum(0)
        t = np.arange(1, maha.shape[1] + 1) * rec.dt
        with np.errstate(invalid="ignore", divide="ignore"):
            inside1 = np.where(count > 0, ((maha <= 1.0) & valid).sum(0) / np.maximum(count, 1), np.nan)
            inside2 = np.where(count > 0, ((maha <= 4.0) & valid).sum(0) / np.maximum(count, 1), np.nan)
        right.plot(t, inside2, color=line.get_color(), lw=1.3, label=f"{labels.get(model, model)} 2σ")
        right.plot(t, inside1, color=line.get_color(), lw=1.0, ls=":", label=f"{labels.get(model, model)} 1σ")
    left.set_xlabel("nominal probability of the central region")
    left.set_ylabel("observed coverage")
    left.set_xlim(0, 1)
    left.set_ylim(0, 1)
    left.set_aspect("equal")
    left.grid(alpha=0.3)
    left.legend(fontsize=7, loc="upper left")
    left.set_title(f"Calibration of the top-1 mode ({subset})", fontsize=9)
    for level in (_ONE_SIGMA, _TWO_SIGMA):
        right.axhline(level, color="0.5", ls="--", lw=0.8)
    right.set_xlabel("horizon [s]")
    right.set_ylabel("coverage")
    right.set_ylim(0, 1)
    right.grid(alpha=0.3)
    right.legend(fontsize=6, ncol=2, loc="lower left")
    right.set_title(f"1σ / 2σ coverage per step (ideal {_ONE_SIGMA:.3f} / {_TWO_SIGMA:.3f})", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_confusion(records_by_model: Mapping[str, EvaluationRecords], path: str | Path, *, head: str = "lat",
                   subset: str = "all", labels: Mapping[str, str] | None = None) -> Path:
    """Intention confusion matrices (true x predicted, shaded by row share, counts written), one panel per
    model with that head; raises ValueError when no model has one."""
    labels = labels or {}
    flag = {"lat": "has_lat_head", "lon": "has_lon_head"}.get(head)
    if flag is None:
        raise ValueError(f"plot_confusion: head must be 'lat' or 'lon', got {head!r}")
    models = [m for m, rec in records_by_model.items() if getattr(rec, flag)]
    if not models:
        raise ValueError(f"plot_confusion: no model has a {'lateral' if head == 'lat' else 'longitudinal'} "
                         "intention head")
    classes = LATERAL if head == "lat" else LONGITUDINAL
    fig, axes = _grid(len(models), 4, (3.4, 3.2))
    for ax, model in zip(axes, models):
        cm = records_by_model[model].confusion(head, subset=subset)
        rows = cm.sum(1, keepdims=True)
        share = np.where(rows > 0, cm / np.maximum(rows, 1), 0.0)
        ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
        for i in range(3):
            for j in range(3):
                ax.text(j, i, f"{cm[i, j]}\n{100 * share[i, j]:.0f}%", ha="center", va="center", fontsize=7,
                        color="white" if share[i, j] > 0.6 else "black")
        ax.set_xticks(range(3), classes, fontsize=7)
        ax.set_yticks(range(3), classes, fontsize=7)
        ax.set_xlabel("predicted", fontsize=8)
        ax.set_ylabel("true", fontsize=8)
        total = int(cm.sum())
        acc = np.trace(cm) / total if total else float("nan")
        ax.set_title(f"{labels.get(model, model)}\nacc {acc:.3f} ({total} agents)", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _numpy(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


def _ellipse(ax: Any, mean: np.ndarray, cov: np.ndarray, color: Any, alpha: float) -> None:
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.maximum(vals, 0.0)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    # 2 sigma: full axes of 2 * 2 * sqrt(eigenvalue)
    ax.add_patch(Ellipse(tuple(mean), 4 * math.sqrt(vals[1]), 4 * math.sqrt(vals[0]), angle=angle, fill=False,
                         color=color, lw=0.7, alpha=alpha, zorder=3))


def plot_examples(scenes: Sequence[Scene], predictions: Mapping[str, Sequence[Any]], path: str | Path, *,
                  labels: Mapping[str, str] | None = None, ellipse_every_s: float = 1.0, dt: float = 0.1,
                  cols: int = 2, radius: float | None = 45.0) -> Path:
    """A page of example scenes: map, each agent's history (solid black) and ground truth (dashed black),
    each model's modes (opacity by probability) and 2-sigma ellipses of its top mode every
    ``ellipse_every_s`` (``dt``: the prediction's step). ``predictions[model][i]`` is scene i's prediction
    as a batch of one (a :class:`irpred.model.Prediction` of ``model(collate_scenes([scene]))`` or
    anything with ``means()``, ``covariances()``, ``mode_probs()`` and ``valid``), in the scene's AV frame.
    ``radius`` [m]: draw the window of that half-width around the AV and the agents whose current position
    lies in it (a whole intersection at once hides every prediction); None: every agent, the whole scene."""
    labels = labels or {}
    if not scenes:
        raise ValueError("plot_examples: no scenes")
    for model, preds in predictions.items():
        if len(preds) != len(scenes):
            raise ValueError(f"plot_examples: predictions[{model!r}] has {len(preds)} entries for {len(scenes)} "
                             "scenes")
    plt = _pyplot()
    cmap = plt.get_cmap("tab10")

    def colors(c: int) -> Any:  # tab10 without red (the AV's marker) and green-grey clashes
        return cmap((0, 1, 2, 4, 5, 6, 8, 9)[c % 8])

    fig, axes = _grid(len(scenes), cols, (6.0, 5.2))
    for i, (ax, scene) in enumerate(zip(axes, scenes)):
        for line, kind, mask in zip(scene.map_polylines, scene.map_type, scene.map_mask):
            if mask.any():
                ax.plot(line[mask, 0], line[mask, 1], color=_MAP_COLOR.get(MAP_TYPES[kind], "0.85"), lw=0.7,
                        zorder=1)
        n = scene.num_agents
        points = []
        near = scene.agent_mask.copy()
        if radius is not None:
            cur = scene.history[:, -1, :2]
            near &= scene.history_mask[:, -1] & (np.abs(cur) <= radius).all(-1)
            near[0] = scene.agent_mask[0]
        for a in np.flatnonzero(near):
            hist, hm = scene.history[a], scene.history_mask[a]
            fut, fm = scene.future[a], scene.future_mask[a]
            ax.plot(hist[hm, 0], hist[hm, 1], color="k", lw=1.6, zorder=4, label="history" if a == 0 else None)
            ax.plot(fut[fm, 0], fut[fm, 1], color="k", lw=1.2, ls="--", zorder=4,
                    label="ground truth" if a == 0 else None)
            if hm[-1]:
                ax.plot(*hist[-1, :2], marker="s" if a == 0 else "o", ms=5 if a == 0 else 3,
                        color="tab:red" if a == 0 else "k", zorder=5)
            points += [hist[hm, :2], fut[fm, :2]]
        for c, (model, preds) in enumerate(predictions.items()):
            pred = preds[i]
            means = _numpy(pred.means())[0]  # (N, K, T, 2)
            covs = _numpy(pred.covariances())[0]
            probs = _numpy(pred.mode_probs())[0]
            valid = _numpy(pred.valid)[0].astype(bool)
            top = int(np.argmax(probs))
            color = colors(c)
            every = max(1, int(round(ellipse_every_s / dt)))
            for a in np.flatnonzero(valid[:n] & near):
                for k in range(means.shape[1]):
                    alpha = 0.25 + 0.7 * float(probs[k]) / float(probs.max())
                    ax.plot(means[a, k, :, 0], means[a, k, :, 1], color=color, lw=1.3 if k == top else 0.8,
                            alpha=alpha, zorder=3,
                            label=labels.get(model, model) if (a == 0 and k == top) else None)
                for t in range(every - 1, means.shape[2], every):
                    _ellipse(ax, means[a, top, t], covs[a, top, t], color, 0.7)
                points.append(means[a, top])
        xy = np.concatenate([p for p in points if len(p)]) if points else np.zeros((1, 2))
        lo, hi = xy.min(0) - 8.0, xy.max(0) + 8.0
        if radius is not None:
            lo, hi = np.maximum(lo, -radius - 10.0), np.minimum(hi, radius + 10.0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.grid(alpha=0.2)
        meta = scene.meta
        ax.set_title(f"{meta.scenario_id} @ {meta.frame} ({'accident' if meta.accident else 'normal'})", fontsize=8)
        ax.set_xlabel("x [m] (AV frame)", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
    axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle("Example scenes: modes of each model (opacity: probability) and 2σ ellipses of the top mode",
                 fontsize=10)
    fig.tight_layout()
    return _save(fig, path)
