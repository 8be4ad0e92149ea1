"""``irpred demo``: the README's first command — the planning loop, closed, on the built-in scene.

By default it drives one intersection-v0 episode of highway-env with the ``irpred-risk`` planner: every
0.1 s the shipped IR-Pred checkpoint predicts every vehicle's multi-modal future, the Rust core scores
the candidate lattice by ethical risk, the best candidate is tracked; it prints a per-cycle summary and
writes ``out/demo.gif`` (every cycle; ``--video-format mp4`` writes ``out/demo.mp4``) and
``out/demo.png`` (a summary page).

``irpred demo --static`` scores the built-in junction scene once (constant-velocity predictions),
prints the ranked candidates and draws the scene: the scoring path alone.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from irpred._argtypes import non_negative_int, output_path, positive_float, positive_int, thread_count
from irpred.planning.lattice import DRIVE_LATTICE, LATTICE_PRESETS

# The ranking table's short label of each validity level (irpred.Validity, by member name: the codes live there)
VALIDITY_LABELS = {"KINEMATICALLY_INVALID": "kinematics", "OVERLAPS_AGENT": "mean-overlap", "HITS_BOUNDARY": "boundary",
                   "RISK_TOO_HIGH": "risk>max", "VALID": "valid"}


def risk_config_fields(path: Path) -> dict[str, Any]:
    """The :class:`irpred.RiskConfig` fields that the YAML, JSON or TOML file ``path`` sets (keys = its
    fields, optionally under a ``risk`` section), validated and normalised as the config holds them."""
    from irpred.cli import UsageError
    from irpred.config_files import ConfigFileError, read_config_file
    from irpred.risk import RiskConfig, RiskInputError

    if not path.is_file():
        raise UsageError(f"config file not found: {path}")
    try:
        values = read_config_file(path)
    except ConfigFileError as exc:
        raise UsageError(str(exc)) from None
    if not isinstance(values, dict):
        raise UsageError(f"{path}: expected a mapping of RiskConfig fields, got {type(values).__name__}")
    if "risk" in values:  # allow a `risk:` section
        # a field beside it was dropped without a word before session 39 (`w_risk: 3` then `risk:
        # {w_jerk: 0.1}` scored with the default w_risk)
        beside = sorted(str(k) for k in values if k != "risk")
        if beside:
            raise UsageError(f"{path}: {', '.join(beside)} beside the 'risk' section would be ignored: "
                             "put every RiskConfig field in the section, or none")
        values = values["risk"]
    if not isinstance(values, dict):
        raise UsageError(f"{path}: the 'risk' section must be a mapping of RiskConfig fields, "
                         f"got {type(values).__name__}")
    try:
        config = RiskConfig.from_dict(values).to_dict()
    except (RiskInputError, TypeError) as exc:
        raise UsageError(f"{path}: {exc}") from None
    return {key: config[key] for key in values}


def load_risk_config(path: Path | None) -> Any:
    """A :class:`irpred.RiskConfig` from a YAML, JSON or TOML file (keys = its fields), or the defaults."""
    from irpred.risk import RiskConfig

    return RiskConfig() if path is None else RiskConfig.from_dict(risk_config_fields(path))


def _validity_label(code: int) -> str:
    from irpred.risk import Validity

    try:
        return VALIDITY_LABELS[Validity(code).name]
    except ValueError:
        return "?"


def format_ranking(scene: Any, scores: Any, top: int) -> str:
    rows = [
        f"{'rank':>4} {'cand':>4} {'v_end':>6} {'d_end':>6} {'validity':>12} {'cost':>10} "
        f"{'safety':>9} {'care':>9} {'resp':>9} {'R_b':>6}  critical agent"
    ]
    order = scores.ranking()
    for rank, c in enumerate(order[:top], start=1):
        info = scores.explain(int(c))
        v_end, d_end = scene.candidate_params[c]
        critical = ""
        if "critical_agent" in info and info["critical_prob"] > 0:
            critical = (
                f"{info['critical_agent_name']} (P={info['critical_prob']:.3g} at t={info['critical_time_s']:.1f}s)"
            )
        rows.append(
            f"{rank:>4} {int(c):>4} {v_end:>6.2f} {d_end:>6.2f} {_validity_label(info['validity']):>12} "
            f"{info['cost']:>10.4g} {info['safety']:>9.3g} {info['care']:>9.3g} {info['responsiveness']:>9.3g} "
            f"{info['boundary_harm']:>6.3f}  {critical}"
        )
    return "\n".join(rows)


# [m] around the drawn tracks, beyond half the longest box: room for the ellipses and the labels
PLOT_MARGIN_M = 4.0


def scene_limits(scene: Any) -> tuple[tuple[float, float], tuple[float, float]]:
    """The (x, y) axis limits of the scene picture: every candidate and every agent's mean track."""
    points = np.concatenate([scene.ego_states[..., :2].reshape(-1, 2), scene.agent_means.reshape(-1, 2)])
    margin = PLOT_MARGIN_M + 0.5 * float(max(np.max(scene.agent_sizes[:, 0], initial=0.0), scene.ego_size[0]))
    lo, hi = points.min(axis=0) - margin, points.max(axis=0) + margin
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def plot_scene(scene: Any, scores: Any, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    (x0, x1), (y0, y1) = scene_limits(scene)
    width_in = 13.0
    height_in = min(max(width_in * (y1 - y0) / (x1 - x0) + 1.2, 4.0), 9.0)  # equal aspect, plus the title
    fig, ax = plt.subplots(figsize=(width_in, height_in), dpi=110)
    for line in scene.road_boundary:
        ax.plot(line[:, 0], line[:, 1], color="black", lw=2)
    ax.plot(scene.reference_path[:, 0], scene.reference_path[:, 1], ls="--", color="0.6", lw=1, label="reference path")

    cost = scores.cost
    valid = scores.validity == scores.validity.max()
    finite = cost[valid]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    cmap = plt.get_cmap("viridis_r")
    for c in np.argsort(-cost):
        xy = scene.ego_states[c, :, :2]
        if valid[c]:
            ax.plot(xy[:, 0], xy[:, 1], color=cmap((cost[c] - lo) / (hi - lo + 1e-12)), lw=0.6, alpha=0.7)
        else:
            ax.plot(xy[:, 0], xy[:, 1], color="tab:red", lw=0.4, alpha=0.25)
    best = scene.ego_states[scores.best]
    ax.plot(best[:, 0], best[:, 1], color="tab:orange", lw=3, label=f"chosen (candidate {scores.best})")
    ax.add_patch(
        Rectangle((-scene.ego_size[0] / 2, best[0, 1] - scene.ego_size[1] / 2), *scene.ego_size, color="tab:orange",
                  alpha=0.8)
    )

    colors = {"car": "tab:blue", "van": "tab:cyan", "bus": "tab:purple", "truck": "tab:brown",
              "pedestrian": "tab:green", "cyclist": "tab:olive", "motorcycle": "tab:pink", "unknown": "0.4"}
    steps = scene.agent_means.shape[2]
    for j, name in enumerate(scene.agent_names):
        mu = scene.agent_means[j, 0]
        col = colors.get(scene.agent_types[j], "0.4")
        ax.plot(mu[:, 0], mu[:, 1], color=col, lw=1.5)
        length, width = scene.agent_sizes[j]
        yaw_deg = float(np.degrees(scene.agent_yaws[j, 0, 0]))
        ax.add_patch(Rectangle((mu[0, 0] - length / 2, mu[0, 1] - width / 2), length, width, angle=yaw_deg,
                               rotation_point="center", color=col, alpha=0.6))
        # the label goes on the far side of the agent from the ego's lane (y = 0), where the candidate
        # fan is, on a white box so crossing lines do not hide it
        above = mu[0, 1] >= 0.0
        ax.annotate(name, mu[0], textcoords="offset points", xytext=(0, 9 if above else -9), fontsize=8,
                    color=col, ha="center", va="bottom" if above else "top", zorder=5,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
        for t in range(9, steps, 10):  # 2-sigma ellipses every second
            vals, vecs = np.linalg.eigh(scene.agent_covs[j, 0, t])
            angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
            ax.add_patch(Ellipse(mu[t], 4 * np.sqrt(vals[1]), 4 * np.sqrt(vals[0]), angle=angle,
                                 fill=False, color=col, lw=0.8, alpha=0.8))

    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(lo, hi))
    fig.colorbar(sm, ax=ax, label="total cost J (highest validity level)", shrink=0.8)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"irpred demo: {scores.n_candidates} candidates x {scores.n_agents} agents x {steps} steps; "
        "red = lower validity level; ellipses = 2 sigma each second"
    )
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    from irpred._atomic import replace_atomically

    try:  # beside it, then moved over it: a Ctrl-C mid-write left a truncated picture before session 39
        replace_atomically(out, fig.savefig)
    finally:
        plt.close(fig)


DEMO_SEED = 7  # a tuning-set seed (the evaluation uses 1000 on): crossing traffic the AV must let pass


def run_closed_loop(args: argparse.Namespace) -> int:
    import numpy as np

    from irpred._argtypes import check_output_folder
    from irpred.cli import UsageError
    from irpred.planning.allocator import keep_freed_memory
    from irpred.planning.highway import DriveConfig, HighwayPlannerPolicy, make_drive_env, run_episode
    from irpred.planning.planner import planning_risk_config
    from irpred.planning.registry import build_planner
    from irpred.planning.render import EpisodeRecorder, check_video_path

    try:  # before driving: "[Errno 17] File exists" after the episode before session 37
        check_output_folder(args.out_dir, "--out-dir")
    except ValueError as err:
        raise UsageError(str(err)) from None
    video = None if args.no_video else args.out_dir / f"demo.{args.video_format}"
    if video is not None:
        try:  # before driving: the episode should not end in a video that cannot be written
            check_video_path(video, "--video-format")
        except ValueError as err:
            raise UsageError(str(err)) from None
    keep_freed_memory()  # the loop reuses its megabytes instead of page-faulting them in every cycle

    # Every field the file sets overrides the planner's config (planning_risk_config). Only those that
    # differed from the core's defaults were passed before session 33: `w_risk: 1.0` or `w_jerk: 0`
    # (the core's values) left the planner at its 6 and 0.002 without a word.
    risk_overrides = {} if args.config is None else risk_config_fields(args.config)
    if "desired_speed" in risk_overrides:  # a bare TypeError ("got multiple values") before session 37
        raise UsageError(f"{args.config}: desired_speed: the drive configuration sets it in the closed loop "
                         "(the env's lane speed), as for `irpred drive --risk`; only --static reads it")
    try:  # together with the planner's own fields, before anything is built
        planning_risk_config(**risk_overrides)
    except (ValueError, TypeError) as err:
        raise UsageError(f"{args.config}: {err}") from None
    cfg = DriveConfig(env_id="intersection-v0", max_duration_s=args.max_duration)
    compiling = ", compiling its forward with torch.compile: 20-70 s" if args.compile_predictor else ""
    print(f"building the planner (IR-Pred checkpoint '{args.checkpoint}', lattice '{args.lattice}'{compiling}) ...")
    planner = build_planner("irpred-risk", cfg, checkpoint=args.checkpoint, lattice=args.lattice,
                            num_threads=args.threads, compile_predictor=args.compile_predictor, **risk_overrides)
    lines: list[str] = []

    def on_plan(plan: Any, scene: Any) -> None:
        step = len(lines)
        lines.append(plan.summary())
        if step % args.every == 0:
            print(f"cycle {step:3d}  t={step * cfg.dt:4.1f}s  {lines[-1]}")

    policy = HighwayPlannerPolicy(planner, cfg, on_plan=on_plan)
    env = make_drive_env(cfg, continuous=True)
    recorder = EpisodeRecorder()
    print(f"driving intersection-v0, seed {args.seed}, AV planned at 10 Hz by irpred-risk:")
    result = run_episode(env, policy, args.seed, planner_name="irpred-risk", drive_config=cfg,
                         on_step=recorder.on_step)
    cyc = np.asarray(result.cycle_ms)
    outcome = "CRASHED" if result.crashed else "arrived" if result.arrived else "timed out"
    print(f"episode: {outcome} after {result.duration_s:.1f} s, mean speed {result.mean_speed:.2f} m/s, "
          f"min TTC {result.min_ttc if result.min_ttc is None else round(result.min_ttc, 2)} s, "
          f"{len(cyc)} cycles: median {np.median(cyc):.1f} ms, p99 {np.percentile(cyc, 99):.1f} ms; "
          f"chosen families {result.families}")
    args.out_dir.mkdir(parents=True, exist_ok=True)
    title = f"irpred-risk on intersection-v0, seed {args.seed}"
    recorder.write_summary(args.out_dir / "demo.png", title=title)
    print(f"wrote {args.out_dir / 'demo.png'}")
    if video is not None:
        recorder.write_video(video, title=title)
        print(f"wrote {video}")
    return 0


# The options that only one of the two modes reads (dest -> flag): given to the other mode they would
# be ignored without a word, so they are refused instead (exit code 2).
CLOSED_LOOP_ONLY = {"out_dir": "--out-dir", "seed": "--seed", "checkpoint": "--checkpoint", "lattice": "--lattice",
                    "max_duration": "--max-duration", "every": "--every", "video_format": "--video-format",
                    "no_video": "--no-video", "compile_predictor": "--compile-predictor"}
STATIC_ONLY = {"out": "--out", "top": "--top"}
# Their parser defaults, filled in by `register` (a value other than the default means the option was given).
_DEFAULTS: dict[str, Any] = {}


def check_mode_options(args: argparse.Namespace) -> None:
    """Raise :class:`irpred.cli.UsageError` naming the options of the other mode that ``args`` sets
    (to a value other than their default): ``--static`` reads none of the closed loop's, the closed
    loop neither ``--out`` nor ``--top``."""
    from irpred.cli import UsageError

    other, mode = (CLOSED_LOOP_ONLY, "--static") if args.static else (STATIC_ONLY, "the closed loop (without --static)")
    given = [flag for dest, flag in other.items() if dest in _DEFAULTS and getattr(args, dest) != _DEFAULTS[dest]]
    if given:
        raise UsageError(f"{', '.join(given)} {'has' if len(given) == 1 else 'have'} no effect with {mode}")


def run(args: argparse.Namespace) -> int:
    check_mode_options(args)
    if not args.static:
        return run_closed_loop(args)
    return run_static(args)


def check_image_path(out: Path) -> None:
    """``--out`` names an image file matplotlib writes: "dir/figure" was written as figure.png while
    "wrote dir/figure" was printed, an existing folder got "folder.png" beside it, and a suffix
    matplotlib cannot write failed after the scoring (session 32)."""
    from irpred._argtypes import check_output_file
    from irpred.cli import UsageError
    from irpred.data.plot import image_formats

    formats = image_formats()
    if out.is_dir() or out.suffix.lower().lstrip(".") not in formats:
        raise UsageError(f"--out: {out} must be an image file name ending in one of "
                         f"{', '.join('.' + f for f in formats)}")
    try:  # a parent that is a file: "[Errno 17] File exists" after the scoring before session 37
        check_output_file(out, "--out")
    except ValueError as err:
        raise UsageError(str(err)) from None


def run_static(args: argparse.Namespace) -> int:
    from irpred.demo.scenes import junction_scene
    from irpred.risk import score_candidates

    if args.out is not None:
        check_image_path(args.out)
    config = load_risk_config(args.config)
    scene = junction_scene()
    kwargs = scene.score_kwargs()
    score_candidates(**kwargs, config=config, num_threads=args.threads)  # warm-up: pool start
    t0 = time.perf_counter()
    scores = score_candidates(**kwargs, config=config, num_threads=args.threads, agent_names=scene.agent_names)
    elapsed_ms = (time.perf_counter() - t0) * 1e3
    levels, counts = np.unique(scores.validity, return_counts=True)
    print(
        f"scene '{scene.name}': {scores.n_candidates} candidates, {scores.n_agents} agents, "
        f"{scene.ego_states.shape[1]} steps of {scene.dt} s; scored in {elapsed_ms:.2f} ms"
    )
    print("validity levels: " + ", ".join(f"{_validity_label(int(v))}={n}" for v, n in zip(levels, counts)))
    print(format_ranking(scene, scores, args.top))
    v_end, d_end = scene.candidate_params[scores.best]
    print(f"chosen: candidate {scores.best} (end speed {v_end:.2f} m/s, lateral offset {d_end:+.2f} m)")
    if args.out is not None:
        plot_scene(scene, scores, args.out)
        print(f"wrote {args.out}")
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="drive one closed-loop intersection episode with the risk-aware planner (--static: score a scene)",
        description="Drive one highway-env intersection episode with the irpred-risk planner (IR-Pred "
                    "predictions, Rust risk core, 10 Hz), print the cycles, write out/demo.gif (or .mp4) and "
                    "out/demo.png. "
                    "With --static: score the built-in junction scene (225 candidates x 8 agents) once. "
                    "An option marked 'closed loop:' or '--static:' is refused (exit code 2) in the other mode.",
    )
    p.add_argument("--static", action="store_true", help="score the built-in junction scene instead of driving")
    p.add_argument("--out-dir", type=output_path, default=Path("out"),
                   help="closed loop: where the video and demo.png go (default: %(default)s)")
    p.add_argument("--seed", type=non_negative_int, default=DEMO_SEED,
                   help="closed loop: episode seed, >= 0 (default: %(default)s)")
    p.add_argument("--checkpoint", default="reference", help="closed loop: IR-Pred checkpoint (default: %(default)s)")
    p.add_argument("--lattice", default=DRIVE_LATTICE, choices=tuple(LATTICE_PRESETS),
                   help="closed loop: candidate-set size (default: %(default)s)")
    p.add_argument("--max-duration", type=positive_float, default=30.0,
                   help="closed loop: time limit [s] (default: %(default)s)")
    p.add_argument("--every", type=positive_int, default=5,
                   help="closed loop: print every N-th cycle (default: %(default)s)")
    p.add_argument("--video-format", choices=("gif", "mp4"), default="gif",
                   help="closed loop: write out/demo.gif, or out/demo.mp4 (needs the 'video' extra: "
                        "pip install \"irpred[video]\") (default: %(default)s)")
    p.add_argument("--no-video", "--no-gif", dest="no_video", action="store_true",
                   help="closed loop: skip the video (the summary PNG is still written); --no-gif is the same")
    p.add_argument("--out", type=output_path, default=Path("out/demo_static.png"),
                   help="--static: picture to write (default: %(default)s)")
    p.add_argument("--top", type=positive_int, default=10,
                   help="--static: ranked candidates to print (default: %(default)s)")
    p.add_argument("--config", type=Path, default=None,
                   help="YAML, JSON or TOML file of RiskConfig fields (closed loop: each one it sets "
                        "overrides the planner's, planning_risk_config)")
    p.add_argument("--threads", type=thread_count, default=None,
                   help="core thread-pool size, 1-256 (default: IRPRED_NUM_THREADS or CPUs)")
    p.add_argument("--compile-predictor", action="store_true",
                   help="closed loop: run IR-Pred's forward through torch.compile (20-70 s of compiling first, "
                        "then faster cycles; not bit for bit the eager episode)")
    p.set_defaults(func=run)
    _DEFAULTS.update({dest: p.get_default(dest) for dest in (*CLOSED_LOOP_ONLY, *STATIC_ONLY)})
