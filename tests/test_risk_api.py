"""The Python API of the risk core: results on hand-worked scenes, conventions, config, threads."""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np
import pytest

import irpred
from irpred import RiskConfig, score_candidates
from irpred.risk import ConfigError, collision_probability


def sigmoid(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-z))


def straight_ego(c: int = 1, t: int = 20, speed: float = 10.0, y: float = 0.0, dt: float = 0.1) -> np.ndarray:
    ts = (np.arange(t) + 1) * dt
    ego = np.zeros((c, t, 4))
    ego[..., 0] = speed * ts
    ego[..., 1] = y
    ego[..., 3] = speed
    return ego


def one_agent(xy: tuple[float, float], t: int = 20, var: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    means = np.zeros((1, 1, t, 2))
    means[..., 0], means[..., 1] = xy
    covs = np.zeros((1, 1, t, 2, 2))
    covs[..., 0, 0] = covs[..., 1, 1] = var
    return means, covs


def test_exports_and_agent_types() -> None:
    assert irpred.AGENT_TYPES == ("car", "van", "truck", "bus", "motorcycle", "cyclist", "pedestrian", "unknown")
    assert "lr4s" in irpred.HARM_MODELS


def test_no_agents_no_boundary_is_free_and_valid() -> None:
    ego = straight_ego(c=3)
    s = score_candidates(ego, np.zeros((0, 1, 20, 2)), np.zeros((0, 1, 20, 2, 2)), np.zeros((0, 2)), [])
    assert s.ego_risk.shape == (3, 0)
    np.testing.assert_array_equal(s.cost, 0.0)
    np.testing.assert_array_equal(s.safety, 0.0)
    np.testing.assert_array_equal(s.validity, 10)
    assert s.best == 0


def test_no_agents_boundary_hit_costs_boundary_harm() -> None:
    """n = 0: c_s = R_b, and the responsiveness sees H_b (the reference returns 0 here: defect 9)."""
    ego = straight_ego(c=2, speed=10.0)
    ego[1, :, 1] = 0.0
    ego[0, :, 1] = 5.0  # candidate 0 drives along a wall at y = 5.5 with its 1.8 m wide box: it touches
    wall = np.array([[-10.0, 5.5], [100.0, 5.5]])
    s = score_candidates(ego, np.zeros((0, 1, 20, 2)), np.zeros((0, 1, 20, 2, 2)), np.zeros((0, 2)), [],
                         road_boundary=[wall])
    h_b = sigmoid(-4.591 + 0.185 * 10.0)
    assert s.boundary_harm[0] == pytest.approx(h_b, rel=1e-12)
    assert s.boundary_step[0] == 0
    assert s.safety[0] == pytest.approx(h_b, rel=1e-12)
    assert s.responsiveness[0] == pytest.approx(h_b**10, rel=1e-9)
    assert s.validity[0] == 2 and s.validity[1] == 10
    assert s.boundary_harm[1] == 0.0 and s.boundary_step[1] == -1
    assert s.best == 1


def test_head_on_overlap_is_likely_and_distant_agent_is_not() -> None:
    ego = straight_ego(c=1, speed=0.0)
    ego[..., 0] = 0.0
    near_m, near_c = one_agent((0.0, 0.0), var=0.01)
    far_m, far_c = one_agent((200.0, 0.0), var=0.01)
    means = np.concatenate([near_m, far_m])
    covs = np.concatenate([near_c, far_c])
    p = collision_probability(ego, means, covs, [[2.0, 1.0], [4.5, 1.8]], ["car", "car"])
    assert p.shape == (1, 2, 1, 20)
    assert np.all(p[0, 0] > 0.9)
    # a 4.5 m car on the same spot: its front and rear points sit on the ego's front and rear edges
    # (P = 1/2 each), so the mean of the three points is (1 + 1/2 + 1/2) / 3
    p_same = collision_probability(ego, near_m, near_c, [[4.5, 1.8]], ["car"])
    np.testing.assert_allclose(p_same, 2.0 / 3.0, atol=1e-9)
    np.testing.assert_array_equal(p[0, 1], 0.0)


def test_single_mode_shapes_are_accepted() -> None:
    ego = straight_ego(c=2)
    m, c = one_agent((20.0, 1.0))
    full = score_candidates(ego, m, c, [[4.5, 1.8]], ["car"])
    short = score_candidates(ego, m[:, 0], c[:, 0], [[4.5, 1.8]], ["car"])
    np.testing.assert_array_equal(full.cost, short.cost)
    np.testing.assert_array_equal(full.ego_risk, short.ego_risk)


def test_float32_and_strided_inputs_match_float64() -> None:
    rng = np.random.default_rng(0)
    ego = straight_ego(c=6)
    ego[..., 1] += rng.normal(0, 0.5, size=(6, 1))
    m, c = one_agent((12.0, 0.5), var=0.5)
    ref = score_candidates(ego, m, c, [[4.5, 1.8]], ["car"])
    f32 = score_candidates(ego.astype(np.float32), m.astype(np.float32), c.astype(np.float32),
                           np.array([[4.5, 1.8]], np.float32), ["car"])
    np.testing.assert_allclose(f32.cost, ref.cost, rtol=1e-5, atol=1e-12)
    # a strided view (every other candidate of a bigger array) gives exactly the rows it views
    big = np.repeat(ego, 2, axis=0)
    strided = score_candidates(big[::2], m, c, [[4.5, 1.8]], ["car"])
    np.testing.assert_array_equal(strided.cost, ref.cost)
    # Fortran-ordered covariances
    fc = np.asfortranarray(c)
    np.testing.assert_array_equal(score_candidates(ego, m, fc, [[4.5, 1.8]], ["car"]).cost, ref.cost)


def test_inputs_are_never_modified() -> None:
    ego = straight_ego(c=4)
    m, c = one_agent((15.0, 0.0))
    c[0, 0, 3] = 0.0  # an exactly-zero covariance is replaced inside the core, not in the caller's array
    copies = [a.copy() for a in (ego, m, c)]
    score_candidates(ego, m, c, [[4.5, 1.8]], ["car"])
    for before, after in zip(copies, (ego, m, c)):
        np.testing.assert_array_equal(before, after)


def test_type_names_and_codes_are_equivalent() -> None:
    ego = straight_ego(c=2)
    m, c = one_agent((10.0, 0.0))
    by_name = score_candidates(ego, m, c, [[0.6, 0.6]], ["pedestrian"])
    by_code = score_candidates(ego, m, c, [[0.6, 0.6]], [irpred.AGENT_TYPES.index("pedestrian")])
    np.testing.assert_array_equal(by_name.cost, by_code.cost)


def test_unprotected_agent_harm_uses_the_vulnerable_model() -> None:
    """A stationary pedestrian overlapped by an ego at 10 m/s: H_obs from sigmoid(-3.164 + 0.288 dv)."""
    t = 5
    ego = np.zeros((1, t, 4))
    ego[..., 3] = 10.0  # at the origin, heading +x, 10 m/s (position held: we test the harm formula)
    m, c = one_agent((0.0, 0.0), t=t, var=1e-4)
    speeds = np.zeros((1, 1, t))
    yaws = np.zeros((1, 1, t))
    s = score_candidates(ego, m, c, [[0.6, 0.6]], ["pedestrian"], agent_speeds=speeds, agent_yaws=yaws)
    m_ego = irpred.risk._riskcore.agent_mass("car", 4.5, 1.8)
    dv_ped = m_ego / (m_ego + 75.0) * 10.0
    dv_ego = 75.0 / (m_ego + 75.0) * 10.0
    h_obs = sigmoid(-3.164 + 0.288 * dv_ped)
    h_ego = sigmoid(-4.591 + 0.185 * dv_ego)
    assert s.max_harm[0, 0] == pytest.approx(h_obs, rel=1e-9)
    p = s.max_prob[0, 0]
    assert p > 0.99
    assert s.agent_risk[0, 0] == pytest.approx(h_obs * p, rel=1e-9)
    assert s.ego_risk[0, 0] == pytest.approx(h_ego * p, rel=1e-9)
    # safety (Bayes) with n = 1: (R_ego + R_obs) / 2
    assert s.safety[0] == pytest.approx((s.ego_risk[0, 0] + s.agent_risk[0, 0]) / 2, rel=1e-12)
    # care over the ordered pairs of the 2 participants, divided by n = 1
    assert s.care[0] == pytest.approx(2 * abs(s.ego_risk[0, 0] - s.agent_risk[0, 0]), rel=1e-12)
    assert s.responsiveness[0] == pytest.approx(max(h_obs, h_ego) ** 10, rel=1e-9)
    cfg = RiskConfig()
    expected = cfg.w_safety * s.safety[0] + cfg.w_care * s.care[0] + cfg.w_responsiveness * s.responsiveness[0]
    assert s.risk_loss[0] == pytest.approx(expected, rel=1e-12)


def test_thread_count_does_not_change_a_single_bit() -> None:
    from irpred.demo.scenes import junction_scene

    kw = junction_scene().score_kwargs()
    results = [score_candidates(**kw, num_threads=n) for n in (1, 2, 4)]
    for r in results[1:]:
        for f in dataclasses.fields(r):
            np.testing.assert_array_equal(getattr(r, f.name), getattr(results[0], f.name))


def test_env_var_sets_the_default_pool_size(monkeypatch: pytest.MonkeyPatch) -> None:
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-c", "import irpred._riskcore as r; print(r.default_num_threads())"],
        env={**__import__("os").environ, "IRPRED_NUM_THREADS": "3"},
        capture_output=True, text=True, check=True,
    )
    assert out.stdout.strip() == "3"


def test_gil_is_released_while_the_core_runs() -> None:
    """A Python thread keeps running while the core scores a large batch."""
    from irpred.demo.scenes import frenet_candidates, junction_scene

    scene = junction_scene(steps=50)
    ego, _ = frenet_candidates((0.0, -1.75), 8.0, np.linspace(0, 14, 64), np.linspace(-2.8, 2.8, 64), steps=50, dt=0.1)
    kw = scene.score_kwargs()
    kw["ego_states"] = np.concatenate([ego] * 4)  # 16k candidates: long enough to observe
    ticks: list[float] = []
    done = threading.Event()

    def ticker() -> None:
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=ticker)
    th.start()
    time.sleep(0.01)
    t0 = time.perf_counter()
    score_candidates(**kw, num_threads=1)
    t1 = time.perf_counter()
    done.set()
    th.join()
    during = [t for t in ticks if t0 < t < t1]
    assert t1 - t0 > 0.02, "workload too small to observe"
    assert len(during) >= 3


def test_risk_config_defaults_come_from_the_core() -> None:
    core = irpred.risk._riskcore.default_config()
    fields = {f.name for f in dataclasses.fields(RiskConfig)}
    assert fields == set(core)
    cfg = RiskConfig()
    for k, v in core.items():
        assert getattr(cfg, k) == v
    assert cfg.w_safety == 33.3 and cfg.responsiveness_exponent == 10 and cfg.harm_model == "lr4s"


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("w_safety", -1.0, "config.w_safety"),
        ("gate_probability", 0.5, "config.gate_probability"),
        ("harm_model", "nonsense", "config.harm_model"),
        ("probability_mode", "fast", "config.probability_mode"),
        ("zero_cov_fallback", float("nan"), "config.zero_cov_fallback"),
        ("responsiveness_exponent", True, "config.responsiveness_exponent"),
    ],
)
def test_risk_config_is_validated_on_construction(field: str, value: object, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        RiskConfig(**{field: value})


def test_risk_config_is_frozen_and_from_dict_rejects_unknown_keys() -> None:
    cfg = RiskConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.w_care = 1.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match="w_cares"):
        RiskConfig.from_dict({"w_cares": 1.0})
    assert RiskConfig.from_dict({"harm_model": "gidas"}).harm_model == "gidas"


def test_every_harm_model_runs_and_changes_harm() -> None:
    ego = straight_ego(c=1, speed=12.0)
    m, c = one_agent((10.0, 0.0), var=0.5)
    harms = {}
    for name in irpred.HARM_MODELS:
        s = score_candidates(ego, m, c, [[4.5, 1.8]], ["car"], config=RiskConfig(harm_model=name))
        assert np.all(np.isfinite(s.cost))
        harms[name] = float(s.max_harm[0, 0])
    assert len(set(harms.values())) > 1


def test_ranking_puts_best_first() -> None:
    from irpred.demo.scenes import junction_scene

    s = score_candidates(**junction_scene().score_kwargs())
    order = s.ranking()
    assert order[0] == s.best
    assert s.validity[order[0]] == s.validity.max()
    info = s.explain(s.best)
    assert info["candidate"] == s.best


def test_instruction_sets_name_the_build_and_every_level_gives_the_same_scores() -> None:
    """``instruction_sets`` reports the level in use; ``IRPRED_ISA`` caps it (read once per process, so
    each level runs in its own interpreter) and every level returns the same bits."""
    import os
    import subprocess
    import sys

    info = irpred.risk.instruction_sets()
    assert info["available"][0] == "baseline"
    assert set(info["available"]) <= {"baseline", "avx2", "avx512-auto", "avx512"}
    # the adaptive AVX-512 level where the CPU has AVX-512, else the best one below it
    default = next(level for level in ("avx512-auto", "avx2", "baseline") if level in info["available"])
    if "IRPRED_ISA" not in os.environ:
        assert info["used"] == default
    script = (
        "import numpy as np, irpred\n"
        "rng = np.random.default_rng(3)\n"
        "c, n, m, t = 19, 3, 2, 20\n"
        "ego = np.zeros((c, t, 4)); ego[..., 0] = np.linspace(0, 20, t); ego[..., 1] = np.linspace(-2, 2, c)[:, None]\n"
        "ego[..., 3] = 10.0\n"
        "means = rng.uniform(-5, 25, (n, m, t, 2)); covs = np.zeros((n, m, t, 2, 2))\n"
        "covs[..., 0, 0] = 1.5; covs[..., 1, 1] = 0.8; covs[..., 0, 1] = covs[..., 1, 0] = 0.3\n"
        "s = irpred.score_candidates(ego, means, covs, np.tile([4.5, 1.9], (n, 1)), ['car'] * n, dt=0.1)\n"
        "print(irpred.risk.instruction_sets()['used'], np.asarray(s.cost).tobytes().hex(),"
        " np.asarray(s.max_prob).tobytes().hex())\n"
    )
    outputs = {}
    for level in info["available"]:
        env = {**os.environ, "IRPRED_ISA": level}
        done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
        used, *bits = done.stdout.split()
        assert used == level
        outputs[level] = bits
    assert len({tuple(b) for b in outputs.values()}) == 1, "the levels disagree"


def test_only_best_scores_the_candidates_that_can_win_and_chooses_the_same_one() -> None:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import record_planning

    for path in sorted(record_planning.FIXTURES.glob("*.npz")):
        kw = record_planning.load(path)
        full = irpred.score_candidates(**kw, num_threads=2)
        fast = irpred.score_candidates(**kw, num_threads=1, only_best=True)
        assert fast.best == full.best and full.scored is None and full.n_scored == full.n_candidates
        s = fast.scored
        assert s is not None and s[fast.best]
        if path.name.startswith("select_"):  # picked for the opposite: the risks leave most to score
            assert fast.n_scored > full.n_candidates // 2
        else:
            assert fast.n_scored < full.n_candidates // 10
        for name in ("cost", "risk_loss", "safety", "care", "responsiveness", "boundary_harm"):
            np.testing.assert_array_equal(getattr(fast, name)[s], getattr(full, name)[s], err_msg=name)
        for name in ("ego_risk", "agent_risk", "max_prob", "max_harm", "max_risk_step"):
            np.testing.assert_array_equal(getattr(fast, name)[s], getattr(full, name)[s], err_msg=name)
        assert np.isnan(fast.cost[~s]).all() and np.isnan(fast.max_prob[~s]).all()
        assert (fast.validity[~s] == irpred.Validity.NOT_SCORED).all()
        np.testing.assert_array_equal(fast.boundary_step[s], full.boundary_step[s])
        assert (fast.boundary_step[~s] == -1).all() and np.isnan(fast.boundary_harm[~s]).all()
        assert fast.ranking()[0] == fast.best
        assert fast.explain(fast.best)["cost"] == full.cost[full.best]
        with pytest.raises(irpred.RangeError, match="not scored"):
            fast.explain(int(np.flatnonzero(~s)[0]))
    with pytest.raises(irpred.RiskTypeError, match="only_best"):
        irpred.score_candidates(**kw, only_best="yes")  # type: ignore[arg-type]


def test_only_best_chooses_as_full_scoring_with_a_harm_floor() -> None:
    """The floor raises harms (exact in the bound, which covers P only): the pruned scoring still finds
    full scoring's best, with the same costs for what it scores (merge-v0's and roundabout-v0's floor)."""
    import dataclasses
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benches"))
    import record_planning

    moved = 0
    for path in sorted(record_planning.FIXTURES.glob("*.npz")):
        kw = record_planning.load(path)
        plain = irpred.score_candidates(**kw, num_threads=2)
        kw["config"] = dataclasses.replace(kw["config"], harm_floor=0.05)
        full = irpred.score_candidates(**kw, num_threads=2)
        fast = irpred.score_candidates(**kw, num_threads=1, only_best=True)
        assert fast.best == full.best, path.name
        s = fast.scored
        assert s is not None and s[fast.best]
        np.testing.assert_array_equal(fast.cost[s], full.cost[s], err_msg=path.name)
        moved += int(not np.array_equal(plain.cost, full.cost))
    assert moved > 0, "the floor should move some fixture's costs"


def test_session_39_risk_config_from_dict_refuses_what_is_no_mapping() -> None:
    """Session 39: ``RiskConfig.from_dict(None)`` (an empty YAML section) raised a bare TypeError naming
    nothing, a list of (field, value) pairs was reported as a list of unknown fields, and a dict with keys
    of mixed types raised a TypeError from sorting the unknown ones."""
    from irpred.risk import RiskTypeError

    for bad in (None, [("w_risk", 1.0)], "w_risk"):
        with pytest.raises(RiskTypeError, match=r"^config: expected a dict of RiskConfig fields, got ") as info:
            RiskConfig.from_dict(bad)  # type: ignore[arg-type]
        assert (info.value.arg, info.value.index) == ("config", ())
    with pytest.raises(ConfigError, match=r"unknown field\(s\) \['w_cares', 1\]"):
        RiskConfig.from_dict({1: 2.0, "w_cares": 1.0, "w_risk": 2.0})  # type: ignore[dict-item]
    assert RiskConfig.from_dict({}) == RiskConfig()
