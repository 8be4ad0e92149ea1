"""Side-passing a vehicle that blocks the route: when the AV has stood behind a standing vehicle for a
while, the planner may leave its lane by more than the lattice's usual offsets.

The lattice's end offsets (+-1 m in the evaluated ``small`` preset) keep the AV in its lane; that is
what it should do behind a car that is waiting. But highway-env never removes crashed cars, and in
intersection-v0 most of the episodes in which the AV does not arrive are spent standing behind one
(README, "Can the AV drive around a lock?"). A human driver would wait a few seconds and then pass it
on the other side of the road when that is free. This module holds the two parts of that behaviour:

- :class:`BlockedRouteTimer` — per cycle, from the scene and the route: has the AV stood behind a
  standing vehicle on its route for :attr:`SidePassConfig.wait_s`? Once it has, the side-pass stays on
  until the AV is :attr:`SidePassConfig.clear_m` past that vehicle (a manoeuvre begun is finished).
- :meth:`SidePassConfig.lattice` — the wider lattice the planner adds as the family ``side-pass``
  while it is on (``Planner(side_pass=...)``, ``planner.plan(..., route_blocked=True)``). The risk core
  scores those candidates like every other: the oncoming traffic, the road edges and the lateral-offset
  penalty decide whether one of them is taken.

:class:`~irpred.planning.highway.HighwayPlannerPolicy` runs the timer when its planner has a
``side_pass`` configuration; a user's own loop can run it the same way or decide otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from irpred.planning.lattice import LatticeConfig, PlanningError, ReferencePath
from irpred.scene import HISTORY_FEATURES, Scene

__all__ = ["BlockedRouteTimer", "SidePassConfig", "route_blocker"]

_X, _Y = HISTORY_FEATURES.index("x"), HISTORY_FEATURES.index("y")
_VX, _VY = HISTORY_FEATURES.index("vx"), HISTORY_FEATURES.index("vy")
_LENGTH, _WIDTH = HISTORY_FEATURES.index("length"), HISTORY_FEATURES.index("width")
_YAW = HISTORY_FEATURES.index("yaw")
_CORNERS = ((1, 1), (1, -1), (-1, -1), (-1, 1))


@dataclass(frozen=True)
class SidePassConfig:
    """When the AV may side-pass, and the lattice it then adds.

    The values were set before the 300-seed run that judged them (session 36, tuning seeds; README,
    "Can the AV drive around a lock?"), from session 23's experiment: with offsets of +-3.5 m (a lane
    width, into the oncoming lane) in 9 steps and a lateral blend of at least 10 m (a 3.5 m move within
    the curvature limit from standstill) in every cycle, two of the locked tuning episodes arrived."""

    wait_s: float = 5.0  # [s] the AV must have stood behind the blocker this long ...
    standing_speed: float = 0.5  # [m/s] ... "standing": slower than this (the AV and the blocker)
    ahead_m: float = 20.0  # [m] the blocker's centre lies at most this far ahead of the AV's along the route ...
    # [m] ... and its box (at its heading: a crashed car stands at any angle) comes at most this far from
    # the route, measured across it (the AV's half-width, 1 m, and a margin)
    lateral_m: float = 1.5
    clear_m: float = 10.0  # [m] the side-pass ends when the AV's centre is this far past the blocker's
    max_offset: float = 3.5  # [m] the side-pass family's end offsets span +-max_offset ...
    n_offsets: int = 9  # ... in this many values
    lateral_distance_min: float = 10.0  # [m] its lateral blend takes at least this much arc length

    def __post_init__(self) -> None:
        for name in ("wait_s", "standing_speed", "ahead_m", "lateral_m", "clear_m", "max_offset",
                     "lateral_distance_min"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not (0 < value < math.inf):
                raise PlanningError(f"SidePassConfig.{name}: must be a number > 0 and finite, got {value!r}")
        if isinstance(self.n_offsets, bool) or not isinstance(self.n_offsets, (int, np.integer)) or self.n_offsets < 2:
            raise PlanningError(f"SidePassConfig.n_offsets: must be an integer >= 2, got {self.n_offsets!r}")

    def lattice(self, base: LatticeConfig) -> LatticeConfig:
        """The side-pass family's lattice: ``base`` with this config's offsets and lateral blend (and
        no further start accelerations: one extra family, not one per start)."""
        return replace(base, max_offset=float(self.max_offset), n_offsets=int(self.n_offsets),
                       lateral_distance_min=float(self.lateral_distance_min), start_accelerations=())


def route_blocker(scene: Scene, reference: ReferencePath, config: SidePassConfig) -> float | None:
    """The arc length along ``reference`` of the nearest standing vehicle ahead of the AV on its route
    at the scene's current step (centre within ``config.ahead_m`` ahead of the AV's centre, its box within
    ``config.lateral_m`` of the route across it, slower than ``config.standing_speed``), None when there
    is none.
    Read from the last observed states, not from predictions; row 0 (the AV) is never a blocker."""
    if scene.num_agents < 2:
        return None
    now = scene.history[:, -1].astype(np.float64)
    seen = scene.history_mask[:, -1].astype(bool)
    # the four corners of each box (its heading, length and width in the scene), in world coordinates
    c, si = np.cos(now[:, _YAW]), np.sin(now[:, _YAW])
    hl, hw = 0.5 * now[:, _LENGTH], 0.5 * now[:, _WIDTH]
    corners = np.stack([np.stack([now[:, _X] + a * hl * c - b * hw * si, now[:, _Y] + a * hl * si + b * hw * c],
                                 axis=-1) for a, b in _CORNERS], axis=1)  # (N, 4, 2)
    # the centre and the corners in one projection: (N, 5) arc lengths and lateral offsets
    points, _ = scene.to_world(np.concatenate([now[:, None, [_X, _Y]], corners], axis=1))
    s_all, d_all = reference.project(points)
    s, d = s_all[:, 0], d_all[:, 1:]  # the centres' arc lengths, the corners' lateral offsets
    # the box's distance from the route across it: 0 when its corners lie on both sides
    gap = np.where((d.min(axis=1) <= 0.0) & (d.max(axis=1) >= 0.0), 0.0, np.abs(d).min(axis=1))
    speed = np.hypot(now[:, _VX], now[:, _VY])
    ahead = s - s[0]
    blocking = seen & (ahead > 0.0) & (ahead <= config.ahead_m) & (gap <= config.lateral_m) \
        & (speed < config.standing_speed)
    blocking[0] = False
    if not blocking.any():
        return None
    return float(s[blocking].min())


class BlockedRouteTimer:
    """Whether the planner should add the side-pass family this cycle (see the module docs).

    ``update`` once per cycle, ``dt`` seconds apart; ``reset`` at the start of an episode."""

    def __init__(self, config: SidePassConfig | None = None, dt: float = 0.1) -> None:
        if not 0 < dt < math.inf:
            raise PlanningError(f"dt: must be > 0 and finite, got {dt!r}")
        self.config = config or SidePassConfig()
        self.dt = float(dt)
        self.reset()

    def reset(self) -> None:
        self._waited_s = 0.0
        self._until_s: float | None = None  # the arc length the AV must pass to end the side-pass

    @property
    def active(self) -> bool:
        return self._until_s is not None

    @property
    def waited_s(self) -> float:
        """How long the AV has stood behind a blocker so far (0 once the side-pass is on)."""
        return self._waited_s

    def update(self, scene: Scene, reference: ReferencePath, ego_speed: float) -> bool:
        cfg = self.config
        if not math.isfinite(ego_speed):
            raise PlanningError(f"ego_speed: must be finite, got {ego_speed}")
        blocker = route_blocker(scene, reference, cfg)
        s_av = float(reference.project(scene.origin[:2].astype(np.float64))[0])
        if self._until_s is not None:
            if blocker is not None:  # a further standing car ahead extends the manoeuvre
                self._until_s = max(self._until_s, blocker + cfg.clear_m)
            if s_av > self._until_s:
                self.reset()
            return self.active
        if blocker is not None and ego_speed < cfg.standing_speed:
            self._waited_s += self.dt
        else:
            self._waited_s = 0.0
        # the comparison allows for the float sum of 50 steps of 0.1 s falling short of 5.0
        if blocker is not None and self._waited_s >= cfg.wait_s - 1e-6:
            self._until_s = blocker + cfg.clear_m
            self._waited_s = 0.0
        return self.active
