"""Every size, switch and training setting of IR-Pred, in one validated configuration.

A configuration file (YAML) has four sections, each a dataclass below:

- ``model``: the network sizes and the ablation switches (:class:`ModelConfig`);
- ``loss``: the loss weights, ``tau`` and the stage boundary (:class:`LossConfig`);
- ``train``: optimiser, batch, epochs, seeds, clipping (:class:`TrainConfig`);
- ``data``: where the scenes come from (:class:`DataConfig`).

Unknown keys, wrong types and out-of-range values raise :class:`ConfigError` naming the key and the
rule. The packaged configs live in ``irpred/configs/*.yaml`` (``default``: DIPP-like sizes;
``reference``: the small shipped model; ``smoke``: seconds-long runs for tests).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar

from irpred.config_files import ConfigFileError, read_config_file
from irpred.data.config import SceneConfig
from irpred.scene import AGENT_TYPES, MAP_TYPES

# the networks model.arch can name (irpred.baselines.ARCHITECTURES builds them; a test checks the two agree):
# IR-Pred, the physics models and the seed paper's learned baselines
ARCHITECTURE_NAMES: tuple[str, ...] = ("irpred", "cv", "ca", "ctrv", "s-lstm", "sgan", "sgan-p", "pishgu", "dipp")

__all__ = [
    "AGENT_TYPES",
    "ConfigError",
    "DataConfig",
    "ExperimentConfig",
    "LossConfig",
    "ModelConfig",
    "TrainConfig",
    "load_config",
    "packaged_config_path",
]


INTENTION_TARGETS = ("intention", "intention_rule")  # batch keys the intention loss can train on


class ExperimentConfigError(ValueError):
    """An experiment (model / training) configuration value is missing, unknown, of the wrong type or
    out of range."""


#: The former name, kept for importers (``irpred.ExperimentConfigError`` is the exported one).
ConfigError = ExperimentConfigError


# No count in a config comes near this; 1e29 failed inside torch or itertools, naming no field (session 32).
MAX_CONFIG_INT = 2**31 - 1


def _positive_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 < value <= MAX_CONFIG_INT:
        raise ConfigError(f"{name} must be a positive integer <= {MAX_CONFIG_INT}, got {value!r}")


def _non_negative_int(name: str, value: Any) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= MAX_CONFIG_INT:
        raise ConfigError(f"{name} must be a non-negative integer <= {MAX_CONFIG_INT}, got {value!r}")


def _finite(name: str, value: Any, *, low: float | None = None, high: float | None = None,
            low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")
    if low is not None and (value <= low if low_open else value < low):
        raise ConfigError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and value > high:
        raise ConfigError(f"{name} must be <= {high}, got {value!r}")


def _bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be true or false, got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the network and the ablation switches.

    ``history_encoder_groups`` lists, per LSTM history encoder, the agent types it encodes (every type
    of ``AGENT_TYPES`` exactly once). ``use_interaction=False`` removes the agent-agent attention
    (ablation A), ``use_intention=False`` the intention heads and the fused feature Z (ablation B),
    ``use_relative_encoding=False`` replaces the relative edge features r_ij by absolute AV-frame
    poses (the DIPP-style baseline; the model is then no longer frame-invariant).
    ``map_neighbors`` is the number of nearest polylines (by point distance) each agent attends to
    (0 = all; DIPP gives each agent 10 map elements).
    ``velocity_prior=True`` makes the decoded means offsets from the constant-velocity extrapolation
    of each agent's current velocity (in its own frame). ``position_scale`` [m] and ``velocity_scale``
    [m/s] divide the network's position / size and velocity inputs, and multiply its position outputs.
    """

    # T, dt and H default to the scene format's (irpred.data.config.SceneConfig); the trainer checks the
    # data agrees. The LSTM runs over any number of steps, but its state depends on how many masked steps
    # lead the history: the shipped reference's forecasts of the same observations moved by 5-25 m when
    # the 20-step history was cut to 10 steps instead of masking its first 10 (session 38), so
    # Predictor.predict refuses scenes whose H is not history_steps (checkpoints written before the key
    # existed were trained on 20-step caches, its default).
    future_steps: int = SceneConfig.future_steps
    dt: float = SceneConfig.dt
    history_steps: int = SceneConfig.history_steps
    # which network: "irpred" (this model) or one of the baselines of irpred.baselines (ARCHITECTURES:
    # physics models and the paper's learned baselines); baselines read the shared sizes below
    # (num_modes, hidden_dim, dropout, min_sigma, max_rho, position/velocity scales) and ignore the rest
    arch: str = "irpred"
    num_modes: int = 6
    hidden_dim: int = 256
    num_heads: int = 8
    ff_dim: int = 1024
    dropout: float = 0.1
    lstm_layers: int = 2
    history_encoder_groups: tuple[tuple[str, ...], ...] = (
        ("car", "van", "truck", "bus", "unknown"),
        ("motorcycle", "cyclist"),
        ("pedestrian",),
    )
    map_point_dims: tuple[int, ...] = (128, 256)
    num_map_types: int = len(MAP_TYPES)
    category_dim: int = 16
    relative_distance_scale: float = 50.0
    num_agent_layers: int = 2
    num_map_layers: int = 1
    map_neighbors: int = 16
    intention_dim: int = 64
    decoder_dim: int = 256
    velocity_prior: bool = True
    position_scale: float = 10.0
    velocity_scale: float = 10.0
    min_sigma: float = 0.05
    max_rho: float = 0.95
    use_interaction: bool = True
    use_intention: bool = True
    use_relative_encoding: bool = True
    # the kinematic decoder (irpred.model.decoder): controls at control_knots knots integrated through a
    # unicycle; off keeps the offset decoder of earlier checkpoints (their configs lack these keys)
    kinematic: bool = False
    control_knots: int = 11
    max_accel: float = 8.0  # [m/s^2] bound of the decoded acceleration (highway-env brakes at up to ~6)
    max_turn_rate: float = 1.5  # [rad/s] bound of the decoded turn rate (a 7 m/s turn of 10 m radius: 0.7)
    # multiplies the control head's output before the tanh: a position 5 s ahead moves by ~100 m per unit
    # of the raw acceleration output, 10x the offset decoder's position_scale, so Adam's steps in function
    # space are 10x larger there unless this gain scales them down
    control_gain: float = 1.0
    # a per-(history-encoder group, speed band, step) factor on sigma, fitted after training on the
    # validation split (irpred calibrate) and stored in the checkpoint as the buffer sigma_calibration;
    # speed bands are split at calibration_speed_edges [m/s] (the agent's current speed)
    sigma_calibration: bool = False
    # a learnt embedding added to agent 0's history feature: the AV (agent 0 by the scene format) follows
    # other policies than the traffic around it, and a frame-invariant model cannot tell it apart otherwise
    av_embedding: bool = False
    calibration_speed_edges: tuple[float, ...] = (2.0, 8.0, 14.0, 22.0)

    def __post_init__(self) -> None:
        p = "model."
        if self.arch not in ARCHITECTURE_NAMES:
            raise ConfigError(f"model.arch must be one of {', '.join(ARCHITECTURE_NAMES)}, got {self.arch!r}")
        _bool(p + "kinematic", self.kinematic)
        _bool(p + "sigma_calibration", self.sigma_calibration)
        _bool(p + "av_embedding", self.av_embedding)
        edges = self.calibration_speed_edges
        for i, e in enumerate(edges):
            _finite(f"{p}calibration_speed_edges[{i}]", e, low=0.0, low_open=True)
        if any(b <= a for a, b in zip(edges, edges[1:])):
            raise ConfigError(f"model.calibration_speed_edges must increase strictly, got {edges!r}")
        _positive_int(p + "control_knots", self.control_knots)
        if self.control_knots < 2:
            raise ConfigError(f"model.control_knots must be >= 2, got {self.control_knots}")
        _finite(p + "max_accel", self.max_accel, low=0.0, low_open=True)
        _finite(p + "max_turn_rate", self.max_turn_rate, low=0.0, low_open=True)
        _finite(p + "control_gain", self.control_gain, low=0.0, low_open=True)
        for key in ("future_steps", "history_steps", "num_modes", "hidden_dim", "num_heads", "ff_dim",
                    "lstm_layers", "num_map_types", "category_dim", "num_agent_layers",
                    "intention_dim", "decoder_dim"):
            _positive_int(p + key, getattr(self, key))
        _non_negative_int(p + "num_map_layers", self.num_map_layers)
        _non_negative_int(p + "map_neighbors", self.map_neighbors)
        _finite(p + "dt", self.dt, low=0.0, low_open=True)
        _finite(p + "dropout", self.dropout, low=0.0, high=0.9)
        _finite(p + "relative_distance_scale", self.relative_distance_scale, low=0.0, low_open=True)
        _finite(p + "min_sigma", self.min_sigma, low=0.0, low_open=True)
        _finite(p + "position_scale", self.position_scale, low=0.0, low_open=True)
        _finite(p + "velocity_scale", self.velocity_scale, low=0.0, low_open=True)
        _finite(p + "max_rho", self.max_rho, low=0.0, high=0.999)
        for key in ("use_interaction", "use_intention", "use_relative_encoding", "velocity_prior"):
            _bool(p + key, getattr(self, key))
        if self.hidden_dim % self.num_heads:
            raise ConfigError(
                f"model.hidden_dim ({self.hidden_dim}) must be divisible by model.num_heads "
                f"({self.num_heads})")
        if not self.map_point_dims:
            raise ConfigError("model.map_point_dims must list at least one layer width")
        for i, d in enumerate(self.map_point_dims):
            _positive_int(f"{p}map_point_dims[{i}]", d)
        seen: list[str] = []
        for g, group in enumerate(self.history_encoder_groups):
            if not group:
                raise ConfigError(f"model.history_encoder_groups[{g}] is empty")
            for name in group:
                if name not in AGENT_TYPES:
                    raise ConfigError(
                        f"model.history_encoder_groups[{g}] names unknown agent type {name!r}; "
                        f"known: {', '.join(AGENT_TYPES)}")
                if name in seen:
                    raise ConfigError(
                        f"model.history_encoder_groups: agent type {name!r} appears twice")
                seen.append(name)
        missing = [t for t in AGENT_TYPES if t not in seen]
        if missing:
            raise ConfigError(
                f"model.history_encoder_groups must cover every agent type; missing: {missing}")

    @property
    def type_to_group(self) -> tuple[int, ...]:
        """Encoder group index for each agent type code (index into ``AGENT_TYPES``)."""
        lookup = {name: g for g, group in enumerate(self.history_encoder_groups) for name in group}
        return tuple(lookup[name] for name in AGENT_TYPES)


@dataclass(frozen=True)
class LossConfig:
    """Loss weights. L_pre = reg_weight (smooth-L1 + final_weight * final step + yaw_weight * yaw)
    + nll_weight * NLL + score_weight * CE(modes); stage 1: L = L_pre + tau L_man; from epoch
    ``risk_start_epoch`` (1-based) on, stage 2: L = L_pre + tau L_man + (1 - tau) L_risk.
    ``risk_max_agents`` (0 = all) limits the risk term to the agents nearest to the AV; ``risk_dt``
    overrides the step length passed to the risk twin (default: ``model.dt``).

    ``top1_weight`` > 0 adds, from epoch ``top1_start_epoch`` on, reg_weight * top1_weight times the
    smooth-L1 position term of the *most probable* joint mode (the detached argmax of the scores) for
    every agent: winner-takes-all trains only the mode closest to the truth, so when the scorer cannot
    tell the modes apart the mode it ranks first is a poor single prediction; this term makes the top-1
    mode a good one too (the top-1 ADE of the evaluation). 0 (the paper's losses) turns it off.

    ``restart_weight`` weights the position, final-step, yaw and NLL terms (and the top-1 ones) of the
    *restarting* agents: slower than ``restart_speed`` [m/s] at the current step and labelled
    "accelerate" by the longitudinal intention target. They are under 1 % of the agents, and a model
    trained without the weight forecasts them standing (on intersection-v0's validation split the
    shipped reference's top-1 end point is 18 m off for them, its best of 6 modes 17 m:
    ``benches/restart_errors.py``). 1 (the paper's losses) weights them as every other agent."""

    reg_weight: float = 0.5
    final_weight: float = 1.0
    yaw_weight: float = 0.5
    nll_weight: float = 0.1
    score_weight: float = 1.0
    smooth_l1_beta: float = 1.0
    tau: float = 0.5
    risk_start_epoch: int = 6
    use_risk: bool = True
    risk_dt: float | None = None
    risk_max_agents: int = 8
    top1_weight: float = 0.0
    top1_start_epoch: int = 1
    top1_nll_weight: float = 0.0  # with the top-1 term: the NLL of the top-1 mode too (the mode scored)
    # see irpred.training.losses: the NLL shapes only sigma/rho; the intention labels trained on and
    # their class weights (None: unweighted); the defaults are the paper's losses
    nll_detach_mean: bool = False
    intention_target: str = "intention"
    lateral_class_weights: tuple[float, ...] | None = None
    longitudinal_class_weights: tuple[float, ...] | None = None
    restart_weight: float = 1.0
    restart_speed: float = 2.0

    def __post_init__(self) -> None:
        p = "loss."
        _finite(p + "restart_weight", self.restart_weight, low=0.0, low_open=True)
        _finite(p + "restart_speed", self.restart_speed, low=0.0, low_open=True)
        _bool(p + "nll_detach_mean", self.nll_detach_mean)
        if self.intention_target not in INTENTION_TARGETS:
            raise ConfigError(f"loss.intention_target must be one of {INTENTION_TARGETS}, got "
                              f"{self.intention_target!r}")
        for key in ("lateral_class_weights", "longitudinal_class_weights"):
            weights = getattr(self, key)
            if weights is None:
                continue
            if len(weights) != 3:
                raise ConfigError(f"loss.{key} must list 3 weights (one per class), got {weights!r}")
            for i, w in enumerate(weights):
                _finite(f"{p}{key}[{i}]", w, low=0.0, low_open=True)
        _non_negative_int(p + "risk_max_agents", self.risk_max_agents)
        _positive_int(p + "top1_start_epoch", self.top1_start_epoch)
        for key in ("reg_weight", "final_weight", "yaw_weight", "nll_weight", "score_weight", "top1_weight",
                    "top1_nll_weight"):
            _finite(p + key, getattr(self, key), low=0.0)
        _finite(p + "smooth_l1_beta", self.smooth_l1_beta, low=0.0, low_open=True)
        _finite(p + "tau", self.tau, low=0.0, high=1.0)
        _positive_int(p + "risk_start_epoch", self.risk_start_epoch)
        _bool(p + "use_risk", self.use_risk)
        if self.risk_dt is not None:
            _finite(p + "risk_dt", self.risk_dt, low=0.0, low_open=True)


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation: Adam(lr, weight_decay), batch size per process, epochs, clipping, seeds."""

    epochs: int = 20
    batch_size: int = 32
    lr: float = 2e-4
    weight_decay: float = 3e-4
    lr_step_epochs: int = 0
    lr_gamma: float = 0.5
    grad_clip_norm: float = 5.0
    seed: int = 42
    num_workers: int = 0
    deterministic: bool = True
    select_metric: str = "ade_5s"
    num_threads: int = 0
    device: str = "auto"

    def __post_init__(self) -> None:
        p = "train."
        _positive_int(p + "epochs", self.epochs)
        _positive_int(p + "batch_size", self.batch_size)
        _finite(p + "lr", self.lr, low=0.0, low_open=True)
        _finite(p + "weight_decay", self.weight_decay, low=0.0)
        _non_negative_int(p + "lr_step_epochs", self.lr_step_epochs)
        _finite(p + "lr_gamma", self.lr_gamma, low=0.0, low_open=True, high=1.0)
        _finite(p + "grad_clip_norm", self.grad_clip_norm, low=0.0)
        _non_negative_int(p + "seed", self.seed)
        _non_negative_int(p + "num_workers", self.num_workers)
        _non_negative_int(p + "num_threads", self.num_threads)
        _bool(p + "deterministic", self.deterministic)
        if not isinstance(self.select_metric, str) or not self.select_metric:
            raise ConfigError(f"train.select_metric must be a metric name, got {self.select_metric!r}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"train.device must be auto, cpu or cuda, got {self.device!r}")


@dataclass(frozen=True)
class DataConfig:
    """Where the scenes come from.

    ``source: cache`` reads the preprocessed scene cache at ``path`` (relative paths are taken from the
    current directory) with splits ``train_split`` / ``val_split``; ``source: synthetic`` generates
    ``num_train`` / ``num_val`` small kinematic scenes deterministically from ``seed`` (tests,
    benchmarks). ``max_samples`` caps the train split and ``max_eval_samples`` the val and test splits
    (0 = all), keeping evenly spaced samples. ``path`` may name several caches separated by commas (a
    mixture, each cache capped alike); the default is the built-in benchmark's three environments.
    """

    source: str = "cache"
    path: str = "data_cache/highway/intersection-v0,data_cache/highway/roundabout-v0,data_cache/highway/merge-v0"
    train_split: str = "train"
    val_split: str = "val"
    test_split: str = "test"
    max_samples: int = 0
    max_eval_samples: int = 0
    num_train: int = 64
    num_val: int = 16
    num_agents: int = 8
    num_polylines: int = 8
    polyline_points: int = 10
    seed: int = 0

    def __post_init__(self) -> None:
        p = "data."
        if self.source not in ("cache", "synthetic"):
            raise ConfigError(f"data.source must be 'cache' or 'synthetic', got {self.source!r}")
        for key in ("path", "train_split", "val_split", "test_split"):
            if not isinstance(getattr(self, key), str) or not getattr(self, key):
                raise ConfigError(f"{p}{key} must be a non-empty string")
        for key in ("num_train", "num_val", "num_agents", "num_polylines", "polyline_points"):
            _positive_int(p + key, getattr(self, key))
        _non_negative_int(p + "max_samples", self.max_samples)
        _non_negative_int(p + "max_eval_samples", self.max_eval_samples)
        _non_negative_int(p + "seed", self.seed)


@dataclass(frozen=True)
class ExperimentConfig:
    """The four sections together; ``to_dict``/``from_dict`` round-trip exactly (JSON-safe)."""

    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    data: DataConfig = field(default_factory=DataConfig)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, raw: Any, *, source: str = "config") -> ExperimentConfig:
        if not isinstance(raw, dict):
            raise ConfigError(f"{source}: the top level must be a mapping with sections "
                              f"model, loss, train, data; got {type(raw).__name__}")
        sections = {f.name: f.type for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - set(sections))
        if unknown:
            raise ConfigError(f"{source}: unknown section(s) {unknown}; known: {sorted(sections)}")
        kinds: dict[str, type[Any]] = {"model": ModelConfig, "loss": LossConfig,
                                       "train": TrainConfig, "data": DataConfig}
        built = {name: _build(kind, raw.get(name) or {}, f"{source}: {name}")
                 for name, kind in kinds.items()}
        return cls(**built)


_T = TypeVar("_T")


def _build(kind: type[_T], raw: Any, where: str) -> _T:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(raw).__name__}")
    names = {f.name for f in dataclasses.fields(kind)}  # type: ignore[arg-type]
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(names)}")
    values = dict(raw)
    # YAML/JSON give lists; the frozen dataclasses hold tuples.
    if "history_encoder_groups" in values:
        groups = values["history_encoder_groups"]
        if not isinstance(groups, (list, tuple)) or not all(isinstance(g, (list, tuple)) for g in groups):
            raise ConfigError(f"{where}.history_encoder_groups must be a list of lists of type names")
        values["history_encoder_groups"] = tuple(tuple(g) for g in groups)
    if "map_point_dims" in values:
        dims = values["map_point_dims"]
        if not isinstance(dims, (list, tuple)):
            raise ConfigError(f"{where}.map_point_dims must be a list of integers")
        values["map_point_dims"] = tuple(dims)
    for key in ("lateral_class_weights", "longitudinal_class_weights", "calibration_speed_edges"):
        if values.get(key) is not None:
            if not isinstance(values[key], (list, tuple)):
                raise ConfigError(f"{where}.{key} must be a list of 3 numbers")
            values[key] = tuple(float(w) if isinstance(w, int) and not isinstance(w, bool) else w
                                for w in values[key])
    for key in ("max_accel", "max_turn_rate", "control_gain", "dt", "dropout", "relative_distance_scale",
                "position_scale", "velocity_scale", "min_sigma", "max_rho", "lr",
                "weight_decay", "lr_gamma", "grad_clip_norm", "tau", "reg_weight", "final_weight",
                "yaw_weight", "nll_weight", "score_weight", "top1_weight", "smooth_l1_beta", "risk_dt",
                "top1_nll_weight"):
        if isinstance(values.get(key), int) and not isinstance(values.get(key), bool):
            values[key] = float(values[key])
    return kind(**values)


def packaged_config_path(name: str) -> Path:
    """Path of a config shipped in ``irpred/configs`` (``default``, ``reference``, ``smoke``)."""
    path = Path(str(resources.files("irpred") / "configs" / f"{name}.yaml"))
    if not path.is_file():
        raise ConfigError(f"no packaged config named {name!r} (looked for {path})")
    return path


def load_config(path: str | Path) -> ExperimentConfig:
    """Read and validate a YAML, JSON (``.json``) or TOML (``.toml``) configuration file.

    ``path`` may also be the name of a packaged config (``default``, ``reference``, ``smoke``).
    """
    p = Path(path)
    if not p.exists() and p.suffix == "" and "/" not in str(path):
        p = packaged_config_path(str(path))
    if not p.is_file():
        raise FileNotFoundError(f"config file not found: {p}")
    try:
        raw = read_config_file(p)
    except ConfigFileError as exc:
        raise ConfigError(str(exc)) from None
    return ExperimentConfig.from_dict(raw if raw is not None else {}, source=str(p))
