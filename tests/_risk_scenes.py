"""Random risk scenes shared by test_torch_twin.py and test_rust_vs_references.py.

The references the scenes are checked with are :mod:`irpred.testing`'s (no ``sys.path`` edits); the
benchmark's workloads (``benches/workloads.py``) are importable because pyproject.toml puts
``benches`` on pytest's ``pythonpath``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

TYPE_CODES_MIXED = [0, 5, 2, 6, 4, 1, 3, 7]


def random_scene(seed: int, c: int = 5, n: int = 5, m: int = 3, t: int = 12, *, kinematics: bool = True,
                 ego_speed: bool = True) -> dict[str, Any]:
    """A scene in the argument shapes of ``irpred.score_candidates``: candidates driving along +x
    with random offsets, agents scattered around them (some close, some far), random PD covariances,
    mixed types. ``kinematics=False`` leaves agent yaw/speed to be derived; ``ego_speed=False`` gives
    (C, T, 3) ego states."""
    rng = np.random.default_rng(seed)
    ego = np.zeros((c, t, 4))
    ego[..., 0] = np.linspace(0.0, 10.0, t) + rng.normal(0, 1.0, (c, 1))
    ego[..., 1] = rng.normal(0, 1.0, (c, 1)) + np.linspace(0, 1, t) * rng.normal(0, 1.0, (c, 1))
    ego[..., 2] = rng.uniform(-0.4, 0.4, (c, 1)) + rng.normal(0, 0.02, (c, t))
    ego[..., 3] = rng.uniform(2.0, 15.0, (c, 1)) + rng.normal(0, 0.1, (c, t))
    start = rng.normal(0, 4.0, (n, m, 1, 2)) + np.array([5.0, 0.0])
    vel = rng.normal(0, 6.0, (n, m, 1, 2))
    means = start + vel * np.linspace(0, 1.1, t)[:, None]
    a = rng.normal(0, 0.5, (n, m, t, 2, 2))
    covs = a @ np.swapaxes(a, -1, -2) + 0.05 * np.eye(2)
    sizes = rng.uniform([0.5, 0.5], [6.0, 2.5], (n, 2))
    types = [TYPE_CODES_MIXED[(seed + i) % len(TYPE_CODES_MIXED)] for i in range(n)]
    scene: dict[str, Any] = dict(
        ego_states=ego if ego_speed else ego[..., :3], agent_means=means, agent_covs=covs,
        agent_sizes=sizes, agent_types=types, mode_probs=rng.dirichlet(np.ones(m), n), dt=0.1,
    )
    if kinematics:
        scene["agent_yaws"] = rng.uniform(-np.pi, np.pi, (n, m, t))
        scene["agent_speeds"] = rng.uniform(0.0, 15.0, (n, m, t))
    return scene


def twin_inputs(scene: dict[str, Any], dtype: Any = None) -> tuple[tuple[Any, ...], dict[str, Any]]:
    """The scene as batched torch inputs of ``irpred.risk.torch_twin.risk_loss`` (B = C, agents broadcast)."""
    import torch

    dtype = dtype or torch.float64
    ego = torch.tensor(scene["ego_states"], dtype=dtype)
    b = ego.shape[0]

    def rep(x: Any, d: Any = dtype) -> Any:
        t = torch.tensor(np.asarray(x), dtype=d)
        return t.expand(b, *t.shape).clone()

    args = (ego, rep(scene["agent_means"]), rep(scene["agent_covs"]), rep(scene["agent_sizes"]),
            rep(scene["agent_types"], torch.long))
    kwargs: dict[str, Any] = dict(dt=scene["dt"])
    for key in ("agent_yaws", "agent_speeds", "mode_probs"):
        if scene.get(key) is not None:
            kwargs[key] = rep(scene[key])
    return args, kwargs


def assert_close(actual: Any, expected: Any, name: str, rtol: float = 1e-6, atol: float = 1e-12) -> None:
    """|a - e| <= atol + rtol |e| elementwise, with the worst element in the message."""
    a, e = np.asarray(actual, float), np.asarray(expected, float)
    assert a.shape == e.shape, f"{name}: shape {a.shape} != {e.shape}"
    err = np.abs(a - e) - (atol + rtol * np.abs(e))
    if a.size and err.max() > 0:
        i = np.unravel_index(np.argmax(err), a.shape)
        raise AssertionError(f"{name}: at {i} got {a[i]!r}, expected {e[i]!r} (rtol {rtol}, atol {atol})")
