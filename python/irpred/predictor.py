"""Inference API: ``Predictor.from_checkpoint(path).predict(scenes)``.

Per scene, the K joint modes of every real agent (means, covariances, yaw) with the joint-mode
probabilities and the intention probabilities, in **world** coordinates (each scene's ``origin``).
Loading reads safetensors only (never unpickles); a wrong, truncated or foreign file raises
:class:`irpred.training.checkpoint.CheckpointError` with the reason.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from irpred.baselines import build_model
from irpred.model.config import ExperimentConfig
from irpred.model.net import Prediction
from irpred.prediction import ScenePrediction, symmetrize
from irpred.scene import Scene, collate_scenes
from irpred.training.checkpoint import CheckpointError, load_checkpoint, load_model_weights

__all__ = ["Predictor", "ScenePrediction", "reference_checkpoint_path"]


def reference_checkpoint_path() -> Path:
    """The shipped reference checkpoint folder (``irpred/checkpoints/reference``)."""
    return Path(__file__).resolve().parent / "checkpoints" / "reference"


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + np.pi, 2.0 * np.pi) - np.pi


class Predictor:
    """A trained IR-Pred model in eval mode on one device."""

    def __init__(self, model: nn.Module, config: ExperimentConfig, *, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config

    @classmethod
    def from_checkpoint(cls, path: str | Path = "reference", *, device: str | torch.device = "cpu") -> Predictor:
        """Load a ``.safetensors`` checkpoint (or a run folder holding ``best``/``model``/``last``);
        ``"reference"`` loads the shipped reference model."""
        p = reference_checkpoint_path() if str(path) == "reference" else Path(path)
        ckpt = load_checkpoint(p)
        model = build_model(ckpt.config.model)
        load_model_weights(model, ckpt)
        return cls(model, ckpt.config, device=device)

    @torch.inference_mode()
    def predict_batch(self, batch: dict[str, torch.Tensor]) -> Prediction:
        """Raw outputs for a collated batch (AV frame of each scene)."""
        return self.model({k: v.to(self.device) for k, v in batch.items()})

    @torch.inference_mode()
    def predict(self, scenes: Sequence[Scene] | Scene | dict[str, torch.Tensor]) -> list[ScenePrediction]:
        """Predict one scene, a list of scenes, or a collated batch (which must carry ``origin``)."""
        if isinstance(scenes, Scene):
            scenes = [scenes]
        if isinstance(scenes, dict):
            batch = scenes
            counts = [int(batch["agent_mask"].shape[1])] * int(batch["agent_mask"].shape[0])
        else:
            if not scenes:
                return []
            if not all(isinstance(s, Scene) for s in scenes):
                raise TypeError("predict: scenes must be irpred.scene.Scene objects or a collated batch dict")
            batch = collate_scenes(list(scenes))
            counts = [s.num_agents for s in scenes]
        if "origin" not in batch:
            raise ValueError("predict: the batch needs 'origin' (B, 3) to return world coordinates")
        origin = batch["origin"].to(torch.float64)
        if origin.shape != (batch["agent_mask"].shape[0], 3):
            raise ValueError(f"predict: batch['origin'] must have shape (B, 3), got {tuple(origin.shape)}")
        pred = self.predict_batch(batch)
        means = pred.means().double().cpu()
        covs = pred.covariances().double().cpu()
        yaws = pred.yaws().double().cpu()
        c, s = torch.cos(origin[:, 2]), torch.sin(origin[:, 2])
        rot = torch.stack((torch.stack((c, -s), -1), torch.stack((s, c), -1)), -2)  # (B, 2, 2)
        r5 = rot[:, None, None, None]
        world = (r5 @ means[..., None]).squeeze(-1) + origin[:, None, None, None, :2]
        # float64 and exactly symmetric: the risk core allows 1e-9 of asymmetry, the float32 network 1e-7
        world_cov = symmetrize(r5 @ covs @ r5.transpose(-1, -2))
        world_yaw = _wrap(yaws + origin[:, 2, None, None, None])
        probs = pred.mode_probs().double().cpu()
        lat = None if pred.lateral_logits is None else torch.softmax(pred.lateral_logits.double(), -1).cpu()
        lon = None if pred.longitudinal_logits is None else torch.softmax(pred.longitudinal_logits.double(), -1).cpu()
        valid = pred.valid.cpu()
        out: list[ScenePrediction] = []
        for b, n in enumerate(counts):
            v = valid[b, :n].numpy()
            nan = ~v

            def rows(x: torch.Tensor, b: int = b, n: int = n, nan: Any = nan) -> np.ndarray:
                arr = x[b, :n].numpy().copy()
                arr[nan] = np.nan
                return arr

            out.append(ScenePrediction(
                means=rows(world), covariances=rows(world_cov), yaw=rows(world_yaw),
                mode_probs=probs[b].numpy().copy(),
                lateral_probs=None if lat is None else rows(lat),
                longitudinal_probs=None if lon is None else rows(lon),
                valid=v.copy(), origin=origin[b].numpy().copy()))
        return out


__all__ += ["CheckpointError"]
