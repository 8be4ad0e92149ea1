"""irpred: intention-based, risk-aware trajectory prediction with a Rust ethical-risk core.

Entry points:

- :func:`irpred.score_candidates` — score candidate ego trajectories by ethical risk (Rust core).
- :func:`irpred.collision_probability` — the (C, N, M, T) collision probabilities alone.
- :class:`irpred.RiskConfig` — every tunable of the risk model, validated on construction.
- :mod:`irpred.risk.torch_twin` — the differentiable torch twin of the risk model (training loss).
- :mod:`irpred.scene` / :mod:`irpred.data` — the scene format and the data sources.
- :class:`irpred.Planner` / :mod:`irpred.planning` — the real-time planning loop: predictor -> candidate
  lattice -> risk core -> the trajectory the car drives; :class:`irpred.HighwayPlannerPolicy` drives
  highway-env in closed loop.

Submodules are imported lazily, so ``import irpred`` stays cheap (torch is only loaded when a torch
part is used).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> submodule that defines it ("module:attribute" where the public name differs)
_EXPORTS: dict[str, str] = {
    # risk core (issue 2)
    "AGENT_TYPES": "irpred.risk",
    "HARM_MODELS": "irpred.risk",
    "RiskConfig": "irpred.risk",
    "RiskScores": "irpred.risk",
    "AgentPredictions": "irpred.risk",
    "Validity": "irpred.risk",
    "DEFAULT_EGO_SIZE": "irpred.risk",
    "RiskInputError": "irpred.risk",
    "collision_probability": "irpred.risk",
    "score_candidates": "irpred.risk",
    # differentiable torch twin of the risk model (issue 3)
    "risk_loss": "irpred.risk.torch_twin",
    "RiskTerms": "irpred.risk.torch_twin",
    # scenes and data (issue 3)
    "Scene": "irpred.scene",
    "collate_scenes": "irpred.scene",
    "SceneConfig": "irpred.data.config",
    "SceneDataset": "irpred.data.dataset",
    # predictor (issue 4)
    "Predictor": "irpred.predictor",
    "ScenePrediction": "irpred.predictor",
    "IRPred": "irpred.model",
    "load_config": "irpred.model",
    # planning: the closed loop (issue 8)
    "Planner": "irpred.planning",
    "Plan": "irpred.planning",
    "LatticeConfig": "irpred.planning",
    "ConstantVelocityPredictor": "irpred.planning",
    "PlanningError": "irpred.planning",
    "HighwayPlannerPolicy": "irpred.planning.highway",
    "make_drive_env": "irpred.planning.highway",
    # every error class the package raises, so `except irpred.ShapeError` works without knowing the
    # submodule; the risk core's (all RiskInputError or RiskTypeError, see irpred.risk) first
    "ShapeError": "irpred.risk",
    "NonFiniteError": "irpred.risk",
    "CovarianceError": "irpred.risk",
    "RangeError": "irpred.risk",
    "UnknownNameError": "irpred.risk",
    "EmptyInputError": "irpred.risk",
    "ConfigError": "irpred.risk",  # a RiskConfig field (the README's list of risk errors)
    "RiskTypeError": "irpred.risk",
    "InternalError": "irpred.risk",
    "PrecisionWarning": "irpred.risk",  # float32 positions too coarse for 1 cm (a UserWarning)
    # the two other config errors share the class name ConfigError in their modules
    "ExperimentConfigError": "irpred.model.config:ExperimentConfigError",
    "SceneConfigError": "irpred.data.config:SceneConfigError",
    "CheckpointError": "irpred.training.checkpoint",
    "BatchError": "irpred.model.net",
    "SceneError": "irpred.scene",
    "ShardError": "irpred.data.shards",
    "CacheError": "irpred.data.cache",
    "ShardBuildError": "irpred.data.cache",
    "DeepAccidentFormatError": "irpred.data.deepaccident",
    "RestrictedPickleError": "irpred.data.restricted_pickle",
    "ConfigFileError": "irpred.config_files",  # a YAML / JSON / TOML file that cannot be read
}

__all__ = sorted([*_EXPORTS, "__version__"])

# For type checkers, as explicit re-exports ("X as X"): a plain import is no export under mypy's
# no_implicit_reexport (--strict), where `irpred.score_candidates` was "not explicitly exported"
# until session 39 (the dynamic __all__ is invisible to them).
if TYPE_CHECKING:  # pragma: no cover
    from irpred.data.config import SceneConfig as SceneConfig
    from irpred.data.dataset import SceneDataset as SceneDataset
    from irpred.risk import AGENT_TYPES as AGENT_TYPES
    from irpred.risk import HARM_MODELS as HARM_MODELS
    from irpred.risk import AgentPredictions as AgentPredictions
    from irpred.risk import RiskConfig as RiskConfig
    from irpred.risk import RiskInputError as RiskInputError
    from irpred.risk import RiskScores as RiskScores
    from irpred.risk import collision_probability as collision_probability
    from irpred.risk import score_candidates as score_candidates
    from irpred.scene import Scene as Scene
    from irpred.scene import collate_scenes as collate_scenes


def __getattr__(name: str) -> Any:
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'irpred' has no attribute {name!r}")
    module, _, attribute = target.partition(":")
    value = getattr(importlib.import_module(module), attribute or name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
