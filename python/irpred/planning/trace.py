"""Per-cycle decision traces of closed-loop episodes: why the planner chose what it chose, as JSON Lines.

- :func:`cycle_record` — one planning cycle (a :class:`~irpred.planning.Plan` and its scene) as a
  plain dict: the chosen candidate, the best candidate that brakes the most (what stopping would have
  cost, and its validity level), the candidates per validity level, the scored agents' poses in the
  AV frame, the stage timings;
- :class:`EpisodeTracer` — an ``on_step`` hook for :func:`~irpred.planning.highway.run_episode` that
  collects one record per cycle; :meth:`EpisodeTracer.write` appends them to a file, one JSON object per
  line (``irpred drive --trace FILE``).

A candidate the core proved unchoosable without computing its risks (``Planner(score_all=False)``,
the default) has no cost: the "stop" entry is then the best *scored* one among the lowest end speeds,
or null when none was scored; ``--score-all`` scores every candidate.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from irpred.planning.planner import Plan
from irpred.scene import AGENT_TYPES, HISTORY_FEATURES, Scene, wrap_angle

__all__ = ["EpisodeTracer", "cycle_record"]

_X, _Y, _YAW, _VX, _VY = (HISTORY_FEATURES.index(f) for f in ("x", "y", "yaw", "vx", "vy"))


def _number(x: float) -> float | None:
    """A finite float, else None (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _candidate(plan: Plan, c: int) -> dict[str, Any]:
    cand, scores = plan.candidates, plan.scores
    out: dict[str, Any] = {
        "index": int(c), "family": cand.family_of(c), "end_speed": float(cand.end_speed[c]),
        "end_offset": float(cand.end_offset[c]), "duration": float(cand.duration[c]),
        "cost": _number(plan.cost[c]), "risk_loss": _number(scores.risk_loss[c]),
        "validity": int(scores.validity[c]),
    }
    if scores.n_agents and (scores.scored is None or scores.scored[c]):
        info = scores.explain(c)
        out.update(critical_slot=int(plan.forecast.index[info["critical_agent"]]),
                   critical_prob=_number(info["critical_prob"]), critical_time_s=info["critical_time_s"])
    return out


def _best_stop(plan: Plan) -> int | None:
    """The minimum-cost scored candidate of the highest validity level among those with the lowest
    end speed; None when none of them was scored."""
    cand = plan.candidates
    slowest = np.flatnonzero(cand.end_speed == cand.end_speed.min())
    scored = slowest[np.isfinite(plan.cost[slowest])]
    if len(scored) == 0:
        return None
    level = plan.scores.validity[scored]
    top = scored[level == level.max()]
    return int(top[np.argmin(plan.cost[top])])


def cycle_record(plan: Plan, scene: Scene, *, time_s: float, speed: float,
                 **extra: Any) -> dict[str, Any]:
    """One cycle as a JSON-ready dict (see the module docstring): ``time_s`` the time of the scene,
    ``speed`` the AV's speed then (the tracer gives the scene's, a backward difference of the past
    positions); ``extra`` fields go first."""
    codes, counts = np.unique(np.asarray(plan.scores.validity), return_counts=True)
    stop = _best_stop(plan)
    rows = plan.forecast.index
    now = scene.history[rows, -1].astype(np.float64)
    agents = [{"slot": int(slot), "type": AGENT_TYPES[int(scene.agent_type[slot])],
               "along": float(a[_X]), "lateral": float(a[_Y]), "relative_yaw": float(wrap_angle(a[_YAW])),
               "speed": float(np.hypot(a[_VX], a[_VY]))}
              for slot, a in zip(rows, now, strict=True)]
    return {**extra, "t": round(float(time_s), 6), "speed": float(speed),
            "chosen": _candidate(plan, plan.candidate),
            "stop": None if stop is None else _candidate(plan, stop),
            "levels": {str(int(k)): int(n) for k, n in zip(codes, counts, strict=True)},
            "agents": agents,
            "timings_ms": {k: round(float(v), 3) for k, v in plan.timings_ms.items()}}


class EpisodeTracer:
    """Collects one :func:`cycle_record` per planning cycle of an episode (``on_step`` after every
    env step; policies without plans, such as the rule baselines, add nothing)."""

    def __init__(self, *, seed: int, planner: str, dt: float = 0.1) -> None:
        self.seed, self.planner, self.dt = int(seed), str(planner), float(dt)
        self.records: list[dict[str, Any]] = []
        self._steps = 0

    def on_step(self, env: Any, policy: Any) -> None:
        plan, scene = getattr(policy, "last_plan", None), getattr(policy, "last_scene", None)
        step = self._steps
        self._steps += 1
        if plan is None or scene is None:
            return
        av = scene.history[0, -1].astype(np.float64)
        self.records.append(cycle_record(plan, scene, time_s=step * self.dt, speed=float(np.hypot(av[_VX], av[_VY])),
                                         seed=self.seed, planner=self.planner))

    def write(self, path: Path) -> None:
        """Append the records to ``path`` (JSON Lines; the folder is created)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a", encoding="utf-8") as f:
            for r in self.records:
                f.write(json.dumps(r, allow_nan=False) + "\n")
