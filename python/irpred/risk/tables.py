"""Constants of the risk model for the Python implementations (torch twin, NumPy references).

The Rust core (``crates/riskcore``) is the one source of truth and the extension is always imported:
:func:`harm_tables` and :func:`risk_defaults` read its data functions (``_riskcore.harm_models()``,
``_riskcore.default_config()``, ``_riskcore.agent_tables()``: the masses, the mass regression and the
unprotected types) and :data:`AGENT_TYPES` is the core's list; ``tests/test_rust_vs_references.py``
also checks :func:`agent_mass` against the core's function for every type.

Harm (spec section 3): each selectable model (:class:`HarmTable`) says which party model
(:class:`PartyHarm`) applies to a protected party hit by a protected one, to a protected party hit by
an unprotected one, and to an unprotected party, following the core's ``harm.rs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from irpred import _riskcore
from irpred.risk.agents import AGENT_TYPES
from irpred.risk.errors import input_error

__all__ = [
    "AGENT_TYPES", "AREA_SCHEMES", "FIXED_MASS_KG", "MIN_VEHICLE_MASS_KG", "UNPROTECTED_TYPES",
    "VEHICLE_MASS_REGRESSION", "HarmTable", "PartyHarm", "agent_mass", "build_harm_tables", "harm_coefficients",
    "harm_tables", "resolve_config", "risk_defaults", "vehicle_mass",
]

_AGENT_TABLES = _riskcore.agent_tables()
#: Types that get the vulnerable-road-user harm model (everything else is protected); from the core.
UNPROTECTED_TYPES: frozenset[str] = frozenset(_AGENT_TABLES["unprotected_types"])
#: Fixed masses in kg; car, van and unknown use :func:`vehicle_mass` from their true size (the core's).
FIXED_MASS_KG: dict[str, float] = dict(_AGENT_TABLES["fixed_mass_kg"])
#: Mass regression m = a + b (l w)^e of the reference (Geisslinger et al.), clamped below (the core's).
VEHICLE_MASS_REGRESSION: tuple[float, float, float] = tuple(_AGENT_TABLES["vehicle_mass_regression"])
#: The regression goes negative for tiny footprints; a vehicle never weighs less (the core's).
MIN_VEHICLE_MASS_KG: float = float(_AGENT_TABLES["min_vehicle_mass_kg"])

#: Impact-area classification schemes of the harm tables.
AREA_SCHEMES: tuple[str, ...] = ("none", "4sym", "4asym", "12sym", "12asym")

# Classes per scheme (alpha = impact angle in (-pi, pi], counter-clockwise = left), as the core codes them:
#   4sym:   0 front -45 < a < 45 deg, 1 side (45 <= a < 135 or -135 < a <= -45), 2 rear
#   4asym:  0 front, 1 left side 45 <= a < 135, 2 right side -135 < a <= -45, 3 rear
#   12asym: clock sectors of 30 deg, class = clock position with 12 (front) -> 0
#   12sym:  clock k and 12 - k share class min(k, 12 - k), 6 (rear) is class 6
# The coefficient names of each area class, per model of the core's table.
_AREA_KEYS: dict[str, tuple[str, tuple[str, ...]]] = {
    "lr4s": ("4sym", ("front", "side", "rear")),
    "lr4a": ("4asym", ("front", "left_side", "right_side", "rear")),
    "lr1s": ("none", ()),
    "lr12s": ("12sym", ("imp_12", "imp_1_11", "imp_2_10", "imp_3_9", "imp_4_8", "imp_5_7", "imp_6")),
    "lr12a": ("12asym", ("imp_12",) + tuple(f"imp_{k}" for k in range(1, 12))),
    "gidas": ("none", ()),
}
_REF_SPEED_KEYS: dict[str, tuple[str, tuple[str, ...]]] = {
    "ref_speed_ignore_angle": ("none", ("v_ref",)),
    "ref_speed_reduced_sym": ("4sym", ("v_ref_front", "v_ref_side", "v_ref_rear")),
}


@dataclass(frozen=True)
class PartyHarm:
    """The harm of one party as a function of its delta-v (m/s) and impact-area class.

    ``logistic``: H = sigmoid(intercept + slope dv + area_coefs[class]);
    ``ref_speed``: H = (dv / v_refs[class])^exponent below the reference speed, 1 above.
    """

    kind: str
    scheme: str = "none"
    intercept: float = 0.0
    slope: float = 0.0
    area_coefs: tuple[float, ...] = (0.0,)
    v_refs: tuple[float, ...] = ()
    exponent: float = 1.0


@dataclass(frozen=True)
class HarmTable:
    """One selectable harm model (``RiskConfig.harm_model``): which party model applies to whom."""

    name: str
    protected: PartyHarm  # protected party, crash with a protected party
    protected_vs_unprotected: PartyHarm  # protected party, crash with an unprotected party
    vulnerable: PartyHarm  # unprotected party


def _party(raw: dict[str, dict[str, float]], name: str) -> PartyHarm:
    entry = raw[name]
    if name in _REF_SPEED_KEYS:
        scheme, keys = _REF_SPEED_KEYS[name]
        return PartyHarm("ref_speed", scheme, v_refs=tuple(float(entry[k]) for k in keys),
                         exponent=float(entry["exponent"]))
    scheme, keys = _AREA_KEYS.get(name, ("none", ()))
    coefs = tuple(float(entry[k]) for k in keys) or (0.0,)
    return PartyHarm("logistic", scheme, float(entry["intercept"]), float(entry["slope"]), coefs)


def build_harm_tables(raw: dict[str, dict[str, float]]) -> dict[str, HarmTable]:
    """The selectable models from a raw coefficient table, with the core's family rules
    (``HarmModel::{protected_harm, protected_vs_unprotected_harm, unprotected_harm}``): the
    angle-free model of the family for a protected party hit by an unprotected one (LR1S, the
    angle-free reference speed, GIDAS itself), GIDAS's own pedestrian fit for unprotected parties
    under GIDAS, the logistic MAIS3+ fit otherwise."""
    vulnerable = _party(raw, "unprotected")
    tables: dict[str, HarmTable] = {}
    for name in (*_AREA_KEYS, *_REF_SPEED_KEYS):
        if name == "gidas":
            tables[name] = HarmTable(name, _party(raw, name), _party(raw, name), _party(raw, "gidas_unprotected"))
        elif name in _REF_SPEED_KEYS:
            tables[name] = HarmTable(name, _party(raw, name), _party(raw, "ref_speed_ignore_angle"), vulnerable)
        else:
            tables[name] = HarmTable(name, _party(raw, name), _party(raw, "lr1s"), vulnerable)
    return tables


def harm_coefficients() -> dict[str, dict[str, float]]:
    """The core's raw coefficient table (model -> coefficient name -> value)."""
    return {str(k): {str(c): float(v) for c, v in dict(d).items()} for k, d in dict(_riskcore.harm_models()).items()}


def harm_tables() -> dict[str, HarmTable]:
    """The selectable harm models, built from :func:`harm_coefficients`."""
    return build_harm_tables(harm_coefficients())


def risk_defaults() -> dict[str, Any]:
    """The core's config defaults (every :class:`irpred.RiskConfig` field)."""
    return dict(_riskcore.default_config())


def resolve_config(config: Any) -> dict[str, Any]:
    """Merge a ``RiskConfig``, a dict of its fields or None over the defaults. A dict is checked as
    :class:`irpred.RiskConfig` checks its fields (``ConfigError``): the torch twin and the references
    took a misspelt key (ignored), a NaN gate or a negative exponent silently (session 32)."""
    out = risk_defaults()
    if config is None:
        return out
    if isinstance(config, dict):
        unknown = sorted(set(config) - set(out))
        if unknown:
            raise input_error(_riskcore.ConfigError, "config",
                f"unknown field(s) {unknown}; known fields: {sorted(out)}")
        out.update(config)
        _riskcore.validate_config(out)
        return out
    if hasattr(config, "to_dict"):
        values = dict(config.to_dict())
    else:
        raise TypeError(f"config: expected a RiskConfig, a dict or None, got {type(config).__name__}")
    out.update({k: v for k, v in values.items() if k in out})
    return out


def vehicle_mass(length: float, width: float) -> float:
    """Mass in kg of a car, van or unknown vehicle of this true size (reference regression, clamped)."""
    a, b, e = VEHICLE_MASS_REGRESSION
    return max(MIN_VEHICLE_MASS_KG, a + b * (length * width) ** e)


def agent_mass(agent_type: str, length: float, width: float) -> float:
    """Mass in kg of a road user of this type and size (the core's type rule); the size must be finite and
    > 0, as the core's ``agent_mass`` checks it (:class:`irpred.NonFiniteError`, :class:`irpred.RangeError`;
    until session 39 a NaN size gave 100 kg here and in the core, and a negative one a TypeError here);
    an unknown type raises the core's :class:`irpred.UnknownNameError` (a plain ValueError before)."""
    if agent_type not in AGENT_TYPES:
        raise input_error(_riskcore.UnknownNameError, "agent_type",  # the core's class (a ValueError)
                          f"unknown name {agent_type!r} (allowed: {', '.join(AGENT_TYPES)})")
    for name, value in (("length", length), ("width", width)):
        if not math.isfinite(value):
            raise input_error(_riskcore.NonFiniteError, name, "value is NaN or infinite (all values must be finite)")
        if value <= 0.0:
            raise input_error(_riskcore.RangeError, name, f"must be > 0 (got {value:g})")
    if agent_type in FIXED_MASS_KG:
        return FIXED_MASS_KG[agent_type]
    return vehicle_mass(length, width)
