"""Scenes for the subprocess tests of tests/test_risk_hardening.py (imported by a child interpreter)."""

from __future__ import annotations

from typing import Any

import numpy as np


def scene(c: int = 3, n: int = 2, m: int = 1, t: int = 20, spread: float = 0.0) -> dict[str, Any]:
    """c candidates side by side along +x at 8 m/s; n agents crossing their path (never pruned)."""
    ts = (np.arange(t) + 1) * 0.1
    ego = np.zeros((c, t, 4))
    ego[..., 0] = 8.0 * ts
    ego[..., 1] = np.linspace(-spread, spread, c)[:, None]
    ego[..., 3] = 8.0
    means = np.zeros((n, m, t, 2))
    means[..., 0] = np.linspace(5.0, 15.0, n)[:, None, None]
    means[..., 1] = -8.0 + 8.0 * ts
    covs = np.zeros((n, m, t, 2, 2))
    covs[..., 0, 0] = covs[..., 1, 1] = 1.0
    return dict(ego_states=ego, agent_means=means, agent_covs=covs, agent_sizes=np.tile([4.5, 1.8], (n, 1)),
                agent_types=["car"] * n)


def long_scene(fraction: float = 1.0) -> dict[str, Any]:
    """A call of about 2 s on one thread of the build machine (``fraction`` of its candidates)."""
    return scene(c=max(1, round(1200 * fraction)), n=40, m=6, t=50, spread=3.0)


def long_scene_here(seconds: float = 2.5) -> tuple[dict[str, Any], float]:
    """:func:`long_scene` grown until one call takes about ``seconds`` on one thread of *this* machine
    (never smaller than the build machine's), and that estimate: ten times a timed tenth of the scene.
    The interrupt tests need a call that lasts well past their signal at 0.3 s, and a faster host
    (session 25's: 0.6 s for the build machine's 2 s) would otherwise end it first. The cost is linear in
    the candidates, which are independent."""
    import time

    import irpred

    start = time.perf_counter()
    irpred.score_candidates(**long_scene(fraction=0.1), num_threads=1)
    estimate = 10 * (time.perf_counter() - start)
    grow = max(1.0, seconds / estimate)
    return long_scene(fraction=grow), estimate * grow
