"""Every tunable of the scene format in one place: sizes, rates, caps and intention thresholds.

``SceneConfig`` is the single source of truth for H, T, dt, the sample stride, the agent/map caps and
the intention-labelling thresholds (spec section 1). It loads from YAML or TOML so experiments change
it without touching code, and it validates on construction so a bad file fails early and by name.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from irpred.config_files import ConfigFileError, read_config_file


class SceneConfigError(ValueError):
    """A scene-data configuration value or file breaks a rule; the message names the file, key and
    rule."""


#: The former name, kept for importers (``irpred.SceneConfigError`` is the exported one).
ConfigError = SceneConfigError


#: The most steps, agents or polylines a SceneConfig may ask for.
MAX_SCENE_COUNT = 100_000


@dataclass(frozen=True)
class SceneConfig:
    """Sizes and thresholds shared by every data source, the predictor and the evaluation."""

    dt: float = 0.1  # [s] step of history and future (10 Hz)
    history_steps: int = 20  # H: 2 s at 10 Hz, the current step last
    future_steps: int = 50  # T: 5 s at 10 Hz
    sample_stride_s: float = 0.5  # one sample every 0.5 s of a recording
    min_future_steps: int = 10  # the AV needs at least this much future for a sample to be kept
    max_agents: int = 32  # N cap, nearest to the AV first (the AV is always slot 0)
    max_polylines: int = 64  # P cap, nearest to the AV first
    points_per_polyline: int = 20  # S
    map_point_spacing: float = 1.0  # [m] resampling step of map polylines before chunking
    map_radius: float = 80.0  # [m] polylines farther than this from the AV are dropped
    # intention thresholds (spec section 1)
    lateral_yaw_threshold: float = math.pi / 6  # [rad] heading change for left/right
    stationary_speed: float = 2.0  # [m/s] below this max speed ...
    stationary_displacement: float = 3.0  # [m] ... and this displacement an agent is "straight"
    longitudinal_accel_threshold: float = 0.5  # [m/s^2] +- band of "constant"
    min_label_steps: int = 10  # fewer valid future steps than this: intention -1 (too short)
    # accident samples: the window ends within this many seconds before a crash
    accident_window_s: float = 2.0
    # DeepAccident recordings stop at the impact; highway-env keeps simulating after it (so that accident
    # samples have futures), but a current step at or after the AV's own crash is not a sample
    samples_after_av_crash: bool = False

    def __post_init__(self) -> None:
        positive_float = ("dt", "sample_stride_s", "map_point_spacing", "map_radius",
                          "lateral_yaw_threshold", "stationary_speed", "stationary_displacement",
                          "longitudinal_accel_threshold", "accident_window_s")
        for name in positive_float:
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
                raise ConfigError(f"SceneConfig.{name} must be a positive finite number, got {value!r}")
        positive_int = ("history_steps", "future_steps", "min_future_steps", "max_agents",
                        "max_polylines", "points_per_polyline", "min_label_steps")
        for name in positive_int:
            value = getattr(self, name)
            # the bound: history_steps 1e29 failed as numpy's "Maximum allowed dimension exceeded" after
            # the cache's index.json was written (session 32); 100,000 steps are hours of a recording
            if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= MAX_SCENE_COUNT:
                raise ConfigError(f"SceneConfig.{name} must be an integer in [1, {MAX_SCENE_COUNT}], got {value!r}")
        # "false" (a truthy string), 2 or None were taken as they came and read by truth value (session 37)
        if not isinstance(self.samples_after_av_crash, bool):
            raise ConfigError(f"SceneConfig.samples_after_av_crash must be true or false (a bool), "
                              f"got {self.samples_after_av_crash!r}")
        if self.points_per_polyline < 2:
            raise ConfigError("SceneConfig.points_per_polyline must be >= 2 (a polyline needs two points)")
        if self.min_future_steps > self.future_steps:
            raise ConfigError(
                f"SceneConfig.min_future_steps ({self.min_future_steps}) must be <= future_steps ({self.future_steps})")
        if self.min_label_steps > self.future_steps:
            raise ConfigError(
                f"SceneConfig.min_label_steps ({self.min_label_steps}) must be <= future_steps ({self.future_steps})")
        if self.stride_steps < 1 or abs(self.stride_steps * self.dt - self.sample_stride_s) > 1e-6:
            raise ConfigError(
                f"SceneConfig.sample_stride_s ({self.sample_stride_s}) must be a whole multiple of dt ({self.dt})")

    @property
    def stride_steps(self) -> int:
        """The sample stride in steps of dt."""
        return int(round(self.sample_stride_s / self.dt))

    @property
    def accident_window_steps(self) -> int:
        return int(round(self.accident_window_s / self.dt))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<dict>") -> SceneConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: the scene config must be a mapping, got {type(data).__name__}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"{source}: unknown scene config key(s) {unknown}; known keys: {sorted(known)}")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            default = getattr(cls, key)
            # YAML writes 10 for 10.0: accept ints for float fields, never floats for int fields
            if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            kwargs[key] = value
        try:
            return cls(**kwargs)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None

    @classmethod
    def load(cls, path: str | Path) -> SceneConfig:
        """Load from a ``.yaml``/``.yml``, ``.toml`` or ``.json`` file; a ``scene`` table is used if present."""
        path = Path(path)
        # .json as every other config file of the package (README, "What is in it"); refused before session 33
        if path.suffix not in (".yaml", ".yml", ".toml", ".json"):
            raise ConfigError(f"{path}: scene config must be .yaml, .yml, .toml or .json, got {path.suffix!r}")
        try:
            data = read_config_file(path)
        except ConfigFileError as exc:
            raise ConfigError(f"scene config {exc}") from None
        if isinstance(data, dict) and isinstance(data.get("scene"), dict):
            # Other sections may sit beside the table, scene fields may not: until session 39 they were
            # dropped without a word (history_steps: 10 next to scene: {...} kept 20).
            beside = sorted(set(data) & {f.name for f in fields(cls)})
            if beside:
                raise ConfigError(f"{path}: scene config key(s) {beside} beside the 'scene' table would be "
                                  f"ignored; put them inside it")
            data = data["scene"]
        return cls.from_dict(data, source=str(path))
