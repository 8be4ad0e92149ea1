"""The core keeps working in forked children (PyTorch DataLoader workers, multiprocessing 'fork')."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest

from irpred import score_candidates
from irpred.demo.scenes import junction_scene


def _score_cost_sum(seed: int) -> float:
    scene = junction_scene(steps=20)
    kw = scene.score_kwargs()
    kw["ego_states"] = kw["ego_states"] + seed * 0.0  # same scene in every worker
    return float(score_candidates(**kw, num_threads=2).cost.sum())


class _ScoringDataset:
    def __len__(self) -> int:
        return 4

    def __getitem__(self, i: int) -> float:
        return _score_cost_sum(i)


def test_scoring_inside_forked_dataloader_workers() -> None:
    torch = pytest.importorskip("torch")
    from torch.utils.data import DataLoader

    # The parent uses the thread pool first: a naive global rayon pool would now deadlock in children.
    parent = _score_cost_sum(0)
    loader = DataLoader(
        _ScoringDataset(), batch_size=None, num_workers=2, multiprocessing_context=mp.get_context("fork"),
        timeout=120,
    )
    values = [float(v) for v in loader]
    assert len(values) == 4
    np.testing.assert_array_equal(values, [parent] * 4)
    del torch


def test_scoring_in_a_forked_multiprocessing_pool() -> None:
    parent = _score_cost_sum(0)
    with mp.get_context("fork").Pool(2) as pool:
        res = pool.map_async(_score_cost_sum, range(4))
        values = res.get(timeout=120)
    assert values == [parent] * 4


def test_fork_while_another_thread_builds_a_thread_pool_does_not_hang() -> None:
    """Regression (session 37): a fork while another thread was inside the core's pool cache (building
    a pool for a new thread count) copied its held lock into the child, whose first scoring call then
    waited forever (2 of 13 children hung). The core's fork handlers take the lock around the fork."""
    import os
    import signal
    import threading

    scene = junction_scene(steps=5)
    kw = scene.score_kwargs()
    stop = threading.Event()

    def churn() -> None:
        k = 0
        while not stop.is_set():  # more thread counts than the cache keeps: most calls build a pool
            score_candidates(**kw, num_threads=1 + k % 12)
            k += 1

    thread = threading.Thread(target=churn, daemon=True)
    thread.start()
    hung = 0
    try:
        for _ in range(30):
            pid = os.fork()
            if pid == 0:  # pragma: no cover - the child
                signal.alarm(20)
                try:
                    score_candidates(**kw, num_threads=2)
                    os._exit(0)
                except BaseException:
                    os._exit(3)
            _, status = os.waitpid(pid, 0)
            hung += not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0)
    finally:
        stop.set()
        thread.join(timeout=60)
    assert hung == 0, f"{hung} of 30 forked children did not finish"
