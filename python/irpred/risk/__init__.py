"""The risk model: the Rust core's Python face, its constants, and its torch twin.

- :mod:`irpred.risk.scoring` — :func:`score_candidates`, :func:`collision_probability`,
  :class:`RiskConfig`, :class:`RiskScores` and the exception hierarchy (the Rust core, NumPy in and out).
- :mod:`irpred.risk.agents` — :class:`AgentPredictions`, the agent side of every scorer as one value.
- :mod:`irpred.risk.tables` — the core's constants (harm tables, masses, defaults) as Python data, for
  the Python implementations of the model.
- :mod:`irpred.risk.torch_twin` / :mod:`irpred.risk.torch_bvn` — the differentiable torch twin (the
  training loss); imported only on use, so ``import irpred.risk`` does not load torch.

Everything public of :mod:`irpred.risk.scoring` is importable from here (``irpred.risk.RiskConfig``) and
the main names from the top level (``irpred.RiskConfig``).
"""

from __future__ import annotations

from irpred import _riskcore
from irpred.risk.scoring import (
    AGENT_TYPES,
    DEFAULT_EGO_SIZE,
    FLOAT32_POSITION_RESOLUTION_M,
    HARM_MODELS,
    MAX_NUM_THREADS,
    AgentPredictions,
    ConfigError,
    CovarianceError,
    EmptyInputError,
    InternalError,
    NonFiniteError,
    PrecisionWarning,
    RangeError,
    RiskConfig,
    RiskInputError,
    RiskScores,
    RiskTypeError,
    ShapeError,
    UnknownNameError,
    Validity,
    bvn_rectangle,
    collision_probability,
    instruction_sets,
    score_candidates,
)

__all__ = [
    "AGENT_TYPES",
    "DEFAULT_EGO_SIZE",
    "FLOAT32_POSITION_RESOLUTION_M",
    "HARM_MODELS",
    "MAX_NUM_THREADS",
    "AgentPredictions",
    "ConfigError",
    "CovarianceError",
    "EmptyInputError",
    "InternalError",
    "NonFiniteError",
    "PrecisionWarning",
    "RangeError",
    "RiskConfig",
    "RiskInputError",
    "RiskScores",
    "RiskTypeError",
    "ShapeError",
    "UnknownNameError",
    "Validity",
    "_riskcore",
    "bvn_rectangle",
    "collision_probability",
    "instruction_sets",
    "score_candidates",
]
