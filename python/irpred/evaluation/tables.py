"""The report's tables (the seed paper's Tables I-III plus our extra columns), results.json and the lines
that state the issue's targets (issue 12, sections 4 and 6).

Inputs are ``results[model][subset][metric] -> Metric`` (what :meth:`EvaluationRecords.compute` returns
per model) and, for the target lines, paired comparisons from :func:`report_comparisons`. A cell reads
``1.23 ±0.05``: the point estimate and the half-width of its bootstrap interval over scenes; the best
value of each column is bold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from irpred.evaluation.records import EvaluationRecords, Metric, compare

__all__ = ["CSV_FIELDS", "PAPER_TARGETS", "TableSpec", "margin_lines", "report_comparisons", "results_json",
           "table_specs", "tables_csv", "tables_csv_rows", "tables_markdown"]

Results = Mapping[str, Mapping[str, Mapping[str, Metric]]]
Comparisons = Mapping[tuple[str, str, str, str], Metric]  # (a, b, metric, subset) -> compare(a, b, ...)

#: The paper's own ADE@5s margins of IR-Pred over the best baseline (issue 12, section 6).
PAPER_TARGETS: dict[str, float] = {"normal": 0.289, "accident": 0.265}
#: Table III's cells (subset, metric); the ablation ordering is checked on each.
ABLATION_CELLS: tuple[tuple[str, str], ...] = (("normal", "ade_5s"), ("normal", "fde_5s"),
                                               ("accident", "ade_5s"), ("accident", "fde_5s"))
FULL_MODEL = "D"  # the ablation key of the full model
_NOMINAL = {"cal_1sigma": 1 - math.exp(-0.5), "cal_2sigma": 1 - math.exp(-2.0)}  # ideal coverages
_MISSING = "–"


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def _cell(m: Metric | None, *, digits: int, bold: bool = False) -> str:
    if m is None or not _finite(m.value):
        return _MISSING
    text = f"{m.value:.{digits}f}"
    if bold:
        text = f"**{text}**"
    if _finite(m.low) and _finite(m.high):
        text += f" ±{(m.high - m.low) / 2:.{digits}f}"
    return text


def _get(results: Results, model: str, subset: str, metric: str) -> Metric | None:
    return results.get(model, {}).get(subset, {}).get(metric)


def _best(values: list[Metric | None], rule: str) -> set[int]:
    """Indices of the best finite values: rule "min", "max", a nominal level ("near:<x>") or "none" (no best:
    a column no direction makes better)."""
    if rule == "none":
        return set()
    scored = [(i, m.value) for i, m in enumerate(values) if m is not None and _finite(m.value)]
    if not scored:
        return set()
    if rule == "min":
        key = [v for _, v in scored]
    elif rule == "max":
        key = [-v for _, v in scored]
    else:
        target = float(rule.split(":", 1)[1])
        key = [abs(v - target) for _, v in scored]
    best = min(key)
    return {i for (i, _), k in zip(scored, key) if k <= best + 1e-12}


def _grid(rows: Sequence[tuple[str, str]], columns: Sequence[tuple[str, str, str, str]], results: Results
          ) -> tuple[list[list[Metric | None]], list[set[int]]]:
    """The cells of ``rows`` x ``columns`` and, per column, the rows of its best value (the Markdown's bold,
    the CSV's ``best``)."""
    grid = [[_get(results, model, subset, metric) for _, subset, metric, _ in columns] for _, model in rows]
    best = [_best([grid[r][c] for r in range(len(rows))], columns[c][3]) for c in range(len(columns))]
    return grid, best


def _table(rows: Sequence[tuple[str, str]], columns: Sequence[tuple[str, str, str, str]], results: Results,
           *, digits: int = 2) -> list[str]:
    """Markdown rows: ``rows`` (label, model), ``columns`` (header, subset, metric, best rule)."""
    lines = ["| Model | " + " | ".join(c[0] for c in columns) + " |",
             "|---|" + "|".join("---:" for _ in columns) + "|"]
    grid, bold = _grid(rows, columns, results)
    for r, (label, _) in enumerate(rows):
        cells = [_cell(grid[r][c], digits=digits, bold=r in bold[c]) for c in range(len(columns))]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def _horizons(results: Results, model: str) -> list[str]:
    """The horizon suffixes ("1s", ...) of the ``ade_*`` metrics, in increasing order."""
    names = {name for metrics in results[model].values() for name in metrics}
    hs = [n[len("ade_"):] for n in names if n.startswith("ade_") and n.endswith("s")]
    return sorted(hs, key=lambda h: float(h[:-1]))


def _check_models(results: Results, models: Sequence[str]) -> None:
    missing = [m for m in models if m not in results]
    if missing:
        raise ValueError(f"tables: results lack the models {missing} (have {sorted(results)})")


@dataclass(frozen=True)
class TableSpec:
    """One table of the report: ``rows`` (label, model) x ``columns`` (header, subset, metric, best
    rule), the same cells in the Markdown and the CSV."""

    key: str  # "I", "I-FDE", "II", "III", "extra", "collisions"
    title: str
    notes: tuple[str, ...]
    rows: tuple[tuple[str, str], ...]
    columns: tuple[tuple[str, str, str, str], ...]


def table_specs(results: Results, *, labels: Mapping[str, str], baselines: Sequence[str], ours: str,
                ablations: Mapping[str, str], others: Sequence[str] = ()) -> list[TableSpec]:
    """Tables I (ADE@1..5 s, normal / accident / all; and FDE where the results have it), II (left /
    straight / right), III (ablations A-D: normal and accident ADE and FDE at the last horizon), the
    extra table (minADE, minFDE, miss rates, NLL, 1-/2-sigma coverage, intention accuracy) and the
    collisions table (brier-minFDE, the predicted and the true collision rate): what
    :func:`tables_markdown` and :func:`tables_csv` write. Arguments as theirs."""
    models = [*baselines, ours, *[m for m in others if m != ours and m not in baselines]]
    _check_models(results, [*models, *ablations.values()])

    def label(model: str) -> str:
        return labels.get(model, model)

    hs = _horizons(results, ours)
    last = hs[-1]
    rows = tuple((label(m), m) for m in models)

    def ade_blocks(subsets: Sequence[tuple[str, str]]) -> tuple[tuple[str, str, str, str], ...]:
        return tuple((f"{name} {h}", subset, f"ade_{h}", "min") for name, subset in subsets for h in hs)

    groups = (("Normal", "normal"), ("Accident", "accident"), ("All", "all"))
    specs = [TableSpec("I", "Table I: ADE [m] by horizon, normal / accident / all scenes",
                       ("Normal / accident: DeepAccident's scenario folder family (`*_normal` / `*_accident`) where "
                        "the data has one, as the paper splits; otherwise (the highway-env benchmark) a scene is an "
                        "accident scene when its window ends within 2 s before a crash.",),
                       rows, ade_blocks(groups))]
    fde_names = set(results[ours]["all"])
    if all(f"fde_{h}" in fde_names for h in hs):
        specs.append(TableSpec("I-FDE", "Table I (FDE): FDE [m] by horizon, normal / accident / all scenes", (),
                               rows, tuple((name, subset, metric.replace("ade_", "fde_"), rule)
                                           for name, subset, metric, rule in ade_blocks(groups))))
    specs.append(TableSpec("II", "Table II: ADE [m] by horizon and lateral intention (left / straight / right)", (),
                           rows, ade_blocks((("Left", "left"), ("Straight", "straight"), ("Right", "right")))))
    if ablations:
        abl_rows = tuple((f"{key}: {label(model)}", model) for key, model in sorted(ablations.items()))
        cols = tuple((f"{name} {kind.upper()}@{last}", subset, f"{kind}_{last}", "min")
                     for name, subset in (("Normal", "normal"), ("Accident", "accident")) for kind in ("ade", "fde"))
        specs.append(TableSpec("III", f"Table III: ablations (A no interaction, B no intention, C no risk, "
                                      f"{FULL_MODEL} full)", (), abl_rows, cols))
    extra_models = models + [m for m in ablations.values() if m not in models]
    names = results[ours]["all"]
    mr = next((n[len("mr_"):] for n in names if n.startswith("mr_")), "2m")
    extra = ((f"minADE@{last}", "all", f"min_ade_{last}", "min"), (f"minFDE@{last}", "all", f"min_fde_{last}", "min"),
             (f"MR@{mr}", "all", f"mr_{mr}", "min"), (f"minMR@{mr}", "all", f"min_mr_{mr}", "min"),
             ("NLL [nats]", "all", "nll", "min"),
             (f"1σ cov. (ideal {_NOMINAL['cal_1sigma']:.3f})", "all", "cal_1sigma", f"near:{_NOMINAL['cal_1sigma']}"),
             (f"2σ cov. (ideal {_NOMINAL['cal_2sigma']:.3f})", "all", "cal_2sigma", f"near:{_NOMINAL['cal_2sigma']}"),
             ("Lateral acc.", "all", "lat_acc", "max"), ("Longitudinal acc.", "all", "lon_acc", "max"))
    specs.append(TableSpec("extra", "Extra: multimodal errors, miss rates, likelihood, calibration and intention "
                                    "(all scenes)", (), tuple((label(m), m) for m in extra_models), extra))
    # absent before session 39, though irpred evaluate printed them (spec section 4's metrics)
    collisions = ((f"brier-minFDE@{last}", "all", f"brier_min_fde_{last}", "min"),
                  ("Pred. collision rate", "all", "collision_rate", "none"),
                  ("True collision rate", "all", "collision_rate_true", "none"))
    specs.append(TableSpec("collisions", "Extra: brier-minFDE and predicted collision rates (all scenes)",
                           ("brier-minFDE: min FDE + (1 - p)^2, p the probability of the agent's min-FDE mode. "
                            "Collision rate: share of scenes in which two scored agents' boxes overlap at a future "
                            "step under the top-1 joint mode (pairs already touching now left out), beside the "
                            "ground truth's rate over the same scenes; the rates are not bold (a lower predicted "
                            "rate is not better by itself).",),
                           tuple((label(m), m) for m in extra_models), collisions))
    return specs


def tables_markdown(results: Results, *, labels: Mapping[str, str], baselines: Sequence[str], ours: str,
                    ablations: Mapping[str, str], budget: str, others: Sequence[str] = (),
                    digits: int = 2) -> str:
    """The tables of :func:`table_specs` as Markdown. ``ablations`` maps A, B, C, D to model names;
    ``budget`` states the training budget shared by the rows; ``others`` are further rows of Tables I,
    II and the extra table after ``ours`` (the shipped reference, other variants)."""
    out = ["Cells: point estimate ±half-width of its 95 % bootstrap interval over scenes (ratio of sums over "
           "the subset's agents); bold: the best value of the column. Errors in metres.", "",
           f"Training budget (every row): {budget}"]
    for spec in table_specs(results, labels=labels, baselines=baselines, ours=ours, ablations=ablations,
                            others=others):
        out += ["", f"### {spec.title}", ""]
        for note in spec.notes:
            out += [note, ""]
        out += _table(spec.rows, spec.columns, results, digits=digits)
    counts = []
    for subset in ("all", "normal", "accident", "left", "straight", "right"):
        m = _get(results, ours, subset, "num_agents")
        s = _get(results, ours, subset, "num_scenes")
        if m is not None:
            counts.append(f"{subset} {int(m.value)} agents" + (f" / {int(s.value)} scenes" if s is not None else ""))
    if counts:
        out += ["", "Scored agents: " + ", ".join(counts) + "."]
    return "\n".join(out) + "\n"


#: The columns of :func:`tables_csv`, one row per cell of every table.
CSV_FIELDS: tuple[str, ...] = ("table", "model", "row", "column", "subset", "metric", "value", "low", "high", "n",
                               "best")


def tables_csv_rows(results: Results, *, labels: Mapping[str, str], baselines: Sequence[str], ours: str,
                    ablations: Mapping[str, str], others: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Every cell of :func:`table_specs`' tables as a record with :data:`CSV_FIELDS` (full precision; a
    missing or non-finite value is None; ``best`` is the Markdown's bold)."""
    out: list[dict[str, Any]] = []
    for spec in table_specs(results, labels=labels, baselines=baselines, ours=ours, ablations=ablations,
                            others=others):
        grid, best = _grid(spec.rows, spec.columns, results)
        for r, (row_label, model) in enumerate(spec.rows):
            for c, (header, subset, metric, _) in enumerate(spec.columns):
                m = grid[r][c]
                cell = Metric(math.nan, math.nan, math.nan, 0) if m is None else m
                out.append({"table": spec.key, "model": model, "row": row_label, "column": header,
                            "subset": subset, "metric": metric, **cell.to_dict(), "best": r in best[c]})
    return out


def tables_csv(results_by_set: Mapping[str, Results], *, labels: Mapping[str, str], baselines: Sequence[str],
               ours: str, ablations: Mapping[str, str], others: Sequence[str] = ()) -> str:
    """:func:`tables_csv_rows` of each evaluation set (the report's ``benchmark`` and ``heldout``) as
    one CSV text: a header line, then a row per cell with ``set`` first and :data:`CSV_FIELDS`."""
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["set", *CSV_FIELDS], lineterminator="\n")
    writer.writeheader()
    for set_name, results in results_by_set.items():
        for row in tables_csv_rows(results, labels=labels, baselines=baselines, ours=ours, ablations=ablations,
                                   others=others):
            writer.writerow({"set": set_name, **{k: "" if v is None else v for k, v in row.items()}})
    return buffer.getvalue()


def results_json(results: Results) -> dict[str, Any]:
    """``results`` as plain JSON types: model -> subset -> metric -> {value, low, high, n} (NaN -> null)."""
    return {model: {subset: {name: m.to_dict() for name, m in metrics.items()} for subset, metrics in subs.items()}
            for model, subs in results.items()}


def best_baseline(results: Results, baselines: Sequence[str], subset: str, metric: str = "ade_5s") -> str | None:
    """The baseline with the lowest point estimate of ``metric`` on ``subset`` (None if none has one)."""
    scored = [(m.value, b) for b in baselines if (m := _get(results, b, subset, metric)) is not None
              and _finite(m.value)]
    return min(scored)[1] if scored else None


def report_comparisons(records: Mapping[str, EvaluationRecords], results: Results, *, baselines: Sequence[str],
                       ours: str, ablations: Mapping[str, str], bootstrap: int = 1000,
                       seed: int = 0) -> dict[tuple[str, str, str, str], Metric]:
    """The paired comparisons :func:`margin_lines` reads: the best baseline against ``ours`` on ADE@5s
    (normal, accident) and the full ablation against each other one on Table III's cells."""
    out: dict[tuple[str, str, str, str], Metric] = {}
    for subset in PAPER_TARGETS:
        base = best_baseline(results, baselines, subset)
        if base is not None and base in records and ours in records:
            out[(base, ours, "ade_5s", subset)] = compare(records[base], records[ours], "ade_5s", subset,
                                                          bootstrap, seed)
    full = ablations.get(FULL_MODEL)
    if full is not None and full in records:
        for key, model in sorted(ablations.items()):
            if key == FULL_MODEL or model not in records:
                continue
            for subset, metric in ABLATION_CELLS:
                out[(full, model, metric, subset)] = compare(records[full], records[model], metric, subset,
                                                             bootstrap, seed)
    return out


def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %" if _finite(x) else "n/a"


def margin_lines(results: Results, comparisons: Comparisons, *, labels: Mapping[str, str],
                 baselines: Sequence[str], ours: str, ablations: Mapping[str, str],
                 targets: Mapping[str, float] = PAPER_TARGETS) -> list[str]:
    """Markdown bullet lines: IR-Pred's ADE@5s margin over the best baseline per target subset against the
    paper's margin, and whether the ablation ordering holds (the full model best; each other ablation
    worse beyond the paired interval, or said to be not beyond it)."""
    def label(model: str) -> str:
        return labels.get(model, model)

    lines = []
    for subset, target in targets.items():
        base = best_baseline(results, baselines, subset)
        mine = _get(results, ours, subset, "ade_5s")
        if base is None or mine is None or not _finite(mine.value):
            lines.append(f"- {subset.capitalize()} scenes, ADE@5s: no scores (no scenes of this kind or no baseline).")
            continue
        theirs = _get(results, base, subset, "ade_5s")
        assert theirs is not None  # best_baseline found it
        margin = (theirs.value - mine.value) / theirs.value
        text = (f"- {subset.capitalize()} scenes, ADE@5s: {label(ours)} {mine.value:.2f} m, best baseline "
                f"{label(base)} {theirs.value:.2f} m; margin {100 * margin:.1f} %")
        cmp = comparisons.get((base, ours, "ade_5s", subset))
        if cmp is not None and _finite(cmp.low):
            lo, hi = -cmp.high, -cmp.low  # the margin is minus the relative difference (ours - base) / base
            text += f" (95 % CI {100 * lo:.1f} to {100 * hi:.1f} %)"
        text += f"; target >= {100 * target:.1f} %: "
        if margin >= target:
            text += "**met**"
        else:
            text += f"**missed** by {100 * (target - margin):.1f} points"
        if cmp is not None and _finite(cmp.low):
            if -cmp.low < target:
                text += " (the whole interval lies below the target)" if margin < target else \
                    " (but the interval reaches below the target)"
            elif margin < target:
                text += " (the interval reaches the target)"
        lines.append(text + ".")
    full = ablations.get(FULL_MODEL)
    if full is None or len(ablations) < 2:
        return lines
    holds_point, holds_ci, notes = True, True, []
    for key, model in sorted(ablations.items()):
        if key == FULL_MODEL:
            continue
        parts = []
        for subset, metric in ABLATION_CELLS:
            cmp = comparisons.get((full, model, metric, subset))
            a, b = _get(results, full, subset, metric), _get(results, model, subset, metric)
            if cmp is None and a is not None and b is not None and _finite(a.value) and a.value != 0:
                cmp = Metric((b.value - a.value) / a.value, math.nan, math.nan, 0)
            if cmp is None or not _finite(cmp.value):
                parts.append(f"{subset} {metric}: n/a")
                continue
            worse = cmp.value > 0
            beyond = _finite(cmp.low) and cmp.low > 0
            holds_point &= worse
            holds_ci &= beyond
            ci = f" (CI {_pct(cmp.low)} to {_pct(cmp.high)})" if _finite(cmp.low) else " (no CI)"
            verdict = "worse beyond its CI" if beyond else ("worse, not beyond its CI" if worse else "not worse")
            kind, horizon = metric.split("_", 1)
            parts.append(f"{subset} {kind.upper()}@{horizon} {_pct(cmp.value)}{ci}: {verdict}")
        notes.append(f"  - {key} ({label(model)}) against {FULL_MODEL}: " + "; ".join(parts) + ".")
    if holds_ci:
        head = f"- Ablation ordering ({FULL_MODEL} best; each other ablation worse beyond its paired CI): **holds**."
    elif holds_point:
        head = (f"- Ablation ordering: {FULL_MODEL} is best on every cell, but not every difference is beyond "
                "its paired CI.")
    else:
        head = f"- Ablation ordering: **does not hold** ({FULL_MODEL} is not best on every cell)."
    return lines + [head, *notes]
