"""Scenario-level splits: 0.7 / 0.15 / 0.15 by group, never by sample (spec section 1).

A group is the unit that must not straddle splits: a highway-env episode, or a DeepAccident scenario
name shared by its normal and accident twins. Groups are ordered by a seeded hash, so the assignment is
deterministic, independent of input order, and exact in counts (up to rounding).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping

from irpred.scene import SPLITS

SPLIT_FRACTIONS: dict[str, float] = {"train": 0.7, "val": 0.15, "test": 0.15}


def assign_splits(groups: Iterable[str], seed: int = 0,
                  fractions: Mapping[str, float] = SPLIT_FRACTIONS) -> dict[str, str]:
    """Map each distinct group to "train", "val" or "test" in the given proportions."""
    if set(fractions) != set(SPLITS) or any(f < 0 for f in fractions.values()) \
            or abs(sum(fractions.values()) - 1.0) > 1e-9:
        raise ValueError(f"split fractions must give {SPLITS} non-negative shares summing to 1, got {dict(fractions)}")
    unique = sorted(set(groups), key=lambda g: hashlib.sha256(f"{seed}:{g}".encode()).hexdigest())
    n = len(unique)
    n_train = round(fractions["train"] * n)
    n_val = round(fractions["val"] * n)
    if n >= 3:  # every split gets at least one group when there are enough
        n_train = min(max(n_train, 1), n - 2)
        n_val = min(max(n_val, 1), n - n_train - 1)
    out: dict[str, str] = {}
    for i, group in enumerate(unique):
        out[group] = "train" if i < n_train else "val" if i < n_train + n_val else "test"
    return out
