"""The highway-env generator, run for real on tiny episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irpred.data.config import ConfigError, SceneConfig
from irpred.data.highway import HighwayConfig, generate_episode, make_env, parse_policy_mix
from irpred.data.intention import LEFT, RIGHT
from irpred.data.sampling import recording_to_scenes
from irpred.data.stats import compute_stats
from irpred.scene import MAP_TYPES


@pytest.fixture(scope="module")
def env_and_config() -> tuple[object, HighwayConfig, SceneConfig]:
    hcfg, scfg = HighwayConfig(), SceneConfig()
    return make_env(hcfg, scfg), hcfg, scfg


def test_deterministic_by_seed(env_and_config: tuple[object, HighwayConfig, SceneConfig]) -> None:
    env, hcfg, scfg = env_and_config
    a, sa = generate_episode(env, 3, hcfg, scfg)
    b, sb = generate_episode(env, 3, hcfg, scfg)
    assert sa == sb
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.crash_frame, b.crash_frame)
    other_env = make_env(HighwayConfig(seed=1), scfg)
    c, _ = generate_episode(other_env, 3, HighwayConfig(seed=1), scfg)
    assert c.states.shape != a.states.shape or not np.allclose(c.states, a.states)


def test_recording_content(env_and_config: tuple[object, HighwayConfig, SceneConfig]) -> None:
    env, hcfg, scfg = env_and_config
    rec, summary = generate_episode(env, 0, hcfg, scfg)
    rec.check()
    assert summary.steps == rec.valid.shape[1] and rec.valid[0].all()  # the AV is recorded every step
    types = {MAP_TYPES[t] for t in rec.map_chunk_type}
    assert {"lane_centerline", "road_edge"} <= types
    # 10 Hz: velocities are the backward differences of the recorded positions (causal), the first
    # frame the simulator's own velocity; speeds are plausible
    av = rec.states[0]
    backward = (av[1:, :2] - av[:-1, :2]) / scfg.dt
    np.testing.assert_allclose(av[1:, 3:5], backward, atol=1e-9)
    assert 0.0 < np.hypot(*av[0, 3:5]) < 15.0
    assert np.hypot(av[:, 3], av[:, 4]).max() < 15.0  # the intersection's speed limit is 10 m/s


def test_route_turns_are_counter_clockwise_for_left(env_and_config: tuple[object, HighwayConfig, SceneConfig]
                                                     ) -> None:
    # highway-env's picture is y-down; after the mirror, a route "left" must never look like a right turn
    env, hcfg, scfg = env_and_config
    confusions = agreements = 0
    for episode in range(3):
        rec, _ = generate_episode(env, episode, hcfg, scfg)
        for scene in recording_to_scenes(rec, scfg):
            both = scene.intention_source & (scene.intention_rule[:, 0] >= 0)
            src, rule = scene.intention[both, 0], scene.intention_rule[both, 0]
            confusions += int(((src == LEFT) & (rule == RIGHT)).sum() + ((src == RIGHT) & (rule == LEFT)).sum())
            agreements += int(((src == rule) & (src != 1)).sum())
    assert confusions == 0 and agreements > 0


@pytest.mark.parametrize("env_id", ["roundabout-v0", "merge-v0"])
def test_other_envs(env_id: str) -> None:
    hcfg = HighwayConfig(env_id=env_id, max_duration_s=6.0, post_terminal_s=1.0)
    scfg = SceneConfig()
    rec, _ = generate_episode(make_env(hcfg, scfg), 0, hcfg, scfg)
    scenes = recording_to_scenes(rec, scfg)
    assert scenes and all(s.meta.source == f"highway:{env_id}" for s in scenes)
    assert all(s.map_mask.any() for s in scenes)


def test_policy_mix_validation() -> None:
    assert parse_policy_mix("yield=0.5, random=0.5") == {"yield": 0.5, "random": 0.5}
    with pytest.raises(ConfigError, match="must read NAME=WEIGHT"):
        parse_policy_mix("yield")
    with pytest.raises(ConfigError, match="unknown policies"):
        HighwayConfig(policy_mix={"reckless": 1.0})
    with pytest.raises(ConfigError, match="env_id"):
        HighwayConfig(env_id="parking-v0")
    # Regression (session 31): an infinite duration and a negative seed were accepted
    with pytest.raises(ConfigError, match="max_duration_s must be > 0 and finite"):
        HighwayConfig(max_duration_s=float("inf"))
    with pytest.raises(ConfigError, match="seed must be an integer >= 0"):
        HighwayConfig(seed=-1)


def test_small_benchmark_has_both_classes(small_highway_cache: Path) -> None:
    stats = compute_stats(small_highway_cache)["splits"]["all"]
    assert 150 <= stats["samples"] <= 600
    assert 0 < stats["accident"] < stats["samples"]
    assert all(stats["lateral"].get(c, 0) > 0 for c in ("left", "straight", "right"))
    assert stats["episodes"] == 12 and 0 < stats["episodes_any_crash"] <= 12
