"""Regression tests of issue 11 on the scoring path: each test is named after the failure it pins."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

import irpred
from irpred import risk
from irpred.demo.scenes import junction_scene
from irpred.risk import RangeError, collision_probability, score_candidates

VALID = 10
KINEMATICS = 0


def _straight_scene(c: int = 3, t: int = 20) -> dict[str, object]:
    ts = (np.arange(t) + 1) * 0.1
    ego = np.zeros((c, t, 4))
    ego[..., 0] = 8.0 * ts
    ego[..., 3] = 8.0
    means = np.zeros((1, 1, t, 2))
    means[0, 0, :, 0] = 60.0
    means[0, 0, :, 1] = 20.0
    covs = np.zeros((1, 1, t, 2, 2))
    covs[..., 0, 0] = covs[..., 1, 1] = 0.5
    return dict(ego_states=ego, agent_means=means, agent_covs=covs, agent_sizes=np.array([[4.5, 1.8]]),
                agent_types=["car"])


# ----------------------------------------------------------------------- row 10: validity kinematics


def test_candidate_that_jumps_500_m_in_one_step_is_not_valid() -> None:
    scene = _straight_scene()
    assert (score_candidates(**scene).validity == VALID).all()
    ego = scene["ego_states"].copy()  # type: ignore[union-attr]
    ego[1, 10:, 0] += 500.0  # the speed column still says 8 m/s
    scores = score_candidates(**{**scene, "ego_states": ego})
    assert scores.validity[1] == KINEMATICS
    assert scores.validity[0] == VALID and scores.validity[2] == VALID


def test_negative_speed_column_is_not_valid() -> None:
    scene = _straight_scene()
    ego = scene["ego_states"].copy()  # type: ignore[union-attr]
    ego[2, :, 3] = -8.0
    scores = score_candidates(**{**scene, "ego_states": ego})
    assert scores.validity[2] == KINEMATICS and scores.validity[0] == VALID


# ----------------------------------------------------------------------- row 11: float32 at UTM scale


def _shifted(scene: dict[str, object], offset: np.ndarray, dtype: type) -> dict[str, object]:
    out = dict(scene)
    ego = np.array(scene["ego_states"], dtype=np.float64)
    ego[..., :2] += offset
    out["ego_states"] = ego.astype(dtype)
    out["agent_means"] = (np.asarray(scene["agent_means"]) + offset).astype(dtype)
    out["agent_covs"] = np.asarray(scene["agent_covs"]).astype(dtype)
    out["road_boundary"] = [(np.asarray(b) + offset).astype(dtype) for b in scene["road_boundary"]]  # type: ignore[attr-defined]
    out["reference_path"] = (np.asarray(scene["reference_path"]) + offset).astype(dtype)
    return out


def test_utm_scale_float32_scene_warns_instead_of_changing_the_costs_silently() -> None:
    PrecisionWarning = risk.PrecisionWarning  # noqa: N806 (a class)
    scene = junction_scene().score_kwargs()
    utm = np.array([5.7e6, 4.1e5])  # northing-scale coordinates
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrecisionWarning)
        local32 = score_candidates(**_shifted(scene, np.zeros(2), np.float32))  # local frame: no warning
        far64 = score_candidates(**_shifted(scene, utm, np.float64))  # float64: no warning
    with pytest.warns(PrecisionWarning, match=r"ego_states, agent_means, .*: float32 positions .* "
                      r"pass float64 arrays or positions in a local frame"):
        far32 = score_candidates(**_shifted(scene, utm, np.float32))
    # the warning is about something real: the float32 copy of the far scene scores differently
    base = score_candidates(**scene)
    far_change = np.max(np.abs(far32.cost - far64.cost) / np.abs(far64.cost))
    local_change = np.max(np.abs(local32.cost - base.cost) / np.abs(base.cost))
    assert far_change > 10 * local_change, (far_change, local_change)
    with warnings.catch_warnings():  # strict mode is the warnings filter
        warnings.simplefilter("error", PrecisionWarning)
        with pytest.raises(PrecisionWarning):
            collision_probability(**{k: v for k, v in _shifted(scene, utm, np.float32).items()
                                     if k not in ("road_boundary", "reference_path")})


# ----------------------------------------------------------------------- row 14: threads, Ctrl-C


def test_num_threads_1000_is_refused_with_the_stated_maximum() -> None:
    MAX_NUM_THREADS = risk.MAX_NUM_THREADS  # noqa: N806
    scene = _straight_scene()
    with pytest.raises(RangeError, match=rf"num_threads: must be <= {MAX_NUM_THREADS} \(got 1000\)"):
        score_candidates(**scene, num_threads=1000)
    with pytest.raises(RangeError, match=rf"num_threads: must be <= {MAX_NUM_THREADS}"):
        collision_probability(**scene, num_threads=1000)
    assert score_candidates(**scene, num_threads=MAX_NUM_THREADS).validity.shape == (3,)


def test_irpred_num_threads_1000_in_the_environment_is_refused() -> None:
    MAX_NUM_THREADS = risk.MAX_NUM_THREADS  # noqa: N806
    code = textwrap.dedent("""
        import numpy as np, irpred
        from SCENE import scene
        try:
            irpred.score_candidates(**scene())
        except irpred.RangeError as exc:
            print("refused:", exc)
    """)
    helper = Path(__file__).with_name("_hardening_scene.py")
    env = {**os.environ, "IRPRED_NUM_THREADS": "1000",
           "PYTHONPATH": os.pathsep.join([str(Path(irpred.__file__).parents[1]), str(helper.parent)])}
    out = subprocess.run([sys.executable, "-c", code.replace("SCENE", helper.stem)], capture_output=True,
                         text=True, env=env, timeout=60)
    assert f"refused: num_threads: IRPRED_NUM_THREADS must be <= {MAX_NUM_THREADS} (got 1000)" in out.stdout, \
        out.stdout + out.stderr


def _run_scene_script(code: str) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter with ``SCENE`` naming the hardening scene module."""
    helper = Path(__file__).with_name("_hardening_scene.py")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(irpred.__file__).parents[1]), str(helper.parent)])}
    return subprocess.run([sys.executable, "-c", code.replace("SCENE", helper.stem)], capture_output=True, text=True,
                          env=env, timeout=300)


def test_ctrl_c_delivered_to_the_worker_thread_still_interrupts() -> None:
    """Regression (a CI flake under load): Ctrl-C is process-directed and the kernel may hand it to the
    core's worker thread; the main thread, blocked in one join, then never ran the handler."""
    code = textwrap.dedent("""
        import signal, threading, time
        import irpred
        from SCENE import long_scene_here
        # a shell starts background jobs with SIGINT ignored, and Python keeps an inherited SIG_IGN: the
        # test is about our handling of Ctrl-C, so it starts from the default handler a terminal gives
        signal.signal(signal.SIGINT, signal.default_int_handler)
        kwargs, _ = long_scene_here()

        def to_worker():
            for _ in range(200):
                worker = [t for t in threading.enumerate() if t.name == "irpred-riskcore-call"]
                if worker:
                    signal.pthread_kill(worker[0].ident, signal.SIGINT)
                    return
                time.sleep(0.01)

        start = time.perf_counter()
        irpred.score_candidates(**kwargs, num_threads=1)
        print("full", time.perf_counter() - start)
        start = time.perf_counter()
        threading.Timer(0.3, to_worker).start()
        try:
            irpred.score_candidates(**kwargs, num_threads=1)
            print("not interrupted", time.perf_counter() - start)
        except KeyboardInterrupt:
            print("interrupted after", time.perf_counter() - start, flush=True)
    """)
    out = _run_scene_script(code)
    assert "interrupted after" in out.stdout, out.stdout + out.stderr
    full = float(out.stdout.split("full")[1].split()[0])
    after = float(out.stdout.split("interrupted after")[1].split()[0])
    assert after < 0.6 * full, out.stdout  # at once, not when the call ends (before the fix: after ~ full)


def test_ctrl_c_during_a_long_call_interrupts_at_once() -> None:
    code = textwrap.dedent("""
        import os, signal, threading, time
        import irpred
        from SCENE import long_scene_here
        # a shell starts background jobs with SIGINT ignored, and Python keeps an inherited SIG_IGN: the
        # test is about our handling of Ctrl-C, so it starts from the default handler a terminal gives
        signal.signal(signal.SIGINT, signal.default_int_handler)
        kwargs, estimate = long_scene_here()
        print("estimate", estimate)
        start = time.perf_counter()
        threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            irpred.score_candidates(**kwargs, num_threads=1)
            print("not interrupted", time.perf_counter() - start)
        except KeyboardInterrupt:
            print("interrupted after", time.perf_counter() - start, flush=True)
    """)
    out = _run_scene_script(code)
    assert "interrupted after" in out.stdout, out.stdout + out.stderr
    estimate = float(out.stdout.split("estimate")[1].split()[0])
    waited = float(out.stdout.split("interrupted after")[1].split()[0])
    assert estimate > 1.0, f"the long call takes only {estimate:.2f} s here: long_scene_here did not grow it"
    # the signal comes at 0.3 s, long before the call would end
    assert waited < 0.3 + 0.25 * estimate, (waited, estimate)


# ----------------------------------------------------------------------- row 18: explain


def test_explain_names_the_agent_and_the_time_not_an_index_and_a_step() -> None:
    scene = junction_scene()
    scores = score_candidates(**scene.score_kwargs(), agent_names=scene.agent_names)
    info = scores.explain(scores.best)
    j, step = info["critical_agent"], info["critical_step"]
    assert info["critical_agent_name"] == scene.agent_names[j]
    assert info["critical_time_s"] == pytest.approx((step + 1) * scene.dt)
    unnamed = score_candidates(**scene.score_kwargs()).explain(scores.best)
    assert unnamed["critical_agent_name"] == f"agent {j}"
    with pytest.raises(irpred.ShapeError, match="agent_names: expected 8 entries"):
        score_candidates(**scene.score_kwargs(), agent_names=["a"])


def test_explain_takes_only_an_integer_index() -> None:
    # Regression (session 31): explain(1.5) and explain(True) were read as candidate 1 (int()).
    scores = score_candidates(**junction_scene().score_kwargs())
    assert scores.explain(np.int64(3))["candidate"] == 3
    for bad in (1.5, True, "2", None):
        with pytest.raises(irpred.RiskTypeError, match="candidate: expected an integer index"):
            scores.explain(bad)  # type: ignore[arg-type]
    for bad in (-1, scores.n_candidates):
        with pytest.raises(irpred.RangeError, match=rf"candidate: must be in \[0, {scores.n_candidates}\)"):
            scores.explain(bad)
