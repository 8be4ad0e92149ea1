"""Real-time risk-aware planning: the predictor's futures feed the Rust core every cycle.

- :mod:`irpred.planning.lattice` — the Frenet candidate lattice along the AV's route;
- :mod:`irpred.planning.planner` — :class:`Planner`: predict -> candidates -> score -> select;
- :mod:`irpred.planning.predictors` — :class:`ConstantVelocityPredictor` (no checkpoint needed), the
  restart hedge's :class:`RestartModel`;
- :mod:`irpred.planning.side_pass` — :class:`SidePassConfig`, :class:`BlockedRouteTimer`: passing a standing
  car that blocks the route;
- :mod:`irpred.planning.tracking` — :class:`TrajectoryTracker` (plan -> acceleration, steering);
- :mod:`irpred.planning.highway` — closed-loop driving in highway-env, :class:`HighwayPlannerPolicy`;
- :mod:`irpred.planning.registry` — the named planners of ``irpred drive``;
- :mod:`irpred.planning.evaluate` — many seeded episodes, summaries, tables and plots;
- :mod:`irpred.planning.render` — GIF / MP4 videos and a summary page of an episode;
- :mod:`irpred.planning.trace` — per-cycle decision records of an episode (JSON Lines);
- :mod:`irpred.planning.allocator` — :func:`keep_freed_memory`: the loop reuses its memory (glibc).
"""

from __future__ import annotations

from irpred.planning.lattice import (
    DRIVE_LATTICE,
    LATTICE_PRESETS,
    Candidates,
    EgoState,
    LatticeConfig,
    PlanningError,
    ReferencePath,
    frenet_lattice,
    grid_candidates,
    planning_candidates,
    seeded_candidates,
)
from irpred.planning.planner import OBJECTIVES, Plan, Planner, planning_risk_config
from irpred.planning.predictors import ConstantVelocityPredictor, CvUncertainty, RestartModel, restart_accelerations
from irpred.planning.side_pass import BlockedRouteTimer, SidePassConfig, route_blocker
from irpred.planning.tracking import TrackerConfig, TrajectoryTracker

__all__ = [
    "DRIVE_LATTICE", "LATTICE_PRESETS", "OBJECTIVES", "BlockedRouteTimer", "Candidates", "ConstantVelocityPredictor",
    "CvUncertainty", "EgoState", "LatticeConfig", "Plan", "Planner", "PlanningError", "ReferencePath", "RestartModel",
    "SidePassConfig", "TrackerConfig", "TrajectoryTracker", "frenet_lattice", "grid_candidates", "planning_candidates",
    "planning_risk_config", "restart_accelerations", "route_blocker", "seeded_candidates",
]
