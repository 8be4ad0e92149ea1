"""Deterministic scoring workloads shared by the benchmark and the tests.

Three scenes, each a set of candidate ego trajectories and predicted agents in the shapes of
``irpred.score_candidates`` (candidates (C, T, 4) x, y, yaw, speed; agents (N, M, T, ...)):

- :func:`intersection`: 4,096 candidates x 16 agents x 1 mode x 50 steps (dt 0.1 s). The scene of the
  Frenetix timing anchor (``shared/reference/frenetix-anchor``): an ego at 10 m/s on a road that bends
  gently left, a junction 22 m ahead, lead/follower/alongside cars, oncoming cars (one waiting to
  turn), crossing and waiting cars on the side road, a parked car. Constant-velocity predictions
  with covariance diag(0.5 + 0.5 t, 0.5 + 0.1 t) m^2 along/across the agent heading.
- :func:`multimodal`: the same with 6 modes per agent (keep going, brake, accelerate, drift left,
  drift right, start/stop) and mode probabilities.
- :func:`dense`: every agent within 3 m of every candidate at every step (no gating possible),
  1,024 candidates x 16 agents of all types.

Candidates are a Frenet grid, like the Frenetix sampling matrix: end time t1 x end speed x end
lateral offset, a quartic in s (speed reaches the end speed with zero acceleration at t1) and a
quintic in d (end offset, zero lateral speed and acceleration at t1), constant afterwards. Step t of
the candidates and of the predictions is the same instant t * dt, t = 1..T.

``quick=True`` gives small versions for tests. Import with ``sys.path.insert(0, "benches")``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

DT = 0.1
EGO_S0, EGO_V0 = 30.0, 10.0  # ego start arc length on the path and speed
EGO_SIZE = (4.5, 1.8)
AGENT_SIZE = (4.5, 1.8)
# covariance along / across the agent heading: var = VAR0 + growth * t  (m^2, t in s)
VAR0, VAR_GROWTH_LON, VAR_GROWTH_LAT = 0.5, 0.5, 0.1
JUNCTION_S = 22.0  # junction distance ahead of the ego

# The 16 agents of the junction (as in the Frenetix anchor): lane agents at (s offset, d, v, dir),
# crossing agents at (offset along the ego road, d on the side road, v, dir).
_AGENTS: tuple[dict[str, Any], ...] = (
    dict(kind="lane", s=15.0, d=0.0, v=8.0, dir=+1),  # lead vehicle, slower
    dict(kind="lane", s=5.0, d=-3.5, v=10.0, dir=+1),  # alongside, right lane
    dict(kind="lane", s=-8.0, d=-3.5, v=12.0, dir=+1),  # right lane, behind, faster
    dict(kind="lane", s=-12.0, d=0.0, v=10.0, dir=+1),  # follower
    dict(kind="lane", s=35.0, d=3.5, v=10.0, dir=-1),  # oncoming
    dict(kind="lane", s=60.0, d=3.5, v=10.0, dir=-1),  # oncoming, far
    dict(kind="lane", s=28.0, d=3.5, v=0.0, dir=-1),  # oncoming, waiting to turn
    dict(kind="cross", off=-1.75, d=-12.0, v=6.0, dir=+1),  # crossing from the right
    dict(kind="cross", off=+1.75, d=15.0, v=7.0, dir=-1),  # crossing from the left
    dict(kind="cross", off=-1.75, d=-9.0, v=0.0, dir=+1),  # waiting at the right stop line
    dict(kind="cross", off=+1.75, d=9.0, v=0.0, dir=-1),  # waiting at the left stop line
    dict(kind="cross", off=-1.75, d=-25.0, v=8.0, dir=+1),  # approaching from the right
    dict(kind="lane", s=22.0, d=-6.0, v=0.0, dir=+1),  # parked at the curb
    dict(kind="lane", s=-15.0, d=3.5, v=10.0, dir=-1),  # oncoming, already passed
    dict(kind="lane", s=45.0, d=0.0, v=10.0, dir=+1),  # far ahead, same lane
    dict(kind="lane", s=28.0, d=-3.5, v=6.0, dir=+1),  # right lane ahead, slow
)

# multimodal: (along-track acceleration m/s^2, lateral drift m at the horizon) per mode, probabilities
_MODES: tuple[tuple[float, float], ...] = ((0.0, 0.0), (-2.5, 0.0), (1.5, 0.0), (0.0, 1.5), (0.0, -1.5), (-1.0, 0.8))
_MODE_PROBS: tuple[float, ...] = (0.45, 0.15, 0.1, 0.1, 0.1, 0.1)
# dense: all road-user types, twice
_DENSE_TYPES: tuple[str, ...] = ("car", "van", "truck", "bus", "motorcycle", "cyclist", "pedestrian", "unknown") * 2
_DENSE_SIZES: dict[str, tuple[float, float]] = {
    "car": (4.5, 1.8), "van": (5.2, 2.0), "truck": (9.0, 2.5), "bus": (12.0, 2.55),
    "motorcycle": (2.2, 0.8), "cyclist": (1.8, 0.6), "pedestrian": (0.5, 0.5), "unknown": (4.0, 1.8),
}


class RefPath:
    """Reference path: straight, then a smooth left bend (curvature blends up to 1/300 m^-1 near s = 90 m)."""

    def __init__(self, length: float = 320.0, spacing: float = 0.5) -> None:
        s = np.arange(0.0, length + 1e-9, spacing)
        kappa = (1.0 / 300.0) * 0.5 * (1.0 + np.tanh((s - 90.0) / 20.0))
        theta = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * np.diff(s))])
        dx, dy = np.cos(theta), np.sin(theta)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (dx[1:] + dx[:-1]) * np.diff(s))])
        y = np.concatenate([[0.0], np.cumsum(0.5 * (dy[1:] + dy[:-1]) * np.diff(s))])
        self.s, self.theta, self.kappa = s, theta, kappa
        self.xy = np.stack([x, y], axis=1)

    def frame(self, s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Point, tangent, normal, heading and curvature at arc lengths s."""
        th = np.interp(s, self.s, self.theta)
        p = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1)
        tan = np.stack([np.cos(th), np.sin(th)], -1)
        nor = np.stack([-np.sin(th), np.cos(th)], -1)
        return p, tan, nor, th, np.interp(s, self.s, self.kappa)


@dataclass(frozen=True)
class FrenetGrid:
    """The candidate sampling: every combination of end time, end speed and end lateral offset."""

    t1: tuple[float, ...]
    v1: tuple[float, ...]
    d1: tuple[float, ...]

    def rows(self) -> FloatArray:
        """(C, 3) rows (t1, v1, d1) in the order of the candidates."""
        t1, v1, d1 = np.meshgrid(self.t1, self.v1, self.d1, indexing="ij")
        return np.stack([t1.ravel(), v1.ravel(), d1.ravel()], axis=1)


@dataclass(frozen=True)
class Workload:
    """One scene, ready for ``irpred.score_candidates(**w.score_kwargs())``."""

    name: str
    ego_states: FloatArray  # (C, T, 4)
    agent_means: FloatArray  # (N, M, T, 2)
    agent_covs: FloatArray  # (N, M, T, 2, 2)
    agent_yaws: FloatArray  # (N, M, T)
    agent_speeds: FloatArray  # (N, M, T)
    agent_sizes: FloatArray  # (N, 2)
    agent_types: tuple[str, ...]
    mode_probs: FloatArray  # (N, M)
    grid: FrenetGrid
    path: RefPath = field(repr=False)
    dt: float = DT
    ego_size: tuple[float, float] = EGO_SIZE

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """(C, N, M, T)."""
        c, t = self.ego_states.shape[:2]
        n, m = self.agent_means.shape[:2]
        return c, n, m, t

    @property
    def evaluations(self) -> int:
        """The number of (c, j, m, t) evaluations, C N M T."""
        return int(np.prod(self.shape))

    def score_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``irpred.score_candidates`` (and of the references)."""
        return dict(
            ego_states=self.ego_states,
            agent_means=self.agent_means,
            agent_covs=self.agent_covs,
            agent_sizes=self.agent_sizes,
            agent_types=list(self.agent_types),
            agent_yaws=self.agent_yaws,
            agent_speeds=self.agent_speeds,
            mode_probs=self.mode_probs,
            ego_size=self.ego_size,
            dt=self.dt,
        )

    def subset(self, candidates: slice | FloatArray) -> Workload:
        """The same scene with a subset of the candidates."""
        return Workload(self.name, self.ego_states[candidates], self.agent_means, self.agent_covs, self.agent_yaws,
                        self.agent_speeds, self.agent_sizes, self.agent_types, self.mode_probs, self.grid, self.path,
                        self.dt, self.ego_size)


# ------------------------------------------------------------------------------- candidates


def step_times(n_steps: int, dt: float) -> FloatArray:
    """The instants t * dt, t = 1..T, of the candidate and prediction steps."""
    return np.arange(1, n_steps + 1, dtype=np.float64) * dt


def frenet_profiles(rows: FloatArray, times: FloatArray, s0: float, v0: float) -> tuple[FloatArray, ...]:
    """Longitudinal (s, s') and lateral (d, d') profiles (C, T) of the (t1, v1, d1) rows, starting
    from s0, speed v0, zero acceleration, on the centre line (d = d' = d'' = 0)."""
    t1, v1, d1 = rows[:, 0:1], rows[:, 1:2], rows[:, 2:3]
    tau = np.minimum(times[None, :] / t1, 1.0)
    dv = v1 - v0
    # quartic s with s'(t1) = v1, s''(t1) = 0 from s'(0) = v0, s''(0) = 0: s' = v0 + dv (3 tau^2 - 2 tau^3)
    s_ramp = s0 + v0 * t1 * tau + dv * t1 * (tau**3 - 0.5 * tau**4)
    s = s_ramp + v1 * np.maximum(times[None, :] - t1, 0.0)
    ds = v0 + dv * (3.0 * tau**2 - 2.0 * tau**3)
    # quintic d from rest at 0 to rest at d1: d = d1 (10 tau^3 - 15 tau^4 + 6 tau^5)
    d = d1 * (10.0 * tau**3 - 15.0 * tau**4 + 6.0 * tau**5)
    dd = d1 * (30.0 * tau**2 - 60.0 * tau**3 + 30.0 * tau**4) / t1
    return s, ds, d, dd


def frenet_candidates(path: RefPath, grid: FrenetGrid, n_steps: int, dt: float, s0: float = EGO_S0,
                      v0: float = EGO_V0) -> FloatArray:
    """(C, T, 4) Cartesian x, y, yaw, speed of the grid's Frenet candidates at t = dt, ..., T dt."""
    times = step_times(n_steps, dt)
    s, ds, d, dd = frenet_profiles(grid.rows(), times, s0, v0)
    p, _, nor, th, kappa = path.frame(s)
    xy = p + d[..., None] * nor
    along = ds * (1.0 - kappa * d)
    yaw = th + np.arctan2(dd, along)
    speed = np.hypot(along, dd)
    return np.concatenate([xy, yaw[..., None], speed[..., None]], axis=-1)


# ----------------------------------------------------------------------------------- agents


def _covariances(yaw: FloatArray, times: FloatArray) -> FloatArray:
    """(..., T, 2, 2): diag(var_lon, var_lat) rotated into the heading, growing with t."""
    var_lon = VAR0 + VAR_GROWTH_LON * times
    var_lat = VAR0 + VAR_GROWTH_LAT * times
    c, s = np.cos(yaw), np.sin(yaw)
    cov = np.empty(yaw.shape + (2, 2))
    cov[..., 0, 0] = c * c * var_lon + s * s * var_lat
    cov[..., 1, 1] = s * s * var_lon + c * c * var_lat
    cov[..., 0, 1] = cov[..., 1, 0] = c * s * (var_lon - var_lat)
    return cov


def junction_tracks(path: RefPath, times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Constant-velocity positions (N, T, 2), headings (N, T) and speeds (N, T) of the 16 agents."""
    xy, yaw, speed = [], [], []
    for ob in _AGENTS:
        if ob["kind"] == "lane":
            s = EGO_S0 + ob["s"] + ob["dir"] * ob["v"] * times
            p, _, nor, th, _ = path.frame(s)
            xy.append(p + ob["d"] * nor)
            yaw.append(th + (0.0 if ob["dir"] > 0 else math.pi))
        else:
            p, tan, nor, th, _ = path.frame(np.array(EGO_S0 + JUNCTION_S))
            d = ob["d"] + ob["dir"] * ob["v"] * times
            xy.append(p + ob["off"] * tan + d[:, None] * nor)
            yaw.append(np.full_like(times, float(th) + ob["dir"] * math.pi / 2))
        speed.append(np.full_like(times, ob["v"]))
    return np.stack(xy), np.stack(yaw), np.stack(speed)


def _mode_variants(xy: FloatArray, yaw: FloatArray, speed: FloatArray, times: FloatArray) -> tuple[FloatArray, ...]:
    """(N, M, T, ...) modes: offsets along and across each track, from ``_MODES``."""
    horizon = times[-1]
    tan = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    nor = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    means, yaws, speeds = [], [], []
    for accel, drift in _MODES:
        # distance travelled under constant acceleration; a braking agent stops, it does not reverse
        t_move = times if accel >= 0.0 else np.minimum(times, speed / -accel)
        v = np.maximum(speed + accel * times, 0.0)
        along = speed * t_move + 0.5 * accel * t_move**2 - speed * times  # offset from the track
        tau = times / horizon
        lat = drift * (3.0 * tau**2 - 2.0 * tau**3)
        dlat = drift * (6.0 * tau - 6.0 * tau**2) / horizon
        means.append(xy + along[..., None] * tan + lat[None, :, None] * nor)
        moving = v > 1e-9
        yaws.append(yaw + np.where(moving, np.arctan2(dlat[None, :], np.where(moving, v, 1.0)), 0.0))
        speeds.append(np.hypot(v, np.where(moving, dlat[None, :], 0.0)))
    return np.stack(means, 1), np.stack(yaws, 1), np.stack(speeds, 1)


# -------------------------------------------------------------------------------- workloads


def _grid(quick: bool, full: FrenetGrid, small: FrenetGrid) -> FrenetGrid:
    return small if quick else full


_JUNCTION_GRID = FrenetGrid(tuple(np.linspace(1.5, 5.0, 8)), tuple(np.linspace(0.0, 22.0, 32)),
                            tuple(np.linspace(-5.0, 5.0, 16)))
_JUNCTION_GRID_QUICK = FrenetGrid((2.0, 4.0), tuple(np.linspace(0.0, 20.0, 4)), tuple(np.linspace(-3.5, 3.5, 4)))


def intersection(quick: bool = False, n_steps: int = 50, dt: float = DT) -> Workload:
    """The junction scene: 4,096 (quick: 32) candidates x 16 agents x 1 mode x ``n_steps`` steps."""
    path = RefPath()
    grid = _grid(quick, _JUNCTION_GRID, _JUNCTION_GRID_QUICK)
    times = step_times(n_steps, dt)
    xy, yaw, speed = junction_tracks(path, times)
    n = len(_AGENTS)
    return Workload(
        "stress", frenet_candidates(path, grid, n_steps, dt), xy[:, None], _covariances(yaw, times)[:, None],
        yaw[:, None], speed[:, None], np.tile(AGENT_SIZE, (n, 1)), ("car",) * n, np.ones((n, 1)), grid, path, dt,
    )


def multimodal(quick: bool = False, n_steps: int = 50, dt: float = DT) -> Workload:
    """The junction scene with 6 modes per agent: 4,096 (quick: 32) x 16 x 6 x ``n_steps``."""
    base = intersection(quick, n_steps, dt)
    times = step_times(n_steps, dt)
    means, yaws, speeds = _mode_variants(base.agent_means[:, 0], base.agent_yaws[:, 0], base.agent_speeds[:, 0], times)
    n, m = means.shape[:2]
    return Workload(
        "multimodal", base.ego_states, means, _covariances(yaws, times), yaws, speeds, base.agent_sizes,
        base.agent_types, np.tile(_MODE_PROBS, (n, 1)), base.grid, base.path, dt,
    )


_DENSE_GRID = FrenetGrid((2.0, 3.0, 4.0, 5.0), tuple(np.linspace(9.8, 10.2, 16)), tuple(np.linspace(-0.5, 0.5, 16)))
_DENSE_GRID_QUICK = FrenetGrid((2.0, 5.0), tuple(np.linspace(9.8, 10.2, 4)), tuple(np.linspace(-0.5, 0.5, 4)))
#: Every agent stays within this distance (m) of every candidate's centre at every step.
DENSE_MAX_DISTANCE_M = 3.0


def dense(quick: bool = False, n_steps: int = 50, dt: float = DT) -> Workload:
    """1,024 (quick: 32) candidates close to the nominal ego path and 16 agents of every type riding
    along it within 1.5 m of it, so that every (c, j, t) is within 3 m (nothing can be gated); agent j
    heads j pi / 8 off the path. ``crates/riskcore-bench/src/workloads.rs`` builds the same scene, and
    both are checked against ``benches/fixtures/dense_quick.npz``."""
    path = RefPath()
    grid = _grid(quick, _DENSE_GRID, _DENSE_GRID_QUICK)
    times = step_times(n_steps, dt)
    ego = frenet_candidates(path, grid, n_steps, dt)
    s_nominal = EGO_S0 + EGO_V0 * times
    p, tan, nor, th, _ = path.frame(s_nominal)
    n = len(_DENSE_TYPES)
    angle = 2.0 * math.pi * np.arange(n) / n
    radius = 0.5 + 1.0 * (np.arange(n) % 4) / 3.0  # 0.5 .. 1.5 m from the nominal path
    off_lon, off_lat = radius * np.cos(angle), radius * np.sin(angle)
    xy = p[None] + off_lon[:, None, None] * tan[None] + off_lat[:, None, None] * nor[None]
    # Headings turn by pi/8 from agent to agent (the agents still ride along the path), so the
    # covariances' correlation in the ego frame spans |rho| up to about 0.5 (the exact kernel's
    # every branch), as in the Rust definition (one definition: crates/riskcore-bench).
    yaw = th[None, :] + (np.pi / 8.0) * np.arange(n)[:, None]
    speed = np.full((n, n_steps), EGO_V0)
    dist = np.hypot(ego[:, None, :, 0] - xy[None, :, :, 0], ego[:, None, :, 1] - xy[None, :, :, 1])
    assert dist.max() <= DENSE_MAX_DISTANCE_M, f"dense workload: an agent is {dist.max():.2f} m from a candidate"
    sizes = np.array([_DENSE_SIZES[k] for k in _DENSE_TYPES])
    return Workload(
        "dense", ego, xy[:, None], _covariances(yaw, times)[:, None], yaw[:, None], speed[:, None], sizes,
        _DENSE_TYPES, np.ones((n, 1)), grid, path, dt,
    )


#: ``stress`` is the junction crash scene (no candidate is valid; most elements are near an agent):
#: a stress test of the branch and bound, not a planning cycle (``planning`` in bench_scoring.py is).
WORKLOADS = {"stress": intersection, "multimodal": multimodal, "dense": dense}

#: The pinned quick dense scene that both definitions (this file and crates/riskcore-bench) must build.
DENSE_QUICK_FIXTURE = Path(__file__).resolve().parent / "fixtures" / "dense_quick.npz"


def export_dense_quick(path: Path = DENSE_QUICK_FIXTURE) -> None:
    """Write the quick dense scene (the contract between the two definitions) to ``path``."""
    from irpred.risk import AGENT_TYPES

    w = dense(quick=True)
    np.savez_compressed(
        path, ego_states=w.ego_states, agent_means=w.agent_means, agent_covs=w.agent_covs,
        agent_yaws=w.agent_yaws, agent_speeds=w.agent_speeds, agent_sizes=w.agent_sizes,
        mode_probs=w.mode_probs, agent_types=np.array([AGENT_TYPES.index(t) for t in w.agent_types], np.int64),
    )
