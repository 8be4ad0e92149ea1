"""Training of IR-Pred: losses, metrics, checkpoints, the staged trainer and its CLI.

The names below are imported lazily: every submodule but ``cli`` needs torch, and ``irpred --help``
imports ``irpred.training.cli`` (hence this package) only to build its parser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> submodule that defines it
_EXPORTS: dict[str, str] = {
    "CheckpointError": "irpred.training.checkpoint",
    "load_checkpoint": "irpred.training.checkpoint",
    "save_checkpoint": "irpred.training.checkpoint",
    "LossTerms": "irpred.training.losses",
    "compute_loss": "irpred.training.losses",
    "TrajectoryMetrics": "irpred.training.metrics",
    "constant_velocity": "irpred.training.metrics",
    "TrainResult": "irpred.training.trainer",
    "evaluate_checkpoint": "irpred.training.trainer",
    "train": "irpred.training.trainer",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from irpred.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
    from irpred.training.losses import LossTerms, compute_loss
    from irpred.training.metrics import TrajectoryMetrics, constant_velocity
    from irpred.training.trainer import TrainResult, evaluate_checkpoint, train


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'irpred.training' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
