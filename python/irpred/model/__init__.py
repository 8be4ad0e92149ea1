"""IR-Pred model: configuration, modules and the network (spec section 3)."""

from __future__ import annotations

from irpred.model.config import (
    ConfigError,
    DataConfig,
    ExperimentConfig,
    LossConfig,
    ModelConfig,
    TrainConfig,
    load_config,
    packaged_config_path,
)
from irpred.model.net import BatchError, IRPred, Prediction, validate_batch

__all__ = [
    "BatchError",
    "ConfigError",
    "DataConfig",
    "ExperimentConfig",
    "IRPred",
    "LossConfig",
    "ModelConfig",
    "Prediction",
    "TrainConfig",
    "load_config",
    "packaged_config_path",
    "validate_batch",
]
