"""Property tests (hypothesis) of the scoring API: bounds, monotonicity and invariances."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from irpred import collision_probability, score_candidates

T = 8
finite = st.floats(-30, 30, allow_nan=False)


@st.composite
def scenes(draw: st.DrawFn) -> dict:
    c = draw(st.integers(1, 4))
    n = draw(st.integers(1, 4))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    ts = (np.arange(T) + 1) * 0.1
    ego = np.zeros((c, T, 4))
    speed = rng.uniform(0, 15, size=(c, 1))
    yaw0 = rng.uniform(-np.pi, np.pi, size=(c, 1))
    ego[..., 0] = rng.uniform(-5, 5, size=(c, 1)) + speed * ts * np.cos(yaw0)
    ego[..., 1] = rng.uniform(-5, 5, size=(c, 1)) + speed * ts * np.sin(yaw0)
    ego[..., 2] = yaw0
    ego[..., 3] = speed
    v = rng.uniform(-10, 10, size=(n, 1, 1, 2))
    means = rng.uniform(-12, 12, size=(n, 1, 1, 2)) + v * ts[None, None, :, None]
    a = rng.normal(size=(n, 1, T, 2, 2)) * rng.uniform(0.1, 1.5)
    covs = a @ np.swapaxes(a, -1, -2) + 0.01 * np.eye(2)
    sizes = np.stack([rng.uniform(0.5, 12, n), rng.uniform(0.5, 2.6, n)], axis=-1)
    types = [str(x) for x in rng.choice(["car", "truck", "pedestrian", "cyclist", "bus"], size=n)]
    return dict(ego_states=ego, agent_means=means, agent_covs=covs, agent_sizes=sizes, agent_types=types)


@settings(max_examples=60, deadline=None)
@given(scenes())
def test_probabilities_are_probabilities(scene: dict) -> None:
    p = collision_probability(**scene)
    assert np.all(p >= 0.0) and np.all(p <= 1.0)
    s = score_candidates(**scene)
    for arr in (s.ego_risk, s.agent_risk, s.max_prob, s.max_harm):
        assert np.all((arr >= 0.0) & (arr <= 1.0))
    assert np.all(s.cost >= 0.0)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.floats(-np.pi, np.pi), finite, finite)
def test_rigid_motion_of_the_whole_scene_changes_nothing(scene: dict, angle: float, dx: float, dy: float) -> None:
    base = score_candidates(**scene)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    moved = dict(scene)
    ego = scene["ego_states"].copy()
    ego[..., :2] = ego[..., :2] @ rot.T + [dx, dy]
    ego[..., 2] = ego[..., 2] + angle
    moved["ego_states"] = ego
    moved["agent_means"] = scene["agent_means"] @ rot.T + [dx, dy]
    moved["agent_covs"] = rot @ scene["agent_covs"] @ rot.T
    out = score_candidates(**moved)
    np.testing.assert_allclose(out.ego_risk, base.ego_risk, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(out.agent_risk, base.agent_risk, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(out.risk_loss, base.risk_loss, rtol=1e-6, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(scenes(), st.randoms(use_true_random=False))
def test_agent_order_does_not_matter(scene: dict, rnd) -> None:
    n = len(scene["agent_types"])
    perm = list(range(n))
    rnd.shuffle(perm)
    base = score_candidates(**scene)
    shuffled = dict(scene)
    for k in ("agent_means", "agent_covs", "agent_sizes"):
        shuffled[k] = scene[k][perm]
    shuffled["agent_types"] = [scene["agent_types"][i] for i in perm]
    out = score_candidates(**shuffled)
    np.testing.assert_array_equal(out.ego_risk, base.ego_risk[:, perm])
    np.testing.assert_allclose(out.cost, base.cost, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(out.validity, base.validity)


@settings(max_examples=40, deadline=None)
@given(st.floats(0.05, 3.0), st.floats(-np.pi, np.pi), st.floats(0.0, 3.0))
def test_probability_decreases_as_the_agent_moves_away(var: float, direction: float, start: float) -> None:
    ego = np.zeros((1, 1, 4))
    covs = np.zeros((8, 1, 1, 2, 2))
    covs[..., 0, 0] = covs[..., 1, 1] = var
    dist = start + np.arange(8) * 0.75
    means = np.zeros((8, 1, 1, 2))
    means[:, 0, 0, 0] = dist * np.cos(direction)
    means[:, 0, 0, 1] = dist * np.sin(direction)
    p = collision_probability(ego, means, covs, np.tile([[0.01, 0.01]], (8, 1)), ["pedestrian"] * 8,
                              agent_yaws=np.zeros((8, 1, 1)), agent_speeds=np.zeros((8, 1, 1)))
    seq = p[0, :, 0, 0]
    # Anderson's theorem: a centred symmetric convex set, a symmetric unimodal density moving
    # outwards along a ray: the mass is non-increasing (the agent's points are 5 mm apart).
    assert np.all(np.diff(seq) <= 1e-9)
