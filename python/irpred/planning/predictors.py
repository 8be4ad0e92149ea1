"""Predictors the planner can use besides IR-Pred: constant velocity with calibrated uncertainty.

Anything with ``predict(scenes) -> list[ScenePrediction]`` drives a :class:`irpred.planning.Planner`.
:class:`ConstantVelocityPredictor` needs no checkpoint and no torch: each agent keeps its current
velocity (from its history, which is causal: the last step's backward difference in live scenes), and
its position covariance grows with the horizon, separately along and across its heading:
sigma(t) = sigma0 + rate t + accel t^2. The default coefficients are fitted (:meth:`calibrate`) on the
built-in benchmark's train split so that the Gaussian is honest for constant-velocity residuals:
about 39 % of the truth inside the 1-sigma ellipse (see the README's planning section).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from irpred.prediction import ScenePrediction
from irpred.scene import HISTORY_FEATURES, Scene, rotation

__all__ = ["ConstantVelocityPredictor", "CvUncertainty"]

_X, _Y, _YAW, _VX, _VY = (HISTORY_FEATURES.index(n) for n in ("x", "y", "yaw", "vx", "vy"))


@dataclass(frozen=True)
class CvUncertainty:
    """sigma(t) = sigma0 + rate t + accel t^2 [m], along and across the agent's heading."""

    along: tuple[float, float, float] = (0.10, 0.45, 0.10)
    across: tuple[float, float, float] = (0.10, 0.15, 0.05)

    def sigmas(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = self.along[0] + self.along[1] * times + self.along[2] * times**2
        c = self.across[0] + self.across[1] * times + self.across[2] * times**2
        return a, c


class ConstantVelocityPredictor:
    """Constant-velocity futures (one mode) with growing, heading-aligned Gaussian uncertainty."""

    def __init__(self, steps: int = 50, dt: float = 0.1, uncertainty: CvUncertainty | None = None) -> None:
        if steps < 1 or not dt > 0:
            raise ValueError(f"ConstantVelocityPredictor: steps must be >= 1 and dt > 0, got {steps}, {dt}")
        self.steps = int(steps)
        self.dt = float(dt)
        self.uncertainty = uncertainty or CvUncertainty()

    def predict(self, scenes: Sequence[Scene] | Scene) -> list[ScenePrediction]:
        if isinstance(scenes, Scene):
            scenes = [scenes]
        return [self._one(scene) for scene in scenes]

    def _one(self, scene: Scene) -> ScenePrediction:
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
    def calibrate(scenes: Sequence[Scene], dt: float = 0.1) -> CvUncertainty:
        """Fit :class:`CvUncertainty` to constant-velocity residuals of ``scenes`` (with futures).

        Per horizon, the RMS of the along- and across-heading residuals over every agent with a valid
        future step; then a least-squares quadratic in t through them."""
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
        return CvUncertainty(along=tuple(float(max(v, 0.0)) for v in fa),  # type: ignore[arg-type]
                             across=tuple(float(max(v, 0.0)) for v in fc))  # type: ignore[arg-type]
