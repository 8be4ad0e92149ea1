"""The agent side of a scoring call as one frozen value: :class:`AgentPredictions`.

Every scorer of the package takes the same agent-side inputs: the predicted means, covariances,
yaws and speeds of N agents over M modes and T steps, their sizes, types, mode probabilities and
(optionally) masses. :class:`AgentPredictions` holds them once, normalised, so that
:func:`irpred.score_candidates`, :func:`irpred.collision_probability`, the torch twin
(:func:`irpred.risk_loss`) and the NumPy reference (:mod:`irpred.testing.reference_numpy`) all accept
the same object, and :meth:`irpred.ScenePrediction.agent_predictions` produces it. The keyword-array
form of those functions builds one internally, so both forms go through the same checks.

This module also holds the array normalisation those checks use (dtype, one-mode layout, type names
and codes, the float32 precision warning); :mod:`irpred.risk.scoring` uses it for the ego side.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from irpred import _riskcore
from irpred.risk.errors import input_error

__all__ = ["AGENT_TYPES", "AgentPredictions", "FLOAT32_POSITION_RESOLUTION_M", "PrecisionWarning"]

#: The road-user types, in the core's integer coding order (the one definition: the core's).
AGENT_TYPES: tuple[str, ...] = tuple(_riskcore.AGENT_TYPES)
_TYPE_CODES: dict[str, int] = {name: i for i, name in enumerate(AGENT_TYPES)}

FloatArray = npt.NDArray[np.float64]


class PrecisionWarning(UserWarning):
    """float32 positions so far from the origin that float32 cannot hold them to 1 cm.

    The core computes in float64, but the digits float32 dropped are gone before it sees them: at
    UTM-scale coordinates (5.7e6 m) float32 positions are 0.5 m apart, enough to change costs by tens
    of percent and candidates' validity levels. Pass float64 arrays or positions in a local frame.
    Strict mode is the warnings filter: ``warnings.simplefilter("error", irpred.PrecisionWarning)``
    makes it an error.
    """


#: [m] the coarsest float32 position spacing accepted without a :class:`PrecisionWarning`
FLOAT32_POSITION_RESOLUTION_M = 0.01

#: Found coarse float32 positions: argument name -> (largest |position|, its float32 spacing).
CoarseFloat32 = dict[str, tuple[float, float]]


def _coarse_float32(arr: np.ndarray, xy_columns: bool) -> tuple[float, float] | None:
    """(largest |position|, its float32 spacing) when float32 cannot resolve these positions to
    FLOAT32_POSITION_RESOLUTION_M, else None."""
    xy = arr[..., :2] if xy_columns and arr.ndim >= 1 else arr
    if xy.size == 0:
        return None
    largest = float(np.nanmax(np.abs(xy), initial=0.0))
    if not np.isfinite(largest):
        return None  # the core names the non-finite entry
    spacing = float(np.spacing(np.float32(largest)))
    return (largest, spacing) if spacing > FLOAT32_POSITION_RESOLUTION_M else None


def warn_coarse(coarse: CoarseFloat32, stacklevel: int = 3) -> None:
    """One :class:`PrecisionWarning` per call, naming every coarse argument (none when empty)."""
    if not coarse:
        return
    largest, spacing = max(coarse.values())
    warnings.warn(
        f"{', '.join(coarse)}: float32 positions up to {largest:.4g} m are only {spacing:.3g} m apart, coarser "
        f"than {FLOAT32_POSITION_RESOLUTION_M} m; pass float64 arrays or positions in a local frame (the "
        "results can change with the lost digits)",
        PrecisionWarning,
        stacklevel=stacklevel,
    )


def float_array(value: Any, name: str, positions: Literal["all", "xy"] | None = None,
                coarse: CoarseFloat32 | None = None) -> FloatArray:
    """float32/float64 arrays (any strides) or nested sequences of numbers -> native float64.

    ``positions``: the array holds positions ("all" its values, "xy" its first two columns); float32
    ones too coarse for 1 cm are recorded in ``coarse`` (name -> (largest, spacing)) for one warning."""
    if np.ma.isMaskedArray(value) and np.ma.is_masked(value):
        # the core would read the values under the mask as data (session 39: silently, before)
        raise input_error(_riskcore.RiskTypeError, name,
                          "a masked array with masked entries (fill them, or leave out what they stand for)")
    if isinstance(value, np.ndarray):
        arr = value
    elif hasattr(value, "__array__") or isinstance(value, (list, tuple)):
        try:
            arr = np.asarray(value)
        except (ValueError, TypeError, RuntimeError) as exc:  # RuntimeError: a torch tensor that requires grad
            raise input_error(_riskcore.RiskTypeError, name, f"cannot be converted to a float array ({exc})") from None
    else:
        raise input_error(_riskcore.RiskTypeError, name,
            f"expected a float32/float64 array, got {type(value).__name__}")
    if arr.dtype.kind == "f" and arr.dtype.itemsize in (4, 8):
        pass
    elif arr.dtype.kind in "iu" and not isinstance(value, np.ndarray):
        pass  # a Python list of ints is a fine way to write coordinates
    else:
        raise input_error(_riskcore.RiskTypeError, name, f"dtype must be float32 or float64, got {arr.dtype}")
    if positions is not None and coarse is not None and arr.dtype == np.float32:
        found = _coarse_float32(arr, xy_columns=positions == "xy")
        if found is not None:
            coarse[name] = found
    if arr.dtype != np.float64 or not arr.flags.aligned:
        arr = arr.astype(np.float64)  # computed in float64, as the spec says
    return arr


def type_codes(agent_types: Any, n: int, name: str = "agent_types") -> list[int]:
    """N type names (from :data:`AGENT_TYPES`) or integer codes -> their codes, checked."""
    if isinstance(agent_types, str):
        raise input_error(_riskcore.RiskTypeError, name, "expected a sequence of N type names or codes, got a str")
    if hasattr(agent_types, "__array__") and not isinstance(agent_types, np.ndarray):
        # a torch tensor of codes: its items are 0-d tensors, refused below before session 39
        try:
            agent_types = np.asarray(agent_types)
        except (ValueError, TypeError, RuntimeError) as exc:
            raise input_error(_riskcore.RiskTypeError, name, f"cannot be converted to an array ({exc})") from None
    try:
        items = list(agent_types)
    except TypeError:
        raise input_error(_riskcore.RiskTypeError, name,
            f"expected a sequence of N type names or codes, got {type(agent_types).__name__}"
        ) from None
    if len(items) != n:
        raise input_error(_riskcore.ShapeError, name, f"expected {n} entries (one per agent), got {len(items)}")
    codes: list[int] = []
    for i, item in enumerate(items):
        if isinstance(item, (str, np.str_)):
            code = _TYPE_CODES.get(str(item))
            if code is None:
                raise input_error(_riskcore.UnknownNameError, (name, i),
                    f"unknown name {str(item)!r} (allowed: {', '.join(AGENT_TYPES)})"
                )
            codes.append(code)
        elif isinstance(item, (int, np.integer)) and not isinstance(item, (bool, np.bool_)):
            if not 0 <= int(item) < len(AGENT_TYPES):
                raise input_error(_riskcore.RangeError, (name, i),
                    f"agent type code must be in [0, {len(AGENT_TYPES)}) (got {int(item)})"
                )
            codes.append(int(item))
        else:
            raise input_error(_riskcore.RiskTypeError, (name, i), f"expected a type name or int code, got {item!r}")
    return codes


# The score_candidates keyword of each field: the keyword form names its arguments in its errors.
_KEYWORDS: dict[str, str] = {
    "means": "agent_means",
    "covs": "agent_covs",
    "sizes": "agent_sizes",
    "types": "agent_types",
    "yaws": "agent_yaws",
    "speeds": "agent_speeds",
    "mode_probs": "mode_probs",
    "masses": "agent_masses",
}


def _frozen(arr: FloatArray | None, copy: bool = False) -> FloatArray | None:
    """A read-only array (a private copy with ``copy``): a value object must not change under its holder."""
    if arr is None:
        return None
    out = arr.copy() if copy else arr.view()
    out.flags.writeable = False
    return out


# The one-mode layout (M = 1 left out) of the agent arrays with an M axis: their ndim there. With
# means of that ndim, each such array given in it gets the M axis (_normalised), and the core's errors
# about it are named by the caller's index (one_mode_keywords).
ONE_MODE_NDIM: dict[str, int] = {"means": 3, "covs": 4, "yaws": 2, "speeds": 2}


def _one_mode_fields(values: dict[str, Any]) -> frozenset[str]:
    """The fields (``means``, ``covs``, ...) of raw ``values`` given in the one-mode layout."""
    if np.ndim(values["means"]) != ONE_MODE_NDIM["means"]:
        return frozenset()
    return frozenset(field for field, ndim in ONE_MODE_NDIM.items()
                     if values.get(field) is not None and np.ndim(values[field]) == ndim)


def one_mode_keywords(means: Any, keywords: dict[str, Any]) -> frozenset[str]:
    """The score_candidates keywords of the agent arrays given in the one-mode layout (``means`` the
    raw means, ``keywords`` the other raw agent arrays by keyword; none for an AgentPredictions)."""
    if isinstance(means, AgentPredictions):
        return frozenset()
    given = {"means": means, **{field: keywords.get(_KEYWORDS[field]) for field in ("covs", "yaws", "speeds")}}
    return frozenset(_KEYWORDS[field] for field in _one_mode_fields(given))


def one_mode_view(words: str, shape: Sequence[int]) -> tuple[str, list[int]]:
    """A shape rule of the (N, M, T, ...) layout (``"(N, M, T) with N = 2, M = 1, T = 50"``) and a shape
    of that layout with M = 1, as the caller who passed the one-mode layout sees them: M dropped. Until
    session 39 shape errors of such arrays showed the (N, 1, T, ...) view, not the shape passed. A
    shape whose axis 1 is not the added M = 1 is returned as it is."""
    dims = [int(v) for v in shape]
    if len(dims) < 2 or dims[1] != 1:
        return words, dims
    return words.replace("(N, M, T", "(N, T").replace(", M = 1", ""), [dims[0], *dims[2:]]


def _normalised(values: dict[str, Any], label: dict[str, str], coarse: CoarseFloat32, copy: bool) -> dict[str, Any]:
    """The fields of an :class:`AgentPredictions` from raw values: float64 arrays (copies with ``copy``,
    else read-only views that may share the caller's memory), the M axis present (a one-mode
    (N, T, ...) layout gets M = 1), types as names; errors name ``label[field]``."""
    means = float_array(values["means"], label["means"], positions="all", coarse=coarse)
    covs = float_array(values["covs"], label["covs"])
    yaws = None if values["yaws"] is None else float_array(values["yaws"], label["yaws"])
    speeds = None if values["speeds"] is None else float_array(values["speeds"], label["speeds"])
    _check_means_shape(means, label["means"])  # before N is read from it (session 39)
    if means.ndim == ONE_MODE_NDIM["means"]:  # (N, T, 2): one mode
        means = means[:, None]
        covs = covs[:, None] if covs.ndim == ONE_MODE_NDIM["covs"] else covs
        yaws = yaws[:, None] if yaws is not None and yaws.ndim == ONE_MODE_NDIM["yaws"] else yaws
        speeds = speeds[:, None] if speeds is not None and speeds.ndim == ONE_MODE_NDIM["speeds"] else speeds
    n = int(means.shape[0])
    codes = type_codes(values["types"], n, label["types"])
    probs = None if values["mode_probs"] is None else float_array(values["mode_probs"], label["mode_probs"])
    masses = None if values["masses"] is None else float_array(values["masses"], label["masses"])
    return dict(
        means=_frozen(means, copy),
        covs=_frozen(covs, copy),
        sizes=_frozen(float_array(values["sizes"], label["sizes"]), copy),
        types=tuple(AGENT_TYPES[c] for c in codes),
        yaws=_frozen(yaws, copy),
        speeds=_frozen(speeds, copy),
        mode_probs=_frozen(probs, copy),
        masses=_frozen(masses, copy),
    )


def _check_means_shape(means: FloatArray, name: str) -> None:
    """(N, M, T, 2) or one-mode (N, T, 2) means as passed (before the M axis is added), else a
    :class:`ShapeError` naming ``name`` with the shape passed. Checked before N is read from the means:
    until session 39 (T, 2) means of one agent given without its N axis were refused as
    ``agent_types: expected 12 entries (one per agent), got 1``."""
    if means.ndim not in (ONE_MODE_NDIM["means"], ONE_MODE_NDIM["means"] + 1) or means.shape[-1] != 2:
        raise input_error(_riskcore.ShapeError, name,
                          f"expected shape (N, M, T, 2) (or (N, T, 2) for one mode), got {list(means.shape)}")


def _check_layout(values: dict[str, Any], one_mode: frozenset[str] = frozenset()) -> None:
    """The shapes of normalised fields against the means' (N, M, T), with the core's wording (its check at
    scoring is the same rule; T against the ego's is left to it). Until session 38 an AgentPredictions
    with (N, M, T, 2) means took (N, T) yaws, or (N, 3) sizes, and the value failed only when scored.
    The fields of ``one_mode`` were given in the one-mode layout: their errors show the shape passed.
    The means' own shape was checked by :func:`_normalised` (``_check_means_shape``)."""
    n, m, t = (int(v) for v in values["means"].shape[:3])
    expected = {"covs": ((n, m, t, 2, 2), f"(N, M, T, 2, 2) with N = {n}, M = {m}, T = {t}"),
                "sizes": ((n, 2), f"(N, 2) with N = {n}"),
                "yaws": ((n, m, t), f"(N, M, T) with N = {n}, M = {m}, T = {t}"),
                "speeds": ((n, m, t), f"(N, M, T) with N = {n}, M = {m}, T = {t}"),
                "mode_probs": ((n, m), f"(N, M) with N = {n}, M = {m}"),
                "masses": ((n,), f"(N,) with N = {n}")}
    for key, (shape, words) in expected.items():
        value = values[key]
        if value is not None and value.shape != shape:
            got = list(value.shape)
            if key in one_mode:
                words, got = one_mode_view(words, got)
            raise input_error(_riskcore.ShapeError, key, f"expected shape {words}, got {got}")


def row_indices(rows: Sequence[int] | npt.ArrayLike, n: int, where: str) -> npt.NDArray[np.int64]:
    """Integer rows into ``n`` agents, from indices or a boolean mask of length ``n``. A mask was read as
    the indices 0 and 1, and 1.9 as 1, before session 32."""
    arr = np.asarray(rows)
    if arr.dtype == np.bool_:
        if arr.shape != (n,):
            raise ValueError(f"{where}: a boolean mask must have one entry per agent ({n}), got shape {arr.shape}")
        return np.flatnonzero(arr).astype(np.int64)
    if arr.size and arr.dtype.kind not in "iu":
        raise TypeError(f"{where}: rows must be integer indices or a boolean mask, got dtype {arr.dtype}")
    idx = arr.astype(np.int64).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise IndexError(f"{where}: rows must lie in [-{n}, {n}), got {idx.min()}..{idx.max()}")
    return idx

@dataclass(frozen=True, eq=False)
class AgentPredictions:
    """N predicted agents, M modes, T steps, world frame: the agent side of every scorer.

    Fields (after construction, float64 read-only arrays):

    - ``means`` (N, M, T, 2) predicted centres; (N, T, 2) is accepted for one mode;
    - ``covs`` (N, M, T, 2, 2) position covariances (symmetric PSD); (N, T, 2, 2) for one mode;
    - ``sizes`` (N, 2) length, width in metres;
    - ``types`` N names from :data:`irpred.AGENT_TYPES` (integer codes are accepted and stored as names);
    - ``yaws``, ``speeds`` (N, M, T) (or (N, T)), None: derived from the means;
    - ``mode_probs`` (N, M), rows summing to 1, None: uniform;
    - ``masses`` (N,) mass overrides in kg, None: the type rule of the core.

    Construction normalises once (dtypes, the one-mode layout, type names, a
    :class:`PrecisionWarning` for too coarse float32 means) and refuses what cannot be normalised
    (:class:`irpred.RiskTypeError`, unknown type names and codes) and fields whose shapes disagree
    with the means' (N, M, T) (:class:`irpred.ShapeError`); the value rules that depend on the
    ego side too (matching T, finite values, PSD covariances, probabilities, positive sizes) are the
    core's, checked before any work on every call, so they have one implementation.
    """

    means: FloatArray
    covs: FloatArray
    sizes: FloatArray
    types: tuple[str, ...]
    yaws: FloatArray | None = None
    speeds: FloatArray | None = None
    mode_probs: FloatArray | None = None
    masses: FloatArray | None = None

    def __post_init__(self) -> None:
        coarse: CoarseFloat32 = {}
        names = {f.name: f.name for f in fields(self)}
        raw = {f.name: getattr(self, f.name) for f in fields(self)}
        normalised = _normalised(raw, names, coarse, copy=True)
        _check_layout(normalised, _one_mode_fields(raw))
        for key, value in normalised.items():
            object.__setattr__(self, key, value)
        warn_coarse(coarse, stacklevel=4)  # the caller's line (-> __init__ -> __post_init__ -> here)

    @classmethod
    def _from_keywords(
        cls,
        agent_means: Any,
        agent_covs: Any,
        agent_sizes: Any,
        agent_types: Any,
        agent_yaws: Any = None,
        agent_speeds: Any = None,
        mode_probs: Any = None,
        agent_masses: Any = None,
        *,
        coarse: CoarseFloat32 | None = None,
    ) -> AgentPredictions:
        """Build from the keyword arrays of :func:`irpred.score_candidates`; errors name those keywords.

        For the scorers' keyword form: the arrays are shared with the caller, not copied (the object
        lives for one call). ``coarse`` collects too coarse float32 positions for the caller's one
        warning (none is issued here when it is given)."""
        found: CoarseFloat32 = {} if coarse is None else coarse
        raw = dict(means=agent_means, covs=agent_covs, sizes=agent_sizes, types=agent_types, yaws=agent_yaws,
                   speeds=agent_speeds, mode_probs=mode_probs, masses=agent_masses)
        out = object.__new__(cls)  # already normalised: skip __post_init__
        for key, value in _normalised(raw, _KEYWORDS, found, copy=False).items():
            object.__setattr__(out, key, value)
        if coarse is None:
            warn_coarse(found, stacklevel=3)
        return out

    # ------------------------------------------------------------------------------ views

    def __len__(self) -> int:
        return int(self.means.shape[0]) if self.means.ndim >= 1 else 0

    @property
    def num_modes(self) -> int:
        return int(self.means.shape[1]) if self.means.ndim >= 2 else 0

    @property
    def num_steps(self) -> int:
        return int(self.means.shape[2]) if self.means.ndim >= 3 else 0

    @property
    def type_codes(self) -> list[int]:
        """The types as the core's integer codes."""
        return [_TYPE_CODES[name] for name in self.types]

    def select(self, rows: Sequence[int] | npt.ArrayLike) -> AgentPredictions:
        """A subset of the agents: integer indices (in their order) or a boolean mask over the agents."""
        idx = row_indices(rows, len(self.types), "AgentPredictions.select")

        def take(arr: FloatArray | None) -> FloatArray | None:
            return None if arr is None else arr[idx]

        out = object.__new__(AgentPredictions)  # rows of normalised arrays are normalised
        for key, value in dict(means=self.means[idx], covs=self.covs[idx], sizes=self.sizes[idx],
                               types=tuple(self.types[int(i)] for i in idx), yaws=take(self.yaws),
                               speeds=take(self.speeds), mode_probs=take(self.mode_probs),
                               masses=take(self.masses)).items():
            object.__setattr__(out, key, _frozen(value) if isinstance(value, np.ndarray) else value)
        return out

    def score_kwargs(self) -> dict[str, Any]:
        """The keyword-array form of :func:`irpred.score_candidates` (absent optional fields left out)."""
        out: dict[str, Any] = dict(agent_means=self.means, agent_covs=self.covs, agent_sizes=self.sizes,
                                   agent_types=list(self.types))
        for key, keyword in (("yaws", "agent_yaws"), ("speeds", "agent_speeds"), ("mode_probs", "mode_probs"),
                             ("masses", "agent_masses")):
            value = getattr(self, key)
            if value is not None:
                out[keyword] = value
        return out

    def core_kwargs(self) -> dict[str, Any]:
        """The agent-side keyword arguments of the extension's ``score`` / ``collision_probability``."""
        return dict(agent_means=self.means, agent_covs=self.covs, agent_sizes=self.sizes,
                    agent_types=self.type_codes, agent_yaws=self.yaws, agent_speeds=self.speeds,
                    mode_probs=self.mode_probs, agent_masses=self.masses)


def resolve_agents(agents: Any, keywords: dict[str, Any], coarse: CoarseFloat32 | None = None) -> AgentPredictions:
    """The :class:`AgentPredictions` of a scorer call: ``agents`` if it is one (then no agent keyword
    may be given as well), else one built from the keyword arrays (``agents`` then being the means)."""
    if isinstance(agents, AgentPredictions):
        extra = sorted(k for k, v in keywords.items() if v is not None)
        if extra:
            raise input_error(_riskcore.RiskTypeError, ", ".join(extra),
                              "given together with an AgentPredictions, which already holds the agents")
        return agents
    if keywords.get("agent_covs") is None or keywords.get("agent_sizes") is None or keywords.get("agent_types") is None:
        missing = [k for k in ("agent_covs", "agent_sizes", "agent_types") if keywords.get(k) is None]
        raise input_error(_riskcore.RiskTypeError, ", ".join(missing),
                          "required with agent_means given as arrays (or pass an AgentPredictions)")
    return AgentPredictions._from_keywords(agents, **keywords, coarse=coarse)
