"""irpred.AgentPredictions: the agent side of every scorer as one frozen value (issue 11, "a clearer house").

The object form and the keyword-array form must give the same results in the core, the torch twin and
the NumPy reference; the object must be normalised once and immutable afterwards."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from irpred import AgentPredictions, PrecisionWarning, collision_probability, score_candidates
from irpred.risk import RiskTypeError, UnknownNameError
from irpred.risk.scoring import RangeError
from irpred.testing import reference_numpy

from _risk_scenes import assert_close, random_scene, twin_inputs

_AGENT_KEYS = ("agent_means", "agent_covs", "agent_sizes", "agent_types", "agent_yaws", "agent_speeds",
               "mode_probs", "agent_masses")


def _split(scene: dict) -> tuple[dict, AgentPredictions]:
    """The scene's ego-side keywords and its agents as one AgentPredictions."""
    ego_side = {k: v for k, v in scene.items() if k not in _AGENT_KEYS}
    agents = AgentPredictions(means=scene["agent_means"], covs=scene["agent_covs"], sizes=scene["agent_sizes"],
                              types=scene["agent_types"], yaws=scene.get("agent_yaws"),
                              speeds=scene.get("agent_speeds"), mode_probs=scene.get("mode_probs"),
                              masses=scene.get("agent_masses"))
    return ego_side, agents


@pytest.mark.parametrize("seed", [0, 3])
def test_object_and_keyword_forms_score_identically(seed: int) -> None:
    scene = random_scene(seed, kinematics=seed == 0)
    ego_side, agents = _split(scene)
    by_keywords = score_candidates(**scene)
    by_object = score_candidates(**ego_side, agent_means=agents)
    positional = score_candidates(ego_side.pop("ego_states"), agents, **ego_side)
    for f in dataclasses.fields(by_keywords):
        np.testing.assert_array_equal(getattr(by_object, f.name), getattr(by_keywords, f.name), err_msg=f.name)
        np.testing.assert_array_equal(getattr(positional, f.name), getattr(by_keywords, f.name), err_msg=f.name)
    probs = {k: v for k, v in scene.items() if k != "agent_masses"}
    np.testing.assert_array_equal(collision_probability(scene["ego_states"], agents, dt=scene["dt"]),
                                  collision_probability(**probs))


def test_masses_in_the_object_are_the_masses_overrides() -> None:
    scene = random_scene(1)
    scene["agent_masses"] = np.linspace(80.0, 3000.0, len(scene["agent_types"]))
    ego_side, agents = _split(scene)
    by_object = score_candidates(**ego_side, agent_means=agents)
    np.testing.assert_array_equal(by_object.cost, score_candidates(**scene).cost)
    without = score_candidates(**{k: v for k, v in scene.items() if k != "agent_masses"})
    assert not np.array_equal(by_object.ego_risk, without.ego_risk)  # the masses did enter the harm
    ref = reference_numpy.score(scene["ego_states"], agents, dt=scene["dt"])
    assert_close(by_object.risk_loss, ref.risk_loss, "risk_loss with masses")


def test_the_torch_twin_and_the_numpy_reference_accept_the_object() -> None:
    import torch

    from irpred.risk.torch_twin import risk_loss

    scene = random_scene(2)
    scene["agent_masses"] = np.full(len(scene["agent_types"]), 1200.0)
    _, agents = _split(scene)
    args, kwargs = twin_inputs({k: v for k, v in scene.items() if k != "agent_masses"})
    kwargs["agent_masses"] = torch.tensor(scene["agent_masses"]).expand(args[0].shape[0], -1)
    by_tensors = risk_loss(*args, **kwargs)
    by_object = risk_loss(args[0], agents, dt=scene["dt"])
    for f in dataclasses.fields(by_tensors):
        torch.testing.assert_close(getattr(by_object, f.name), getattr(by_tensors, f.name), rtol=0, atol=0)
    ref_keywords = reference_numpy.score(**scene)
    ref_object = reference_numpy.score(scene["ego_states"], agents, dt=scene["dt"])
    np.testing.assert_array_equal(ref_object.risk_loss, ref_keywords.risk_loss)
    assert_close(by_object.risk_loss, ref_object.risk_loss, "twin vs reference")
    with pytest.raises(TypeError, match="agent_covs"):
        risk_loss(args[0], agents, agent_covs=args[2])


def test_construction_normalises_once_and_the_value_is_frozen() -> None:
    scene = random_scene(4, m=1)
    means = np.ascontiguousarray(scene["agent_means"][:, 0], dtype=np.float32)  # one-mode layout, float32
    covs = scene["agent_covs"][:, 0]
    agents = AgentPredictions(means=means, covs=covs, sizes=scene["agent_sizes"], types=scene["agent_types"])
    n, t = means.shape[:2]
    assert agents.means.shape == (n, 1, t, 2) and agents.covs.shape == (n, 1, t, 2, 2)
    assert agents.means.dtype == np.float64 and len(agents) == n and agents.num_modes == 1 and agents.num_steps == t
    assert all(isinstance(name, str) for name in agents.types)  # integer codes are stored as names
    assert agents.type_codes == list(scene["agent_types"])
    with pytest.raises(dataclasses.FrozenInstanceError):
        agents.means = means  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        agents.means[0, 0, 0, 0] = 1.0
    before = agents.covs.copy()
    covs[...] = 7.0  # the caller's array changes; the value does not
    np.testing.assert_array_equal(agents.covs, before)


def test_select_keeps_rows_in_order() -> None:
    scene = random_scene(5)
    _, agents = _split(scene)
    sub = agents.select([3, 0])
    assert sub.types == (agents.types[3], agents.types[0])
    np.testing.assert_array_equal(sub.means, agents.means[[3, 0]])
    np.testing.assert_array_equal(sub.mode_probs, agents.mode_probs[[3, 0]])
    assert not sub.means.flags.writeable
    kwargs = sub.score_kwargs()
    assert set(kwargs) == {"agent_means", "agent_covs", "agent_sizes", "agent_types", "agent_yaws",
                           "agent_speeds", "mode_probs"}


def test_bad_agents_are_refused_naming_the_field_or_the_keyword() -> None:
    scene = random_scene(6)
    ego_side, agents = _split(scene)
    with pytest.raises(UnknownNameError, match=r"types\[1\].*tractor"):
        AgentPredictions(means=scene["agent_means"], covs=scene["agent_covs"], sizes=scene["agent_sizes"],
                         types=["car", "tractor", "car", "car", "car"])
    with pytest.raises(RangeError, match=r"types\[0\]"):
        AgentPredictions(means=scene["agent_means"], covs=scene["agent_covs"], sizes=scene["agent_sizes"],
                         types=[99, 0, 0, 0, 0])
    with pytest.raises(RiskTypeError, match=r"^covs: dtype"):
        AgentPredictions(means=scene["agent_means"], covs=scene["agent_covs"].astype(np.complex128),
                         sizes=scene["agent_sizes"], types=scene["agent_types"])
    with pytest.raises(RiskTypeError, match="mode_probs.*AgentPredictions"):
        score_candidates(**ego_side, agent_means=agents, mode_probs=scene["mode_probs"])
    with pytest.raises(RiskTypeError, match="agent_covs, agent_sizes, agent_types: required"):
        score_candidates(scene["ego_states"], scene["agent_means"])


def test_far_float32_means_warn_once_at_construction() -> None:
    scene = random_scene(7)
    far = (scene["agent_means"] + 5.7e6).astype(np.float32)
    with pytest.warns(PrecisionWarning, match="means: float32 positions"):
        agents = AgentPredictions(means=far, covs=scene["agent_covs"], sizes=scene["agent_sizes"],
                                  types=scene["agent_types"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)  # a built value is float64: no second warning
        score_candidates(scene["ego_states"] + np.array([5.7e6, 5.7e6, 0.0, 0.0]), agents)


def test_select_takes_masks_and_refuses_other_rows() -> None:
    # Regression (session 32): a boolean mask was read as the indices 0 and 1, a float 1.9 as 1
    scene = random_scene(5)
    _, agents = _split(scene)
    n = len(agents.types)
    mask = np.zeros(n, bool)
    mask[[0, 2]] = True
    assert agents.select(mask).types == (agents.types[0], agents.types[2])
    with pytest.raises(TypeError, match="rows must be integer indices or a boolean mask"):
        agents.select([1.9])
    with pytest.raises(ValueError, match=rf"one entry per agent \({n}\)"):
        agents.select(mask[:-1])
    with pytest.raises(IndexError, match="rows must lie in"):
        agents.select([n])
    assert len(agents.select([]).types) == 0


def test_scorer_inputs_refuse_what_they_used_to_repair() -> None:
    # Regression (session 32): mode probabilities [3, 1] or [-1, -3] were renormalised silently, sizes
    # <= 0 became 0.1 m boxes (the core refuses them), a short valid mask was numpy's broadcast error
    import copy

    from irpred.planning import ConstantVelocityPredictor
    from irpred.training.synthetic import SyntheticScenes

    scene = SyntheticScenes(1, seed=3, num_agents=4, num_polylines=2, polyline_points=20)[0]
    pred = ConstantVelocityPredictor(steps=20).predict(scene)[0]
    two = copy.deepcopy(pred)
    two.means, two.covariances, two.yaw = (np.concatenate([a, a], axis=1) for a in
                                           (pred.means, pred.covariances, pred.yaw))
    for probs in ([3.0, 1.0], [-1.0, -3.0], [0.0, 0.0], [np.nan, 1.0]):
        two.mode_probs = np.array(probs)
        with pytest.raises(ValueError, match="ScenePrediction.mode_probs must be 2 non-negative values summing to 1"):
            two.scorer_inputs(scene)
    two.mode_probs = np.array([0.5, 0.5 + 1e-7])  # float rounding is renormalised, as before
    assert two.scorer_inputs(scene).mode_probs.sum(-1) == pytest.approx(1.0, abs=1e-15)
    short = copy.deepcopy(pred)
    short.valid = pred.valid[:2]
    with pytest.raises(ValueError, match=r"ScenePrediction.valid must be a \(4,\) bool array"):
        short.scorer_inputs(scene)
    flat = copy.deepcopy(scene)
    flat.history[1, -1, 5] = -4.5
    with pytest.raises(ValueError, match=r"agent 1's length and width .* must be > 0"):
        pred.scorer_inputs(flat)
