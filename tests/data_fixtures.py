"""Shared data fixtures: the small built-in benchmark, generated once per test session.

This is the "small version" of the highway benchmark (the same command as the README's
`irpred data generate highway --episodes 12 ...`), a few hundred samples.
"""

from __future__ import annotations

from pathlib import Path

import pytest

SMALL_EPISODES = 12


@pytest.fixture(scope="session")
def small_highway_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from irpred.data.config import SceneConfig
    from irpred.data.generate import generate_highway
    from irpred.data.highway import HighwayConfig

    out = tmp_path_factory.mktemp("highway_small") / "cache"
    generate_highway(out, SMALL_EPISODES, HighwayConfig(), SceneConfig(), workers=2, episodes_per_shard=3,
                     progress=False)
    return out
