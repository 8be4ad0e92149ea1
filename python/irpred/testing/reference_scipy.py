"""Per-call SciPy reference: the style of the published reference implementation.

Python loops over (candidate, agent, mode, step) and over the three agent points, one
``scipy.stats.multivariate_normal(mean, cov).cdf(upper, lower_limit=lower)`` call per rectangle, the
harm per element in Python. This is the baseline the Rust core must beat by 1000x. Running it on a
full workload would take hours, so :func:`time_per_call` times a random sample of evaluations and
extrapolates (the benchmark says so in its output).

To be fair to it, it skips what the core skips: an element whose three points each have a 1-D
marginal bound below the gate costs one cheap Python test and no SciPy call. The extrapolation
counts live (integrated) and gated elements separately, with the exact counts of the workload.

:func:`score` runs the whole pipeline this way on small scenes (tests compare it with the NumPy
reference). Import it as ``from irpred.testing import reference_scipy``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import multivariate_normal

from irpred.risk import tables as risk_tables
from irpred.testing import reference_numpy as ref_np

FloatArray = NDArray[np.float64]
_SQRT_HALF = math.sqrt(0.5)


def _interval(a: float, b: float) -> float:
    """P(a < Z < b), standard normal, in the tail that keeps relative accuracy."""
    if a + b > 0.0:
        return 0.5 * (math.erfc(a * _SQRT_HALF) - math.erfc(b * _SQRT_HALF))
    return 0.5 * (math.erfc(-b * _SQRT_HALF) - math.erfc(-a * _SQRT_HALF))


def _wrap(a: float) -> float:
    """Into (-pi, pi], as the core's ``harm::wrap_angle``."""
    w = math.fmod(a, 2.0 * math.pi)
    return w - 2.0 * math.pi if w > math.pi else (w + 2.0 * math.pi if w <= -math.pi else w)


@dataclass
class _Element:
    """Everything one (c, j, m, t) needs, in world coordinates."""

    ego: FloatArray  # x, y, yaw, speed
    mean: FloatArray
    cov: FloatArray
    yaw: float
    speed: float
    length: float


def _element(scene: ref_np.Scene, c: int, j: int, m: int, t: int, fallback: float) -> _Element:
    cov = scene.covs[j, m, t]
    cov = np.eye(2) * fallback if not np.any(cov) else 0.5 * (cov + cov.T)
    return _Element(scene.ego[c, t], scene.means[j, m, t], cov, float(scene.yaws[j, m, t]),
                    float(scene.speeds[j, m, t]), float(scene.sizes[j, 0]))


def _rectangles(e: _Element, ego_size: tuple[float, float]) -> tuple[list[tuple[FloatArray, FloatArray]], FloatArray]:
    """The three ego-frame rectangles (lower, upper) of Z ~ N(0, Sigma_e) and Sigma_e."""
    x, y, th = e.ego[0], e.ego[1], e.ego[2]
    c, s = math.cos(th), math.sin(th)
    rot = np.array([[c, -s], [s, c]])
    cov_e = rot.T @ e.cov @ rot
    hl, hw = 0.5 * ego_size[0], 0.5 * ego_size[1]
    out = []
    for sign in (0.0, 1.0, -1.0):
        p = e.mean + sign * 0.5 * e.length * np.array([math.cos(e.yaw), math.sin(e.yaw)])
        d = rot.T @ (p - np.array([x, y]))
        out.append((np.array([-hl, -hw]) - d, np.array([hl, hw]) - d))
    return out, cov_e


def _gated(rects: list[tuple[FloatArray, FloatArray]], cov_e: FloatArray, per_point: float) -> list[bool]:
    sx, sy = math.sqrt(cov_e[0, 0]), math.sqrt(cov_e[1, 1])
    return [min(_interval(lo[0] / sx, hi[0] / sx), _interval(lo[1] / sy, hi[1] / sy)) < per_point for lo, hi in rects]


def probability(e: _Element, ego_size: tuple[float, float], cfg: dict[str, Any]) -> float:
    """P of one element: one SciPy rectangle CDF per live agent point."""
    rects, cov_e = _rectangles(e, ego_size)
    per_point = float(cfg["gate_probability"]) / (3.0 if cfg["combine"] == "sum" else 1.0)
    gated = _gated(rects, cov_e, per_point)
    total = 0.0
    for (lo, hi), skip in zip(rects, gated):
        if not skip:
            total += float(multivariate_normal(np.zeros(2), cov_e).cdf(hi, lower_limit=lo))
    return total / 3.0 if cfg["combine"] == "mean" else min(total, 1.0)


def harms(e: _Element, scene: ref_np.Scene, j: int, table: risk_tables.HarmTable) -> tuple[float, float]:
    """(H_ego, H_obs) of one element, per element in Python."""
    x, y, th, v = (float(val) for val in e.ego)
    m_ego = risk_tables.agent_mass(scene.ego_type, *scene.ego_size)
    if scene.masses is not None:
        m_obs = float(scene.masses[j])
    else:
        m_obs = risk_tables.agent_mass(scene.types[j], *scene.sizes[j])
    rel = math.hypot(v * math.cos(th) - e.speed * math.cos(e.yaw), v * math.sin(th) - e.speed * math.sin(e.yaw))
    dv_ego, dv_obs = m_obs / (m_ego + m_obs) * rel, m_ego / (m_ego + m_obs) * rel
    mx, my = float(e.mean[0]), float(e.mean[1])
    a_ego = _wrap(math.atan2(my - y, mx - x) - th)
    a_obs = _wrap(math.atan2(y - my, x - mx) - e.yaw)
    ego_prot = scene.ego_type not in risk_tables.UNPROTECTED_TYPES
    obs_prot = scene.types[j] not in risk_tables.UNPROTECTED_TYPES

    def one(me: bool, them: bool, dv: float, alpha: float) -> float:
        model = table.vulnerable if not me else (table.protected if them else table.protected_vs_unprotected)
        return float(ref_np.party_harm(model, np.array(dv), np.array(alpha)))

    return one(ego_prot, obs_prot, dv_ego, a_ego), one(obs_prot, ego_prot, dv_obs, a_obs)


def score(*args: Any, config: Any = None, **kwargs: Any) -> ref_np.ReferenceScores:
    """The whole pipeline, per call (small scenes only); arguments as ``reference_numpy.score``."""
    cfg = risk_tables.resolve_config(config)
    scene = ref_np.normalise(*args, stationary_threshold_m=float(cfg["stationary_threshold_m"]), **kwargs)
    table = risk_tables.harm_tables()[cfg["harm_model"]]
    floor = float(cfg["harm_floor"])
    c_n, t_n = scene.ego.shape[:2]
    n, m_n = scene.means.shape[:2]
    probs = scene.probs if cfg["modes"] == "expected" else np.eye(m_n)[np.argmax(scene.probs, axis=1)]
    p = np.zeros((c_n, n, m_n, t_n))
    r_ego, r_obs = np.zeros((c_n, n)), np.zeros((c_n, n))
    mh_ego, mh_obs = np.zeros((c_n, n)), np.zeros((c_n, n))
    for c in range(c_n):
        for j in range(n):
            for m in range(m_n):
                best_ego = best_obs = 0.0
                for t in range(t_n):
                    e = _element(scene, c, j, m, t, float(cfg["zero_cov_fallback"]))
                    p[c, j, m, t] = prob = probability(e, scene.ego_size, cfg)
                    if prob < float(cfg["gate_probability"]) or probs[j, m] <= 0.0:
                        continue  # the core's convention: such steps contribute nothing
                    h_ego, h_obs = harms(e, scene, j, table)
                    h_ego, h_obs = max(h_ego, floor), max(h_obs, floor)  # RiskConfig.harm_floor
                    best_ego, best_obs = max(best_ego, h_ego * prob), max(best_obs, h_obs * prob)
                    mh_ego[c, j], mh_obs[c, j] = max(mh_ego[c, j], h_ego), max(mh_obs[c, j], h_obs)
                r_ego[c, j] += probs[j, m] * best_ego
                r_obs[c, j] += probs[j, m] * best_obs
    loss, safety, care, resp = ref_np.costs(r_ego, r_obs, mh_ego, mh_obs, cfg)
    return ref_np.ReferenceScores(loss, safety, care, resp, r_ego, r_obs, mh_obs, p)


@dataclass(frozen=True)
class PerCallTiming:
    """Measured per-element costs and the extrapolation to a whole workload."""

    seconds_per_live: float  # an element with at least one SciPy call
    seconds_per_gated: float  # an element every point of which is gated
    n_live: int
    n_gated: int
    n_timed: int

    @property
    def extrapolated_seconds(self) -> float:
        """Estimated wall time of the whole workload, per call."""
        return self.seconds_per_live * self.n_live + self.seconds_per_gated * self.n_gated


def time_per_call(workload: Any, n_samples: int = 200, seed: int = 0, config: Any = None) -> PerCallTiming:
    """Time ``n_samples`` live and ``n_samples`` gated random elements of ``workload`` (a
    ``workloads.Workload``) through the per-call pipeline; count live/gated exactly (vectorised)."""
    cfg = risk_tables.resolve_config(config)
    scene = ref_np.normalise(**workload.score_kwargs(), stationary_threshold_m=float(cfg["stationary_threshold_m"]))
    table = risk_tables.harm_tables()[cfg["harm_model"]]
    p = ref_np.collision_probability(**workload.score_kwargs(), config=config)
    live = p > 0.0  # the NumPy reference gates with the same per-point bound
    rng = np.random.default_rng(seed)

    def run(mask: NDArray[np.bool_]) -> float:
        idx = np.argwhere(mask)
        if len(idx) == 0:
            return 0.0
        pick = idx[rng.choice(len(idx), size=min(n_samples, len(idx)), replace=False)]
        for k, (c, j, m, t) in enumerate(np.concatenate([pick[:5], pick])):  # 5 warm-up calls first
            if k == 5:
                start = time.perf_counter()
            e = _element(scene, int(c), int(j), int(m), int(t), float(cfg["zero_cov_fallback"]))
            prob = probability(e, scene.ego_size, cfg)
            h_ego, h_obs = harms(e, scene, int(j), table)
            _ = (h_ego * prob, h_obs * prob)
        return (time.perf_counter() - start) / len(pick)

    per_live = run(live)
    per_gated = run(~live)
    return PerCallTiming(per_live, per_gated, int(live.sum()), int((~live).sum()), 2 * n_samples)
