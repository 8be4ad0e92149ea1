"""How good are the forecasts the planner acts on? Closed-loop forecast errors of the scored agents.

Drives seeded highway-env episodes with a lattice planner (``irpred-risk`` by default) and, every
cycle, keeps the forecast of every agent the planner scored; when the episode is over, it compares
each forecast at +1 s and +2 s with where that vehicle really was. The along-track error is the
actual position minus the forecast one, along the forecast's direction of travel (positive: the car
went further than forecast, as a car that did not yield does). Rows split the agents by their current
speed and, for the moving ones, by their distance to the AV (near the AV is where the planner's
decisions are made), and by their acceleration over the last 0.5 s of the history (a car restarting
after it yielded, or braking); the last column is the error of the best of the modes (the smallest
over all modes: large where no mode foresaw what the car did).

    python benches/closed_loop_forecast.py --seeds 0-29                 # tuning seeds of intersection-v0
    python benches/closed_loop_forecast.py --seeds 0-9 --planner cv-risk
    python benches/closed_loop_forecast.py --seeds 0-29 --cv-hedge 0.2     # the modes with the CV hedge
    python benches/closed_loop_forecast.py --seeds 0-29 --restart-hedge 0.2  # with the restart mode
    python benches/closed_loop_forecast.py --seeds 0-29 --checkpoint FILE   # another IR-Pred checkpoint

Seeds 0-299 are the tuning seeds; the evaluation seeds (1000-1299) are for the closed-loop table only.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from irpred.planning.highway import DRIVE_ENVS, DriveConfig, HighwayPlannerPolicy, make_drive_env, run_episode
from irpred.planning.registry import PLANNERS, RULE_POLICIES, build_policy
from irpred.scene import HISTORY_FEATURES

_VX, _VY = HISTORY_FEATURES.index("vx"), HISTORY_FEATURES.index("vy")
_ACCEL_STEPS = 5  # the acceleration is the speed change over the history's last 5 steps (0.5 s)
HORIZONS = {"+1 s": 9, "+2 s": 19}  # forecast step index (step t is (t + 1) dt after the scene)
# (label, min speed, max speed, max distance to the AV, min acceleration, max acceleration)
# [m/s, m/s, m, m/s^2, m/s^2]
GROUPS = (("standing (< 1 m/s)", 0.0, 1.0, np.inf, -np.inf, np.inf),
          ("slow (1-6 m/s)", 1.0, 6.0, np.inf, -np.inf, np.inf),
          ("moving (>= 6 m/s)", 6.0, np.inf, np.inf, -np.inf, np.inf),
          ("moving, within 30 m of the AV", 6.0, np.inf, 30.0, -np.inf, np.inf),
          ("moving, within 15 m of the AV", 6.0, np.inf, 15.0, -np.inf, np.inf),
          ("accelerating (> +1.5 m/s^2 over 0.5 s)", 0.0, np.inf, np.inf, 1.5, np.inf),
          ("accelerating, within 30 m of the AV", 0.0, np.inf, 30.0, 1.5, np.inf),
          ("braking (< -1.5 m/s^2 over 0.5 s)", 0.0, np.inf, np.inf, -np.inf, -1.5))


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected A-B or A,B,..., got {text!r}") from None
        if b < a:
            raise argparse.ArgumentTypeError(f"range {part!r} runs backwards")
        out.extend(range(a, b + 1))
    return out


def episode_errors(env: Any, policy: HighwayPlannerPolicy, seed: int, cfg: DriveConfig) -> tuple[list[tuple], Any]:
    """(horizon step, speed, distance to the AV, along-track error of the top mode, of the
    probability-weighted mean, |error| of the top mode, acceleration, smallest |error| over the
    modes) per scored agent, cycle and horizon."""
    positions: dict[tuple[int, int], np.ndarray] = {}
    forecasts: list[tuple] = []
    step = [0]

    def on_step(env: Any, pol: HighwayPlannerPolicy) -> None:
        step[0] += 1  # the state after step[0] env steps; the plan was made from the one before
        builder = pol.scene_builder
        assert builder is not None
        for track, vehicle in enumerate(builder.vehicles):
            positions[(step[0], track)] = np.array([vehicle.position[0], -vehicle.position[1]])
        plan, scene = pol.last_plan, pol.last_scene
        if plan is None or scene is None:
            return
        fc = plan.forecast
        av = np.asarray(scene.origin[:2], dtype=np.float64)
        for j, slot in enumerate(fc.index):
            track = int(scene.agent_id[slot])
            now = positions.get((step[0] - 1, track))
            if now is None:
                continue
            speeds = np.hypot(scene.history[slot, :, _VX], scene.history[slot, :, _VY])
            speed = float(speeds[-1])
            accel = float(speeds[-1] - speeds[-1 - _ACCEL_STEPS]) / (_ACCEL_STEPS * cfg.dt) \
                if bool(scene.history_mask[slot, -1 - _ACCEL_STEPS]) else 0.0
            w = fc.mode_probs[j] / fc.mode_probs[j].sum()
            top = fc.means[j, int(np.argmax(w))]
            mean = np.tensordot(w, fc.means[j], axes=1)
            forecasts.append((step[0], track, speed, float(np.linalg.norm(now - av)), now, top, mean, accel,
                              fc.means[j]))

    result = run_episode(env, policy, seed, planner_name="", drive_config=cfg, on_step=on_step)
    rows = []
    for k, track, speed, dist, now, top, mean, accel, modes in forecasts:
        for t in HORIZONS.values():
            actual = positions.get((k + t, track))
            if actual is None:  # the episode ended or the vehicle left
                continue
            travel = top[t] - now
            if np.linalg.norm(travel) < 0.5:  # forecast standing: measure along the actual motion
                travel = actual - now
            norm = float(np.linalg.norm(travel))
            direction = travel / norm if norm > 0.5 else np.zeros(2)
            rows.append((t, speed, dist, float((actual - top[t]) @ direction),
                         float((actual - mean[t]) @ direction), float(np.linalg.norm(actual - top[t])), accel,
                         float(np.min(np.linalg.norm(actual - modes[:, t], axis=-1)))))
    return rows, result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=_seeds, default=_seeds("0-29"), help="A-B or A,B,... (default 0-29)")
    p.add_argument("--planner", choices=[n for n in PLANNERS if n not in RULE_POLICIES], default="irpred-risk")
    p.add_argument("--env", choices=DRIVE_ENVS, default="intersection-v0")
    p.add_argument("--cv-hedge", type=float, default=None, metavar="W",
                   help="the planner's cv_hedge (a constant-velocity mode with probability W among the modes)")
    p.add_argument("--restart-hedge", type=float, default=None, metavar="W",
                   help="the planner's restart_hedge (one more mode, probability W for each car speeding up, "
                        "in which it keeps its acceleration)")
    p.add_argument("--checkpoint", default=None, metavar="FILE",
                   help="IR-Pred checkpoint for the irpred-* planners (default: the shipped reference)")
    args = p.parse_args(argv)
    options: dict[str, Any] = {name: value for name, value in (("cv_hedge", args.cv_hedge),
                                                               ("restart_hedge", args.restart_hedge),
                                                               ("checkpoint", args.checkpoint)) if value is not None}
    cfg = DriveConfig(env_id=args.env)
    env = make_drive_env(cfg)
    rows: list[tuple] = []
    for seed in args.seeds:
        policy = build_policy(args.planner, cfg, **options)
        got, result = episode_errors(env, policy, seed, cfg)
        rows.extend(got)
        outcome = "crashed" if result.crashed else "arrived" if result.arrived else "timed out"
        print(f"seed {seed}: {outcome} after {result.duration_s:.1f} s, {len(got)} forecast errors", file=sys.stderr)
    if not rows:
        print("no forecasts to compare", file=sys.stderr)
        return 1
    r = np.array(rows)
    print(f"{args.planner} on {args.env}, seeds {args.seeds[0]}-{args.seeds[-1]} ({len(args.seeds)} episodes)\n")
    print("| horizon | agents | n | along-track error, top mode: mean / median [m] | > +2 m | < -2 m "
          "| probability-weighted mean: mean [m] | abs. error, top mode: median [m] | best mode: median [m] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, t in HORIZONS.items():
        for label, lo, hi, dmax, amin, amax in GROUPS:
            m = (r[:, 0] == t) & (r[:, 1] >= lo) & (r[:, 1] < hi) & (r[:, 2] < dmax)
            m &= (r[:, 6] > amin) & (r[:, 6] < amax)
            if not m.any():
                continue
            e = r[m, 3]
            print(f"| {name} | {label} | {int(m.sum())} | {e.mean():+.2f} / {np.median(e):+.2f} | {np.mean(e > 2):.2f} "
                  f"| {np.mean(e < -2):.2f} | {r[m, 4].mean():+.2f} | {np.median(r[m, 5]):.2f} "
                  f"| {np.median(r[m, 7]):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
