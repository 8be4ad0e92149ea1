"""The planning cycle: predict -> build candidates -> score with the Rust core -> select.

:class:`Planner` is the loop's one cycle. ``planner.plan(scene, route)`` runs

1. ``predictor.predict(scene)`` — IR-Pred (multi-modal, per-step covariances) or any predictor with
   that interface (:class:`~irpred.planning.ConstantVelocityPredictor`);
2. :meth:`~irpred.prediction.ScenePrediction.scorer_inputs` — the other agents' modes, covariances,
   yaws, sizes, types and joint-mode probabilities (without the agents that cannot reach any
   candidate, and, with ``ignore_followers``, without the cars following the AV in its lane);
3. the Frenet lattice along ``route`` plus, when the predictor predicts the AV, candidates around each
   of its K AV futures (the seed paper's risk-aware refinement of the predicted AV trajectory);
4. :func:`irpred.score_candidates` (expected over modes, road edges of the scene's map as boundary);
5. the best candidate: minimum total cost among the highest validity level present (with
   ``keep_clear``, among the candidates that keep the junction's conflict area clear unless the others
   reach a higher level).

Objectives: ``"risk"`` (the full ethical risk, L_risk, plus the planner terms) or ``"probability"``
(collision probability as the only risk term: the sum over agents of each agent's max-over-time
collision probability, as Frenetix-style planners do, plus the same planner terms).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from irpred.planning.lattice import (
    Candidates,
    EgoState,
    LatticeConfig,
    PlanningError,
    ReferencePath,
    frenet_lattice,
    planning_candidates,
)
from irpred.planning.side_pass import SidePassConfig
from irpred.prediction import AgentForecast, ScenePrediction
from irpred.risk import RiskConfig, RiskScores, Validity, score_candidates
from irpred.scene import HISTORY_FEATURES, MAP_TYPES, Scene, wrap_angle

__all__ = ["OBJECTIVES", "Plan", "Planner", "PredictorLike", "planning_risk_config"]

OBJECTIVES: tuple[str, ...] = ("risk", "probability")
_EDGE = MAP_TYPES.index("road_edge")
_VX, _VY = HISTORY_FEATURES.index("vx"), HISTORY_FEATURES.index("vy")
_X, _Y, _YAW = (HISTORY_FEATURES.index(f) for f in ("x", "y", "yaw"))
_LENGTH, _WIDTH = HISTORY_FEATURES.index("length"), HISTORY_FEATURES.index("width")
# A follower drives within this of the AV's heading (see Planner.followers).
_FOLLOWER_HEADING = np.pi / 6
# An agent whose every predicted mean stays this many standard deviations (plus both half-diagonals)
# away from every candidate's reach cannot change any probability above the core's 1e-12 gate.
_RELEVANCE_SIGMAS = 8.0


class PredictorLike(Protocol):
    def predict(self, scenes: Any) -> list[ScenePrediction]: ...


def predictor_step(predictor: Any) -> float | None:
    """The step [s] of ``predictor``'s futures where it says: ``dt`` (the constant-velocity
    predictor) or its checkpoint's ``config.model.dt`` (IR-Pred); None for a predictor that does not."""
    step = getattr(predictor, "dt", None)
    if step is None:
        step = getattr(getattr(getattr(predictor, "config", None), "model", None), "dt", None)
    return float(step) if isinstance(step, (int, float)) and not isinstance(step, bool) else None


def planning_risk_config(*, desired_speed: float = 9.0, lattice: LatticeConfig | None = None,
                         **overrides: Any) -> RiskConfig:
    """The risk configuration the planner uses by default: the core's risk model with the planner
    terms switched on (speed towards ``desired_speed``, a small jerk and lateral-offset penalty) and
    the lattice's kinematic limits as validity limits."""
    # desired_speed="9" was a raw TypeError of max(), lattice="small" an AttributeError (session 39)
    if isinstance(desired_speed, (bool, np.bool_)) or not isinstance(desired_speed, (int, float, np.integer,
                                                                                     np.floating)):
        raise PlanningError(f"desired_speed: must be a number [m/s], got {desired_speed!r}")
    if lattice is not None and not isinstance(lattice, LatticeConfig):
        raise PlanningError(f"lattice: must be a LatticeConfig or None (LatticeConfig.preset(name) for a preset), "
                            f"got {type(lattice).__name__}")
    lattice = lattice or LatticeConfig()
    values: dict[str, Any] = dict(
        # w_risk chosen on tuning seeds 0-99 (never the evaluation seeds 1000-1299) with the shipped
        # reference: irpred-risk crashed in 12 % / 6 % of seeds 0-99 with w_risk 3 / 6 (arrived 85 / 88 %,
        # 7.85 / 7.29 m/s); 12 crashed on 5 of seeds 0-33 against 2 with 6, and drove slower (6.6 m/s)
        w_risk=6.0, w_speed=0.1, desired_speed=float(desired_speed), w_lateral=0.05, w_jerk=0.002,
        max_acceleration=lattice.max_acceleration, max_curvature=lattice.max_curvature,
        max_speed=max(lattice.max_speed, desired_speed) + 5.0,
    )
    values.update(overrides)
    return RiskConfig(**values)


@dataclass
class Plan:
    """The outcome of one planning cycle.

    ``trajectory`` (T, 4) world x, y, yaw, speed of the chosen candidate (step t at (t + 1) dt);
    ``candidate`` its index in ``candidates``, ``family`` which family it came from (``lattice``, a
    further start acceleration's ``lattice:a0=<value>``, ``prediction:k`` around the predictor's AV
    future k, or ``side-pass``); ``cost`` (C,) the objective's cost per candidate (NaN where the
    candidate was not scored); ``scores`` the core's :class:`~irpred.RiskScores` (``scores.scored``
    marks the candidates whose risks were computed, None when all were: ``Planner(score_all=...)``);
    ``prediction`` the predictor's output; ``forecast`` the agents that were scored; ``timings_ms`` per
    stage [ms]: ``predict`` (the predictor), ``build`` (the reference path from the route, the
    candidates and the agents' scorer inputs), ``score`` (the core), ``select`` (the cost and the
    choice), and ``total`` (their sum, the whole cycle)."""

    trajectory: np.ndarray
    candidate: int
    family: str
    candidates: Candidates
    cost: np.ndarray
    scores: RiskScores
    prediction: ScenePrediction
    forecast: AgentForecast
    timings_ms: dict[str, float] = field(default_factory=dict)

    def summary(self) -> str:
        c = self.candidate
        info = self.scores.explain(c)
        critical = ""
        if "critical_agent" in info and info["critical_prob"] > 0:
            slot = int(self.forecast.index[info["critical_agent"]])
            critical = f", critical agent {slot} P={info['critical_prob']:.2g}"
        t = self.timings_ms
        return (f"{self.family} v_end={self.candidates.end_speed[c]:.1f} d_end={self.candidates.end_offset[c]:+.1f} "
                f"T={self.candidates.duration[c]:.1f}s cost={self.cost[c]:.3g} L_risk={info['risk_loss']:.3g} "
                f"validity={info['validity']}{critical} | {len(self.candidates)} cand x {len(self.forecast)} agents "
                f"in {t.get('total', 0):.0f} ms (predict {t.get('predict', 0):.0f}, build {t.get('build', 0):.0f}, "
                f"score {t.get('score', 0):.0f})")


def _with_extra_mode(forecast: AgentForecast, means: np.ndarray, covariances: np.ndarray, yaws: np.ndarray,
                     weight: np.ndarray) -> AgentForecast:
    """``forecast`` with one more mode per agent (``means`` (n, T, 2), ``covariances`` (n, T, 2, 2),
    ``yaws`` (n, T)) of probability ``weight[i]`` for agent i, whose other modes keep 1 - ``weight[i]``
    of theirs: the hedges' one way of adding a hypothesis."""
    w = weight[:, None]
    return AgentForecast(means=np.concatenate([forecast.means, means[:, None]], axis=1),
                         covariances=np.concatenate([forecast.covariances, covariances[:, None]], axis=1),
                         yaws=np.concatenate([forecast.yaws, yaws[:, None]], axis=1),
                         mode_probs=np.concatenate([(1.0 - w) * forecast.mode_probs, w], axis=1),
                         sizes=forecast.sizes, types=forecast.types, index=forecast.index)


class Planner:
    """One planning cycle per call of :meth:`plan`; see the module docstring.

    Args:
        predictor: anything with ``predict(scenes) -> list[ScenePrediction]``.
        risk_config: the core's configuration (a :class:`~irpred.RiskConfig`, or a dict of its fields,
            made into one as :func:`irpred.score_candidates` does); :func:`planning_risk_config` when
            omitted (or empty). The core's validity limits (``max_acceleration``, ``max_curvature``,
            ``max_speed``) are this config's own: a config of your own keeps them whatever the
            lattice's, so build it with ``planning_risk_config(lattice=..., **changes)`` to keep the
            lattice's limits.
        lattice_config: the candidate set; :class:`LatticeConfig` defaults (about 1,000) when omitted.
            Its ``dt`` and ``horizon_steps`` must be the predictor's step and horizon (checked: the
            step where the predictor states it, the horizon on every cycle).
        replan_hz: the rate :meth:`plan` is called at: the ``previous`` plan it is given was chosen
            1 / replan_hz s earlier, and the consistency term compares against it at that shift
            (:meth:`deviation`). It sets no clock of its own; :class:`~irpred.planning.highway.HighwayPlannerPolicy`
            plans on every env step and refuses a planner whose replan_hz is not the env's step rate.
        objective: ``"risk"`` or ``"probability"``.
        seed_from_prediction: add candidates around the predictor's K AV futures.
        probability_weight: weight of the summed max collision probability (``objective="probability"``;
            12 was chosen on tuning seeds 0-39: 7.5 % crashes, 90 % arrivals, against 10 % / 88 % with 4;
            with the current reference, 24 crashed on 6 of seeds 0-32 against 4 with 12).
        ego_size: (length, width) of the AV in metres.
        max_agents: score at most this many agents (nearest first).
        score_stride: score every ``score_stride``-th step of the horizon (the risk is a max over time;
            2 halves the core's work and can only miss a peak between two scored steps). It must
            divide ``lattice_config.horizon_steps``, so that the horizon's last step is scored.
        min_mode_prob: drop the modes less probable than this for every agent before scoring (their
            share of the expected risk is below it; each agent's most probable mode is always kept)
            and renormalise each agent's probabilities; 0 keeps every mode.
        prune_agents: drop agents that provably cannot reach any candidate (see ``_relevant``).
        num_threads: the core's thread-pool size.
        consistency_weight: weight of the plan-consistency term: the mean distance [m] between a
            candidate's positions and the previous cycle's plan (passed to :meth:`plan` as ``previous``)
            at the same times, added to every candidate's cost. It damps go / stop flips from one cycle
            to the next (a car that starts into a junction and then stops in a crossing lane); 0 turns
            it off. The named planners keep it off: at 0.05 it crashed more often on the tuning seeds
            (README, "The planner weights").
        ignore_followers: leave out of the scoring the agents that follow the AV in its lane
            (:meth:`followers`). The predictor forecasts each agent without the AV's plan, so a car
            behind is predicted to drive on at its speed: every braking candidate then overlaps its
            mean box (validity level 1) and carries the rear-end risk, and the planner cannot brake
            for what lies ahead. A follower's own driver keeps its distance from the car in front
            (and highway-env's IDM traffic brakes for it); planners with non-reactive predictions
            commonly ignore the obstacles behind them in their lane for the same reason. The named
            planners keep it off: on tuning seeds 0-299 it crashed less (13 against 17 episodes) but
            waited longer and arrived less (256 against 261; README, "The planner weights").
        keep_clear: never plan to end inside the junction's conflict area: of the candidates, those
            whose last state leaves the AV's footprint (its length along the route) overlapping a
            conflict zone it has not left yet (passed to :meth:`plan` as ``keep_clear=``, arc length
            intervals along the route, as :func:`irpred.planning.highway.conflict_zones` gives them)
            are chosen only when no other candidate reaches as high a validity level (the others are
            scored first; all of them only when the best of those is not valid). Before the zone this
            is "do not enter the box unless you can leave it", inside it "leave it": a car that creeps
            into a crossing lane or stops there blocks the crossing traffic and is hit standing. Off
            by default.
        cv_hedge: the share of probability given to a constant-velocity mode added to every agent's
            forecast (the other modes keep 1 - ``cv_hedge`` of theirs): each agent's current velocity
            held, with :class:`~irpred.planning.ConstantVelocityPredictor`'s calibrated covariances.
            IR-Pred can under-react to a car whose motion just changed (in tuning seed 77 a car that
            had stood yielding restarted to 2.8 m/s while all six of its modes moved it 1.0-1.2 m in
            the next second); the hedge keeps the plain kinematic future among the hypotheses scored.
            0 (the default) turns it off; it does nothing with a one-mode predictor.
        restart_hedge: the probability, for each scored car that is speeding up
            (:func:`~irpred.planning.predictors.restart_accelerations`: more than
            :class:`~irpred.planning.predictors.RestartModel`'s ``min_acceleration`` over the last
            0.5 s), of one more mode in which it keeps its acceleration along its direction of motion
            (at most ``max_acceleration``, until ``max_speed``; the constant-velocity covariances);
            its other modes keep 1 - ``restart_hedge`` of theirs. Every other agent gets the mode with
            probability 0 (its own probabilities unchanged: the core's risk is an expectation per
            agent, so the mode needs no joint meaning). IR-Pred's modes keep a restarting car near its
            speed (benches/README, "How good are the forecasts the planner acts on"). 0 (the default)
            turns it off; it does nothing with a one-mode predictor or when no car is speeding up.
        score_all: score every candidate. By default, when the cost the planner minimises is the
            core's own (``objective="risk"``, no consistency term), the core scores only the
            candidates that can be chosen (``score_candidates(only_best=True)``: the same choice, bit
            for bit; the others are marked in ``plan.scores.scored``); the ``"probability"``
            objective and the consistency term always score every candidate.
        side_pass: when :meth:`plan` is told that the route is blocked (``route_blocked=True``, as
            :class:`~irpred.planning.side_pass.BlockedRouteTimer` decides it), add the wider lattice of
            this :class:`~irpred.planning.side_pass.SidePassConfig` as the family ``side-pass``, so that
            the AV can pass a standing car on the other side of the road. None (the default) never adds
            it.
    """

    def __init__(self, predictor: PredictorLike, *, risk_config: RiskConfig | None = None,
                 lattice_config: LatticeConfig | None = None, replan_hz: float = 10.0, objective: str = "risk",
                 seed_from_prediction: bool = True, probability_weight: float = 12.0,
                 ego_size: tuple[float, float] = (5.0, 2.0), max_agents: int = 32, prune_agents: bool = True,
                 score_stride: int = 2, min_mode_prob: float = 0.05, num_threads: int | None = None,
                 consistency_weight: float = 0.0, score_all: bool = False, ignore_followers: bool = False,
                 keep_clear: bool = False, cv_hedge: float = 0.0, restart_hedge: float = 0.0,
                 side_pass: SidePassConfig | None = None) -> None:
        if not hasattr(predictor, "predict"):
            raise PlanningError(f"predictor: needs a predict(scenes) method, got {type(predictor).__name__}")
        if objective not in OBJECTIVES:
            raise PlanningError(f"objective: unknown name {objective!r} (known: {', '.join(OBJECTIVES)})")
        # replan_hz="10" and probability_weight="12" were raw TypeErrors, replan_hz=True a 1 Hz cycle
        # (session 37)
        for name, number in (("replan_hz", replan_hz), ("probability_weight", probability_weight)):
            if isinstance(number, (bool, np.bool_)) or not isinstance(number, (int, float, np.integer, np.floating)):
                raise PlanningError(f"{name}: must be a number, got {number!r}")
        if not 0 < replan_hz < np.inf:
            raise PlanningError(f"replan_hz: must be > 0 and finite, got {replan_hz}")
        if not (np.isfinite(probability_weight) and probability_weight >= 0.0):
            raise PlanningError(f"probability_weight: must be finite and >= 0, got {probability_weight}")
        # -1 sliced away the farthest agent, 0 scored none: both silently
        if isinstance(max_agents, bool) or not isinstance(max_agents, (int, np.integer)) or max_agents < 1:
            raise PlanningError(f"max_agents: must be an integer >= 1, got {max_agents!r}")
        # switches must be bools (np.bool_ too): "false" was stored as on, and chose another candidate;
        # numbers must be numbers ("0.2" was a TypeError on '<='); session 32
        switches: dict[str, Any] = {"seed_from_prediction": seed_from_prediction, "prune_agents": prune_agents,
                                    "score_all": score_all, "ignore_followers": ignore_followers,
                                    "keep_clear": keep_clear}
        for name, flag in switches.items():
            if not isinstance(flag, (bool, np.bool_)):
                raise PlanningError(f"{name}: must be a bool, got {flag!r}")
        numbers: dict[str, Any] = {"min_mode_prob": min_mode_prob, "consistency_weight": consistency_weight,
                                   "cv_hedge": cv_hedge, "restart_hedge": restart_hedge}
        for name, number in numbers.items():
            if isinstance(number, (bool, np.bool_)) or not isinstance(number, (int, float, np.integer, np.floating)):
                raise PlanningError(f"{name}: must be a number, got {number!r}")
        try:
            size = np.asarray(ego_size, dtype=np.float64) if not isinstance(ego_size, str) else np.zeros(0)
        except (TypeError, ValueError):
            size = np.zeros(0)
        if size.shape != (2,) or not np.all(np.isfinite(size)) or not np.all(size > 0):
            # (5, 2, 99) was cut to (5, 2); (-5, 2) and (5, nan) failed in plan() as the core's ego_length
            raise PlanningError(f"ego_size: must be a finite (length, width) > 0, got {ego_size!r}")
        # a dict was an AttributeError ('dict' object has no attribute 'dt'; session 37)
        if lattice_config is not None and not isinstance(lattice_config, LatticeConfig):
            raise PlanningError(f"lattice_config: must be a LatticeConfig or None (LatticeConfig(**values) or "
                                f"LatticeConfig.preset(name)), got {type(lattice_config).__name__}")
        # A dict of RiskConfig fields is what score_candidates accepts too: it is made the RiskConfig the
        # core would have made of it (objective="probability" reads its w_risk: a dict failed there with an
        # AttributeError, after every candidate was scored; session 37). An empty dict, like None, is the
        # planning default.
        if isinstance(risk_config, dict) and risk_config:
            try:
                risk_config = RiskConfig.from_dict(risk_config)
            except (TypeError, ValueError) as exc:
                raise PlanningError(f"risk_config: {exc}") from exc
        elif risk_config is not None and not isinstance(risk_config, (RiskConfig, dict)):
            raise PlanningError(f"risk_config: must be a RiskConfig (or a dict of its fields) or None, got "
                                f"{type(risk_config).__name__}")
        self.predictor = predictor
        self.lattice_config = lattice_config or LatticeConfig()
        # ego step t and agent step t are the same instant in the core: a lattice on another clock
        # than the predictor's would be scored against the wrong agent positions, silently
        step = predictor_step(predictor)
        if step is not None and abs(step - self.lattice_config.dt) > 1e-9:
            raise PlanningError(f"lattice_config.dt: must equal the predictor's step ({step:g} s), got "
                                f"{self.lattice_config.dt:g}")
        self.risk_config = risk_config or planning_risk_config(lattice=self.lattice_config)
        self.replan_hz = float(replan_hz)
        self.objective = objective
        self.seed_from_prediction = bool(seed_from_prediction)
        self.probability_weight = float(probability_weight)
        self.ego_size = (float(ego_size[0]), float(ego_size[1]))
        self.max_agents = int(max_agents)
        self.prune_agents = bool(prune_agents)
        if isinstance(score_stride, bool) or not isinstance(score_stride, (int, np.integer)) or score_stride < 1 \
                or score_stride > self.lattice_config.horizon_steps:
            raise PlanningError(f"score_stride: must be an integer in 1..horizon_steps "
                                f"({self.lattice_config.horizon_steps}), got {score_stride!r}")
        # steps k - 1, 2k - 1, ... are scored: a stride that does not divide the horizon never scored its
        # last steps (stride 3 on 50 steps rated a candidate that hits a standing car at 4.9 s valid;
        # session 39)
        if self.lattice_config.horizon_steps % int(score_stride):
            raise PlanningError(f"score_stride: must divide lattice_config.horizon_steps "
                                f"({self.lattice_config.horizon_steps}) so that the horizon's last step is scored, "
                                f"got {score_stride!r}")
        if not 0.0 <= min_mode_prob < 1.0:
            raise PlanningError(f"min_mode_prob: must lie in [0, 1), got {min_mode_prob}")
        self.score_stride = int(score_stride)
        self.min_mode_prob = float(min_mode_prob)
        self.num_threads = num_threads
        if not (np.isfinite(consistency_weight) and consistency_weight >= 0.0):
            raise PlanningError(f"consistency_weight: must be finite and >= 0, got {consistency_weight}")
        self.consistency_weight = float(consistency_weight)
        self.score_all = bool(score_all)
        self.ignore_followers = bool(ignore_followers)
        self.keep_clear = bool(keep_clear)
        if not 0.0 <= cv_hedge < 1.0:
            raise PlanningError(f"cv_hedge: must lie in [0, 1), got {cv_hedge}")
        self.cv_hedge = float(cv_hedge)
        if not 0.0 <= restart_hedge < 1.0:
            raise PlanningError(f"restart_hedge: must lie in [0, 1), got {restart_hedge}")
        self.restart_hedge = float(restart_hedge)
        if side_pass is not None and not isinstance(side_pass, SidePassConfig):
            raise PlanningError(f"side_pass: must be a SidePassConfig or None, got {type(side_pass).__name__}")
        self.side_pass = side_pass
        self._route_cache: tuple[np.ndarray, ReferencePath] | None = None

    # -- inputs

    def _reference(self, route: Any) -> ReferencePath:
        if route is None:
            raise PlanningError("route: the scene has no route; pass the AV's reference route as a (K, 2) world "
                                "polyline or a ReferencePath")
        if isinstance(route, ReferencePath):
            return route
        # the same route as last cycle: reuse its resampled path. Compared by content (a copy of the
        # points, byte for byte): an identity match kept the old path of an array changed in place
        # between cycles (a reused buffer; session 37)
        try:
            points = np.asarray(route, dtype=np.float64)
        except (TypeError, ValueError):
            return ReferencePath(route)  # not a polyline: its own error
        cache = self._route_cache
        if cache is not None and cache[0].shape == points.shape and cache[0].tobytes() == points.tobytes():
            return cache[1]
        ref = ReferencePath(points)
        self._route_cache = (points.copy(), ref)
        return ref

    @staticmethod
    def ego_state(scene: Scene, speed: float | None = None, acceleration: float = 0.0,
                  yaw: float | None = None) -> EgoState:
        """The AV's current state from the scene (its pose is the scene origin). ``yaw`` overrides the
        direction of motion (a car with slip moves at an angle to its heading)."""
        if speed is None:
            v = scene.history[0, -1, [_VX, _VY]].astype(np.float64)
            speed = float(np.hypot(v[0], v[1]))
        heading = float(scene.origin[2]) if yaw is None else float(yaw)
        return EgoState(float(scene.origin[0]), float(scene.origin[1]), heading, float(speed), float(acceleration))

    @staticmethod
    def road_boundary(scene: Scene, reference: ReferencePath | None = None) -> list[np.ndarray]:
        """The scene's road-edge polylines in world coordinates.

        With a ``reference``, edges that come within 1 m of the route itself are dropped: a line the
        route crosses is no boundary for it (where lanes merge, as at a roundabout's entries, the
        map's continuous side lines of one lane cross the next)."""
        lines = []
        for p in np.flatnonzero((scene.map_type == _EDGE) & (scene.map_mask.sum(1) >= 2)):
            xy, _ = scene.to_world(scene.map_polylines[p, scene.map_mask[p], :2].astype(np.float64))
            lines.append(xy)
        if reference is None or not lines:
            return lines
        sizes = [len(line) for line in lines]
        _, d = reference.project(np.concatenate(lines))
        crossed = np.split(np.abs(d) < 1.0, np.cumsum(sizes)[:-1])
        return [line for line, near in zip(lines, crossed, strict=True) if not near.any()]

    def followers(self, scene: Scene, forecast: AgentForecast) -> np.ndarray:
        """(N',) bool: the rows of ``forecast`` that follow the AV in its lane at the scene's current
        step: entirely behind it (the centres at least half of both lengths apart along the AV's
        heading), laterally within half of both widths (a car that would hit its rear if both drove
        straight on) and heading within 30 degrees of it. Read from the scene's last observed states
        (the AV frame), not from the predictions."""
        rows = forecast.index
        now = scene.history[rows, -1].astype(np.float64)
        seen = scene.history_mask[rows, -1].astype(bool)
        length, width = self.ego_size
        behind = now[:, _X] <= -0.5 * (length + now[:, _LENGTH])
        in_lane = np.abs(now[:, _Y]) <= 0.5 * (width + now[:, _WIDTH])
        aligned = np.abs(wrap_angle(now[:, _YAW])) <= _FOLLOWER_HEADING
        return seen & behind & in_lane & aligned

    def _relevant(self, forecast: AgentForecast, candidates: Candidates, ego: EgoState,
                  scene: Scene) -> AgentForecast:
        if len(forecast) == 0:
            return forecast
        keep = ~self.followers(scene, forecast) if self.ignore_followers else np.ones(len(forecast), dtype=bool)
        if self.prune_agents:
            # (T, 2) the candidates' box per step (reduced over the contiguous (C, T, 4) array and then
            # sliced: the same values, 10x faster than reducing the strided (C, T, 2) view)
            states = np.ascontiguousarray(candidates.states)
            lo, hi = states.min(axis=0)[:, :2], states.max(axis=0)[:, :2]
            half_ego = 0.5 * float(np.hypot(*self.ego_size))
            half_agent = 0.5 * np.hypot(forecast.sizes[:, 0], forecast.sizes[:, 1])  # (N,)
            mu = forecast.means  # (N, K, T, 2)
            gap = np.maximum(np.maximum(lo - mu, mu - hi), 0.0)
            dist = np.hypot(gap[..., 0], gap[..., 1])
            sigma = np.sqrt(np.maximum(np.trace(forecast.covariances, axis1=-2, axis2=-1), 0.0))
            reach = half_ego + half_agent[:, None, None] + _RELEVANCE_SIGMAS * sigma
            keep &= (dist <= reach).any(axis=(1, 2))
        rows = np.flatnonzero(keep)
        if len(rows) > self.max_agents:
            d0 = np.hypot(forecast.means[rows, 0, 0, 0] - ego.x, forecast.means[rows, 0, 0, 1] - ego.y)
            rows = rows[np.argsort(d0, kind="stable")[: self.max_agents]]
        return forecast.select(rows)

    # -- the cycle

    def plan(self, scene: Scene, route: Any, *, ego_speed: float | None = None,
             ego_acceleration: float = 0.0, ego_yaw: float | None = None,
             previous: npt.ArrayLike | None = None,
             keep_clear: Sequence[tuple[float, float]] | None = None, route_blocked: bool = False) -> Plan:
        """One cycle for ``scene`` (its AV is the ego) along ``route`` ((K, 2) world polyline or a
        :class:`ReferencePath`). ``ego_acceleration`` [m/s^2], the AV's current acceleration (every
        lattice candidate's speed profile starts from it), must lie within +-``lattice_config.max_acceleration``.
        ``ego_speed`` overrides the speed read from the scene's history,
        ``ego_yaw`` the direction of motion (the scene's AV heading by default). ``previous``: the
        trajectory chosen one cycle (1 / ``replan_hz``) ago, (T', >= 2) world states, for the
        consistency term (ignored when ``consistency_weight`` is 0). ``keep_clear``: the route's
        conflict zones as (s_start, s_end) arc lengths along ``route`` (used when the planner's
        ``keep_clear`` is on; see the class)."""
        if not isinstance(scene, Scene):
            raise PlanningError(f"scene: expected an irpred.Scene, got {type(scene).__name__}")
        # Checked here, under the caller's names: downstream a NaN yaw surfaced as "speed: must be
        # finite" (the lattice's start speed along the route).
        for name, value in (("ego_speed", ego_speed), ("ego_acceleration", ego_acceleration), ("ego_yaw", ego_yaw)):
            if value is None:
                continue
            # "3" was a raw TypeError of math.isfinite (session 38)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise PlanningError(f"{name}: must be a finite number, got {value!r}")
            if not math.isfinite(value):
                raise PlanningError(f"{name}: must be finite, got {value}")
        # the lattice's kinematic limit, as for LatticeConfig.start_accelerations: 100 m/s^2 was taken,
        # its jerk filter then kept 8 of 1,552 candidates, and the plan reached 39 m/s in 0.3 s (session 38)
        limit = self.lattice_config.max_acceleration
        if abs(ego_acceleration) > limit:
            raise PlanningError(f"ego_acceleration: must lie within +-lattice_config.max_acceleration ({limit:g} "
                                f"m/s^2), got {ego_acceleration:g}")
        if not isinstance(route_blocked, (bool, np.bool_)):
            raise PlanningError(f"route_blocked: must be a bool, got {route_blocked!r}")
        if route_blocked and self.side_pass is None:
            raise PlanningError("route_blocked: the planner has no side_pass configuration "
                                "(Planner(side_pass=SidePassConfig()))")
        t0 = time.perf_counter()
        reference = self._reference(route)
        t_route = time.perf_counter()
        prediction = self.predictor.predict([scene])[0]
        if prediction.means.shape[2] != self.lattice_config.horizon_steps:
            raise PlanningError(f"lattice_config.horizon_steps: must equal the predictor's horizon "
                                f"({prediction.means.shape[2]} steps), got {self.lattice_config.horizon_steps}")
        t1 = time.perf_counter()
        ego = self.ego_state(scene, ego_speed, ego_acceleration, ego_yaw)
        lattice = self.lattice_config
        seeds = self.seed_from_prediction and prediction.valid[0] and self._predicts_av(prediction)
        candidates = planning_candidates(reference, ego, lattice, prediction.av_futures() if seeds else None,
                                         num_threads=self.num_threads)
        if route_blocked:
            candidates = Candidates.concatenate([candidates, self.side_pass_candidates(reference, ego)])
        forecast = self._relevant(self._restart_hedged(self._hedged(prediction.scorer_inputs(scene), scene), scene),
                                  candidates, ego, scene)
        t2 = time.perf_counter()
        candidates, scores = self._score_keeping_clear(candidates, forecast, scene, reference, ego, keep_clear)
        t3 = time.perf_counter()
        cost = self._objective_cost(scores)
        if previous is not None and self.consistency_weight > 0.0:
            cost = cost + self.consistency_weight * self.deviation(candidates.states, previous)
        best = self._select(cost, scores.validity)
        t4 = time.perf_counter()
        # the reference path (resampling the route) is part of building the candidates, not of the
        # prediction (it was counted as predict before session 37); the stages still add up to the total
        timings = {"predict": (t1 - t_route) * 1e3, "build": ((t_route - t0) + (t2 - t1)) * 1e3,
                   "score": (t3 - t2) * 1e3, "select": (t4 - t3) * 1e3, "total": (t4 - t0) * 1e3}
        return Plan(trajectory=candidates.states[best].copy(), candidate=best, family=candidates.family_of(best),
                    candidates=candidates, cost=cost, scores=scores, prediction=prediction, forecast=forecast,
                    timings_ms=timings)

    def side_pass_candidates(self, reference: ReferencePath, ego: EgoState) -> Candidates:
        """The ``side-pass`` family (the planner's ``side_pass`` lattice) from ``ego`` along ``reference``."""
        if self.side_pass is None:
            raise PlanningError("side_pass: the planner has no side_pass configuration")
        # the side-pass lattice has no further start accelerations, so one family: "lattice", renamed
        wide = frenet_lattice(reference, ego, self.side_pass.lattice(self.lattice_config), num_threads=self.num_threads)
        return replace(wide, family_names=("side-pass",))

    def _hedged(self, forecast: AgentForecast, scene: Scene) -> AgentForecast:
        """``forecast`` with the ``cv_hedge`` constant-velocity mode appended to every agent (the
        input unchanged when the hedge is off or the forecast has one mode)."""
        if self.cv_hedge <= 0.0 or len(forecast) == 0 or forecast.means.shape[1] < 2:
            return forecast
        from irpred.planning.predictors import ConstantVelocityPredictor

        steps = forecast.means.shape[2]
        cv = ConstantVelocityPredictor(steps=steps, dt=self.lattice_config.dt).predict([scene])[0].scorer_inputs(scene)
        rows = {int(slot): r for r, slot in enumerate(cv.index)}
        top = np.argmax(forecast.mode_probs, axis=1)
        # an agent the constant-velocity predictor left out keeps its most probable mode as the extra one
        pick = [(cv, rows[int(slot)], 0) if int(slot) in rows else (forecast, i, int(top[i]))
                for i, slot in enumerate(forecast.index)]
        return _with_extra_mode(forecast, np.stack([src.means[r, k] for src, r, k in pick]),
                                np.stack([src.covariances[r, k] for src, r, k in pick]),
                                np.stack([src.yaws[r, k] for src, r, k in pick]),
                                np.full(len(forecast), self.cv_hedge))

    def _restart_hedged(self, forecast: AgentForecast, scene: Scene) -> AgentForecast:
        """``forecast`` with the ``restart_hedge`` mode appended when one of its agents is speeding up
        (probability ``restart_hedge`` for those agents, 0 for the others; the input unchanged when
        none is, when the hedge is off, or with one mode)."""
        if self.restart_hedge <= 0.0 or len(forecast) == 0 or forecast.means.shape[1] < 2:
            return forecast
        from irpred.planning.predictors import ConstantVelocityPredictor, restart_accelerations

        dt = self.lattice_config.dt
        accel = restart_accelerations(scene, dt=dt)
        rows = forecast.index.astype(np.int64)
        speeding = np.isfinite(accel[rows])
        if not speeding.any():
            return forecast
        steps = forecast.means.shape[2]
        ca = ConstantVelocityPredictor(steps=steps, dt=dt).predict_accelerating(scene, accel)
        top = np.argmax(forecast.mode_probs, axis=1)
        agents = np.arange(len(forecast))
        # fancy indexing copies: the top modes are not modified in place
        extra_means = forecast.means[agents, top]
        extra_covs = forecast.covariances[agents, top]
        extra_yaws = forecast.yaws[agents, top]
        extra_means[speeding] = ca.means[rows[speeding], 0]
        extra_covs[speeding] = ca.covariances[rows[speeding], 0]
        extra_yaws[speeding] = ca.yaw[rows[speeding], 0]
        # the others' copy of their top mode only keeps the arrays finite: with probability 0 it is
        # never counted
        return _with_extra_mode(forecast, extra_means, extra_covs, extra_yaws,
                                np.where(speeding, self.restart_hedge, 0.0))

    def _score_keeping_clear(self, candidates: Candidates, forecast: AgentForecast, scene: Scene,
                             reference: ReferencePath, ego: EgoState,
                             zones: Sequence[tuple[float, float]] | None) -> tuple[Candidates, RiskScores]:
        """The candidates the choice is made among and their scores: all of them, or with
        ``keep_clear`` and zones the box-clearing ones (:meth:`clear_of`) unless every candidate
        together reaches a higher validity level than their best, which is checked only when that
        best is not valid."""
        # zones as a NumPy array (what clear_of makes of them) failed here on its truth value (session 37)
        if self.keep_clear and zones is not None and (zones.size > 0 if isinstance(zones, np.ndarray) else bool(zones)):
            clear = self.clear_of(candidates, reference, ego, zones)
            if 0 < len(clear) < len(candidates):
                subset = candidates.take(clear)
                scores = self._score(subset, forecast, scene, reference)
                if int(scores.validity.max()) >= Validity.VALID:
                    return subset, scores
                everything = self._score(candidates, forecast, scene, reference)
                if int(everything.validity.max()) > int(scores.validity.max()):
                    return candidates, everything
                return subset, scores
        return candidates, self._score(candidates, forecast, scene, reference)

    def clear_of(self, candidates: Candidates, reference: ReferencePath, ego: EgoState,
                 zones: Sequence[tuple[float, float]]) -> npt.NDArray[np.int64]:
        """The rows of ``candidates`` that keep the box clear (``keep_clear`` in the class): those
        whose last state does not leave the AV's footprint (its length along the route) overlapping
        a zone the AV has not left yet. ``zones``: (s_start, s_end) arc lengths along ``reference``."""
        try:
            z = np.asarray(zones, dtype=np.float64)
        except (TypeError, ValueError):
            z = np.full((1, 3), np.nan)  # ragged or not numbers: rejected below
        if z.size == 0:
            z = z.reshape(0, 2)
        if z.ndim != 2 or z.shape[1] != 2 or not np.all(np.isfinite(z)) or np.any(z[:, 1] < z[:, 0]):
            raise PlanningError(f"keep_clear: expected finite (s_start, s_end) intervals with s_start <= s_end, "
                                f"got {zones!r}")
        half = 0.5 * self.ego_size[0]
        s_now, _ = reference.project(np.array([ego.x, ego.y]))
        ahead = z[z[:, 1] > float(s_now) - half]  # the zones whose end the AV's rear has not passed
        rows = np.arange(len(candidates))
        if len(ahead) == 0 or len(candidates) == 0:
            return rows
        s_end, _ = reference.project(candidates.states[:, -1, :2])
        inside = ((s_end[:, None] + half > ahead[None, :, 0]) & (s_end[:, None] - half < ahead[None, :, 1])).any(1)
        return rows[~inside]

    def deviation(self, states: npt.ArrayLike, previous: npt.ArrayLike) -> np.ndarray:
        """Mean distance (C,) [m] between each candidate's positions ``states`` (C, T, >= 2) and the
        previous plan ``previous`` (T', >= 2) at the same times: the previous plan's step t + k
        against the candidate's step t, k = the lattice steps per cycle (1 at 10 Hz and dt 0.1 s),
        over the steps both cover; a k that is not a whole number of steps (20 Hz, or 4 Hz, at dt 0.1 s)
        compares against the previous plan interpolated linearly between its steps."""
        prev = np.asarray(previous, dtype=np.float64)
        if prev.ndim != 2 or prev.shape[1] < 2 or not np.all(np.isfinite(prev[:, :2])):
            raise PlanningError(f"previous: expected finite (T, >= 2) world states, got shape {prev.shape}")
        xy = np.asarray(states, dtype=np.float64)[..., :2]
        steps = 1.0 / (self.replan_hz * self.lattice_config.dt)
        shift = int(round(steps))
        if shift < 1 or abs(steps - shift) > 1e-9 * steps:
            # a fraction of a step per cycle: it was rounded (to at least 1), so at 20 Hz a candidate was
            # compared with where the previous plan was 0.05 s later than the candidate's time (session 39)
            at = np.arange(xy.shape[1]) + steps
            n = int(np.count_nonzero(at <= len(prev) - 1))
            if n <= 0:
                return np.zeros(xy.shape[0])
            ref = np.stack([np.interp(at[:n], np.arange(len(prev)), prev[:, c]) for c in (0, 1)], axis=-1)
            gap = xy[:, :n] - ref[None]
            return np.hypot(gap[..., 0], gap[..., 1]).mean(axis=1)
        overlap = min(xy.shape[1], len(prev) - shift)
        if overlap <= 0:
            return np.zeros(xy.shape[0])
        gap = xy[:, :overlap] - prev[None, shift:shift + overlap, :2]
        return np.hypot(gap[..., 0], gap[..., 1]).mean(axis=1)

    @staticmethod
    def _predicts_av(prediction: ScenePrediction) -> bool:
        """A constant-velocity predictor's AV future is no plan of its own: only multi-modal ones seed."""
        return prediction.num_modes > 1

    def _score(self, candidates: Candidates, forecast: AgentForecast, scene: Scene,
               reference: ReferencePath) -> RiskScores:
        ref_xy = reference.xy[reference.s <= reference.length + 50.0]
        k = self.score_stride
        steps = slice(k - 1, None, k)
        kwargs: dict[str, Any] = dict(ego_states=candidates.states[:, steps], ego_size=self.ego_size,
                                      dt=self.lattice_config.dt * k,
                                      road_boundary=self.road_boundary(scene, reference) or None,
                                      reference_path=ref_xy, config=self.risk_config, num_threads=self.num_threads,
                                      only_best=self.scores_only_best)
        if len(forecast) == 0:  # no agent in reach: the core still scores boundary, kinematics, planner terms
            T = kwargs["ego_states"].shape[1]
            kwargs.update(agent_means=np.zeros((0, 1, T, 2)), agent_covs=np.zeros((0, 1, T, 2, 2)),
                          agent_sizes=np.zeros((0, 2)), agent_types=[])
        else:
            keep = np.asarray((forecast.mode_probs >= self.min_mode_prob).any(axis=0), dtype=np.bool_)
            keep[np.argmax(forecast.mode_probs, axis=1)] = True  # no agent is left without a mode
            modes = np.flatnonzero(keep)
            probs = forecast.mode_probs[:, modes]
            kwargs.update(agent_means=forecast.means[:, modes][:, :, steps],
                          agent_covs=forecast.covariances[:, modes][:, :, steps],
                          agent_yaws=forecast.yaws[:, modes][:, :, steps],
                          mode_probs=probs / probs.sum(axis=1, keepdims=True),
                          agent_sizes=forecast.sizes, agent_types=list(forecast.types))
        return score_candidates(**kwargs)

    @property
    def scores_only_best(self) -> bool:
        """Whether a cycle scores only the candidates that can be chosen (``score_all`` above)."""
        return not self.score_all and self.objective == "risk" and self.consistency_weight == 0.0

    def _objective_cost(self, scores: RiskScores) -> np.ndarray:
        if self.objective == "risk":
            return np.asarray(scores.cost, dtype=np.float64)
        planner_terms = scores.cost - self.risk_config.w_risk * scores.risk_loss
        prob = scores.max_prob.sum(axis=1) if scores.n_agents else np.zeros(scores.n_candidates)
        return planner_terms + self.probability_weight * prob

    @staticmethod
    def _select(cost: npt.NDArray[np.float64], validity: npt.NDArray[np.int32]) -> int:
        top = validity == validity.max()
        idx = np.flatnonzero(top)
        return int(idx[np.argmin(cost[idx])])

    def with_options(self, **changes: Any) -> Planner:
        """A copy with some constructor arguments changed."""
        args: dict[str, Any] = dict(
            predictor=self.predictor, risk_config=self.risk_config, lattice_config=self.lattice_config,
            replan_hz=self.replan_hz, objective=self.objective,
            seed_from_prediction=self.seed_from_prediction, probability_weight=self.probability_weight,
            ego_size=self.ego_size, max_agents=self.max_agents, prune_agents=self.prune_agents,
            score_stride=self.score_stride, min_mode_prob=self.min_mode_prob, num_threads=self.num_threads,
            consistency_weight=self.consistency_weight, score_all=self.score_all,
            ignore_followers=self.ignore_followers, keep_clear=self.keep_clear, cv_hedge=self.cv_hedge,
            restart_hedge=self.restart_hedge, side_pass=self.side_pass)
        args.update(changes)
        return Planner(**args)

