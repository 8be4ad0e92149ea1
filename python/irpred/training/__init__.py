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
    from irpred.training.checkpoint import CheckpointError as CheckpointError
    from irpred.training.checkpoint import load_checkpoint as load_checkpoint
    from irpred.training.checkpoint import save_checkpoint as save_checkpoint
    from irpred.training.losses import LossTerms as LossTerms
    from irpred.training.losses import compute_loss as compute_loss
    from irpred.training.metrics import TrajectoryMetrics as TrajectoryMetrics
    from irpred.training.metrics import constant_velocity as constant_velocity
    from irpred.training.trainer import TrainResult as TrainResult
    from irpred.training.trainer import evaluate_checkpoint as evaluate_checkpoint
    from irpred.training.trainer import train as train


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'irpred.training' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
