"""Session 30 experiment: how many tetrachoric terms two stopping rules need (benches/README "Session 30").

    .venv/bin/python docs/experiments/s30_series_stop_rules.py

The series P = I1 I2 + sum_n rho^n / n! D_n(a1, b1) D_n(a2, b2) (`riskcore::bvn::tetrachoric_rectangle`,
D_n = phi(a) He_{n-1}(a) - phi(b) He_{n-1}(b)) stops in the core when Cramer's inequality proves the rest
below the tolerance. A second proof: Parseval's identity for the interval's indicator in the Hermite basis
gives sum_{n>=1} D_n^2 / n! = I (1 - I), so by Cauchy-Schwarz the rest after N terms is at most
|rho|^(N+1) sqrt(E1 E2) with E = I (1 - I) - sum_{n<=N} D_n^2 / n!, known from the terms already made.
This counts the terms each rule needs (the Parseval rule taken together with Cramer's, in plain double
arithmetic with no allowance for rounding, so its count is a lower bound of what a proven version would
need) on random rectangles of the sizes the workloads see, for two tolerances.
"""

from __future__ import annotations

from math import erfc, exp, factorial, pi, sqrt

import numpy as np

CRAMER_K = 1.0865  # riskcore::bvn::CRAMER_K


def upper_tail(x: float) -> float:
    return 0.5 * erfc(x / sqrt(2.0))


def terms_needed(a1: float, b1: float, a2: float, b2: float, rho: float, tol: float, parseval: bool) -> int:
    ar = abs(rho)
    xs = [a1, b1, a2, b2]
    # the core's units: g = e^(-x^2/2) He_{k-1}(x), so D_n = g(a) - g(b) is sqrt(2 pi) times the true one
    g = [exp(-x * x / 2.0) for x in xs]
    g_prev = [0.0] * 4
    i1 = upper_tail(a1) - upper_tail(b1)
    i2 = upper_tail(a2) - upper_tail(b2)
    e1 = sqrt(g[0]) + sqrt(g[1])
    e2 = sqrt(g[2]) + sqrt(g[3])
    scale = CRAMER_K**2 * e1 * e2 / (2.0 * pi * (1.0 - ar))
    energy1, energy2 = 2.0 * pi * i1 * (1.0 - i1), 2.0 * pi * i2 * (1.0 - i2)
    k, arn1 = 0, ar
    while scale * arn1 / (k + 1) > tol:
        if parseval and arn1 * sqrt(max(energy1, 0.0) * max(energy2, 0.0)) / (2.0 * pi) <= tol:
            break
        if k > 0:
            g, g_prev = [xs[i] * g[i] - (k - 1) * g_prev[i] for i in range(4)], g
        k += 1
        d1, d2 = g[0] - g[1], g[2] - g[3]
        energy1 -= d1 * d1 / factorial(k)
        energy2 -= d2 * d2 / factorial(k)
        arn1 *= ar
    return k


def main() -> None:
    rng = np.random.default_rng(0)
    print("|rho| max | Cramer 1e-13 | Cramer 1e-11 | with Parseval 1e-13 | with Parseval 1e-11  (mean terms)")
    for rho_max in (0.1, 0.3, 0.5):
        cases = []
        for _ in range(2000):
            c1, c2 = rng.normal(0.0, 2.0, 2)
            w1, w2 = rng.uniform(0.5, 4.0, 2)
            cases.append((c1 - w1, c1 + w1, c2 - w2, c2 + w2, rng.uniform(-rho_max, rho_max)))
        row = [np.mean([terms_needed(*c, tol=tol, parseval=p) for c in cases])
               for p, tol in ((False, 1e-13), (False, 1e-11), (True, 1e-13), (True, 1e-11))]
        print(f"{rho_max:9} | " + " | ".join(f"{v:.2f}" for v in row))


if __name__ == "__main__":
    main()
