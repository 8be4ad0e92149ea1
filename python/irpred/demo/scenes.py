"""Built-in scoring scenes: a deterministic urban junction used by the demo and the quick-start.

The scene is generated, never downloaded: the ego drives east in the right lane of a two-lane road
towards a four-way junction 30 m ahead; around it a lead car, a follower, an oncoming car, a car
crossing from the south, a car waiting at the north stop line, a pedestrian on the zebra crossing
and a cyclist at the kerb. Predictions are single-mode, constant velocity, with covariances that grow
with the horizon (along-track faster than cross-track), as a real predictor's would.

Candidates come from :func:`frenet_candidates`: end speed x lateral offset from the planner's Frenet
lattice (:mod:`irpred.planning.lattice`) on a straight reference, the one generator of the package.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from irpred.risk.scoring import DEFAULT_EGO_SIZE

FloatArray = npt.NDArray[np.float64]

LANE_WIDTH_M = 3.5
JUNCTION_X_M = 30.0


@dataclass(frozen=True)
class ScoringScene:
    """Inputs of one :func:`irpred.score_candidates` call, plus what a picture needs."""

    name: str
    ego_states: FloatArray  # (C, T, 4)
    candidate_params: FloatArray  # (C, 2) end speed [m/s], lateral offset [m]
    agent_means: FloatArray  # (N, 1, T, 2)
    agent_covs: FloatArray  # (N, 1, T, 2, 2)
    agent_yaws: FloatArray  # (N, 1, T): given, so a standing car keeps its real heading
    agent_sizes: FloatArray  # (N, 2)
    agent_types: tuple[str, ...]
    agent_names: tuple[str, ...]
    road_boundary: tuple[FloatArray, ...]
    reference_path: FloatArray  # (K, 2)
    dt: float
    ego_size: tuple[float, float] = DEFAULT_EGO_SIZE

    def score_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :func:`irpred.score_candidates`."""
        return dict(
            ego_states=self.ego_states,
            agent_means=self.agent_means,
            agent_covs=self.agent_covs,
            agent_yaws=self.agent_yaws,
            agent_sizes=self.agent_sizes,
            agent_types=list(self.agent_types),
            ego_size=self.ego_size,
            dt=self.dt,
            road_boundary=list(self.road_boundary),
            reference_path=self.reference_path,
        )


def frenet_candidates(
    start_xy: tuple[float, float],
    start_speed: float,
    end_speeds: npt.ArrayLike,
    lateral_offsets: npt.ArrayLike,
    *,
    steps: int,
    dt: float,
    ramp_s: float = 2.0,
) -> tuple[FloatArray, FloatArray]:
    """Candidate trajectories along the +x axis: (C, T, 4) states and (C, 2) parameters.

    The planner's lattice (:func:`irpred.planning.grid_candidates`) on a straight reference through
    ``start_xy``: the speed goes from ``start_speed`` to each end speed within ``ramp_s`` seconds (a
    quartic, then held), the lateral offset blends in along the path (a quintic in arc length). Step t
    is the state at time (t + 1) dt.
    """
    from irpred.planning.lattice import EgoState, LatticeConfig, ReferencePath, grid_candidates

    x0, y0 = float(start_xy[0]), float(start_xy[1])
    reference = ReferencePath(np.array([[x0 - 50.0, y0], [x0 + 400.0, y0]]))
    config = LatticeConfig(horizon_steps=steps, dt=dt)
    cand = grid_candidates(reference, EgoState(x0, y0, 0.0, float(start_speed)), end_speeds,
                           np.asarray(lateral_offsets, dtype=np.float64), (float(ramp_s),), config, drop_jerky=False)
    return cand.states, np.stack([cand.end_speed, cand.end_offset], axis=-1)


def _constant_velocity(
    start: tuple[float, float], velocity: tuple[float, float], steps: int, dt: float
) -> FloatArray:
    t = (np.arange(steps) + 1.0) * dt
    return np.stack([start[0] + velocity[0] * t, start[1] + velocity[1] * t], axis=-1)


def _growing_covariance(heading: float, steps: int, dt: float, base: float = 0.15) -> FloatArray:
    """Covariances rotated into the agent heading: sigma_along = base + 0.35 t, sigma_across = base + 0.08 t."""
    t = (np.arange(steps) + 1.0) * dt
    s_along = (base + 0.35 * t) ** 2
    s_across = (base + 0.08 * t) ** 2
    c, s = np.cos(heading), np.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    diag = np.zeros((steps, 2, 2))
    diag[:, 0, 0] = s_along
    diag[:, 1, 1] = s_across
    return rot @ diag @ rot.T


def junction_scene(*, steps: int = 40, dt: float = 0.1) -> ScoringScene:
    """The default demo scene (225 candidates, 8 agents, ``steps`` steps of ``dt``)."""
    ego_y = -LANE_WIDTH_M / 2
    ego_states, params = frenet_candidates(
        (0.0, ego_y),
        8.0,
        np.linspace(0.0, 14.0, 15),
        np.linspace(-2.1, 2.1, 15),
        steps=steps,
        dt=dt,
    )
    # name, type, (length, width), start, velocity
    agents = [
        ("lead car", "car", (4.5, 1.8), (18.0, ego_y), (9.0, 0.0)),
        ("follower", "car", (4.6, 1.9), (-14.0, ego_y), (7.5, 0.0)),
        ("oncoming car", "car", (4.4, 1.8), (55.0, LANE_WIDTH_M / 2), (-9.0, 0.0)),
        ("crossing car", "van", (5.2, 2.0), (JUNCTION_X_M + 1.75, -30.0), (0.0, 7.0)),
        ("waiting car", "car", (4.5, 1.8), (JUNCTION_X_M - 1.75, 9.0), (0.0, 0.0)),
        ("pedestrian", "pedestrian", (0.6, 0.6), (22.0, -8.0), (0.0, 1.4)),
        ("cyclist", "cyclist", (1.8, 0.6), (4.0, -3.0), (4.5, 0.0)),
        ("bus", "bus", (12.0, 2.5), (-30.0, LANE_WIDTH_M / 2), (0.0, 0.0)),
    ]
    means, covs, yaws, sizes, types, names = [], [], [], [], [], []
    for name, kind, size, start, vel in agents:
        heading = float(np.arctan2(vel[1], vel[0])) if np.hypot(*vel) > 0 else (np.pi / 2 if kind == "car" else 0.0)
        means.append(_constant_velocity(start, vel, steps, dt)[None])
        covs.append(_growing_covariance(heading, steps, dt)[None])
        yaws.append(np.full((1, steps), heading))
        sizes.append(size)
        types.append(kind)
        names.append(name)
    half = LANE_WIDTH_M
    gap = (JUNCTION_X_M - 6.0, JUNCTION_X_M + 6.0)
    boundary = (
        np.array([[-40.0, -half], [gap[0], -half]]),
        np.array([[gap[1], -half], [90.0, -half]]),
        np.array([[-40.0, half], [gap[0], half]]),
        np.array([[gap[1], half], [90.0, half]]),
    )
    reference = np.array([[-40.0, ego_y], [90.0, ego_y]])
    return ScoringScene(
        name="junction",
        ego_states=ego_states,
        candidate_params=params,
        agent_means=np.stack(means),
        agent_covs=np.stack(covs),
        agent_yaws=np.stack(yaws),
        agent_sizes=np.array(sizes, dtype=np.float64),
        agent_types=tuple(types),
        agent_names=tuple(names),
        road_boundary=boundary,
        reference_path=reference,
        dt=dt,
    )
