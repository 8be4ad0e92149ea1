"""Spec section 8: every bad input gets its own exception type and a message naming argument, index, rule."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from irpred import score_candidates
from irpred.risk import (
    ConfigError,
    CovarianceError,
    EmptyInputError,
    NonFiniteError,
    RangeError,
    RiskInputError,
    RiskTypeError,
    ShapeError,
    UnknownNameError,
    collision_probability,
)

C, N, M, T = 3, 2, 2, 10


def good() -> dict[str, Any]:
    ts = (np.arange(T) + 1) * 0.1
    ego = np.zeros((C, T, 4))
    ego[..., 0] = 8.0 * ts
    ego[..., 3] = 8.0
    means = np.zeros((N, M, T, 2))
    means[0, ..., 0] = 20.0 - 5.0 * ts
    means[1, ..., 1] = 4.0
    covs = np.zeros((N, M, T, 2, 2))
    covs[..., 0, 0] = 0.5
    covs[..., 1, 1] = 0.3
    covs[..., 0, 1] = covs[..., 1, 0] = 0.1
    return dict(
        ego_states=ego,
        agent_means=means,
        agent_covs=covs,
        agent_sizes=np.array([[4.5, 1.8], [0.6, 0.6]]),
        agent_types=["car", "pedestrian"],
        mode_probs=np.array([[0.7, 0.3], [0.5, 0.5]]),
    )


def call(**changes: Any) -> Any:
    kw = good()
    kw.update(changes)
    return score_candidates(**kw)


def test_good_input_passes() -> None:
    scores = call()  # the baseline every bad case below changes one thing of
    assert scores.cost.shape == (C,) and scores.ego_risk.shape == (C, N)
    assert np.all(np.isfinite(scores.cost)) and np.all(scores.ego_risk >= 0.0)


def with_value(name: str, index: tuple[int, ...], value: float) -> dict[str, Any]:
    kw = good()
    arr = kw[name].copy()
    arr[index] = value
    return {name: arr}


@pytest.mark.parametrize(
    ("changes", "exc", "pattern"),
    [
        # shapes
        ({"ego_states": np.zeros((C, T, 5))}, ShapeError, r"ego_states"),
        ({"ego_states": np.zeros((C, T))}, ShapeError, r"ego_states"),
        ({"agent_means": np.zeros((N, M, T + 1, 2))}, ShapeError, r"agent_means"),
        ({"agent_covs": np.zeros((N, M, T, 2, 3))}, ShapeError, r"agent_covs"),
        ({"agent_covs": np.zeros((N, M, T, 2))}, ShapeError, r"agent_covs"),
        ({"agent_sizes": np.ones((N, 3))}, ShapeError, r"agent_sizes"),
        ({"agent_sizes": np.ones((N + 1, 2))}, ShapeError, r"agent_sizes"),
        ({"agent_types": ["car"]}, ShapeError, r"agent_types"),
        ({"mode_probs": np.full((N, M + 1), 1 / 3)}, ShapeError, r"mode_probs"),
        ({"agent_yaws": np.zeros((N, M, T - 1))}, ShapeError, r"agent_yaws"),
        ({"agent_speeds": np.zeros((N, 1, T))}, ShapeError, r"agent_speeds"),
        ({"road_boundary": [np.zeros((4, 3))]}, ShapeError, r"road_boundary"),
        # non-finite values, with the index of the first one
        (with_value("ego_states", (1, 4, 0), np.nan), NonFiniteError, r"ego_states\[1, 4, 0\]"),
        (with_value("agent_means", (1, 0, 2, 1), np.inf), NonFiniteError, r"agent_means\[1, 0, 2, 1\]"),
        (with_value("agent_covs", (0, 1, 3, 0, 0), -np.inf), NonFiniteError, r"agent_covs\[0, 1, 3, 0, 0\]"),
        (with_value("agent_sizes", (1, 0), np.nan), NonFiniteError, r"agent_sizes\[1, 0\]"),
        # covariances
        (with_value("agent_covs", (1, 0, 5, 0, 1), 0.4), CovarianceError, r"agent_covs\[1, 0, 5\].*symmetric"),
        (with_value("agent_covs", (0, 0, 2, 0, 0), -0.5), CovarianceError, r"agent_covs\[0, 0, 2\]"),
        # ranges
        (with_value("agent_sizes", (0, 1), -1.0), RangeError, r"agent_sizes\[0, 1\]"),
        (with_value("agent_sizes", (1, 0), 0.0), RangeError, r"agent_sizes\[1, 0\]"),
        ({"mode_probs": np.array([[0.7, 0.4], [0.5, 0.5]])}, RangeError, r"mode_probs\[0\].*sum"),
        ({"mode_probs": np.array([[1.2, -0.2], [0.5, 0.5]])}, RangeError, r"mode_probs\[0, 0\]"),
        ({"dt": 0.0}, RangeError, r"dt"),
        ({"dt": float("nan")}, (RangeError, NonFiniteError), r"dt"),
        ({"ego_size": (-4.5, 1.8)}, RangeError, r"ego"),
        ({"agent_types": ["car", 99]}, RangeError, r"agent_types\[1\]"),
        ({"agent_masses": np.array([1500.0, -75.0])}, RangeError, r"agent_masses\[1\]"),
        ({"road_boundary": [np.zeros((1, 2))]}, RangeError, r"road_boundary\[0\]"),
        # names
        ({"agent_types": ["car", "tractor"]}, UnknownNameError, r"agent_types\[1\].*tractor"),
        ({"ego_type": "spaceship"}, UnknownNameError, r"ego_type.*spaceship"),
        # empty inputs
        ({"ego_states": np.zeros((0, T, 4))}, EmptyInputError, r"ego_states"),
        ({"ego_states": np.zeros((C, 0, 4)), "agent_means": np.zeros((N, M, 0, 2)),
          "agent_covs": np.zeros((N, M, 0, 2, 2))}, EmptyInputError, r"ego_states"),
        ({"agent_means": np.zeros((N, 0, T, 2)), "agent_covs": np.zeros((N, 0, T, 2, 2)),
          "mode_probs": np.zeros((N, 0))}, EmptyInputError, r"agent_means"),
        # config
        ({"config": {"w_care": -2.0}}, ConfigError, r"w_care"),
        ({"config": {"bogus": 1}}, ConfigError, r"bogus"),
        ({"num_threads": 0}, RangeError, r"num_threads"),
    ],
)
def test_bad_values_raise_named_errors(changes: dict[str, Any], exc: Any, pattern: str) -> None:
    with pytest.raises(exc, match=pattern) as info:
        call(**changes)
    assert isinstance(info.value, (RiskInputError,))
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        ({"ego_states": np.zeros((C, T, 4), dtype=np.int64)}, r"ego_states.*float32 or float64"),
        ({"agent_covs": np.zeros((N, M, T, 2, 2), dtype=np.complex128)}, r"agent_covs.*dtype"),
        ({"agent_means": "not an array"}, r"agent_means"),
        ({"agent_types": "car"}, r"agent_types"),
        ({"agent_types": ["car", 1.5]}, r"agent_types\[1\]"),
        ({"config": 42}, r"config"),
        ({"num_threads": 1.5}, r"num_threads"),
        ({"ego_size": 4.5}, r"ego_size"),
    ],
)
def test_bad_types_raise_type_errors(changes: dict[str, Any], pattern: str) -> None:
    with pytest.raises(RiskTypeError, match=pattern) as info:
        call(**changes)
    assert isinstance(info.value, TypeError)


def test_error_attributes_name_argument_and_index() -> None:
    kw = good()
    kw["agent_means"] = kw["agent_means"].copy()
    kw["agent_means"][1, 1, 7, 0] = np.nan
    with pytest.raises(NonFiniteError) as info:
        score_candidates(**kw)
    assert info.value.arg == "agent_means"
    assert tuple(info.value.index) == (1, 1, 7, 0)


@pytest.mark.parametrize(
    ("changes", "exc", "arg", "index"),
    [
        ({"agent_types": ["car", "tank"]}, UnknownNameError, "agent_types", (1,)),
        ({"agent_types": [0, 99]}, RangeError, "agent_types", (1,)),
        ({"agent_types": ["car"]}, ShapeError, "agent_types", ()),
        ({"agent_types": ["car", 1.5]}, RiskTypeError, "agent_types", (1,)),
        ({"num_threads": 0}, RangeError, "num_threads", ()),
        ({"num_threads": 2**64}, RangeError, "num_threads", ()),
        ({"agent_names": ["a"]}, ShapeError, "agent_names", ()),
        ({"agent_names": ["a", 3]}, RiskTypeError, "agent_names", (1,)),
        ({"config": {"w_sefety": 1.0}}, ConfigError, "config", ()),
        ({"config": {"w_safety": "x"}}, ConfigError, "w_safety", ()),
        ({"config": {"harm_model": "x"}}, ConfigError, "harm_model", ()),
        ({"dt": "abc"}, RiskTypeError, "dt", ()),
        ({"dt": None}, RiskTypeError, "dt", ()),
        ({"ego_mass": [1.0]}, RiskTypeError, "ego_mass", ()),
        ({"road_boundary": 5}, RiskTypeError, "road_boundary", ()),
    ],
)
def test_regression_errors_raised_in_python_carry_arg_index_and_rule(
    changes: dict[str, Any], exc: Any, arg: str, index: tuple[int, ...]
) -> None:
    """Session 37: the checks made in Python (and the binding's config parsing) raised the right classes
    without the ``arg`` / ``index`` / ``rule`` the core's errors carry, and some bad scalars (``dt="abc"``,
    ``road_boundary=5``, ``num_threads=2**64``) raised bare builtin errors naming nothing."""
    with pytest.raises(exc) as info:
        call(**changes)
    err = info.value
    assert isinstance(err, (RiskInputError, RiskTypeError))
    assert (err.arg, tuple(err.index)) == (arg, index)
    assert isinstance(err.rule, str) and err.rule and arg in str(err).split(": ")[0]
    assert f"{arg}: {arg}:" not in str(err)  # the binding doubled the name: "config.harm_model: harm_model: ..."


def test_regression_a_numpy_bool_is_a_bool_for_config_fields() -> None:
    """Session 37: ``np.bool_(True)`` read as the number 1 and was refused for bool fields."""
    from irpred import RiskConfig

    assert RiskConfig(etp_maximin_as_coded=np.bool_(True)).etp_maximin_as_coded
    assert call(config={"etp_maximin_as_coded": np.bool_(False)}).cost.shape == (C,)


def test_collision_probability_validates_too() -> None:
    kw = good()
    kw["agent_covs"] = kw["agent_covs"].copy()
    kw["agent_covs"][0, 0, 0, 1, 1] = -1.0
    with pytest.raises(CovarianceError):
        collision_probability(**kw)


def test_a_failed_call_leaves_inputs_untouched() -> None:
    kw = good()
    kw["agent_sizes"] = kw["agent_sizes"].copy()
    kw["agent_sizes"][1, 1] = -1.0
    snapshot = {k: np.copy(v) for k, v in kw.items() if isinstance(v, np.ndarray)}
    with pytest.raises(RangeError):
        score_candidates(**kw)
    for k, v in snapshot.items():
        np.testing.assert_array_equal(kw[k], v)


def test_regression_one_mode_arrays_are_named_by_the_callers_index() -> None:
    """Session 37: with the one-mode layout ((N, T, 2) means, (N, T, 2, 2) covariances) the core's errors
    named the index of its (N, 1, T, ...) view, ``agent_means[1, 0, 7, 0]``, not of the array passed."""
    kw = good()
    means = np.ascontiguousarray(kw["agent_means"][:, 0])
    covs = np.ascontiguousarray(kw["agent_covs"][:, 0])
    one_mode = dict(kw, agent_means=means, agent_covs=covs, mode_probs=None)
    bad = means.copy()
    bad[1, 7, 0] = np.nan
    with pytest.raises(NonFiniteError, match=r"^agent_means\[1, 7, 0\]: ") as info:
        score_candidates(**dict(one_mode, agent_means=bad))
    assert (info.value.arg, tuple(info.value.index)) == ("agent_means", (1, 7, 0))
    bad_cov = covs.copy()
    bad_cov[0, 4] = [[1.0, 2.0], [2.0, 1.0]]
    with pytest.raises(CovarianceError, match=r"^agent_covs\[0, 4\]: "):
        collision_probability(**dict(one_mode, agent_covs=bad_cov))
    # the multi-mode layout keeps the core's index
    full = kw["agent_means"].copy()
    full[1, 0, 7, 0] = np.nan
    with pytest.raises(NonFiniteError, match=r"^agent_means\[1, 0, 7, 0\]: "):
        score_candidates(**dict(kw, agent_means=full))


@pytest.mark.parametrize("entries", [
    [[0.0, 1e-200], [1e-200, 0.0]],          # refused as "negative determinant 0"
    [[1e-200, 1e-200], [1e-200, 0.0]],       # accepted: a d and b² underflowed to a determinant of 0
    [[1e200, 1.01e200], [1.01e200, 1e200]],  # accepted: a d overflowed to a NaN determinant
])
def test_session_38_indefinite_covariances_are_refused_at_any_scale_naming_the_eigenvalue(entries: Any) -> None:
    """Session 38: the PSD test formed a d and b² from the entries as given, so indefinite matrices of
    1e±200 m² passed, and the one it refused was "negative determinant 0"; the detail now names the
    negative eigenvalue, in exponent form, and ``bvn_rectangle`` follows the same rule."""
    from irpred.risk import bvn_rectangle

    kw = good()
    kw["agent_covs"] = kw["agent_covs"].copy()
    kw["agent_covs"][1, 0, 3] = entries
    eigenvalue = r"\(negative eigenvalue -\d(\.\d+)?e[-+]?\d+\)$"
    with pytest.raises(CovarianceError, match=r"^agent_covs\[1, 0, 3\]: .*" + eigenvalue) as info:
        call(**kw)
    assert "determinant 0" not in str(info.value) and len(str(info.value)) < 160
    with pytest.raises(CovarianceError, match=r"\(negative eigenvalue -"):
        bvn_rectangle([-1, -1], [1, 1], [0, 0], entries)
    for scale in (1e-200, 1e200):  # PSD matrices at those scales stay accepted
        kw["agent_covs"][1, 0, 3] = [[scale, 0.5 * scale], [0.5 * scale, scale]]
        assert np.isfinite(call(**kw).cost).all()


@pytest.mark.parametrize("ego_size", ["45", b"45", ("4.5", "1.8"), (True, 2.0), (4.5,), (4.5, 1.8, 1.0), 4.5])
def test_session_38_ego_size_must_be_two_numbers(ego_size: Any) -> None:
    """Session 38: any iterable of two number-like items passed, so ``ego_size="45"`` scored a 4 m x 5 m
    ego and ``("4.5", "1.8")`` or ``(True, 2)`` were read as numbers."""
    with pytest.raises(RiskTypeError, match=r"^ego_size: expected \(length, width\) numbers") as info:
        call(ego_size=ego_size)
    assert info.value.arg == "ego_size"
    assert call(ego_size=np.array([4.5, 1.8], np.float32)).cost.shape == (C,)
    assert call(ego_size=[4, 2]).cost.shape == (C,)


@pytest.mark.parametrize("field, value, words", [
    ("yaws", np.zeros((N, T)), r"\(N, M, T\) with N = 2, M = 2, T = 10, got \[2, 10\]"),
    ("speeds", np.zeros((N, M, T + 1)), r"\(N, M, T\) with N = 2, M = 2, T = 10, got \[2, 2, 11\]"),
    ("covs", np.zeros((N, T, 2, 2)), r"\(N, M, T, 2, 2\) with N = 2, M = 2, T = 10, got \[2, 10, 2, 2\]"),
    ("sizes", np.ones((N, 3)), r"\(N, 2\) with N = 2, got \[2, 3\]"),
    ("mode_probs", np.ones((N,)), r"\(N, M\) with N = 2, M = 2, got \[2\]"),
    ("masses", np.ones((N + 1,)), r"\(N,\) with N = 2, got \[3\]"),
    ("means", np.zeros((N, 2)), r"\(N, M, T, 2\) \(or \(N, T, 2\) for one mode\), got \[2, 2\]"),
])
def test_session_38_agent_predictions_refuse_fields_that_disagree_with_the_means(
        field: str, value: Any, words: str) -> None:
    """Session 38: ``AgentPredictions`` took (N, T) yaws with (N, M, T, 2) means (and any other field
    shape) and the value failed only when it was scored; it is refused at construction now."""
    from irpred import AgentPredictions

    kw = good()
    fields = dict(means=kw["agent_means"], covs=kw["agent_covs"], sizes=kw["agent_sizes"],
                  types=kw["agent_types"], mode_probs=kw["mode_probs"])
    if field == "means":
        fields["types"] = ["car", "car"]
    with pytest.raises(ShapeError, match=rf"^{field}: expected shape {words}$") as info:
        AgentPredictions(**{**fields, field: value})
    assert (info.value.arg, tuple(info.value.index)) == (field, ())
    # the one-mode layout keeps working, and consistent fields are accepted
    one = AgentPredictions(means=kw["agent_means"][:, 0], covs=kw["agent_covs"][:, 0], sizes=kw["agent_sizes"],
                           types=kw["agent_types"], yaws=np.zeros((N, T)), speeds=np.ones((N, T)))
    assert one.yaws is not None and one.yaws.shape == (N, 1, T)
    agents = AgentPredictions(**fields, yaws=np.zeros((N, M, T)), speeds=np.ones((N, M, T)), masses=[1500.0, 80.0])
    assert score_candidates(kw["ego_states"], agents).cost.shape == (C,)


def test_session_38_agent_keyword_type_errors_carry_arg_index_and_rule() -> None:
    """Session 38: the two RiskTypeErrors of the agents' keyword form (an AgentPredictions given with
    agent keywords, or missing keywords) had no ``arg`` / ``index`` / ``rule``, unlike every other."""
    from irpred import AgentPredictions

    kw = good()
    agents = AgentPredictions(means=kw["agent_means"], covs=kw["agent_covs"], sizes=kw["agent_sizes"],
                              types=kw["agent_types"])
    with pytest.raises(RiskTypeError, match="^mode_probs: given together with an AgentPredictions") as info:
        score_candidates(kw["ego_states"], agents, mode_probs=kw["mode_probs"])
    assert (info.value.arg, info.value.index) == ("mode_probs", ())
    assert "already holds the agents" in info.value.rule
    with pytest.raises(RiskTypeError, match="^agent_sizes, agent_types: required") as info:
        collision_probability(kw["ego_states"], kw["agent_means"], kw["agent_covs"])
    assert (info.value.arg, info.value.index) == ("agent_sizes, agent_types", ())
    assert info.value.rule.startswith("required with agent_means given as arrays")


@pytest.mark.parametrize("key, value, words", [
    ("agent_covs", np.zeros((N, T + 1, 2, 2)), r"\(N, T, 2, 2\) with N = 2, T = 10, got \[2, 11, 2, 2\]"),
    ("agent_yaws", np.zeros((N, T + 1)), r"\(N, T\) with N = 2, T = 10, got \[2, 11\]"),
    ("agent_speeds", np.zeros((N + 1, T)), r"\(N, T\) with N = 2, T = 10, got \[3, 10\]"),
    ("agent_means", np.zeros((N, T + 1, 2)), r"\(N, T, 2\) with T = 10, got \[2, 11, 2\]"),
])
def test_session_39_one_mode_shape_errors_show_the_shape_passed(key: str, value: Any, words: str) -> None:
    """Session 39: with the one-mode layout ((N, T, 2) means) the shape errors of the arrays given in that
    layout showed the core's (N, 1, T, ...) view ("expected shape (N, M, T) ..., got [2, 1, 11]"), not
    the shape the caller passed; the rule is the layout's own now, in the keyword form of both scorers
    and in AgentPredictions."""
    from irpred import AgentPredictions

    kw = good()
    one_mode = dict(kw, agent_means=np.ascontiguousarray(kw["agent_means"][:, 0]),
                    agent_covs=np.ascontiguousarray(kw["agent_covs"][:, 0]), mode_probs=None)
    bad = dict(one_mode, **{key: value})
    if key == "agent_means":  # T + 1 steps of means and covariances against the ego's T
        bad["agent_covs"] = np.concatenate([one_mode["agent_covs"], one_mode["agent_covs"][:, :1]], 1)
    for fn in (score_candidates, collision_probability):
        with pytest.raises(ShapeError, match=rf"^{key}: expected shape {words}$") as info:
            fn(**bad)
        assert (info.value.arg, tuple(info.value.index)) == (key, ())
        assert info.value.rule.startswith("shape (N, T")
    if key != "agent_means":  # T against the ego's is the scorers' check
        fields = {k.removeprefix("agent_"): v for k, v in bad.items() if k != "ego_states"}
        with pytest.raises(ShapeError, match=rf"^{key.removeprefix('agent_')}: expected shape {words}$"):
            AgentPredictions(**fields)
    # arrays given with their M axis keep the (N, M, T, ...) wording
    with pytest.raises(ShapeError, match=r"^agent_yaws: expected shape \(N, M, T\) with N = 2, M = 1, T = 10, "
                                         r"got \[2, 1, 11\]$"):
        score_candidates(**dict(one_mode, agent_yaws=np.zeros((N, 1, T + 1))))
    with pytest.raises(ShapeError, match=r"^means: expected shape \(N, M, T, 2\) \(or \(N, T, 2\) for one "
                                         r"mode\), got \[2, 10, 3\]$"):
        AgentPredictions(means=np.zeros((N, T, 3)), covs=one_mode["agent_covs"], sizes=kw["agent_sizes"],
                         types=kw["agent_types"])


def test_session_39_core_messages_print_extreme_floats_compactly() -> None:
    """Session 39: the core's range checks wrote 1e300 out with 301 digits (and -1e-300 with 300
    decimals), unlike the covariance check's exponent form; every float of a core message is written
    in one compact form now (exponent form at |v| >= 1e16 or below 1e-4, else as before)."""
    from irpred import _riskcore

    kw = good()
    cases = [
        (dict(agent_sizes=np.array([[-1e300, 1.8], [0.6, 0.6]])), r"agent_sizes\[0, 0\]: agent length must be > 0 "
                                                                   r"\(got -1e300\)"),
        (dict(agent_masses=np.array([-1e-300, 80.0])), r"agent_masses\[0\]: mass must be > 0 \(got -1e-300\)"),
        (dict(mode_probs=np.array([[1e300, 0.3], [0.5, 0.5]])), r"mode_probs\[0, 0\]: probability must be in \[0, "
                                                                 r"1\] \(got 1e300\)"),
        (dict(dt=-1e300), r"dt: must be > 0 \(got -1e300\)"),
        (dict(mode_probs=np.array([[0.7, 0.3], [0.5, 0.6]])), r"mode_probs\[1\]: each row must sum to 1 within "
                                                               r"1e-6 \(got 1\.1\)"),
        (dict(config={"w_risk": -1e300}), r"config\.w_risk: must be finite and >= 0 \(got -1e300\)"),
        (dict(config={"gate_probability": 0.5}), r"config\.gate_probability: must be < 1e-3 .*\(got 0\.5\)"),
    ]
    for change, message in cases:
        with pytest.raises(RiskInputError, match=rf"^{message}$"):
            score_candidates(**dict(kw, **change))
    covs = kw["agent_covs"].copy()
    covs[0, 0, 0] = [[-2e300, 0.0], [0.0, 1.0]]
    with pytest.raises(CovarianceError, match=r"\(negative variance on the diagonal \(-2e300, 1\)\)$"):
        score_candidates(**dict(kw, agent_covs=covs))
    s = np.arange(40) * 0.5
    z = np.zeros(40)
    with pytest.raises(ValueError, match=r"^blend: must be a positive finite distance of at least "
                                         r"2\.2250738585072014e-308 m, got 1e-320$"):
        _riskcore.frenet_build(s, s, z, z, z, np.array([5.0]), np.array([0.0]), np.array([2.0]), s0=0.0, d0=0.0,
                               speed=5.0, acceleration=0.0, slope=0.0, blend=1e-320, steps=10, dt=0.1, substeps=4)
    with pytest.raises(ValueError, match=r"^end_speed: must be >= 0 \(element 0 is -1e200\)$"):
        _riskcore.frenet_build(s, s, z, z, z, np.array([-1e200]), np.array([0.0]), np.array([2.0]), s0=0.0, d0=0.0,
                               speed=5.0, acceleration=0.0, slope=0.0, blend=5.0, steps=10, dt=0.1, substeps=4)


@pytest.mark.parametrize("means", [np.zeros((T, 2)), np.zeros(T * 2), np.float64(1.0), np.zeros((1, 1, 1, T, 2))])
def test_session_39_misshapen_means_are_blamed_on_the_means_not_the_types(means: Any) -> None:
    """Session 39: N was read from the means before their shape was checked, so the (T, 2) means of one
    agent given without its N axis were refused as ``agent_types: expected 10 entries (one per agent),
    got 1`` (flat or 0-d means likewise), in the keyword form and in ``AgentPredictions``."""
    from irpred import AgentPredictions

    kw = good()
    one = dict(agent_covs=kw["agent_covs"][:1, 0], agent_sizes=kw["agent_sizes"][:1], agent_types=["car"])
    words = r"expected shape \(N, M, T, 2\) \(or \(N, T, 2\) for one mode\), got \["
    for fn in (score_candidates, collision_probability):
        with pytest.raises(ShapeError, match=rf"^agent_means: {words}") as info:
            fn(kw["ego_states"], means, **one)
        assert (info.value.arg, tuple(info.value.index)) == ("agent_means", ())
    with pytest.raises(ShapeError, match=rf"^means: {words}") as info:
        AgentPredictions(means=means, covs=one["agent_covs"], sizes=one["agent_sizes"], types=["car"])
    assert info.value.arg == "means"


def test_session_39_torch_tensors_and_masked_arrays() -> None:
    """Session 39: a torch tensor that requires grad escaped as torch's own RuntimeError (naming no
    argument), a tensor of integer type codes was refused item by item (``got tensor(0)``), and a masked
    array's masked entries were scored as data."""
    torch = pytest.importorskip("torch")
    kw = good()
    ref = call()
    means = torch.tensor(kw["agent_means"], requires_grad=True)
    with pytest.raises(RiskTypeError, match=r"^agent_means: cannot be converted to a float array \(.*detach") as info:
        call(agent_means=means)
    assert (info.value.arg, tuple(info.value.index)) == ("agent_means", ())
    got = call(agent_types=torch.tensor([0, 6]))  # car, pedestrian: the codes of good()'s names
    assert np.array_equal(got.cost, ref.cost) and np.array_equal(got.ego_risk, ref.ego_risk)
    with pytest.raises(RiskTypeError, match=r"^agent_types\[0\]: expected a type name or int code"):
        call(agent_types=torch.tensor([0.0, 6.0]))
    sizes = np.ma.masked_array(kw["agent_sizes"], mask=[[False, False], [True, False]])
    with pytest.raises(RiskTypeError, match=r"^agent_sizes: a masked array with masked entries") as info:
        call(agent_sizes=sizes)
    assert info.value.arg == "agent_sizes"
    unmasked = call(agent_sizes=np.ma.masked_array(kw["agent_sizes"]))  # nothing masked: its values
    assert np.array_equal(unmasked.cost, ref.cost)


@pytest.mark.parametrize("polyline", [np.zeros(4), np.zeros((2, 2, 2)), np.float64(1.0)])
def test_session_39_a_polyline_of_the_wrong_rank_is_named(polyline: Any) -> None:
    """Session 39: a road-boundary polyline that was not 2-D was refused as ``road_boundary: expected
    shape (K, 2) per polyline, got [4]``, naming no polyline (a 2-D one of the wrong width was named by
    the core: ``for polyline 1``)."""
    boundary = [np.array([[0.0, -5.0], [20.0, -5.0]]), polyline]
    with pytest.raises(ShapeError, match=r"^road_boundary: expected shape \(K, 2\) for polyline 1, got \[") as info:
        call(road_boundary=boundary)
    assert (info.value.arg, tuple(info.value.index)) == ("road_boundary", ())
    with pytest.raises(ShapeError, match=r"for polyline 0, got \[2\]$"):
        call(road_boundary=[[0.0, -5.0], [20.0, -5.0]])  # one polyline as bare nested lists: two 1-D "polylines"
