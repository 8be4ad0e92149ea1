"""The metrics' horizons (spec section 4: ADE at 1-5 s), for both accumulators
(:class:`irpred.training.metrics.TrajectoryMetrics`, :class:`irpred.evaluation.EvaluationRecords`).

A horizon h reads the future steps 1..round(h / dt). Before session 32 both clamped that to the T steps
there are, so a 3 s future reported its 3 s ADE as ``ade_4s`` and ``ade_5s``, and a horizon under half
a step read its FDE at the last step; now a horizon must be at least one step, and one beyond T is
refused at update time (:func:`horizons_within` gives the ones a future reaches).
"""

from __future__ import annotations

import math
import numbers

__all__ = ["DEFAULT_HORIZONS_S", "check_horizons", "check_horizons_fit", "horizon_steps", "horizons_within"]

#: The evaluation's horizons [s].
DEFAULT_HORIZONS_S: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0)


def _real(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def horizon_steps(horizon_s: float, dt: float) -> int:
    """The future step count of a horizon (the metrics at ``h`` read steps 1..round(h / dt))."""
    return int(round(horizon_s / dt))


def check_horizons(horizons_s: tuple[float, ...], dt: float, where: str) -> None:
    """Every horizon finite and at least one step of ``dt`` (0.04 s at 0.1 s rounded to no step, and the
    FDE at it was read at the last step instead)."""
    if not (_real(dt) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"{where}: dt must be finite and > 0, got {dt!r}")
    if not horizons_s:
        raise ValueError(f"{where}: horizons_s must not be empty")
    for h in horizons_s:
        if not (_real(h) and math.isfinite(h) and horizon_steps(h, dt) >= 1):
            raise ValueError(f"{where}: horizons_s: every horizon must be finite and at least one step "
                             f"(dt = {dt:g} s), got {h!r}")


def check_horizons_fit(horizons_s: tuple[float, ...], dt: float, future_steps: int, where: str) -> None:
    """A horizon beyond the T future steps was read at step T and reported under its own name (ade_5s of a
    3 s future was ade_3s); refused instead."""
    for h in horizons_s:
        if horizon_steps(h, dt) > future_steps:
            raise ValueError(f"{where}: horizons_s: {h:g} s is {horizon_steps(h, dt)} steps, beyond the "
                             f"T = {future_steps} future steps ({future_steps * dt:g} s); pass horizons_s "
                             f"within the future (horizons_within(T, dt))")


def horizons_within(future_steps: int, dt: float,
                    horizons_s: tuple[float, ...] = DEFAULT_HORIZONS_S) -> tuple[float, ...]:
    """The horizons of ``horizons_s`` that a T-step future reaches; the future's end alone when none
    does (a 0.7 s future: ``(0.7,)``)."""
    inside = tuple(h for h in horizons_s if horizon_steps(h, dt) <= future_steps)
    return inside or (round(future_steps * dt, 9),)
