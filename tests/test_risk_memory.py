"""A result too large to allocate raises MemoryError before any work starts; the process survives.

Regression (issue 10, point 8): ``collision_probability`` for 100k x 16 x 6 x 50 (3.8 GB) under a
memory limit killed the process with SIGABRT (an infallible allocation failed inside the core).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

CHILD = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from irpred import collision_probability, score_candidates
    # 1.5 GB of address space: the inputs fit, the 3.8 GB result does not.
    resource.setrlimit(resource.RLIMIT_AS, (1_500_000_000, 1_500_000_000))
    C, N, M, T = 100_000, 16, 6, 50
    ego = np.zeros((C, T, 4)); ego[..., 3] = 10.0
    means = np.zeros((N, M, T, 2)); means[..., 0] = 100.0
    covs = np.broadcast_to(np.eye(2), (N, M, T, 2, 2)).copy()
    sizes = np.full((N, 2), 2.0)
    kinds = ["car"] * N
    try:
        collision_probability(ego, means, covs, sizes, kinds, num_threads=1)
    except MemoryError as e:
        print("MemoryError:", e)
    else:
        print("no error")
    sys.exit(0)
    """
)


def test_huge_collision_probability_raises_memory_error_instead_of_aborting() -> None:
    proc = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"child died with {proc.returncode}: {proc.stderr[-2000:]}"
    assert "MemoryError: collision_probability: could not allocate 3.84 GB (3840000000 bytes) for the result " \
           "(C, N, M, T)" in proc.stdout, proc.stdout


AGENT_TABLE_CHILD = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from irpred import collision_probability, score_candidates
    # 6 million (agent, mode, step) entries: 96 MB of means (the covariances broadcast, no memory), 1.6 GB
    # of the core's per-step agent table, under a 1.2 GB address-space limit
    N, M, T = 2000, 6, 500
    ego = np.zeros((1, T, 4)); ego[..., 3] = 10.0
    means = np.zeros((N, M, T, 2)); means[..., 0] = 100.0
    covs = np.broadcast_to(np.eye(2), (N, M, T, 2, 2))
    sizes = np.full((N, 2), 2.0)
    resource.setrlimit(resource.RLIMIT_AS, (1_200_000_000, 1_200_000_000))
    for fn in (score_candidates, collision_probability):
        try:
            fn(ego, means, covs, sizes, ["car"] * N, num_threads=1)
        except MemoryError as e:
            print("MemoryError:", e)
        else:
            print("no error")
    sys.exit(0)
    """
)


def test_session_38_a_huge_agent_table_raises_memory_error_instead_of_aborting() -> None:
    """Session 38: the core's per-(agent, mode, step) table (272 bytes an entry, 5.7 times the means and
    covariances) was allocated infallibly before the outputs' fallible probe: under a memory limit a
    prediction of 96 MB killed the process with SIGABRT ("memory allocation of 1632000000 bytes failed")."""
    proc = subprocess.run([sys.executable, "-c", AGENT_TABLE_CHILD], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"child died with {proc.returncode}: {proc.stderr[-2000:]}"
    assert "MemoryError: score: could not allocate 1.63 GB" in proc.stdout, proc.stdout
    assert "MemoryError: collision_probability: could not allocate 1.63 GB" in proc.stdout, proc.stdout
    # session 39: the message named "the result" although the agent table's allocation had failed
    table = "GB (1632000000 bytes) for the agent table's per-(agent, mode, step) entries ("
    assert proc.stdout.count(table) == 2 and "for the result" not in proc.stdout, proc.stdout


def test_session_39_the_memory_check_comes_before_the_values_are_read() -> None:
    """Session 39: the outputs' memory was asked for after every value had been checked, so a zero-stride
    view of 1e9 candidates read all of them (10 s) before its MemoryError, and 2^40 ran for minutes (spec
    section 8: "before any work starts"). The probe runs on the extents now: a view whose values are NaN
    gets the MemoryError (the NaN check would have refused it first), at once, in both entry points."""
    import numpy as np

    from irpred import collision_probability, score_candidates

    ego = np.broadcast_to(np.array([np.nan, 0.0, 0.0, 5.0]), (2**40, 50, 4))
    means = np.broadcast_to(np.array([100.0, 100.0]), (2, 1, 50, 2))
    covs = np.broadcast_to(np.eye(2), (2, 1, 50, 2, 2))
    for fn, what in ((score_candidates, "the per-candidate results"),
                     (collision_probability, "the result (C, N, M, T)")):
        try:
            fn(ego, means, covs, [[4.5, 1.8]] * 2, ["car"] * 2, num_threads=1)
        except MemoryError as e:
            assert f"for {what}" in str(e), str(e)
        else:
            raise AssertionError(f"{fn.__name__}: no MemoryError")
