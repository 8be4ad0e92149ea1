"""The torch twin (irpred.risk.torch_twin) and the NumPy/SciPy references (irpred.testing): BVN accuracy against
SciPy, gradients, agreement of the twin with the NumPy reference, hand-computed harms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

import irpred
from irpred.risk import tables as risk_tables
from irpred.risk import torch_bvn
from irpred.risk.torch_twin import derive_heading_speed, risk_loss
from irpred.testing import bvn_numpy, reference_numpy, reference_scipy

from _risk_scenes import assert_close, random_scene, twin_inputs


def _random_rectangles(seed: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    near_one = rng.uniform(0.9, 0.9999, n // 4) * rng.choice([-1, 1], n // 4)
    r = np.concatenate([rng.uniform(-0.9999, 0.9999, n // 2), near_one, rng.uniform(-0.3, 0.3, n - n // 2 - n // 4)])
    s = rng.uniform(0.1, 3.0, (n, 2))
    cov = np.empty((n, 2, 2))
    cov[:, 0, 0], cov[:, 1, 1] = s[:, 0] ** 2, s[:, 1] ** 2
    cov[:, 0, 1] = cov[:, 1, 0] = r * s[:, 0] * s[:, 1]
    lo = rng.uniform(-8.0, 6.0, (n, 2))
    hi = lo + rng.uniform(0.05, 8.0, (n, 2))
    return lo, hi, cov


def test_bvn_numpy_and_torch_match_scipy() -> None:
    lo, hi, cov = _random_rectangles(0, 240)
    expected = np.array([multivariate_normal(np.zeros(2), c).cdf(h, lower_limit=low) for low, h, c in zip(lo, hi, cov)])
    got_np = bvn_numpy.bvn_rectangle(lo, hi, cov)
    got_t = torch_bvn.bvn_rectangle(torch.tensor(lo), torch.tensor(hi), torch.tensor(cov)).numpy()
    assert np.abs(got_np - expected).max() <= 1e-7
    assert np.abs(got_t - expected).max() <= 1e-7
    assert np.abs(got_np - got_t).max() <= 1e-14


def test_bvn_orthants_known_values() -> None:
    # Sheppard: P(X > 0, Y > 0) = 1/4 + asin(r) / (2 pi), for every Genz branch
    r = np.array([-0.999, -0.95, -0.5, -0.1, 0.0, 0.2, 0.6, 0.93, 0.9999, 1.0, -1.0])
    expected = 0.25 + np.arcsin(r) / (2 * math.pi)
    zeros = np.zeros_like(r)
    assert np.abs(bvn_numpy.bvn_upper(zeros, zeros, r) - expected).max() < 1e-15
    zeros = torch.zeros(len(r), dtype=torch.float64)
    got = torch_bvn.bvn_upper(zeros, zeros, torch.tensor(r))
    assert np.abs(got.numpy() - expected).max() < 1e-15


def test_bvn_far_tail_keeps_relative_accuracy() -> None:
    # a 1 x 1 box 9 sigma away: P = (Phi(10) - Phi(9)) (Phi(0.5) - Phi(-0.5)) for independent axes
    from scipy.special import ndtr

    expected = (ndtr(-9.0) - ndtr(-10.0)) * (ndtr(0.5) - ndtr(-0.5))
    got = bvn_numpy.bvn_rectangle_std(np.array(9.0), np.array(10.0), np.array(-0.5), np.array(0.5), np.array(0.0))
    assert abs(got / expected - 1) < 1e-10
    got_t = torch_bvn.bvn_rectangle_std(*(torch.tensor(v, dtype=torch.float64) for v in (9.0, 10.0, -0.5, 0.5, 0.0)))
    assert abs(float(got_t) / expected - 1) < 1e-10


@pytest.mark.parametrize("rho", [0.1, -0.5, 0.8, 0.95, -0.97])
def test_bvn_gradcheck(rho: float) -> None:
    def rect(a1: torch.Tensor, b1: torch.Tensor, a2: torch.Tensor, b2: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        return torch_bvn.bvn_rectangle_std(a1, b1, a2, b2, r)

    def leaf(v: list[float]) -> torch.Tensor:
        return torch.tensor(v, dtype=torch.float64, requires_grad=True)

    args = (leaf([-1.3, 0.2]), leaf([0.7, 1.9]), leaf([-0.4, -2.0]), leaf([1.1, 0.3]), leaf([rho, rho * 0.99]))
    assert torch.autograd.gradcheck(rect, args)


def test_twin_matches_numpy_reference_on_random_scenes() -> None:
    for seed in range(4):
        scene = random_scene(seed, kinematics=seed % 2 == 0, ego_speed=seed < 2)
        ref = reference_numpy.score(**scene)
        args, kwargs = twin_inputs(scene)
        tw = risk_loss(*args, **kwargs)
        for key in ("risk_loss", "safety", "care", "responsiveness", "ego_risk", "agent_risk"):
            assert_close(getattr(tw, key).numpy(), getattr(ref, key), f"seed {seed} {key}")
        assert_close(tw.collision_probability.numpy(), ref.probability, f"seed {seed} P",
                     atol=float(irpred.RiskConfig().gate_probability))  # the reference gates, the twin does not
        assert float(ref.risk_loss.max()) > 1.0, "the scene should carry real risk"


@pytest.mark.parametrize(
    "config",
    [
        {"harm_model": "lr4a"}, {"harm_model": "lr12s"}, {"harm_model": "lr12a"}, {"harm_model": "lr1s"},
        {"harm_model": "gidas"}, {"harm_model": "ref_speed_reduced_sym"}, {"combine": "sum"}, {"modes": "top"},
        {"care": "ego_pairs"}, {"responsiveness_exponent": 2.0, "w_care": 1.0}, {"harm_floor": 0.05},
        {"harm_floor": 0.3},
    ],
)
def test_twin_matches_numpy_reference_for_config_variants(config: dict) -> None:
    scene = random_scene(7, c=3, n=4, m=2, t=10)
    ref = reference_numpy.score(**scene, config=config)
    args, kwargs = twin_inputs(scene)
    tw = risk_loss(*args, **kwargs, config=config)
    for key in ("risk_loss", "ego_risk", "agent_risk", "responsiveness"):
        assert_close(getattr(tw, key).numpy(), getattr(ref, key), f"{config} {key}")


@pytest.mark.parametrize("config", [None, {"harm_floor": 0.3}])
def test_scipy_per_call_reference_matches_numpy_reference(config: dict | None) -> None:
    scene = random_scene(3, c=2, n=3, m=2, t=6)
    ref = reference_numpy.score(**scene, config=config)
    per_call = reference_scipy.score(**scene, config=config)
    for key in ("risk_loss", "safety", "care", "responsiveness", "ego_risk", "agent_risk", "max_harm", "probability"):
        assert_close(getattr(per_call, key), getattr(ref, key), key, atol=1e-9)


def test_agent_mask_equals_removing_the_agents() -> None:
    scene = random_scene(11, c=3, n=5, m=2, t=10)
    args, kwargs = twin_inputs(scene)
    mask = torch.tensor([True, False, True, True, False]).expand(3, 5)
    masked = risk_loss(*args, **kwargs, agent_mask=mask)
    keep = [0, 2, 3]
    sub = dict(scene)
    for key in ("agent_means", "agent_covs", "agent_sizes", "agent_yaws", "agent_speeds", "mode_probs"):
        sub[key] = scene[key][keep]
    sub["agent_types"] = [scene["agent_types"][k] for k in keep]
    ref = reference_numpy.score(**sub)
    for key in ("risk_loss", "safety", "care", "responsiveness"):
        assert_close(getattr(masked, key).numpy(), getattr(ref, key), key)
    assert_close(masked.ego_risk.numpy()[:, keep], ref.ego_risk, "ego_risk")
    assert torch.all(masked.ego_risk[:, [1, 4]] == 0) and torch.all(masked.agent_risk[:, [1, 4]] == 0)


def test_gradcheck_float64_through_the_whole_loss() -> None:
    scene = random_scene(5, c=2, n=3, m=2, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args

    def loss(ego_: torch.Tensor, means_: torch.Tensor, covs_: torch.Tensor, speeds_: torch.Tensor) -> torch.Tensor:
        sym = 0.5 * (covs_ + covs_.transpose(-1, -2))
        kw = dict(kwargs, agent_speeds=speeds_)
        return risk_loss(ego_, means_, sym, sizes, types, **kw).risk_loss

    inputs = tuple(x.detach().clone().requires_grad_(True) for x in (ego, means, covs, kwargs["agent_speeds"]))
    assert loss(*inputs).abs().sum() > 0
    # fast mode checks random projections of the Jacobian (the full one takes a minute here)
    assert torch.autograd.gradcheck(loss, inputs, eps=1e-6, atol=1e-5, fast_mode=True)


def test_gradcheck_with_derived_kinematics() -> None:
    scene = random_scene(6, c=1, n=2, m=1, t=5, kinematics=False, ego_speed=False)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args

    def loss(ego_: torch.Tensor, means_: torch.Tensor) -> torch.Tensor:
        return risk_loss(ego_, means_, covs, sizes, types, **kwargs).risk_loss

    inputs = (ego.clone().requires_grad_(True), means.clone().requires_grad_(True))
    assert torch.autograd.gradcheck(loss, inputs, eps=1e-6, atol=1e-5)


def test_gradients_are_finite_at_coincident_positions_and_equal_velocities() -> None:
    # an agent exactly on the ego with the ego's velocity: |v_a - v_b| = 0 and atan2(0, 0)
    t = 5
    ego = torch.zeros(1, t, 4, dtype=torch.float64)
    ego[..., 0] = torch.arange(t) * 1.0
    ego[..., 3] = 10.0
    means = ego[:, None, None, :, :2].clone().requires_grad_(True)
    covs = (0.3 * torch.eye(2, dtype=torch.float64)).expand(1, 1, 1, t, 2, 2)
    out = risk_loss(ego, means, covs, torch.tensor([[[4.5, 1.8]]], dtype=torch.float64), torch.tensor([[0]]),
                    agent_yaws=torch.zeros(1, 1, 1, t, dtype=torch.float64),
                    agent_speeds=torch.full((1, 1, 1, t), 10.0, dtype=torch.float64))
    out.risk_loss.sum().backward()
    assert torch.isfinite(means.grad).all()


def test_float32_is_accepted_and_close_to_float64() -> None:
    scene = random_scene(2, c=3, n=3, m=2, t=8)
    a64, k64 = twin_inputs(scene)
    a32, k32 = twin_inputs(scene, torch.float32)
    r64 = risk_loss(*a64, **k64).risk_loss
    r32 = risk_loss(*a32, **k32).risk_loss
    assert r32.dtype == torch.float32
    assert torch.allclose(r32.double(), r64, rtol=1e-4, atol=1e-6)


# ------------------------------------------------------------------------------------- harm


def _sigmoid(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-z))


def test_lr4s_sample_values_of_the_reference_table() -> None:
    # risk-model-reference.md section 2.3: dv -> front / side / rear / pedestrian
    rows = [(0.0, 0.0115, 0.0146, 0.0075, 0.0405), (10.0, 0.064, 0.080, 0.042, 0.43),
            (20.0, 0.286, 0.338, 0.206, 0.93), (30.0, 0.70, 0.75, 0.60, 0.996)]
    table = risk_tables.harm_tables()["lr4s"]
    for dv, front, side, rear, ped in rows:
        for alpha, want in ((0.0, front), (1.5, side), (-1.5, side), (3.0, rear)):
            got = float(reference_numpy.party_harm(table.protected, np.array(dv), np.array(alpha)))
            assert abs(got - want) <= 0.006 * max(want, 0.01) + 5e-4, (dv, alpha, got, want)
        got = float(reference_numpy.party_harm(table.vulnerable, np.array(dv), np.array(0.0)))
        assert abs(got - ped) <= 0.006 * ped + 5e-4


def test_hand_computed_pedestrian_and_car_crash_harms() -> None:
    t = 4
    ego = torch.zeros(1, t, 4, dtype=torch.float64)
    ego[..., 0] = torch.arange(t) * 1.0
    ego[..., 3] = 10.0  # 10 m/s along +x
    # agent 0: pedestrian standing 2 m ahead; agent 1: car 3 m to the left, driving along +y at 5 m/s
    means = torch.zeros(1, 2, 1, t, 2, dtype=torch.float64)
    means[0, 0, 0, :, 0] = ego[0, :, 0] + 2.0
    means[0, 1, 0, :, 0] = ego[0, :, 0]
    means[0, 1, 0, :, 1] = 3.0
    covs = (0.5 * torch.eye(2, dtype=torch.float64)).expand(1, 2, 1, t, 2, 2)
    sizes = torch.tensor([[[0.5, 0.5], [4.0, 1.8]]], dtype=torch.float64)
    types = torch.tensor([[6, 0]])  # pedestrian, car
    yaws = torch.zeros(1, 2, 1, t, dtype=torch.float64)
    yaws[0, 1] = math.pi / 2
    speeds = torch.zeros(1, 2, 1, t, dtype=torch.float64)
    speeds[0, 1] = 5.0
    out = risk_loss(ego, means, covs, sizes, types, agent_yaws=yaws, agent_speeds=speeds)
    m_ego = -1333.5 + 526.9 * (4.5 * 1.8) ** 0.8
    m_car = -1333.5 + 526.9 * (4.0 * 1.8) ** 0.8
    # pedestrian: dv_ped = m_ego / (m_ego + 75) * 10; ego vs unprotected: LR1S on dv_ego
    dv_ped = m_ego / (m_ego + 75.0) * 10.0
    dv_ego_p = 75.0 / (m_ego + 75.0) * 10.0
    assert torch.allclose(out.agent_harm[0, 0], torch.tensor(_sigmoid(-3.164 + 0.288 * dv_ped), dtype=torch.float64))
    assert torch.allclose(out.ego_harm[0, 0], torch.tensor(_sigmoid(-4.591 + 0.185 * dv_ego_p), dtype=torch.float64))
    # car: |v_e - v_c| = sqrt(10^2 + 5^2); the ego is hit on its left side (car at +90 deg); the car
    # heads +y and the ego is at -y from it: -90 - 90 = -180 deg, wrapped to +180: a rear impact
    rel = math.hypot(10.0, 5.0)
    h_ego = _sigmoid(-4.457 + 0.177 * m_car / (m_ego + m_car) * rel + 0.244)
    h_car = _sigmoid(-4.457 + 0.177 * m_ego / (m_ego + m_car) * rel - 0.431)
    assert torch.allclose(out.ego_harm[0, 1], torch.tensor(h_ego, dtype=torch.float64))
    assert torch.allclose(out.agent_harm[0, 1], torch.tensor(h_car, dtype=torch.float64))
    # risks: max over t of H P (P is the same at every step here)
    p = out.collision_probability[0, :, 0]
    assert torch.allclose(out.ego_risk[0], (out.ego_harm[0, :, 0] * p).amax(-1))


def test_twin_masses_follow_the_type_rule() -> None:
    from irpred.risk.torch_twin import agent_masses

    sizes = torch.tensor([[4.5, 1.8], [1.0, 1.0], [5.2, 2.0], [2.0, 0.8], [9, 2.5], [12, 2.5], [0.5, 0.5], [4, 2]],
                         dtype=torch.float64)
    codes = torch.arange(8)
    got = agent_masses(codes, sizes)
    for i, name in enumerate(risk_tables.AGENT_TYPES):
        assert float(got[i]) == pytest.approx(risk_tables.agent_mass(name, *sizes[i].tolist()), rel=1e-12)
    assert float(got[0]) == pytest.approx(1475.0, abs=1.0)  # the reference's BMW 320i
    assert float(got[1]) == risk_tables.MIN_VEHICLE_MASS_KG  # a 1 m^2 "car" is clamped


# ------------------------------------------------------------------------------- kinematics


def test_derived_heading_and_speed_follow_the_core_rule() -> None:
    x = torch.tensor([0.0, 0.0, 0.0, 1.0, 2.0, 2.0, 2.0, 2.0], dtype=torch.float64)
    pos = torch.stack([x, torch.zeros_like(x)], -1)
    yaw, speed = derive_heading_speed(pos, 0.1, 1e-4)
    assert torch.all(yaw == 0.0)
    assert torch.allclose(speed, torch.tensor([0, 0, 5, 10, 5, 0, 0, 0], dtype=torch.float64))
    # still before the first move: the first moving heading; moving towards -x, -y is not still
    pos = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-1.0, -1.0], [-2.0, -2.0]], dtype=torch.float64)
    yaw, _ = derive_heading_speed(pos, 0.1, 1e-4)
    assert torch.allclose(yaw, torch.full((5,), -3 * math.pi / 4, dtype=torch.float64))
    # a track still throughout: yaw 0, speed 0
    yaw, speed = derive_heading_speed(torch.full((5, 2), 3.0, dtype=torch.float64), 0.1, 1e-4)
    assert torch.all(yaw == 0) and torch.all(speed == 0)
    ny, ns = reference_numpy.derive_heading_speed(pos.numpy(), 0.1, 1e-4)
    assert np.allclose(ny, -3 * math.pi / 4) and np.allclose(ns, np.hypot(*np.gradient(pos.numpy(), axis=0).T) / 0.1)


# ------------------------------------------------------------------------------- bad input


def test_bad_inputs_name_the_argument_with_the_cores_error_classes() -> None:
    """The twin raises what score_candidates raises for the same fault (one `except` covers both)."""
    from irpred import (
        ConfigError,
        CovarianceError,
        NonFiniteError,
        RangeError,
        RiskInputError,
        RiskTypeError,
        ShapeError,
    )

    scene = random_scene(1, c=2, n=2, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args
    with pytest.raises(ShapeError, match="agent_means"):
        risk_loss(ego, means[:, :, :, :4], covs, sizes, types, **kwargs)
    with pytest.raises(CovarianceError, match="agent_covs"):
        risk_loss(ego, means, -covs, sizes, types, **kwargs)
    with pytest.raises(RangeError, match="agent_types"):
        risk_loss(ego, means, covs, sizes, types + 10, **kwargs)
    with pytest.raises(RiskTypeError, match="agent_types"):
        risk_loss(ego, means, covs, sizes, types.double(), **kwargs)
    with pytest.raises(RangeError, match="mode_probs"):
        risk_loss(ego, means, covs, sizes, types, **dict(kwargs, mode_probs=kwargs["mode_probs"] * 2))
    with pytest.raises(ShapeError, match="ego_traj"):
        risk_loss(ego[..., :2], means, covs, sizes, types, **kwargs)
    with pytest.raises(RangeError, match="agent_sizes"):
        risk_loss(ego, means, covs, -sizes, types, **kwargs)
    with pytest.raises(ConfigError, match="probability_mode"):
        risk_loss(ego, means, covs, sizes, types, **kwargs, config={"probability_mode": "etp"})
    with pytest.raises(ConfigError, match="harm_model"):
        risk_loss(ego, means, covs, sizes, types, **kwargs, config={"harm_model": "lr5"})
    with pytest.raises(NonFiniteError, match="finite") as info:
        risk_loss(ego * float("nan"), means, covs, sizes, types, **kwargs)
    assert isinstance(info.value, RiskInputError) and isinstance(info.value, ValueError)
    with pytest.raises(RiskTypeError, match="agent_mask") as type_info:
        risk_loss(ego, means, covs, sizes, types, **kwargs, agent_mask=torch.ones(2, 2))
    assert isinstance(type_info.value, TypeError)


def test_the_twin_refuses_what_the_core_refuses() -> None:
    # Regression (session 32): a config dict was never checked (a misspelt key was ignored, a NaN
    # gate gave a loss of 0), an asymmetric covariance passed the c01 * c10 determinant test and was
    # averaged into an indefinite one, an infinite ego made every P NaN (loss 0), and zero modes were
    # a bare ZeroDivisionError.
    from irpred import ConfigError, CovarianceError, EmptyInputError, NonFiniteError

    scene = random_scene(1, c=2, n=2, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args
    for config, says in (({"w_safty": 100.0}, r"unknown field\(s\) \['w_safty'\]"),
                         ({"gate_probability": float("nan")}, "gate_probability"),
                         ({"responsiveness_exponent": -1.0}, "responsiveness_exponent")):
        with pytest.raises(ConfigError, match=says):
            risk_loss(ego, means, covs, sizes, types, **kwargs, config=config)
        with pytest.raises(ConfigError, match=says):  # the core says the same
            irpred.score_candidates(**scene, config=config)
    skew = covs.clone()
    skew[..., 0, 1] += 5.0
    with pytest.raises(CovarianceError, match=r"agent_covs\[0, 0, 0, 0\]: .* \(not symmetric: \[0\]\[1\] = "):
        risk_loss(ego, means, skew, sizes, types, **kwargs)
    # a float32 network's R Sigma R^T is asymmetric by ~1e-7 relative: accepted
    nearly = covs.clone().float()
    nearly[..., 0, 1] *= 1 + 1e-7
    risk_loss(ego.float(), means.float(), nearly, sizes.float(), types,
              **{k: v.float() if torch.is_tensor(v) else v for k, v in kwargs.items()})
    with pytest.raises(NonFiniteError, match="ego_size"):
        risk_loss(ego, means, covs, sizes, types, **kwargs, ego_size=(float("inf"), 1.8))
    no_modes = {**kwargs, "mode_probs": None, "agent_yaws": None, "agent_speeds": None}
    with pytest.raises(EmptyInputError, match=r"agent_means: must not be empty \(M"):
        risk_loss(ego, means[:, :, :0], covs[:, :, :0], sizes, types, **no_modes)


def test_the_twin_takes_type_names_as_the_core_does() -> None:
    # Regression (session 32): names failed inside torch ("too many dimensions 'str'")
    from irpred import UnknownNameError

    scene = random_scene(2, c=2, n=3, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args
    names = [[risk_tables.AGENT_TYPES[int(c)] for c in row] for row in types]
    by_code = risk_loss(ego, means, covs, sizes, types, **kwargs).risk_loss
    by_name = risk_loss(ego, means, covs, sizes, names, **kwargs).risk_loss
    assert torch.equal(by_code, by_name)
    names[0][1] = "tram"
    with pytest.raises(UnknownNameError, match=r"agent_types: unknown name\(s\) \['tram'\]"):
        risk_loss(ego, means, covs, sizes, names, **kwargs)


def test_session_38_the_twin_refuses_indefinite_covariances_at_any_scale_as_the_core_does() -> None:
    """Session 38: as in the core, a d and b² were formed from the entries as given, so an indefinite
    covariance of 1e200 m² passed with a NaN determinant (and one of 1e-200 m² with a determinant of 0)."""
    from irpred import CovarianceError

    scene = random_scene(1, c=2, n=2, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args
    for scale in (1e-200, 1e200):
        for entries in ([[scale, 1.01 * scale], [1.01 * scale, scale]], [[scale, scale], [scale, 0.0]]):
            bad = covs.clone()
            bad[0, 1, 0, 2] = torch.tensor(entries, dtype=covs.dtype)
            with pytest.raises(CovarianceError, match=r"agent_covs\[0, 1, 0, 2\]: "):
                risk_loss(ego, means, bad, sizes, types, **kwargs)
            bad_core = scene["agent_covs"].copy()
            bad_core[1, 0, 2] = entries
            with pytest.raises(CovarianceError, match=r"agent_covs\[1, 0, 2\]: "):  # the core says the same
                irpred.score_candidates(**{**scene, "agent_covs": bad_core})
        ok = covs.clone()
        ok[0, 1, 0, 2] = torch.tensor([[scale, 0.5 * scale], [0.5 * scale, scale]], dtype=covs.dtype)
        assert torch.isfinite(risk_loss(ego, means, ok, sizes, types, **kwargs).risk_loss).all()
    # float32, inside its range: the verdicts of before
    f32 = {k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v for k, v in kwargs.items()}
    terms = risk_loss(ego.float(), means.float(), covs.float(), sizes.float(), types, **f32)
    assert torch.isfinite(terms.risk_loss).all()


@pytest.mark.parametrize("changes", [{"ego_size": "45"}, {"ego_size": ("4.5", "1.8")}, {"ego_size": (True, 2.0)},
                                     {"dt": True}])
def test_session_38_the_twin_takes_ego_size_and_dt_as_the_core_does(changes: dict) -> None:
    """Session 38: ``ego_size="45"`` was a 4 m x 5 m ego and ``dt=True`` a 1 s step (the core refuses both)."""
    scene = random_scene(1, c=2, n=2, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    name = next(iter(changes))
    with pytest.raises((irpred.RiskTypeError, irpred.RangeError), match=f"^{name}: "):
        risk_loss(*args, **{**kwargs, **changes})
    with pytest.raises((irpred.RiskTypeError, irpred.RangeError), match=f"^{name}: "):
        irpred.score_candidates(**{**scene, **changes})


def test_session_38_the_twins_errors_carry_arg_index_and_rule_as_the_cores_do() -> None:
    """Session 38: the twin raised the core's classes without the ``arg`` / ``index`` / ``rule`` that
    every error of the core and of ``score_candidates`` carries (``exc.arg`` was an AttributeError)."""
    scene = random_scene(1, c=2, n=2, m=1, t=5)
    args, kwargs = twin_inputs(scene)
    ego, means, covs, sizes, types = args
    bad = covs.clone()
    bad[0, 1, 0, 2, 0, 0] = -1.0
    cases = [
        (dict(agent_covs=bad), irpred.CovarianceError, "agent_covs", (0, 1, 0, 2)),
        (dict(agent_sizes=sizes[..., :1]), irpred.ShapeError, "agent_sizes", ()),
        (dict(config={"care": "nobody"}), irpred.ConfigError, "care", ()),
        (dict(ego_type="tank"), irpred.UnknownNameError, "ego_type", ()),
        (dict(agent_mask=torch.ones(2, 2)), irpred.RiskTypeError, "agent_mask", ()),
    ]
    for changes, cls, arg, index in cases:
        call = dict(zip(("ego_traj", "agent_means", "agent_covs", "agent_sizes", "agent_types"), args), **kwargs)
        with pytest.raises(cls) as info:
            risk_loss(**{**call, **changes})
        assert (info.value.arg, info.value.index) == (arg, index), str(info.value)
        assert info.value.rule and info.value.rule in str(info.value)


def test_the_twins_covariance_constants_are_the_cores_session_38() -> None:
    """The twin restates the core's covariance-check constants for float64 (it must run on torch tensors
    without the core); read from the core's source so the two cannot drift apart (session 38's review)."""
    import re
    from pathlib import Path

    from irpred.risk import torch_twin

    source = (Path(__file__).parents[1] / "crates" / "riskcore" / "src" / "input.rs").read_text()

    def const(name: str) -> str:
        match = re.search(rf"const {name}: [^=]+= ([^;]+);", source)
        assert match, name
        return match.group(1)

    assert float(const("COV_SYMMETRY_RTOL")) == float(const("COV_PSD_RTOL")) == torch_twin._COV_RTOL[torch.float64]
    low, high = (float(x) for x in const("COV_UNSCALED_RANGE").split("..="))
    assert (low, high) == torch_twin._COV_UNSCALED_RANGE[torch.float64]


@pytest.mark.parametrize("rho", [0.0, 0.3, -0.6, 0.9, -0.956, 0.999])
def test_session_39_tiny_covariances_keep_their_probability(rho: float) -> None:
    """Session 39: a covariance of about 1e-78 m² or less puts a 1 m offset at 1e39 standard deviations,
    where the core's near-one expansion overflowed (NaN, which score_candidates counted as P = 0 though
    the mean boxes overlapped) and the series lost all precision from about 1e8 (1 for 0.61); the twin
    gave NaN too. Both clamp standardised limits at riskcore::bvn::STD_LIMIT_FAR now: a rectangle around
    the mean holds all the mass at every scale, and an overlapping agent keeps its P and risk."""
    from irpred.risk import bvn_rectangle

    shape = np.array([[2.0, rho * math.sqrt(2.0 * 1.4)], [rho * math.sqrt(2.0 * 1.4), 1.4]])
    lower, upper = [-1.5, -0.9], [2.0, 0.9]
    for scale in [1e-20, 1e-40, 1e-78, 1e-100, 1e-200, 1e-300]:
        cov = shape * scale
        assert bvn_rectangle(lower, upper, [0.0, 0.0], cov.tolist()) == pytest.approx(1.0, abs=1e-13), scale
        twin = torch_bvn.bvn_rectangle(torch.tensor(lower, dtype=torch.float64),
                                       torch.tensor(upper, dtype=torch.float64), torch.tensor(cov))
        assert float(twin) == pytest.approx(1.0, abs=1e-13), scale
        # an agent 1 m ahead of the ego: the mean boxes overlap, two of the three points inside
        ego = np.array([[[0.0, 0.0, 0.0, 5.0]]])
        kw = dict(agent_covs=cov[None, None, None], agent_sizes=[[4.5, 1.8]], agent_types=["car"])
        p = irpred.collision_probability(ego, np.array([[[[1.0, 0.0]]]]), **kw)
        scores = irpred.score_candidates(ego, np.array([[[[1.0, 0.0]]]]), **kw)
        assert float(p.ravel()[0]) == pytest.approx(2.0 / 3.0, abs=1e-13), scale
        assert float(scores.max_prob[0, 0]) == pytest.approx(2.0 / 3.0, abs=1e-13), scale
        assert float(scores.ego_risk[0, 0]) > 0.0, scale


def test_the_twins_limit_clamp_is_the_cores_session_39() -> None:
    """The twin restates the core's clamp of standardised limits (riskcore::bvn::STD_LIMIT_FAR)."""
    import re
    from pathlib import Path

    source = (Path(__file__).parents[1] / "crates" / "riskcore" / "src" / "bvn.rs").read_text()
    match = re.search(r"pub const STD_LIMIT_FAR: f64 = ([^;]+);", source)
    assert match
    assert float(match.group(1)) == torch_bvn._STD_LIMIT_FAR
