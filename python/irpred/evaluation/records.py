"""Per-agent evaluation records: the rows every table, plot and confidence interval of the report reads.

:class:`EvaluationRecords` keeps one row per predicted agent (NumPy), so that any subset (normal / accident
scenes (:func:`accident_group`: DeepAccident's folder family, else a crash within 2 s of the window),
lateral intention, agent type, AV / others, environment) can be scored after the fact and the scores given
bootstrap confidence intervals over scenes. The conventions are those of
:class:`irpred.training.metrics.TrajectoryMetrics` (spec section 4) and the "all" subset reproduces its
figures:

- agents scored: ``pred.valid``; steps: ``future_mask`` at those agents;
- top-1 = the scene's most probable *joint* mode; ``ade_{h}s`` the mean displacement of the top-1 mode
  over the agent's valid steps up to h, agents with at least one such step; ``min_ade_{h}s`` the minimum
  over the K modes per agent and horizon;
- ``fde_{h}s`` / ``min_fde_{h}s`` the displacement at the step of horizon h (top-1 / min over K), agents
  valid at that step; ``mr_2m`` / ``min_mr_2m`` at the last horizon's step;
- ``brier_min_fde_{h}s`` at the last horizon h: min FDE + (1 - p)^2, p the scene probability of the
  agent's min-FDE mode;
- ``collision_rate`` / ``collision_rate_true``: share of scenes with a collision of two scored agents'
  boxes under the top-1 joint mode / in the ground truth, over the scenes with a pair to test
  (:func:`irpred.evaluation.collisions.forecast_collisions`; needs ``batch["history"]`` for the current
  boxes; absent, as from TrajectoryMetrics, where no scene had a pair to test). A scene's counts sit on
  its first predicted agent's row, so they are scored on the subsets of whole scenes only (all,
  normal, accident, ``env:NAME``) and are NaN on the others (lateral intention, AV / others, agent
  types);
- ``nll``, ``cal_1sigma``, ``cal_2sigma`` over all valid steps (step-weighted, as TrajectoryMetrics sums
  them), ``cal_{k}sigma_{h}s`` at the step of horizon h;
- ``lat_acc`` / ``lon_acc`` over labelled agents (label from ``batch[intention_key]``), when the model has
  intention heads.

Every metric is a ratio of sums, sum(numerator) / sum(denominator) over the subset's agents (for per-agent
metrics the denominator is 1 per scored agent), which is the point estimate; the interval is a percentile
bootstrap that resamples *scenes* (all agents of a scene together, since they are not independent).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from irpred.evaluation.collisions import current_boxes, forecast_collisions
from irpred.evaluation.horizons import check_horizons, check_horizons_fit, horizon_steps
from irpred.scene import AGENT_TYPES, LATERAL

if TYPE_CHECKING:  # pragma: no cover
    from torch import Tensor

    from irpred.model.net import Prediction

__all__ = ["EvaluationRecords", "Metric", "compare", "nominal_radius2"]

FloatArray = npt.NDArray[np.float64]

#: Subsets every ``compute`` reports (agent types and environments are added where present).
FIXED_SUBSETS: tuple[str, ...] = ("all", "normal", "accident", *LATERAL, "av", "others")
_FORMAT = 3  # version of the .npz layout written by save() (2: per-horizon FDE columns; 3: brier, collisions)
# resampled scene counts are drawn in chunks of about this many entries (memory of a chunk: 8 bytes each)
_CHUNK_ENTRIES = 2_000_000


@dataclass(frozen=True)
class Metric:
    """A point estimate with its confidence interval; ``n`` agents (or resampling units) behind it."""

    value: float
    low: float
    high: float
    n: int

    def to_dict(self) -> dict[str, float | int | None]:
        """Plain JSON types; NaN becomes None."""
        def clean(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)
        return {"value": clean(self.value), "low": clean(self.low), "high": clean(self.high), "n": int(self.n)}


def nominal_radius2(level: float | FloatArray) -> FloatArray:
    """Squared Mahalanobis radius of the 2-D Gaussian's central region of probability ``level``
    (chi-square, 2 degrees of freedom: r^2 = -2 ln(1 - p)); 1 and 4 give the 1- and 2-sigma ellipses."""
    p = np.asarray(level, dtype=np.float64)
    if not np.all((p > 0) & (p < 1)):  # written so that NaN fails too
        raise ValueError(f"nominal_radius2: level must lie in (0, 1), got {level!r}")
    return -2.0 * np.log1p(-p)


def _hname(h: float) -> str:
    return f"{h:g}s"


# columns of a record set: name -> dtype; per-horizon columns are (A, len(horizons)), maha is (A, T)
_COLUMNS: dict[str, Any] = {
    "scene": np.int64, "env": np.int64, "accident": np.bool_, "agent_type": np.int64, "is_av": np.bool_,
    "lat": np.int64, "lon": np.int64, "lat_pred": np.int64, "lon_pred": np.int64,
    "ade": np.float64, "min_ade": np.float64, "fde": np.float64, "min_fde": np.float64,
    "fde_h": np.float64, "min_fde_h": np.float64,
    "miss": np.float64, "min_miss": np.float64,
    "n_steps": np.int64, "nll_sum": np.float64, "in1": np.int64, "in2": np.int64,
    "in1_h": np.float64, "in2_h": np.float64, "maha": np.float32,
    "brier": np.float64, "coll_pred": np.bool_, "coll_true": np.bool_, "coll_tested": np.bool_,
}
#: Metrics counted per scene (on the scene's first row): scored on subsets of whole scenes only.
SCENE_METRICS: tuple[str, ...] = ("collision_rate", "collision_rate_true")
_SCENE_SUBSETS: tuple[str, ...] = ("all", "normal", "accident")


class EvaluationRecords:
    """One row per predicted agent over all :meth:`update` calls; see the module docstring."""

    def __init__(self, *, dt: float = 0.1, horizons_s: Sequence[float] = (1, 2, 3, 4, 5),
                 miss_threshold: float = 2.0, intention_key: str = "intention_rule") -> None:
        check_horizons(tuple(horizons_s), dt, "EvaluationRecords")
        if list(horizons_s) != sorted(horizons_s):
            raise ValueError(f"EvaluationRecords: horizons_s must be increasing, got {horizons_s}")
        if not miss_threshold > 0:
            raise ValueError(f"EvaluationRecords: miss_threshold must be positive, got {miss_threshold}")
        self.dt = float(dt)
        self.horizons_s = tuple(float(h) for h in horizons_s)
        self.miss_threshold = float(miss_threshold)
        self.intention_key = intention_key
        self.num_scenes = 0  # scenes seen, with or without predicted agents (the scene index runs over them)
        self.envs: list[str] = []
        self.has_lat_head = False
        self.has_lon_head = False
        self._parts: list[dict[str, np.ndarray]] = []
        self._cache: dict[str, np.ndarray] | None = None
        self._frac: dict[str, tuple[FloatArray, FloatArray]] | None = None

    # -- accumulation

    def update(self, pred: Prediction, batch: dict[str, Tensor], *, env: str = "") -> None:
        """Add the rows of one batch: ``pred`` a :class:`irpred.model.Prediction` (or anything with
        ``means()``, ``covariances()``, ``mode_probs()``, ``valid``, ``lateral_logits``,
        ``longitudinal_logits``), ``batch`` the collated scenes it was made from."""
        import torch

        for key in ("future", "future_mask", "agent_type", "accident", self.intention_key):
            if key not in batch:
                raise KeyError(f"EvaluationRecords.update: batch is missing {key!r}")
        with torch.no_grad():
            means = pred.means().double().cpu()
            b, n, k, t, _ = means.shape
            probs = pred.mode_probs().double().cpu()
            valid = pred.valid.cpu().bool()
            fmask = batch["future_mask"].cpu().bool()
            if probs.shape != (b, k) or valid.shape != (b, n) or fmask.shape != (b, n, t):
                raise ValueError(f"EvaluationRecords.update: shapes disagree: means {tuple(means.shape)}, "
                                 f"mode_probs {tuple(probs.shape)}, valid {tuple(valid.shape)}, "
                                 f"future_mask {tuple(fmask.shape)}")
            check_horizons_fit(self.horizons_s, self.dt, t, "EvaluationRecords.update")
            last = horizon_steps(self.horizons_s[-1], self.dt) - 1
            raw_future = batch["future"]
            gt = raw_future[..., :2].double().cpu()
            if tuple(gt.shape) != (b, n, t, 2):
                raise ValueError(f"EvaluationRecords.update: batch['future'] must be (B, N, T, >=2) = "
                                 f"({b}, {n}, {t}, >=2), got {tuple(batch['future'].shape)}")
            mask = fmask & valid[..., None]
            # a NaN mean at a scored step dropped the agent from ade and counted it as a hit in mr
            # (session 37): non-finite predictions where they are scored are refused
            cov = pred.covariances().double().cpu()
            if tuple(cov.shape) != (b, n, k, t, 2, 2):
                raise ValueError(f"EvaluationRecords.update: covariances must be (B, N, K, T, 2, 2) = "
                                 f"({b}, {n}, {k}, {t}, 2, 2), got {tuple(cov.shape)}")
            check_scored_finite(where="EvaluationRecords.update", means=means, mask=mask, probs=probs,
                                 covariances=cov)
            m = mask.double()
            # masked steps read 0 (their padding may be NaN, and NaN * 0 is NaN: the agent dropped out
            # of ade_5s and the nll became NaN before session 32); ground truth likewise
            gt = torch.where(mask[..., None], gt, 0.0)
            dist_all = torch.where(mask[:, :, None], torch.linalg.vector_norm(means - gt[:, :, None], dim=-1),
                                   0.0)  # (B, N, K, T)
            top = probs.argmax(-1)
            dist_top = dist_all.gather(2, top.view(b, 1, 1, 1).expand(b, n, 1, t)).squeeze(2)
            nan = float("nan")
            ade, min_ade = [], []
            for h in self.horizons_s:
                steps = horizon_steps(h, self.dt)
                mh = m[..., :steps]
                cnt = mh.sum(-1)
                has = cnt > 0
                a_top = (dist_top[..., :steps] * mh).sum(-1) / cnt.clamp_min(1)
                a_k = (dist_all[..., :steps] * mh[:, :, None]).sum(-1) / cnt.clamp_min(1)[..., None]
                ade.append(torch.where(has, a_top, nan))
                min_ade.append(torch.where(has, a_k.min(-1).values, nan))
            at_end = mask[..., last]
            fde_top = torch.where(at_end, dist_top[..., last], nan)
            min_fde_last, arg = dist_all[..., last].min(-1)
            fde_min = torch.where(at_end, min_fde_last, nan)
            p_arg = probs[:, None, :].expand(b, n, k).gather(2, arg[..., None]).squeeze(-1)
            brier = torch.where(at_end, min_fde_last + (1.0 - p_arg) ** 2, nan)
            miss = torch.where(at_end, (fde_top > self.miss_threshold).double(), nan)
            min_miss = torch.where(at_end, (fde_min > self.miss_threshold).double(), nan)
            cov_top = cov.gather(2, top.view(b, 1, 1, 1, 1, 1).expand(b, n, 1, t, 2, 2)).squeeze(2)
            mean_top = means.gather(2, top.view(b, 1, 1, 1, 1).expand(b, n, 1, t, 2)).squeeze(2)
            if "history" in batch:  # the collision rates, as TrajectoryMetrics counts them
                history = batch["history"]
                hit, hit_true, tested = forecast_collisions(mean_top, raw_future, mask, valid, history[:, :, -1, :2],
                                                            current_boxes(history), last)
            else:
                hit = hit_true = tested = torch.zeros(b, dtype=torch.bool)
            mean_top = torch.where(mask[..., None], mean_top, 0.0)
            # invalid steps may carry degenerate covariances: give them the identity before solving
            eye = torch.eye(2, dtype=torch.float64)
            cov_top = torch.where(mask[..., None, None], cov_top, eye)
            diff = (gt - mean_top)[..., None]
            maha = (diff.transpose(-1, -2) @ torch.linalg.solve(cov_top, diff)).squeeze(-1).squeeze(-1)
            nll = 0.5 * maha + 0.5 * torch.logdet(cov_top) + math.log(2 * math.pi)
            in1_h, in2_h, fde_h, min_fde_h = [], [], [], []
            for h in self.horizons_s:
                step = horizon_steps(h, self.dt) - 1
                at = mask[..., step]
                fde_h.append(torch.where(at, dist_top[..., step], nan))
                min_fde_h.append(torch.where(at, dist_all[..., step].min(-1).values, nan))
                in1_h.append(torch.where(at, (maha[..., step] <= 1.0).double(), nan))
                in2_h.append(torch.where(at, (maha[..., step] <= 4.0).double(), nan))
            labels = batch[self.intention_key].cpu().long()
            if labels.shape != (b, n, 2):
                raise ValueError(f"EvaluationRecords.update: batch[{self.intention_key!r}] must be (B, N, 2), "
                                 f"got {tuple(labels.shape)}")
            guesses = []
            for logits, attr in ((pred.lateral_logits, "has_lat_head"), (pred.longitudinal_logits, "has_lon_head")):
                if logits is None:
                    guesses.append(torch.full((b, n), -1, dtype=torch.long))
                else:
                    setattr(self, attr, True)
                    guesses.append(logits.cpu().argmax(-1).long())
            sel = valid.numpy()
            scene_idx = np.broadcast_to(np.arange(b)[:, None] + self.num_scenes, (b, n))
            if env not in self.envs:
                self.envs.append(env)
            agent_idx = np.broadcast_to(np.arange(n)[None], (b, n))
            # each scene's collision counts on its first predicted agent's row
            head = valid & (valid.long().cumsum(-1) == 1)
            tested_rows = head & tested[:, None]

            def rows(x: Any) -> np.ndarray:
                arr = x.numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
                return np.ascontiguousarray(arr[sel])

            part = {
                "scene": rows(scene_idx), "env": np.full(int(sel.sum()), self.envs.index(env)),
                "accident": rows(np.broadcast_to(accident_group(batch)[:, None], (b, n))),
                "agent_type": rows(batch["agent_type"].cpu().long()), "is_av": rows(agent_idx == 0),
                "lat": rows(labels[..., 0]), "lon": rows(labels[..., 1]),
                "lat_pred": rows(guesses[0]), "lon_pred": rows(guesses[1]),
                "ade": rows(torch.stack(ade, -1)), "min_ade": rows(torch.stack(min_ade, -1)),
                "fde": rows(fde_top), "min_fde": rows(fde_min), "miss": rows(miss), "min_miss": rows(min_miss),
                "fde_h": rows(torch.stack(fde_h, -1)), "min_fde_h": rows(torch.stack(min_fde_h, -1)),
                "n_steps": rows(mask.sum(-1)), "nll_sum": rows(torch.where(mask, nll, 0.0).sum(-1)),
                "in1": rows(((maha <= 1.0) & mask).sum(-1)), "in2": rows(((maha <= 4.0) & mask).sum(-1)),
                "in1_h": rows(torch.stack(in1_h, -1)), "in2_h": rows(torch.stack(in2_h, -1)),
                "maha": rows(torch.where(mask, maha, nan)),
                "brier": rows(brier), "coll_pred": rows(tested_rows & hit[:, None]),
                "coll_true": rows(tested_rows & hit_true[:, None]), "coll_tested": rows(tested_rows),
            }
        self._append({name: part[name].astype(dtype, copy=False) for name, dtype in _COLUMNS.items()})
        self.num_scenes += b

    def _append(self, part: dict[str, np.ndarray]) -> None:
        if self._parts and part["maha"].shape[1:] != self._parts[0]["maha"].shape[1:]:
            raise ValueError(f"EvaluationRecords: future length {part['maha'].shape[1]} differs from the "
                             f"earlier batches' {self._parts[0]['maha'].shape[1]}")
        self._parts.append(part)
        self._cache = None
        self._frac = None

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """All rows, one array per column (concatenated on first use after an update)."""
        if self._cache is None:
            if not self._parts:
                width = len(self.horizons_s)
                shapes = {"ade": (0, width), "min_ade": (0, width), "in1_h": (0, width), "in2_h": (0, width),
                          "fde_h": (0, width), "min_fde_h": (0, width),
                          "maha": (0, 0)}
                self._cache = {name: np.zeros(shapes.get(name, (0,)), dtype) for name, dtype in _COLUMNS.items()}
            else:
                self._cache = {name: np.concatenate([p[name] for p in self._parts]) for name in _COLUMNS}
                self._parts = [self._cache]
        return self._cache

    def __len__(self) -> int:
        return sum(len(p["scene"]) for p in self._parts)

    def _same_settings(self, other: EvaluationRecords, what: str) -> None:
        mine = (self.dt, self.horizons_s, self.miss_threshold, self.intention_key)
        theirs = (other.dt, other.horizons_s, other.miss_threshold, other.intention_key)
        if mine != theirs:
            raise ValueError(f"{what}: settings differ (dt, horizons_s, miss_threshold, intention_key): "
                             f"{mine} vs {theirs}")

    def merge(self, other: EvaluationRecords) -> EvaluationRecords:
        """Append ``other``'s rows (its scenes after this one's); returns ``self``."""
        self._same_settings(other, "EvaluationRecords.merge")
        cols = {name: arr.copy() for name, arr in other.columns.items()}
        if len(cols["scene"]):
            cols["scene"] += self.num_scenes
            for env in other.envs:
                if env not in self.envs:
                    self.envs.append(env)
            remap = np.array([self.envs.index(e) for e in other.envs], dtype=np.int64)
            cols["env"] = remap[cols["env"]]
            self._append(cols)
        else:
            self.envs += [e for e in other.envs if e not in self.envs]
        self.num_scenes += other.num_scenes
        self.has_lat_head |= other.has_lat_head
        self.has_lon_head |= other.has_lon_head
        self._frac = None  # the head flags decide which metrics exist
        return self

    # -- persistence

    def save(self, path: str | Path) -> Path:
        """Write the rows and settings to ``path`` (.npz)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format": _FORMAT, "dt": self.dt, "horizons_s": list(self.horizons_s),
                "miss_threshold": self.miss_threshold, "intention_key": self.intention_key,
                "num_scenes": self.num_scenes, "envs": self.envs, "has_lat_head": self.has_lat_head,
                "has_lon_head": self.has_lon_head}
        tmp = path.with_name(path.name + ".tmp.npz")
        arrays: dict[str, Any] = {"__meta__": np.array(json.dumps(meta)), **self.columns}
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)  # a half-written file never takes the real name
        return path

    @classmethod
    def load(cls, path: str | Path) -> EvaluationRecords:
        """Read a file written by :meth:`save`; anything else is a ``ValueError`` naming ``path`` (a
        truncated file was zipfile's BadZipFile, a .npy a TypeError, a bad header a KeyError before
        session 32)."""
        import zipfile

        where = f"EvaluationRecords.load: {path}"
        try:  # read everything first; the checks below raise their own messages
            with np.load(Path(path), allow_pickle=False) as data:
                if not isinstance(data, np.lib.npyio.NpzFile):
                    raise TypeError(f"a single .npy array ({type(data).__name__}), not an .npz archive")
                arrays = {name: data[name] for name in data.files}
        except (OSError, EOFError, ValueError, TypeError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{where} cannot be read as a saved EvaluationRecords file "
                             f"({type(exc).__name__}: {exc})") from None
        if "__meta__" not in arrays:
            raise ValueError(f"{where} is not a saved EvaluationRecords file")
        try:
            meta = json.loads(str(arrays["__meta__"]))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{where}: its settings are not JSON ({exc})") from None
        if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
            got = meta.get("format") if isinstance(meta, dict) else meta
            raise ValueError(f"{where} has format {got}, this version reads {_FORMAT}")
        missing = [name for name in _COLUMNS if name not in arrays]
        if missing:
            raise ValueError(f"{where} lacks columns {missing}")
        try:
            cols = {name: arrays[name].astype(dtype, copy=False) for name, dtype in _COLUMNS.items()}
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: a column has the wrong type ({exc})") from None
        try:
            out = cls(dt=meta["dt"], horizons_s=meta["horizons_s"], miss_threshold=meta["miss_threshold"],
                      intention_key=meta["intention_key"])
            out.num_scenes = int(meta["num_scenes"])
            out.envs = list(meta["envs"])
            out.has_lat_head = bool(meta["has_lat_head"])
            out.has_lon_head = bool(meta["has_lon_head"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where}: bad settings in the file ({type(exc).__name__}: {exc})") from None
        rows = {len(c) for c in cols.values()}
        if len(rows) > 1:
            raise ValueError(f"{where}: its columns have different lengths {sorted(rows)}")
        if len(cols["scene"]):
            out._append(cols)
        return out

    # -- subsets and metrics

    def available_subsets(self) -> list[str]:
        """The default subsets: the fixed ones, each agent type present, and ``env:NAME`` when several
        environments were given."""
        cols = self.columns
        subsets = list(FIXED_SUBSETS)
        subsets += [AGENT_TYPES[code] for code in np.unique(cols["agent_type"])]
        used = [self.envs[code] for code in np.unique(cols["env"])]
        if len(used) > 1:
            subsets += [f"env:{name}" for name in used]
        return subsets

    def subset_mask(self, subset: str) -> npt.NDArray[np.bool_]:
        """(A,) bool: the rows of ``subset`` (see :meth:`available_subsets`)."""
        cols = self.columns
        if subset == "all":
            return np.ones(len(cols["scene"]), bool)
        if subset in ("normal", "accident"):
            return cols["accident"] == (subset == "accident")
        if subset in LATERAL:
            return cols["lat"] == LATERAL.index(subset)
        if subset == "av":
            return cols["is_av"].copy()
        if subset == "others":
            return ~cols["is_av"]
        if subset in AGENT_TYPES:
            return cols["agent_type"] == AGENT_TYPES.index(subset)
        if subset.startswith("env:"):
            name = subset[4:]
            if name not in self.envs:
                return np.zeros(len(cols["scene"]), bool)
            return cols["env"] == self.envs.index(name)
        raise ValueError(f"subset {subset!r} is unknown (use {', '.join(FIXED_SUBSETS)}, an agent type "
                         f"{AGENT_TYPES} or env:NAME)")

    def metric_names(self) -> list[str]:
        names = [f"ade_{_hname(h)}" for h in self.horizons_s] + [f"min_ade_{_hname(h)}" for h in self.horizons_s]
        mr = f"{self.miss_threshold:g}m"
        names += [f"fde_{_hname(h)}" for h in self.horizons_s] + [f"min_fde_{_hname(h)}" for h in self.horizons_s]
        names += [f"mr_{mr}", f"min_mr_{mr}", f"brier_min_fde_{_hname(self.horizons_s[-1])}", "nll", "cal_1sigma",
                  "cal_2sigma"]
        names += [f"cal_{k}sigma_{_hname(h)}" for k in (1, 2) for h in self.horizons_s]
        if self.has_lat_head:
            names.append("lat_acc")
        if self.has_lon_head:
            names.append("lon_acc")
        if self.columns["coll_tested"].any():  # as TrajectoryMetrics: present where a scene was tested
            names += list(SCENE_METRICS)
        return names

    def _fractions(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """metric name -> per-row (numerator, denominator): each metric is sum(num) / sum(den)."""
        if self._frac is None:
            self._frac = self._make_fractions()
        return self._frac

    def _make_fractions(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        cols = self.columns

        def per_agent(x: np.ndarray) -> tuple[FloatArray, FloatArray]:
            ok = np.isfinite(x)
            return np.where(ok, x, 0.0), ok.astype(np.float64)

        out: dict[str, tuple[FloatArray, FloatArray]] = {}
        for i, h in enumerate(self.horizons_s):
            out[f"ade_{_hname(h)}"] = per_agent(cols["ade"][:, i])
        for i, h in enumerate(self.horizons_s):
            out[f"min_ade_{_hname(h)}"] = per_agent(cols["min_ade"][:, i])
        mr = f"{self.miss_threshold:g}m"
        for i, h in enumerate(self.horizons_s):  # the last horizon's equals the fde / min_fde columns
            out[f"fde_{_hname(h)}"] = per_agent(cols["fde_h"][:, i])
            out[f"min_fde_{_hname(h)}"] = per_agent(cols["min_fde_h"][:, i])
        out[f"mr_{mr}"] = per_agent(cols["miss"])
        out[f"min_mr_{mr}"] = per_agent(cols["min_miss"])
        out[f"brier_min_fde_{_hname(self.horizons_s[-1])}"] = per_agent(cols["brier"])
        steps = cols["n_steps"].astype(np.float64)
        out["nll"] = (cols["nll_sum"], steps)
        out["cal_1sigma"] = (cols["in1"].astype(np.float64), steps)
        out["cal_2sigma"] = (cols["in2"].astype(np.float64), steps)
        for k, col in ((1, "in1_h"), (2, "in2_h")):
            for i, h in enumerate(self.horizons_s):
                out[f"cal_{k}sigma_{_hname(h)}"] = per_agent(cols[col][:, i])
        for head, flag in (("lat", self.has_lat_head), ("lon", self.has_lon_head)):
            if flag:
                lab, guess = cols[head], cols[f"{head}_pred"]
                ok = (lab >= 0) & (guess >= 0)
                out[f"{head}_acc"] = ((ok & (lab == guess)).astype(np.float64), ok.astype(np.float64))
        if cols["coll_tested"].any():  # as TrajectoryMetrics: present where a scene was tested
            tested = cols["coll_tested"].astype(np.float64)
            out["collision_rate"] = (cols["coll_pred"].astype(np.float64), tested)
            out["collision_rate_true"] = (cols["coll_true"].astype(np.float64), tested)
        return out

    def _subset_fractions(self, subset: str) -> tuple[npt.NDArray[np.bool_], dict[str, tuple[FloatArray, FloatArray]]]:
        """(the rows of ``subset``, the fractions over them): the per-scene metrics (:data:`SCENE_METRICS`)
        count nothing on a subset that is not made of whole scenes."""
        mask = self.subset_mask(subset)
        fr = self._fractions()
        if subset in _SCENE_SUBSETS or subset.startswith("env:"):
            return mask, fr
        zero = np.zeros(len(mask))
        return mask, {k: ((zero, zero) if k in SCENE_METRICS else v) for k, v in fr.items()}

    def scene_sums(self, subset: str = "all") -> tuple[list[str], FloatArray, FloatArray]:
        """(names, num, den): per-scene sums (num_scenes, M) of every metric's numerator and denominator
        over the rows of ``subset``."""
        mask, fr = self._subset_fractions(subset)
        scene = self.columns["scene"][mask]
        names = list(fr)
        size = self.num_scenes
        num = np.stack([np.bincount(scene, weights=fr[k][0][mask], minlength=size) for k in names], 1)
        den = np.stack([np.bincount(scene, weights=fr[k][1][mask], minlength=size) for k in names], 1)
        return names, num.reshape(size, len(names)).astype(np.float64), den.reshape(size, len(names)).astype(np.float64)

    def compute(self, *, subsets: Sequence[str] | None = None, bootstrap: int = 1000, seed: int = 0,
                confidence: float = 0.95) -> dict[str, dict[str, Metric]]:
        """subset -> metric name -> :class:`Metric`; see the module docstring. ``bootstrap`` resamples
        (0: no interval, low = high = NaN); ``seed`` makes the intervals reproducible."""
        _check_bootstrap(bootstrap, confidence)
        subsets = self.available_subsets() if subsets is None else list(subsets)
        cols = self.columns
        out: dict[str, dict[str, Metric]] = {}
        for subset in subsets:
            names, num, den = self.scene_sums(subset)
            units = np.flatnonzero(den.sum(1) > 0)  # scenes with something to score in this subset
            point = _ratio(num[units].sum(0), den[units].sum(0))
            low, high = _bootstrap_interval(num[units], den[units], bootstrap=bootstrap, seed=seed,
                                            confidence=confidence)
            counts = np.count_nonzero(self._agent_counts(subset, names), axis=0)
            res = {name: Metric(float(point[j]), float(low[j]), float(high[j]), int(counts[j]))
                   for j, name in enumerate(names)}
            mask = self.subset_mask(subset)
            scored = np.isfinite(cols["ade"][mask, 0])
            res["num_agents"] = _count(int(scored.sum()))
            res["num_scenes"] = _count(int(np.unique(cols["scene"][mask][scored]).size))
            out[subset] = res
        return out

    def _agent_counts(self, subset: str, names: list[str]) -> FloatArray:
        mask, fr = self._subset_fractions(subset)
        return np.stack([fr[k][1][mask] for k in names], 1).reshape(int(mask.sum()), len(names))

    def confusion(self, head: str = "lat", *, subset: str = "all") -> npt.NDArray[np.int64]:
        """(3, 3) counts, true class x predicted class, over the labelled agents of ``subset``; all zeros
        when the model has no such head."""
        if head not in ("lat", "lon"):
            raise ValueError(f"confusion: head must be 'lat' or 'lon', got {head!r}")
        cols = self.columns
        mask = self.subset_mask(subset)
        lab, guess = cols[head][mask], cols[f"{head}_pred"][mask]
        ok = (lab >= 0) & (guess >= 0)
        return np.bincount(lab[ok] * 3 + guess[ok], minlength=9).reshape(3, 3).astype(np.int64)

    def coverage(self, levels: Sequence[float] | FloatArray, *, subset: str = "all") -> FloatArray:
        """Share of the top-1 ground-truth points (all valid steps of ``subset``) inside the central
        region of each nominal probability in ``levels`` (the calibration curve; ideal = the level)."""
        maha = self.columns["maha"][self.subset_mask(subset)]
        values = maha[np.isfinite(maha)].astype(np.float64)
        r2 = nominal_radius2(np.asarray(levels, dtype=np.float64))
        if values.size == 0:
            return np.full(r2.shape, np.nan)
        values.sort()
        return np.searchsorted(values, r2, side="right") / values.size


def accident_group(batch: dict[str, Tensor]) -> npt.NDArray[np.bool_]:
    """(B,) the scenes of the accident group of the normal / accident split: DeepAccident's folder
    family (``*_accident`` scenario folders, ``batch["accident_folder"]`` 1 / 0) where the source has
    one, as the paper's split does (spec section 2.1), else ``batch["accident"]``, a window ending
    within 2 s before a crash (the highway-env benchmark, whose ``accident_folder`` is -1). Before
    session 37 the split always read ``accident``, so a DeepAccident accident folder's scenes before its
    collision window counted as normal."""
    window = batch["accident"].cpu().numpy().astype(bool)
    folder = batch.get("accident_folder")
    if folder is None:
        return window
    family = folder.cpu().numpy()
    return np.where(family >= 0, family == 1, window)


def check_scored_finite(*, where: str, means: Tensor, mask: Tensor, probs: Tensor,
                        covariances: Tensor | None) -> None:
    """Refuse a non-finite prediction where it is scored: a mode probability of a scene with a scored
    step, a mean of any mode (``min_ade`` reads them all) or a covariance of the top mode (the only one
    read) at a scored step, ``mask`` (B, N, T): a valid step of a predicted agent. A NaN mean made
    :class:`irpred.training.metrics.TrajectoryMetrics`' figures NaN, and :class:`EvaluationRecords`
    dropped the agent from ade and counted it as a hit in mr (session 37). Unscored slots may hold
    anything. Both accumulators call it (``means`` (B, N, K, T, 2), ``probs`` (B, K), ``covariances``
    (B, N, K, T, 2, 2), shapes checked by the caller)."""
    import torch

    bad_probs = ~torch.isfinite(probs).all(-1) & mask.flatten(1).any(-1)
    if bool(bad_probs.any()):
        i = int(bad_probs.nonzero()[0, 0])
        raise ValueError(f"{where}: mode_probs are not finite for scene {i}, which has scored agents")
    bad_mean = ~torch.isfinite(means).all(-1).all(2) & mask  # (B, N, T): some mode's mean is not finite
    if bool(bad_mean.any()):
        i, j, s = (int(x) for x in bad_mean.nonzero()[0])
        raise ValueError(f"{where}: means are not finite at a scored slot (scene {i}, agent {j}, step {s}); "
                         "NaN or infinite predictions cannot be scored")
    if covariances is not None:
        b, n, _, t = covariances.shape[:4]
        top = probs.argmax(-1).view(b, 1, 1, 1, 1, 1).expand(b, n, 1, t, 2, 2)
        bad_cov = ~torch.isfinite(covariances.gather(2, top).squeeze(2)).flatten(-2).all(-1) & mask
        if bool(bad_cov.any()):
            i, j, s = (int(x) for x in bad_cov.nonzero()[0])
            raise ValueError(f"{where}: the top mode's covariances are not finite at a scored slot (scene {i}, "
                             f"agent {j}, step {s}); NaN or infinite predictions cannot be scored")


def _count(value: int) -> Metric:
    return Metric(float(value), float(value), float(value), value)


def _ratio(num: FloatArray, den: FloatArray) -> FloatArray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def _check_bootstrap(bootstrap: int, confidence: float) -> None:
    if not isinstance(bootstrap, int | np.integer) or bootstrap < 0:
        raise ValueError(f"bootstrap must be an integer >= 0, got {bootstrap!r}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")


def resample_counts(rng: np.random.Generator, replicates: int, units: int) -> Any:
    """Yield (c, units) float arrays of how often each unit is drawn in c bootstrap replicates (each draws
    ``units`` units with replacement), ``replicates`` rows in all, in chunks that keep memory bounded."""
    chunk = max(1, _CHUNK_ENTRIES // max(units, 1))
    done = 0
    while done < replicates:
        c = min(chunk, replicates - done)
        idx = rng.integers(0, units, size=(c, units)) + (np.arange(c) * units)[:, None]
        yield np.bincount(idx.ravel(), minlength=c * units).reshape(c, units).astype(np.float64)
        done += c


def _percentiles(samples: FloatArray, confidence: float) -> tuple[FloatArray, FloatArray]:
    """Percentile interval per column of (R, M) ``samples``, NaN replicates ignored."""
    alpha = (1.0 - confidence) / 2.0
    m = samples.shape[1]
    low, high = np.full(m, np.nan), np.full(m, np.nan)
    ok = np.isfinite(samples).any(0)
    if ok.any():
        q = np.nanpercentile(samples[:, ok], [100 * alpha, 100 * (1 - alpha)], axis=0)
        low[ok], high[ok] = q[0], q[1]
    return low, high


def _bootstrap_interval(num: FloatArray, den: FloatArray, *, bootstrap: int, seed: int,
                        confidence: float) -> tuple[FloatArray, FloatArray]:
    """Percentile bootstrap of sum(num) / sum(den) over the rows (resampling units) of (S, M) arrays."""
    s, m = num.shape
    if bootstrap == 0 or s == 0:
        return np.full(m, np.nan), np.full(m, np.nan)
    rng = np.random.default_rng(seed)
    stats = np.concatenate([_ratio(w @ num, w @ den) for w in resample_counts(rng, bootstrap, s)])
    return _percentiles(stats, confidence)


def compare(a: EvaluationRecords, b: EvaluationRecords, metric: str, subset: str = "all", bootstrap: int = 1000,
            seed: int = 0, *, confidence: float = 0.95) -> Metric:
    """Paired bootstrap of the relative difference (b - a) / a of ``metric`` on ``subset``, for two models
    evaluated on the same scenes in the same order (the same scene resamples score both). For an error
    metric, ``high < 0`` means b is better than a beyond the interval, ``low > 0`` worse; ``n`` is the
    number of scenes resampled."""
    _check_bootstrap(bootstrap, confidence)
    if a.num_scenes != b.num_scenes:
        raise ValueError(f"compare: the two records hold {a.num_scenes} and {b.num_scenes} scenes; a paired "
                         "comparison needs the same scenes in the same order")
    sa, sb = (np.bincount(r.columns["scene"], minlength=r.num_scenes) for r in (a, b))
    if a.num_scenes and not np.array_equal(sa > 0, sb > 0):
        raise ValueError("compare: the records predict agents in different scenes; are they from the same split "
                         "in the same order?")
    cols = []
    for rec in (a, b):
        names, num, den = rec.scene_sums(subset)
        if metric not in names:
            raise ValueError(f"compare: metric {metric!r} is not available (choose from {', '.join(names)})")
        j = names.index(metric)
        cols.append((num[:, j], den[:, j]))
    num = np.stack([cols[0][0], cols[1][0]], 1)
    den = np.stack([cols[0][1], cols[1][1]], 1)
    units = np.flatnonzero(den.sum(1) > 0)
    num, den = num[units], den[units]

    def rel(r: FloatArray) -> FloatArray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(r[..., 0] != 0, (r[..., 1] - r[..., 0]) / r[..., 0], np.nan)

    point = float(rel(_ratio(num.sum(0), den.sum(0))))
    if bootstrap == 0 or len(units) == 0:
        return Metric(point, math.nan, math.nan, len(units))
    rng = np.random.default_rng(seed)
    stats = np.concatenate([rel(_ratio(w @ num, w @ den)) for w in resample_counts(rng, bootstrap, len(units))])
    low, high = _percentiles(stats[:, None], confidence)
    return Metric(point, float(low[0]), float(high[0]), len(units))
