"""Predictors the planner can use besides IR-Pred: constant velocity with calibrated uncertainty.

Anything with ``predict(scenes) -> list[ScenePrediction]`` drives a :class:`irpred.planning.Planner`.
:class:`ConstantVelocityPredictor` needs no checkpoint and no torch: each agent keeps its current
velocity (from its history, which is causal: the last step's backward difference in live scenes), and
its position covariance grows with the horizon, separately along and across its heading:
sigma(t) = sigma0 + rate t + accel t^2. The default coefficients are fitted (:meth:`calibrate`) to
constant-velocity residuals on highway-env scenes so that the 2-sigma ellipse holds a Gaussian's share
of the truth (the tail is what a collision check needs; see :class:`CvUncertainty`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from irpred.prediction import ScenePrediction
from irpred.scene import HISTORY_FEATURES, Scene, rotation, validate_scenes

__all__ = ["ConstantVelocityPredictor", "CvUncertainty", "RestartModel", "restart_accelerations"]

_X, _Y, _YAW, _VX, _VY = (HISTORY_FEATURES.index(n) for n in ("x", "y", "yaw", "vx", "vy"))


@dataclass(frozen=True)
class CvUncertainty:
    """sigma(t) = sigma0 + rate t + accel t^2 [m], along and across the agent's heading."""

    # fitted by ConstantVelocityPredictor.calibrate on the train split of the 12-episode small benchmark
    # (`irpred data generate highway --episodes 12 --episodes-per-shard 3`, 133 scenes); on its val split
    # 90 % of the truth lies inside 2 sigma (a Gaussian: 86.5 %) and 85 % inside 1 sigma (heavy tails)
    along: tuple[float, float, float] = (0.026, 0.320, 0.111)
    across: tuple[float, float, float] = (0.026, 0.356, 0.056)

    def __post_init__(self) -> None:
        # a NaN coefficient gave NaN covariances for every valid agent, which the planner's pruning then
        # dropped without a word; a negative sigma0 squared into a wide covariance (session 37)
        for name in ("along", "across"):
            value = getattr(self, name)
            try:
                coefficients = tuple(float(v) for v in value) if not isinstance(value, (str, bytes)) else ()
            except (TypeError, ValueError):
                coefficients = ()
            if len(coefficients) != 3 or not all(math.isfinite(c) and c >= 0.0 for c in coefficients):
                raise ValueError(f"CvUncertainty.{name}: must be three finite numbers >= 0 (sigma0 [m], rate "
                                 f"[m/s], accel [m/s^2]), got {value!r}")
            object.__setattr__(self, name, coefficients)

    def sigmas(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.along[0] + self.along[1] * times + self.along[2] * times**2
        c = self.across[0] + self.across[1] * times + self.across[2] * times**2
        return a, c


@dataclass(frozen=True)
class RestartModel:
    """Who counts as speeding up, and how a speeding-up car's constant-acceleration future goes.

    IR-Pred's modes keep a car that is restarting (after it yielded, or behind a leader that moved
    off) near its current speed: on the closed loop's tuning seeds the best of its six modes misses
    such cars by 1.7 m at +2 s in the median, against 0.2 m for cars at a steady speed (benches/README,
    "How good are the forecasts the planner acts on"). ``Planner(restart_hedge=W)`` gives them one
    more mode that keeps their acceleration."""

    # m/s^2 over the history's last `window_steps` steps: the forecast table's "accelerating" rows
    min_acceleration: float = 1.5
    window_steps: int = 5
    # the acceleration kept is the measured one, at most this [m/s^2] (highway-env's IDM cars
    # accelerate at up to 3 from standstill; its yielding cars restart faster)
    max_acceleration: float = 4.0
    # [m/s] the speed the acceleration stops at (intersection-v0's lane speed limit is 10 m/s)
    max_speed: float = 10.0

    def __post_init__(self) -> None:
        # window_steps 2.5 was accepted and failed in restart_accelerations as an IndexError, "1" as a
        # TypeError on '>' (session 37)
        w = self.window_steps
        if isinstance(w, (bool, np.bool_)) or not isinstance(w, (int, np.integer)):
            raise ValueError(f"RestartModel.window_steps: must be an integer >= 1, got {w!r}")
        for name in ("min_acceleration", "max_acceleration", "max_speed"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ValueError(f"RestartModel.{name}: must be a number, got {value!r}")
        if not (self.min_acceleration > 0 and self.max_acceleration >= self.min_acceleration
                and self.max_speed > 0 and self.window_steps >= 1):
            raise ValueError("RestartModel: need min_acceleration > 0, max_acceleration >= min_acceleration, "
                             f"max_speed > 0 and window_steps >= 1, got {self}")


def restart_accelerations(scene: Scene, model: RestartModel | None = None, dt: float = 0.1) -> np.ndarray:
    """(N,) each agent's speed gain over the history's last ``model.window_steps`` steps (``dt`` s
    apart), per second, where it is at least ``model.min_acceleration`` and both ends are observed;
    NaN elsewhere and for the AV (slot 0)."""
    model = model or RestartModel()
    n, h = scene.num_agents, scene.history.shape[1]
    out = np.full(n, np.nan)
    w = model.window_steps
    if h <= w:
        return out
    speed = np.hypot(scene.history[:, :, _VX].astype(np.float64), scene.history[:, :, _VY].astype(np.float64))
    seen = scene.agent_mask & scene.history_mask[:, -1] & scene.history_mask[:, -1 - w]
    accel = (speed[:, -1] - speed[:, -1 - w]) / (w * dt)
    keep = seen & (accel >= model.min_acceleration)
    keep[0] = False
    out[keep] = accel[keep]
    return out


class ConstantVelocityPredictor:
    """Constant-velocity futures (one mode) with growing, heading-aligned Gaussian uncertainty."""

    def __init__(self, steps: int = 50, dt: float = 0.1, uncertainty: CvUncertainty | None = None) -> None:
        # 2.5 steps became 2, an infinite dt NaN futures marked valid (session 32)
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"ConstantVelocityPredictor: steps must be an integer >= 1, got {steps!r}")
        if isinstance(dt, (bool, np.bool_)) or not (isinstance(dt, (int, float, np.floating)) and np.isfinite(dt)
                                                     and dt > 0):
            raise ValueError(f"ConstantVelocityPredictor: dt must be finite and > 0, got {dt!r}")
        if uncertainty is not None and not isinstance(uncertainty, CvUncertainty):
            raise ValueError(f"ConstantVelocityPredictor: uncertainty must be a CvUncertainty or None, got "
                             f"{type(uncertainty).__name__}")
        self.steps = int(steps)
        self.dt = float(dt)
        self.uncertainty = uncertainty or CvUncertainty()

    def predict(self, scenes: Sequence[Scene] | Scene) -> list[ScenePrediction]:
        if isinstance(scenes, Scene):
            scenes = [scenes]
        validate_scenes(scenes)
        return [self._one(scene) for scene in scenes]

    def predict_accelerating(self, scene: Scene, accelerations: np.ndarray,
                             model: RestartModel | None = None) -> ScenePrediction:
        """Like :meth:`predict` for one scene, but agent i keeps ``accelerations[i]`` (m/s^2, at
        most ``model.max_acceleration``) along its direction of motion until ``model.max_speed``;
        NaN or <= 0 there: constant velocity. Same covariances."""
        validate_scenes([scene])
        model = model or RestartModel()
        a = np.asarray(accelerations, dtype=np.float64)
        if a.shape != (scene.num_agents,):
            raise ValueError(f"accelerations: expected shape ({scene.num_agents},), got {a.shape}")
        return self._one(scene, np.minimum(np.where(np.isfinite(a) & (a > 0), a, 0.0), model.max_acceleration),
                         model.max_speed)

    def _one(self, scene: Scene, accel: np.ndarray | None = None, max_speed: float = np.inf) -> ScenePrediction:
        n, T = scene.num_agents, self.steps
        times = (np.arange(T) + 1.0) * self.dt
        valid = scene.agent_mask & scene.history_mask[:, -1]
        cur = scene.history[:, -1].astype(np.float64)
        pos = cur[:, [_X, _Y]]
        vel = cur[:, [_VX, _VY]]
        speed = np.hypot(vel[:, 0], vel[:, 1])
        # the heading of the covariance: the velocity's direction when moving, else the box's yaw
        heading = np.where(speed > 0.5, np.arctan2(vel[:, 1], vel[:, 0]), cur[:, _YAW])
        means_local = pos[:, None] + vel[:, None] * times[None, :, None]  # (N, T, 2) scene frame
        if accel is not None and np.any(accel > 0):
            # distance along the direction of motion: v t + a t^2 / 2 until the speed reaches max_speed,
            # then max_speed (a car already faster keeps its speed)
            speeding = accel > 0
            t_cap = np.where(speeding, np.maximum(max_speed - speed, 0.0) / np.where(speeding, accel, 1.0), 0.0)
            tt = np.minimum(times[None, :], t_cap[:, None])  # (N, T)
            dist = speed[:, None] * tt + 0.5 * accel[:, None] * tt**2 + \
                np.maximum(speed, np.minimum(speed + accel * t_cap, max_speed))[:, None] * (times[None, :] - tt)
            direction = np.stack([np.cos(heading), np.sin(heading)], -1)
            means_local[speeding] = pos[speeding, None] + direction[speeding, None] * dist[speeding, :, None]
        s_along, s_across = self.uncertainty.sigmas(times)
        c, s = np.cos(heading), np.sin(heading)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
        diag = np.zeros((T, 2, 2))
        diag[:, 0, 0] = s_along**2
        diag[:, 1, 1] = s_across**2
        cov_local = rot[:, None] @ diag[None] @ np.swapaxes(rot, -1, -2)[:, None]  # (N, T, 2, 2)
        r = rotation(float(scene.origin[2]))
        world_xy = means_local @ r.T + scene.origin[:2]
        world_cov = r @ cov_local @ r.T
        world_cov = 0.5 * (world_cov + np.swapaxes(world_cov, -1, -2))
        yaw = np.broadcast_to((cur[:, _YAW] + scene.origin[2])[:, None], (n, T))
        yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
        means = world_xy[:, None].copy()
        covs = world_cov[:, None].copy()
        yaws = yaw[:, None].copy()
        means[~valid] = np.nan
        covs[~valid] = np.nan
        yaws[~valid] = np.nan
        return ScenePrediction(means=means, covariances=covs, yaw=yaws, mode_probs=np.ones(1),
                               lateral_probs=None, longitudinal_probs=None, valid=valid.copy(),
                               origin=scene.origin.copy())

    @staticmethod
    def calibrate(scenes: Sequence[Scene], dt: float = 0.1, coverage: float = 1.0 - np.exp(-2.0),
                  sigmas: float = 2.0) -> CvUncertainty:
        """Fit :class:`CvUncertainty` to constant-velocity residuals of ``scenes`` (with futures).

        Per horizon, the RMS of the along- and across-heading residuals over every agent with a valid
        future step; a least-squares quadratic in t through them; then one common scale so that the
        share of residuals inside the ``sigmas``-sigma ellipse is ``coverage`` (by default a Gaussian's
        86.5 % inside 2 sigma). Residuals are heavy-tailed (most agents keep their velocity, turning ones
        do not), so no single Gaussian matches both the core and the tail; the planner needs the tail."""
        along: list[list[float]] = []
        across: list[list[float]] = []
        for scene in scenes:
            T = scene.future.shape[1]
            if not along:
                along = [[] for _ in range(T)]
                across = [[] for _ in range(T)]
            times = (np.arange(T) + 1.0) * dt
            cur = scene.history[:, -1].astype(np.float64)
            ok = scene.agent_mask & scene.history_mask[:, -1]
            vel = cur[:, [_VX, _VY]]
            speed = np.hypot(vel[:, 0], vel[:, 1])
            heading = np.where(speed > 0.5, np.arctan2(vel[:, 1], vel[:, 0]), cur[:, _YAW])
            pred = cur[:, None, [_X, _Y]] + vel[:, None] * times[None, :, None]
            res = scene.future[:, :, :2].astype(np.float64) - pred
            c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
            ra = res[..., 0] * c + res[..., 1] * s
            rc = -res[..., 0] * s + res[..., 1] * c
            for t in range(T):
                m = ok & scene.future_mask[:, t]
                along[t].extend(ra[m, t].tolist())
                across[t].extend(rc[m, t].tolist())
        if not along or not along[0]:
            raise ValueError("calibrate: no agent with a valid future in the given scenes")
        times = (np.arange(len(along)) + 1.0) * dt
        rms_a = np.array([np.sqrt(np.mean(np.square(v))) if v else np.nan for v in along])
        rms_c = np.array([np.sqrt(np.mean(np.square(v))) if v else np.nan for v in across])
        keep = np.isfinite(rms_a)
        basis = np.stack([np.ones_like(times), times, times**2], 1)[keep]
        fa = np.linalg.lstsq(basis, rms_a[keep], rcond=None)[0]
        fc = np.linalg.lstsq(basis, rms_c[keep], rcond=None)[0]
        fa, fc = np.maximum(fa, 0.0), np.maximum(fc, 0.0)
        fa[0], fc[0] = max(fa[0], 0.05), max(fc[0], 0.05)  # never a zero covariance at the first step
        sa, sc = fa[0] + fa[1] * times + fa[2] * times**2, fc[0] + fc[1] * times + fc[2] * times**2
        md = []
        for t in range(len(along)):
            if along[t]:
                md.append((np.square(along[t]) / sa[t] ** 2) + np.square(across[t]) / sc[t] ** 2)
        scale = float(np.sqrt(np.quantile(np.concatenate(md), coverage)) / sigmas)
        return CvUncertainty(along=tuple(float(v * scale) for v in fa),  # type: ignore[arg-type]
                             across=tuple(float(v * scale) for v in fc))  # type: ignore[arg-type]
