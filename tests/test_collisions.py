"""Predicted collision rate (spec section 4, session 38): the box test, the headings along predicted
paths, and the rates TrajectoryMetrics reports."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from irpred.evaluation.collisions import boxes_overlap, contact_pairs, path_headings, scene_collisions
from irpred.training.metrics import TrajectoryMetrics, current_boxes


def _corners(c: np.ndarray, yaw: float, size: np.ndarray) -> np.ndarray:
    u, v = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    hl, hw = size / 2
    return np.array([c + su * hl * u + sv * hw * v for su, sv in ((1, 1), (-1, 1), (-1, -1), (1, -1))])


def _reference_overlap(ca: np.ndarray, ya: float, sa: np.ndarray, cb: np.ndarray, yb: float, sb: np.ndarray) -> bool:
    """Two convex polygons overlap iff no edge normal of either separates their corner sets (written
    from the corners, independently of the relative-heading form under test)."""
    pa, pb = _corners(ca, ya, sa), _corners(cb, yb, sb)
    for poly in (pa, pb):
        for e in range(4):
            edge = poly[(e + 1) % 4] - poly[e]
            normal = np.array([-edge[1], edge[0]])
            a, b = pa @ normal, pb @ normal
            if a.max() <= b.min() or b.max() <= a.min():
                return False
    return True


def test_boxes_overlap_known_cases() -> None:
    car = torch.tensor([5.0, 2.0], dtype=torch.float64)

    def ov(dx: float, dy: float, yaw_b: float) -> bool:
        return bool(boxes_overlap(torch.zeros(2, dtype=torch.float64), torch.tensor(0.0, dtype=torch.float64), car,
                                  torch.tensor([dx, dy], dtype=torch.float64),
                                  torch.tensor(yaw_b, dtype=torch.float64), car))

    assert ov(0, 0, 0)  # the same place
    assert ov(0, 1.9, 0) and not ov(0, 2.1, 0)  # side by side: widths 2 m
    assert ov(4.9, 0, 0) and not ov(5.1, 0, 0)  # nose to tail: lengths 5 m
    assert ov(3.4, 0, math.pi / 2) and not ov(3.6, 0, math.pi / 2)  # T-bone: 2.5 + 1 m
    assert not ov(3.6, 3.6, math.pi / 4) and ov(3.2, 3.2, math.pi / 4)  # diagonal: the circles meet at both


def test_boxes_overlap_agrees_with_a_corner_reference_and_is_symmetric() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    ca, cb = rng.uniform(-4, 4, (n, 2)), rng.uniform(-4, 4, (n, 2))
    ya, yb = rng.uniform(-math.pi, math.pi, n), rng.uniform(-math.pi, math.pi, n)
    sa, sb = rng.uniform(0.5, 6, (n, 2)), rng.uniform(0.5, 6, (n, 2))
    t = {k: torch.from_numpy(v) for k, v in dict(ca=ca, cb=cb, ya=ya, yb=yb, sa=sa, sb=sb).items()}
    got = boxes_overlap(t["ca"], t["ya"], t["sa"], t["cb"], t["yb"], t["sb"])
    swapped = boxes_overlap(t["cb"], t["yb"], t["sb"], t["ca"], t["ya"], t["sa"])
    want = np.array([_reference_overlap(ca[i], ya[i], sa[i], cb[i], yb[i], sb[i]) for i in range(n)])
    assert 0.2 < want.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(got.numpy(), want)
    np.testing.assert_array_equal(swapped.numpy(), want)


def test_path_headings_follow_motion_and_keep_the_last_heading_when_standing() -> None:
    start = torch.zeros(1, 2, dtype=torch.float64)
    # 3 steps north-east, 2 standing, 1 west
    pos = torch.tensor([[[1, 1], [2, 2], [3, 3], [3, 3], [3.01, 3], [2, 3]]], dtype=torch.float64)
    got = path_headings(pos, start, torch.tensor([1.0], dtype=torch.float64))
    np.testing.assert_allclose(got[0].numpy(), [math.pi / 4] * 5 + [math.pi])
    standing = path_headings(torch.zeros(1, 4, 2, dtype=torch.float64), start, torch.tensor([0.3], dtype=torch.float64))
    np.testing.assert_allclose(standing[0].numpy(), [0.3] * 4)


def _crossing_batch(t: int = 30) -> dict[str, torch.Tensor]:
    """Two cars (5 x 2 m) 20 m apart on a line, at 5 m/s each; the truth passes at 4 m lateral offset."""
    steps = torch.arange(1, t + 1, dtype=torch.float64) * 0.1
    a = torch.stack((-10 + 5 * steps, torch.zeros(t, dtype=torch.float64)), -1)
    b = torch.stack((10 - 5 * steps, torch.zeros(t, dtype=torch.float64)), -1)
    means = torch.stack((a, b))[None, :, None]  # (1, 2, 1, T, 2): head-on through each other
    truth_b = b + torch.tensor([0.0, 4.0], dtype=torch.float64)
    yaw = torch.stack((torch.zeros(t), torch.full((t,), math.pi))).double()
    future = torch.cat((torch.stack((a, truth_b)), yaw[..., None]), -1)[None]  # (1, 2, T, 3)
    history = torch.zeros(1, 2, 20, 7, dtype=torch.float64)
    history[0, :, -1] = torch.tensor([[-10, 0, 0, 5, 0, 5, 2], [10, 4, math.pi, -5, 0, 5, 2]], dtype=torch.float64)
    return dict(means=means, future=future, history=history)


def test_metrics_report_the_predicted_and_the_true_collision_rate() -> None:
    batch = _crossing_batch()
    metrics = TrajectoryMetrics(horizons_s=(1.0, 2.0, 3.0))
    mask = torch.ones(1, 2, 30, dtype=torch.bool)
    metrics.update(batch["means"], torch.ones(1, 1), batch["future"], mask, torch.ones(1, 2, dtype=torch.bool),
                   current=batch["history"][:, :, -1, :2], boxes=current_boxes(batch["history"]))
    out = metrics.compute()
    assert out["collision_rate"] == 1.0 and out["collision_rate_true"] == 0.0
    # only until 1 s the forecast keeps them apart (they meet after 1.5 s): no collision scored
    early = TrajectoryMetrics(horizons_s=(1.0,))
    early.update(batch["means"][..., :10, :], torch.ones(1, 1), batch["future"][..., :10, :], mask[..., :10],
                 torch.ones(1, 2, dtype=torch.bool), current=batch["history"][:, :, -1, :2],
                 boxes=current_boxes(batch["history"]))
    assert early.compute()["collision_rate"] == 0.0
    # without boxes the rates are not reported; boxes without current are refused
    plain = TrajectoryMetrics(horizons_s=(1.0, 2.0, 3.0))
    plain.update(batch["means"], torch.ones(1, 1), batch["future"], mask, torch.ones(1, 2, dtype=torch.bool))
    assert "collision_rate" not in plain.compute()
    with pytest.raises(ValueError, match="boxes needs current"):
        plain.update(batch["means"], torch.ones(1, 1), batch["future"], mask, torch.ones(1, 2, dtype=torch.bool),
                     boxes=current_boxes(batch["history"]))
    with pytest.raises(ValueError, match=r"boxes must be \(B, N, 3\)"):
        plain.update(batch["means"], torch.ones(1, 1), batch["future"], mask, torch.ones(1, 2, dtype=torch.bool),
                     current=batch["history"][:, :, -1, :2], boxes=torch.zeros(1, 2, 2))


def test_pairs_in_contact_now_and_unscored_agents_are_left_out() -> None:
    pos = torch.zeros(1, 3, 5, 2, dtype=torch.float64)
    pos[0, 2] += 50.0  # agent 2 far away
    heading = torch.zeros(1, 3, 5, dtype=torch.float64)
    sizes = torch.tensor([[[5.0, 2.0]] * 3], dtype=torch.float64)
    mask = torch.ones(1, 3, 5, dtype=torch.bool)
    hit, tested = scene_collisions(pos, heading, sizes, mask)
    assert bool(hit[0]) and bool(tested[0])
    touching = contact_pairs(pos[:, :, 0], heading[:, :, 0], sizes, torch.ones(1, 3, dtype=torch.bool))
    hit, tested = scene_collisions(pos, heading, sizes, mask, in_contact=touching)
    assert not bool(hit[0]) and bool(tested[0])  # 0-1 touch now: left out; the other pairs are tested
    mask[0, 1] = False  # agent 1 unscored: no pair touches
    hit, _ = scene_collisions(pos, heading, sizes, mask)
    assert not bool(hit[0])
