"""Every result array of the planning fixtures and the quick benchmark workloads, for a bit-for-bit
comparison of two builds of the core (the "704,658 values" of benches/README.md since session 26).

    .venv/bin/python docs/experiments/bits_snapshot.py dump before.pkl    # with the old build installed
    .venv/bin/python docs/experiments/bits_snapshot.py dump after.pkl     # with the new one
    .venv/bin/python docs/experiments/bits_snapshot.py compare before.pkl after.pkl

Run each dump under every ``IRPRED_ISA`` level to compare (``baseline``, ``avx2``, ``avx512`` and
unset for the default). ``compare`` prints the number of values and every array whose bytes differ,
and exits 1 if any does.
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent.parent
sys.path.insert(0, str(ROOT / "benches"))


def _arrays(scores: object) -> dict[str, np.ndarray]:
    return {k: np.asarray(getattr(scores, k)) for k in dir(scores)
            if not k.startswith("_") and isinstance(getattr(scores, k), np.ndarray)}


def dump(path: str) -> None:
    import record_planning
    import workloads

    import irpred

    out = {}
    for fixture in sorted(record_planning.FIXTURES.glob("*.npz")):
        out[fixture.stem] = _arrays(irpred.score_candidates(**record_planning.load(fixture), num_threads=2))
    for name in ("intersection", "multimodal", "dense"):
        workload = getattr(workloads, name)(quick=True)
        out[name] = _arrays(irpred.score_candidates(**workload.score_kwargs(), num_threads=2))
    with open(path, "wb") as f:
        pickle.dump(out, f)
    print(f"{sum(a.size for v in out.values() for a in v.values())} values from {irpred._riskcore.__file__}")


def compare(a_path: str, b_path: str) -> int:
    with open(a_path, "rb") as f:
        a = pickle.load(f)
    with open(b_path, "rb") as f:
        b = pickle.load(f)
    values, differing = 0, 0
    for name in a:
        for field, x in a[name].items():
            y = b[name][field]
            values += x.size
            if x.shape != y.shape or x.tobytes() != y.tobytes():
                differing += 1
                print(f"differs: {name}.{field}")
    print(f"values {values}, differing arrays {differing}")
    return 1 if differing else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "dump":
        dump(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        sys.exit(__doc__)
