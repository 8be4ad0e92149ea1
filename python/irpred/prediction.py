"""What a predictor returns for one scene, and how it becomes the risk core's agent inputs.

:class:`ScenePrediction` is the common output of every predictor the planner accepts (IR-Pred's
:class:`irpred.Predictor`, the constant-velocity :class:`irpred.planning.ConstantVelocityPredictor`,
or any object with ``predict(scenes) -> list[ScenePrediction]``). It is torch-free, so a NumPy-only
predictor does not import torch.

:meth:`ScenePrediction.scorer_inputs` is the documented bridge to :func:`irpred.score_candidates`
(:meth:`ScenePrediction.agent_predictions` gives the same agents as one :class:`irpred.AgentPredictions`):
it drops the AV (the scorer's candidates replace it) and every agent that was not predicted, takes
the sizes and types from the scene, and gives each agent the **joint** mode probabilities. IR-Pred's
modes are joint: mode k of every agent is scene future k, so the probability of agent j's mode k is
the joint probability p_k for every j. (The core's expectation over modes treats agents
independently, so it sees the marginals, which for joint modes are exactly these p_k.)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from irpred.risk.agents import AgentPredictions, row_indices
from irpred.risk.errors import input_error
from irpred.risk.scoring import NonFiniteError
from irpred.scene import AGENT_TYPES, HISTORY_FEATURES, Scene

__all__ = ["AgentForecast", "ScenePrediction", "symmetrize"]

_LENGTH = HISTORY_FEATURES.index("length")
_WIDTH = HISTORY_FEATURES.index("width")


def symmetrize(cov: Any) -> Any:
    """(C + C^T) / 2 over the last two axes, for NumPy arrays and torch tensors alike."""
    if isinstance(cov, np.ndarray):
        return 0.5 * (cov + np.swapaxes(cov, -1, -2))
    return 0.5 * (cov + cov.transpose(-1, -2))


@dataclass(frozen=True)
class AgentForecast:
    """The other agents' predictions in the scorer's layout (world frame, float64).

    ``index`` (N',) maps each row back to the scene's agent slot."""

    means: np.ndarray  # (N', K, T, 2)
    covariances: np.ndarray  # (N', K, T, 2, 2), symmetric PSD
    yaws: np.ndarray  # (N', K, T)
    mode_probs: np.ndarray  # (N', K) rows summing to 1
    sizes: np.ndarray  # (N', 2) length, width [m]
    types: tuple[str, ...]  # N' names from AGENT_TYPES
    index: np.ndarray  # (N',) int64 scene slots

    def __len__(self) -> int:
        return int(self.means.shape[0])

    def select(self, rows: np.ndarray) -> AgentForecast:
        """A subset of the agents: rows into this forecast (integer indices, or a boolean mask)."""
        rows = row_indices(rows, len(self), "AgentForecast.select")
        return AgentForecast(self.means[rows], self.covariances[rows], self.yaws[rows], self.mode_probs[rows],
                             self.sizes[rows], tuple(self.types[i] for i in rows), self.index[rows])

    def score_kwargs(self) -> dict[str, Any]:
        """The agent-side keyword arguments of :func:`irpred.score_candidates`."""
        return dict(agent_means=self.means, agent_covs=self.covariances, agent_yaws=self.yaws,
                    mode_probs=self.mode_probs, agent_sizes=self.sizes, agent_types=list(self.types))

    def predictions(self) -> AgentPredictions:
        """These agents as one :class:`irpred.AgentPredictions` (what every scorer accepts)."""
        return AgentPredictions(means=self.means, covs=self.covariances, sizes=self.sizes, types=self.types,
                                yaws=self.yaws, mode_probs=self.mode_probs)


@dataclass
class ScenePrediction:
    """Predictions for the N agents of one scene (agent 0 = the AV), world frame.

    ``valid[i]`` is False for agents that were not predicted (not real, or not observed at the
    current step); their rows are NaN. Covariances are float64 and exactly symmetric."""

    means: np.ndarray  # (N, K, T, 2) world x, y
    covariances: np.ndarray  # (N, K, T, 2, 2) world axes
    yaw: np.ndarray  # (N, K, T) world yaw, wrapped to [-pi, pi)
    mode_probs: np.ndarray  # (K,) joint-mode probabilities, sum 1
    lateral_probs: np.ndarray | None  # (N, 3) left / straight / right
    longitudinal_probs: np.ndarray | None  # (N, 3) accelerate / constant / decelerate
    valid: np.ndarray  # (N,) bool
    origin: np.ndarray  # (3,) the scene's AV-frame pose in the world

    @property
    def top_mode(self) -> int:
        return int(np.argmax(self.mode_probs))

    @property
    def num_modes(self) -> int:
        return int(self.means.shape[1])

    def av_futures(self) -> np.ndarray:
        """(K, T, 2) the AV's predicted futures (NaN if the AV was not predicted)."""
        return self.means[0]

    def agent_predictions(self, scene: Scene) -> AgentPredictions:
        """The other agents of :meth:`scorer_inputs` as one :class:`irpred.AgentPredictions`."""
        return self.scorer_inputs(scene).predictions()

    def scorer_inputs(self, scene: Scene) -> AgentForecast:
        """The other agents' predictions for :func:`irpred.score_candidates` (see the module doc):
        the AV and agents with ``valid`` False are dropped; sizes are the scene's current-step length
        and width, types the scene's agent types; each agent's mode probabilities are the joint ones.
        A kept agent's NaN or infinite means, covariances or yaw raise :class:`irpred.NonFiniteError`
        (a ``ValueError``) naming the array and the agent's scene slot."""
        n = scene.num_agents
        if self.means.shape[0] != n:
            raise ValueError(f"scorer_inputs: the prediction has {self.means.shape[0]} agents, the scene {n}")
        k = self.num_modes
        valid = np.asarray(self.valid)
        if valid.shape != (n,) or valid.dtype != np.bool_:
            raise ValueError(f"scorer_inputs: ScenePrediction.valid must be a ({n},) bool array, got "
                             f"{valid.dtype} {valid.shape}")
        probs = np.asarray(self.mode_probs, dtype=np.float64)
        # The joint probabilities are renormalised against float rounding only: [3, 1] or [-1, -3] were
        # renormalised into [0.75, 0.25] / [0.25, 0.75] silently before session 32
        if probs.shape != (k,) or not np.all(np.isfinite(probs)) or np.any(probs < 0) \
                or not abs(probs.sum() - 1.0) <= 1e-3:
            raise ValueError(f"scorer_inputs: ScenePrediction.mode_probs must be {k} non-negative values "
                             f"summing to 1 (within 1e-3), got {probs.tolist()}")
        rows = np.flatnonzero(valid & scene.agent_mask)
        rows = rows[rows != 0]
        if not np.all(scene.history_mask[rows, -1]):
            bad = int(rows[~scene.history_mask[rows, -1]][0])
            raise ValueError(f"scorer_inputs: agent {bad} is predicted (valid) but not observed at the current "
                             "step, so the scene has no size for it")
        sizes = scene.history[rows, -1][:, [_LENGTH, _WIDTH]].astype(np.float64)
        if not np.all(sizes > 0):  # they were clamped to 0.1 m boxes, where the core refuses them
            bad = int(rows[~np.all(sizes > 0, axis=1)][0])
            raise ValueError(f"scorer_inputs: agent {bad}'s length and width (the scene's current step) must be "
                             f"> 0, got {scene.history[bad, -1, [_LENGTH, _WIDTH]].tolist()}")
        probs = probs / probs.sum()
        means = np.ascontiguousarray(self.means[rows], dtype=np.float64)
        covariances = np.ascontiguousarray(symmetrize(np.asarray(self.covariances[rows], dtype=np.float64)))
        yaws = np.ascontiguousarray(self.yaw[rows], dtype=np.float64)
        # A valid agent's NaN forecast at every step was dropped without a word by the planner's agent
        # pruning (no distance to it is <= its reach), and the plan drove as if the road were empty
        # (session 37); at one step the core refused it under the scorer's row number, not the slot
        for name, values in (("means", means), ("covariances", covariances), ("yaw", yaws)):
            finite = np.isfinite(values).all(axis=tuple(range(1, values.ndim)))
            if not finite.all():
                bad = int(rows[~finite][0])
                raise input_error(NonFiniteError, (f"ScenePrediction.{name}", bad),
                                  f"the forecast of scene slot {bad} (a valid agent) holds NaN or infinite values; "
                                  "a predicted agent's means, covariances and yaw must be finite")
        return AgentForecast(
            means=means,
            covariances=covariances,
            yaws=yaws,
            mode_probs=np.broadcast_to(probs, (len(rows), k)).copy(),
            sizes=sizes,
            types=tuple(AGENT_TYPES[int(c)] for c in scene.agent_type[rows]),
            index=rows.astype(np.int64),
        )
