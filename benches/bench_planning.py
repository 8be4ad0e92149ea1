"""Planning-cycle latency: predict + build candidates + score + select, on recorded highway-env cycles.

    python benches/bench_planning.py                       # IR-Pred (reference), 250 / 1,000 / 4,000 candidates
    python benches/bench_planning.py --planner cv-risk --episodes 3 --threads 2

First drives ``--episodes`` intersection-v0 episodes (seeds from ``--seed``) with ``irpred-risk`` and
records every cycle's live scene, route and ego state (so the workload is what the planner really sees:
10-20 vehicles, IR-Pred's 6 joint modes, candidates along a real route). Then, for each lattice size,
replays every recorded cycle ``--repeats`` times through ``Planner.plan`` (interleaving the sizes, so
machine noise hits all alike) and prints the median and p99 of each stage in milliseconds, with the
number of agents actually scored. The issue-8 target is the 1,000-candidate row: median <= 50 ms,
p99 <= 100 ms on the 2-core machine.

By default the cycles score only the candidates that can be chosen (what ``irpred drive`` does:
``Planner(score_all=False)``); ``--modes best,all`` also replays every cycle with every candidate
scored (``--score-all``), interleaved, as rows ``SIZE/all``, and the column ``scored`` gives the
median number of candidates whose risks were computed. ``--compile-predictor`` adds rows
``SIZE+compiled``: the same cycles with IR-Pred's forward through ``torch.compile``
(``Predictor.compile``), interleaved with the eager rows.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from irpred._argtypes import positive_int


def record_cycles(planner_name: str, episodes: int, seed: int, threads: int) -> list[tuple]:
    from irpred.planning.highway import DriveConfig, HighwayPlannerPolicy, make_drive_env, motion_direction, run_episode
    from irpred.planning.registry import build_planner

    cfg = DriveConfig()
    env = make_drive_env(cfg)
    cycles: list[tuple] = []
    planner = build_planner(planner_name, cfg, lattice="small", num_threads=threads)

    def on_plan(plan, scene) -> None:  # noqa: ANN001
        ego = env.vehicle
        cycles.append((scene, policy.route, float(ego.speed), motion_direction(ego)))

    policy = HighwayPlannerPolicy(planner, cfg, on_plan=on_plan)
    for k in range(episodes):
        run_episode(env, policy, seed + k, planner_name=planner_name)
    return cycles


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--planner", default="irpred-risk", choices=("irpred-risk", "irpred-prob", "cv-risk"))
    parser.add_argument("--episodes", type=positive_int, default=4)
    parser.add_argument("--seed", type=int, default=500, help="first recording seed (not an evaluation seed)")
    parser.add_argument("--sizes", default="small,default,large", help="lattice presets to time")
    parser.add_argument("--repeats", type=positive_int, default=1)
    parser.add_argument("--modes", default="best", help="best (only the candidates that can be chosen) and/or all")
    parser.add_argument("--threads", type=positive_int,
                        default=int(os.environ.get("IRPRED_NUM_THREADS", os.cpu_count() or 2)))
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument("--system-malloc", action="store_true",
                        help="keep glibc's malloc defaults (irpred drive and demo keep freed memory: "
                             "irpred.planning.allocator)")
    parser.add_argument("--compile-predictor", action="store_true",
                        help="also replay every size with IR-Pred's forward through torch.compile (rows "
                             "SIZE+compiled, interleaved with the eager ones; Predictor.compile)")
    args = parser.parse_args()
    if args.compile_predictor and args.planner == "cv-risk":
        parser.error("--compile-predictor: the cv-risk planner has no network to compile")

    from irpred.planning.allocator import keep_freed_memory
    from irpred.planning.highway import DriveConfig
    from irpred.planning.registry import build_planner

    # freed memory kept, as irpred drive and irpred demo do, unless --system-malloc
    malloc = "glibc defaults" if args.system_malloc or not keep_freed_memory() else "freed memory kept"
    print(f"recording {args.episodes} episodes with {args.planner} ...", file=sys.stderr)
    cycles = record_cycles(args.planner, args.episodes, args.seed, args.threads)
    modes = args.modes.split(",")
    if not modes or any(m not in ("best", "all") for m in modes):
        parser.error(f"--modes: a comma-separated list of best, all (got {args.modes!r})")
    lattices = args.sizes.split(",")
    sizes = [s if m == "best" else f"{s}/all" for s in lattices for m in modes]
    planners = {s: build_planner(args.planner, DriveConfig(), lattice=s.split("/")[0], num_threads=args.threads,
                                 score_all=s.endswith("/all")) for s in sizes}
    if args.compile_predictor:  # one compiled network shared by the compiled rows
        from irpred.predictor import Predictor

        print("compiling IR-Pred's forward (torch.compile) ...", file=sys.stderr)
        compiled = Predictor.from_checkpoint("reference", compile=True)
        for s in list(sizes):
            planners[f"{s}+compiled"] = build_planner(args.planner, DriveConfig(), lattice=s.split("/")[0],
                                                      num_threads=args.threads, score_all=s.endswith("/all"),
                                                      predictor=compiled)
        sizes = [v for s in sizes for v in (s, f"{s}+compiled")]
    stages = ("predict", "build", "score", "select", "total")
    timings: dict[str, dict[str, list[float]]] = {s: {k: [] for k in stages} for s in sizes}
    counts: dict[str, list[tuple[int, int, int]]] = {s: [] for s in sizes}
    for s in sizes:  # warm-up: thread pool, torch
        planners[s].plan(cycles[0][0], cycles[0][1], ego_speed=cycles[0][2], ego_yaw=cycles[0][3])
    t0 = time.perf_counter()
    for _ in range(args.repeats):
        for scene, route, speed, yaw in cycles:
            for s in sizes:
                plan = planners[s].plan(scene, route, ego_speed=speed, ego_yaw=yaw)
                for k in stages:
                    timings[s][k].append(plan.timings_ms[k])
                counts[s].append((len(plan.candidates), len(plan.forecast), plan.scores.n_scored))
    wall = time.perf_counter() - t0
    print(f"\n{len(cycles)} recorded cycles x {args.repeats} repeat(s), {args.threads} core thread(s), "
          f"predictor {args.planner}, malloc: {malloc}; {wall:.1f} s")
    print(f"{'lattice':>16} {'cand':>6} {'scored':>6} {'agents scored (median / max)':>30} " +
          " ".join(f"{k + ' med/p99':>18}" for k in stages))
    report = {}
    for s in sizes:
        c = np.array(counts[s])
        row = {k: (float(np.median(v)), float(np.percentile(v, 99))) for k, v in timings[s].items()}
        report[s] = {"candidates_median": float(np.median(c[:, 0])), "scored_median": float(np.median(c[:, 2])),
                     "agents_median": float(np.median(c[:, 1])),
                     "agents_max": int(c[:, 1].max()), **{f"{k}_ms": list(v) for k, v in row.items()}}
        print(f"{s:>16} {int(np.median(c[:, 0])):>6} {int(np.median(c[:, 2])):>6} "
              f"{f'{np.median(c[:, 1]):.0f} / {c[:, 1].max()}':>30} " +
              " ".join(f"{f'{m:.1f} / {p:.1f}':>18}" for m, p in row.values()))
    target = report.get("default")
    if target is not None:
        med, p99 = target["total_ms"]
        print(f"\ntarget (1,000 candidates): median <= 50 ms -> {med:.1f} ms ({'met' if med <= 50 else 'missed'}), "
              f"p99 <= 100 ms -> {p99:.1f} ms ({'met' if p99 <= 100 else 'missed'})")
    if args.json is not None:
        args.json.write_text(json.dumps({"cycles": len(cycles), "threads": args.threads, "planner": args.planner,
                                         "malloc": malloc, "sizes": report}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
