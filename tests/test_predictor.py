"""Predictor.from_checkpoint / .predict: world coordinates, safe loading, clear errors."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
import torch

import irpred
from irpred.data.config import SceneConfig
from irpred.model import ExperimentConfig, IRPred, ModelConfig
from irpred.predictor import MAX_CURVATURE, Predictor, ScenePrediction, feasible_yaw, reference_checkpoint_path
from irpred.scene import AGENT_TYPES, Scene, SceneError, SceneMeta, collate_scenes
from irpred.training.checkpoint import CheckpointError, save_checkpoint
from irpred.training.synthetic import SyntheticScenes

torch.set_num_threads(1)

SMALL = ModelConfig(num_modes=3, hidden_dim=16, num_heads=2, ff_dim=32, dropout=0.0, lstm_layers=1,
                    map_point_dims=(16,), category_dim=4, num_agent_layers=1, intention_dim=8, decoder_dim=16)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(3)
    cfg = ExperimentConfig(model=SMALL)
    return save_checkpoint(tmp_path_factory.mktemp("ck") / "model.safetensors", IRPred(SMALL).state_dict(), cfg)


def test_exported_from_package() -> None:
    assert irpred.Predictor is Predictor


def test_predict_returns_world_frame_modes(checkpoint: Path) -> None:
    pred = Predictor.from_checkpoint(checkpoint)
    data = SyntheticScenes(3, seed=2, num_agents=6, num_polylines=4, polyline_points=6)
    scenes = [data[i] for i in range(3)]
    out = pred.predict(scenes)
    assert len(out) == 3 and all(isinstance(o, ScenePrediction) for o in out)
    batch = collate_scenes(scenes)
    raw = pred.predict_batch(batch)
    means_av = raw.means().double()
    kappa = torch.tensor([MAX_CURVATURE[name] for name in AGENT_TYPES], dtype=torch.float64)[batch["agent_type"]]
    rel_yaw = feasible_yaw(raw.loc.double(), raw.yaw.double(), kappa[:, :, None])
    yaw_av = rel_yaw + raw.anchor[..., 2].double()[:, :, None, None]
    for b, (scene, res) in enumerate(zip(scenes, out, strict=True)):
        n = scene.num_agents
        assert res.means.shape == (n, 3, 50, 2) and res.covariances.shape == (n, 3, 50, 2, 2)
        assert res.yaw.shape == (n, 3, 50) and res.mode_probs.shape == (3,)
        assert res.mode_probs.sum() == pytest.approx(1.0)
        assert res.lateral_probs is not None and np.allclose(res.lateral_probs[res.valid].sum(-1), 1.0)
        # the scene's own frame transform agrees with the predictor's
        expect_xy, expect_yaw = scene.to_world(means_av[b, :n].numpy(), yaw_av[b, :n].numpy())
        v = res.valid
        np.testing.assert_allclose(res.means[v], expect_xy[v], atol=1e-4)
        dyaw = (res.yaw[v] - expect_yaw[v] + math.pi) % (2 * math.pi) - math.pi
        assert np.abs(dyaw).max() < 1e-5
        # covariances rotate with the frame: their eigenvalues do not change
        ev_world = np.linalg.eigvalsh(res.covariances[v])
        ev_av = np.linalg.eigvalsh(raw.covariances()[b, :n].double().numpy()[v])
        np.testing.assert_allclose(ev_world, ev_av, rtol=1e-4, atol=1e-6)
        assert np.isnan(res.means[~v]).all()


def test_predict_is_independent_of_the_world_pose(checkpoint: Path) -> None:
    """Moving a scene's origin in the world moves the world predictions rigidly."""
    pred = Predictor.from_checkpoint(checkpoint)
    scene = SyntheticScenes(1, seed=4)[0]
    a = pred.predict(scene)[0]
    moved = SyntheticScenes(1, seed=4)[0]
    moved.origin = np.array([100.0, -50.0, 1.0])
    b = pred.predict(moved)[0]
    xy, _ = moved.to_world(scene.from_world(a.means[a.valid])[0])
    np.testing.assert_allclose(b.means[b.valid], xy, atol=1e-4)
    np.testing.assert_allclose(b.mode_probs, a.mode_probs, rtol=1e-6)


def test_bad_checkpoints_raise_clear_errors(tmp_path: Path, checkpoint: Path) -> None:
    data = checkpoint.read_bytes()
    trunc = tmp_path / "trunc.safetensors"
    trunc.write_bytes(data[: len(data) - 100])
    with pytest.raises(CheckpointError, match="truncated|corrupt"):
        Predictor.from_checkpoint(trunc)
    with pytest.raises(CheckpointError, match="not found"):
        Predictor.from_checkpoint(tmp_path / "nothing.safetensors")
    with pytest.raises(CheckpointError, match="holds no"):
        Predictor.from_checkpoint(tmp_path)
    # Regression (session 32): a header (or its __metadata__) that is valid JSON but no object was an
    # AttributeError ("'list' object has no attribute 'get'")
    for name, header in (("list.safetensors", [1, 2]), ("meta.safetensors", {"__metadata__": "x"})):
        raw = json.dumps(header).encode()
        (tmp_path / name).write_bytes(len(raw).to_bytes(8, "little") + raw)
        with pytest.raises(CheckpointError, match="the header and its __metadata__ must be JSON objects"):
            Predictor.from_checkpoint(tmp_path / name)


def test_loading_never_unpickles(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return (Path.touch, (str(marker),))  # type: ignore[return-value]

    bad = tmp_path / "evil.safetensors"
    bad.write_bytes(pickle.dumps(Evil()))
    with pytest.raises(CheckpointError):
        Predictor.from_checkpoint(bad)
    assert not marker.exists()


def test_weights_that_do_not_fit_the_config(tmp_path: Path) -> None:
    other = ModelConfig(**{**SMALL.__dict__, "hidden_dim": 32})
    wrong = save_checkpoint(tmp_path / "w.safetensors", IRPred(other).state_dict(), ExperimentConfig(model=SMALL))
    with pytest.raises(CheckpointError, match="shape|match"):
        Predictor.from_checkpoint(wrong)


def test_weights_with_nan_are_refused_on_loading(tmp_path: Path) -> None:
    # Regression (session 32): NaN weights loaded silently and predict() then blamed its input
    state = IRPred(SMALL).state_dict()
    name = next(k for k, v in state.items() if v.is_floating_point())
    state[name] = torch.full_like(state[name], float("nan"))
    bad = save_checkpoint(tmp_path / "nan.safetensors", state, ExperimentConfig(model=SMALL))
    with pytest.raises(CheckpointError, match=rf"weight '{re.escape(name)}' holds NaN or infinite values"):
        Predictor.from_checkpoint(bad)


def test_predict_rejects_bad_input(checkpoint: Path) -> None:
    pred = Predictor.from_checkpoint(checkpoint)
    with pytest.raises(TypeError, match="Scene"):
        pred.predict([object()])  # type: ignore[list-item]
    assert pred.predict([]) == []


@pytest.mark.parametrize("predictor", ["irpred", "cv"])
def test_predict_refuses_what_would_poison_every_agent(checkpoint: Path, predictor: str) -> None:
    # Regression (session 31): a NaN in one agent's observed history came out of IR-Pred's attention
    # as NaN futures of all agents, every one marked valid; |x| ~ 1e30 (finite) overflowed the float32
    # network the same way.
    pred = Predictor.from_checkpoint(checkpoint) if predictor == "irpred" else irpred.ConstantVelocityPredictor()
    scene = SyntheticScenes(2, seed=2, num_agents=6, num_polylines=4, polyline_points=6)[1]
    agent = int(np.flatnonzero(scene.history_mask[1:, -1])[0]) + 1
    poisoned = scene.history.copy()
    poisoned[agent, -1, 0] = np.nan
    bad = dataclasses.replace(scene, history=poisoned)
    with pytest.raises(SceneError, match=r"^scenes\[1\]: .*history has non-finite values where its mask is True"):
        pred.predict([scene, bad])
    huge = scene.history.copy()
    huge[agent, -1, 0] = 1e30
    far = dataclasses.replace(scene, history=huge)
    if predictor == "irpred":
        with pytest.raises(ValueError, match=r"^predict: scenes\[0\]: the network's output is not finite"):
            pred.predict([far])
    else:  # float64 arithmetic: finite, and far away
        assert np.isfinite(pred.predict([far])[0].means[agent]).all()
    # a NaN where the mask is False is padding, not data
    padded = scene.history.copy()
    padded[~scene.history_mask] = np.nan
    out = pred.predict([dataclasses.replace(scene, history=padded)])[0]
    assert np.isfinite(out.means[out.valid]).all()


@pytest.mark.skipif(not (reference_checkpoint_path() / "model.safetensors").is_file(),
                    reason="no reference checkpoint shipped in this build")
def test_reference_checkpoint_loads_and_is_small() -> None:
    path = reference_checkpoint_path() / "model.safetensors"
    assert path.stat().st_size <= 20 * 1024 * 1024
    pred = Predictor.from_checkpoint("reference")
    scene = SyntheticScenes(1, seed=0)[0]
    res = pred.predict(scene)[0]
    assert np.isfinite(res.means[res.valid]).all()


def test_feasible_yaw_turns_only_as_the_agent_moves() -> None:
    T = 20
    loc = torch.zeros(3, 1, T, 2)
    loc[1, 0, :, 0] = 0.5 * torch.arange(1, T + 1.0)  # 0.5 m per step along x
    loc[2] = loc[1]
    wanted = (0.25 * torch.arange(1, T + 1.0)).expand(3, 1, T).clone()  # 0.5 rad/m, or on the spot
    kappa = torch.tensor([0.3, 0.3, math.inf])[:, None]
    out = feasible_yaw(loc, wanted, kappa)
    assert torch.isfinite(out).all()
    assert torch.equal(out[0], torch.zeros(1, T))  # a stopped car keeps its heading
    step = torch.diff(out[1, 0], prepend=torch.zeros(1))
    assert (step.abs() <= 0.3 * 0.5 + 1e-6).all()
    assert torch.allclose(out[1, 0], 0.15 * torch.arange(1, T + 1.0))  # held to the bound all along
    assert torch.allclose(out[2], wanted[2])  # an unbounded type (pedestrian) turns as predicted
    gentle = torch.full((1, T), 0.01).cumsum(-1)  # 0.02 rad/m: well inside the bound, unchanged
    assert torch.allclose(feasible_yaw(loc[1:2], gentle[None], kappa[1:2]), gentle[None])


def _numpy_feasible_yaw(loc: torch.Tensor, yaw: torch.Tensor, max_curvature: torch.Tensor) -> torch.Tensor:
    """The NumPy recursion that ``feasible_yaw`` ran before the Rust kernel: the oracle for its bits."""
    step = torch.diff(loc, dim=-2, prepend=torch.zeros_like(loc[..., :1, :]))
    dist = torch.linalg.vector_norm(step, dim=-1).double().numpy()
    wanted = yaw.double().numpy()
    kappa = np.broadcast_to(max_curvature.double().numpy()[..., None], wanted.shape)
    with np.errstate(invalid="ignore"):
        bound = np.where(np.isinf(kappa), kappa, kappa * dist)
    out = np.empty_like(wanted)
    prev = np.zeros_like(wanted[..., 0])
    for t in range(wanted.shape[-1]):
        turn = np.remainder(wanted[..., t] - prev + np.pi, 2.0 * np.pi) - np.pi
        prev = prev + np.maximum(np.minimum(turn, bound[..., t]), -bound[..., t])
        out[..., t] = prev
    return torch.from_numpy(out).to(yaw.dtype)


def test_feasible_yaw_gives_the_numpy_recursions_bits() -> None:
    rng = np.random.default_rng(7)
    shape = (3, 11, 6, 50)  # B, N, K, T: many turns across the seam, still and unbounded agents
    loc = torch.from_numpy(np.cumsum(rng.normal(0, 0.6, (*shape, 2)), axis=-2))
    loc[0, :3] = 0.0  # standing still: bound 0 at every step
    loc[1, 2, :, 10:20] = loc[1, 2, :, 9:10]  # a stop in the middle of a track
    yaw = torch.from_numpy(rng.uniform(-4 * np.pi, 4 * np.pi, shape))
    yaw[2, 4, 1, 7] = float("nan")  # NaN carries on, as NumPy carries it
    kappa = torch.from_numpy(rng.choice([0.3, 0.5, 1.0, np.inf], shape[:2]))[..., None]
    for dtype in (torch.float64, torch.float32):
        got = feasible_yaw(loc.to(dtype), yaw.to(dtype), kappa)
        want = _numpy_feasible_yaw(loc.to(dtype), yaw.to(dtype), kappa)
        assert got.dtype == dtype and got.shape == yaw.shape
        assert np.array_equal(got.numpy(), want.numpy(), equal_nan=True)
        assert np.isnan(got[2, 4, 1, 7:].numpy()).all() and np.isfinite(got[2, 4, 1, :7].numpy()).all()
    empty = torch.zeros(0, 4, 50)
    assert feasible_yaw(torch.zeros(0, 4, 50, 2), empty, torch.zeros(0, 4)).shape == (0, 4, 50)


def _fixture_scene(name: str) -> Scene:
    """A live scene recorded in a closed-loop episode (``Scene.arrays()`` and the meta as JSON)."""
    with np.load(Path(__file__).parent / "fixtures" / name) as data:
        arrays = {k: data[k] for k in data.files if k != "meta"}
        return Scene(**arrays, meta=SceneMeta.from_json(str(data["meta"])))


def test_stopped_car_heading_does_not_turn_in_place() -> None:
    """Regression: the kinematic decoder integrates a turn rate even at zero speed, so a car stopped
    mid-turn in the junction (heading 114 deg) was predicted to rotate to 94 deg within 2 s; the risk
    core then drew its footprint clear of the AV's lane while its real corner stood in it, and the AV
    drove into it (intersection-v0, tuning seed 88, the scene of cycle 74)."""
    scene = _fixture_scene("stopped_mid_turn_scene.npz")
    stopped = int(np.flatnonzero(scene.agent_id == 6)[0])
    assert np.abs(scene.history[stopped, -3:, 3:5]).max() < 0.1  # stopped
    pred = Predictor.from_checkpoint("reference")
    raw = pred.predict_batch(collate_scenes([scene]))
    assert float(raw.yaw[0, stopped, :, 19].abs().max()) > 0.2  # the network alone turns it on the spot
    res = pred.predict(scene)[0]
    start, heading = scene.to_world(scene.history[stopped, -1:, :2].astype(np.float64),
                                    scene.history[stopped, -1:, 2].astype(np.float64))
    path = np.concatenate([np.broadcast_to(start, (res.means.shape[1], 1, 2)), res.means[stopped]], axis=1)
    travelled = np.cumsum(np.linalg.norm(np.diff(path, axis=1), axis=-1), axis=-1)  # (K, T) metres
    turned = np.abs((res.yaw[stopped] - heading[0] + math.pi) % (2 * math.pi) - math.pi)
    assert (turned <= MAX_CURVATURE["car"] * travelled + 1e-6).all()
    assert turned[:, :20].max() < 0.05  # within 2 s it keeps the heading it stopped with


# ------------------------------------------------------------------------------ padding and compiling


def test_collate_pads_to_minimum_sizes_without_changing_predictions(checkpoint: Path) -> None:
    pred = Predictor.from_checkpoint(checkpoint)
    scene = SyntheticScenes(1, seed=5, num_agents=3, num_polylines=2, polyline_points=6)[0]
    batch = collate_scenes([scene], min_agents=7, min_polylines=5)
    assert batch["agent_mask"].shape[1] == 7 and batch["map_mask"].shape[1] == 5
    assert not batch["agent_mask"][0, scene.num_agents:].any() and not batch["map_mask"][0, scene.num_polylines:].any()
    plain = pred.predict([scene])[0]
    padded = pred.predict(batch)[0]
    n = scene.num_agents
    # masked rows change the real ones only by float32 rounding (the matrix products sum in another order)
    np.testing.assert_allclose(padded.means[:n], plain.means, rtol=0, atol=1e-4)
    np.testing.assert_allclose(padded.covariances[:n], plain.covariances, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(padded.mode_probs, plain.mode_probs, rtol=0, atol=1e-6)
    assert not padded.valid[n:].any()


@pytest.mark.parametrize("bad", [0, -1, True, 2.0])
def test_collate_rejects_bad_minimum_sizes(bad: object) -> None:
    scene = SyntheticScenes(1, seed=5, num_agents=3, num_polylines=2, polyline_points=6)[0]
    with pytest.raises(ValueError, match="min_agents must be an integer >= 1"):
        collate_scenes([scene], min_agents=bad)  # type: ignore[arg-type]


@pytest.mark.slow
def test_compiled_predictor_agrees_with_eager(checkpoint: Path) -> None:
    eager = Predictor.from_checkpoint(checkpoint)
    compiled = Predictor.from_checkpoint(checkpoint, compile=True)
    assert compiled.compiled and not eager.compiled
    points = SceneConfig().points_per_polyline  # the warm-up's (another count compiles once more)
    data = SyntheticScenes(6, seed=11, num_agents=9, num_polylines=5, polyline_points=points)
    # a scene with the AV alone: padded to COMPILED_MIN_SIZE, so no second compilation
    scenes = [data[i] for i in range(6)] + [SyntheticScenes(1, seed=1, num_agents=1, num_polylines=1,
                                                            polyline_points=points)[0]]
    import torch._dynamo.utils as dynamo_utils

    graphs = dynamo_utils.counters["stats"]["unique_graphs"]
    for scene in scenes:
        a, b = eager.predict([scene])[0], compiled.predict([scene])[0]
        assert b.means.shape == a.means.shape and np.array_equal(a.valid, b.valid)
        np.testing.assert_allclose(b.means, a.means, rtol=0, atol=1e-3)
        np.testing.assert_allclose(b.covariances, a.covariances, rtol=1e-3, atol=1e-4)
        np.testing.assert_allclose(b.mode_probs, a.mode_probs, rtol=0, atol=1e-4)
        cov = b.covariances[b.valid]
        assert np.array_equal(cov, np.swapaxes(cov, -1, -2))  # still exactly symmetric for the core
    assert dynamo_utils.counters["stats"]["unique_graphs"] == graphs  # sizes 1-9: compiled once, in warm-up


@pytest.mark.slow
def test_compile_failure_names_compile_and_keeps_the_eager_forward(checkpoint: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import torch._dynamo
    import torch._inductor.config as inductor_config

    # nothing cached, in memory or on disk, from the test above: the compiler is really called
    torch._dynamo.reset()
    monkeypatch.setenv("TORCHINDUCTOR_CACHE_DIR", str(tmp_path))
    pred = Predictor.from_checkpoint(checkpoint)
    with inductor_config.patch({"cpp.cxx": ("/nonexistent/c++",)}), \
            pytest.raises(RuntimeError, match="^compile: torch.compile could not build.*No working C\\+\\+ compiler"):
        pred.compile()
    assert not pred.compiled
    scene = SyntheticScenes(1, seed=5, num_agents=3, num_polylines=2, polyline_points=6)[0]
    assert pred.predict([scene])[0].means.shape[0] == 3


def test_feasible_yaw_kernel_names_bad_arguments() -> None:
    from irpred import _riskcore

    good = np.zeros((2, 5))
    with pytest.raises(ValueError, match=r"bound: expected the shape of wanted \(2, 5\), got \(2, 4\)"):
        _riskcore.feasible_yaw(good, np.zeros((2, 4)))
    with pytest.raises(ValueError, match="wanted: must be a C-contiguous float64 array"):
        _riskcore.feasible_yaw(np.zeros((5, 2)).T, good)  # Fortran order: contiguous, but not by rows
    with pytest.raises(ValueError, match="bound: must be a C-contiguous float64 array"):
        _riskcore.feasible_yaw(good, np.zeros((2, 10))[:, ::2])
    with pytest.raises(TypeError):
        _riskcore.feasible_yaw(good.astype(np.float32), good)


def test_float64_batch_is_refused_naming_the_key(checkpoint: Path) -> None:
    # Regression (session 34): a collated batch with float64 histories failed inside torch's LSTM
    # ("mat1 and mat2 must have the same dtype"), naming no key; float32 is what collate_scenes gives.
    pred = Predictor.from_checkpoint(checkpoint)
    data = SyntheticScenes(2, seed=5, num_agents=4, num_polylines=3, polyline_points=6)
    batch = collate_scenes([data[0], data[1]])
    assert len(pred.predict(dict(batch))) == 2  # origin float64 is the frame, not a network input
    for key in ("history", "map_polylines"):
        bad = dict(batch)
        bad[key] = bad[key].double()
        with pytest.raises(TypeError, match=rf"batch\['{key}'\] is torch.float64; the network takes torch.float32"):
            pred.predict(bad)


def _with_history(scene: Scene, steps: int) -> Scene:
    """``scene`` with ``steps`` history steps: the last ones cut off, or masked steps put in front."""
    n, h, f = scene.history.shape
    if steps <= h:
        hist, mask = scene.history[:, h - steps:], scene.history_mask[:, h - steps:]
    else:
        hist = np.concatenate([np.zeros((n, steps - h, f), np.float32), scene.history], 1)
        mask = np.concatenate([np.zeros((n, steps - h), bool), scene.history_mask], 1)
    return dataclasses.replace(scene, history=np.ascontiguousarray(hist), history_mask=np.ascontiguousarray(mask))


def test_a_scene_of_another_history_length_is_refused_session_38(checkpoint: Path) -> None:
    # Regression (session 38): predict took scenes of any H, and the shipped reference's forecasts of the
    # same observations moved by 5-25 m between a 10-step history and the 20-step one with its first 10
    # steps masked, the H it was trained on (repro/history_length.py)
    pred = Predictor.from_checkpoint(checkpoint)
    assert pred.history_steps == SceneConfig().history_steps == 20
    scene = SyntheticScenes(1, seed=2, num_agents=4, num_polylines=3, polyline_points=6)[0]
    pred.predict(scene)
    for steps in (10, 30):
        with pytest.raises(SceneError, match=rf"scenes\[1\] has H = {steps} history steps, but the model was "
                                             r"trained on H = 20 \(model.history_steps"):
            pred.predict([scene, _with_history(scene, steps)])
        with pytest.raises(ValueError, match=rf"predict: batch\['history'\] has H = {steps} history steps"):
            pred.predict(collate_scenes([_with_history(scene, steps)]))


def test_the_history_length_is_the_checkpoints_and_the_trainer_checks_the_cache_session_38(
        tmp_path: Path) -> None:
    from irpred.training.trainer import check_scene_clock

    cfg = ExperimentConfig(model=dataclasses.replace(SMALL, history_steps=8))
    path = save_checkpoint(tmp_path / "h8.safetensors", IRPred(cfg.model).state_dict(), cfg)
    pred = Predictor.from_checkpoint(path)
    assert pred.history_steps == 8
    data = SyntheticScenes(1, seed=1, num_agents=3, num_polylines=2, polyline_points=6,
                           scene_config=SceneConfig(history_steps=8))
    assert pred.predict(data[0])[0].valid[0]
    with pytest.raises(SceneError, match=r"scenes\[0\] has H = 20 history steps, but the model was trained on H = 8"):
        pred.predict(SyntheticScenes(1, seed=1, num_agents=3, num_polylines=2, polyline_points=6)[0])
    # a config written before the key existed (the shipped reference's) reads as the 20-step default
    raw = cfg.to_dict()
    del raw["model"]["history_steps"]
    assert ExperimentConfig.from_dict(raw).model.history_steps == 20
    with pytest.raises(ValueError, match=r"the cache's scenes have history_steps = 10 but model.history_steps is 20"):
        check_scene_clock(SceneConfig(history_steps=10), ExperimentConfig(), tmp_path)
    check_scene_clock(SceneConfig(history_steps=8), cfg, tmp_path)
