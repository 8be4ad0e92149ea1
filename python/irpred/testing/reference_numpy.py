"""Vectorised NumPy/SciPy reference of the whole risk pipeline (paper mode): P, H, R and the costs.

This is the "vectorised NumPy" baseline of the benchmark (the Rust core must beat it by 30x) and an
independent implementation the tests compare the core and the torch twin with. It works on
(C, N, M, T) arrays with no Python loop over candidates or steps; the only loop is over chunks of
candidates, to bound memory (a (C, N, M, T, 3 points, 4 corners, 20 nodes) temporary would not fit).

Like the core, it gates: a (c, j, m, t) whose three agent points each have a 1-D marginal bound
P(lo_i < Z_i < hi_i) below ``gate_probability`` is not integrated (its P is below the gate, it is set
to 0); everything else gets the exact BVN of :mod:`irpred.testing.bvn_numpy`. No road boundary, no validity
levels, no planner terms (the references cover sections 2-5).

Constants come from :mod:`irpred.risk.tables` (the core's tables when the extension is built).
Import it as ``from irpred.testing import reference_numpy``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.special import ndtr

from irpred.risk import tables as risk_tables
from irpred.risk.agents import AgentPredictions
from irpred.risk.scoring import DEFAULT_EGO_SIZE
from irpred.testing.bvn_numpy import bvn_rectangle_std

FloatArray = NDArray[np.float64]

#: Candidates per chunk: bounds the temporaries to a few hundred MB at N=16, T=50.
DEFAULT_CHUNK = 32


@dataclass(frozen=True)
class ReferenceScores:
    """Per candidate (C,): risk_loss, safety, care, responsiveness; per (C, N): ego_risk, agent_risk,
    max_harm (max of H_obs over counted modes and steps with P >= gate); the (C, N, M, T) probabilities."""

    risk_loss: FloatArray
    safety: FloatArray
    care: FloatArray
    responsiveness: FloatArray
    ego_risk: FloatArray
    agent_risk: FloatArray
    max_harm: FloatArray
    probability: FloatArray


@dataclass(frozen=True)
class Scene:
    """Normalised inputs: ego (C, T, 4), agents (N, M, T, ...), types as names."""

    ego: FloatArray
    means: FloatArray
    covs: FloatArray
    yaws: FloatArray
    speeds: FloatArray
    sizes: FloatArray
    types: tuple[str, ...]
    probs: FloatArray
    ego_size: tuple[float, float]
    ego_type: str
    dt: float
    masses: FloatArray | None = None  # (N,) overrides; None: the type rule


def _gradient(positions: FloatArray) -> FloatArray:
    """``np.gradient`` along axis -2 (steps), 0 for a single step as in the core (NumPy needs two)."""
    if positions.shape[-2] < 2:
        return np.zeros_like(positions, dtype=np.float64)
    return np.gradient(positions, axis=-2)


def derive_heading_speed(positions: FloatArray, dt: float, threshold: float) -> tuple[FloatArray, FloatArray]:
    """Heading and speed along axis -2 of (..., T, 2) positions: np.gradient displacements; a step with
    |dx| and |dy| below ``threshold`` is stationary (heading of the nearest earlier moving step, the
    first moving step's before it, 0 if never moving); speed |d| / dt (crates/riskcore/src/kinematics.rs)."""
    d = _gradient(positions)
    dx, dy = d[..., 0], d[..., 1]
    moving = (np.abs(dx) >= threshold) | (np.abs(dy) >= threshold)
    raw = np.arctan2(dy, dx)
    t = positions.shape[-2]
    steps = np.broadcast_to(np.arange(t), moving.shape)
    last = np.maximum.accumulate(np.where(moving, steps, -1), axis=-1)
    first = np.where(moving, steps, t).min(axis=-1, keepdims=True)
    src = np.minimum(np.where(last >= 0, last, first), t - 1)
    yaw = np.where(moving.any(axis=-1, keepdims=True), np.take_along_axis(raw, src, axis=-1), 0.0)
    speed = np.hypot(dx, dy) / dt
    return yaw, speed


def normalise(
    ego_states: Any,
    agent_means: Any,
    agent_covs: Any = None,
    agent_sizes: Any = None,
    agent_types: Any = None,
    *,
    agent_yaws: Any = None,
    agent_speeds: Any = None,
    mode_probs: Any = None,
    agent_masses: Any = None,
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE,
    ego_type: str = "car",
    dt: float = 0.1,
    stationary_threshold_m: float = 1e-4,
) -> Scene:
    """Inputs in the shapes of ``irpred.score_candidates`` -> :class:`Scene` (float64, M axis present).

    ``agent_means`` may be an :class:`irpred.AgentPredictions` (then no other agent argument is given)."""
    if isinstance(agent_means, AgentPredictions):
        given = [agent_covs, agent_sizes, agent_types, agent_yaws, agent_speeds, mode_probs, agent_masses]
        if any(v is not None for v in given):
            raise TypeError("agent arguments given together with an AgentPredictions")
        a = agent_means
        agent_means, agent_covs, agent_sizes, agent_types = a.means, a.covs, a.sizes, a.types
        agent_yaws, agent_speeds, mode_probs, agent_masses = a.yaws, a.speeds, a.mode_probs, a.masses
    ego = np.asarray(ego_states, float)
    if ego.ndim != 3 or ego.shape[-1] not in (3, 4):
        raise ValueError(f"ego_states: expected shape (C, T, 4) or (C, T, 3), got {ego.shape}")
    means = np.asarray(agent_means, float)
    covs = np.asarray(agent_covs, float)
    if means.ndim == 3:
        means, covs = means[:, None], covs[:, None]
    n, m, t = means.shape[:3]
    if means.shape != (n, m, t, 2) or covs.shape != (n, m, t, 2, 2) or t != ego.shape[1]:
        raise ValueError(f"agent_means/agent_covs: shapes {means.shape}/{covs.shape} do not match T={ego.shape[1]}")
    if ego.shape[-1] == 3:
        d = _gradient(ego[..., :2])
        ego = np.concatenate([ego, (np.hypot(d[..., 0], d[..., 1]) / dt)[..., None]], axis=-1)
    if agent_yaws is None or agent_speeds is None:
        yaw_d, speed_d = derive_heading_speed(means, dt, stationary_threshold_m)
    yaws = yaw_d if agent_yaws is None else np.asarray(agent_yaws, float).reshape(n, m, t)
    speeds = speed_d if agent_speeds is None else np.asarray(agent_speeds, float).reshape(n, m, t)
    names = tuple(risk_tables.AGENT_TYPES[int(v)] if not isinstance(v, str) else v for v in agent_types)
    probs = np.full((n, m), 1.0 / m) if mode_probs is None else np.asarray(mode_probs, float).reshape(n, m)
    masses = None if agent_masses is None else np.asarray(agent_masses, float).reshape(n)
    return Scene(ego, means, covs, yaws, speeds, np.asarray(agent_sizes, float), names, probs,
                 (float(ego_size[0]), float(ego_size[1])), ego_type, float(dt), masses)


# ------------------------------------------------------------------------------ probability


def _ego_frame_covariance(covs: FloatArray, zero_cov_fallback: float, cos_t: FloatArray, sin_t: FloatArray):
    """(N, M, T, 2, 2) world covariances, ego yaw cos/sin (C, 1, 1, T) -> ego-frame (xx, xy, yy)."""
    zero = np.all(covs == 0.0, axis=(-1, -2))
    sxx = np.where(zero, zero_cov_fallback, covs[..., 0, 0])
    syy = np.where(zero, zero_cov_fallback, covs[..., 1, 1])
    sxy = np.where(zero, 0.0, 0.5 * (covs[..., 0, 1] + covs[..., 1, 0]))
    c2, s2, cs = cos_t * cos_t, sin_t * sin_t, cos_t * sin_t
    e_xx = c2 * sxx + 2.0 * cs * sxy + s2 * syy
    e_yy = s2 * sxx - 2.0 * cs * sxy + c2 * syy
    e_xy = (c2 - s2) * sxy + cs * (syy - sxx)
    return e_xx, e_xy, e_yy


def _probability_chunk(scene: Scene, ego: FloatArray, cfg: dict[str, Any]) -> FloatArray:
    """P (c, N, M, T) for a chunk of candidates ego (c, T, 4)."""
    cos_t = np.cos(ego[..., 2])[:, None, None, :]
    sin_t = np.sin(ego[..., 2])[:, None, None, :]
    half = 0.5 * scene.sizes[:, 0][:, None, None]
    signs = np.array([0.0, 1.0, -1.0])
    px = scene.means[..., 0, None] + signs * (half * np.cos(scene.yaws))[..., None]  # (N, M, T, 3)
    py = scene.means[..., 1, None] + signs * (half * np.sin(scene.yaws))[..., None]
    rx = px[None] - ego[:, None, None, :, 0, None]  # (c, N, M, T, 3)
    ry = py[None] - ego[:, None, None, :, 1, None]
    c, s = cos_t[..., None], sin_t[..., None]
    d_lon = c * rx + s * ry
    d_lat = -s * rx + c * ry
    e_xx, e_xy, e_yy = _ego_frame_covariance(scene.covs, float(cfg["zero_cov_fallback"]), cos_t, sin_t)
    if np.any(~(e_xx > 0.0)) or np.any(~(e_yy > 0.0)):
        raise ValueError("agent_covs: the reference needs positive variances along both ego axes")
    sx, sy = np.sqrt(e_xx)[..., None], np.sqrt(e_yy)[..., None]
    rho = np.clip(e_xy / (np.sqrt(e_xx) * np.sqrt(e_yy)), -1.0, 1.0)[..., None]
    hl, hw = 0.5 * scene.ego_size[0], 0.5 * scene.ego_size[1]
    a1, b1 = (-hl - d_lon) / sx, (hl - d_lon) / sx
    a2, b2 = (-hw - d_lat) / sy, (hw - d_lat) / sy
    # gate: the 1-D marginals bound the rectangle probability; skip points provably below the gate
    per_point = float(cfg["gate_probability"]) / (3.0 if cfg["combine"] == "sum" else 1.0)
    bound = np.minimum(_interval(a1, b1), _interval(a2, b2))
    live = bound >= per_point
    p_points = np.zeros(d_lon.shape)
    if np.any(live):
        rr = np.broadcast_to(rho, d_lon.shape)
        p_points[live] = bvn_rectangle_std(a1[live], b1[live], a2[live], b2[live], rr[live])
    if cfg["combine"] == "mean":
        return p_points.mean(axis=-1)
    return np.minimum(p_points.sum(axis=-1), 1.0)


def _interval(a: FloatArray, b: FloatArray) -> FloatArray:
    """P(a < Z < b) for a standard normal, computed in the tail that keeps relative accuracy."""
    upper_side = a + b > 0.0
    return np.where(upper_side, ndtr(-a) - ndtr(-b), ndtr(b) - ndtr(a))


# ------------------------------------------------------------------------------------- harm


def _wrap(a: FloatArray) -> FloatArray:
    """Into (-pi, pi], as the core's ``harm::wrap_angle`` (fmod, then one shift)."""
    w = np.fmod(a, 2.0 * math.pi)
    return np.where(w > math.pi, w - 2.0 * math.pi, np.where(w <= -math.pi, w + 2.0 * math.pi, w))


def area_class(alpha: FloatArray, scheme: str) -> NDArray[np.int64]:
    """Impact-area class of wrapped angles (the classes of :mod:`irpred.risk.tables`)."""
    deg = np.degrees(alpha)
    a = np.abs(deg)
    if scheme == "none":
        return np.zeros(alpha.shape, np.int64)
    if scheme == "4sym":
        return np.select([a < 45.0, a < 135.0], [0, 1], 2)
    if scheme == "4asym":
        return np.select([a < 45.0, (deg >= 45.0) & (deg < 135.0), (deg > -135.0) & (deg <= -45.0)], [0, 1, 2], 3)
    sector = np.floor((a - 15.0) / 30.0).astype(np.int64)
    clock = np.where(deg > 0.0, 11 - sector, 1 + sector)
    clock = np.where(sector >= 5, 6, clock)
    clock = np.where(a < 15.0, 0, clock)
    if scheme == "12sym":
        return np.minimum(clock, 12 - clock)
    if scheme == "12asym":
        return clock
    raise ValueError(f"scheme: unknown area scheme {scheme!r}")


def party_harm(model: risk_tables.PartyHarm, dv: FloatArray, alpha: FloatArray) -> FloatArray:
    """One party model at delta-v ``dv`` (m/s) and impact angle ``alpha``."""
    cls = area_class(alpha, model.scheme)
    if model.kind == "logistic":
        z = model.intercept + model.slope * dv + np.asarray(model.area_coefs)[cls]
        return 1.0 / (1.0 + np.exp(-z))
    v_ref = np.asarray(model.v_refs)[cls]
    return np.where(dv < v_ref, (np.maximum(dv, 0.0) / v_ref) ** model.exponent, 1.0)


def _agent_masses(scene: Scene) -> FloatArray:
    """(N,) masses in kg: the overrides, else the core's type rule."""
    if scene.masses is not None:
        return scene.masses
    return np.array([risk_tables.agent_mass(k, length, width) for k, (length, width) in zip(scene.types, scene.sizes)])


def _harm_chunk(scene: Scene, ego: FloatArray, table: risk_tables.HarmTable) -> tuple[FloatArray, FloatArray]:
    """(H_ego, H_obs), each (c, N, M, T)."""
    m_ego = risk_tables.agent_mass(scene.ego_type, *scene.ego_size)
    m_obs = _agent_masses(scene)[:, None, None]
    ex, ey, eyaw, ev = (ego[:, None, None, :, i] for i in range(4))
    rel = np.hypot(ev * np.cos(eyaw) - scene.speeds * np.cos(scene.yaws),
                   ev * np.sin(eyaw) - scene.speeds * np.sin(scene.yaws))
    dv_ego = m_obs / (m_ego + m_obs) * rel
    dv_obs = m_ego / (m_ego + m_obs) * rel
    # directions by subtraction (not negation): coincident centres give atan2(+0, +0) = 0 for both
    # parties, as in the core
    mx, my = scene.means[..., 0], scene.means[..., 1]
    alpha_ego = _wrap(np.arctan2(my - ey, mx - ex) - eyaw)
    alpha_obs = _wrap(np.arctan2(ey - my, ex - mx) - scene.yaws)
    ego_prot = scene.ego_type not in risk_tables.UNPROTECTED_TYPES
    obs_prot = np.array([k not in risk_tables.UNPROTECTED_TYPES for k in scene.types])[:, None, None]

    def harm_of(self_prot: Any, other_prot: Any, dv: FloatArray, alpha: FloatArray) -> FloatArray:
        prot = np.where(other_prot, party_harm(table.protected, dv, alpha),
                        party_harm(table.protected_vs_unprotected, dv, alpha))
        return np.where(self_prot, prot, party_harm(table.vulnerable, dv, alpha))

    return harm_of(ego_prot, obs_prot, dv_ego, alpha_ego), harm_of(obs_prot, ego_prot, dv_obs, alpha_obs)


# ------------------------------------------------------------------------------------ costs


def costs(
    r_ego: FloatArray, r_obs: FloatArray, max_h_ego: FloatArray, max_h_obs: FloatArray, cfg: dict[str, Any]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(risk_loss, safety, care, responsiveness) of (C, N) risks (spec section 5; no boundary)."""
    c, n = r_ego.shape
    if n == 0:
        zero = np.zeros(c)
        return zero, zero, zero, zero
    safety = (r_ego.sum(-1) + r_obs.sum(-1)) / (2.0 * n)
    if cfg["care"] == "paper":
        parts = np.concatenate([r_ego.sum(-1, keepdims=True), r_obs], axis=-1)
        care = np.abs(parts[:, :, None] - parts[:, None, :]).sum(axis=(-1, -2)) / n
    else:
        care = np.abs(r_ego - r_obs).sum(-1) / n
    # the ego counts when its total risk is >= eps, with its largest harm against any agent
    eps = float(cfg["responsiveness_eps"])
    ego_worst = np.where(r_ego.sum(-1) >= eps, max_h_ego.max(axis=-1), 0.0)
    worst = np.maximum(ego_worst, np.where(r_obs >= eps, max_h_obs, 0.0).max(axis=-1))
    resp = worst ** float(cfg["responsiveness_exponent"])
    loss = cfg["w_safety"] * safety + cfg["w_care"] * care + cfg["w_responsiveness"] * resp
    return loss, safety, care, resp


# ----------------------------------------------------------------------------------- public


def score(
    ego_states: Any,
    agent_means: Any,
    agent_covs: Any = None,
    agent_sizes: Any = None,
    agent_types: Any = None,
    *,
    agent_yaws: Any = None,
    agent_speeds: Any = None,
    mode_probs: Any = None,
    agent_masses: Any = None,
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE,
    ego_type: str = "car",
    dt: float = 0.1,
    config: Any = None,
    chunk: int = DEFAULT_CHUNK,
) -> ReferenceScores:
    """Score C candidates (arguments as ``irpred.score_candidates``, an :class:`irpred.AgentPredictions`
    included); paper mode only."""
    cfg = risk_tables.resolve_config(config)
    if cfg["probability_mode"] != "paper":
        raise ValueError("config.probability_mode: the NumPy reference implements 'paper' only "
                         f"(got {cfg['probability_mode']!r})")
    scene = normalise(
        ego_states, agent_means, agent_covs, agent_sizes, agent_types, agent_yaws=agent_yaws,
        agent_speeds=agent_speeds, mode_probs=mode_probs, agent_masses=agent_masses, ego_size=ego_size,
        ego_type=ego_type, dt=dt,
        stationary_threshold_m=float(cfg["stationary_threshold_m"]),
    )
    table = risk_tables.harm_tables()[cfg["harm_model"]]
    probs = scene.probs
    if cfg["modes"] == "top":
        probs = np.eye(probs.shape[1])[np.argmax(probs, axis=1)]
    c_total = scene.ego.shape[0]
    n, m, t = scene.means.shape[:3]
    p_all = np.empty((c_total, n, m, t))
    r_ego = np.empty((c_total, n))
    r_obs = np.empty((c_total, n))
    mh_ego = np.empty((c_total, n))
    mh_obs = np.empty((c_total, n))
    for start in range(0, c_total, chunk):
        ego = scene.ego[start : start + chunk]
        sl = slice(start, start + ego.shape[0])
        p = _probability_chunk(scene, ego, cfg)
        h_ego, h_obs = _harm_chunk(scene, ego, table)
        # the least harm of either party (RiskConfig.harm_floor)
        floor = float(cfg["harm_floor"])
        h_ego, h_obs = np.maximum(h_ego, floor), np.maximum(h_obs, floor)
        p_all[sl] = p
        # only steps with P >= gate of counted modes contribute (the core's risk.rs convention)
        live = (p >= float(cfg["gate_probability"])) & (probs > 0.0)[None, :, :, None]
        r_ego[sl] = (np.where(live, h_ego * p, 0.0).max(axis=-1) * probs).sum(axis=-1)
        r_obs[sl] = (np.where(live, h_obs * p, 0.0).max(axis=-1) * probs).sum(axis=-1)
        mh_ego[sl] = np.where(live, h_ego, 0.0).max(axis=(-1, -2))
        mh_obs[sl] = np.where(live, h_obs, 0.0).max(axis=(-1, -2))
    loss, safety, care, resp = costs(r_ego, r_obs, mh_ego, mh_obs, cfg)
    return ReferenceScores(loss, safety, care, resp, r_ego, r_obs, mh_obs, p_all)


def collision_probability(*args: Any, config: Any = None, chunk: int = DEFAULT_CHUNK, **kwargs: Any) -> FloatArray:
    """The (C, N, M, T) paper-mode probabilities (arguments as :func:`score`)."""
    cfg = risk_tables.resolve_config(config)
    kwargs.pop("mode_probs", None)
    scene = normalise(*args, stationary_threshold_m=float(cfg["stationary_threshold_m"]), **kwargs)
    parts = [_probability_chunk(scene, scene.ego[s : s + chunk], cfg) for s in range(0, scene.ego.shape[0], chunk)]
    return np.concatenate(parts, axis=0)
