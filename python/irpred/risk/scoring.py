"""Ethical-risk scoring of candidate ego trajectories: the Python face of the Rust core.

:func:`score_candidates` is what planners call in their hot loop; :func:`collision_probability`
returns the per-(candidate, agent, mode, step) probabilities alone; :class:`RiskConfig` holds every
tunable. The maths is ``shared/spec/risk-model.md``; this module only normalises inputs (shapes,
dtypes, names) and wraps the results. Validation of values (finite, PSD covariances, probabilities,
sizes) happens once, in the core, before any work starts; every error is a subclass of
:class:`RiskInputError` (a ``ValueError``) or :class:`RiskTypeError` (a ``TypeError``) whose message
names the argument, the index and the rule.

The GIL is released while the core runs, so Python threads can score in parallel; the core's own
thread pool has ``num_threads`` threads (argument, else ``IRPRED_NUM_THREADS``, else the CPU count; at
most :data:`MAX_NUM_THREADS`) and is rebuilt in a child process after ``fork()``. A large call from the
main thread runs on a helper thread so that Ctrl-C raises ``KeyboardInterrupt`` at once (the core's
work itself cannot be cancelled mid-call; it finishes in the background). float32 positions too far
from the origin to hold 1 cm raise a :class:`PrecisionWarning`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import inspect
import operator
import re
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from irpred import _riskcore
from irpred.risk.agents import (
    AGENT_TYPES,
    FLOAT32_POSITION_RESOLUTION_M,
    AgentPredictions,
    CoarseFloat32,
    PrecisionWarning,
    one_mode_keywords,
    one_mode_view,
    resolve_agents,
    warn_coarse,
)
from irpred.risk.agents import float_array as _float_array
from irpred.risk.errors import input_error

__all__ = [
    "AGENT_TYPES", "DEFAULT_EGO_SIZE", "FLOAT32_POSITION_RESOLUTION_M", "HARM_MODELS", "MAX_NUM_THREADS",
    "AgentPredictions", "ConfigError", "CovarianceError", "EmptyInputError", "InternalError", "NonFiniteError",
    "PrecisionWarning", "RangeError", "RiskConfig", "RiskInputError", "RiskScores", "RiskTypeError",
    "ShapeError", "UnknownNameError", "Validity", "bvn_rectangle", "collision_probability", "instruction_sets",
    "score_candidates",
]
#: The harm models selectable in :attr:`RiskConfig.harm_model`.
HARM_MODELS: tuple[str, ...] = tuple(_riskcore.HARM_MODELS)

RiskInputError = _riskcore.RiskInputError
ShapeError = _riskcore.ShapeError
NonFiniteError = _riskcore.NonFiniteError
CovarianceError = _riskcore.CovarianceError
RangeError = _riskcore.RangeError
UnknownNameError = _riskcore.UnknownNameError
EmptyInputError = _riskcore.EmptyInputError
ConfigError = _riskcore.ConfigError
RiskTypeError = _riskcore.RiskTypeError
InternalError = _riskcore.InternalError

class Validity(enum.IntEnum):
    """The validity level of a candidate (:attr:`RiskScores.validity`), the core's codes; higher is
    better and :attr:`RiskScores.best` is chosen among the highest level present."""

    KINEMATICALLY_INVALID = 0  # speed column negative or above max_speed, or positions implying it
    OVERLAPS_AGENT = 1  # the ego box overlaps a mean agent box
    HITS_BOUNDARY = 2  # the ego box touches a road-boundary polyline
    RISK_TOO_HIGH = 3  # a risk above max_acceptable_risk
    VALID = 10
    # score_candidates(only_best=True) proved, without its risks, that it cannot be the best: a lower
    # bound of its cost (its speed and jerk terms, or all its planner terms) exceeds the best cost
    NOT_SCORED = -1


# [m] The ego's (length, width) when ``ego_size`` is omitted: the binding's defaults, read from its
# signature so that the core's value is the one definition.
_CORE_SIGNATURE = inspect.signature(_riskcore.score).parameters
DEFAULT_EGO_SIZE: tuple[float, float] = (
    float(_CORE_SIGNATURE["ego_length"].default), float(_CORE_SIGNATURE["ego_width"].default)
)

#: The largest ``num_threads`` (argument or ``IRPRED_NUM_THREADS``) a call accepts; the binding
#: refuses more with :class:`RangeError`.
MAX_NUM_THREADS: int = int(_riskcore.MAX_NUM_THREADS)

# The defaults live in the Rust core (one source of truth); the dataclass below reads them.
_DEFAULTS: dict[str, Any] = dict(_riskcore.default_config())

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class RiskConfig:
    """Every tunable of the risk model (spec ``risk-model.md``), validated on construction.

    The defaults are the core's (``irpred._riskcore.default_config()``). Use
    :func:`dataclasses.replace` to derive a variant: ``dataclasses.replace(cfg, harm_model="gidas")``.
    """

    # collision probability
    probability_mode: Literal["paper", "etp"] = _DEFAULTS["probability_mode"]
    combine: Literal["mean", "sum"] = _DEFAULTS["combine"]
    zero_cov_fallback: float = _DEFAULTS["zero_cov_fallback"]
    # skipped where provably below (counted as 0): every P within 1e-9 of the exact integral holds for
    # gates up to 1e-9 (the default 1e-10); a larger gate errs by up to the gate
    gate_probability: float = _DEFAULTS["gate_probability"]
    etp_gate_m: float = _DEFAULTS["etp_gate_m"]
    etp_length_margin_m: float = _DEFAULTS["etp_length_margin_m"]
    etp_width_margin_m: float = _DEFAULTS["etp_width_margin_m"]
    etp_maximin_as_coded: bool = _DEFAULTS["etp_maximin_as_coded"]
    stationary_threshold_m: float = _DEFAULTS["stationary_threshold_m"]
    # modes, harm
    modes: Literal["expected", "top"] = _DEFAULTS["modes"]
    harm_model: str = _DEFAULTS["harm_model"]
    # the least harm a crash with an agent is rated for either party, in [0, 1] (0: the model as it is;
    # the closed-loop drive planners take their environment's, irpred.planning.registry.DRIVE_HARM_FLOOR)
    harm_floor: float = _DEFAULTS["harm_floor"]
    # costs
    care: Literal["paper", "ego_pairs"] = _DEFAULTS["care"]
    responsiveness_exponent: float = _DEFAULTS["responsiveness_exponent"]
    responsiveness_eps: float = _DEFAULTS["responsiveness_eps"]
    w_safety: float = _DEFAULTS["w_safety"]
    w_care: float = _DEFAULTS["w_care"]
    w_responsiveness: float = _DEFAULTS["w_responsiveness"]
    # validity and selection
    max_acceptable_risk: float = _DEFAULTS["max_acceptable_risk"]
    max_speed: float = _DEFAULTS["max_speed"]
    max_acceleration: float = _DEFAULTS["max_acceleration"]
    max_curvature: float = _DEFAULTS["max_curvature"]
    w_risk: float = _DEFAULTS["w_risk"]
    w_speed: float = _DEFAULTS["w_speed"]
    desired_speed: float | None = _DEFAULTS["desired_speed"]
    w_lateral: float = _DEFAULTS["w_lateral"]
    w_jerk: float = _DEFAULTS["w_jerk"]

    def __post_init__(self) -> None:
        _riskcore.validate_config(self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (what the core receives)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RiskConfig:
        """Build from a dict (e.g. a YAML section); unknown keys raise :class:`ConfigError`, anything but a
        mapping :class:`RiskTypeError` (until session 39 None, the value of an empty YAML section, raised a
        bare TypeError, a list of pairs was a list of 'unknown fields', and keys of mixed types a TypeError
        from sorting them)."""
        if not isinstance(values, Mapping):
            raise input_error(RiskTypeError, "config",
                              f"expected a dict of RiskConfig fields, got {type(values).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known, key=lambda k: (not isinstance(k, str), str(k)))
        if unknown:
            raise input_error(ConfigError, "config", f"unknown field(s) {unknown}; known fields: {sorted(known)}")
        return cls(**values)


@dataclass(frozen=True)
class RiskScores:
    """The result of :func:`score_candidates`: NumPy arrays, one row per candidate.

    Per candidate (C,): ``cost`` (total J), ``risk_loss`` (L_risk), ``safety``, ``care``,
    ``responsiveness``, ``boundary_harm``, ``boundary_step`` (-1: no boundary hit), ``validity`` (the
    :class:`Validity` codes: 0 kinematically invalid, 1 overlaps a mean agent box, 2 hits the road boundary,
    3 risk above ``max_acceptable_risk``, 10 valid). Per (candidate, agent) (C, N): ``ego_risk`` (R_ego,j),
    ``agent_risk`` (R_obs,j), ``max_risk_step`` (the step of max H*P in the agent's most probable mode, -1
    if P is below ``gate_probability`` throughout that mode, even where another mode's P is not),
    ``max_prob``, ``max_harm`` (over every counted mode). ``best`` is the minimum-cost candidate among the
    highest validity level present. ``dt`` is the step length of the scored scene (step k, 0-based, is at
    time (k + 1) dt) and ``agent_names`` the names passed to :func:`score_candidates`, if any; both let
    :meth:`explain` speak in agents and seconds.

    ``scored`` (C,) bool is None when every candidate was scored. With
    ``score_candidates(only_best=True)`` it marks the candidates the core scored: the others have
    validity :attr:`Validity.NOT_SCORED` (-1), NaN costs, boundary harm, risks, probabilities and
    harms, and ``boundary_step`` and ``max_risk_step`` -1; ``best`` is the candidate full scoring
    chooses, and every scored row is bit for bit the full one.
    """

    cost: FloatArray
    risk_loss: FloatArray
    safety: FloatArray
    care: FloatArray
    responsiveness: FloatArray
    boundary_harm: FloatArray
    boundary_step: npt.NDArray[np.int64]
    validity: npt.NDArray[np.int32]
    ego_risk: FloatArray
    agent_risk: FloatArray
    max_risk_step: npt.NDArray[np.int64]
    max_prob: FloatArray
    max_harm: FloatArray
    best: int = field(default=0)
    dt: float = 0.1
    agent_names: tuple[str, ...] | None = None
    scored: npt.NDArray[np.bool_] | None = None

    @property
    def n_scored(self) -> int:
        """How many candidates were scored (all of them unless ``only_best=True``)."""
        return self.n_candidates if self.scored is None else int(np.count_nonzero(self.scored))

    @property
    def n_candidates(self) -> int:
        return int(self.cost.shape[0])

    @property
    def n_agents(self) -> int:
        return int(self.ego_risk.shape[1])

    def ranking(self) -> npt.NDArray[np.int64]:
        """Candidate indices from best to worst: highest validity first, then lowest cost."""
        return np.lexsort((np.arange(self.n_candidates), self.cost, -self.validity.astype(np.int64)))

    def step_time(self, step: int) -> float | None:
        """The time in seconds of a 0-based step index (None for -1, "never")."""
        return None if step < 0 else (int(step) + 1) * self.dt

    def explain(self, candidate: int) -> dict[str, Any]:
        """A readable summary of one candidate: its costs and the agent that drives its risk, by name
        (``critical_agent_name``: the given name, else ``"agent <index>"``) and by time
        (``critical_time_s``: the time of the agent's ``max_risk_step``, in its most probable mode;
        None when that mode's probability stays below ``gate_probability``, even if ``critical_prob``,
        the maximum over every mode, is not 0)."""
        # operator.index, not int(): 1.5 and True were taken as candidate 1
        try:
            if isinstance(candidate, (bool, np.bool_)):
                raise TypeError
            c = operator.index(candidate)
        except TypeError:
            raise input_error(RiskTypeError, "candidate",
                f"expected an integer index, got {type(candidate).__name__}") from None
        if not 0 <= c < self.n_candidates:
            raise input_error(RangeError, "candidate", f"must be in [0, {self.n_candidates}) (got {candidate})")
        if self.scored is not None and not self.scored[c]:
            raise input_error(RangeError, "candidate", f"{c} was not scored (only_best=True scores only the candidates "
                             f"that could be the best; the best is {self.best})")
        out: dict[str, Any] = {
            "candidate": c,
            "cost": float(self.cost[c]),
            "risk_loss": float(self.risk_loss[c]),
            "safety": float(self.safety[c]),
            "care": float(self.care[c]),
            "responsiveness": float(self.responsiveness[c]),
            "boundary_harm": float(self.boundary_harm[c]),
            "validity": int(self.validity[c]),
        }
        if self.n_agents:
            j = int(np.argmax(self.ego_risk[c] + self.agent_risk[c]))
            step = int(self.max_risk_step[c, j])
            out.update(
                critical_agent=j,
                critical_agent_name=self.agent_names[j] if self.agent_names is not None else f"agent {j}",
                critical_step=step,
                critical_time_s=self.step_time(step),
                critical_prob=float(self.max_prob[c, j]),
                critical_harm=float(self.max_harm[c, j]),
            )
        return out


# --------------------------------------------------------------------------------------- inputs


def _agent_names(agent_names: Any, n: int) -> tuple[str, ...] | None:
    if agent_names is None:
        return None
    if isinstance(agent_names, str):
        raise input_error(RiskTypeError, "agent_names", "expected a sequence of N names, got a str")
    try:
        names = tuple(agent_names)
    except TypeError:
        raise input_error(RiskTypeError, "agent_names",
            f"expected a sequence of N names, got {type(agent_names).__name__}") from None
    if len(names) != n:
        raise input_error(ShapeError, "agent_names", f"expected {n} entries (one per agent), got {len(names)}")
    for i, name in enumerate(names):
        if not isinstance(name, (str, np.str_)):
            raise input_error(RiskTypeError, ("agent_names", i), f"expected a str, got {type(name).__name__}")
    return tuple(str(name) for name in names)


def _ego_kwargs(ego_states: Any, ego_size: Any, ego_type: Any, ego_mass: float | None, dt: float,
                coarse: CoarseFloat32) -> dict[str, Any]:
    """The ego-side keyword arguments of the extension (ego states float64; size, type, mass, dt)."""
    ego = _float_array(ego_states, "ego_states", positions="xy", coarse=coarse)
    length, width = ego_length_width(ego_size)
    if not isinstance(ego_type, str):
        raise input_error(RiskTypeError, "ego_type", f"expected a type name, got {type(ego_type).__name__}")
    return dict(ego_states=ego, ego_length=length, ego_width=width, ego_type=ego_type,
                ego_mass=None if ego_mass is None else _number(ego_mass, "ego_mass"), dt=_number(dt, "dt"))


def ego_length_width(ego_size: Any) -> tuple[float, float]:
    """``ego_size`` as (length, width): a sequence of exactly two real numbers, checked as ``dt`` is (the
    core checks their range). Until session 38 any iterable of two number-like items passed, so
    ``ego_size="45"`` was a 4 m x 5 m ego, ``("4.5", "1.8")`` and ``(True, 2)`` were taken as numbers."""
    def refused() -> Exception:
        return input_error(RiskTypeError, "ego_size", f"expected (length, width) numbers, got {ego_size!r}")

    if isinstance(ego_size, (str, bytes)):
        raise refused()
    try:
        items = tuple(ego_size)
    except TypeError:
        raise refused() from None
    numbers = (int, float, np.integer, np.floating)
    if len(items) != 2 or any(isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers) for v in items):
        raise refused()
    return float(items[0]), float(items[1])


def _point(value: Any, name: str) -> tuple[float, float]:
    """Two real numbers (x, y), else a :class:`RiskTypeError` (a :class:`ShapeError` for another count)
    naming ``name``. Until session 39 ``bvn_rectangle`` read ``value[0]`` and ``value[1]``: a third entry
    was ignored, one entry raised a bare IndexError, ``"12"`` was the point (1, 2) and True was 1."""
    if isinstance(value, (str, bytes)):
        raise input_error(RiskTypeError, name, f"expected two numbers (x, y), got {value!r}")
    try:
        items = tuple(value)
    except TypeError:
        raise input_error(RiskTypeError, name, f"expected two numbers (x, y), got {type(value).__name__}") from None
    if len(items) != 2:
        raise input_error(ShapeError, name, f"expected two numbers (x, y), got {len(items)} entries")
    return _number(items[0], (name, 0)), _number(items[1], (name, 1))


def _number(value: Any, name: str | tuple[str, int]) -> float:
    """A real number (a bool is not one); the core checks its range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise input_error(RiskTypeError, name, f"expected a number, got {type(value).__name__}")
    return float(value)


def _scene_kwargs(ego_states: Any, agents: Any, agent_keywords: dict[str, Any], ego_size: Any, ego_type: Any,
                  ego_mass: float | None, dt: float, coarse: CoarseFloat32) -> tuple[dict[str, Any], AgentPredictions]:
    """The extension's scene keyword arguments of one call, and its :class:`AgentPredictions`."""
    ego = _ego_kwargs(ego_states, ego_size, ego_type, ego_mass, dt, coarse)  # first: the warning's order
    preds = resolve_agents(agents, agent_keywords, coarse)
    return {**ego, **preds.core_kwargs()}, preds


def _config_dict(config: RiskConfig | dict[str, Any] | None) -> dict[str, Any] | None:
    if config is None:
        return None
    if isinstance(config, RiskConfig):
        return config.to_dict()
    if isinstance(config, dict):
        return RiskConfig.from_dict(config).to_dict()
    raise input_error(RiskTypeError, "config", f"expected a RiskConfig or a dict, got {type(config).__name__}")


def _num_threads(num_threads: int | None) -> int | None:
    if num_threads is None:
        return None
    if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)):
        raise input_error(RiskTypeError, "num_threads", f"expected an int, got {type(num_threads).__name__}")
    if num_threads < 1:
        raise input_error(RangeError, "num_threads", f"must be >= 1 (got {num_threads})")
    if num_threads > MAX_NUM_THREADS:  # as the core words it; also keeps 2**64 from overflowing its usize
        raise input_error(RangeError, "num_threads", f"must be <= {MAX_NUM_THREADS} (got {num_threads})")
    return int(num_threads)


# Calls with at least this many (candidate, agent, mode, step) evaluations run on a helper thread while
# the main thread waits in an interruptible join, so Ctrl-C raises KeyboardInterrupt at once instead
# of when the call ends (smaller calls end before a person can press a key; the thread would cost more).
_INTERRUPTIBLE_WORK = 200_000
_INTERRUPT_POLL_S = 0.05  # [s] how often the waiting main thread wakes to run a pending signal handler


def _call_core(fn: Callable[..., Any], work: int, **kwargs: Any) -> Any:
    """``fn(**kwargs)``, interruptible by Ctrl-C when large and called from the main thread.

    The core has no cancellation point inside its scoring loop, so an interrupted call still runs to
    its end on its (non-daemon) thread and its result is dropped; the process exits after it.
    """
    if work < _INTERRUPTIBLE_WORK or threading.current_thread() is not threading.main_thread():
        return fn(**kwargs)
    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["value"] = fn(**kwargs)
        except BaseException as exc:  # handed to the caller's thread below
            outcome["error"] = exc

    worker = threading.Thread(target=target, name="irpred-riskcore-call")
    worker.start()
    # The GIL is released by the core. Wait in short slices, not one join: Ctrl-C is a process-directed
    # signal that the kernel may deliver to any thread (the worker or a core thread, under load), and
    # then only the flag is set - a blocked join would not wake up to run the handler (a CI flake).
    while worker.is_alive():
        worker.join(_INTERRUPT_POLL_S)
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


# the core's shape message (crates/riskcore/src/error.rs, RiskError::Shape)
_SHAPE_MESSAGE = re.compile(r"^(?P<arg>\w+): expected shape (?P<words>.*), got \[(?P<got>\d+(?:, \d+)*)\]$", re.S)


@contextlib.contextmanager
def _named_in_the_callers_layout(one_mode: frozenset[str]) -> Iterator[None]:
    """The core's errors name an element of the (N, M, T, ...) arrays it reads; for an array given in
    the one-mode layout (:func:`irpred.risk.agents.one_mode_keywords`) the index becomes the one of the
    array passed, M dropped (a NaN at ``means[2, 7, 1]`` of an (N, T, 2) array was named
    ``agent_means[2, 0, 7, 1]`` before session 37), and a shape error's rule and shape those of the
    one-mode layout (:func:`irpred.risk.agents.one_mode_view`; the core's (N, 1, T, ...) view before
    session 39)."""
    try:
        yield
    except ShapeError as exc:
        arg, found = getattr(exc, "arg", None), _SHAPE_MESSAGE.match(str(exc))
        if arg not in one_mode or found is None or found["arg"] != arg:
            raise
        words, got = one_mode_view(found["words"], [int(v) for v in found["got"].split(",")])
        shaped = input_error(ShapeError, arg, f"expected shape {words}, got {got}")
        shaped.rule = f"shape {words}"  # as the core's ShapeError's rule
        raise shaped from None
    except RiskInputError as exc:
        arg, index = getattr(exc, "arg", None), tuple(getattr(exc, "index", None) or ())
        old = f"{arg}[{', '.join(map(str, index))}]"
        if arg not in one_mode or len(index) < 2 or index[1] != 0 or not str(exc).startswith(old):
            raise
        new_index = (index[0], *index[2:])
        err = input_error(type(exc), arg, getattr(exc, "rule", ""))
        err.args = (f"{arg}[{', '.join(map(str, new_index))}]" + str(exc)[len(old):],)
        err.index = new_index
        raise err from None


def _work(kwargs: dict[str, Any]) -> int:
    means, ego = kwargs["agent_means"], kwargs["ego_states"]
    if means.ndim != 4 or ego.ndim != 3:
        return 0  # a shape error: the core reports it at once
    return int(ego.shape[0]) * int(np.prod(means.shape[:3]))


# ------------------------------------------------------------------------------------ functions


def score_candidates(
    ego_states: npt.ArrayLike,
    agent_means: AgentPredictions | npt.ArrayLike,
    agent_covs: npt.ArrayLike | None = None,
    agent_sizes: npt.ArrayLike | None = None,
    agent_types: Sequence[str | int] | npt.ArrayLike | None = None,
    *,
    agent_yaws: npt.ArrayLike | None = None,
    agent_speeds: npt.ArrayLike | None = None,
    mode_probs: npt.ArrayLike | None = None,
    agent_masses: npt.ArrayLike | None = None,
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE,
    ego_type: str = "car",
    ego_mass: float | None = None,
    dt: float = 0.1,
    road_boundary: Sequence[npt.ArrayLike] | None = None,
    reference_path: npt.ArrayLike | None = None,
    config: RiskConfig | dict[str, Any] | None = None,
    num_threads: int | None = None,
    agent_names: Sequence[str] | None = None,
    only_best: bool = False,
) -> RiskScores:
    """Score C candidate ego trajectories against N predicted agents (M modes, T steps).

    The agents are one :class:`AgentPredictions` (``score_candidates(ego, agents)``) or its fields as
    keyword arrays (the form below; ``agent_covs``, ``agent_sizes`` and ``agent_types`` are then
    required). Giving both is a :class:`RiskTypeError`.

    Args:
        ego_states: (C, T, 4) x, y, yaw, speed; or (C, T, 3) x, y, yaw (speed from positions and dt).
        agent_means: an :class:`AgentPredictions`, or (N, M, T, 2) predicted centres, world frame
            ((N, T, 2) for one mode).
        agent_covs: (N, M, T, 2, 2) position covariances (symmetric PSD); (N, T, 2, 2) for one mode.
        agent_sizes: (N, 2) length, width in metres.
        agent_types: N names from :data:`AGENT_TYPES` or their integer codes.
        agent_yaws, agent_speeds: (N, M, T) (or (N, T)); derived from the means when omitted.
        mode_probs: (N, M), rows summing to 1; uniform when omitted.
        agent_masses: (N,) mass overrides in kg; the type rule when omitted.
        ego_size: ego (length, width) in metres.
        ego_type: the ego's type name.
        ego_mass: ego mass override in kg.
        dt: step length in seconds; ego state t and agent state t are the same instant.
        road_boundary: polylines, each (K_i, 2); the ego box touching one is a boundary hit.
        reference_path: (K, 2) path for the lateral-offset planner term (``w_lateral``).
        config: a :class:`RiskConfig` (or a dict of its fields); defaults when omitted.
        num_threads: size of the core's thread pool; ``IRPRED_NUM_THREADS`` or the CPU count when omitted.
        agent_names: N names for :meth:`RiskScores.explain` (not used by the maths).
        only_best: score only the candidates that can be the best, what a planner's cycle needs: the
            planner terms of the cost (speed, lateral offset, jerk: no agent involved) are a lower
            bound of it, and their speed and jerk terms alone a lower bound of them, so the core goes
            through the candidates in ascending order of the speed bound, computing the planner terms
            and validity checks and then, where they can still beat the best cost found, the risks,
            and stops when the bound exceeds that cost (``riskcore::select``).
            ``best`` and every scored row are exactly those of full scoring; the others are marked in
            :attr:`RiskScores.scored`. On the recorded 4,000-candidate planning cycles 32 candidates
            were scored (``benches/README.md``, "Session 15").

    Returns:
        :class:`RiskScores`.

    The input arrays are read in place (float64 ones without a copy) while the interpreter's lock is
    released, after they were checked: another thread must not write to them during the call (an
    unchecked NaN written then is read as it is, session 32's probe). Pass a copy where they may change.
    """
    coarse: CoarseFloat32 = {}  # float32 positions too coarse for 1 cm
    agent_keywords = dict(agent_covs=agent_covs, agent_sizes=agent_sizes, agent_types=agent_types,
                          agent_yaws=agent_yaws, agent_speeds=agent_speeds, mode_probs=mode_probs,
                          agent_masses=agent_masses)
    kwargs, agents = _scene_kwargs(ego_states, agent_means, agent_keywords, ego_size, ego_type, ego_mass, dt, coarse)
    names = _agent_names(agent_names, len(agents))
    boundary = None
    if road_boundary is not None:
        if isinstance(road_boundary, np.ndarray) and road_boundary.ndim == 2:
            road_boundary = [road_boundary]  # one polyline given bare
        if isinstance(road_boundary, (str, bytes)) or not isinstance(road_boundary, (Sequence, np.ndarray)):
            raise input_error(RiskTypeError, "road_boundary",
                              f"expected a sequence of (K_i, 2) polylines, got {type(road_boundary).__name__}")
        boundary = [_float_array(p, f"road_boundary[{i}]", positions="all", coarse=coarse)
                    for i, p in enumerate(road_boundary)]
        for i, p in enumerate(boundary):
            if p.ndim != 2:  # the core's words for a 2-D one; the binding's named no polyline (session 39)
                raise input_error(ShapeError, "road_boundary",
                                  f"expected shape (K, 2) for polyline {i}, got {list(p.shape)}")
    ref = None if reference_path is None else _float_array(reference_path, "reference_path", positions="all",
                                                           coarse=coarse)
    warn_coarse(coarse)
    with _named_in_the_callers_layout(one_mode_keywords(agent_means, agent_keywords)):
        raw = _call_core(
            _riskcore.score,
            _work(kwargs),
            **kwargs,
            road_boundary=boundary,
            reference_path=ref,
            config=_config_dict(config),
            num_threads=_num_threads(num_threads),
            only_best=_flag(only_best, "only_best"),
        )
    best = int(raw.pop("best"))
    return RiskScores(**raw, best=best, dt=kwargs["dt"], agent_names=names)


def _flag(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise input_error(RiskTypeError, name, f"expected a bool, got {type(value).__name__}")
    return bool(value)


def collision_probability(
    ego_states: npt.ArrayLike,
    agent_means: AgentPredictions | npt.ArrayLike,
    agent_covs: npt.ArrayLike | None = None,
    agent_sizes: npt.ArrayLike | None = None,
    agent_types: Sequence[str | int] | npt.ArrayLike | None = None,
    *,
    agent_yaws: npt.ArrayLike | None = None,
    agent_speeds: npt.ArrayLike | None = None,
    mode_probs: npt.ArrayLike | None = None,
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE,
    ego_type: str = "car",
    dt: float = 0.1,
    config: RiskConfig | dict[str, Any] | None = None,
    num_threads: int | None = None,
) -> FloatArray:
    """The (C, N, M, T) collision probabilities of ``config.probability_mode``.

    Arguments as in :func:`score_candidates` (masses do not enter the probabilities: an
    :class:`AgentPredictions`' ``masses`` are not used).
    """
    coarse: CoarseFloat32 = {}  # float32 positions too coarse for 1 cm
    agent_keywords = dict(agent_covs=agent_covs, agent_sizes=agent_sizes, agent_types=agent_types,
                          agent_yaws=agent_yaws, agent_speeds=agent_speeds, mode_probs=mode_probs)
    kwargs, _ = _scene_kwargs(ego_states, agent_means, agent_keywords, ego_size, ego_type, None, dt, coarse)
    kwargs["agent_masses"] = None
    warn_coarse(coarse)
    with _named_in_the_callers_layout(one_mode_keywords(agent_means, agent_keywords)):
        return _call_core(
            _riskcore.collision_probability, _work(kwargs),
            **kwargs, config=_config_dict(config), num_threads=_num_threads(num_threads)
        )


def instruction_sets() -> dict[str, Any]:
    """Which build of the core's risk loop this process runs: ``{"used": name, "available": [names]}``
    with names ``baseline``, ``avx2``, ``avx512-auto`` and ``avx512`` (``avx512`` batches eight
    candidates' series integrals in every group; ``avx512-auto``, the default on AVX-512 CPUs, only in
    the groups after one that needed many exact integrals; see ``crates/riskcore/src/isa.rs``).
    Chosen once per process; the environment variable ``IRPRED_ISA`` (set before the first call) caps
    it. Every level gives bit-identical results."""
    info = _riskcore.instruction_sets()
    return {"used": str(info["used"]), "available": [str(n) for n in info["available"]]}


def bvn_rectangle(
    lower: Sequence[float], upper: Sequence[float], mean: Sequence[float], cov: npt.ArrayLike
) -> float:
    """The probability that a 2-D normal N(mean, cov) falls in the rectangle [lower, upper] (infinite
    bounds allowed). Raises :class:`CovarianceError` unless ``cov`` is symmetric positive semi-definite
    (the tolerances of :func:`score_candidates`), :class:`NonFiniteError` for a NaN or infinite mean or
    covariance entry, :class:`RangeError` for a NaN bound, :class:`ShapeError` for a point that is not two
    entries or a ``cov`` that is not 2 x 2, and :class:`RiskTypeError` for entries that are no real numbers."""
    lo, hi, mu = _point(lower, "lower"), _point(upper, "upper"), _point(mean, "mean")
    try:
        raw = np.asarray(cov)
    except (ValueError, TypeError, RuntimeError) as exc:
        raise input_error(RiskTypeError, "cov", f"cannot be converted to a float array ({exc})") from None
    if raw.dtype.kind not in "fiu":
        raise input_error(RiskTypeError, "cov", f"expected real numbers, got dtype {raw.dtype}")
    c = raw.astype(np.float64)
    if c.shape != (2, 2):
        raise input_error(ShapeError, "cov", f"expected shape (2, 2), got {c.shape}")
    return float(
        _riskcore.bvn_rectangle(
            lo, hi, mu,
            ((c[0, 0], c[0, 1]), (c[1, 0], c[1, 1])),
        )
    )
