"""The paper's evaluation: per-agent records with bootstrap intervals, the report's tables and plots.

- :mod:`irpred.evaluation.records`: :class:`EvaluationRecords` (one row per predicted agent, subsets,
  ratio-of-sums metrics with scene-bootstrap intervals), :class:`Metric`, :func:`compare` (paired);
- :mod:`irpred.evaluation.tables`: Tables I-III and the extra table as Markdown, ``results.json``, the
  target lines;
- :mod:`irpred.evaluation.plots`: ADE vs horizon, calibration, confusion matrices, example scenes.
- :mod:`irpred.evaluation.horizons`: the horizons both accumulators use (:func:`horizons_within` gives
  the ones a T-step future reaches).

Names are imported lazily (records needs torch at update time, plots matplotlib).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# public name -> submodule that defines it
_EXPORTS: dict[str, str] = {
    "EvaluationRecords": "irpred.evaluation.records",
    "Metric": "irpred.evaluation.records",
    "compare": "irpred.evaluation.records",
    "nominal_radius2": "irpred.evaluation.records",
    "margin_lines": "irpred.evaluation.tables",
    "report_comparisons": "irpred.evaluation.tables",
    "results_json": "irpred.evaluation.tables",
    "tables_markdown": "irpred.evaluation.tables",
    "plot_ade_vs_horizon": "irpred.evaluation.plots",
    "plot_calibration": "irpred.evaluation.plots",
    "plot_confusion": "irpred.evaluation.plots",
    "plot_examples": "irpred.evaluation.plots",
}

__all__ = sorted(_EXPORTS)

if TYPE_CHECKING:  # pragma: no cover
    from irpred.evaluation.plots import plot_ade_vs_horizon as plot_ade_vs_horizon
    from irpred.evaluation.plots import plot_calibration as plot_calibration
    from irpred.evaluation.plots import plot_confusion as plot_confusion
    from irpred.evaluation.plots import plot_examples as plot_examples
    from irpred.evaluation.records import EvaluationRecords as EvaluationRecords
    from irpred.evaluation.records import Metric as Metric
    from irpred.evaluation.records import compare as compare
    from irpred.evaluation.records import nominal_radius2 as nominal_radius2
    from irpred.evaluation.tables import margin_lines as margin_lines
    from irpred.evaluation.tables import report_comparisons as report_comparisons
    from irpred.evaluation.tables import results_json as results_json
    from irpred.evaluation.tables import tables_markdown as tables_markdown


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'irpred.evaluation' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__
