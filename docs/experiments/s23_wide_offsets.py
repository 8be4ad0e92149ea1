"""Session 23 experiment (tuning seeds only): can wider lateral offsets take the AV past a junction lock?

    python docs/experiments/s23_wide_offsets.py SEEDS MAX_OFFSET N_OFFSETS LATERAL_MIN OUT.jsonl
    python docs/experiments/s23_wide_offsets.py 26,48,54 3.5 9 10 wide.jsonl

Drives ``irpred-risk`` on intersection-v0 with the evaluated ``small`` lattice, except that its end
lateral offsets span +-MAX_OFFSET metres in N_OFFSETS steps (the evaluated lattice: 1.0 m, 5) and the
lateral blend takes at least LATERAL_MIN metres of arc length (evaluated: 5 m, too short for a 3.5 m
move within the curvature limit at standstill). Appends one JSON line per seed (outcome, duration, mean
speed, partner). Not an option of the package: README, "Can the AV drive around a lock?".
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict

from irpred.planning.highway import DriveConfig, HighwayPlannerPolicy, make_drive_env, run_episode
from irpred.planning.lattice import LatticeConfig
from irpred.planning.registry import build_planner


def main() -> None:
    seeds = [int(s) for s in sys.argv[1].split(",")]
    max_offset, n_offsets, lateral_min = float(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
    cfg = DriveConfig()
    lattice = LatticeConfig.preset("small", max_speed=cfg.desired_speed + 3.0,
                                   max_acceleration=-cfg.acceleration_range[0], max_offset=max_offset,
                                   n_offsets=n_offsets, lateral_distance_min=lateral_min)
    policy = HighwayPlannerPolicy(build_planner("irpred-risk", cfg, lattice=lattice, num_threads=1), cfg)
    env = make_drive_env(cfg)
    with open(sys.argv[5], "a") as out:
        for seed in seeds:
            record = asdict(run_episode(env, policy, seed, planner_name="irpred-risk", drive_config=cfg))
            keep = ("seed", "crashed", "arrived", "duration_s", "mean_speed", "partner")
            out.write(json.dumps({k: record[k] for k in keep}) + "\n")
            out.flush()


if __name__ == "__main__":
    main()
