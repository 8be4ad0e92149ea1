"""A picture of one scene: map, histories, futures, agent boxes by type, intention labels; optionally a
model's prediction over it (every mode's mean path, shaded by its probability, and the top mode's
2-sigma ellipses at each whole second)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from irpred.data.config import SceneConfig
from irpred.scene import AGENT_TYPES, LATERAL, LONGITUDINAL, MAP_TYPES, UNLABELLED, Scene

if TYPE_CHECKING:
    from irpred.prediction import ScenePrediction

_MAP_STYLE: dict[str, dict[str, Any]] = {
    "lane_centerline": dict(color="0.75", lw=0.8, ls="--"), "road_edge": dict(color="0.2", lw=1.4),
    "lane_divider": dict(color="0.55", lw=0.8, ls=":"), "unknown": dict(color="0.85", lw=0.6)}
_TYPE_COLOR = dict(zip(AGENT_TYPES, ("tab:blue", "tab:cyan", "tab:brown", "tab:olive", "tab:purple", "tab:green",
                                     "tab:pink", "tab:gray"), strict=True))
_AV_COLOR = "tab:red"


def _label(code: np.ndarray) -> str:
    lat = "?" if code[0] == UNLABELLED else LATERAL[code[0]]
    lon = "?" if code[1] == UNLABELLED else LONGITUDINAL[code[1]]
    return f"{lat}/{lon}"


def draw_prediction(ax: Any, scene: Scene, prediction: ScenePrediction, *, color: str | None = None,
                    sigmas: float = 2.0, label: str | None = None, dt: float = SceneConfig.dt) -> None:
    """Overlay ``prediction`` (world frame, as :meth:`irpred.Predictor.predict` returns it) on an axis
    that shows ``scene`` in its AV frame: each mode's mean path with an alpha of its probability, and
    the most probable mode's ``sigmas``-sigma ellipses every whole second (``dt``: the prediction's
    step). ``color`` None: each agent in its scene colour."""
    from matplotlib.patches import Ellipse

    probs = np.asarray(prediction.mode_probs, dtype=np.float64)
    top = int(np.argmax(probs))
    steps_per_s = max(int(round(1.0 / dt)), 1)
    rot = np.array([[np.cos(scene.origin[2]), -np.sin(scene.origin[2])],
                    [np.sin(scene.origin[2]), np.cos(scene.origin[2])]])
    first = True
    for i in np.flatnonzero(prediction.valid):
        c = color or (_AV_COLOR if i == 0 else _TYPE_COLOR[AGENT_TYPES[scene.agent_type[i]]])
        for k in range(prediction.means.shape[1]):
            xy, _ = scene.from_world(prediction.means[i, k])
            alpha = 0.25 + 0.75 * float(probs[k] / probs.max())
            labelled = first and k == top
            ax.plot(xy[:, 0], xy[:, 1], color=c, lw=1.6 if k == top else 0.8, alpha=alpha,
                    label=label if labelled else None)
            first = first and not labelled
        xy, _ = scene.from_world(prediction.means[i, top])
        cov = rot.T @ prediction.covariances[i, top] @ rot  # world -> AV frame
        for t in range(steps_per_s - 1, xy.shape[0], steps_per_s):
            vals, vecs = np.linalg.eigh(cov[t])
            w, h = 2.0 * sigmas * np.sqrt(np.maximum(vals, 0.0))
            angle = float(np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1])))
            ax.add_patch(Ellipse(tuple(xy[t]), float(h), float(w), angle=angle, fill=False, ec=c, lw=0.6,
                                 alpha=0.6))


def image_formats() -> list[str]:
    """The file suffixes (without the dot) matplotlib's Agg canvas writes, sorted."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return sorted(FigureCanvasAgg.get_supported_filetypes())


def plot_scene(scene: Scene, out: str | Path, title: str | None = None,
               prediction: ScenePrediction | None = None, prediction_label: str = "prediction") -> Path:
    """Draw ``scene`` in the AV frame and save it to ``out`` (format from the suffix); with
    ``prediction``, its modes and top-mode 2-sigma ellipses over it (:func:`draw_prediction`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    # checked before anything is drawn or created: "pic" came back as a path that did not exist
    # (matplotlib wrote pic.png), ".xyz" failed after making the folders and left the figure open
    out = Path(out)
    formats = image_formats()
    if out.suffix.lower().lstrip(".") not in formats:
        raise ValueError(f"out: {out} must end in an image suffix ({', '.join('.' + f for f in formats)})")
    if out.is_dir():  # "[Errno 21] Is a directory", exit 1, after drawing (session 33)
        raise ValueError(f"out: {out} is a folder, not a file")
    fig, ax = plt.subplots(figsize=(8, 8))
    try:
        _draw_scene(ax, scene, title, prediction, prediction_label)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out


def _draw_scene(ax: Any, scene: Scene, title: str | None, prediction: ScenePrediction | None,
                prediction_label: str) -> None:
    from matplotlib.patches import Polygon

    for line, kind, mask in zip(scene.map_polylines, scene.map_type, scene.map_mask, strict=True):
        if mask.any():
            ax.plot(line[mask, 0], line[mask, 1], **_MAP_STYLE[MAP_TYPES[kind]])
    seen_types = set()
    for i in np.flatnonzero(scene.agent_mask):
        kind = AGENT_TYPES[scene.agent_type[i]]
        color = _AV_COLOR if i == 0 else _TYPE_COLOR[kind]
        hist, hmask = scene.history[i], scene.history_mask[i]
        fut, fmask = scene.future[i], scene.future_mask[i]
        ax.plot(hist[hmask, 0], hist[hmask, 1], color=color, lw=2.0, alpha=0.9)
        ax.plot(fut[fmask, 0], fut[fmask, 1], color=color, lw=1.2, ls="--", alpha=0.8)
        if hmask[-1]:
            x, y, yaw, _, _, length, width = hist[-1]
            c, s = np.cos(yaw), np.sin(yaw)
            corners = np.array([[length / 2, width / 2], [length / 2, -width / 2], [-length / 2, -width / 2],
                                [-length / 2, width / 2]]) @ np.array([[c, s], [-s, c]]) + [x, y]
            label = "AV" if i == 0 else (kind if kind not in seen_types else None)
            seen_types.add(kind)
            ax.add_patch(Polygon(corners, closed=True, fc=color, ec="k", lw=0.6, alpha=0.8, label=label))
            ax.annotate(_label(scene.intention[i]), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7)
    if prediction is not None:
        draw_prediction(ax, scene, prediction, label=f"{prediction_label}: modes, top mode 2-sigma")
    meta = scene.meta
    crash = f", crash in {meta.collision_time:.1f} s" if meta.collision_time is not None else ""
    ax.set_title(title or f"{meta.scenario_id} frame {meta.frame} [{meta.split}] "
                 f"{'ACCIDENT' if meta.accident else 'normal'}{crash}", fontsize=9)
    ax.plot([], [], color="k", lw=2.0, label="history (2 s)")
    ax.plot([], [], color="k", lw=1.2, ls="--", label="future (5 s)")
    ax.set_xlabel("x [m] (AV frame, forward)")
    ax.set_ylabel("y [m] (left)")
    ax.set_aspect("equal")
    valid_xy = np.concatenate([scene.history[scene.history_mask][:, :2], scene.future[scene.future_mask][:, :2]])
    lo, hi = valid_xy.min(axis=0) - 10.0, valid_xy.max(axis=0) + 10.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.2)
