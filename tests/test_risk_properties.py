"""Property tests (hypothesis) of the scoring API: bounds, monotonicity and invariances.

The scenes are drawn array by array with ``hypothesis.extra.numpy`` (no seeded generator inside a
strategy), so a failing scene shrinks towards the simplest one: fewest candidates and agents, zero
offsets and speeds, the smallest covariances.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from irpred import collision_probability, score_candidates

T = 8
finite = st.floats(-30, 30, allow_nan=False)
_TYPES = ("car", "truck", "pedestrian", "cyclist", "bus")


def _uniform(shape: tuple[int, ...], low: float, high: float) -> st.SearchStrategy[np.ndarray]:
    """float64 arrays of ``shape`` with elements in [low, high] (shrinking towards 0, or low when 0 is outside)."""
    return hnp.arrays(np.float64, shape, elements=st.floats(low, high, allow_nan=False, allow_infinity=False))


@st.composite
def scenes(draw: st.DrawFn) -> dict:
    """C straight constant-speed candidates and N constant-velocity agents, single mode, covariances
    growing over the horizon, random sizes and types."""
    c = draw(st.integers(1, 4))
    n = draw(st.integers(1, 4))
    ts = (np.arange(T) + 1) * 0.1
    start = draw(_uniform((c, 2), -5.0, 5.0))
    speed = draw(_uniform((c, 1), 0.0, 15.0))
    yaw0 = draw(_uniform((c, 1), -np.pi, np.pi))
    ego = np.zeros((c, T, 4))
    ego[..., 0] = start[:, :1] + speed * ts * np.cos(yaw0)
    ego[..., 1] = start[:, 1:] + speed * ts * np.sin(yaw0)
    ego[..., 2] = yaw0
    ego[..., 3] = speed
    origin = draw(_uniform((n, 1, 1, 2), -12.0, 12.0))
    velocity = draw(_uniform((n, 1, 1, 2), -10.0, 10.0))
    means = origin + velocity * ts[None, None, :, None]
    factor = draw(_uniform((n, 1, 1, 2, 2), -1.5, 1.5)) * np.sqrt(1.0 + ts)[None, None, :, None, None]
    covs = factor @ np.swapaxes(factor, -1, -2) + 0.01 * np.eye(2)
    sizes = np.concatenate([draw(_uniform((n, 1), 0.5, 12.0)), draw(_uniform((n, 1), 0.5, 2.6))], axis=-1)
    types = draw(st.lists(st.sampled_from(_TYPES), min_size=n, max_size=n))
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
    # Three things are frame-dependent by design, so the property is stated without them (hypothesis
    # found each once the arrays shrank to round numbers): a never-moving agent's derived heading is 0
    # in the world frame (the agents' headings are given here and turn with the scene); exactly
    # coincident ego and agent centres take the impact direction atan2(0, 0) = 0; and the impact-area
    # class is a step function of the bearing, so a bearing on a class boundary (45 or 135 degrees for
    # the default lr4s, e.g. an agent at (3, 3) from the ego) lands on either side after the rotation's
    # rounding. Such scenes are excluded.
    means = scene["agent_means"][:, 0]  # (N, T, 2), one mode
    rel = means[None] - scene["ego_states"][:, None, :, :2]  # (C, N, T, 2) ego -> agent
    assume(np.linalg.norm(rel, axis=-1).min() > 1e-6)
    step = means[:, 1] - means[:, 0]  # constant velocity: one step gives the heading
    heading = np.arctan2(step[:, 1], step[:, 0])
    scene = dict(scene, agent_yaws=np.broadcast_to(heading[:, None, None], (len(means), 1, T)))
    bearing = np.arctan2(rel[..., 1], rel[..., 0])
    for alpha in (bearing - scene["ego_states"][:, None, :, 2], bearing + np.pi - heading[None, :, None]):
        wrapped = np.abs(np.angle(np.exp(1j * alpha)))  # |alpha| in [0, pi]
        assume(np.abs(wrapped[..., None] - [np.pi / 4, 3 * np.pi / 4]).min() > 1e-6)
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
    moved["agent_yaws"] = scene["agent_yaws"] + angle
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
