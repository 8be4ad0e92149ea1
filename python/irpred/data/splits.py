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
    # written so that a NaN share fails (it passed the sum test and failed as "cannot convert float NaN
    # to integer" below, session 32)
    if set(fractions) != set(SPLITS) or not all(0 <= f <= 1 for f in fractions.values()) \
            or not abs(sum(fractions.values()) - 1.0) <= 1e-9:
        raise ValueError(f"split fractions must give {SPLITS} non-negative shares summing to 1, got {dict(fractions)}")
    # surrogateescape: a file name with undecodable bytes (held as surrogates) failed to encode
    unique = sorted(set(groups),
                    key=lambda g: hashlib.sha256(f"{seed}:{g}".encode("utf-8", "surrogateescape")).hexdigest())
    n = len(unique)
    n_train = round(fractions["train"] * n)
    n_val = round(fractions["val"] * n)
    wanted = {k: fractions[k] > 0 for k in SPLITS}
    if n >= sum(wanted.values()):  # every split with a share gets at least one group when there are enough
        # (a share of 0 stays empty: {"train": 1, "val": 0, "test": 0} gave val and test a group each)
        n_train = min(max(n_train, int(wanted["train"])), n - wanted["val"] - wanted["test"])
        n_val = min(max(n_val, int(wanted["val"])), n - n_train - wanted["test"])
    if not wanted["test"] and n_train + n_val < n:
        # test takes what train and val leave, so a share of 0 got the groups both roundings left over
        # ({"train": 0.5, "val": 0.5, "test": 0} put 1 of 5 groups in test, session 38): they go to the
        # split further below its share (train on a tie)
        if fractions["train"] * n - n_train >= fractions["val"] * n - n_val:
            n_train = n - n_val
        else:
            n_val = n - n_train
    out: dict[str, str] = {}
    for i, group in enumerate(unique):
        out[group] = "train" if i < n_train else "val" if i < n_train + n_val else "test"
    return out
