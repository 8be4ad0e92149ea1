"""The Rust core (irpred.score_candidates / collision_probability) against the NumPy reference and the
torch twin, and the Python copies of the core's constants against the core. Skipped until the
extension irpred._riskcore is built (``.venv/bin/pip install -e . --no-deps``).

The references are irpred.testing's; the workloads are the benchmark's (benches/, on pytest's pythonpath).
"""

from __future__ import annotations

import numpy as np
import pytest

from _risk_scenes import assert_close, random_scene, twin_inputs

_riskcore = pytest.importorskip("irpred._riskcore")

import workloads  # noqa: E402  (benches/, on pytest's pythonpath)

import irpred  # noqa: E402
from irpred.risk import tables as risk_tables  # noqa: E402
from irpred.testing import reference_numpy  # noqa: E402
from irpred.testing.bvn_numpy import bvn_rectangle  # noqa: E402

_RESULT_KEYS = ("risk_loss", "safety", "care", "responsiveness", "ego_risk", "agent_risk", "max_harm")


def _assert_matches_numpy(scene: dict, label: str, config: dict | None = None) -> None:
    rust = irpred.score_candidates(**scene, config=config)
    ref = reference_numpy.score(**scene, config=config)
    for key in _RESULT_KEYS:
        assert_close(getattr(rust, key), getattr(ref, key), f"{label}: {key}")
    assert np.all(rust.boundary_harm == 0.0)
    assert_close(rust.cost, ref.risk_loss, f"{label}: cost (no boundary, no planner terms)")


# --------------------------------------------------------------------------- constants


def test_python_constants_are_the_cores() -> None:
    """One source of truth: the Python implementations read the core's data, with no copy to drift."""
    assert risk_tables.harm_coefficients() == {k: dict(v) for k, v in dict(_riskcore.harm_models()).items()}
    assert risk_tables.risk_defaults() == dict(_riskcore.default_config())
    assert risk_tables.AGENT_TYPES is irpred.AGENT_TYPES and irpred.AGENT_TYPES == tuple(_riskcore.AGENT_TYPES)
    assert set(risk_tables.harm_tables()) == set(_riskcore.HARM_MODELS)
    assert not hasattr(risk_tables, "fallback_coefficients") and not hasattr(risk_tables, "fallback_defaults")


def test_default_ego_size_and_validity_codes_are_the_cores() -> None:
    import inspect

    core = inspect.signature(_riskcore.score).parameters
    assert irpred.DEFAULT_EGO_SIZE == (core["ego_length"].default, core["ego_width"].default)
    assert [int(v) for v in irpred.Validity] == [0, 1, 2, 3, 10, -1]
    # every level the core returns is a member (the demo's junction scene has several levels)
    from irpred.demo.scenes import junction_scene

    levels = set(np.unique(irpred.score_candidates(**junction_scene().score_kwargs()).validity).tolist())
    assert len(levels) > 1 and levels <= {int(v) for v in irpred.Validity}
    # the core's mark of a candidate that only_best did not score is Validity.NOT_SCORED
    kw = junction_scene().score_kwargs()
    kw["config"] = irpred.RiskConfig(desired_speed=8.0, w_speed=1.0)
    partial = irpred.score_candidates(**kw, only_best=True)
    assert partial.scored is not None and not partial.scored.all()
    assert set(partial.validity[~partial.scored].tolist()) == {int(irpred.Validity.NOT_SCORED)}


@pytest.mark.parametrize("size", [(4.5, 1.8), (1.0, 1.0), (12.0, 2.5), (0.4, 0.4)])
def test_masses_equal_the_core(size: tuple[float, float]) -> None:
    for name in risk_tables.AGENT_TYPES:
        assert risk_tables.agent_mass(name, *size) == pytest.approx(_riskcore.agent_mass(name, *size), rel=1e-14)


@pytest.mark.parametrize(("size", "error", "words"), [
    ((float("nan"), 1.8), "NonFiniteError", r"^length: value is NaN or infinite"),
    ((4.5, float("inf")), "NonFiniteError", r"^width: value is NaN or infinite"),
    ((-4.5, 1.8), "RangeError", r"^length: must be > 0 \(got -4"),
    ((4.5, 0.0), "RangeError", r"^width: must be > 0 \(got 0"),
])
def test_session_39_masses_refuse_a_size_the_scorer_refuses(size: tuple[float, float], error: str, words: str) -> None:
    """Session 39: ``_riskcore.agent_mass`` gave the regression's 100 kg floor for a NaN, zero or negative
    size (and an infinite mass for an infinite one), and ``irpred.risk.tables.agent_mass`` the same floor
    for NaN and a TypeError about complex numbers for a negative size; both refuse them now, with the
    classes and argument names ``score_candidates`` uses for ``agent_sizes``."""
    for fn in (_riskcore.agent_mass, risk_tables.agent_mass):
        for name in risk_tables.AGENT_TYPES:
            with pytest.raises(getattr(irpred, error), match=words) as info:
                fn(name, *size)
            assert info.value.arg == words[1:].split(":")[0]
            assert tuple(info.value.index) == ()
        with pytest.raises(irpred.UnknownNameError, match=r"^agent_type: unknown name"):
            fn("tank", 4.5, 1.8)


def test_bvn_rectangle_equals_the_core() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        r = rng.uniform(-0.999, 0.999)
        s = rng.uniform(0.1, 3.0, 2)
        cov = np.array([[s[0] ** 2, r * s[0] * s[1]], [r * s[0] * s[1], s[1] ** 2]])
        lo = rng.uniform(-6.0, 4.0, 2)
        hi = lo + rng.uniform(0.1, 6.0, 2)
        core = _riskcore.bvn_rectangle(tuple(lo), tuple(hi), (0.0, 0.0), (tuple(cov[0]), tuple(cov[1])))
        assert abs(core - float(bvn_rectangle(lo, hi, cov))) <= 1e-14


# ------------------------------------------------------------------------ random scenes


@pytest.mark.parametrize("seed", range(4))
def test_score_candidates_matches_numpy_reference(seed: int) -> None:
    _assert_matches_numpy(random_scene(seed), f"seed {seed}")


def test_derived_kinematics_match() -> None:
    _assert_matches_numpy(random_scene(21, kinematics=False, ego_speed=False), "derived yaw/speed")


@pytest.mark.parametrize(("step_m", "threshold"), [(8e-5, None), (0.45, 0.5)])
def test_derived_speed_of_a_track_still_throughout(step_m: float, threshold: float | None) -> None:
    """Regression (session 33): an agent whose every step is 'still' (|np.gradient| below
    ``stationary_threshold_m``) got a derived speed of 0 in the core, |g| / dt in the NumPy reference and
    the torch twin: a creeping agent moved the harm by 7e-5 relative, and with a threshold of 0.5 m an
    agent at 4.5 m/s counted as standing in the core only (ego risk 48 % off). The test concerns the
    heading only."""
    t = 10
    ego = np.zeros((1, t, 4))
    ego[0, :, 0] = np.arange(t) * 1.0
    ego[0, :, 3] = 10.0
    means = np.zeros((1, 1, t, 2))
    means[0, 0, :, 0] = 6.0 + step_m * np.arange(t)
    means[0, 0, :, 1] = 1.0
    covs = np.broadcast_to(np.eye(2) * 0.5, (1, 1, t, 2, 2)).copy()
    scene = dict(ego_states=ego, agent_means=means, agent_covs=covs, agent_sizes=[[4.5, 1.8]], agent_types=["car"])
    config = None if threshold is None else {"stationary_threshold_m": threshold}
    assert irpred.score_candidates(**scene, config=config).ego_risk[0, 0] > 0.0
    _assert_matches_numpy(scene, f"still throughout, {step_m} m per step", config)


def test_one_step_scene_with_derived_kinematics_matches_numpy() -> None:
    """Regression (session 33): the NumPy reference raised NumPy's bare 'Shape of array too small to
    calculate a numerical gradient' for T = 1 with derived kinematics, where the core takes g = 0."""
    for ego in (np.array([[[0.0, 0.0, 0.0, 5.0]]]), np.array([[[0.0, 0.0, 0.0]]])):
        scene = dict(ego_states=ego, agent_means=np.array([[[[3.0, 0.0]]]]),
                     agent_covs=np.eye(2)[None, None, None] * 0.5, agent_sizes=[[4.0, 1.8]], agent_types=["car"])
        _assert_matches_numpy(scene, f"T = 1, ego {ego.shape}")


@pytest.mark.parametrize(
    "config",
    [{"harm_model": name} for name in ("lr4a", "lr1s", "lr12s", "lr12a", "ref_speed_ignore_angle",
                                        "ref_speed_reduced_sym", "gidas")]
    + [{"combine": "sum"}, {"modes": "top"}, {"care": "ego_pairs"}, {"harm_floor": 0.05}, {"harm_floor": 0.3}],
)
def test_config_variants_match(config: dict) -> None:
    _assert_matches_numpy(random_scene(9, c=4, n=4, m=2, t=10), str(config), config)


def test_harm_floor_raises_every_risk_to_floor_times_p() -> None:
    scene = random_scene(9, c=4, n=4, m=2, t=10)
    plain = irpred.score_candidates(**scene)
    floored = irpred.score_candidates(**scene, config=irpred.RiskConfig(harm_floor=0.3))
    assert np.array_equal(plain.max_prob, floored.max_prob)
    assert (floored.agent_risk >= plain.agent_risk).all() and (floored.ego_risk >= plain.ego_risk).all()
    assert (floored.agent_risk > plain.agent_risk).any(), "the scene's harms should be below 0.3 somewhere"
    live = floored.max_harm > 0
    assert live.any() and (floored.max_harm[live] >= 0.3).all()
    with pytest.raises(irpred.ConfigError, match="harm_floor"):
        irpred.RiskConfig(harm_floor=1.5)


def test_collision_probability_matches_numpy_reference() -> None:
    scene = random_scene(13)
    rust = irpred.collision_probability(**{k: v for k, v in scene.items() if k != "mode_probs"})
    ref = reference_numpy.collision_probability(**scene)
    # both skip terms provably below gate_probability (1e-10, the spec's certified-gating bound), in
    # different places
    gate = irpred.RiskConfig().gate_probability
    assert_close(rust, ref, "P", atol=2 * gate)
    assert rust.max() > 0.05


def test_score_candidates_matches_the_torch_twin() -> None:
    torch_risk = pytest.importorskip("irpred.risk.torch_twin")
    scene = random_scene(17)
    rust = irpred.score_candidates(**scene)
    args, kwargs = twin_inputs(scene)
    twin = torch_risk.risk_loss(*args, **kwargs)
    for key in ("risk_loss", "safety", "care", "responsiveness", "ego_risk", "agent_risk"):
        assert_close(getattr(twin, key).numpy(), getattr(rust, key), f"twin {key}")


@pytest.mark.parametrize("name", list(workloads.WORKLOADS))
def test_quick_workloads_match(name: str) -> None:
    w = workloads.WORKLOADS[name](quick=True)
    _assert_matches_numpy(w.score_kwargs(), name)
