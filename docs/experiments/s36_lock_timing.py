"""Session 36 experiment (tuning seeds only): when does the junction lock of a time-out form, relative to
the AV's approach?

    python docs/experiments/s36_lock_timing.py SEEDS OUT.jsonl
    python docs/experiments/s36_lock_timing.py 26,54,56 locks.jsonl

Drives ``irpred-risk`` on intersection-v0 as evaluated (registry defaults, ``small`` lattice) and appends
one JSON line per seed: the outcome; when the AV first came within 13.5 m of the junction's centre
along either axis (``t_at_stop_line``: the box |x|, |y| < 11 m plus half a car) and into the box
(``t_inside_box``); the last time it moved faster than 0.5 m/s; and every traffic vehicle's crash
(time, position, the AV's position and speed then). Not an option of the package: README, "Can the AV
drive around a lock?".
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np

from irpred.planning.highway import DriveConfig, make_drive_env, run_episode
from irpred.planning.registry import build_policy

STOP_LINE_M = 13.5  # intersection-v0's junction box spans |x|, |y| < 11 m; the AV's centre 2.5 m before it
BOX_M = 11.0


class _Recorder:
    """``on_step`` hook: the AV's track and the traffic crashes as they happen."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.av: list[list[float]] = []
        self.speed: list[float] = []
        self.crashes: list[dict[str, Any]] = []
        self._seen: set[int] = set()

    def __call__(self, env: Any, _policy: Any) -> None:
        t = round(0.1 * (len(self.t) + 1), 1)
        ego = env.vehicle
        self.t.append(t)
        self.av.append([float(ego.position[0]), float(ego.position[1])])
        self.speed.append(float(ego.speed))
        for v in env.road.vehicles:
            if v is ego or not v.crashed or id(v) in self._seen:
                continue
            self._seen.add(id(v))
            self.crashes.append({"t": t, "xy": [round(float(p), 1) for p in v.position],
                                 "av_xy": [round(float(p), 1) for p in ego.position],
                                 "av_speed": round(float(ego.speed), 2)})


def _first(t: np.ndarray, mask: np.ndarray) -> float | None:
    return float(t[np.argmax(mask)]) if mask.any() else None


def main() -> None:
    seeds = [int(s) for s in sys.argv[1].split(",")]
    cfg = DriveConfig()
    policy = build_policy("irpred-risk", cfg, lattice="small", num_threads=1)
    env = make_drive_env(cfg)
    with open(sys.argv[2], "a") as out:
        for seed in seeds:
            rec = _Recorder()
            r = run_episode(env, policy, seed, planner_name="irpred-risk", drive_config=cfg, on_step=rec)
            t, xy, v = np.array(rec.t), np.array(rec.av), np.array(rec.speed)
            linf = np.abs(xy).max(axis=1)
            out.write(json.dumps({
                "seed": seed, "arrived": r.arrived, "crashed": r.crashed, "duration_s": r.duration_s,
                "t_at_stop_line": _first(t, linf < STOP_LINE_M), "t_inside_box": _first(t, linf < BOX_M),
                "t_last_moving": float(t[v > 0.5].max()) if (v > 0.5).any() else None,
                "av_end_xy": [round(float(p), 1) for p in xy[-1]], "traffic_crashes": rec.crashes}) + "\n")
            out.flush()


if __name__ == "__main__":
    main()
