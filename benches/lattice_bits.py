"""How far the Rust lattice build is from the NumPy code it replaced, on recorded planning cycles.

    python benches/lattice_bits.py --episodes 3        # the cycles of benches/bench_planning.py

Records ``--episodes`` intersection-v0 episodes with ``irpred-risk`` (as ``bench_planning.py`` does),
then for every ``--every``-th cycle builds the ``default`` lattice with ``irpred.planning.lattice._build``
(Rust) and with the NumPy oracle of ``tests/test_lattice_build.py``, and prints how many state values
differ and by how much at most (the max |jerk| must agree exactly).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from irpred._argtypes import positive_int

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benches"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=positive_int, default=3)
    parser.add_argument("--seed", type=int, default=500)
    parser.add_argument("--every", type=positive_int, default=5)
    args = parser.parse_args()

    from bench_planning import record_cycles
    from test_lattice_build import _numpy_build

    from irpred.planning.highway import DriveConfig
    from irpred.planning.lattice import _build, _grid_parameters, _lattice_axes
    from irpred.planning.registry import build_planner

    cycles = record_cycles("irpred-risk", args.episodes, args.seed, 1)
    planner = build_planner("irpred-risk", DriveConfig(), lattice="default", num_threads=1)
    cfg = planner.lattice_config
    v, d, t = _grid_parameters(*_lattice_axes(cfg), cfg.durations)
    total = differing = 0
    worst = 0.0
    for scene, route, speed, yaw in cycles[:: args.every]:
        ref, ego = planner._reference(route), planner.ego_state(scene, speed, 0.0, yaw)
        got, got_jerk = _build(ref, ego, v, d, t, cfg)
        want, want_jerk = _numpy_build(ref, ego, v, d, t, cfg)
        if not np.array_equal(got_jerk, want_jerk):
            raise SystemExit("max |jerk| differs")
        total += got.size
        differing += int((got != want).sum())
        worst = max(worst, float(np.abs(got - want).max()))
    print(f"{len(cycles[:: args.every])} cycles, {total:,} state values: {differing:,} differ, "
          f"at most by {worst:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
