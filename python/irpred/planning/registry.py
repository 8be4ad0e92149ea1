"""The named planners of ``irpred drive`` and how each is built.

- ``idm`` — highway-env's own AV (the env's default controlled vehicle keeping its lane speed);
- ``yield`` — the data generator's rule-based yielding policy;
- ``cv-risk`` — the full planner (ethical risk) on constant-velocity predictions;
- ``irpred-prob`` — IR-Pred predictions, collision probability as the only risk term;
- ``irpred-risk`` — IR-Pred predictions with the full ethical risk (ours).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from irpred.planning.highway import RULE_POLICIES, DriveConfig, HighwayPlannerPolicy, RulePolicy
from irpred.planning.lattice import DRIVE_LATTICE, LatticeConfig, PlanningError
from irpred.planning.planner import Planner, planning_risk_config
from irpred.planning.predictors import ConstantVelocityPredictor
from irpred.planning.side_pass import SidePassConfig

__all__ = ["DRIVE_CONSISTENCY", "DRIVE_CV_HEDGE", "DRIVE_HARM_FLOOR", "DRIVE_IGNORE_FOLLOWERS", "DRIVE_KEEP_CLEAR",
           "DRIVE_RESTART_HEDGE", "DRIVE_SIDE_PASS", "DRIVE_START_ACCELERATIONS", "PLANNERS", "RULE_POLICIES",
           "build_planner", "build_policy"]

# The plan-consistency weight the named lattice planners use (Planner.consistency_weight, per metre of
# mean distance to the previous cycle's plan).
DRIVE_CONSISTENCY = 0.0
# Whether the named lattice planners leave the cars that follow the AV in its lane out of the scoring
# (Planner.ignore_followers). Off: on tuning seeds 0-299 it gave 13 crashes and 256 arrivals against 17 and
# 261 without it (the rule written down before the run asked for more arrivals; README, "The planner weights").
DRIVE_IGNORE_FOLLOWERS = False
# Whether the named lattice planners keep the junction's conflict area clear (Planner.keep_clear: a plan
# that ends inside it only when no other is as valid). Off: on tuning seeds 0-299 it gave 19 crashes and 262
# arrivals against 18 and 261 without it (the rule written down before the run asked for no more crashes;
# README, "The planner weights"); with session 35's code 24 crashes and 257 arrivals against 22 and 260.
DRIVE_KEEP_CLEAR = False
# The further start accelerations [m/s^2] of the named lattice planners' lattice presets
# (LatticeConfig.start_accelerations: the lattice built again from each, besides the AV's current
# acceleration). None: with -3, 0 and +2 the first 119 tuning seeds gave 13 crashes against 5 without
# (the rule written down before the run asked for no more crashes; README, "The planner weights").
DRIVE_START_ACCELERATIONS: tuple[float, ...] = ()
# The probability share of the constant-velocity mode the named IR-Pred planners add to every agent's
# forecast (Planner.cv_hedge). Off: at 0.2 tuning seeds 0-299 gave 14 crashes and 260 arrivals against 18 and
# 261 without (the rule written down before the run asked for more arrivals; README, "The planner weights").
DRIVE_CV_HEDGE = 0.0
# The probability of the mode in which each car speeding up keeps its acceleration (Planner.restart_hedge).
# Off: at 0.2 tuning seeds 0-299 were stopped after 241 with 21 crashes against the baseline's 16 on them (18
# on all 300; the rule written down before the run asked for no more crashes; README, "The planner weights").
DRIVE_RESTART_HEDGE = 0.0

# The harm floor of the named lattice planners per environment (RiskConfig.harm_floor: no conflict with
# an agent costs less than floor x P; `--risk harm_floor=X` overrides it; irpred-prob does not weigh harm).
# On merge-v0 every lattice-planner crash was the AV into the back of a car merging in ahead at 1-5 m/s,
# which the logistic harm rates at 0.01-0.02 per party: irpred-risk accepted such conflicts and crashed
# three times as often as irpred-prob (seeds 1000-1199, session 34). 0.05, the one value tried, on tuning
# seeds (README, "The planner weights"): merge-v0 0-99 10 -> 0 crashes, 90 -> 100 arrivals, 23.2 -> 22.0 m/s
# (the first run: no rule written before it); then, with rules written down before the runs (no more crashes,
# no fewer arrivals), roundabout-v0 0-99 6 -> 4 crashes, 90 -> 91 arrivals, 6.35 -> 5.96 m/s (taken), and
# intersection-v0 0-299 27 crashes and 250 arrivals against 22 and 260 without (not taken).
DRIVE_HARM_FLOOR: dict[str, float] = {"intersection-v0": 0.0, "roundabout-v0": 0.05, "merge-v0": 0.05}

# Whether the named lattice planners may side-pass a standing car that blocks the route, per environment
# (Planner.side_pass with the SidePassConfig defaults, the policy's BlockedRouteTimer; `--side-pass on|off`
# overrides it). Off: on intersection-v0's tuning seeds 0-299 it switched on in 15 of the 18 time-outs and
# changed no outcome (22 crashes, 260 arrivals, as without; the rule written down before the run asked for
# at least 261 arrivals; README, "Can the AV drive around a lock?"). Not tried on the other environments.
DRIVE_SIDE_PASS: dict[str, bool] = {"intersection-v0": False, "roundabout-v0": False, "merge-v0": False}

PLANNERS: dict[str, str] = {
    "idm": "highway-env's own AV (IDM lane speed, no planner)",
    "yield": "rule-based constant-velocity yielding (the data generator's)",
    "cv-risk": "lattice + full ethical risk on constant-velocity predictions",
    "irpred-prob": "lattice + IR-Pred predictions, collision probability only",
    "irpred-risk": "lattice + IR-Pred predictions, full ethical risk (ours)",
}


def _predictor(name: str, checkpoint: str) -> Any:
    if name == "cv-risk":
        return ConstantVelocityPredictor()
    import torch

    from irpred.predictor import CheckpointError, Predictor

    torch.set_num_threads(1)  # one scene per cycle: intra-op threads cost more than they give
    try:
        return Predictor.from_checkpoint(checkpoint)
    except (CheckpointError, FileNotFoundError, OSError) as exc:
        raise PlanningError(f"checkpoint: cannot load {checkpoint!r} for planner {name!r}: {exc}") from None


def build_planner(name: str, drive_config: DriveConfig | None = None, *, checkpoint: str = "reference",
                  lattice: str | LatticeConfig = DRIVE_LATTICE, num_threads: int | None = None,
                  predictor: Any = None, consistency_weight: float = DRIVE_CONSISTENCY,
                  score_all: bool = False, ignore_followers: bool = DRIVE_IGNORE_FOLLOWERS,
                  keep_clear: bool = DRIVE_KEEP_CLEAR, start_accelerations: tuple[float, ...] | None = None,
                  cv_hedge: float = DRIVE_CV_HEDGE, restart_hedge: float = DRIVE_RESTART_HEDGE,
                  compile_predictor: bool = False, side_pass: bool | None = None, **risk_overrides: Any) -> Planner:
    """The :class:`Planner` behind planner ``name`` (not for the rule policies). ``start_accelerations``:
    the lattice's further start accelerations (None: :data:`DRIVE_START_ACCELERATIONS` for a preset
    name, a given :class:`LatticeConfig`'s own). ``compile_predictor``: run the IR-Pred planners'
    forward through ``torch.compile`` (:meth:`irpred.predictor.Predictor.compile`; not the evaluated
    setting: its sums run in another order, so episodes are not the eager ones bit for bit). A given
    ``predictor`` is compiled in place then (``PlanningError`` when it has no ``compile()``); the
    constant-velocity predictor that ``cv-risk`` builds for itself has nothing to compile. ``side_pass``:
    whether the planner may side-pass a standing car that blocks its route (None: the environment's
    :data:`DRIVE_SIDE_PASS`)."""
    if name not in PLANNERS:
        raise PlanningError(f"planner: unknown name {name!r} (known: {', '.join(PLANNERS)})")
    if name in RULE_POLICIES:
        raise PlanningError(f"planner: {name!r} is a rule policy, not a Planner")
    cfg = drive_config or DriveConfig()
    desired = cfg.desired_speed
    if isinstance(lattice, LatticeConfig):
        lat = lattice if start_accelerations is None else replace(lattice, start_accelerations=start_accelerations)
    else:
        lat = LatticeConfig.preset(lattice, max_speed=desired + 3.0, max_acceleration=-cfg.acceleration_range[0],
                                   start_accelerations=DRIVE_START_ACCELERATIONS if start_accelerations is None
                                   else start_accelerations)
    # the environment's harm floor unless the caller sets one
    risk_overrides = {"harm_floor": DRIVE_HARM_FLOOR[cfg.env_id], **risk_overrides}
    risk = planning_risk_config(desired_speed=desired, lattice=lat, **risk_overrides)
    objective = "probability" if name == "irpred-prob" else "risk"
    passes = DRIVE_SIDE_PASS[cfg.env_id] if side_pass is None else side_pass
    given = predictor is not None
    if predictor is None:
        predictor = _predictor(name, checkpoint)
    # cv-risk's own constant-velocity predictor has nothing to compile; a given one must be able to
    if compile_predictor and (given or name != "cv-risk"):
        if not callable(getattr(predictor, "compile", None)):
            raise PlanningError(f"compile_predictor: the given predictor ({type(predictor).__name__}) has no "
                                "compile() method")
        predictor.compile()  # a RuntimeError naming compile where TorchInductor cannot build it
    return Planner(predictor, risk_config=risk,
                   lattice_config=lat, objective=objective, num_threads=num_threads,
                   consistency_weight=consistency_weight, score_all=score_all,
                   ignore_followers=ignore_followers, keep_clear=keep_clear, cv_hedge=cv_hedge,
                   restart_hedge=restart_hedge, side_pass=SidePassConfig() if passes else None)


def build_policy(name: str, drive_config: DriveConfig | None = None, **kwargs: Any) -> Any:
    """A policy object (``policy(env) -> action``) for planner ``name``."""
    if name not in PLANNERS:
        raise PlanningError(f"planner: unknown name {name!r} (known: {', '.join(PLANNERS)})")
    if name in RULE_POLICIES:
        return RulePolicy(name)
    cfg = drive_config or DriveConfig()
    return HighwayPlannerPolicy(build_planner(name, cfg, **kwargs), cfg)
