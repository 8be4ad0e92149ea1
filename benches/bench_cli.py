"""Start-up cost of the ``irpred`` command: wall time of ``irpred --help`` and the peak memory (max
RSS) of ``irpred demo --static``, each in a fresh interpreter (issue 11: --help < 0.5 s, the static
demo < 200 MB, so neither may import torch).

    python benches/bench_cli.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from irpred._argtypes import positive_int  # (a light import: the package loads lazily)

# run one command in a child and report its own max RSS (ru_maxrss of RUSAGE_CHILDREN is in KiB on Linux)
_MEASURE = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def _peak_mib(argv: list[str]) -> float:
    out = subprocess.run([sys.executable, "-c", _MEASURE, *argv], check=True, capture_output=True, text=True)
    return int(out.stdout.split()[-1]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=positive_int, default=5)
    args = parser.parse_args()
    irpred = [sys.executable, "-m", "irpred"]
    help_s = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        subprocess.run([*irpred, "--help"], check=True, stdout=subprocess.DEVNULL)
        help_s.append(time.perf_counter() - start)
    with tempfile.TemporaryDirectory() as tmp:
        demo = [*irpred, "demo", "--static", "--out", os.path.join(tmp, "demo.png")]
        demo_mib = [_peak_mib(demo) for _ in range(args.repeats)]
        help_mib = _peak_mib([*irpred, "--help"])
    print(f"irpred --help: median {statistics.median(help_s):.3f} s, min {min(help_s):.3f} s "
          f"({args.repeats} runs), max RSS {help_mib:.0f} MiB")
    print(f"irpred demo --static: max RSS median {statistics.median(demo_mib):.0f} MiB, "
          f"max {max(demo_mib):.0f} MiB ({args.repeats} runs)")


if __name__ == "__main__":
    main()
