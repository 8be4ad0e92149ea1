#!/usr/bin/env python3
"""Benchmark of candidate scoring: the Rust core against the references and the Frenetix peer.

Per workload of ``workloads.py`` (stress, multimodal, dense) and recorded planning cycle it times
- ``irpred.score_candidates`` (the Rust core) with 1 and 2 threads,
- the vectorised NumPy reference (``reference_numpy.score``),
- the per-call SciPy reference (``reference_scipy``): a random sample of elements is timed and the
  whole workload extrapolated (printed as such),
- Frenetix 0.4.0's ``CalculateCollisionProbabilityFast`` on the same sampling grid, path and
  predictions: the collision cost alone = evaluation with the cost minus evaluation without it
  (FillCoordinates only), concurrent (its 2-worker pool) and sequential,
timed **interleaved**: every repeat round calls each contender once, in an order rotated from round to
round, so that the machine's drifts and noise hit all of them alike (a contender with fewer repeats,
NumPy and Frenetix, takes part in the first rounds only); each call's wall time and the process's CPU
time (all threads, ``time.process_time``) are recorded. It prints median/min wall times, median CPU
times and the ratios against the targets (on wall times):
stress <= 10 ms median; each recorded planning cycle <= 20 ms; dense >= 15 million (c, j, m, t)
evaluations/s; >= 30x the NumPy reference; >= 1000x the per-call SciPy reference; >= 50x Frenetix's
collision cost alone (the ``TARGET_*`` constants below).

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
from numpy.typing import NDArray

import irpred
from irpred._argtypes import positive_int
from irpred.testing import reference_numpy, reference_scipy

FloatArray = NDArray[np.float64]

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
    """Wall and CPU times in ms of repeated calls (CPU: the whole process, every thread)."""

    ms: list[float] = field(default_factory=list)
    cpu_ms: list[float] = field(default_factory=list)
    note: str = ""

    @property
    def median(self) -> float:
        return statistics.median(self.ms) if self.ms else math.nan

    @property
    def min(self) -> float:
        return min(self.ms) if self.ms else math.nan

    @property
    def cpu_median(self) -> float:
        return statistics.median(self.cpu_ms) if self.cpu_ms else math.nan


@dataclass
class Contender:
    """One timed call of an interleaved comparison: ``run()`` is timed, ``setup()`` (untimed) runs
    before each call; ``repeats`` timed calls after ``warmup`` untimed ones."""

    name: str
    run: Callable[[], Any]
    repeats: int
    warmup: int = 1
    setup: Callable[[], Any] | None = None


def time_interleaved(contenders: list[Contender]) -> dict[str, Timing]:
    """Round r calls every contender that still has calls left once, the order rotated by r (so no
    contender always runs first or after the same one); GC paused while timing."""
    out = {c.name: Timing() for c in contenders}
    rounds = max(c.warmup + c.repeats for c in contenders)
    gc.collect()
    gc.disable()
    try:
        for r in range(rounds):
            k = r % len(contenders)
            for c in contenders[k:] + contenders[:k]:
                if r >= c.warmup + c.repeats:
                    continue
                if c.setup is not None:
                    c.setup()
                wall, cpu = time.perf_counter(), time.process_time()
                c.run()
                wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
                if r >= c.warmup:
                    out[c.name].ms.append(1e3 * wall)
                    out[c.name].cpu_ms.append(1e3 * cpu)
    finally:
        gc.enable()
    return out


# ------------------------------------------------------------------------------------- rust


def rust_contenders(kwargs: dict[str, Any], repeats: int) -> tuple[list[Contender], str]:
    """The Rust core on 1 and 2 threads, or none and the reason when the extension is not built."""
    try:
        from irpred import _riskcore  # noqa: F401
    except ImportError as exc:
        return [], f"n/a (irpred._riskcore not built: {exc})"
    return [Contender(f"rust{threads}", lambda threads=threads: irpred.score_candidates(**kwargs, num_threads=threads),
                      repeats) for threads in (1, 2)], ""


# ---------------------------------------------------------------------------------- frenetix


def frenetix_poses(w: workloads.Workload, factory: Callable[..., workloads.Workload]
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The means (N, M, T + 1, 2), yaws (N, M, T + 1) and covariances (N, M, T + 1, 2, 2) of
    Frenetix's poses: Frenetix pairs trajectory step i >= 1 with pose i - 1 and stops at
    i >= len(poses), so T + 1 poses check all T future steps. Poses 0..T-1 are w's own predictions
    (the inputs the core scores); the last one, which Frenetix never reads, comes from the workload
    built one step longer.

    Regression (session 38): every pose came from the longer workload, whose multimodal drift modes
    reach their lateral offset over T + 1 steps, so Frenetix was timed on predictions up to 2.6 cm and
    0.018 rad away from the core's."""
    longer = factory(quick=True, n_steps=w.shape[3] + 1, dt=w.dt)  # the agents do not depend on quick
    means, yaws, covs = (np.concatenate([own, more[:, :, -1:]], axis=2)
                         for own, more in ((w.agent_means, longer.agent_means), (w.agent_yaws, longer.agent_yaws),
                                           (w.agent_covs, longer.agent_covs)))
    return means, yaws, covs


def _frenetix_predictions(frenetix: Any, w: workloads.Workload,
                          factory: Callable[..., workloads.Workload]) -> dict[int, Any]:
    """One PredictedObject per (agent, mode) with the T + 1 poses of :func:`frenetix_poses`."""
    means, yaws, covs = frenetix_poses(w, factory)
    preds: dict[int, Any] = {}
    n, m = means.shape[:2]
    for j in range(n):
        for mode in range(m):
            poses = []
            for k in range(means.shape[2]):
                xy = means[j, mode, k]
                h = float(yaws[j, mode, k])
                cov6 = np.zeros((6, 6), order="F")
                cov6[:2, :2] = covs[j, mode, k]
                poses.append(frenetix.PoseWithCovariance(np.array([xy[0], xy[1], 0.0]),
                                                         np.array([0.0, 0.0, math.sin(h / 2), math.cos(h / 2)]), cov6))
            oid = j * m + mode
            preds[oid] = frenetix.PredictedObject(oid, poses, float(w.agent_sizes[j, 0]), float(w.agent_sizes[j, 1]))
    return preds


def frenetix_contenders(w: workloads.Workload, factory: Callable[..., workloads.Workload], repeats: int
                        ) -> tuple[list[Contender], str, FloatArray | None]:
    """Frenetix's evaluation with and without its collision cost, concurrent (its 2-worker pool) and
    sequential, on w's grid: four contenders (``fx-{mode}-fill``, ``fx-{mode}-prob``) whose per-round
    difference is the collision cost alone (see :func:`frenetix_cost`), and Frenetix's own
    trajectories as irpred ego states (:func:`frenetix_ego_states`); none and the reason when
    frenetix is not installed.

    Frenetix plans the rear axle, FRENETIX_WB_REAR behind the centre (its collision cost shifts the
    box forward by that much): its start state is the workload's ego centre moved back by it, so
    that both start with the same car in the same place."""
    try:
        import frenetix
        from frenetix.trajectory_functions import FillCoordinates
        from frenetix.trajectory_functions import cost_functions as cf
    except ImportError as exc:
        return [], f"n/a (frenetix not installed: {exc}; pip install '.[bench]')", None
    path = w.path
    ccs = frenetix.CoordinateSystemWrapper(np.ascontiguousarray(path.xy))
    p, _, _, th, _ = path.frame(np.array(workloads.EGO_S0))
    rear = np.asarray(p, float) - FRENETIX_WB_REAR * np.array([math.cos(float(th)), math.sin(float(th))])
    x0 = frenetix.CartesianPlannerState(rear, float(th), workloads.EGO_V0, 0.0, 0.0)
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

    out = []
    for mode in ("concurrent", "sequential"):
        for with_prob in (False, True):
            h = handler(with_prob)
            run = (h.evaluate_all_current_functions_concurrent if mode == "concurrent"
                   else h.evaluate_all_current_functions)
            # a fresh set of trajectories before each (untimed) evaluation, as Frenetix's planner does
            out.append(Contender(f"fx-{mode}-{'prob' if with_prob else 'fill'}", lambda run=run: run(True), repeats,
                                 setup=lambda h=h: h.generate_trajectories(matrix, False)))
    return out, "", frenetix_ego_states(handler(False), matrix, w.shape[3])


def frenetix_ego_states(handler: Any, matrix: FloatArray, n_steps: int) -> FloatArray:
    """Frenetix's trajectories of the sampling ``matrix`` (one per row, in row order) as (C, T, 4)
    centre states x, y, yaw, speed for irpred: its poses 1..T (pose 0 is the start), the rear axle
    moved forward by FRENETIX_WB_REAR along the heading."""
    handler.generate_trajectories(matrix, False)
    handler.evaluate_all_current_functions(True)
    out = np.full((len(matrix), n_steps, 4), np.nan)
    for traj in handler.get_sorted_trajectories():
        c = traj.cartesian
        x, y, yaw, v = (np.asarray(a, dtype=np.float64)[1:n_steps + 1] for a in (c.x, c.y, c.theta, c.v))
        out[traj.uniqueId] = np.stack([x + FRENETIX_WB_REAR * np.cos(yaw), y + FRENETIX_WB_REAR * np.sin(yaw),
                                       yaw, v], axis=-1)
    if not np.all(np.isfinite(out)):
        raise RuntimeError("frenetix: a trajectory is missing or shorter than the horizon")
    return out


def frenetix_cost(times: dict[str, Timing], note: str) -> dict[str, Timing]:
    """Frenetix's collision cost alone per mode: each round's evaluation with the cost minus that
    round's evaluation without it (wall and CPU), from :func:`frenetix_contenders`' timings."""
    out = {}
    for mode in ("concurrent", "sequential"):
        fill, prob = times.get(f"fx-{mode}-fill"), times.get(f"fx-{mode}-prob")
        if fill is None or prob is None:
            out[mode] = Timing(note=note or "skipped")
            continue
        out[mode] = Timing([b - a for a, b in zip(fill.ms, prob.ms, strict=True)],
                           [b - a for a, b in zip(fill.cpu_ms, prob.cpu_ms, strict=True)],
                           note=f"fill alone {fill.median:.1f} ms subtracted round by round")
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
    for name in [w for w in args.workloads.split(",") if w]:
        factory = workloads.WORKLOADS[name]
        w = factory(quick=args.quick)
        c, n, m, t = w.shape
        print(f"\n=== {name}: {c} candidates x {n} agents x {m} modes x {t} steps = {w.evaluations:,} evaluations ===",
              flush=True)
        row: dict[str, Any] = dict(name=name, shape=w.shape, evaluations=w.evaluations)
        kwargs = w.score_kwargs()
        contenders, rust_note = rust_contenders(kwargs, args.repeats)
        contenders.append(Contender("numpy", lambda kwargs=kwargs: reference_numpy.score(**kwargs), args.numpy_repeats,
                                    warmup=0))
        if args.skip_frenetix:
            fx, fx_note, fx_states = [], "skipped", None
        else:
            fx, fx_note, fx_states = frenetix_contenders(w, factory, args.frenetix_repeats)
        if fx_states is not None:  # the core on Frenetix's own trajectories: identical inputs
            same, _ = rust_contenders({**kwargs, "ego_states": fx_states}, args.repeats)
            fx += [Contender(c.name + "-fx", c.run, c.repeats) for c in same]
        times = time_interleaved(contenders + fx)
        for label in ("rust1", "rust2", "rust1-fx", "rust2-fx"):
            row[label] = times.get(label, Timing(note=rust_note or fx_note))
        row["numpy"] = times["numpy"]
        row["frenetix"] = frenetix_cost(times, fx_note)
        print(f"rust 1 thread  median/min ms: {_fmt_ms(row['rust1'])}", flush=True)
        print(f"rust 2 threads median/min ms: {_fmt_ms(row['rust2'])}", flush=True)
        print(f"rust on Frenetix's trajectories, 1 / 2 threads median/min ms: {_fmt_ms(row['rust1-fx'])}; "
              f"{_fmt_ms(row['rust2-fx'])}", flush=True)
        print(f"numpy reference median/min ms: {_fmt_ms(row['numpy'])}", flush=True)
        for mode, tm in row["frenetix"].items():
            print(f"frenetix collision cost alone ({mode}) median/min ms: {_fmt_ms(tm)}", flush=True)
        sc = reference_scipy.time_per_call(w, n_samples=args.scipy_samples)
        row["scipy"] = sc
        print(f"per-call scipy: {1e6 * sc.seconds_per_live:.0f} us per integrated element ({sc.n_live:,}), "
              f"{1e6 * sc.seconds_per_gated:.1f} us per gated element ({sc.n_gated:,}); EXTRAPOLATED from "
              f"{sc.n_timed} timed elements: {sc.extrapolated_seconds:.1f} s", flush=True)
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
        risk_only = {k: v for k, v in kw.items() if k not in ("road_boundary", "reference_path", "config")}
        contenders, rust_note = rust_contenders(kw, args.repeats)
        if contenders:  # the planner's own call: only the candidates that can be chosen are scored
            row["scored"] = irpred.score_candidates(**kw, only_best=True).n_scored
            contenders += [Contender(f"best{threads}", lambda threads=threads, kw=kw: irpred.score_candidates(
                **kw, num_threads=threads, only_best=True), args.repeats) for threads in (1, 2)]
        contenders.append(Contender("numpy", lambda risk_only=risk_only: reference_numpy.score(**risk_only),
                                    args.numpy_repeats, warmup=0))
        times = time_interleaved(contenders)
        for label in ("rust1", "rust2", "best1", "best2"):
            row[label] = times.get(label, Timing(note=rust_note))
            print(f"{label} median/min ms: {_fmt_ms(row[label])}", flush=True)
        row["numpy"] = times["numpy"]
        print(f"numpy reference median/min ms: {_fmt_ms(row['numpy'])}", flush=True)
        rows.append(row)
    return rows


def table(results: list[dict[str, Any]], quick: bool) -> list[str]:
    """The summary as Markdown lines."""
    lines = [
        "| workload | C x N x M x T | Rust 1 thr | Rust 2 thr | NumPy ref | per-call SciPy (extrapolated) | "
        "Frenetix cost, 1 thr | Frenetix cost, 2 thr | Rust on Frenetix's trajectories, 1 / 2 thr |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        c, n, m, t = r["shape"]
        fr = r.get("frenetix")
        sc = f"{1e3 * r['scipy'].extrapolated_seconds:.0f}" if r.get("scipy") is not None else "n/a"
        lines.append(
            f"| {r['name']} | {c} x {n} x {m} x {t} | {_cell(r['rust1'])} | {_cell(r['rust2'])} | "
            f"{_cell(r['numpy'])} | {sc} | {_cell(fr['sequential']) if fr else 'n/a'} | "
            f"{_cell(fr['concurrent']) if fr else 'n/a'} | "
            f"{_cell(r['rust1-fx']) + ' ; ' + _cell(r['rust2-fx']) if fr and r['rust1-fx'].ms else 'n/a'} |"
        )
    lines += ["", "Wall times in ms, median / min, of calls interleaved round by round. CPU time of the whole "
              "process (every thread) per call, median ms:", "",
              "| workload | Rust 1 thr | Rust 2 thr | NumPy ref | Frenetix cost, 1 thr | Frenetix cost, 2 thr |",
              "|---|---|---|---|---|---|"]
    for r in results:
        fr = r.get("frenetix")
        cells = [r["rust1"], r["rust2"], r["numpy"]] + ([fr["sequential"], fr["concurrent"]] if fr else [None, None])
        lines.append(f"| {r['name']} | " + " | ".join(
            f"{t.cpu_median:.1f}" if t is not None and t.cpu_ms else "n/a" for t in cells) + " |")
    planning = [r for r in results if r["name"].startswith("planning") and r.get("best1") is not None]
    if planning:
        lines += ["", "The planner's call on the planning cycles, `score_candidates(only_best=True)`: the same best "
                  "candidate, only the candidates that can be chosen scored (wall ms, median / min):", "",
                  "| workload | candidates scored | full, 1 / 2 thr | only_best, 1 thr | only_best, 2 thr |",
                  "|---|---|---|---|---|"]
        for r in planning:
            lines.append(f"| {r['name']} | {r.get('scored', 'n/a')} of {r['shape'][0]} | "
                         f"{_cell(r['rust1'])} ; {_cell(r['rust2'])} | {_cell(r['best1'])} | {_cell(r['best2'])} |")
    lines += ["", "Ratios against the targets (wall time, Rust median, best thread count):", "",
              "| workload | check | value | target | met |", "|---|---|---|---|---|"]
    for r in results:
        rust = min(r["rust1"].median, r["rust2"].median) if r["rust1"].ms else math.nan
        checks: list[tuple[str, float, str, bool]] = []
        if r["name"] == "stress":
            checks.append(("median ms", rust, f"<= {TARGET_INTERSECTION_MS:g}", rust <= TARGET_INTERSECTION_MS))
        if r["name"].startswith("planning"):
            checks.append(("median ms", rust, f"<= {TARGET_PLANNING_MS:g}", rust <= TARGET_PLANNING_MS))
            if r.get("best1") is not None and r["best1"].ms:
                best = min(r["best1"].median, r["best2"].median)
                checks.append(("median ms, only_best (the planner's call)", best, f"<= {TARGET_PLANNING_MS:g}",
                               best <= TARGET_PLANNING_MS))
        if r["name"] == "dense":
            rate = r["evaluations"] / (rust / 1e3) if rust > 0 else math.nan
            checks.append(("evaluations / s", rate, f">= {TARGET_DENSE_EVALS_PER_S:,.0f}",
                           rate >= TARGET_DENSE_EVALS_PER_S))
        vs_np = _ratio(r["numpy"].median, rust)
        checks.append(("x NumPy reference", vs_np, f">= {TARGET_VS_NUMPY:g}", vs_np >= TARGET_VS_NUMPY))
        if r.get("scipy") is not None:
            vs_sc = _ratio(1e3 * r["scipy"].extrapolated_seconds, rust)
            checks.append(("x per-call SciPy (extrapolated)", vs_sc, f">= {TARGET_VS_SCIPY:g}",
                           vs_sc >= TARGET_VS_SCIPY))
        for mode, thr in (("sequential", "rust1"), ("concurrent", "rust2")):
            if r.get("frenetix") is None:
                continue
            # on identical inputs: the core scoring Frenetix's own trajectories
            ratio = _ratio(r["frenetix"][mode].median, r[thr + "-fx"].median)
            checks.append((f"x Frenetix collision cost ({thr[-1]} thr, same trajectories)", ratio,
                           f">= {TARGET_VS_FRENETIX:g}", ratio >= TARGET_VS_FRENETIX))
        for label, value, target, met in checks:
            shown = "n/a" if math.isnan(value) else (f"{value:,.0f}" if value >= 100 else f"{value:.2f}")
            verdict = 'yes' if met else ('n/a' if math.isnan(value) else 'NO')
            lines.append(f"| {r['name']} | {label} | {shown} | {target} | {verdict} |")
    lines += ["", f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python "
              f"{platform.python_version()}, NumPy {np.__version__}."
              + (" QUICK run (tiny workloads): not a measurement." if quick else ""),
              "Per-call SciPy: a random sample of integrated and of gated elements was timed and multiplied by the "
              "exact counts of each (it is never run in full).",
              "Frenetix: same Frenet grid, path, start (its rear axle 1.4 m behind the ego centre) and predictions "
              "(one PredictedObject per agent and mode); the collision cost alone is the evaluation with "
              "CalculateCollisionProbabilityFast minus FillCoordinates alone, round by round. Its trajectories are "
              "its own polynomials of the rear axle; the Frenetix ratios compare it with the core scoring those very "
              "trajectories (moved to the centre), the last column."]
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny workloads, few repeats (smoke test)")
    ap.add_argument("--markdown", type=Path, help="write the summary table as Markdown to this path")
    ap.add_argument("--workloads", default=",".join(workloads.WORKLOADS),
                    help="comma-separated synthetic workloads ('' for none: the planning cycles only)")
    ap.add_argument("--repeats", type=positive_int, default=None,
                    help="timed Rust calls per configuration (default 15)")
    ap.add_argument("--numpy-repeats", type=positive_int, default=None, help="timed NumPy calls (default 3)")
    ap.add_argument("--scipy-samples", type=positive_int, default=None, help="timed elements per class (default 200)")
    ap.add_argument("--frenetix-repeats", type=positive_int, default=None,
                    help="timed Frenetix evaluations (default 7)")
    ap.add_argument("--skip-frenetix", action="store_true")
    ap.add_argument("--no-planning", dest="planning", action="store_false",
                    help="skip the recorded planning cycles (benches/fixtures/planning)")
    args = ap.parse_args(argv)
    defaults = dict(repeats=(3, 15), numpy_repeats=(1, 3), scipy_samples=(10, 200), frenetix_repeats=(2, 7))
    for key, (quick, full) in defaults.items():
        if getattr(args, key) is None:
            setattr(args, key, quick if args.quick else full)
    unknown = sorted({w for w in args.workloads.split(",") if w} - set(workloads.WORKLOADS))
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
