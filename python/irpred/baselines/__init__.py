"""Baselines of the paper's evaluation, each a ``torch.nn.Module`` with ``forward(batch) -> Prediction``.

Every model here takes the collated batch IR-Pred takes (:func:`irpred.scene.collate_scenes`) and
returns the same :class:`irpred.model.Prediction` (single-mode models with K = 1), so that one trainer
(:func:`irpred.training.train`), one loss and one evaluation serve them all. ``model.arch`` in the
experiment config names the network (:data:`ARCHITECTURES`):

- physics (no parameters, nothing to train; covariances grown from each agent's own history
  residuals): ``cv`` constant velocity, ``ca`` constant acceleration, ``ctrv`` constant turn rate and
  velocity — :mod:`irpred.baselines.physics`;
- learned, written compactly after their papers: ``s-lstm`` (Social LSTM, social pooling grid),
  ``sgan`` / ``sgan-p`` (Social GAN without / with its pooling module), ``pishgu`` (attentive graph
  network + CNN decoder), ``dipp`` (DIPP's prediction network: LSTM encoders, agent-agent and
  agent-map transformer over absolute poses, K modes, no intention and no risk stage — IR-Pred's
  network with those parts off, as the seed paper describes its own model as DIPP plus them).

A model may define ``auxiliary_loss(pred, batch) -> Tensor`` (added to the training objective; the
GAN's adversarial terms) and sets ``trainable = False`` when it has nothing to learn.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from torch import nn

from irpred.model.config import ARCHITECTURE_NAMES, ModelConfig

__all__ = ["ARCHITECTURES", "build_model", "is_trainable"]

# name -> "module:class"; imported on first use so that `import irpred` stays light
ARCHITECTURES: dict[str, str] = {
    "irpred": "irpred.model.net:IRPred",
    "cv": "irpred.baselines.physics:ConstantVelocity",
    "ca": "irpred.baselines.physics:ConstantAcceleration",
    "ctrv": "irpred.baselines.physics:ConstantTurnRateVelocity",
    "s-lstm": "irpred.baselines.social_lstm:SocialLSTM",
    "sgan": "irpred.baselines.sgan:SocialGAN",
    "sgan-p": "irpred.baselines.sgan:SocialGANPooling",
    "pishgu": "irpred.baselines.pishgu:Pishgu",
    "dipp": "irpred.baselines.dipp:DIPPPredictor",
}
assert tuple(ARCHITECTURES) == ARCHITECTURE_NAMES, "irpred.model.config.ARCHITECTURE_NAMES is the list"


def model_class(arch: str) -> Callable[[ModelConfig], nn.Module]:
    """The class that ``model.arch == arch`` builds."""
    if arch not in ARCHITECTURES:
        raise ValueError(f"model.arch must be one of {', '.join(ARCHITECTURES)}, got {arch!r}")
    module, name = ARCHITECTURES[arch].split(":")
    cls: Callable[[ModelConfig], nn.Module] = getattr(importlib.import_module(module), name)
    return cls


def build_model(config: ModelConfig) -> nn.Module:
    """The network ``config.arch`` names, built from ``config``."""
    return model_class(config.arch)(config)


def is_trainable(model: nn.Module) -> bool:
    """Whether ``model`` has anything to train (the physics baselines do not)."""
    return bool(getattr(model, "trainable", True)) and any(p.requires_grad for p in model.parameters())
