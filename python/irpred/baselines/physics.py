"""Physics baselines: constant velocity (CV), constant acceleration (CA) and constant turn rate and
velocity (CTRV), as torch modules with the learned models' interface (one mode, K = 1).

Each agent is extrapolated from its own history, in its own current frame (x along its heading):

- ``cv``: the current velocity, kept;
- ``ca``: the current speed with the longitudinal acceleration of the last ``_RATE_WINDOW_S`` of
  history, along the current direction of motion; the speed stops at zero (no reversing);
- ``ctrv``: the current speed with the yaw rate of the last ``_RATE_WINDOW_S`` of history (clipped to
  +-``_MAX_YAW_RATE``, as DIPP's CTRV baseline clips it).

Covariances grow from each agent's own history residuals: the model's one-step velocity predictions
over the history give residual accelerations a_k (per axis, along / across the heading); their mean
square E[a^2] [m^2/s^4], floored at ``_MIN_ACCEL_SIGMA`` squared, stands in for the spectral density q
of a white-noise acceleration over a correlation time of 1 s (q = E[a^2] x 1 s), and the position
variance grows as q t^3 / 3 (the continuous Wiener-process acceleration model) on top of
``model.min_sigma`` squared. (The discrete relation q = E[a^2] dt would give a tenth of that variance
at the 0.1 s history step: with the residuals' heavy tails it covered 72-85 % of the truth within
2 sigma against 89-95 % as it is, session 33, so the 1 s scale stays.) So an agent that changed speed or
direction in its history gets a wider future, one that cruised a narrow one. No parameters: nothing
is trained (``trainable = False``); ``irpred report`` evaluates them directly.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from irpred.baselines.common import BatchInputs, batch_inputs, prediction_from_positions
from irpred.model.config import ModelConfig
from irpred.model.geometry import wrap_angle
from irpred.model.net import Prediction

__all__ = ["ConstantAcceleration", "ConstantTurnRateVelocity", "ConstantVelocity", "PhysicsBaseline"]

_RATE_WINDOW_S = 0.5  # [s] the history span the CA acceleration and the CTRV yaw rate are taken over
_MAX_YAW_RATE = 0.5  # [rad/s] DIPP's CTRV clip
_MAX_ACCEL = 8.0  # [m/s^2] bound of the CA acceleration (the kinematic decoder's max_accel)
_MIN_ACCEL_SIGMA = 0.2  # [m/s^2] floor of the residual acceleration's sigma (a cruising history has ~0)
_MOVING = 0.5  # [m/s] below this speed the direction of motion is the box's yaw


class PhysicsBaseline(nn.Module):
    """Shared machinery; subclasses define :meth:`_rollout` and :meth:`_one_step_velocity`."""

    trainable = False
    times: Tensor  # (T,) the future step times [s]

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        t = torch.arange(1, config.future_steps + 1, dtype=torch.float64) * config.dt
        self.register_buffer("times", t.float(), persistent=False)

    # --- per-model parts -------------------------------------------------------------------------
    def _rollout(self, inp: BatchInputs, rates: tuple[Tensor, Tensor]) -> Tensor:
        """(B, N, T, 2) future positions in each agent's frame."""
        raise NotImplementedError

    def _one_step_velocity(self, velocity: Tensor, rates: tuple[Tensor, Tensor]) -> Tensor:
        """The model's prediction of v[k] from v[k-1] (B, N, H-1, 2), for the residuals."""
        raise NotImplementedError

    # --- shared ------------------------------------------------------------------------------------
    def _rates(self, inp: BatchInputs) -> tuple[Tensor, Tensor]:
        """(longitudinal acceleration, yaw rate) (B, N) over the last _RATE_WINDOW_S of valid history;
        zeros where the window's first step is not valid."""
        dt = self.config.dt
        h = inp.local_xy.shape[2]
        lag = min(max(int(round(_RATE_WINDOW_S / dt)), 1), h - 1) if h > 1 else 0
        zero = torch.zeros_like(inp.valid, dtype=inp.history.dtype)
        if lag == 0:
            return zero, zero
        ok = inp.history_mask[:, :, -1] & inp.history_mask[:, :, -1 - lag]
        speed = torch.linalg.vector_norm(inp.local_velocity, dim=-1)
        accel = (speed[:, :, -1] - speed[:, :, -1 - lag]) / (lag * dt)
        yaw = inp.history[..., 2]
        rate = wrap_angle(yaw[:, :, -1] - yaw[:, :, -1 - lag]) / (lag * dt)
        accel = torch.where(ok, accel.clamp(-_MAX_ACCEL, _MAX_ACCEL), zero)
        rate = torch.where(ok, rate.clamp(-_MAX_YAW_RATE, _MAX_YAW_RATE), zero)
        return accel, rate

    def _heading(self, inp: BatchInputs) -> tuple[Tensor, Tensor]:
        """Current speed and direction of motion (B, N) in each agent's frame."""
        v = inp.local_velocity[:, :, -1]
        speed = torch.linalg.vector_norm(v, dim=-1)
        direction = torch.where(speed > _MOVING, torch.atan2(v[..., 1], v[..., 0]), torch.zeros_like(speed))
        return speed, direction

    def _sigmas(self, inp: BatchInputs, rates: tuple[Tensor, Tensor]) -> Tensor:
        """(B, N, T, 2) position sigmas along / across each agent's heading."""
        dt = self.config.dt
        v = inp.local_velocity
        pair = inp.history_mask[:, :, 1:] & inp.history_mask[:, :, :-1]  # (B, N, H-1)
        if v.shape[2] > 1:
            resid = (v[:, :, 1:] - self._one_step_velocity(v[:, :, :-1], rates)) / dt  # accelerations
            m = pair[..., None].to(v.dtype)
            q = (resid.square() * m).sum(2) / m.sum(2).clamp_min(1.0)  # (B, N, 2) mean square [m^2/s^4]
        else:
            q = torch.zeros_like(v[:, :, 0])
        q = q.clamp_min(_MIN_ACCEL_SIGMA**2)
        t = self.times.to(v.dtype)
        var = q[:, :, None, :] * (t**3 / 3.0)[None, None, :, None] + self.config.min_sigma**2
        return var.sqrt()

    def forward(self, batch: dict[str, Tensor]) -> Prediction:
        inp = batch_inputs(batch, self.config.num_map_types)
        rates = self._rates(inp)
        loc = self._rollout(inp, rates)[:, :, None]  # (B, N, 1, T, 2)
        scale = self._sigmas(inp, rates)[:, :, None]
        rho = torch.zeros_like(loc[..., 0])
        logits = torch.zeros(loc.shape[0], 1, dtype=loc.dtype, device=loc.device)
        return prediction_from_positions(loc, scale, rho, logits, inp)


class ConstantVelocity(PhysicsBaseline):
    """x(t) = v0 t in the agent's frame."""

    def _rollout(self, inp: BatchInputs, rates: tuple[Tensor, Tensor]) -> Tensor:
        t = self.times.to(inp.history.dtype)
        return inp.local_velocity[:, :, -1, None, :] * t[None, None, :, None]

    def _one_step_velocity(self, velocity: Tensor, rates: tuple[Tensor, Tensor]) -> Tensor:
        return velocity


class ConstantAcceleration(PhysicsBaseline):
    """Speed s(t) = max(s0 + a t, 0) along the current direction of motion."""

    def _rollout(self, inp: BatchInputs, rates: tuple[Tensor, Tensor]) -> Tensor:
        accel = rates[0]
        speed, direction = self._heading(inp)
        t = self.times.to(inp.history.dtype)[None, None]
        a = accel[..., None]
        s0 = speed[..., None]
        # distance travelled, stopping where the speed reaches zero under a braking acceleration
        t_stop = torch.where(a < 0, -s0 / a.clamp(max=-1e-9), torch.full_like(s0, math.inf))
        te = torch.minimum(t, t_stop)
        dist = s0 * te + 0.5 * a * te * te
        return torch.stack((dist * torch.cos(direction)[..., None], dist * torch.sin(direction)[..., None]), -1)

    def _one_step_velocity(self, velocity: Tensor, rates: tuple[Tensor, Tensor]) -> Tensor:
        speed = torch.linalg.vector_norm(velocity, dim=-1, keepdim=True)
        unit = velocity / speed.clamp_min(1e-6)
        new_speed = (speed + rates[0][:, :, None, None] * self.config.dt).clamp_min(0.0)
        return unit * new_speed


class ConstantTurnRateVelocity(PhysicsBaseline):
    """The current speed on an arc of the recent yaw rate (integrated at the prediction's dt)."""

    def _rollout(self, inp: BatchInputs, rates: tuple[Tensor, Tensor]) -> Tensor:
        dt = self.config.dt
        speed, direction = self._heading(inp)
        steps = self.times.to(inp.history.dtype) / dt  # 1..T
        # heading at the middle of each step: exact chord directions of the circular arc
        theta = direction[..., None] + rates[1][..., None] * (steps - 0.5)[None, None] * dt
        step_len = speed[..., None] * dt
        # chord of one step's arc: 2 R sin(w dt / 2) = v dt sinc(w dt / 2) (torch's sinc is sin(pi x) / (pi x))
        chord = step_len * torch.sinc(rates[1][..., None] * dt / (2 * math.pi))
        dxy = torch.stack((chord * torch.cos(theta), chord * torch.sin(theta)), -1)
        return dxy.cumsum(dim=2)

    def _one_step_velocity(self, velocity: Tensor, rates: tuple[Tensor, Tensor]) -> Tensor:
        w = rates[1][:, :, None] * self.config.dt
        c, s = torch.cos(w), torch.sin(w)
        vx, vy = velocity[..., 0], velocity[..., 1]
        return torch.stack((c * vx - s * vy, s * vx + c * vy), -1)
