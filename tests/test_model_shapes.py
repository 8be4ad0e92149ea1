"""IR-Pred shapes, masks, permutation equivariance and frame invariance (issue 4, checks 5)."""

from __future__ import annotations

import math

import pytest
import torch

from irpred.model import BatchError, ConfigError, ExperimentConfig, IRPred, ModelConfig, load_config
from irpred.model.config import packaged_config_path
from irpred.training.synthetic import synthetic_batch

torch.set_num_threads(1)

TINY = dict(hidden_dim=32, num_heads=4, ff_dim=64, decoder_dim=32, map_point_dims=(32, 32), lstm_layers=1,
            category_dim=8, intention_dim=16, num_modes=4, dropout=0.0)


def tiny_model(**over: object) -> IRPred:
    torch.manual_seed(0)
    return IRPred(ModelConfig(**{**TINY, **over})).eval()  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def batch() -> dict[str, torch.Tensor]:
    return synthetic_batch(3, seed=5, num_agents=7, num_polylines=5, polyline_points=8)


def test_output_shapes_and_valid_distributions(batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model()
    out = model(batch)
    b, n = batch["agent_mask"].shape
    k, t = 4, 50
    assert out.means().shape == (b, n, k, t, 2)
    assert out.covariances().shape == (b, n, k, t, 2, 2)
    assert out.yaws().shape == (b, n, k, t)
    assert out.mode_logits.shape == (b, k)
    assert out.lateral_logits is not None and out.lateral_logits.shape == (b, n, 3)
    torch.testing.assert_close(out.mode_probs().sum(-1), torch.ones(b))
    cov = out.covariances()[out.valid]
    eig = torch.linalg.eigvalsh(cov)
    assert bool((eig > 0).all()), "covariances must be positive definite"
    torch.testing.assert_close(cov, cov.transpose(-1, -2))
    assert torch.equal(out.valid, batch["agent_mask"] & batch["history_mask"][..., -1])
    assert bool((out.yaws() >= -math.pi).all()) and bool((out.yaws() < math.pi).all())


def _pad(batch: dict[str, torch.Tensor], extra_agents: int, extra_polys: int) -> dict[str, torch.Tensor]:
    """Append garbage-filled padding slots whose masks are False."""
    g = torch.Generator().manual_seed(1)
    out = dict(batch)
    for key in ("history", "history_mask", "future", "future_mask", "agent_type", "agent_mask", "intention"):
        x = batch[key]
        shape = (x.shape[0], extra_agents, *x.shape[2:])
        if x.dtype == torch.bool:
            pad = torch.zeros(shape, dtype=torch.bool)
            if key in ("history_mask", "future_mask"):
                pad = torch.ones(shape, dtype=torch.bool)  # masks inside a padded agent are ignored too
        elif x.is_floating_point():
            pad = torch.randn(shape, generator=g) * 100
        else:
            pad = torch.randint(0, 3, shape, generator=g)
        out[key] = torch.cat((x, pad), 1)
    for key in ("map_polylines", "map_type", "map_mask"):
        x = batch[key]
        shape = (x.shape[0], extra_polys, *x.shape[2:])
        if x.dtype == torch.bool:
            pad = torch.zeros(shape, dtype=torch.bool)
        elif x.is_floating_point():
            pad = torch.randn(shape, generator=g) * 100
        else:
            pad = torch.randint(0, 3, shape, generator=g)
        out[key] = torch.cat((x, pad), 1)
    # garbage in the invalid steps of real agents must not matter either
    hist = out["history"].clone()
    hist[~out["history_mask"]] = 1e6
    out["history"] = hist
    return out


@pytest.mark.parametrize("neighbors", [0, 2])
def test_padding_changes_nothing(batch: dict[str, torch.Tensor], neighbors: int) -> None:
    model = tiny_model(map_neighbors=neighbors)
    ref = model(batch)
    n = batch["agent_mask"].shape[1]
    padded = _pad(batch, extra_agents=3, extra_polys=2)
    # padded agents: agent_mask False, but history_mask True -> must still be ignored
    out = model(padded)
    v = ref.valid
    assert torch.equal(out.valid[:, :n], v) and not bool(out.valid[:, n:].any())
    torch.testing.assert_close(out.means()[:, :n][v], ref.means()[v], atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(out.covariances()[:, :n][v], ref.covariances()[v], atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(out.mode_logits, ref.mode_logits, atol=1e-5, rtol=1e-5)
    assert ref.lateral_logits is not None and out.lateral_logits is not None
    torch.testing.assert_close(out.lateral_logits[:, :n][v], ref.lateral_logits[v], atol=1e-5, rtol=1e-5)


def test_padding_check_can_fail(batch: dict[str, torch.Tensor]) -> None:
    """The same comparison detects a real change: a real polyline moved changes the outputs."""
    model = tiny_model()
    ref = model(batch)
    moved = dict(batch)
    moved["map_polylines"] = batch["map_polylines"] + torch.tensor([3.0, -2.0, 0.0])
    out = model(moved)
    assert not torch.allclose(out.means()[ref.valid], ref.means()[ref.valid], atol=1e-4)


@pytest.mark.parametrize("neighbors", [0, 2])
def test_permuting_agents_permutes_outputs(batch: dict[str, torch.Tensor], neighbors: int) -> None:
    model = tiny_model(map_neighbors=neighbors)
    ref = model(batch)
    n = batch["agent_mask"].shape[1]
    perm = torch.tensor([0, *reversed(range(1, n))])
    perm = perm[torch.randperm(n, generator=torch.Generator().manual_seed(3))]
    shuffled = dict(batch)
    for key in ("history", "history_mask", "future", "future_mask", "agent_type", "agent_mask", "intention"):
        shuffled[key] = batch[key][:, perm]
    out = model(shuffled)
    torch.testing.assert_close(out.means(), ref.means()[:, perm], atol=1e-4, rtol=1e-5)
    torch.testing.assert_close(out.mode_logits, ref.mode_logits, atol=1e-5, rtol=1e-5)
    assert out.lateral_logits is not None and ref.lateral_logits is not None
    torch.testing.assert_close(out.lateral_logits, ref.lateral_logits[:, perm], atol=1e-5, rtol=1e-5)


def _rigid(batch: dict[str, torch.Tensor], angle: float, shift: tuple[float, float]) -> dict[str, torch.Tensor]:
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    t = torch.tensor(shift)
    out = dict(batch)
    hist = batch["history"].clone()
    hist[..., :2] = hist[..., :2] @ rot.T + t
    hist[..., 2] = hist[..., 2] + angle
    hist[..., 3:5] = hist[..., 3:5] @ rot.T
    fut = batch["future"].clone()
    fut[..., :2] = fut[..., :2] @ rot.T + t
    fut[..., 2] = fut[..., 2] + angle
    fut[..., 3:5] = fut[..., 3:5] @ rot.T
    pts = batch["map_polylines"].clone()
    pts[..., :2] = pts[..., :2] @ rot.T + t
    pts[..., 2] = pts[..., 2] + angle
    out.update(history=hist, future=fut, map_polylines=pts)
    return out, rot, t  # type: ignore[return-value]


@pytest.mark.parametrize("neighbors", [0, 2])
@pytest.mark.parametrize("angle,shift", [(0.7, (12.0, -5.0)), (-2.5, (-30.0, 40.0))])
def test_rigid_motion_moves_predictions(batch: dict[str, torch.Tensor], angle: float,
                                        shift: tuple[float, float], neighbors: int) -> None:
    model = tiny_model(map_neighbors=neighbors)
    ref = model(batch)
    moved, rot, t = _rigid(batch, angle, shift)  # type: ignore[misc]
    out = model(moved)
    v = ref.valid
    expect = ref.means() @ rot.T + t
    torch.testing.assert_close(out.means()[v], expect[v], atol=2e-3, rtol=1e-4)
    expect_cov = rot @ ref.covariances() @ rot.T
    torch.testing.assert_close(out.covariances()[v], expect_cov[v], atol=2e-3, rtol=1e-3)
    dyaw = torch.remainder(out.yaws() - ref.yaws() - angle + math.pi, 2 * math.pi) - math.pi
    assert float(dyaw[v].detach().abs().max()) < 1e-3
    torch.testing.assert_close(out.mode_logits, ref.mode_logits, atol=1e-4, rtol=1e-4)


def test_absolute_pose_ablation_is_not_frame_invariant(batch: dict[str, torch.Tensor]) -> None:
    """The frame-invariance check can fail: the DIPP-style model without relative encoding fails it."""
    model = tiny_model(use_relative_encoding=False)
    ref = model(batch)
    moved, rot, t = _rigid(batch, 0.7, (12.0, -5.0))  # type: ignore[misc]
    out = model(moved)
    expect = ref.means() @ rot.T + t
    assert not torch.allclose(out.means()[ref.valid], expect[ref.valid], atol=2e-3)


@pytest.mark.parametrize("switch", ["use_interaction", "use_intention", "use_relative_encoding"])
def test_ablation_switches_remove_modules(batch: dict[str, torch.Tensor], switch: str) -> None:
    full = tiny_model()
    ablated = tiny_model(**{switch: False})
    assert ablated.num_parameters() < full.num_parameters() or switch == "use_relative_encoding"
    names = {n.split(".")[0] for n, _ in ablated.named_parameters()}
    if switch == "use_interaction":
        assert len(ablated.agent_layers) == 0
    if switch == "use_intention":
        assert "intention" not in names
        assert ablated(batch).lateral_logits is None
    if switch == "use_relative_encoding":
        assert "agent_edges" not in names and "agent_pose" in names
    out = ablated(batch)
    assert torch.isfinite(out.means()).all()


def test_mode_scores_are_not_detached(batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model()
    model.train()
    out = model(batch)
    target = torch.zeros(out.mode_logits.shape[0], dtype=torch.long)
    torch.nn.functional.cross_entropy(out.mode_logits, target).backward()
    grads = [p.grad for p in model.history_encoder.parameters() if p.grad is not None]
    assert grads and any(float(g.abs().sum()) > 0 for g in grads)


def test_nearest_polylines_limit_the_map_context() -> None:
    """With 1 neighbour, moving a polyline nobody has as nearest farther away changes nothing;
    moving an agent's nearest polyline does."""
    from irpred.model.geometry import nearest_polylines

    batch = synthetic_batch(2, seed=5, num_agents=4, num_polylines=12, polyline_points=8)
    model = tiny_model(map_neighbors=1)
    ref = model(batch)
    v0 = ref.valid[0]
    idx, _ = nearest_polylines(ref.anchor[..., :2], batch["map_polylines"], batch["map_mask"], 1)
    nearest = set(idx[0, v0, 0].tolist())
    far = [p for p in range(batch["map_polylines"].shape[1]) if p not in nearest]
    assert far, "the fixture needs a polyline that is no agent's nearest"
    pts = batch["map_polylines"].clone()
    pts[0, far[0], :, :2] += 1000.0
    out = model(dict(batch, map_polylines=pts))
    torch.testing.assert_close(out.means()[0][v0], ref.means()[0][v0])
    pts2 = batch["map_polylines"].clone()
    pts2[0, next(iter(nearest)), :, :2] += 0.5
    out2 = model(dict(batch, map_polylines=pts2))
    assert not torch.allclose(out2.means()[0][v0], ref.means()[0][v0], atol=1e-4)
    # with all polylines attended (map_neighbors 0), the far one does matter
    full = tiny_model(map_neighbors=0)
    assert not torch.allclose(full(dict(batch, map_polylines=pts)).means()[0][v0], full(batch).means()[0][v0],
                              atol=1e-4)


def test_bad_batches_raise_named_errors(batch: dict[str, torch.Tensor]) -> None:
    model = tiny_model()
    missing = {k: v for k, v in batch.items() if k != "map_mask"}
    with pytest.raises(BatchError, match="map_mask"):
        model(missing)
    wrong = dict(batch, agent_mask=batch["agent_mask"].long())
    with pytest.raises(BatchError, match="agent_mask"):
        model(wrong)
    codes = dict(batch, map_type=torch.full_like(batch["map_type"], 99))
    with pytest.raises(BatchError, match="num_map_types"):
        model(codes)


def test_config_validation_names_the_key() -> None:
    with pytest.raises(ConfigError, match="hidden_dim"):
        ModelConfig(hidden_dim=30, num_heads=8)
    with pytest.raises(ConfigError, match="unknown key"):
        ExperimentConfig.from_dict({"model": {"hiden_dim": 3}})
    with pytest.raises(ConfigError, match="pedestrian"):
        ModelConfig(history_encoder_groups=(("car", "van", "truck", "bus", "unknown"), ("motorcycle", "cyclist")))
    with pytest.raises(ConfigError, match="tau"):
        ExperimentConfig.from_dict({"loss": {"tau": 1.5}})
    with pytest.raises(ConfigError, match="batch_size"):
        ExperimentConfig.from_dict({"train": {"batch_size": 0}})


@pytest.mark.parametrize("name", ["default", "reference", "smoke"])
def test_packaged_configs_load_and_round_trip(name: str) -> None:
    cfg = load_config(packaged_config_path(name))
    assert ExperimentConfig.from_dict(cfg.to_dict()) == cfg
    model = IRPred(cfg.model)
    assert model.num_parameters() > 0


def test_default_config_has_paper_settings() -> None:
    cfg = load_config("default")
    assert (cfg.train.lr, cfg.train.weight_decay, cfg.train.batch_size) == (2e-4, 3e-4, 32)
    assert cfg.model.hidden_dim == 256 and cfg.model.num_heads == 8 and cfg.model.num_agent_layers == 2
    assert cfg.loss.risk_start_epoch == 6


def test_nearest_polylines_break_ties_by_geometry_not_by_order() -> None:
    """Regression (session 33): polylines at the same distance (lane chunks sharing an end point) were
    chosen by ``torch.topk``'s internal order, so the map's order, its padding or a rigid motion of the
    scene moved the shipped checkpoint's predicted means by up to 3 m on highway-env scenes. Ties now
    go to the polyline whose centroid is nearer, whatever the order."""
    from irpred.model.geometry import nearest_polylines

    batch = synthetic_batch(1, seed=5, num_agents=3, num_polylines=6, polyline_points=8)
    anchor = batch["history"][:, :, -1, :3]
    xy = anchor[0, 1, :2]
    # six polylines that all start at the point 5 m ahead of agent 1 and fan out: equal nearest distance
    start = xy + torch.tensor([5.0, 0.0])
    pts = torch.zeros_like(batch["map_polylines"])
    for p in range(6):
        angle = -1.0 + 0.4 * p
        steps = torch.arange(8, dtype=torch.float32)[:, None] * (1.0 + p)  # longer chunks: farther centroids
        pts[0, p, :, :2] = start + steps * torch.tensor([math.cos(angle), math.sin(angle)])
        pts[0, p, :, 2] = angle
    mask = torch.ones_like(batch["map_mask"])
    idx, near = nearest_polylines(anchor[..., :2], pts, mask, 2)
    assert near[0, 1].all() and idx[0, 1].tolist() == [0, 1]  # the same nearest point; 0 and 1 end nearer
    model = tiny_model(map_neighbors=2)
    ref = model(dict(batch, map_polylines=pts, map_mask=mask))
    v = ref.valid
    for perm in (torch.arange(5, -1, -1), torch.tensor([3, 1, 5, 0, 2, 4])):
        p_idx, _ = nearest_polylines(anchor[..., :2], pts[:, perm], mask, 2)
        assert sorted(perm[p_idx[0, 1]].tolist()) == [0, 1]
        out = model(dict(batch, map_polylines=pts[:, perm], map_mask=mask, map_type=batch["map_type"][:, perm]))
        torch.testing.assert_close(out.means()[v], ref.means()[v], atol=1e-4, rtol=1e-5)
    # padding the map (as batching scenes of other sizes does) does not change the choice either
    padded = dict(batch, map_polylines=torch.cat((pts, torch.zeros_like(pts)), 1),
                  map_mask=torch.cat((mask, torch.zeros_like(mask)), 1),
                  map_type=torch.cat((batch["map_type"], batch["map_type"]), 1))
    torch.testing.assert_close(model(padded).means()[v], ref.means()[v], atol=1e-4, rtol=1e-5)
