"""Inference API: ``Predictor.from_checkpoint(path).predict(scenes)``.

Per scene, the K joint modes of every real agent (means, covariances, yaw) with the joint-mode
probabilities and the intention probabilities, in **world** coordinates (each scene's ``origin``).
Loading reads safetensors only (never unpickles); a wrong, truncated or foreign file raises
:class:`irpred.training.checkpoint.CheckpointError` with the reason.

Predicted headings are made kinematically feasible (:func:`feasible_yaw`): a road vehicle turns only as
it moves, by at most ``MAX_CURVATURE[type]`` radians per metre travelled. The kinematic decoder integrates
a turn rate, which would otherwise rotate a stopped car in place; the risk core reads the heading for
the footprint, so a stopped car's heading turning away from the truth hid the corner it had in the AV's
lane (a closed-loop crash, tuning seed 88 of intersection-v0).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from irpred import _riskcore
from irpred.baselines import build_model
from irpred.model.config import ExperimentConfig
from irpred.model.net import Prediction
from irpred.prediction import ScenePrediction, symmetrize
from irpred.scene import AGENT_TYPES, Scene, SceneError, collate_scenes, validate_scenes
from irpred.training.checkpoint import CheckpointError, load_checkpoint, load_model_weights, resolve_checkpoint

__all__ = ["COMPILED_MIN_SIZE", "MAX_CURVATURE", "Predictor", "ScenePrediction", "checkpoint_sha256", "feasible_yaw",
           "reference_checkpoint_path"]

#: Largest heading change per metre travelled [1/m] per agent type. Road vehicles: highway-env's
#: kinematic bicycle at full lock (slip beta = atan(tan(pi/3) / 2), kappa = sin(beta) / (L / 2) = 0.26
#: 1/m for its 5 m cars) rounded up; real cars reach about 0.2 (5 m turning radius). Cyclists turn
#: tighter; pedestrians (and unknown agents) may turn on the spot: no bound.
MAX_CURVATURE: dict[str, float] = {"car": 0.3, "van": 0.3, "truck": 0.3, "bus": 0.3, "motorcycle": 0.5,
                                   "cyclist": 1.0, "pedestrian": float("inf"), "unknown": float("inf")}


#: A compiled predictor pads the agents and polylines of the batches it collates to at least this many:
#: torch.compile specialises sizes 0 and 1, so a scene with only the AV would compile the forward again
#: (tens of seconds inside a planning cycle). Padded rows are masked: they change the real agents'
#: outputs only by float32 rounding (the matrix products sum in another order).
COMPILED_MIN_SIZE = 2


def reference_checkpoint_path() -> Path:
    """The shipped reference checkpoint folder (``irpred/checkpoints/reference``)."""
    return Path(__file__).resolve().parent / "checkpoints" / "reference"


def _checkpoint_location(path: str | Path) -> Path:
    """Where :meth:`Predictor.from_checkpoint` looks for ``path`` (``"reference"``: the shipped one)."""
    return reference_checkpoint_path() if str(path) == "reference" else Path(path)


def checkpoint_sha256(path: str | Path = "reference") -> str:
    """SHA-256 of the checkpoint file :meth:`Predictor.from_checkpoint` loads for ``path`` (a folder
    resolves to its best/model/last file, as there): what a results file records, so that episodes
    driven with another checkpoint at the same path are not taken for the same setting. Raises
    :class:`CheckpointError` when there is no such checkpoint."""
    return hashlib.sha256(resolve_checkpoint(_checkpoint_location(path)).read_bytes()).hexdigest()


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + np.pi, 2.0 * np.pi) - np.pi


def feasible_yaw(loc: torch.Tensor, yaw: torch.Tensor, max_curvature: torch.Tensor) -> torch.Tensor:
    """Headings that change only as the agent moves.

    ``loc`` (..., T, 2) and ``yaw`` (..., T) in the agent's frame at the current step (the agent at the
    origin with yaw 0); ``max_curvature`` broadcastable to ``yaw[..., 0]`` [1/m]. Step by step the
    heading follows the predicted one, but its change from the previous step is clipped to
    ``max_curvature`` times the distance travelled in that step."""
    step = torch.diff(loc, dim=-2, prepend=torch.zeros_like(loc[..., :1, :]))
    dist = torch.linalg.vector_norm(step, dim=-1).double().numpy()
    wanted = yaw.double().numpy()
    kappa = np.broadcast_to(max_curvature.double().numpy()[..., None], wanted.shape)
    with np.errstate(invalid="ignore"):  # an unbounded type is unbounded even at rest (inf * 0 is nan)
        bound = np.where(np.isinf(kappa), kappa, kappa * dist)
    # the recursion over the steps in Rust (riskcore::kinematics::feasible_yaw): the NumPy loop it
    # replaced, kept in tests/test_predictor.py as the oracle, gives the same bits and took 0.9 ms a
    # planning cycle in 50 steps of small-array calls
    steps = wanted.shape[-1]
    if wanted.size == 0:
        return torch.from_numpy(wanted.copy()).to(yaw.dtype)
    out = _riskcore.feasible_yaw(np.ascontiguousarray(wanted.reshape(-1, steps)),
                                 np.ascontiguousarray(bound.reshape(-1, steps)))
    return torch.from_numpy(out.reshape(wanted.shape)).to(yaw.dtype)


class Predictor:
    """A trained IR-Pred model in eval mode on one device."""

    def __init__(self, model: nn.Module, config: ExperimentConfig, *, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config
        self._forward: Any = self.model  # the compiled forward after compile()

    @classmethod
    def from_checkpoint(cls, path: str | Path = "reference", *, device: str | torch.device = "cpu",
                        compile: bool = False) -> Predictor:
        """Load a ``.safetensors`` checkpoint (or a run folder holding ``best``/``model``/``last``);
        ``"reference"`` loads the shipped reference model. ``compile=True`` runs :meth:`compile`."""
        ckpt = load_checkpoint(_checkpoint_location(path))
        model = build_model(ckpt.config.model)
        load_model_weights(model, ckpt)
        predictor = cls(model, ckpt.config, device=device)
        return predictor.compile() if compile else predictor

    @property
    def compiled(self) -> bool:
        """Whether :meth:`compile` has replaced the eager forward."""
        return self._forward is not self.model

    def compile(self, *, warmup: bool = True) -> Predictor:
        """Run the network's forward through ``torch.compile`` (TorchInductor, shapes dynamic) and
        return this predictor.

        On the 2-core CPU host the forward of a 32-agent scene took 7.0 ms against 10.8 ms eager, and
        :meth:`predict` 10.8 against 14.7 ms (one thread; ``python benches/bench_predictor.py latency
        --threads 1 --checkpoint reference --compile``, README "Cycle latency"). The compiled
        kernels sum in another order: means and covariances differ from the eager ones by about 1e-3
        (metres, square metres; up to 1.5e-3 seen), so closed-loop episodes are not the eager ones bit
        for bit. Compiling takes 20-70 s (less with a warm inductor cache); ``warmup`` pays it here, on
        two synthetic scenes, instead of in the first planning cycle. Batches that :meth:`predict`
        collates are padded to at least :data:`COMPILED_MIN_SIZE` agents and polylines: a size of 1
        would be compiled again (torch specialises it); other sizes are not (the slow test checks 1 to
        9 agents; 1 to 31 agents and 1 to 64 polylines ran on one compilation in a check by hand).
        Another number of polyline points than the warm-up's
        :class:`~irpred.data.config.SceneConfig` default compiles once more, at its first scene, and
        so does a collated batch passed in with one agent or polyline (the warm-up's history has the
        model's ``history_steps``, the only number :meth:`predict` takes). Needs a C++ compiler on CPU; a
        failure raises ``RuntimeError`` naming ``compile`` and leaves the eager forward in place."""
        if self.compiled:
            return self
        self._forward = torch.compile(self.model, dynamic=True)
        if warmup:
            from irpred.data.config import SceneConfig
            from irpred.training.synthetic import SyntheticScenes

            scene_config = SceneConfig(history_steps=self.config.model.history_steps)
            try:
                for agents, polylines in ((12, 8), (5, 3)):
                    data = SyntheticScenes(1, seed=agents, num_agents=agents, num_polylines=polylines,
                                           polyline_points=scene_config.points_per_polyline)
                    self.predict([data[0]])
            except Exception as exc:  # inductor's errors have no common base class
                self._forward = self.model
                raise RuntimeError(f"compile: torch.compile could not build the predictor's forward "
                                   f"({type(exc).__name__}: {str(exc).strip()[:400]})") from exc
        return self

    @property
    def history_steps(self) -> int:
        """H, the history steps of every scene :meth:`predict` takes: the model's
        (``config.model.history_steps``, the H of the data it was trained on)."""
        return self.config.model.history_steps

    def _history_error(self, h: int, where: str) -> str:
        return (f"{where} has H = {h} history steps, but the model was trained on H = {self.history_steps} "
                f"(model.history_steps; the current step last): its forecasts depend on H, so give the "
                f"scene {self.history_steps} steps, the earlier ones unobserved (history_mask False) where "
                "the agents were not seen")

    @torch.inference_mode()
    def predict_batch(self, batch: dict[str, torch.Tensor]) -> Prediction:
        """Raw outputs for a collated batch (AV frame of each scene), whose history has the model's
        :attr:`history_steps`."""
        # An LSTM runs over any H, but the forecasts of the same observations moved by 5-25 m between a
        # 10-step history and a 20-step one with the first 10 masked (session 38): a scene of another H
        # than the training data's came out as a confident, wrong forecast
        hist = batch.get("history")
        if isinstance(hist, torch.Tensor) and hist.dim() == 4 and hist.shape[2] != self.history_steps:
            raise ValueError(self._history_error(int(hist.shape[2]), "predict: batch['history']"))
        # The network's floats are float32 (as collate_scenes'); a float64 tensor would fail deep inside
        # the LSTM with torch's dtype message, which names no key. ``origin`` is read in float64 by
        # predict() and is not a network input.
        wanted = next(self.model.parameters()).dtype
        for key, value in batch.items():
            if key != "origin" and isinstance(value, torch.Tensor) and value.is_floating_point() \
                    and value.dtype != wanted:
                raise TypeError(f"predict: batch[{key!r}] is {value.dtype}; the network takes {wanted} "
                                f"(as collate_scenes returns): convert it with .to({wanted})")
        out: Prediction = self._forward({k: v.to(self.device) for k, v in batch.items()})
        return out

    @torch.inference_mode()
    def predict(self, scenes: Sequence[Scene] | Scene | dict[str, torch.Tensor]) -> list[ScenePrediction]:
        """Predict one scene, a list of scenes, or a collated batch (which must carry ``origin``)."""
        if isinstance(scenes, Scene):
            scenes = [scenes]
        if isinstance(scenes, dict):
            batch = scenes
            counts = [int(batch["agent_mask"].shape[1])] * int(batch["agent_mask"].shape[0])
        else:
            if not scenes:
                return []
            if not all(isinstance(s, Scene) for s in scenes):
                raise TypeError("predict: scenes must be irpred.scene.Scene objects or a collated batch dict")
            validate_scenes(scenes)
            for i, scene in enumerate(scenes):
                if scene.history.shape[1] != self.history_steps:
                    raise SceneError(self._history_error(scene.history.shape[1], f"scenes[{i}]"))
            size = COMPILED_MIN_SIZE if self.compiled else 1
            batch = collate_scenes(list(scenes), min_agents=size, min_polylines=size)
            counts = [s.num_agents for s in scenes]
        if "origin" not in batch:
            raise ValueError("predict: the batch needs 'origin' (B, 3) to return world coordinates")
        origin = batch["origin"].to(torch.float64)
        if origin.shape != (batch["agent_mask"].shape[0], 3):
            raise ValueError(f"predict: batch['origin'] must have shape (B, 3), got {tuple(origin.shape)}")
        pred = self.predict_batch(batch)
        means = pred.means().double().cpu()
        covs = pred.covariances().double().cpu()
        kappa = torch.tensor([MAX_CURVATURE[name] for name in AGENT_TYPES], dtype=torch.float64)
        agent_kappa = kappa[batch["agent_type"].long().cpu().clamp(0, len(AGENT_TYPES) - 1)]  # (B, N)
        rel_yaw = feasible_yaw(pred.loc.double().cpu(), pred.yaw.double().cpu(), agent_kappa[:, :, None])
        yaws = _wrap(rel_yaw + pred.anchor[..., 2].double().cpu()[:, :, None, None])
        c, s = torch.cos(origin[:, 2]), torch.sin(origin[:, 2])
        rot = torch.stack((torch.stack((c, -s), -1), torch.stack((s, c), -1)), -2)  # (B, 2, 2)
        r5 = rot[:, None, None, None]
        world = (r5 @ means[..., None]).squeeze(-1) + origin[:, None, None, None, :2]
        # float64 and exactly symmetric: the risk core allows 1e-9 of asymmetry, the float32 network 1e-7
        world_cov = symmetrize(r5 @ covs @ r5.transpose(-1, -2))
        world_yaw = _wrap(yaws + origin[:, 2, None, None, None])
        probs = pred.mode_probs().double().cpu()
        lat = None if pred.lateral_logits is None else torch.softmax(pred.lateral_logits.double(), -1).cpu()
        lon = None if pred.longitudinal_logits is None else torch.softmax(pred.longitudinal_logits.double(), -1).cpu()
        valid = pred.valid.cpu()
        out: list[ScenePrediction] = []
        for b, n in enumerate(counts):
            v = valid[b, :n].numpy()
            nan = ~v
            # Finite inputs can still overflow the float32 network (|x| ~ 1e30 m); its NaN would
            # otherwise reach the caller as a valid prediction of every agent (attention mixes them).
            finite = torch.isfinite(world[b, :n]).flatten(1).all(1) & torch.isfinite(world_cov[b, :n]).flatten(1).all(1)
            bad = v & ~finite.numpy()
            if bad.any() or not bool(torch.isfinite(probs[b]).all()):
                raise ValueError(f"predict: scenes[{b}]: the network's output is not finite (agents "
                                 f"{np.flatnonzero(bad).tolist()}); an input beyond its float32 range?")

            def rows(x: torch.Tensor, b: int = b, n: int = n, nan: Any = nan) -> np.ndarray:
                arr = x[b, :n].numpy().copy()
                arr[nan] = np.nan
                return arr

            out.append(ScenePrediction(
                means=rows(world), covariances=rows(world_cov), yaw=rows(world_yaw),
                mode_probs=probs[b].numpy().copy(),
                lateral_probs=None if lat is None else rows(lat),
                longitudinal_probs=None if lon is None else rows(lon),
                valid=v.copy(), origin=origin[b].numpy().copy()))
        return out


__all__ += ["CheckpointError"]
