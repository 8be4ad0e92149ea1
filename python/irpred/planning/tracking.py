"""Trajectory tracking: the chosen trajectory -> (acceleration, steering) for a kinematic bicycle.

highway-env's vehicle moves its centre along heading + beta with beta = atan(tan(delta) / 2), turns
at v sin(beta) / (L / 2), and integrates speed += a dt after moving (its ``Vehicle.step``). The
tracker therefore steers the **direction of motion** of the centre point:

- steering: the slip angle beta is the curvature feed-forward's steady-state slip
  sin(beta_ss) = kappa L / 2, plus a share of the heading error against where the car must point on
  the curve (the trajectory's tangent half a step ahead minus beta_ss), plus a Stanley-style
  correction atan(k e / v) of the cross-track error e; delta = atan(2 tan beta);
- speed: the acceleration that reaches the trajectory's speed of the next step (a proportional term
  of gain 1 / dt, the dead-beat choice for highway-env's Euler step), plus a small integral term.

Everything is in a right-handed world frame; :meth:`TrajectoryTracker.action` takes the vehicle state
and the trajectory in that frame and returns controls in that frame (positive steering turns left).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TrackerConfig", "TrajectoryTracker"]


@dataclass(frozen=True)
class TrackerConfig:
    length: float = 5.0  # [m] vehicle length (highway-env's bicycle: wheelbase = length)
    dt: float = 0.1  # [s] control period
    cross_track_gain: float = 1.5  # Stanley gain k [1/s]
    heading_gain: float = 0.5  # share of the heading error corrected through the slip each step
    speed_ki: float = 0.1  # [1/s^2]
    max_steering: float = np.pi / 4  # [rad]
    accel_range: tuple[float, float] = (-8.0, 4.0)  # [m/s^2]

    def __post_init__(self) -> None:
        # numbers must be numbers and accel_range a pair: length="5" was a raw TypeError on '<', a
        # three-element accel_range "too many values to unpack" (session 39)
        for name in ("length", "dt", "cross_track_gain", "heading_gain", "speed_ki", "max_steering"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"TrackerConfig.{name}: must be a number, got {value!r}")
        pair = self.accel_range
        if isinstance(pair, (str, bytes)) or not isinstance(pair, (tuple, list)) or len(pair) != 2 or any(
                isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating))
                for v in pair):
            raise ValueError(f"TrackerConfig.accel_range: must be two numbers (low, high) [m/s^2], got {pair!r}")
        for name in ("length", "dt"):
            if not 0 < getattr(self, name) < np.inf:
                raise ValueError(f"TrackerConfig.{name}: must be > 0 and finite, got {getattr(self, name)!r}")
        for name in ("cross_track_gain", "speed_ki"):
            if not 0 <= getattr(self, name) < np.inf:
                raise ValueError(f"TrackerConfig.{name}: must be >= 0 and finite, got {getattr(self, name)!r}")
        if not 0 <= self.heading_gain <= 1:
            raise ValueError(f"TrackerConfig.heading_gain: must lie in [0, 1] (a share), got {self.heading_gain!r}")
        if not 0 < self.max_steering < np.pi / 2:
            raise ValueError(f"TrackerConfig.max_steering: must lie in (0, pi/2) rad, got {self.max_steering!r}")
        lo, hi = self.accel_range
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < 0 < hi):
            raise ValueError(f"TrackerConfig.accel_range: must be finite (low, high) with low < 0 < high, "
                             f"got {self.accel_range!r}")


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)


class TrajectoryTracker:
    """Turns a (T, 4) trajectory (x, y, yaw, speed; step t at (t + 1) dt) into controls."""

    def __init__(self, config: TrackerConfig | None = None) -> None:
        self.config = config or TrackerConfig()
        self._integral = 0.0

    def reset(self) -> None:
        self._integral = 0.0

    def action(self, x: float, y: float, heading: float, speed: float, trajectory: np.ndarray,
               start: tuple[float, float] | None = None) -> tuple[float, float]:
        """(acceleration [m/s^2], steering [rad]) for the vehicle's current state.

        ``trajectory`` holds the states still ahead; ``start`` is the point the trajectory starts from
        (the position at planning time, when a plan is held for several control steps; the current
        position by default)."""
        cfg = self.config
        traj = np.asarray(trajectory, dtype=np.float64)
        if traj.ndim != 2 or traj.shape[1] < 4 or len(traj) < 1:
            raise ValueError(f"trajectory: expected (T, 4) states, got shape {traj.shape}")
        # a NaN state or trajectory came out as NaN controls, or as a plausible (0, 0) for a NaN x
        # (session 39): the env would have been stepped with them
        for name, value in (("x", x), ("y", y), ("heading", heading), ("speed", speed)):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(value):
                raise ValueError(f"{name}: must be a finite number, got {value!r}")
        if not np.all(np.isfinite(traj[:, :4])):
            raise ValueError("trajectory: must hold finite x, y, yaw and speed")
        here = np.array([x, y], dtype=np.float64)
        first = here if start is None else np.asarray(start, dtype=np.float64)
        if first.shape != (2,) or not np.all(np.isfinite(first)):
            raise ValueError(f"start: must be a finite (x, y) point, got {start!r}")
        path = np.vstack([first[None], traj[:, :2]])
        # cross-track error: signed distance to the trajectory polyline's nearest segment (left positive)
        seg = np.diff(path, axis=0)
        seg_len2 = np.maximum((seg**2).sum(1), 1e-12)
        u = np.clip(((here - path[:-1]) * seg).sum(1) / seg_len2, 0.0, 1.0)
        foot = path[:-1] + u[:, None] * seg
        k = int(np.argmin(((here - foot) ** 2).sum(1)))
        rel = here - foot[k]
        e = 0.0
        if seg_len2[k] > 1e-8:
            e = float((seg[k, 0] * rel[1] - seg[k, 1] * rel[0]) / np.sqrt(seg_len2[k]))
        # the tangent half a step ahead: the chord from the foot point to the point one step further on
        # (exact on a circular arc), so that the motion of the next step follows the path's curvature
        arc = np.concatenate([[0.0], np.cumsum(np.sqrt(seg_len2))])
        s_foot = arc[k] + u[k] * np.sqrt(seg_len2[k])
        moving = max(speed, float(traj[0, 3]), 0.5)
        s_next = min(s_foot + moving * cfg.dt, arc[-1])
        if s_next - s_foot > 1e-3:
            ahead = np.array([np.interp(s_next, arc, path[:, 0]), np.interp(s_next, arc, path[:, 1])])
            p_foot = foot[k]
            tangent = float(np.arctan2(ahead[1] - p_foot[1], ahead[0] - p_foot[0]))
        else:  # the trajectory stands still: keep the heading it ends with
            tangent = float(traj[-1, 2])
        # curvature feed-forward: the path's curvature over its first step, and the steady-state slip
        # that turns the heading at that rate (sin beta = kappa L / 2)
        kappa = 0.0
        if len(traj) > 1:
            step = float(np.hypot(*(traj[1, :2] - traj[0, :2])))
            if step > 0.05:
                kappa = _wrap(float(traj[1, 2] - traj[0, 2])) / step
        beta_ss = float(np.arcsin(np.clip(kappa * cfg.length / 2.0, -0.9, 0.9)))
        # heading feedback towards tangent - beta_ss (where the car points on the curve), and a
        # Stanley term on the cross-track error
        heading_err = _wrap(tangent - beta_ss - heading)
        beta = beta_ss + cfg.heading_gain * heading_err - float(np.arctan2(cfg.cross_track_gain * e, max(moving, 1.0)))
        beta_max = float(np.arctan(0.5 * np.tan(cfg.max_steering)))
        beta = float(np.clip(beta, -beta_max, beta_max))
        steering = float(np.arctan(2.0 * np.tan(beta)))
        # speed: the acceleration that reaches the next step's speed (highway-env integrates v += a dt
        # after moving), plus a small integral term against a steady bias
        v_target = float(traj[0, 3])
        err = v_target - speed
        self._integral = float(np.clip(self._integral + err * cfg.dt, -2.0, 2.0))
        accel = err / cfg.dt + cfg.speed_ki * self._integral
        accel = float(np.clip(accel, *cfg.accel_range))
        return accel, steering
