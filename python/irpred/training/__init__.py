"""Training of IR-Pred: losses, metrics, checkpoints, the staged trainer and its CLI."""

from __future__ import annotations

from irpred.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from irpred.training.losses import LossTerms, compute_loss
from irpred.training.metrics import TrajectoryMetrics, constant_velocity
from irpred.training.trainer import TrainResult, evaluate_checkpoint, train

__all__ = [
    "CheckpointError",
    "LossTerms",
    "TrainResult",
    "TrajectoryMetrics",
    "compute_loss",
    "constant_velocity",
    "evaluate_checkpoint",
    "load_checkpoint",
    "save_checkpoint",
    "train",
]
