"""Type stubs of the compiled extension ``irpred._riskcore`` (use it through :mod:`irpred.risk`)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "score",
    "collision_probability",
    "bvn_rectangle",
    "frenet_build",
    "frenet_project",
    "feasible_yaw",
    "default_config",
    "validate_config",
    "harm_models",
    "agent_mass",
    "agent_tables",
    "default_num_threads",
    "instruction_sets",
    "MAX_NUM_THREADS",
    "AGENT_TYPES",
    "HARM_MODELS",
    "__version__",
    "RiskInputError",
    "ShapeError",
    "NonFiniteError",
    "CovarianceError",
    "RangeError",
    "UnknownNameError",
    "EmptyInputError",
    "ConfigError",
    "RiskTypeError",
    "InternalError",
]

AGENT_TYPES: list[str]
MAX_NUM_THREADS: int
HARM_MODELS: list[str]
__version__: str

# The core's errors, the binding's and those raised by irpred.risk's own checks (irpred.risk.errors.input_error)
# carry these three; ``index`` is () for a whole argument, never None.
class RiskInputError(ValueError):
    arg: str
    index: tuple[int, ...]
    rule: str

class ShapeError(RiskInputError): ...
class NonFiniteError(RiskInputError): ...
class CovarianceError(RiskInputError): ...
class RangeError(RiskInputError): ...
class UnknownNameError(RiskInputError): ...
class EmptyInputError(RiskInputError): ...
class ConfigError(RiskInputError): ...
class RiskTypeError(TypeError):
    # raised by irpred.risk's checks, with the attributes of RiskInputError
    arg: str
    index: tuple[int, ...]
    rule: str

class InternalError(RuntimeError): ...

_F64 = npt.NDArray[np.float64]

def score(
    ego_states: _F64,
    agent_means: _F64,
    agent_covs: _F64,
    agent_sizes: _F64,
    agent_types: list[int],
    *,
    agent_yaws: _F64 | None = None,
    agent_speeds: _F64 | None = None,
    mode_probs: _F64 | None = None,
    agent_masses: _F64 | None = None,
    ego_length: float = 4.5,
    ego_width: float = 1.8,
    ego_type: str = "car",
    ego_mass: float | None = None,
    dt: float = 0.1,
    road_boundary: list[_F64] | None = None,
    reference_path: _F64 | None = None,
    config: dict[str, Any] | None = None,
    num_threads: int | None = None,
    only_best: bool = False,
) -> dict[str, Any]: ...
def collision_probability(
    ego_states: _F64,
    agent_means: _F64,
    agent_covs: _F64,
    agent_sizes: _F64,
    agent_types: list[int],
    *,
    agent_yaws: _F64 | None = None,
    agent_speeds: _F64 | None = None,
    mode_probs: _F64 | None = None,
    agent_masses: _F64 | None = None,
    ego_length: float = 4.5,
    ego_width: float = 1.8,
    ego_type: str = "car",
    ego_mass: float | None = None,
    dt: float = 0.1,
    config: dict[str, Any] | None = None,
    num_threads: int | None = None,
) -> _F64: ...
def bvn_rectangle(
    lower: tuple[float, float],
    upper: tuple[float, float],
    mean: tuple[float, float],
    cov: tuple[tuple[float, float], tuple[float, float]],
) -> float: ...
def frenet_build(
    s: _F64,
    x: _F64,
    y: _F64,
    heading: _F64,
    curvature: _F64,
    end_speed: _F64,
    end_offset: _F64,
    duration: _F64,
    *,
    s0: float,
    d0: float,
    speed: float,
    acceleration: float,
    slope: float,
    blend: float,
    steps: int,
    dt: float,
    substeps: int = 4,
    num_threads: int | None = None,
) -> tuple[_F64, _F64]: ...
def frenet_project(s: _F64, x: _F64, y: _F64, points: _F64) -> tuple[_F64, _F64]: ...
def feasible_yaw(wanted: _F64, bound: _F64) -> _F64: ...
def default_config() -> dict[str, Any]: ...
def validate_config(config: dict[str, Any]) -> None: ...
def harm_models() -> dict[str, dict[str, Any]]: ...
def agent_mass(agent_type: str, length: float, width: float) -> float: ...
def agent_tables() -> dict[str, Any]: ...
def default_num_threads() -> int: ...
def instruction_sets() -> dict[str, Any]: ...
