"""The differentiable torch twin of the risk model (spec sections 2-5, paper mode): the training loss.

:func:`risk_loss` computes, batched over a leading dimension B (one ego trajectory per batch element),
the same quantities as the Rust core's ``score`` in ``probability_mode="paper"``:

- collision probability P (B, N, M, T): exact bivariate-normal rectangle integral of each of the three
  agent points (centre, front, rear) over the ego rectangle rotated with the ego yaw, combined by
  mean (default) or capped sum (:mod:`irpred.risk.torch_bvn`);
- harm H_ego, H_obs (B, N, M, T) from the mass-split delta-v and the impact areas (LR4S by default);
- risks R_ego,j = sum_m p_m max_t H_ego P and R_obs,j likewise (B, N);
- the costs safety, care, responsiveness and L_risk = w_s c_s + w_c c_c + w_r c_r (B,).

Differences from the core, on purpose: no road-boundary term (R_b = 0), no validity levels, no
planner terms, and P itself is never gated (the core skips points provably below
``gate_probability``, 1e-10 by default; here every BVN is evaluated, so values differ by less than that). As in the core
(``risk.rs``), only steps with P >= ``gate_probability`` of counted modes enter the risks and the
max harms: a piecewise-constant step selection, so agents that far away get no gradient. The maxima
over t, the |.| of the care cost and the area classification are kept exact (torch returns
subgradients at ties and kinks), so values agree with the core to 1e-6 relative. The impact-area
class is piecewise constant in the positions, so no gradient flows through it.

Kinematics derived from positions (agent yaw/speed, ego speed for (B, T, 3) input) follow
``crates/riskcore/src/kinematics.rs`` exactly.

Constants (harm tables, defaults) come from the core through :mod:`irpred.risk.tables`.
Bad input raises the classes of the core (:class:`irpred.ShapeError`, :class:`irpred.RangeError`, ...:
every one an :class:`irpred.RiskInputError`, a ``ValueError``, or an :class:`irpred.RiskTypeError`, a
``TypeError``), so ``except irpred.RiskInputError`` covers both implementations, with the ``arg``,
``index`` and ``rule`` attributes of the core's errors (none before session 38).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from irpred.risk import tables as risk_tables
from irpred.risk.agents import AgentPredictions
from irpred.risk.errors import named_error
from irpred.risk.scoring import (
    DEFAULT_EGO_SIZE,
    ConfigError,
    CovarianceError,
    EmptyInputError,
    InternalError,
    NonFiniteError,
    RangeError,
    RiskTypeError,
    ShapeError,
    UnknownNameError,
    ego_length_width,
)
from irpred.risk.tables import PartyHarm
from irpred.risk.torch_bvn import bvn_rectangle

__all__ = ["RiskTerms", "risk_loss", "collision_probability", "derive_heading_speed", "agent_masses", "harm"]

_TYPE_INDEX = {name: i for i, name in enumerate(risk_tables.AGENT_TYPES)}
_QUARTER = math.pi / 4.0
_THREE_QUARTERS = 3.0 * math.pi / 4.0
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class RiskTerms:
    """Output of :func:`risk_loss`. Per batch element (B,): ``risk_loss``, ``safety``, ``care``,
    ``responsiveness``; per agent (B, N): ``ego_risk`` (R_ego,j), ``agent_risk`` (R_obs,j); per
    (agent, mode, step) (B, N, M, T): ``collision_probability``, ``ego_harm``, ``agent_harm`` (the harms
    at least ``RiskConfig.harm_floor``, as they weight the probability)."""

    risk_loss: Tensor
    safety: Tensor
    care: Tensor
    responsiveness: Tensor
    ego_risk: Tensor
    agent_risk: Tensor
    collision_probability: Tensor
    ego_harm: Tensor
    agent_harm: Tensor


# ----------------------------------------------------------------------------------------- inputs


def _check_shape(t: Tensor, name: str, shape: Sequence[int | None]) -> None:
    if t.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, t.shape)):
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise named_error(ShapeError, f"{name}: expected shape {want}, got {tuple(t.shape)}")


def _float_tensor(x: Any, name: str, like: Tensor | None) -> Tensor:
    t = torch.as_tensor(x) if like is None else torch.as_tensor(x, device=like.device)
    if not t.is_floating_point():
        if like is None:
            raise named_error(RiskTypeError, f"{name}: expected a float32/float64 tensor, got {t.dtype}")
        t = t.to(like.dtype)
    if t.dtype not in (torch.float32, torch.float64):
        raise named_error(RiskTypeError, f"{name}: dtype must be float32 or float64, got {t.dtype}")
    if like is not None and t.dtype != like.dtype:
        t = t.to(like.dtype)
    if not bool(torch.isfinite(t).all()):
        raise named_error(NonFiniteError, f"{name}: must be finite (found NaN or inf)")
    return t


def _type_codes(types: Any, shape: tuple[int, int], device: torch.device) -> Tensor:
    if not torch.is_tensor(types):
        names = np.asarray(types)
        if names.dtype.kind in "US":  # type names, as score_candidates takes them ("too many dimensions
            # 'str'" from torch before session 32)
            unknown = sorted(set(names.ravel().tolist()) - set(_TYPE_INDEX))
            if unknown:
                raise named_error(UnknownNameError, f"agent_types: unknown name(s) {unknown} (allowed: "
                                       f"{', '.join(risk_tables.AGENT_TYPES)})")
            types = np.vectorize(_TYPE_INDEX.__getitem__, otypes=[np.int64])(names) if names.size else \
                np.zeros(names.shape, np.int64)
    t = torch.as_tensor(types, device=device)
    if t.dtype.is_floating_point or t.dtype == torch.bool:
        raise named_error(RiskTypeError, f"agent_types: expected integer type codes, got {t.dtype}")
    _check_shape(t, "agent_types", shape)
    if t.numel() and (int(t.min()) < 0 or int(t.max()) >= len(risk_tables.AGENT_TYPES)):
        allowed = ", ".join(risk_tables.AGENT_TYPES)
        raise named_error(RangeError, f"agent_types: codes must be in [0, {len(risk_tables.AGENT_TYPES)}) ({allowed})")
    return t.long()


# ------------------------------------------------------------------------------------- kinematics


def _safe_norm(x: Tensor, y: Tensor) -> Tensor:
    """sqrt(x^2 + y^2) with a zero (not NaN) gradient at the origin."""
    sq = x * x + y * y
    pos = sq > 0.0
    return torch.where(pos, torch.sqrt(torch.where(pos, sq, torch.ones_like(sq))), torch.zeros_like(sq))


def derive_heading_speed(positions: Tensor, dt: float, stationary_threshold_m: float) -> tuple[Tensor, Tensor]:
    """Heading and speed along the step axis (-2) of positions (..., T, 2), np.gradient-style.

    Per-step displacements are central differences inside and one-sided at the ends. A step whose
    |dx| and |dy| are both below ``stationary_threshold_m`` is stationary: it keeps the heading of the
    nearest earlier moving step (the first moving step's heading before it, 0 if it never moves).
    Speed is |displacement| / dt on every step. This is ``crates/riskcore/src/kinematics.rs``.
    """
    if positions.shape[-2] < 2:
        raise named_error(ShapeError,
                          f"positions: need at least 2 steps to derive heading and speed, got {positions.shape[-2]}")
    d = torch.gradient(positions, dim=-2)[0]  # metres per step
    dx, dy = d[..., 0], d[..., 1]
    moving = (dx.abs() >= stationary_threshold_m) | (dy.abs() >= stationary_threshold_m)
    safe_dx = torch.where(moving, dx, torch.ones_like(dx))
    safe_dy = torch.where(moving, dy, torch.zeros_like(dy))
    raw_yaw = torch.atan2(safe_dy, safe_dx)
    # index of the last moving step at or before t (else the first moving step), gathered
    t = positions.shape[-2]
    steps = torch.arange(t, device=positions.device).expand_as(moving)
    last_moving = torch.cummax(torch.where(moving, steps, torch.full_like(steps, -1)), dim=-1).values
    first_moving = torch.where(moving, steps, torch.full_like(steps, t)).min(dim=-1, keepdim=True).values
    src = torch.where(last_moving >= 0, last_moving, first_moving.expand_as(last_moving)).clamp(max=t - 1)
    yaw = torch.where(moving.any(dim=-1, keepdim=True), torch.gather(raw_yaw, -1, src), torch.zeros_like(raw_yaw))
    speed = _safe_norm(dx, dy) / dt
    return yaw, speed


def agent_masses(types: Tensor, sizes: Tensor) -> Tensor:
    """Masses in kg (..., N) from type codes (..., N) and true sizes (..., N, 2) (the core's rule)."""
    a, b, e = risk_tables.VEHICLE_MASS_REGRESSION
    regression = torch.clamp(a + b * (sizes[..., 0] * sizes[..., 1]) ** e, min=risk_tables.MIN_VEHICLE_MASS_KG)
    fixed = torch.zeros(len(risk_tables.AGENT_TYPES), dtype=sizes.dtype, device=sizes.device)
    uses_regression = torch.zeros(len(risk_tables.AGENT_TYPES), dtype=torch.bool, device=sizes.device)
    for i, name in enumerate(risk_tables.AGENT_TYPES):
        if name in risk_tables.FIXED_MASS_KG:
            fixed[i] = risk_tables.FIXED_MASS_KG[name]
        else:
            uses_regression[i] = True
    return torch.where(uses_regression[types], regression, fixed[types])


_masses_by_type = agent_masses  # risk_loss's keyword `agent_masses` shadows the function's name there


def _protected_mask(types: Tensor) -> Tensor:
    flags = torch.tensor(
        [name not in risk_tables.UNPROTECTED_TYPES for name in risk_tables.AGENT_TYPES], device=types.device
    )
    return flags[types]


# ---------------------------------------------------------------------------- collision probability


def collision_probability(
    ego_xy: Tensor,
    ego_yaw: Tensor,
    agent_means: Tensor,
    agent_covs: Tensor,
    agent_yaws: Tensor,
    agent_lengths: Tensor,
    ego_size: tuple[float, float],
    *,
    zero_cov_fallback: float,
    combine: str,
) -> Tensor:
    """Paper-mode P (B, N, M, T). ego_xy (B, T, 2), ego_yaw (B, T), agent_means (B, N, M, T, 2),
    agent_covs (B, N, M, T, 2, 2), agent_yaws (B, N, M, T), agent_lengths (B, N)."""
    cos_t = torch.cos(ego_yaw)[:, None, None, :]  # (B, 1, 1, T)
    sin_t = torch.sin(ego_yaw)[:, None, None, :]
    half_len = (0.5 * agent_lengths)[:, :, None, None]
    # the three agent points: centre, front, rear (spec: c+- = mu +- (L/2)(cos psi, sin psi))
    signs = torch.tensor([0.0, 1.0, -1.0], dtype=agent_means.dtype, device=agent_means.device)
    off_x = half_len * torch.cos(agent_yaws)
    off_y = half_len * torch.sin(agent_yaws)
    px = agent_means[..., 0, None] + signs * off_x[..., None]  # (B, N, M, T, 3)
    py = agent_means[..., 1, None] + signs * off_y[..., None]
    rel_x = px - ego_xy[:, None, None, :, 0, None]
    rel_y = py - ego_xy[:, None, None, :, 1, None]
    # into the ego frame: d = R(theta)^T (p - e), Sigma_e = R^T Sigma R
    c, s = cos_t[..., None], sin_t[..., None]
    d_lon = c * rel_x + s * rel_y
    d_lat = -s * rel_x + c * rel_y
    zero = (agent_covs == 0.0).all(dim=-1).all(dim=-1)
    eye = torch.eye(2, dtype=agent_covs.dtype, device=agent_covs.device) * zero_cov_fallback
    cov = torch.where(zero[..., None, None], eye, agent_covs)
    sxx, sxy, syy = cov[..., 0, 0], 0.5 * (cov[..., 0, 1] + cov[..., 1, 0]), cov[..., 1, 1]
    cos_t, sin_t = cos_t.expand_as(sxx), sin_t.expand_as(sxx)
    e_xx = cos_t * cos_t * sxx + 2.0 * cos_t * sin_t * sxy + sin_t * sin_t * syy
    e_yy = sin_t * sin_t * sxx - 2.0 * cos_t * sin_t * sxy + cos_t * cos_t * syy
    e_xy = (cos_t * cos_t - sin_t * sin_t) * sxy + cos_t * sin_t * (syy - sxx)
    cov_e = torch.stack([torch.stack([e_xx, e_xy], -1), torch.stack([e_xy, e_yy], -1)], -2)
    cov_e = cov_e[..., None, :, :].expand(*d_lon.shape, 2, 2)
    hl, hw = 0.5 * ego_size[0], 0.5 * ego_size[1]
    # X ~ N(d, Sigma_e) inside [-hl, hl] x [-hw, hw]  <=>  Z = X - d ~ N(0, Sigma_e) in the shifted box
    lower = torch.stack([-hl - d_lon, -hw - d_lat], -1)
    upper = torch.stack([hl - d_lon, hw - d_lat], -1)
    p_points = bvn_rectangle(lower, upper, cov_e)  # (B, N, M, T, 3)
    if combine == "mean":
        return p_points.mean(dim=-1)
    if combine == "sum":
        return torch.clamp(p_points.sum(dim=-1), max=1.0)
    raise named_error(ConfigError, f"config.combine: must be 'mean' or 'sum' (got {combine!r})")


# -------------------------------------------------------------------------------------------- harm


def _wrap(angle: Tensor) -> Tensor:
    """Into (-pi, pi], as the core's ``harm::wrap_angle`` (fmod, then one shift)."""
    w = torch.fmod(angle, 2.0 * math.pi)
    return torch.where(w > math.pi, w - 2.0 * math.pi, torch.where(w <= -math.pi, w + 2.0 * math.pi, w))


def _area_class(alpha: Tensor, scheme: str) -> Tensor:
    """Impact-area class index of angle alpha in (-pi, pi] (see :mod:`irpred.risk.tables`)."""
    a = alpha.abs()
    if scheme == "none":
        return torch.zeros_like(alpha, dtype=torch.long)
    if scheme == "4sym":
        return torch.where(a < _QUARTER, 0, torch.where(a < _THREE_QUARTERS, 1, 2))
    if scheme == "4asym":
        side = torch.where(alpha > 0.0, 1, 2)
        return torch.where(a < _QUARTER, 0, torch.where(a < _THREE_QUARTERS, side, 3))
    if scheme in ("12sym", "12asym"):
        deg = alpha / _DEG
        sector = torch.floor((deg.abs() - 15.0) / 30.0).long()  # 0..5 beyond the front sector
        clock = torch.where(deg > 0.0, 11 - sector, 1 + sector)
        clock = torch.where(sector >= 5, 6, clock)
        clock = torch.where(deg.abs() < 15.0, 0, clock)
        return torch.minimum(clock, 12 - clock) if scheme == "12sym" else clock
    raise InternalError(f"harm table: unknown area scheme {scheme!r} (allowed: {', '.join(risk_tables.AREA_SCHEMES)})")


def _party_harm(model: PartyHarm, dv: Tensor, alpha: Tensor) -> Tensor:
    """One party model at delta-v ``dv`` and impact angle ``alpha`` (no gradient through alpha)."""
    cls = _area_class(alpha.detach(), model.scheme)
    if model.kind == "logistic":
        area = torch.tensor(model.area_coefs, dtype=dv.dtype, device=dv.device)[cls]
        return torch.sigmoid(model.intercept + model.slope * dv + area)
    if model.kind == "ref_speed":
        v_ref = torch.tensor(model.v_refs, dtype=dv.dtype, device=dv.device)[cls]
        below = dv < v_ref
        ratio = torch.where(below, torch.clamp(dv, min=0.0) / v_ref, torch.ones_like(dv))
        return torch.where(below, ratio**model.exponent, torch.ones_like(dv))
    raise InternalError(f"harm table: unknown party-model kind {model.kind!r}")


def harm(
    table: risk_tables.HarmTable,
    dv: Tensor,
    alpha: Tensor,
    self_protected: Tensor,
    other_protected: Tensor,
) -> Tensor:
    """Harm of a party with delta-v ``dv`` and impact angle ``alpha`` (spec section 3)."""
    protected = torch.where(
        other_protected,
        _party_harm(table.protected, dv, alpha),
        _party_harm(table.protected_vs_unprotected, dv, alpha),
    )
    return torch.where(self_protected, protected, _party_harm(table.vulnerable, dv, alpha))


# -------------------------------------------------------------------------------------------- loss


def _broadcast_agents(agents: AgentPredictions, ego: Tensor, keywords: dict[str, Any]) -> dict[str, Any]:
    """An :class:`AgentPredictions` (one scene's agents) as the twin's (B, N, ...) agent tensors, the
    same agents for each of the B ego trajectories; no agent keyword may be given as well."""
    extra = sorted(k for k, v in keywords.items() if v is not None)
    if extra:
        raise named_error(RiskTypeError,
            f"{', '.join(extra)}: given together with an AgentPredictions, which already holds the agents"
        )
    b = int(ego.shape[0]) if ego.ndim >= 1 else 0

    def rep(x: Any, dtype: torch.dtype = ego.dtype) -> Tensor | None:
        if x is None:
            return None
        t = torch.as_tensor(np.array(x), dtype=dtype, device=ego.device)  # a writable copy of read-only arrays
        return t.expand(b, *t.shape)

    return dict(agent_means=rep(agents.means), agent_covs=rep(agents.covs), agent_sizes=rep(agents.sizes),
                agent_types=rep(agents.type_codes, torch.long), agent_yaws=rep(agents.yaws),
                agent_speeds=rep(agents.speeds), mode_probs=rep(agents.mode_probs), agent_masses=rep(agents.masses))


def risk_loss(
    ego_traj: Tensor,
    agent_means: Tensor | AgentPredictions,
    agent_covs: Tensor | None = None,
    agent_sizes: Tensor | None = None,
    agent_types: Tensor | None = None,
    *,
    agent_yaws: Tensor | None = None,
    agent_speeds: Tensor | None = None,
    mode_probs: Tensor | None = None,
    agent_masses: Tensor | None = None,
    agent_mask: Tensor | None = None,
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE,
    ego_type: str = "car",
    dt: float = 0.1,
    config: Any = None,
) -> RiskTerms:
    """The risk loss of B ego trajectories against their predicted agents (paper mode).

    The agents are (B, N, ...) tensors (below), or one :class:`irpred.AgentPredictions` that every
    ego trajectory is scored against (its arrays become constant tensors of the ego's dtype and device).

    Args:
        ego_traj: (B, T, 4) x, y, yaw, speed; or (B, T, 3) x, y, yaw (speed from the positions and dt).
        agent_means: (B, N, M, T, 2) predicted centres; step t is the same instant as ego step t; or an
            :class:`irpred.AgentPredictions`.
        agent_covs: (B, N, M, T, 2, 2) position covariances (symmetric PSD with positive variances;
            exactly zero is replaced by ``zero_cov_fallback`` * I).
        agent_sizes: (B, N, 2) true length and width.
        agent_types: (B, N) integer codes in the order of :data:`irpred.AGENT_TYPES`.
        agent_yaws, agent_speeds: (B, N, M, T); derived from the means when omitted.
        mode_probs: (B, N, M), rows summing to 1; uniform when omitted.
        agent_masses: (B, N) mass overrides in kg; the type rule of the core when omitted.
        agent_mask: (B, N) bool, False for padded agents (they get zero risk and do not count in n).
        ego_size: ego (length, width).
        ego_type: the ego's type name.
        dt: step length in seconds.
        config: an :class:`irpred.RiskConfig`, a dict of its fields, or None (the core's defaults).

    Returns:
        :class:`RiskTerms`.
    """
    cfg, table = _twin_config(config)
    ego_len, ego_wid = _ego_parameters(dt, ego_type, ego_size)
    ego = _float_tensor(ego_traj, "ego_traj", None)
    if ego.ndim != 3 or ego.shape[-1] not in (3, 4):
        raise named_error(ShapeError, f"ego_traj: expected shape (B, T, 4) or (B, T, 3), got {tuple(ego.shape)}")
    keywords = dict(agent_covs=agent_covs, agent_sizes=agent_sizes, agent_types=agent_types, agent_yaws=agent_yaws,
                    agent_speeds=agent_speeds, mode_probs=mode_probs, agent_masses=agent_masses)
    if isinstance(agent_means, AgentPredictions):
        keywords = _broadcast_agents(agent_means, ego, keywords)
    else:
        keywords["agent_means"] = agent_means
    agents = _agent_tensors(ego, keywords, agent_mask, cfg, dt)
    ego_xy, ego_yaw, ego_speed = _ego_kinematics(ego, dt)

    p = collision_probability(
        ego_xy, ego_yaw, agents.means, agents.covs, agents.yaws, agents.sizes[..., 0], (ego_len, ego_wid),
        zero_cov_fallback=float(cfg["zero_cov_fallback"]), combine=str(cfg["combine"]),
    )
    h_ego, h_obs = _harms(table, ego_xy, ego_yaw, ego_speed, ego_type, (ego_len, ego_wid), agents)
    # the least harm of either party (RiskConfig.harm_floor; 0: the model as it is)
    floor = float(cfg["harm_floor"])
    h_ego, h_obs = h_ego.clamp_min(floor), h_obs.clamp_min(floor)
    r_ego, r_obs, max_h_ego, max_h_obs = _risks(p, h_ego, h_obs, agents, float(cfg["gate_probability"]))
    safety, care, resp = _costs(r_ego, r_obs, max_h_ego, max_h_obs, agents.mask, cfg)
    loss = cfg["w_safety"] * safety + cfg["w_care"] * care + cfg["w_responsiveness"] * resp
    return RiskTerms(loss, safety, care, resp, r_ego, r_obs, p, h_ego, h_obs)


# ------------------------------------------------------------------------------- the loss's steps


def _twin_config(config: Any) -> tuple[dict[str, Any], risk_tables.HarmTable]:
    """The merged config and its harm table; refuses what the twin does not implement."""
    cfg = risk_tables.resolve_config(config)
    if cfg["probability_mode"] != "paper":
        raise named_error(ConfigError, "config.probability_mode: the torch twin implements 'paper' only "
                         f"(got {cfg['probability_mode']!r})")
    tables = risk_tables.harm_tables()
    if cfg["harm_model"] not in tables:
        raise named_error(ConfigError,
                          f"config.harm_model: unknown {cfg['harm_model']!r} (allowed: {', '.join(tables)})")
    if cfg["modes"] not in ("expected", "top"):
        raise named_error(ConfigError, f"config.modes: must be 'expected' or 'top' (got {cfg['modes']!r})")
    if cfg["care"] not in ("paper", "ego_pairs"):
        raise named_error(ConfigError, f"config.care: must be 'paper' or 'ego_pairs' (got {cfg['care']!r})")
    return cfg, tables[cfg["harm_model"]]


def _ego_parameters(dt: float, ego_type: str, ego_size: tuple[float, float]) -> tuple[float, float]:
    """Checks dt and the ego's type; returns the ego's (length, width)."""
    # a bool is no step length (dt=True was a 1 s step before session 38), as in score_candidates
    if isinstance(dt, bool) or not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise named_error(RangeError, f"dt: must be finite and > 0 (got {dt!r})")
    if ego_type not in _TYPE_INDEX:
        raise named_error(UnknownNameError,
                          f"ego_type: unknown name {ego_type!r} (allowed: {', '.join(risk_tables.AGENT_TYPES)})")
    ego_len, ego_wid = ego_length_width(ego_size)  # score_candidates' rule ("45" was a 4 m x 5 m ego)
    if not (math.isfinite(ego_len) and math.isfinite(ego_wid)):  # an infinite ego made every P NaN: loss 0
        raise named_error(NonFiniteError, f"ego_size: length and width must be finite (got {ego_size!r})")
    if not (ego_len > 0 and ego_wid > 0):
        raise named_error(RangeError, f"ego_size: length and width must be > 0 (got {ego_size!r})")
    return ego_len, ego_wid


@dataclass(frozen=True)
class _AgentTensors:
    """The checked agent inputs of one :func:`risk_loss` call, (B, N, ...) on the ego's dtype and device."""

    means: Tensor  # (B, N, M, T, 2)
    covs: Tensor  # (B, N, M, T, 2, 2)
    sizes: Tensor  # (B, N, 2)
    types: Tensor  # (B, N) long
    yaws: Tensor  # (B, N, M, T)
    speeds: Tensor  # (B, N, M, T)
    probs: Tensor  # (B, N, M), one-hot under modes="top"
    mask: Tensor  # (B, N) bool
    masses: Tensor | None  # (B, N) overrides in kg, None: the type rule


def _agent_tensors(ego: Tensor, given: dict[str, Any], agent_mask: Any, cfg: dict[str, Any],
                   dt: float) -> _AgentTensors:
    """The agent keyword inputs checked (shapes against the ego, PSD covariances, probabilities) and
    completed (derived yaw and speed, uniform mode probabilities, an all-true mask)."""
    if given["agent_covs"] is None or given["agent_sizes"] is None or given["agent_types"] is None:
        raise named_error(RiskTypeError,
                          "agent_covs, agent_sizes, agent_types: required with agent_means given as a tensor")
    b, t = int(ego.shape[0]), int(ego.shape[1])
    means = _float_tensor(given["agent_means"], "agent_means", ego)
    if means.ndim != 5:
        raise named_error(ShapeError, f"agent_means: expected shape (B, N, M, T, 2), got {tuple(means.shape)}")
    n, m = int(means.shape[1]), int(means.shape[2])
    if m == 0:  # the uniform mode probabilities divided by M (a bare ZeroDivisionError before)
        raise named_error(EmptyInputError, "agent_means: must not be empty (M (number of modes) is 0)")
    _check_shape(means, "agent_means", (b, n, m, t, 2))
    covs = _float_tensor(given["agent_covs"], "agent_covs", ego)
    _check_shape(covs, "agent_covs", (b, n, m, t, 2, 2))
    sizes = _float_tensor(given["agent_sizes"], "agent_sizes", ego)
    _check_shape(sizes, "agent_sizes", (b, n, 2))
    if not bool((sizes > 0).all()):
        raise named_error(RangeError, "agent_sizes: length and width must be > 0")
    types = _type_codes(given["agent_types"], (b, n), ego.device)
    _check_covariances(covs)

    agent_yaws, agent_speeds = given["agent_yaws"], given["agent_speeds"]
    if agent_yaws is None or agent_speeds is None:
        derived_yaw, derived_speed = derive_heading_speed(means, dt, cfg["stationary_threshold_m"])
    yaws = derived_yaw if agent_yaws is None else _float_tensor(agent_yaws, "agent_yaws", ego)
    speeds = derived_speed if agent_speeds is None else _float_tensor(agent_speeds, "agent_speeds", ego)
    _check_shape(yaws, "agent_yaws", (b, n, m, t))
    _check_shape(speeds, "agent_speeds", (b, n, m, t))
    probs = _mode_probs(given["mode_probs"], ego, (b, n, m), top=cfg["modes"] == "top")
    if agent_mask is None:
        mask = torch.ones((b, n), dtype=torch.bool, device=ego.device)
    else:
        mask = torch.as_tensor(agent_mask, device=ego.device)
        if mask.dtype != torch.bool:
            raise named_error(RiskTypeError, f"agent_mask: expected a bool tensor, got {mask.dtype}")
        _check_shape(mask, "agent_mask", (b, n))
    masses = None
    if given["agent_masses"] is not None:
        masses = _float_tensor(given["agent_masses"], "agent_masses", ego)
        _check_shape(masses, "agent_masses", (b, n))
        if not bool((masses > 0).all()):
            raise named_error(RangeError, "agent_masses: must be > 0")
    return _AgentTensors(means, covs, sizes, types, yaws, speeds, probs, mask, masses)


# The core's rule (crates/riskcore/src/input.rs, check_covariance; COV_SYMMETRY_RTOL = COV_PSD_RTOL =
# 1e-9) for float64; float32 covariances (a network's R Sigma R^T) are asymmetric by ~1e-7 relative.
_COV_RTOL = {torch.float64: 1e-9, torch.float32: 1e-5}
# The core's COV_UNSCALED_RANGE for float64; for float32 the range where rtol s² stays a normal float32.
_COV_UNSCALED_RANGE = {torch.float64: (1e-100, 1e100), torch.float32: (1e-15, 1e15)}


def _check_covariances(covs: Tensor) -> None:
    """Symmetric to a relative tolerance, then positive semi-definite with the mean off-diagonal (what
    the loss uses), as the core checks them: the old determinant test used c01 * c10, so
    [[1, 5], [0, 1]] passed and was averaged into an indefinite matrix (session 32)."""
    a, b, b2, d = covs[..., 0, 0], covs[..., 0, 1], covs[..., 1, 0], covs[..., 1, 1]
    rtol = _COV_RTOL[covs.dtype]
    # Scale-free as the core's (session 38): beyond _COV_UNSCALED_RANGE of the largest entry a d, b² and
    # s² can under- or overflow (an indefinite 1e200 m² matrix passed with a NaN determinant), so those
    # matrices are divided by their largest entry first; inside it the test runs on the entries as given.
    largest = torch.maximum(torch.maximum(a.abs(), d.abs()), torch.maximum(b.abs(), b2.abs()))
    low, high = _COV_UNSCALED_RANGE[covs.dtype]
    unit = torch.where((largest == 0) | ((largest >= low) & (largest <= high)), torch.ones_like(largest), largest)
    a, b, b2, d = a / unit, b / unit, b2 / unit, d / unit
    s = torch.maximum(a.abs(), d.abs())
    asym = (b - b2).abs() > rtol * torch.maximum(s, torch.maximum(b.abs(), b2.abs()))
    if bool(asym.any()):
        i = tuple(int(v) for v in asym.nonzero()[0])
        raise named_error(CovarianceError,
                          f"agent_covs[{', '.join(map(str, i))}]: covariance must be symmetric positive "
                          f"semi-definite (not symmetric: [0][1] = {float(covs[i][0, 1])} but [1][0] = "
                          f"{float(covs[i][1, 0])})")
    off = 0.5 * (b + b2)
    bad = (a < -rtol * s) | (d < -rtol * s) | (a * d - off * off < -rtol * s * s)
    if bool(bad.any()):
        i = tuple(int(v) for v in bad.nonzero()[0])
        raise named_error(CovarianceError,
                          f"agent_covs[{', '.join(map(str, i))}]: covariance must be symmetric positive "
                              f"semi-definite (got {covs[i].tolist()})")


def _mode_probs(mode_probs: Any, ego: Tensor, shape: tuple[int, int, int], top: bool) -> Tensor:
    """(B, N, M) mode probabilities: given (checked), else uniform; the one-hot top mode with ``top``."""
    if mode_probs is None:
        probs = torch.full(shape, 1.0 / shape[2], dtype=ego.dtype, device=ego.device)
    else:
        probs = _float_tensor(mode_probs, "mode_probs", ego)
        _check_shape(probs, "mode_probs", shape)
        tol = 1e-6 if probs.dtype == torch.float64 else 1e-4
        if bool((probs < 0).any()) or bool(((probs.sum(-1) - 1.0).abs() > tol).any()):
            raise named_error(RangeError, f"mode_probs: must be >= 0 with rows summing to 1 (tolerance {tol})")
    if top:
        probs = torch.nn.functional.one_hot(probs.argmax(-1), shape[2]).to(ego.dtype)
    return probs


def _ego_kinematics(ego: Tensor, dt: float) -> tuple[Tensor, Tensor, Tensor]:
    """The ego's positions (B, T, 2), yaw and speed (B, T); speed from the positions for (B, T, 3)."""
    ego_xy, ego_yaw = ego[..., :2], ego[..., 2]
    if ego.shape[-1] == 4:
        return ego_xy, ego_yaw, ego[..., 3]
    if ego.shape[1] < 2:
        raise named_error(ShapeError, "ego_traj: speed can only be derived from at least 2 steps")
    d = torch.gradient(ego_xy, dim=-2)[0]
    return ego_xy, ego_yaw, _safe_norm(d[..., 0], d[..., 1]) / dt


def _harms(table: risk_tables.HarmTable, ego_xy: Tensor, ego_yaw: Tensor, ego_speed: Tensor, ego_type: str,
           ego_size: tuple[float, float], agents: _AgentTensors) -> tuple[Tensor, Tensor]:
    """H_ego, H_obs (B, N, M, T), spec section 3: dv of a party = m_other / (m_self + m_other) |v_self - v_other|."""
    dtype, device = ego_xy.dtype, ego_xy.device
    ego_type_t = torch.full((1,), _TYPE_INDEX[ego_type], dtype=torch.long, device=device)
    ego_mass = _masses_by_type(ego_type_t, torch.tensor([list(ego_size)], dtype=dtype, device=device)).reshape(())
    if agents.masses is None:
        m_agent = _masses_by_type(agents.types, agents.sizes)[:, :, None, None]  # (B, N, 1, 1)
    else:
        m_agent = agents.masses[:, :, None, None]
    ev_x = (ego_speed * torch.cos(ego_yaw))[:, None, None, :]
    ev_y = (ego_speed * torch.sin(ego_yaw))[:, None, None, :]
    av_x = agents.speeds * torch.cos(agents.yaws)
    av_y = agents.speeds * torch.sin(agents.yaws)
    rel = _safe_norm(ev_x - av_x, ev_y - av_y)
    dv_ego = m_agent / (ego_mass + m_agent) * rel
    dv_obs = ego_mass / (ego_mass + m_agent) * rel
    with torch.no_grad():
        # directions by subtraction (not negation): coincident centres give atan2(+0, +0) = 0 for both
        # parties, as in the core
        ex, ey = ego_xy[:, None, None, :, 0], ego_xy[:, None, None, :, 1]
        mx, my = agents.means[..., 0], agents.means[..., 1]
        alpha_ego = _wrap(torch.atan2(my - ey, mx - ex) - ego_yaw[:, None, None, :])
        alpha_obs = _wrap(torch.atan2(ey - my, ex - mx) - agents.yaws)
    ego_protected = torch.tensor(ego_type not in risk_tables.UNPROTECTED_TYPES, device=device)
    agent_protected = _protected_mask(agents.types)[:, :, None, None]
    h_ego = harm(table, dv_ego, alpha_ego, ego_protected, agent_protected)
    h_obs = harm(table, dv_obs, alpha_obs, agent_protected, ego_protected)
    return h_ego, h_obs


def _risks(p: Tensor, h_ego: Tensor, h_obs: Tensor, agents: _AgentTensors,
           gate_probability: float) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """R_ego, R_obs and the max harms H_ego, H_obs over modes and steps, each (B, N) (spec section 4).

    Max over t per mode, then the mode expectation; padded agents count 0. As in the core (risk.rs):
    only steps with P >= gate_probability of counted modes (p_m > 0, or the top mode) contribute, to
    the risks and to the max harms."""
    probs = agents.probs
    live = (p >= gate_probability) & (probs > 0.0)[..., None] & agents.mask[:, :, None, None]
    zero = torch.zeros_like(p)
    r_ego = (torch.where(live, h_ego * p, zero).amax(dim=-1) * probs).sum(dim=-1)  # (B, N)
    r_obs = (torch.where(live, h_obs * p, zero).amax(dim=-1) * probs).sum(dim=-1)
    max_h_ego = torch.where(live, h_ego, zero).amax(dim=(-1, -2))  # over steps and modes
    max_h_obs = torch.where(live, h_obs, zero).amax(dim=(-1, -2))
    return r_ego, r_obs, max_h_ego, max_h_obs


def _costs(
    r_ego: Tensor, r_obs: Tensor, max_h_ego: Tensor, max_h_obs: Tensor, mask: Tensor, cfg: dict[str, Any]
) -> tuple[Tensor, Tensor, Tensor]:
    """Safety, care and responsiveness (spec section 5) of (B, N) risks; no boundary term."""
    n = mask.sum(dim=-1).to(r_ego.dtype)
    has_agents = n > 0
    n_safe = torch.where(has_agents, n, torch.ones_like(n))
    safety = torch.where(has_agents, (r_ego.sum(-1) + r_obs.sum(-1)) / (2.0 * n_safe), torch.zeros_like(n))
    if cfg["care"] == "paper":
        # participants: the ego (its total risk) and each real agent; ordered pairs, so each pair twice
        parts = torch.cat([r_ego.sum(-1, keepdim=True), r_obs], dim=-1)
        valid = torch.cat([torch.ones_like(mask[:, :1]), mask], dim=-1).to(r_ego.dtype)
        diff = (parts[:, :, None] - parts[:, None, :]).abs() * valid[:, :, None] * valid[:, None, :]
        care = diff.sum(dim=(-1, -2)) / n_safe
    else:
        care = ((r_ego - r_obs).abs() * mask.to(r_ego.dtype)).sum(-1) / n_safe
    care = torch.where(has_agents, care, torch.zeros_like(care))
    # responsiveness (costs.rs): the largest harm a participant at risk (R >= eps) could suffer; the
    # ego's is its largest harm against any agent, counted when its total risk is >= eps
    eps = float(cfg["responsiveness_eps"])
    zero = torch.zeros_like(max_h_ego)
    ego_worst = torch.where(mask, max_h_ego, zero).amax(dim=-1) if max_h_ego.shape[-1] else torch.zeros_like(n)
    ego_worst = torch.where(r_ego.sum(-1) >= eps, ego_worst, torch.zeros_like(ego_worst))
    agents_at_risk = torch.where(mask & (r_obs >= eps), max_h_obs, zero)
    worst = torch.maximum(ego_worst, agents_at_risk.amax(dim=-1)) if agents_at_risk.shape[-1] else ego_worst
    resp = worst ** float(cfg["responsiveness_exponent"])
    return safety, care, resp
