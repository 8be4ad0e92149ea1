#!/usr/bin/env python3
"""Benchmark of candidate scoring: the Rust core against the references and the Frenetix peer.

Per workload of ``workloads.py`` (intersection, multimodal, dense) it times
- ``irpred.score_candidates`` (the Rust core) with 1 and 2 threads,
- the vectorised NumPy reference (``reference_numpy.score``),
- the per-call SciPy reference (``reference_scipy``): a random sample of elements is timed and the
  whole workload extrapolated (printed as such),
- Frenetix 0.4.0's ``CalculateCollisionProbabilityFast`` on the same sampling grid, path and
  predictions: the collision cost alone = evaluation with the cost minus evaluation without it
  (FillCoordinates only), concurrent (its 2-worker pool) and sequential,
and prints median/min wall times and the ratios against the targets:
intersection <= 10 ms median; dense >= 4 million (c, j, m, t) evaluations/s; >= 30x the NumPy
reference; >= 1000x the per-call SciPy reference; faster than Frenetix's collision cost alone.

Usage (from the repository root):
    .venv/bin/python benches/bench_scoring.py [--quick] [--markdown benches/README-table.md]
``--quick`` runs tiny versions of the workloads (a test runs it end to end).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import workloads  # (benches/, the script's own folder)

import irpred
from irpred.testing import reference_numpy, reference_scipy

# The targets of issue 10 (2-core machine, best thread count).
TARGET_INTERSECTION_MS = 10.0
TARGET_PLANNING_MS = 20.0
TARGET_DENSE_EVALS_PER_S = 15e6
TARGET_VS_FRENETIX = 50.0
TARGET_VS_NUMPY = 30.0
TARGET_VS_SCIPY = 1000.0

# Frenetix set-up of the anchor (shared/reference/frenetix-anchor): ego 4.5 x 1.8 m, rear axle 1.4 m
# behind the centre, wheelbase 2.578 m, prediction weight 0.2, off-centre weight 0.5.
FRENETIX_WHEELBASE = 2.578
FRENETIX_WB_REAR = 1.4
FRENETIX_WEIGHT = 0.2
FRENETIX_OFF_CENTER = 0.5


@dataclass
class Timing:
    """Wall times in ms of repeated calls."""

    ms: list[float] = field(default_factory=list)
    note: str = ""

    @property
    def median(self) -> float:
        return statistics.median(self.ms) if self.ms else math.nan

    @property
    def min(self) -> float:
        return min(self.ms) if self.ms else math.nan


def time_calls(fn: Callable[[], Any], repeats: int, warmup: int = 1) -> Timing:
    """Wall time of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones (GC paused)."""
    for _ in range(warmup):
        fn()
    out = Timing()
    gc.collect()
    gc.disable()
    try:
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            out.ms.append(1e3 * (time.perf_counter() - start))
    finally:
        gc.enable()
    return out


# ------------------------------------------------------------------------------------- rust


def rust_timing(w: workloads.Workload, threads: int, repeats: int) -> Timing:
    try:
        import irpred
        from irpred import _riskcore  # noqa: F401
    except ImportError as exc:
        return Timing(note=f"n/a (irpred._riskcore not built: {exc})")
    kwargs = w.score_kwargs()
    return time_calls(lambda: irpred.score_candidates(**kwargs, num_threads=threads), repeats)


# ---------------------------------------------------------------------------------- frenetix


def _frenetix_predictions(frenetix: Any, w: workloads.Workload, factory: Callable[..., workloads.Workload]) -> dict[int, Any]:
    """One PredictedObject per (agent, mode), T + 1 poses: Frenetix pairs trajectory step i >= 1 with
    pose i - 1 and stops at i >= len(poses), so T + 1 poses check all T future steps."""
    longer = factory(quick=True, n_steps=w.shape[3] + 1, dt=w.dt)  # the agents do not depend on quick
    preds: dict[int, Any] = {}
    n, m = longer.agent_means.shape[:2]
    for j in range(n):
        for mode in range(m):
            poses = []
            for k in range(longer.agent_means.shape[2]):
                xy = longer.agent_means[j, mode, k]
                h = float(longer.agent_yaws[j, mode, k])
                cov6 = np.zeros((6, 6), order="F")
                cov6[:2, :2] = longer.agent_covs[j, mode, k]
                poses.append(frenetix.PoseWithCovariance(np.array([xy[0], xy[1], 0.0]),
                                                         np.array([0.0, 0.0, math.sin(h / 2), math.cos(h / 2)]), cov6))
            oid = j * m + mode
            preds[oid] = frenetix.PredictedObject(oid, poses, float(w.agent_sizes[j, 0]), float(w.agent_sizes[j, 1]))
    return preds


def frenetix_timing(w: workloads.Workload, factory: Callable[..., workloads.Workload], repeats: int) -> dict[str, Timing]:
    """Collision cost alone (fill+prob minus fill), concurrent and sequential, on w's grid."""
    try:
        import frenetix
        from frenetix.trajectory_functions import FillCoordinates
        from frenetix.trajectory_functions import cost_functions as cf
    except ImportError as exc:
        na = Timing(note=f"n/a (frenetix not installed: {exc}; pip install '.[bench]')")
        return {"concurrent": na, "sequential": na}
    path = w.path
    ccs = frenetix.CoordinateSystemWrapper(np.ascontiguousarray(path.xy))
    p, _, _, th, _ = path.frame(np.array(workloads.EGO_S0))
    x0 = frenetix.CartesianPlannerState(np.asarray(p, float), float(th), workloads.EGO_V0, 0.0, 0.0)
    init = frenetix.compute_initial_state(coordinate_system=ccs, x_0=x0, wheelbase=FRENETIX_WHEELBASE,
                                          low_velocity_mode=False)
    rows = w.grid.rows()
    matrix = np.zeros((len(rows), 13))
    matrix[:, 1] = rows[:, 0]
    matrix[:, 2:5] = np.asarray(init.x0_lon)
    matrix[:, 5] = rows[:, 1]
    matrix[:, 7:10] = np.asarray(init.x0_lat)
    matrix[:, 10] = rows[:, 2]
    preds = _frenetix_predictions(frenetix, w, factory)
    horizon = w.shape[3] * w.dt

    def handler(with_prob: bool) -> Any:
        h = frenetix.TrajectoryHandler(w.dt)
        h.add_function(FillCoordinates(lowVelocityMode=False, initialOrientation=float(th), coordinateSystem=ccs,
                                       horizon=horizon))
        if with_prob:
            h.add_cost_function(cf.CalculateCollisionProbabilityFast(
                "prediction", FRENETIX_WEIGHT, preds, w.ego_size[0], w.ego_size[1], FRENETIX_WB_REAR,
                FRENETIX_OFF_CENTER))
        return h

    out: dict[str, Timing] = {}
    for mode in ("concurrent", "sequential"):
        evals: dict[bool, list[float]] = {False: [], True: []}
        for with_prob in (False, True):
            h = handler(with_prob)
            run = h.evaluate_all_current_functions_concurrent if mode == "concurrent" else h.evaluate_all_current_functions
            for r in range(repeats + 1):
                h.generate_trajectories(matrix, False)
                start = time.perf_counter()
                run(True)
                if r:  # the first call is a warm-up
                    evals[with_prob].append(1e3 * (time.perf_counter() - start))
            del h
        base = statistics.median(evals[False])
        out[mode] = Timing([v - base for v in evals[True]], note=f"fill alone {base:.1f} ms subtracted")
    return out


# -------------------------------------------------------------------------------------- main


def _fmt_ms(t: Timing) -> str:
    if not t.ms:
        return t.note or "n/a"
    return f"{t.median:.1f} / {t.min:.1f}"


def _cell(t: Timing) -> str:
    """A table cell: median / min, or n/a (the reason is printed while running)."""
    return f"{t.median:.1f} / {t.min:.1f}" if t.ms else "n/a"


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and not math.isnan(a) and not math.isnan(b) else math.nan


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    results = []
    for name in args.workloads.split(","):
        factory = workloads.WORKLOADS[name]
        w = factory(quick=args.quick)
        c, n, m, t = w.shape
        print(f"\n=== {name}: {c} candidates x {n} agents x {m} modes x {t} steps = {w.evaluations:,} evaluations ===",
              flush=True)
        row: dict[str, Any] = dict(name=name, shape=w.shape, evaluations=w.evaluations)
        row["rust1"] = rust_timing(w, 1, args.repeats)
        row["rust2"] = rust_timing(w, 2, args.repeats)
        print(f"rust 1 thread  median/min ms: {_fmt_ms(row['rust1'])}", flush=True)
        print(f"rust 2 threads median/min ms: {_fmt_ms(row['rust2'])}", flush=True)
        kwargs = w.score_kwargs()
        row["numpy"] = time_calls(lambda: reference_numpy.score(**kwargs), args.numpy_repeats, warmup=0)
        print(f"numpy reference median/min ms: {_fmt_ms(row['numpy'])}", flush=True)
        sc = reference_scipy.time_per_call(w, n_samples=args.scipy_samples)
        row["scipy"] = sc
        print(f"per-call scipy: {1e6 * sc.seconds_per_live:.0f} us per integrated element ({sc.n_live:,}), "
              f"{1e6 * sc.seconds_per_gated:.1f} us per gated element ({sc.n_gated:,}); EXTRAPOLATED from "
              f"{sc.n_timed} timed elements: {sc.extrapolated_seconds:.1f} s", flush=True)
        if args.skip_frenetix:
            na = Timing(note="skipped")
            row["frenetix"] = {"concurrent": na, "sequential": na}
        else:
            row["frenetix"] = frenetix_timing(w, factory, args.frenetix_repeats)
        for mode, tm in row["frenetix"].items():
            print(f"frenetix collision cost alone ({mode}) median/min ms: {_fmt_ms(tm)}", flush=True)
        results.append(row)
    if args.planning:
        results.extend(run_planning(args))
    return results


def run_planning(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The recorded planning cycles (``benches/fixtures/planning``, see record_planning.py): the exact
    call the planner makes (road boundary, reference path, its RiskConfig). The NumPy reference scores
    the same agents and candidates (risk only: it has no boundary or planner terms), so its ratio is
    against a Rust call that does more. No Frenetix or SciPy here (no Frenet grid behind the candidates)."""
    import record_planning

    rows = []
    for path in sorted(record_planning.FIXTURES.glob("*.npz")):
        kw = record_planning.load(path)
        if args.quick:
            kw["ego_states"] = kw["ego_states"][::100]
        c, t = kw["ego_states"].shape[:2]
        n, m = kw["agent_means"].shape[:2]
        name = f"planning/{path.stem}"
        print(f"\n=== {name}: {c} candidates x {n} agents x {m} modes x {t} steps ===", flush=True)
        row: dict[str, Any] = dict(name=name, shape=(c, n, m, t), evaluations=c * n * m * t, scipy=None, frenetix=None)
        for label, threads in (("rust1", 1), ("rust2", 2)):
            row[label] = time_calls(lambda: irpred.score_candidates(**kw, num_threads=threads), args.repeats)
            print(f"{label} median/min ms: {_fmt_ms(row[label])}", flush=True)
        risk_only = {k: v for k, v in kw.items() if k not in ("road_boundary", "reference_path", "config")}
        row["numpy"] = time_calls(lambda: reference_numpy.score(**risk_only), args.numpy_repeats, warmup=0)
        print(f"numpy reference median/min ms: {_fmt_ms(row['numpy'])}", flush=True)
        rows.append(row)
    return rows


def table(results: list[dict[str, Any]], quick: bool) -> list[str]:
    """The summary as Markdown lines."""
    lines = [
        "| workload | C x N x M x T | Rust 1 thr | Rust 2 thr | NumPy ref | per-call SciPy (extrapolated) | "
        "Frenetix cost, 1 thr | Frenetix cost, 2 thr |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        c, n, m, t = r["shape"]
        fr = r.get("frenetix")
        sc = f"{1e3 * r['scipy'].extrapolated_seconds:.0f}" if r.get("scipy") is not None else "n/a"
        lines.append(
            f"| {r['name']} | {c} x {n} x {m} x {t} | {_cell(r['rust1'])} | {_cell(r['rust2'])} | "
            f"{_cell(r['numpy'])} | {sc} | {_cell(fr['sequential']) if fr else 'n/a'} | "
            f"{_cell(fr['concurrent']) if fr else 'n/a'} |"
        )
    lines += ["", "Times in ms, median / min. Ratios against the targets (Rust median, best thread count):", "",
              "| workload | check | value | target | met |", "|---|---|---|---|---|"]
    for r in results:
        rust = min(r["rust1"].median, r["rust2"].median) if r["rust1"].ms else math.nan
        checks: list[tuple[str, float, str, bool]] = []
        if r["name"] == "stress":
            checks.append(("median ms", rust, f"<= {TARGET_INTERSECTION_MS:g}", rust <= TARGET_INTERSECTION_MS))
        if r["name"].startswith("planning"):
            checks.append(("median ms", rust, f"<= {TARGET_PLANNING_MS:g}", rust <= TARGET_PLANNING_MS))
        if r["name"] == "dense":
            rate = r["evaluations"] / (rust / 1e3) if rust > 0 else math.nan
            checks.append(("evaluations / s", rate, f">= {TARGET_DENSE_EVALS_PER_S:,.0f}", rate >= TARGET_DENSE_EVALS_PER_S))
        vs_np = _ratio(r["numpy"].median, rust)
        checks.append(("x NumPy reference", vs_np, f">= {TARGET_VS_NUMPY:g}", vs_np >= TARGET_VS_NUMPY))
        if r.get("scipy") is not None:
            vs_sc = _ratio(1e3 * r["scipy"].extrapolated_seconds, rust)
            checks.append(("x per-call SciPy (extrapolated)", vs_sc, f">= {TARGET_VS_SCIPY:g}", vs_sc >= TARGET_VS_SCIPY))
        for mode, thr in (("sequential", "rust1"), ("concurrent", "rust2")):
            if r.get("frenetix") is None:
                continue
            ratio = _ratio(r["frenetix"][mode].median, r[thr].median)
            checks.append((f"x Frenetix collision cost ({thr[-1]} thr)", ratio, f">= {TARGET_VS_FRENETIX:g}",
                           ratio >= TARGET_VS_FRENETIX))
        for label, value, target, met in checks:
            shown = "n/a" if math.isnan(value) else (f"{value:,.0f}" if value >= 100 else f"{value:.2f}")
            lines.append(f"| {r['name']} | {label} | {shown} | {target} | {'yes' if met else ('n/a' if math.isnan(value) else 'NO')} |")
    lines += ["", f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
              f"{platform.python_version()}, NumPy {np.__version__}." + (" QUICK run (tiny workloads): not a measurement." if quick else ""),
              "Per-call SciPy: a random sample of integrated and of gated elements was timed and multiplied by the "
              "exact counts of each (it is never run in full).",
              "Frenetix: same Frenet grid, path, start state and predictions (one PredictedObject per agent and mode); "
              "its trajectories are its own polynomials from its rear-axle reference; the collision cost alone is "
              "the evaluation with CalculateCollisionProbabilityFast minus FillCoordinates alone."]
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny workloads, few repeats (smoke test)")
    ap.add_argument("--markdown", type=Path, help="write the summary table as Markdown to this path")
    ap.add_argument("--workloads", default=",".join(workloads.WORKLOADS))
    ap.add_argument("--repeats", type=int, default=None, help="timed Rust calls per configuration (default 15)")
    ap.add_argument("--numpy-repeats", type=int, default=None, help="timed NumPy calls (default 3)")
    ap.add_argument("--scipy-samples", type=int, default=None, help="timed elements per class (default 200)")
    ap.add_argument("--frenetix-repeats", type=int, default=None, help="timed Frenetix evaluations (default 7)")
    ap.add_argument("--skip-frenetix", action="store_true")
    ap.add_argument("--no-planning", dest="planning", action="store_false",
                    help="skip the recorded planning cycles (benches/fixtures/planning)")
    args = ap.parse_args(argv)
    defaults = dict(repeats=(3, 15), numpy_repeats=(1, 3), scipy_samples=(10, 200), frenetix_repeats=(2, 7))
    for key, (quick, full) in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, quick if args.quick else full)
    unknown = sorted(set(args.workloads.split(",")) - set(workloads.WORKLOADS))
    if unknown:
        ap.error(f"--workloads: unknown {unknown} (allowed: {', '.join(workloads.WORKLOADS)})")
    results = run(args)
    lines = table(results, args.quick)
    print("\n" + "\n".join(lines))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(lines) + "\n")
        print(f"\nwrote {args.markdown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
