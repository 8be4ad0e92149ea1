"""Pictures of a closed-loop episode: a video of every cycle (GIF, or MP4 with the ``video`` extra)
and a one-page summary PNG.

Each frame shows the road (lane centrelines and edges), every vehicle at its heading, the
predicted futures of the scored agents (the 3 most probable joint modes; 2-sigma ellipses every second
for the most probable one), the
candidate fan coloured by cost (red: below the best validity level; light grey: not scored, because
its planner terms alone proved it could not be chosen), and the chosen trajectory, so
that a person can see why the planner chose what it chose. Drawing happens after the episode, from
recorded snapshots, so it never slows the loop it shows.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from irpred._atomic import replace_atomically

__all__ = ["EpisodeRecorder", "VIDEO_SUFFIXES", "check_video_path"]

# What a recorded episode can be written as: a GIF (Pillow, which matplotlib brings) or an H.264 MP4
# (ffmpeg from the imageio-ffmpeg package: `pip install "irpred[video]"`). The MP4 keeps every colour
# of the fan (a GIF frame has 128) and is smaller: the demo's episode 0.47 MB against 1.16 MB.
VIDEO_SUFFIXES = (".gif", ".mp4")
_VIDEO_EXTRA = 'pip install "irpred[video]"'
# H.264 in yuv420p needs even sides; ffmpeg's encoders work in 16-pixel macro blocks, so frames are
# padded (white) to a multiple of 16 rather than rescaled.
_MACRO_BLOCK = 16


def check_video_path(path: Path, what: str = "video") -> None:
    """Raise ``ValueError`` naming ``what`` unless ``path`` can be written as a video here: its
    suffix is one of :data:`VIDEO_SUFFIXES`, and for ``.mp4`` the ``imageio-ffmpeg`` package is
    installed. Called before an episode runs, so that a run never drives and then fails to write."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{what}: {path} must end in one of {', '.join(VIDEO_SUFFIXES)}, "
                         f"got {suffix or 'no suffix'!r}")
    if suffix == ".mp4":
        _ffmpeg(what)


def _ffmpeg(what: str) -> Any:
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ValueError(f"{what}: writing .mp4 needs the imageio-ffmpeg package ({_VIDEO_EXTRA}); "
                         "or write a .gif") from None
    return imageio_ffmpeg


def _check_suffix(path: Path, suffix: str, what: str) -> None:
    """write_gif('x.png') wrote GIF bytes into a .png; write_mp4('y.gif') died in ffmpeg (broken pipe)."""
    if path.suffix.lower() != suffix:
        raise ValueError(f"{what}: {path} must end in {suffix}")


def _check_fps(fps: Any, what: str) -> None:
    """A finite frame rate up to 1,000 (a GIF stores whole milliseconds per frame: above that the
    duration is 0 and players use their own; NaN failed as a conversion error)."""
    if isinstance(fps, bool) or not isinstance(fps, (int, float, np.integer, np.floating)) \
            or not 0 < fps <= 1000:
        raise ValueError(f"{what}: fps must be a number in (0, 1000], got {fps!r}")


def _padded(image: np.ndarray) -> np.ndarray:
    """``image`` (H, W, channels) padded with opaque white at the bottom and right to multiples of
    the macro block."""
    h, w = image.shape[:2]
    ph, pw = -h % _MACRO_BLOCK, -w % _MACRO_BLOCK
    if ph == 0 and pw == 0:
        return image
    return np.pad(image, ((0, ph), (0, pw), (0, 0)), constant_values=255)


_MAX_FAN = 160  # candidates drawn per frame
_MODES_DRAWN = 3


@dataclass
class _Frame:
    time: float
    vehicles: np.ndarray  # (V, 5) x, y, yaw, length, width (right-handed); row 0 = ego
    crashed: np.ndarray  # (V,) bool
    speed: float
    fan: np.ndarray | None = None  # (F, T, 2)
    fan_cost: np.ndarray | None = None  # (F,) normalised 0..1, NaN = lower validity, -1 = not scored
    chosen: np.ndarray | None = None  # (T, 2)
    modes: list[tuple[np.ndarray, np.ndarray, float, bool]] = field(default_factory=list)  # mean, cov, p, top
    text: str = ""
    risk: float = 0.0
    cycle_ms: float = 0.0
    family: str = ""


class EpisodeRecorder:
    """Collects one snapshot per step (pass :meth:`on_step` to :func:`run_episode`), then draws."""

    def __init__(self, view_m: float = 45.0) -> None:
        self.view_m = view_m
        self.frames: list[_Frame] = []
        self._lanes: list[np.ndarray] | None = None
        self._edges: list[np.ndarray] | None = None
        #: The recorded env's policy frequency [Hz] (one frame per policy step): the videos' default fps.
        self.frequency = 10

    def _road(self, env: Any) -> None:
        from highway_env.road.lane import LineType

        lanes, edges = [], []
        for to_dict in env.road.network.graph.values():
            for lane_list in to_dict.values():
                for lane in lane_list:
                    s = np.linspace(0.0, lane.length, max(2, int(lane.length / 1.0) + 1))
                    centre = np.array([lane.position(si, 0.0) for si in s])
                    centre[:, 1] *= -1
                    lanes.append(centre)
                    for side, lt in enumerate(lane.line_types):
                        if lt in (LineType.CONTINUOUS, LineType.CONTINUOUS_LINE):
                            off = (side - 0.5) * lane.width_at(0.0)
                            edge = np.array([lane.position(si, off) for si in s])
                            edge[:, 1] *= -1
                            edges.append(edge)
        self._lanes, self._edges = lanes, edges

    def on_step(self, env: Any, policy: Any) -> None:
        env = getattr(env, "unwrapped", env)  # a gymnasium-wrapped env forwards no attributes (session 38)
        if self._lanes is None:
            self._road(env)
        ego = env.vehicle
        vehicles = [ego] + [v for v in env.road.vehicles if v is not ego]
        state = np.array([[v.position[0], -v.position[1], -v.heading, v.LENGTH, v.WIDTH] for v in vehicles])
        # env.steps counts policy steps: the clock at the env's own frequency, not an assumed 10 Hz
        self.frequency = int(env.config["policy_frequency"])
        frame = _Frame(time=float(env.steps) / self.frequency, vehicles=state,
                       crashed=np.array([bool(v.crashed) for v in vehicles]), speed=float(ego.speed))
        plan = getattr(policy, "last_plan", None)
        if plan is not None:
            cand = plan.candidates.states[..., :2]
            rng = np.random.default_rng(len(self.frames))
            pick = rng.choice(len(cand), size=min(_MAX_FAN, len(cand)), replace=False)
            valid = plan.scores.validity[pick] == plan.scores.validity.max()
            cost = plan.cost[pick]
            top = plan.cost[plan.scores.validity == plan.scores.validity.max()]
            lo, hi = float(np.min(top)), float(np.percentile(top, 90))
            norm = np.clip((cost - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
            frame.fan = cand[pick]
            frame.fan_cost = np.where(valid, norm, np.nan)
            if plan.scores.scored is not None:
                frame.fan_cost[~plan.scores.scored[pick]] = -1.0
            frame.chosen = plan.trajectory[:, :2].copy()
            fc = plan.forecast
            for j in range(len(fc)):
                # each agent's own most probable modes: with a hedge (Planner's restart_hedge) the
                # probabilities differ between agents, and the first agent's order drew another agent's
                # probability-0 mode as its most probable one, with the ellipses (session 39)
                order = np.argsort(-fc.mode_probs[j])[:_MODES_DRAWN]
                for k in order:
                    frame.modes.append((fc.means[j, k], fc.covariances[j, k], float(fc.mode_probs[j, k]),
                                        bool(k == order[0])))
            info = plan.scores.explain(plan.candidate)
            frame.risk = float(info["risk_loss"])
            frame.cycle_ms = float(plan.timings_ms.get("total", 0.0))
            frame.family = plan.family
            frame.text = (f"t={frame.time:4.1f}s  v={frame.speed:4.1f} m/s  {plan.family}  "
                          f"L_risk={info['risk_loss']:.3g}  {len(plan.candidates)} cand x {len(fc)} agents  "
                          f"cycle {frame.cycle_ms:.0f} ms")
        else:
            frame.text = f"t={frame.time:4.1f}s  v={frame.speed:4.1f} m/s"
        self.frames.append(frame)

    # -- drawing

    def _draw(self, ax: Any, frame: _Frame, title: str, road: bool = True) -> list[Any]:
        """Draw ``frame`` on ``ax`` (the road and the axes' set-up too when ``road``) and return the
        artists of the frame itself, so that a video can remove them and draw the next frame on the
        same axes (``ax.clear()`` cost a quarter of the drawing time)."""
        # One collection per kind of line or shape, not one artist per line: a frame holds about 200
        # lines (the road, the fan of 160 candidates, the modes), and matplotlib's per-artist cost
        # (Line2D construction, data limits, clipping) made drawing 90 ms per frame
        from matplotlib.collections import LineCollection, PatchCollection, PolyCollection
        from matplotlib.colors import to_rgba
        from matplotlib.patches import Ellipse

        cx, cy = frame.vehicles[0, :2]
        if road:
            if self._lanes:
                ax.add_collection(LineCollection(self._lanes, colors="0.85", linewidths=0.8, linestyles="--",
                                                 zorder=1), autolim=False)
            if self._edges:
                ax.add_collection(LineCollection(self._edges, colors="0.3", linewidths=1.4, zorder=1),
                                  autolim=False)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
        added: list[Any] = []

        def add(collection: Any) -> None:
            added.append(ax.add_collection(collection, autolim=False))

        import matplotlib.pyplot as plt

        cmap = plt.get_cmap("viridis")
        if frame.fan is not None and frame.fan_cost is not None:
            unscored = frame.fan_cost == -1.0
            if np.any(unscored):
                added.append(ax.text(0.01, 0.01, "fan: viridis by cost, red lower validity, grey not scored "
                                     "(cannot be chosen)", transform=ax.transAxes, fontsize=6, color="0.35",
                                     va="bottom", ha="left", zorder=7))
                # not scored: drawn faint, under the scored ones
                add(LineCollection(list(frame.fan[unscored]), colors=[to_rgba("0.75", 0.4)], linewidths=0.4,
                                   zorder=1.5))
            scored = ~unscored
            if np.any(scored):
                costs = frame.fan_cost[scored]
                colors = [to_rgba("tab:red", 0.35) if np.isnan(c) else to_rgba(cmap(c), 0.6) for c in costs]
                add(LineCollection(list(frame.fan[scored]), colors=colors, linewidths=0.5, zorder=2))
        if frame.modes:
            alphas = [0.25 + 0.6 * p for _, _, p, _ in frame.modes]
            add(LineCollection([mean for mean, _, _, _ in frame.modes],
                               colors=[to_rgba("tab:purple", a) for a in alphas], linewidths=0.9, zorder=3))
            ellipses = []
            for (mean, cov, _, top), alpha in zip(frame.modes, alphas, strict=True):
                if not top:  # the ellipses of the most probable mode only, or the picture drowns
                    continue
                for t in range(9, len(mean), 10):
                    vals, vecs = np.linalg.eigh(cov[t])
                    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
                    ellipses.append(Ellipse(mean[t], 4 * np.sqrt(max(vals[1], 0)), 4 * np.sqrt(max(vals[0], 0)),
                                            angle=angle, fill=False, edgecolor=to_rgba("tab:purple", alpha),
                                            linewidth=0.6))
            if ellipses:
                add(PatchCollection(ellipses, match_original=True, zorder=3))
        if frame.chosen is not None:
            added += ax.plot(frame.chosen[:, 0], frame.chosen[:, 1], color="tab:orange", lw=2.5, zorder=5)
        boxes, box_colors = [], []
        for i, (x, y, yaw, length, width) in enumerate(frame.vehicles):
            c, s = np.cos(yaw), np.sin(yaw)
            corners = np.array([[length / 2, width / 2], [length / 2, -width / 2], [-length / 2, -width / 2],
                                [-length / 2, width / 2]])
            boxes.append(corners @ np.array([[c, s], [-s, c]]) + [x, y])
            color = "tab:orange" if i == 0 else "tab:blue"
            if frame.crashed[i]:
                color = "tab:red"
            box_colors.append(to_rgba(color, 0.9))
        add(PolyCollection(boxes, closed=True, facecolors=box_colors, edgecolors=box_colors, zorder=6))
        ax.set_xlim(cx - self.view_m, cx + self.view_m)
        ax.set_ylim(cy - self.view_m, cy + self.view_m)
        ax.set_title(f"{title}\n{frame.text}", fontsize=8)
        return added

    def _rendered(self, title: str, dpi: int) -> Iterator[np.ndarray]:
        """Every frame drawn, as (H, W, 4) uint8 RGBA arrays of one size (opaque). RGBA, not RGB:
        Pillow quantises RGBA frames to a GIF palette with its octree quantiser, whose GIF of the demo
        episode is a third smaller than the one from RGB frames."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig, ax = plt.subplots(figsize=(6.4, 6.8), dpi=dpi)
        canvas = fig.canvas
        assert isinstance(canvas, FigureCanvasAgg)  # the Agg backend, chosen above
        try:
            added: list[Any] = []
            for i, frame in enumerate(self.frames):
                for artist in added:  # the previous frame's; the road stays
                    artist.remove()
                added = self._draw(ax, frame, title, road=i == 0)
                if i == 0:  # every frame's title has two lines and there are no ticks: one layout
                    fig.tight_layout()
                canvas.draw()
                yield np.array(canvas.buffer_rgba())
        finally:
            plt.close(fig)

    def write_video(self, path: Path, *, title: str = "", fps: int | None = None, dpi: int | None = None) -> None:
        """Draw every frame and write them as the video ``path`` names by its suffix (``.gif`` or
        ``.mp4``, :func:`check_video_path`), one frame per simulation step at ``fps`` (default: the
        recorded env's policy frequency, the episode's own pace). ``dpi``: 70 for a GIF, 100 for an
        MP4 by default. The file appears whole or not at all."""
        path = Path(path)
        check_video_path(path, "write_video")
        if not self.frames:
            raise ValueError("write_video: no frames recorded")
        if fps is None:
            fps = self.frequency
        _check_fps(fps, "write_video")
        if path.suffix.lower() == ".gif":
            self.write_gif(path, title=title, fps=fps, dpi=70 if dpi is None else dpi)
        else:
            self.write_mp4(path, title=title, fps=fps, dpi=100 if dpi is None else dpi)

    def write_gif(self, path: Path, *, title: str = "", fps: int = 10, dpi: int = 70) -> None:
        """Draw every frame and write an animated GIF (128 colours per frame)."""
        from PIL import Image

        _check_suffix(Path(path), ".gif", "write_gif")
        _check_fps(fps, "write_gif")
        if not self.frames:
            raise ValueError("write_gif: no frames recorded")
        images = [Image.fromarray(rgba).convert("P", palette=Image.Palette.ADAPTIVE, colors=128)
                  for rgba in self._rendered(title, dpi)]

        def write(tmp: Path) -> None:
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=int(1000 / fps),
                           loop=0, optimize=True)

        replace_atomically(Path(path), write)

    def write_mp4(self, path: Path, *, title: str = "", fps: int = 10, dpi: int = 100) -> None:
        """Draw every frame and write an H.264 MP4 (yuv420p, which every player reads) through the
        ffmpeg of the ``imageio-ffmpeg`` package (``ValueError`` naming the extra when it is missing).
        Frames are streamed to the encoder as they are drawn."""
        _check_suffix(Path(path), ".mp4", "write_mp4")
        _check_fps(fps, "write_mp4")
        ffmpeg = _ffmpeg("write_mp4")
        if not self.frames:
            raise ValueError("write_mp4: no frames recorded")

        def write(tmp: Path) -> None:
            writer = None
            try:
                for rgba in self._rendered(title, dpi):
                    rgba = _padded(rgba)
                    if writer is None:
                        writer = ffmpeg.write_frames(str(tmp), (rgba.shape[1], rgba.shape[0]), fps=fps,
                                                     codec="libx264", pix_fmt_in="rgba", pix_fmt_out="yuv420p",
                                                     macro_block_size=_MACRO_BLOCK,
                                                     output_params=["-movflags", "+faststart"])
                        writer.send(None)  # start ffmpeg
                    writer.send(np.ascontiguousarray(rgba))
            finally:
                if writer is not None:
                    writer.close()  # waits for ffmpeg to finish the file

        replace_atomically(Path(path), write)

    def write_summary(self, path: Path, *, title: str = "") -> None:
        """A one-page PNG: three key frames, speed and risk over time, and the cycle latency."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        if not self.frames:
            raise ValueError("write_summary: no frames recorded")
        fig = plt.figure(figsize=(15, 8.5), dpi=90)
        grid = fig.add_gridspec(2, 3, height_ratios=[1.5, 1])
        picks = np.unique(np.linspace(0, len(self.frames) - 1, 3).astype(int))
        for col, i in enumerate(picks):
            self._draw(fig.add_subplot(grid[0, col]), self.frames[i], title)
        t = np.array([f.time for f in self.frames])
        ax = fig.add_subplot(grid[1, 0])
        ax.plot(t, [f.speed for f in self.frames], color="tab:orange")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("ego speed [m/s]")
        ax.grid(alpha=0.3)
        ax = fig.add_subplot(grid[1, 1])
        ax.semilogy(t, np.maximum([f.risk for f in self.frames], 1e-12), color="tab:purple")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("L_risk of the chosen candidate")
        ax.grid(alpha=0.3)
        ax = fig.add_subplot(grid[1, 2])
        ax.plot(t, [f.cycle_ms for f in self.frames], color="tab:green")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("cycle time [ms] (predict + build + score + select)")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        path = Path(path)  # a str was an AttributeError on .parent (write_video takes one)
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            replace_atomically(path, lambda tmp: fig.savefig(tmp, format="png"))
        finally:
            plt.close(fig)
