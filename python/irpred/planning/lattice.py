"""Candidate ego trajectories: a Frenet lattice along the AV's reference route.

Entry points:

- :class:`ReferencePath` — a smooth reference route (lane centrelines of the AV's route) with arc
  length, heading and curvature, and the Frenet <-> Cartesian maps;
- :class:`LatticeConfig` — the lattice's size (end speeds x end lateral offsets x durations) and its
  kinematic limits; :meth:`LatticeConfig.preset` gives about 250, 1,000, 4,000 or 10,000 candidates;
- :func:`frenet_lattice` — the lattice from the current ego state;
- :func:`seeded_candidates` — candidates around given AV futures (IR-Pred's own K predicted AV
  trajectories: the seed paper's risk-aware refinement);
- :func:`planning_candidates` — both families in one pass (what :class:`~irpred.planning.Planner` uses);
- :class:`Candidates` — ``(C, T, 4)`` world states (x, y, yaw, speed) with each candidate's
  parameters and family.

The longitudinal profile is a quartic in time from (v0, a0) to (v_end, 0) over the candidate's
duration, then constant speed. a0 is the AV's current acceleration and, with
``LatticeConfig.start_accelerations``, also each of those values (a further copy of the lattice per
value: a car that may change its acceleration at once, as highway-env's does, need not brake late
because it was accelerating a moment ago); the speed never goes below zero (a candidate that brakes to a stop
stays stopped). The lateral profile is a quintic in **arc length**, not in time, from the current
offset and heading to the end offset with zero slope and curvature, so that a stopped or slow car does
not slide sideways (the path stays drivable by a non-holonomic vehicle at any speed). Step t of a
candidate is the state at time (t + 1) dt after the current one, as the risk core expects.

The profiles along the reference are computed by the Rust crate ``frenet`` (through
``irpred._riskcore.frenet_build``, detached from the interpreter and on the planner's threads), and so
are projections onto it (``irpred._riskcore.frenet_project`` behind :meth:`ReferencePath.project`);
this module owns the reference path, the parameter grids, the jerk filter and the families.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from irpred import _riskcore

FloatArray = npt.NDArray[np.float64]

__all__ = ["Candidates", "EgoState", "LatticeConfig", "PlanningError", "ReferencePath", "frenet_lattice",
           "grid_candidates", "planning_candidates", "seeded_candidates", "DRIVE_LATTICE", "LATTICE_PRESETS"]


class PlanningError(ValueError):
    """Bad planning input (a scene without a route, a degenerate reference path, a bad lattice
    setting); the message names the argument and the rule."""


# ------------------------------------------------------------------------------- reference path


class ReferencePath:
    """A reference route as a densely resampled polyline with arc length, heading and curvature.

    ``points`` is a (K, 2) world polyline (K >= 2, at least 1 m long, not closed). It is resampled
    every ``spacing`` metres and extended straight by ``extension`` metres at its end, so that
    candidates that drive past the end of a route stay defined. A closed polyline (its last point on
    its first) is refused: the straight extension would lie along the loop's start, an AV just past
    the start would be projected beyond the end, and every candidate would leave the loop (session 38);
    pass the part of the loop ahead of the AV, shorter than a lap and re-cut as it drives (the AV is
    projected onto the nearest vertex of the whole route, so no part of the route or its extension may
    come back near it).
    """

    def __init__(self, points: npt.ArrayLike, *, spacing: float = 0.5, extension: float = 100.0) -> None:
        # spacing 0 was an OverflowError, 1e-9 a 1 TiB allocation, -1 two samples (a corner cut
        # diagonally); a NaN extension made the length NaN (session 32)
        if not (isinstance(spacing, (int, float, np.floating)) and 1e-3 <= spacing < np.inf):
            raise PlanningError(f"spacing: must be finite and >= 0.001 m, got {spacing!r}")
        if not (isinstance(extension, (int, float, np.floating)) and 0 <= extension <= 1e5):
            raise PlanningError(f"extension: must lie in [0, 1e5] m, got {extension!r}")
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise PlanningError(f"route: expected a (K, 2) polyline with K >= 2, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise PlanningError("route: points must be finite")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        pts = pts[np.concatenate([[True], seg > 1e-6])]
        if len(pts) < 2 or np.hypot(*(np.diff(pts, axis=0).T)).sum() < 1.0:
            raise PlanningError("route: the polyline must be at least 1 m long")
        if len(pts) > 2 and np.hypot(*(pts[-1] - pts[0])) <= 1e-6:  # the dedupe tolerance above
            raise PlanningError("route: a closed polyline (last point on the first) is not supported: pass "
                                "the part of the loop ahead of the AV, shorter than a lap")
        tail_dir = pts[-1] - pts[-2]
        tail_dir /= np.hypot(*tail_dir)
        if extension > 0:
            pts = np.vstack([pts, pts[-1] + extension * tail_dir])
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        s = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / spacing)) + 1))
        x = np.interp(s, arc, pts[:, 0])
        y = np.interp(s, arc, pts[:, 1])
        # heading from a smoothed tangent: polylines of circular lanes are exact, chunked ones kink
        dx, dy = np.gradient(x, s), np.gradient(y, s)
        heading = np.unwrap(np.arctan2(dy, dx))
        kernel = np.ones(5) / 5.0
        if len(heading) > 5:
            padded = np.concatenate([np.full(2, heading[0]), heading, np.full(2, heading[-1])])
            heading = np.convolve(padded, kernel, mode="valid")
        curvature = np.gradient(heading, s)
        self.s = s
        self.xy = np.stack([x, y], axis=1)
        self._x, self._y = x, y  # the columns of xy, contiguous (what the Rust lattice build reads)
        self.heading = heading
        self.curvature = curvature
        self.length = float(arc[-1] - max(extension, 0.0))

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling: the contiguous columns the Rust calls read are rebuilt from ``xy`` when the
        state lacks them, so a path pickled by a release that did not store them still plans."""
        state = {k: v for k, v in state.items() if k != "_xy_norm2"}  # what releases before this one kept
        self.__dict__.update(state)
        if "_x" not in state or "_y" not in state:
            xy = np.asarray(self.xy, dtype=np.float64)
            self._x, self._y = np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1])

    def frame_at(self, s: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Point (..., 2), heading (...) and curvature (...) of the reference at arc lengths ``s``;
        before its start the first sample, past its end straight on along the last heading (curvature
        0), as the Rust lattice build (``frenet``'s ``lerp``) continues it."""
        raw = np.asarray(s, dtype=np.float64)
        s = np.clip(raw, self.s[0], self.s[-1])
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        heading, curvature = np.interp(s, self.s, self.heading), np.interp(s, self.s, self.curvature)
        past = raw - self.s[-1]
        if np.any(past > 0):
            beyond = past > 0
            x = np.where(beyond, x + past * np.cos(heading), x)
            y = np.where(beyond, y + past * np.sin(heading), y)
            curvature = np.where(beyond, 0.0, curvature)
        return np.stack([x, y], axis=-1), heading, curvature

    def to_cartesian(self, s: npt.ArrayLike, d: npt.ArrayLike) -> FloatArray:
        """World points (..., 2) at arc length ``s`` and signed lateral offset ``d`` (left positive)."""
        p, h, _ = self.frame_at(s)
        d = np.asarray(d, dtype=np.float64)
        return p + d[..., None] * np.stack([-np.sin(h), np.cos(h)], axis=-1)

    def project(self, xy: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Arc length and signed lateral offset (left positive) of world points (..., 2).

        The nearest vertex of the resampled route first (lowest index on ties), then the exact foot
        point on its two adjacent segments; computed by the Rust crate ``frenet``
        (``irpred._riskcore.frenet_project``: a chunked vertex search instead of a points x vertices
        distance table)."""
        q = np.asarray(xy, dtype=np.float64)
        if q.ndim < 1 or q.shape[-1] != 2:
            raise PlanningError(f"xy: expected points of shape (..., 2), got shape {q.shape}")
        flat = np.ascontiguousarray(q.reshape(-1, 2))
        if not np.all(np.isfinite(flat)):
            raise PlanningError("xy: points must be finite")
        s, d = _riskcore.frenet_project(self.s, self._x, self._y, flat)
        return s.reshape(q.shape[:-1]), d.reshape(q.shape[:-1])


# ------------------------------------------------------------------------------------ lattice


#: The most candidate states (candidates x steps) a :class:`LatticeConfig` may ask for: 40x the
#: ``xl`` preset, 0.6 GB of (x, y, yaw, speed) float64 before any scoring.
MAX_LATTICE_STATES = 20_000_000


@dataclass(frozen=True)
class LatticeConfig:
    """The size and limits of the candidate set.

    The lattice is ``n_speeds`` end speeds evenly spaced from min_speed to max_speed, both included
    (``n_speeds=1`` is min_speed alone: with the default min_speed 0, candidates that only brake to a
    stop; set min_speed = max_speed for one end speed of your choice) x ``n_offsets`` end lateral
    offsets evenly spaced from -max_offset to max_offset (``n_offsets=1`` is offset 0 alone, the route
    itself; so is ``max_offset=0``) x ``durations`` (seconds to reach the end speed; each value once:
    a zero-width range or a repeated duration gives no copies of the same candidates), built from
    the AV's current acceleration and once more from each of ``start_accelerations`` [m/s^2] (families
    ``lattice:a0=<value>``; a value within 0.05 m/s^2 of the current acceleration adds nothing). The
    seeded family adds, per predicted AV future, ``seed_speed_deltas`` x ``seed_offset_deltas`` x
    ``seed_durations`` candidates around it (end speeds clipped to [min_speed, max_speed], end offsets
    to +-max(max_offset, 0.5) m: a future beyond them is seeded at the limit). Candidates that exceed
    ``max_jerk`` are dropped here; acceleration and curvature limits are passed to the risk core, whose
    validity level 0 marks them.
    """

    horizon_steps: int = 50
    dt: float = 0.1
    n_speeds: int = 25
    min_speed: float = 0.0
    max_speed: float = 12.0
    n_offsets: int = 5
    max_offset: float = 1.0
    durations: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0)
    lateral_distance_min: float = 5.0  # [m] the lateral blend takes at least this much arc length ...
    lateral_time: float = 1.5  # [s] ... or the distance covered at the current speed in this time
    seed_speed_deltas: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)
    seed_offset_deltas: tuple[float, ...] = (-0.3, 0.0, 0.3)
    seed_durations: tuple[float, ...] = (1.5, 3.0)
    max_acceleration: float = 8.0  # [m/s^2] |a|: passed to RiskConfig.max_acceleration
    max_curvature: float = 0.25  # [1/m]: passed to RiskConfig.max_curvature (highway-env's ego turns at 0.2)
    max_jerk: float = 30.0  # [m/s^3] |da/dt| of the longitudinal profile; above it a candidate is dropped
    start_accelerations: tuple[float, ...] = ()  # [m/s^2] further start accelerations of the lattice

    def __post_init__(self) -> None:
        ints = ("horizon_steps", "n_speeds", "n_offsets")
        for name in ints:
            value = getattr(self, name)
            # NumPy integers too (np.int64(50) was refused; session 37), stored as int
            if not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_)) or value < 1:
                raise PlanningError(f"LatticeConfig.{name} must be an integer >= 1, got {value!r}")
            if not isinstance(value, int):
                object.__setattr__(self, name, int(value))
        # numbers must be numbers: dt="0.1" and max_offset="1" were raw TypeErrors, dt=True a 1 s step
        # (session 37)
        for name in ("dt", "lateral_distance_min", "lateral_time", "max_acceleration", "max_curvature", "max_jerk",
                     "min_speed", "max_speed", "max_offset"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise PlanningError(f"LatticeConfig.{name} must be a number, got {value!r}")
        for name in ("dt", "lateral_distance_min", "lateral_time", "max_acceleration", "max_curvature", "max_jerk"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise PlanningError(f"LatticeConfig.{name} must be a positive finite number, got {value!r}")
        if not 0 <= self.min_speed <= self.max_speed or not np.isfinite(self.max_speed):
            raise PlanningError(f"LatticeConfig: need 0 <= min_speed <= max_speed, got {self.min_speed}, "
                                f"{self.max_speed}")
        if self.max_offset < 0 or not np.isfinite(self.max_offset):
            raise PlanningError(f"LatticeConfig.max_offset must be >= 0, got {self.max_offset}")
        # tuples of floats like the seed deltas: a list was unhashable, an array an ambiguous truth value,
        # strings a NumPy TypeError (session 37)
        durations = self._numbers("durations", " [s]")
        if not durations or any(not np.isfinite(d) or d <= 0 for d in durations):
            raise PlanningError(f"LatticeConfig.durations must be positive seconds, got {self.durations!r}")
        object.__setattr__(self, "durations", durations)
        seed_durations = self._numbers("seed_durations", " [s]")
        if any(not np.isfinite(d) or d <= 0 for d in seed_durations):
            raise PlanningError(f"LatticeConfig.seed_durations must be positive seconds, got {self.seed_durations!r}")
        object.__setattr__(self, "seed_durations", seed_durations)
        for name in ("seed_speed_deltas", "seed_offset_deltas"):
            # a NaN delta went through np.clip into NaN candidate states, found only by the core
            deltas = self._numbers(name)
            if not all(np.isfinite(d) for d in deltas):
                raise PlanningError(f"LatticeConfig.{name} must be finite, got {getattr(self, name)!r}")
            object.__setattr__(self, name, deltas)
        starts = self._numbers("start_accelerations", " [m/s^2]")
        if any(not np.isfinite(a) or abs(a) > self.max_acceleration for a in starts):
            raise PlanningError(f"LatticeConfig.start_accelerations must be finite with |a| <= max_acceleration "
                                f"({self.max_acceleration}), got {self.start_accelerations!r}")
        object.__setattr__(self, "start_accelerations", starts)
        if self.size * self.horizon_steps > MAX_LATTICE_STATES:
            # refused here, not by an allocation that the kernel's overcommit may grant and then kill
            raise PlanningError(f"LatticeConfig: {self.size:,} candidates x {self.horizon_steps:,} steps is more "
                                f"than {MAX_LATTICE_STATES:,} states (the presets go up to 10,000 x 50)")

    def _numbers(self, name: str, unit: str = "") -> tuple[float, ...]:
        """The field ``name`` as a tuple of floats (a YAML list is fine), or a :class:`PlanningError`."""
        value = getattr(self, name)
        try:
            # "12" iterated as 1, 2 and ("1", "2") or (True,) converted; numbers must be numbers, as for the
            # scalar fields (session 37)
            if isinstance(value, (str, bytes)) or any(isinstance(v, (str, bytes, bool, np.bool_)) for v in value):
                raise TypeError(name)
            return tuple(float(v) for v in value)
        except (TypeError, ValueError):
            raise PlanningError(f"LatticeConfig.{name} must be numbers{unit}, got {getattr(self, name)!r}") from None

    @property
    def size(self) -> int:
        """The number of lattice candidates (at most: before the seeded family, the jerk filter and
        dropping start accelerations equal to the current one)."""
        return self.n_speeds * self.n_offsets * len(self.durations) * (1 + len(self.start_accelerations))

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> LatticeConfig:
        """``small`` (250), ``default`` (1,000), ``large`` (4,000) or ``xl`` (10,000) candidates."""
        if name not in LATTICE_PRESETS:
            raise PlanningError(f"lattice preset: unknown name {name!r} (known: {', '.join(LATTICE_PRESETS)})")
        return replace(cls(), **{**LATTICE_PRESETS[name], **overrides})


def _durations(n: int) -> tuple[float, ...]:
    return tuple(float(v) for v in np.round(np.linspace(1.0, 5.0, n), 3))


#: Named lattice sizes (fields of :class:`LatticeConfig`).
LATTICE_PRESETS: dict[str, dict[str, Any]] = {
    "small": dict(n_speeds=10, n_offsets=5, durations=_durations(5)),  # 250
    "default": dict(n_speeds=25, n_offsets=5, durations=(1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0)),  # 1,000
    "large": dict(n_speeds=40, n_offsets=10, durations=_durations(10)),  # 4,000
    "xl": dict(n_speeds=50, n_offsets=20, durations=_durations(10)),  # 10,000
}

#: The lattice preset the driving entry points (``irpred drive``, ``irpred demo``,
#: :func:`irpred.planning.registry.build_planner`) use unless told otherwise: the one the closed-loop
#: figures were measured with and the planner weights were chosen for. Chosen against the 1,000-candidate
#: ``default`` preset on the tuning seeds 0-299 of intersection-v0 (``irpred-risk``): 19 crashes against
#: 25 (4 against 10 seeds only one of them crashed on, McNemar p = 0.18), 261 arrivals against 257 -- no
#: shown difference, so the evaluated one. ``default`` stays the preset the latency target is stated for.
DRIVE_LATTICE = "small"


@dataclass(frozen=True)
class Candidates:
    """A candidate set: ``states`` (C, T, 4) world x, y, yaw, speed; ``end_speed``, ``end_offset`` and
    ``duration`` (C,) its parameters; ``family`` (C,) int codes into ``family_names``."""

    states: FloatArray
    end_speed: FloatArray
    end_offset: FloatArray
    duration: FloatArray
    family: npt.NDArray[np.int64]
    family_names: tuple[str, ...] = field(default=("lattice",))

    def __len__(self) -> int:
        return int(self.states.shape[0])

    def family_of(self, c: int) -> str:
        return self.family_names[int(self.family[c])]

    def take(self, rows: npt.ArrayLike) -> Candidates:
        """The candidates at ``rows`` (indices or a (C,) bool mask), in that order, with the same
        family names."""
        rows = np.asarray(rows)
        if rows.size == 0 and rows.dtype != bool:
            rows = rows.astype(np.intp)  # np.asarray([]) is float64, an IndexError (session 37's review)
        return Candidates(states=self.states[rows], end_speed=self.end_speed[rows], end_offset=self.end_offset[rows],
                          duration=self.duration[rows], family=self.family[rows], family_names=self.family_names)

    @staticmethod
    def concatenate(parts: list[Candidates]) -> Candidates:
        names: list[str] = []
        families = []
        for part in parts:
            remap = []
            for name in part.family_names:
                if name not in names:
                    names.append(name)
                remap.append(names.index(name))
            families.append(np.asarray(remap, dtype=np.int64)[part.family])
        return Candidates(
            states=np.concatenate([p.states for p in parts]),
            end_speed=np.concatenate([p.end_speed for p in parts]),
            end_offset=np.concatenate([p.end_offset for p in parts]),
            duration=np.concatenate([p.duration for p in parts]),
            family=np.concatenate(families), family_names=tuple(names))


@dataclass(frozen=True)
class EgoState:
    """The AV's current state in the world frame."""

    x: float
    y: float
    yaw: float
    speed: float
    acceleration: float = 0.0


#: Integration substeps per step of the longitudinal arc length (trapezoidal: exact enough for the
#: cubic speed profile).
_SUBSTEPS = 4

#: [m/s^2] A start acceleration this close to the AV's current one adds no family of its own (its
#: candidates would nearly repeat the inherited lattice's).
_SAME_START = 0.05


#: [m] How far the AV may lie before the start of its route or past its (extended) end: the
#: projection clamps there, so the candidates started at the route's end point instead of at the AV (an
#: AV 20 m behind the start "stood still" 20 m ahead after 0.1 s; session 32).
ROUTE_END_TOLERANCE_M = 1.0

#: [rad] The largest heading error between the AV and its route that the lattice starts from: the
#: start slope dd/ds is tan(error), clipped here (tan diverges at 90 degrees). An AV further off its
#: route's heading (turned round, spun after a crash, a route given the wrong way) gets candidates
#: whose first step jumps to the clipped direction, with yaws and speeds to match (session 37's review:
#: on a reversed route every candidate stood for about 0.8 s and then swerved); such a route is not one
#: the lattice can follow: give the route along the AV's heading.
MAX_START_HEADING_ERROR_RAD = 1.2


def _check_ego(ego: EgoState) -> None:
    """A NaN yaw surfaced as "speed: must be finite", a NaN x as "xy: points must be finite"."""
    for name in ("x", "y", "yaw", "speed", "acceleration"):
        value = getattr(ego, name)
        if not (isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value)):
            raise PlanningError(f"ego.{name}: must be a finite number, got {value!r}")


def _check_on_route(reference: ReferencePath, ego: EgoState, s0: float) -> None:
    """The AV lies along its route: not more than :data:`ROUTE_END_TOLERANCE_M` before its first point
    or past its last one (the extension included), measured along the route's end directions."""
    here = np.array([ego.x, ego.y])
    for end, inward in ((0, 1), (-1, -1)):
        if abs(s0 - reference.s[end]) > 1e-9 * max(1.0, float(reference.s[-1])):
            continue
        tangent = np.array([np.cos(reference.heading[end]), np.sin(reference.heading[end])]) * inward
        beyond = -float((here - reference.xy[end]) @ tangent)
        if beyond > ROUTE_END_TOLERANCE_M:
            where = "before the start" if end == 0 else "past the end (its extension included)"
            raise PlanningError(f"ego: the AV lies {beyond:.1f} m {where} of the route; pass a route that "
                                f"covers the AV's position")


def _build(reference: ReferencePath, ego: EgoState, v_end: FloatArray, d_end: FloatArray, duration: FloatArray,
           config: LatticeConfig, num_threads: int | None = None) -> tuple[FloatArray, FloatArray]:
    """States (C, T, 4) and the max |jerk| (C,) of candidates with these parameters.

    The ego's Frenet start (its projection, heading error, progress rate and the lateral blend) is
    computed here; the profiles along the reference run in the Rust crate ``frenet``
    (``_riskcore.frenet_build``, detached from the interpreter), with the operations and their order
    of the NumPy code it replaced (``tests/test_lattice_build.py`` keeps that code as its oracle;
    ``benches/lattice_bits.py`` counts the differing bits): the build stage at 1,130 candidates took
    5.0-7.1 against 9.2-11.9 ms (README, "Cycle latency", session 14)."""
    _check_ego(ego)
    s0, d0 = reference.project(np.array([ego.x, ego.y]))
    _check_on_route(reference, ego, float(s0))
    _, h0, k0 = reference.frame_at(s0)
    heading_err = float(np.arctan2(np.sin(ego.yaw - h0), np.cos(ego.yaw - h0)))
    along0 = max(0.2, 1.0 - float(k0) * float(d0))
    # the current progress rate along the reference: a car off the reference or at an angle to it
    # advances slower (or faster, outside a curve) than its speed
    sdot0 = max(ego.speed, 0.0) * np.cos(heading_err) / along0
    clipped = np.clip(heading_err, -MAX_START_HEADING_ERROR_RAD, MAX_START_HEADING_ERROR_RAD)
    slope0_s = np.tan(clipped) * along0  # dd/ds
    blend = max(config.lateral_distance_min, ego.speed * config.lateral_time)
    states, max_jerk = _riskcore.frenet_build(
        reference.s, reference._x, reference._y, reference.heading, reference.curvature,
        np.ascontiguousarray(v_end, dtype=np.float64), np.ascontiguousarray(d_end, dtype=np.float64),
        np.ascontiguousarray(duration, dtype=np.float64),
        s0=float(s0), d0=float(d0), speed=float(sdot0), acceleration=float(ego.acceleration),
        slope=float(slope0_s * blend), blend=float(blend), steps=config.horizon_steps, dt=config.dt,
        substeps=_SUBSTEPS, num_threads=num_threads)
    return states, max_jerk


def _grid_parameters(end_speeds: npt.ArrayLike, end_offsets: npt.ArrayLike, durations: npt.ArrayLike
                     ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The (end speed, end offset, duration) triples of a grid, in that nesting order, checked."""
    vv, dd, tt = (a.ravel() for a in np.meshgrid(np.asarray(end_speeds, dtype=np.float64),
                                                 np.asarray(end_offsets, dtype=np.float64),
                                                 np.asarray(durations, dtype=np.float64), indexing="ij"))
    if vv.size == 0:
        raise PlanningError("grid_candidates: the grid is empty")
    if np.any(vv < 0) or np.any(tt <= 0) or not np.all(np.isfinite(np.concatenate([vv, dd, tt]))):
        raise PlanningError("grid_candidates: end speeds must be >= 0, durations > 0, all finite")
    return vv, dd, tt


def _grid_keep(jerk: FloatArray, config: LatticeConfig, drop_jerky: bool) -> npt.NDArray[np.bool_]:
    keep = jerk <= config.max_jerk if drop_jerky else np.ones(len(jerk), dtype=bool)
    if not keep.any():  # never return an empty set: keep the gentlest candidates
        keep = jerk <= jerk.min() + 1e-9
    return keep


def _selected(states: FloatArray, vv: FloatArray, dd: FloatArray, tt: FloatArray, family: npt.NDArray[np.int64],
              names: tuple[str, ...], keep: npt.NDArray[np.bool_]) -> Candidates:
    """The kept rows of built candidates (states and parameters row for row) as a :class:`Candidates`."""
    return Candidates(states=states, end_speed=vv, end_offset=dd, duration=tt, family=family,
                      family_names=names).take(keep)


def grid_candidates(reference: ReferencePath, ego: EgoState, end_speeds: npt.ArrayLike, end_offsets: npt.ArrayLike,
                    durations: npt.ArrayLike, config: LatticeConfig | None = None, *,
                    drop_jerky: bool = True, num_threads: int | None = None) -> Candidates:
    """The candidates of an explicit grid end speeds x end offsets x durations (in that nesting order)."""
    config = config or LatticeConfig()
    vv, dd, tt = _grid_parameters(end_speeds, end_offsets, durations)
    states, jerk = _build(reference, ego, vv, dd, tt, config, num_threads)
    return _selected(states, vv, dd, tt, np.zeros(len(vv), dtype=np.int64), ("lattice",),
                     _grid_keep(jerk, config, drop_jerky))


def _lattice_axes(config: LatticeConfig) -> tuple[FloatArray, FloatArray, tuple[float, ...]]:
    """The lattice's end speeds, end offsets and durations, each value once: a zero-width range
    (min_speed = max_speed, max_offset 0) or a repeated duration built n copies of the same candidates
    (session 39); the distinct values of other configs are the same, in the same order."""
    speeds = np.linspace(config.min_speed, config.max_speed, config.n_speeds) if config.max_speed > config.min_speed \
        else np.array([float(config.min_speed)])
    offsets = np.linspace(-config.max_offset, config.max_offset, config.n_offsets) \
        if config.n_offsets > 1 and config.max_offset > 0 else np.zeros(1)
    return speeds, offsets, tuple(dict.fromkeys(config.durations))


def _start_families(reference: ReferencePath, ego: EgoState, config: LatticeConfig, grid: tuple[FloatArray, ...],
                    num_threads: int | None) -> list[Candidates]:
    """The lattice ``grid`` (end speeds, offsets, durations) built again from each of the config's
    ``start_accelerations`` that differs from the AV's current one, family ``lattice:a0=<value>``
    each; candidates over ``max_jerk`` are dropped, a family left empty is left out."""
    parts: list[Candidates] = []
    done = [float(ego.acceleration)]
    vv, dd, tt = grid
    for a0 in config.start_accelerations:
        if min(abs(a0 - a) for a in done) <= _SAME_START:
            continue
        done.append(a0)
        states, jerk = _build(reference, replace(ego, acceleration=a0), vv, dd, tt, config, num_threads)
        keep = jerk <= config.max_jerk
        if keep.any():
            parts.append(_selected(states, vv, dd, tt, np.zeros(len(vv), dtype=np.int64), (f"lattice:a0={a0:g}",),
                                   keep))
    return parts


def frenet_lattice(reference: ReferencePath, ego: EgoState, config: LatticeConfig | None = None, *,
                   num_threads: int | None = None) -> Candidates:
    """The lattice of ``config`` from the current ego state along ``reference`` (with the further
    start accelerations of ``config``, if any)."""
    config = config or LatticeConfig()
    speeds, offsets, durations = _lattice_axes(config)
    base = grid_candidates(reference, ego, speeds, offsets, durations, config, num_threads=num_threads)
    extra = _start_families(reference, ego, config, _grid_parameters(speeds, offsets, durations),
                            num_threads) if config.start_accelerations else []
    return Candidates.concatenate([base, *extra]) if extra else base


def _seed_parameters(reference: ReferencePath, futures: npt.ArrayLike, config: LatticeConfig
                     ) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.int64], tuple[str, ...]]:
    """The (end speed, end offset, duration) triples around each finite future, their family codes and
    the family names (``prediction:k`` for future k)."""
    fut = np.asarray(futures, dtype=np.float64)
    if fut.ndim != 3 or fut.shape[-1] != 2 or fut.shape[1] < 2:
        raise PlanningError(f"futures: expected (K, T, 2) positions with T >= 2, got shape {fut.shape}")
    # the last second's steps (10 at dt 0.1 s): a fixed 10 averaged the last 2 s at dt 0.2 s, and a
    # braking future was seeded at the speed it had a second earlier (session 39)
    tail = min(max(1, int(round(1.0 / config.dt))), fut.shape[1] - 1)
    params: list[tuple[Any, ...]] = []
    finite = np.all(np.isfinite(fut), axis=(1, 2))
    s_all = np.full(fut.shape[:2], np.nan)
    d_all = np.full(fut.shape[:2], np.nan)
    if finite.any():  # one projection for every future
        s_all[finite], d_all[finite] = reference.project(fut[finite])
    for k in range(fut.shape[0]):
        if not finite[k]:
            continue
        s, d = s_all[k], d_all[k]
        v_k = max(0.0, float(s[-1] - s[-1 - tail]) / (tail * config.dt))
        d_k = float(d[-1])
        vv, dd, tt = (a.ravel() for a in np.meshgrid(
            np.clip(v_k + np.asarray(config.seed_speed_deltas), config.min_speed, config.max_speed),
            np.clip(d_k + np.asarray(config.seed_offset_deltas), -max(config.max_offset, 0.5),
                    max(config.max_offset, 0.5)),
            np.asarray(config.seed_durations), indexing="ij"))
        params.append((vv, dd, tt, np.full(len(vv), len(params), dtype=np.int64), k))
    if not params:
        empty = np.zeros(0)
        return empty, empty, empty, np.zeros(0, np.int64), ()
    vv, dd, tt, fam = (np.concatenate([p[i] for p in params]) for i in range(4))
    return vv, dd, tt, fam, tuple(f"prediction:{p[4]}" for p in params)


def seeded_candidates(reference: ReferencePath, ego: EgoState, futures: npt.ArrayLike,
                      config: LatticeConfig | None = None, *, num_threads: int | None = None) -> Candidates:
    """Candidates around each given AV future ``futures`` (K, T', 2) world positions.

    Each future is projected onto the reference; its end speed (the last second's progress) and its
    end lateral offset are the centre of a small grid (``seed_speed_deltas`` x ``seed_offset_deltas``
    x ``seed_durations``), whose end speeds are clipped to ``[min_speed, max_speed]`` and end offsets
    to ``+-max(max_offset, 0.5)`` m. Family ``prediction:k`` names the future a candidate comes from.
    """
    config = config or LatticeConfig()
    vv, dd, tt, fam, names = _seed_parameters(reference, futures, config)
    if not names:
        return Candidates(np.zeros((0, config.horizon_steps, 4)), np.zeros(0), np.zeros(0), np.zeros(0),
                          np.zeros(0, np.int64), ())
    states, jerk = _build(reference, ego, vv, dd, tt, config, num_threads)
    return _selected(states, vv, dd, tt, fam, names, jerk <= config.max_jerk)


def planning_candidates(reference: ReferencePath, ego: EgoState, config: LatticeConfig | None = None,
                        futures: npt.ArrayLike | None = None, *, num_threads: int | None = None) -> Candidates:
    """The planner's candidate set: :func:`frenet_lattice` plus, with ``futures``,
    :func:`seeded_candidates` around them (the same candidates, bit for bit, as concatenating the
    two, except that the lattice's further start-acceleration families come last), the inherited
    lattice and the seeds built in one pass (one reference projection, one longitudinal table and one
    copy of the kept states instead of two). ``num_threads``: threads of the build (as for scoring: the
    argument, else ``IRPRED_NUM_THREADS``, else the CPU count)."""
    config = config or LatticeConfig()
    speeds, offsets, durations = _lattice_axes(config)
    lv, ld, lt = _grid_parameters(speeds, offsets, durations)
    names: tuple[str, ...] = ()
    if futures is None:
        sv = sd = st = np.zeros(0)
        fam = np.zeros(0, np.int64)
    else:
        sv, sd, st, fam, names = _seed_parameters(reference, futures, config)
    vv, dd, tt = np.concatenate([lv, sv]), np.concatenate([ld, sd]), np.concatenate([lt, st])
    states, jerk = _build(reference, ego, vv, dd, tt, config, num_threads)
    n = len(lv)
    keep = np.concatenate([_grid_keep(jerk[:n], config, True), jerk[n:] <= config.max_jerk])
    # the seeded families follow "lattice" (code 0) in the order of their names, as
    # Candidates.concatenate of the two families would number them
    seeded = bool(keep[n:].any())
    family = np.concatenate([np.zeros(n, dtype=np.int64), fam + 1])
    both = _selected(states, vv, dd, tt, family, ("lattice",) + (names if seeded else ()), keep)
    extra = _start_families(reference, ego, config, (lv, ld, lt), num_threads) if config.start_accelerations else []
    return Candidates.concatenate([both, *extra]) if extra else both
