"""DIPP's prediction network (Huang et al., "Differentiable Integrated Motion Prediction and Planning",
MCZhi/DIPP; no planner): LSTM history encoders per agent type, a polyline map encoder, agent-map
cross-attention and a 2-layer agent-agent transformer with **no relative-position encoding** (geometry
enters as absolute AV-frame poses), and K joint modes decoded as offsets from each agent's current pose
with joint-mode scores.

The seed paper describes its own model as DIPP plus a relative position encoder, an intention module
and a risk stage, so this baseline is IR-Pred's network (:class:`irpred.model.IRPred`) with exactly
those parts off: ``use_relative_encoding``, ``use_intention``, the kinematic decoder and the velocity
prior (DIPP's decoder adds position offsets to the current pose), the AV embedding and the sigma
calibration; it is never trained with the risk stage (``irpred report`` sets ``loss.use_risk: false``).
Differences from DIPP kept on purpose: the per-step Gaussian head (DIPP predicts no covariance; the
risk core and the calibration metrics need one, and the NLL term trains it as it trains every model
here), K = ``model.num_modes`` (DIPP: 3; every model of the report has the same K) and polyline maps
from our scene format instead of Waymo lanes and crosswalks.
"""

from __future__ import annotations

import dataclasses

from irpred.model.config import ModelConfig
from irpred.model.net import IRPred

__all__ = ["DIPP_OVERRIDES", "DIPPPredictor"]

# the ModelConfig switches that make IR-Pred's network DIPP's
DIPP_OVERRIDES: dict[str, object] = {"use_relative_encoding": False, "use_intention": False, "kinematic": False,
                                     "velocity_prior": False, "av_embedding": False, "sigma_calibration": False}


class DIPPPredictor(IRPred):
    """IR-Pred's network with :data:`DIPP_OVERRIDES` applied to ``config`` (``self.config`` holds them)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__(dataclasses.replace(config, **DIPP_OVERRIDES))  # type: ignore[arg-type]
