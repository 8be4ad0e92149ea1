"""Record the core's inputs of real planning cycles as `.npz` fixtures (the `planning` workload).

    python benches/record_planning.py                      # 3 cycles, large lattice (about 4,000 candidates)
    python benches/record_planning.py --cycles 5 --lattice default --out benches/fixtures/planning
    python benches/record_planning.py --pick select --cycles 1   # select_00.npz: the planner call's worst case

Drives intersection-v0 episodes (seed 500 on, not evaluation seeds) with ``irpred-risk`` (the shipped
IR-Pred checkpoint, 6 joint modes), keeps every cycle's live scene, route and ego state, then replays
``--cycles`` of them, spread over the recording and chosen among those with the most agents in reach,
through a planner with the ``--lattice`` preset, and saves exactly the arrays the planner hands to
:func:`irpred.score_candidates` (after its own pruning of far agents, rare modes and the step stride).
The Rust benches (`crates/riskcore-bench`) and `benches/bench_scoring.py` read these files, so both
sides time the same inputs. Keys: ``ego_states`` (C, T, 4), ``agent_means`` (N, M, T, 2),
``agent_covs`` (N, M, T, 2, 2), ``agent_yaws`` (N, M, T), ``mode_probs`` (N, M), ``agent_sizes``
(N, 2), ``agent_types`` (N,) integer codes, ``boundary_xy`` (K, 2) with ``boundary_offsets`` (B + 1,)
splitting it into polylines, ``reference_path`` (P, 2), ``dt``, ``ego_size`` (2,), ``config_json``
(the UTF-8 bytes of the JSON object of the RiskConfig's fields).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from irpred._argtypes import positive_int

HERE = Path(__file__).resolve().parent
#: Where the fixtures live.
FIXTURES = HERE / "fixtures" / "planning"


def capture(planner: Any, cycle: tuple) -> dict[str, Any]:
    """The keyword arguments of the planner's one `score_candidates` call for this cycle (and, under
    the key ``_scored``, how many candidates that call scored: all of them, or with ``only_best``
    those that could be chosen)."""
    import irpred.planning.planner as planner_module

    seen: dict[str, Any] = {}
    real = planner_module.score_candidates

    def spy(**kwargs: Any) -> Any:
        seen.update(kwargs)
        out = real(**kwargs)
        seen["_scored"] = out.n_scored
        return out

    planner_module.score_candidates = spy
    try:
        scene, route, speed, yaw = cycle
        planner.plan(scene, route, ego_speed=speed, ego_yaw=yaw)
    finally:
        planner_module.score_candidates = real
    return seen


def to_arrays(kw: dict[str, Any]) -> dict[str, np.ndarray]:
    from irpred.risk import AGENT_TYPES

    codes = {name: i for i, name in enumerate(AGENT_TYPES)}
    lines = kw.get("road_boundary") or []
    offsets = np.cumsum([0] + [len(p) for p in lines]).astype(np.int64)
    return {
        "ego_states": np.asarray(kw["ego_states"], np.float64),
        "agent_means": np.asarray(kw["agent_means"], np.float64),
        "agent_covs": np.asarray(kw["agent_covs"], np.float64),
        "agent_yaws": np.asarray(kw["agent_yaws"], np.float64),
        "mode_probs": np.asarray(kw["mode_probs"], np.float64),
        "agent_sizes": np.asarray(kw["agent_sizes"], np.float64),
        "agent_types": np.array([codes[t] if isinstance(t, str) else int(t) for t in kw["agent_types"]], np.int64),
        "boundary_xy": np.concatenate(lines).astype(np.float64) if lines else np.zeros((0, 2)),
        "boundary_offsets": offsets,
        "reference_path": np.asarray(kw["reference_path"], np.float64),
        "dt": np.float64(kw["dt"]),
        "ego_size": np.asarray(kw["ego_size"], np.float64),
        "config_json": np.frombuffer(json.dumps(kw["config"].to_dict()).encode(), np.uint8),
    }


def load(path: Path) -> dict[str, Any]:
    """A fixture back as `score_candidates` keyword arguments."""
    from irpred.risk import RiskConfig

    with np.load(path) as z:
        off = z["boundary_offsets"]
        xy = z["boundary_xy"]
        return dict(
            ego_states=z["ego_states"], agent_means=z["agent_means"], agent_covs=z["agent_covs"],
            agent_yaws=z["agent_yaws"], mode_probs=z["mode_probs"], agent_sizes=z["agent_sizes"],
            agent_types=[int(t) for t in z["agent_types"]],
            road_boundary=[xy[a:b] for a, b in zip(off[:-1], off[1:])] or None,
            reference_path=z["reference_path"], dt=float(z["dt"]), ego_size=tuple(z["ego_size"]),
            config=RiskConfig(**json.loads(z["config_json"].tobytes().decode())),
        )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=3)
    p.add_argument("--seed", type=int, default=500)
    p.add_argument("--cycles", type=positive_int, default=3)
    p.add_argument("--lattice", default="large")
    p.add_argument("--threads", type=positive_int, default=2)
    p.add_argument("--out", type=Path, default=FIXTURES)
    p.add_argument("--pick", choices=("agents", "select"), default="agents",
                   help="which cycle of each part of the recording: the one with the most agents in reach "
                        "(cycle_*.npz), or the one whose planner call scored the most candidates "
                        "(select_*.npz: the cycles where the risks leave the planner terms no candidate "
                        "to exclude, the tail of the closed loop's score latency)")
    args = p.parse_args()

    from irpred.planning.highway import DriveConfig
    from irpred.planning.registry import build_planner

    sys.path.insert(0, str(HERE))
    from bench_planning import record_cycles

    cycles = record_cycles("irpred-risk", args.episodes, args.seed, args.threads)
    planner = build_planner("irpred-risk", DriveConfig(), lattice=args.lattice, num_threads=args.threads)
    captured = [capture(planner, c) for c in cycles]
    work = np.array([len(kw["agent_sizes"]) if args.pick == "agents" else kw["_scored"] for kw in captured])
    # Spread over the recording: split it into `cycles` parts, take each part's busiest cycle.
    picks = [int(part[np.argmax(work[part])]) for part in np.array_split(np.arange(len(cycles)), args.cycles)]
    args.out.mkdir(parents=True, exist_ok=True)
    prefix = "cycle" if args.pick == "agents" else "select"
    for i, k in enumerate(picks):
        arrays = to_arrays(captured[k])
        path = args.out / f"{prefix}_{i:02d}.npz"
        np.savez_compressed(path, **arrays)
        c, t = arrays["ego_states"].shape[:2]
        n, m = arrays["agent_means"].shape[:2]
        print(f"{path}: cycle {k} of {len(cycles)}, C x N x M x T = {c} x {n} x {m} x {t}, "
              f"{captured[k]['_scored']} scored by the planner's call, {path.stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
