"""Session 25 experiment: could a lower bound on the risk terms let ``select`` skip candidates?

    python docs/experiments/s25_select_bound_oracle.py [FIXTURE ...]     # default: every recorded cycle

``select`` (crates/riskcore/src/select.rs) scores every candidate that passes the risk-free checks and
whose planner terms alone are below the best level-10 cost found, because the rest of the cost,
w_risk L_risk, is only known to be >= 0. On ``select_00`` (benches/README, "The planner's call has a
tail") that is most of the 4,040 candidates. From the full scores of each recorded cycle, so with
*perfect* knowledge (an upper limit on what any real bound could do), this script counts how many of
those candidates a lower bound on L_risk could rule out:

- ``safety``: the exact safety term w_risk w_s c_s (c_s is monotone in every risk, so lower bounds of
  risks give lower bounds of it);
- ``safety + care, zeros known``: the exact safety term plus the part of the care term c_c (the
  spread of the risks, not monotone in them) that lower bounds alone can prove: an entry known to be
  exactly 0 (an agent out of the candidate's reach) against the true values of the others;
- ``partial scoring``: score a candidate's agents one at a time, in the best possible order (largest
  risk first, which no real scorer knows in advance), and stop as soon as the agents scored so far
  prove the cost above the best: the scored agents' risks are exact, every other entry is only known
  to be >= 0, and an unknown entry u adds at least min_x sum_i |r_i - x| over the known entries to
  the spread (|r_i - u| summed over i is convex in u). Prints how many candidates stop early and what
  share of the agent work (agents within reach) is saved.

Not an option of the package: benches/README, "Would a risk bound prune the planner's call?".
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benches"))

import record_planning  # noqa: E402

import irpred  # noqa: E402


def min_abs_sum(values: np.ndarray, lower: float = 0.0) -> float:
    """min over x >= ``lower`` of sum_i |values_i - x| (convex, piecewise linear: a kink or ``lower``)."""
    if values.size == 0:
        return 0.0
    xs = np.append(values, lower)
    xs = xs[xs >= lower]
    return float(min(np.abs(values - x).sum() for x in xs))


def cost_lower_bound(c: int, known: list[int], planner: np.ndarray, er: np.ndarray, ar: np.ndarray,
                     config: irpred.RiskConfig) -> float:
    """The cost candidate ``c`` has at least when only the agents ``known`` have been scored (exact risks
    ``er`` / ``ar``, (C, N)); ``paper`` care: the spread over r = [sum_j R_ego,j, R_obs,1, ..., R_obs,N]."""
    n = er.shape[1]
    unknown = n - len(known)
    obs = ar[c, known]
    ego_known = float(er[c, known].sum())
    spread = float(np.abs(obs[:, None] - obs[None, :]).sum())
    if unknown == 0:
        spread += 2.0 * float(np.abs(ego_known - obs).sum())
    else:
        # each unknown R_obs entry, and the ego entry (>= the known agents' ego risks), against the known
        spread += 2.0 * unknown * min_abs_sum(obs) + 2.0 * min_abs_sum(obs, ego_known)
    safety = (ego_known + float(obs.sum())) / (2 * n)
    care = spread / n
    return float(planner[c] + config.w_risk * (config.w_safety * safety + config.w_care * care))


def analyse(path: Path) -> None:
    kw = record_planning.load(path)
    config = kw["config"]
    if config.care != "paper":
        raise SystemExit(f"{path.name}: care {config.care!r}; this script models 'paper' (all pairs) only")
    full = irpred.score_candidates(**kw)
    chosen = irpred.score_candidates(**kw, only_best=True)
    cost = np.asarray(full.cost)
    best = float(cost[full.best])
    planner = cost - config.w_risk * np.asarray(full.risk_loss)
    safety = config.w_risk * config.w_safety * np.asarray(full.safety)
    er, ar = np.asarray(full.ego_risk), np.asarray(full.agent_risk)
    n = er.shape[1]
    r = np.concatenate([er.sum(axis=1, keepdims=True), ar], axis=1)
    zeros = (r == 0).sum(axis=1)
    care_zeros = config.w_risk * config.w_care * 2.0 * zeros * r.sum(axis=1) / n
    # the candidates phase 1 scores: below the best on planner terms and past the risk-free checks
    # (validity 3 or 10; levels 0-2 are decided without risks and never scored there)
    need = np.flatnonzero((planner < best) & np.isin(np.asarray(full.validity), (3, 10)))
    print(f"{path.stem}: {len(cost)} candidates, {n} agents; best {full.best}: cost {best:.4f} = planner "
          f"{planner[full.best]:.4f} + safety {safety[full.best]:.4f} + care "
          f"{config.w_risk * config.w_care * full.care[full.best]:.4f} + responsiveness "
          f"{config.w_risk * config.w_responsiveness * full.responsiveness[full.best]:.2g}")
    print(f"  select scores {chosen.n_scored}; past the risk-free checks with planner terms below the best "
          f"cost: {len(need)}")
    print(f"  ruled out by the exact safety term: {int((planner[need] + safety[need] >= best).sum())}")
    print(f"  ruled out by safety + care with the zeros known: "
          f"{int((planner[need] + safety[need] + care_zeros[need] >= best).sum())}")
    within_reach = (er + ar) > 0
    stopped, work, total = 0, 0, 0
    for c in need:
        reach = [int(j) for j in np.argsort(-(er[c] + ar[c])) if within_reach[c, j]]
        known = [j for j in range(n) if not within_reach[c, j]]
        total += len(reach)
        used = len(reach)
        for k, j in enumerate(reach):
            if cost_lower_bound(c, known, planner, er, ar, config) >= best:
                used = k
                break
            known.append(j)
        stopped += used < len(reach)
        work += used
    share = 1.0 - work / total if total else 0.0
    print(f"  partial scoring in the best order: {stopped} stop early; agent work {work} of {total} "
          f"({100 * share:.0f} % saved)")


def main() -> None:
    names = sys.argv[1:] or sorted(p.stem for p in record_planning.FIXTURES.glob("*.npz"))
    for name in names:
        analyse(record_planning.FIXTURES / f"{name}.npz")


if __name__ == "__main__":
    main()
