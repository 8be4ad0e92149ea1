"""Staged training of IR-Pred: one process or several under ``torchrun`` (DistributedDataParallel).

Per epoch (1-based): seeded shuffle, a tqdm bar on rank 0, Adam steps with gradient-norm clipping,
validation, one row of ``metrics.csv`` (and TensorBoard scalars when ``tensorboard`` is installed),
``last.safetensors`` always and ``best.safetensors`` when ``train.select_metric`` improved. Stage 1
(epochs before ``loss.risk_start_epoch``) trains L_pre + tau L_man; stage 2 adds (1 - tau) L_risk.

Resume is exact at epoch granularity: every random stream is re-seeded at the start of each epoch from
(seed, epoch, rank), and the checkpoint holds the weights, the Adam moments, the scheduler state and the
metrics history, so an interrupted run continued with ``resume=True`` ends bit-identical to an
uninterrupted one (on the same machine and thread count; resuming with another config, train.epochs
aside, or another number of processes is refused). With ``checkpoint_every=N`` (one process),
``last.safetensors`` is also written every N optimiser steps inside an epoch, with the step, the
running loss sums and the random states, and resuming from it is exact too.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import random
import re
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import ConcatDataset, DataLoader, Dataset, DistributedSampler, Sampler
from tqdm import tqdm

from irpred.baselines import build_model, is_trainable
from irpred.data.config import SceneConfig
from irpred.model.config import ExperimentConfig
from irpred.model.net import Prediction
from irpred.scene import collate_scenes
from irpred.training.checkpoint import (
    CheckpointError,
    atomic_write,
    load_checkpoint,
    load_model_weights,
    optimizer_state_from_tensors,
    optimizer_state_to_tensors,
    save_checkpoint,
)
from irpred.training.losses import LOSS_KEYS, compute_loss
from irpred.training.metrics import TrajectoryMetrics, current_boxes, horizons_within

__all__ = ["TrainResult", "build_datasets", "seed_everything", "stage_of", "train"]


@dataclass
class TrainResult:
    out_dir: Path
    epochs_run: int
    best_metric: float
    best_epoch: int
    history: list[dict[str, Any]]
    seconds: float


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def stage_of(epoch: int, config: ExperimentConfig) -> int:
    """Training stage of a 1-based epoch: 2 once ``risk_start_epoch`` is reached and risk is on."""
    return 2 if config.loss.use_risk and epoch >= config.loss.risk_start_epoch else 1


def build_datasets(config: ExperimentConfig, *, splits: tuple[str, ...] | None = None,
                   progress: bool = False) -> dict[str, Dataset[Any]]:
    """The datasets named in ``config.data`` (Scene items), keyed by split name."""
    d = config.data
    wanted = splits or ("train", "val")
    out: dict[str, Dataset[Any]] = {}
    if d.source == "synthetic":
        from irpred.training.synthetic import SyntheticScenes

        scene_config = SceneConfig(future_steps=config.model.future_steps, dt=config.model.dt,
                                   history_steps=config.model.history_steps,
                                   min_future_steps=min(10, config.model.future_steps),
                                   min_label_steps=min(10, config.model.future_steps))
        sizes = {"train": (d.num_train, d.seed), "val": (d.num_val, d.seed + 1),
                 "test": (d.num_val, d.seed + 2)}
        for split in wanted:
            size, seed = sizes[split]
            out[split] = SyntheticScenes(size, seed=seed, num_agents=d.num_agents,
                                         num_polylines=d.num_polylines, polyline_points=d.polyline_points,
                                         scene_config=scene_config)
        return out
    from irpred.data.dataset import SceneDataset

    names = {"train": d.train_split, "val": d.val_split, "test": d.test_split}
    for split in wanted:
        scenes = []
        for path in data_paths(d.path):  # a mixture: the caches' scenes together, each capped alike
            ds = SceneDataset(path, split=names[split])
            check_scene_clock(ds.config, config, path)
            if len(ds) == 0:
                continue  # a small cache of a mixture may lack a split; all of them empty is an error
            cap = d.max_samples if split == "train" else d.max_eval_samples
            count = len(ds) if not cap else min(cap, len(ds))
            # evenly spaced over the split (so a capped split still covers every episode), read in shard
            # order so each shard file is decoded once, then held in memory for shuffled epochs
            picks = np.unique(np.linspace(0, len(ds) - 1, count).round().astype(np.int64))
            scenes += [ds[int(i)] for i in tqdm(picks, desc=f"load {split}", leave=False, disable=not progress)]
        if not scenes:
            raise ValueError(f"data.path {d.path}: split {names[split]!r} holds no scenes")
        out[split] = _SceneList(scenes)
    return out


def check_scene_clock(scene_config: SceneConfig, config: ExperimentConfig, path: Path) -> None:
    """Refuse a cache whose scenes are on another clock than the model: its step (``dt``), horizon
    (``future_steps``) and history (``history_steps``) must be the model's. Without this a 0.2 s cache
    failed deep inside the metrics ("shapes disagree"), or, with the same T, was read as 0.1 s steps; a
    10-step cache trained a model that Predictor.predict then refused the 20-step default scenes of
    (session 38: the checkpoint records model.history_steps)."""
    for field, want in (("dt", config.model.dt), ("future_steps", config.model.future_steps),
                        ("history_steps", config.model.history_steps)):
        got = getattr(scene_config, field)
        if abs(float(got) - float(want)) > 1e-9:
            raise ValueError(f"data.path {path}: the cache's scenes have {field} = {got:g} but model.{field} is "
                             f"{want:g} (build the cache with the model's SceneConfig, or train a model for it)")


def data_paths(path: str) -> list[Path]:
    """The caches of ``data.path``: one folder, or several separated by commas (a mixture)."""
    return [Path(p.strip()) for p in path.split(",") if p.strip()]


class _SceneList(Dataset[Any]):
    def __init__(self, scenes: list[Any]) -> None:
        self.scenes = scenes

    def __len__(self) -> int:
        return len(self.scenes)

    def __getitem__(self, index: int) -> Any:
        return self.scenes[index]


def _device(config: ExperimentConfig, local_rank: int) -> torch.device:
    want = config.train.device
    if want == "cuda" or (want == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise ValueError("train.device is 'cuda' but no CUDA device is available")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def _to(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    if not rows:
        return
    # the columns in the order of the newest row, which this process built (rows restored on --resume
    # come back from the checkpoint's JSON with sorted keys: the resumed file had its columns sorted)
    fields: list[str] = list(rows[-1])
    for row in rows:
        fields += [k for k in row if k not in fields]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    text = buf.getvalue()
    atomic_write(path, lambda fh: fh.write(text.encode()))


def _check_data(sample: Any, config: ExperimentConfig, split: str) -> None:
    t = sample.future.shape[1]
    if t != config.model.future_steps:
        raise ValueError(f"data split {split!r} has T={t} future steps but model.future_steps is "
                         f"{config.model.future_steps}")


def validation_metrics(config: ExperimentConfig) -> TrajectoryMetrics:
    """The validation accumulator: the evaluation's horizons that ``model.future_steps`` reaches."""
    return TrajectoryMetrics(dt=config.model.dt,
                             horizons_s=horizons_within(config.model.future_steps, config.model.dt))


# validation metrics whose lowest value is not the best one (accuracies, recalls, coverages with an ideal
# inside (0, 1), counts, rates to be matched): the best epoch is the one of the lowest select_metric
_NOT_MINIMISED = re.compile(r".*_acc|.*_recall_.*|cal_.*|.*_cm_[0-9]_[0-9]|num_agents|joint_best_share"
                            r"|collision_rate(?:_true)?|accel_median_.*")


def _check_select_metric(config: ExperimentConfig) -> None:
    """A horizon metric (``ade_5s``) the validation cannot compute is refused before the first epoch
    (it failed after one, or with a future shorter than 5 s was a mislabelled ADE before session 32), and
    so is a metric whose lowest value is not the best (``lat_acc`` kept the least accurate epoch as
    best.safetensors before session 39) or a name the validation does not report (a typo failed after
    the first epoch before session 39)."""
    horizon_metric = re.compile(r"(?:[a-z_]+_)?(?:ade|fde)_([0-9.]+)s")
    name = config.train.select_metric
    if _NOT_MINIMISED.fullmatch(name):
        raise ValueError(f"train.select_metric {name!r}: the best epoch is the one with the lowest value, and a "
                         "lower value of this metric is not a better model; choose an error to minimise "
                         "(ade_5s, min_ade_5s, fde_5s, mr_2m, brier_min_fde_5s, nll, loss, ...)")
    metrics = validation_metrics(config)
    # the names the validation reports (an empty accumulator computes every horizon metric, as NaN)
    reported = metrics.compute()
    if horizon_metric.fullmatch(name) is not None:
        known = [k for k in reported if horizon_metric.fullmatch(k)]
        if name not in known:
            raise ValueError(f"train.select_metric {name!r}: the validation's horizons are "
                             f"{', '.join(f'{h:g}' for h in metrics.horizons_s)} s (model.future_steps "
                             f"{config.model.future_steps} x dt {config.model.dt:g} s); choose one of {known}")
        return
    # besides those, the validation reports its loss and (it always has covariances) nll; the metrics
    # that need scored agents to appear at all are the not-minimised ones above. Any other name, a typo,
    # failed only after the first epoch (session 39)
    choices = sorted(k for k in {*reported, "loss", "nll"} if not _NOT_MINIMISED.fullmatch(k))
    if name not in choices:
        raise ValueError(f"train.select_metric {name!r} is not a validation metric to minimise; choose one of "
                         f"{choices}")


def evaluate(model: nn.Module, loader: DataLoader[Any], config: ExperimentConfig, device: torch.device,
             *, stage: int = 1, progress: bool = False) -> dict[str, float]:
    """Validation metrics and mean loss terms over ``loader`` (all-reduced under DDP). The loss is the
    configured objective of ``stage`` with every optional term on (the top-1 term whatever the epoch)."""
    model.eval()
    metrics = validation_metrics(config)
    sums = torch.zeros(3, dtype=torch.float64)
    with torch.no_grad():
        for batch in tqdm(loader, desc="val", leave=False, disable=not progress):
            batch = _to(batch, device)
            pred: Prediction = model(batch)
            terms = compute_loss(pred, batch, config.loss, stage=stage, dt=config.model.dt)
            nb = batch["history"].shape[0]
            sums += torch.tensor([float(terms.total) * nb, float(terms.man) * nb, nb], dtype=torch.float64)
            metrics.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"],
                           pred.valid, covariances=pred.covariances(), lateral_logits=pred.lateral_logits,
                           longitudinal_logits=pred.longitudinal_logits,
                           intention=batch[config.loss.intention_target], current=batch["history"][:, :, -1, :2])
    if dist.is_initialized():
        dist.all_reduce(sums)
    out = metrics.compute()
    out["loss"] = float(sums[0] / sums[2].clamp(min=1))
    return out


def train(config: ExperimentConfig, out_dir: str | Path, *, resume: bool = False, progress: bool = True,
          datasets: dict[str, Dataset[Any]] | None = None, checkpoint_every: int = 0) -> TrainResult:
    """Train per ``config`` into ``out_dir``; under ``torchrun`` (WORLD_SIZE > 1) with DDP.
    ``checkpoint_every`` > 0: also checkpoint every that many optimiser steps (one process only)."""
    out = Path(out_dir)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if checkpoint_every < 0:
        raise ValueError(f"checkpoint_every must be >= 0, got {checkpoint_every}")
    if checkpoint_every and world > 1:
        raise ValueError("checkpoint_every (mid-epoch checkpoints) needs a single process; under torchrun "
                         "checkpoints are written per epoch")
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    tc = config.train
    if tc.num_threads:
        torch.set_num_threads(tc.num_threads)
    device = _device(config, local_rank)
    own_group = False
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
        own_group = True
    if device.type == "cuda":
        torch.cuda.set_device(device)
    if tc.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False
    try:
        return _train(config, out, resume=resume, progress=progress and rank == 0, datasets=datasets,
                      world=world, rank=rank, device=device, checkpoint_every=checkpoint_every)
    finally:
        if own_group:
            dist.destroy_process_group()


def _random_states() -> dict[str, Any]:
    """Every random stream a training step draws from (JSON-safe), for mid-epoch checkpoints."""
    np_state: Any = np.random.get_state()
    states: dict[str, Any] = {
        "torch": torch.get_rng_state().tolist(),
        "numpy": [np_state[0], np_state[1].tolist(), *np_state[2:]],
        "python": [random.getstate()[0], list(random.getstate()[1]), random.getstate()[2]],
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        states["cuda"] = [s.tolist() for s in torch.cuda.get_rng_state_all()]
    return states


def _restore_random_states(states: dict[str, Any]) -> None:
    torch.set_rng_state(torch.tensor(states["torch"], dtype=torch.uint8))
    name, keys, pos, has_gauss, cached_gaussian = states["numpy"]
    np.random.set_state((str(name), np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss),
                         float(cached_gaussian)))
    version, internal, gauss = states["python"]
    random.setstate((version, tuple(internal), gauss))
    if "cuda" in states:
        torch.cuda.set_rng_state_all([torch.tensor(s, dtype=torch.uint8) for s in states["cuda"]])


# what a resumable checkpoint's training state holds (written at every epoch end and mid-epoch)
_RESUME_KEYS = ("epoch", "best", "best_epoch", "history", "scheduler", "param_groups")


def _resume_position(config: ExperimentConfig, last_path: Path, model: nn.Module, optimizer: torch.optim.Optimizer,
                     scheduler: Any, *, resume: bool, rank: int, world: int = 1
                     ) -> tuple[int, float, int, list[dict[str, Any]], dict[str, Any] | None]:
    """Where training starts: (first epoch, best metric, its epoch, history, mid-epoch position), with
    the model, optimizer and scheduler restored from ``last_path`` when resuming."""
    start_epoch, best, best_epoch, history = 1, math.inf, 0, []
    partial: dict[str, Any] | None = None  # a mid-epoch checkpoint's position: step, sums, random states
    if resume:
        if not last_path.is_file():
            raise CheckpointError(f"--resume: no checkpoint to resume from at {last_path}")
        ckpt = load_checkpoint(last_path)
        # a best / calibrated copy holds weights only: resuming from one failed with "error: 'param_groups'"
        lacking = [k for k in _RESUME_KEYS if k not in ckpt.state] + ([] if ckpt.optim_tensors else ["optim.*"])
        if lacking:
            raise CheckpointError(f"--resume: {last_path} holds no training state to resume ({', '.join(lacking)} "
                                  "missing): it is not a checkpoint the trainer wrote as last.safetensors")
        # The one field that may change on resume is train.epochs, upwards: the seeds are reset every
        # epoch and the schedule does not depend on the total, so training E epochs, then resuming with
        # E' > E, ends bit-identical to training E' epochs in one go (extending a finished run).
        saved, wanted = ckpt.config.to_dict(), config.to_dict()
        saved_epochs = saved["train"].pop("epochs")
        wanted["train"].pop("epochs")
        if saved != wanted:
            changed = [f"{section}.{key}" for section in sorted(set(saved) | set(wanted))
                       for key in sorted(set(saved.get(section, {})) | set(wanted.get(section, {})))
                       if saved.get(section, {}).get(key) != wanted.get(section, {}).get(key)]
            raise CheckpointError(f"--resume: {last_path} was trained with a different config ({', '.join(changed)} "
                                  "differ); use the same config, only train.epochs may grow (or a new --out folder)")
        # the per-process batches and the shuffle depend on the process count: a torchrun run resumed in
        # one process (or the reverse) went on silently as another run
        saved_world = int(ckpt.state.get("world_size", 1))
        if saved_world != world:
            raise CheckpointError(f"--resume: {last_path} was trained by {saved_world} process(es) and this run "
                                  f"has {world} (WORLD_SIZE); resume with the same number of processes")
        if config.train.epochs < int(ckpt.state["epoch"]):
            raise CheckpointError(f"--resume: {last_path} already ran {ckpt.state['epoch']} epochs, more than "
                                  f"train.epochs = {config.train.epochs} (it was {saved_epochs})")
        load_model_weights(model, ckpt)
        optimizer.load_state_dict(optimizer_state_from_tensors(ckpt.optim_tensors, ckpt.state["param_groups"]))
        scheduler.load_state_dict(ckpt.state["scheduler"])
        start_epoch = int(ckpt.state["epoch"]) + 1
        best, best_epoch = float(ckpt.state["best"]), int(ckpt.state["best_epoch"])
        history = list(ckpt.state["history"])
        partial = ckpt.state.get("partial_epoch")
    elif rank == 0:
        # best.safetensors alone (a kept model whose last.safetensors was removed) was overwritten by an
        # unrelated run before session 32
        held = [name for name in ("last.safetensors", "best.safetensors") if (last_path.parent / name).exists()]
        if held:
            raise FileExistsError(f"{last_path.parent} already holds a run ({', '.join(held)}); pass --resume to "
                                  "continue it or choose another --out")

    return start_epoch, best, best_epoch, history, partial


class _RankShard(Sampler[int]):
    """The indices ``rank, rank + world, ...`` of a dataset of ``size`` items: the processes' shards
    together hold every item exactly once (unequal shards where ``size`` is not a multiple of ``world``)."""

    def __init__(self, size: int, *, world: int, rank: int) -> None:
        self.indices = range(rank, size, world)

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def _loaders(train_set: Dataset[Any], val_set: Dataset[Any], tc: Any, *, world: int, rank: int
             ) -> tuple[DataLoader[Any], DataLoader[Any], DistributedSampler[Any] | None, torch.Generator]:
    """The train and validation loaders (distributed samplers when world > 1), the train sampler and the
    generator that reseeds the train order every epoch."""
    train_sampler: DistributedSampler[Any] | None = None
    val_sampler: _RankShard | None = None
    if world > 1:
        train_sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, shuffle=True, seed=tc.seed,
                                           drop_last=False)
        # every validation scene once: DistributedSampler pads the split to a multiple of the process
        # count with repeated scenes, which the validation metrics and the best epoch counted twice
        val_sampler = _RankShard(len(val_set), world=world, rank=rank)  # type: ignore[arg-type]
    loader_gen = torch.Generator()
    train_loader = DataLoader(train_set, batch_size=tc.batch_size, shuffle=train_sampler is None,
                              sampler=train_sampler, collate_fn=collate_scenes, num_workers=tc.num_workers,
                              generator=loader_gen, drop_last=False)
    val_loader = DataLoader(val_set, batch_size=tc.batch_size, shuffle=False, sampler=val_sampler,
                            collate_fn=collate_scenes, num_workers=tc.num_workers)
    return train_loader, val_loader, train_sampler, loader_gen


def _train(config: ExperimentConfig, out: Path, *, resume: bool, progress: bool,
           datasets: dict[str, Dataset[Any]] | None, world: int, rank: int,
           device: torch.device, checkpoint_every: int = 0) -> TrainResult:
    tc = config.train
    if config.loss.use_risk and config.model.future_steps < 2:  # the risk twin derives headings from steps
        raise ValueError(f"loss.use_risk needs model.future_steps >= 2 (the risk stage derives headings and "
                         f"speeds from consecutive steps), got {config.model.future_steps}")
    if stage_of(tc.epochs, config) == 2:
        try:
            import irpred.torch_risk  # noqa: F401
        except ImportError as exc:
            raise RuntimeError("stage 2 needs the torch risk twin irpred.torch_risk, which is not "
                               "importable; set loss.use_risk: false or train fewer epochs") from exc
    data = datasets or build_datasets(config, progress=progress)
    train_set, val_set = data["train"], data["val"]
    # an empty train split was a bare IndexError; an empty validation split trained every epoch with
    # NaN metrics and silently wrote no best.safetensors (session 32)
    for name, split in (("train", train_set), ("validation", val_set)):
        if len(split) == 0:  # type: ignore[arg-type]
            raise ValueError(f"the {name} split holds no scenes (the best checkpoint is chosen on the "
                             "validation split); use a larger cache or other split shares")
    _check_data(train_set[0], config, "train")
    _check_select_metric(config)

    seed_everything(tc.seed)
    model = build_model(config.model).to(device)
    if not is_trainable(model):
        raise ValueError(f"model.arch {config.model.arch!r} has nothing to train (a physics baseline); "
                         "evaluate it directly (irpred report / irpred.evaluation)")
    auxiliary_loss = getattr(model, "auxiliary_loss", None)  # e.g. the GAN's adversarial terms
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=max(tc.lr_step_epochs, 1),
                                                gamma=tc.lr_gamma if tc.lr_step_epochs else 1.0)
    last_path = out / "last.safetensors"
    start_epoch, best, best_epoch, history, partial = _resume_position(
        config, last_path, model, optimizer, scheduler, resume=resume, rank=rank, world=world)

    net: nn.Module = model
    if world > 1:
        # a model with an auxiliary loss (the GAN's discriminator) uses parameters outside forward, which
        # DDP's unused-parameter search cannot follow; a static graph (the same every step) can
        static = auxiliary_loss is not None
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None,
            find_unused_parameters=not static, static_graph=static)
    train_loader, val_loader, train_sampler, loader_gen = _loaders(train_set, val_set, tc, world=world, rank=rank)
    writer = _tensorboard(out) if rank == 0 else None
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        cfg_text = config.to_json()
        atomic_write(out / "config.json", lambda fh: fh.write(cfg_text.encode()))
    t_start = time.perf_counter()
    epochs_run = 0
    for epoch in range(start_epoch, tc.epochs + 1):
        stage = stage_of(epoch, config)
        seed_everything(tc.seed + 1000 * epoch + rank)
        loader_gen.manual_seed(tc.seed + epoch)
        if train_sampler is not None:
            train_sampler.set_epoch(epoch)
        net.train()
        t0 = time.perf_counter()
        keys = LOSS_KEYS
        sums = torch.zeros(len(keys) + 1, dtype=torch.float64)
        skip = 0
        if partial is not None and int(partial["epoch"]) == epoch:  # resume inside this epoch
            skip = int(partial["step"])
            sums = torch.tensor(partial["sums"], dtype=torch.float64)
            t0 -= float(partial["seconds"])
        bar = tqdm(train_loader, desc=f"epoch {epoch}/{tc.epochs} (stage {stage})", disable=not progress,
                   leave=False)
        for step, batch in enumerate(bar):
            if step < skip:  # drawn in the same order as before the interruption, not trained on again
                continue
            if step == skip and partial is not None:
                _restore_random_states(partial["random"])
                partial = None
            batch = _to(batch, device)
            pred: Prediction = net(batch)
            terms = compute_loss(pred, batch, config.loss, stage=stage, dt=config.model.dt, epoch=epoch)
            if auxiliary_loss is not None:
                terms.total = terms.total + auxiliary_loss(pred, batch)
            if not torch.isfinite(terms.total):
                raise FloatingPointError(f"epoch {epoch}: non-finite loss {terms.scalars()}")
            optimizer.zero_grad(set_to_none=True)
            terms.total.backward()
            if tc.grad_clip_norm > 0:
                nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip_norm)
            optimizer.step()
            nb = batch["history"].shape[0]
            vals = terms.scalars()
            sums += torch.tensor([vals[k] * nb for k in keys] + [nb], dtype=torch.float64)
            bar.set_postfix(loss=f"{vals['total']:.3f}")
            if checkpoint_every and (step + 1) % checkpoint_every == 0 and step + 1 < len(train_loader):
                opt_tensors, groups = optimizer_state_to_tensors(optimizer.state_dict())
                state = {"epoch": epoch - 1, "best": best, "best_epoch": best_epoch, "history": history,
                         "scheduler": scheduler.state_dict(), "param_groups": groups, "world_size": world,
                         "partial_epoch": {"epoch": epoch, "step": step + 1, "sums": sums.tolist(),
                                           "seconds": time.perf_counter() - t0, "random": _random_states()}}
                save_checkpoint(last_path, model.state_dict(), config, state=state, optim_tensors=opt_tensors)
        lr = optimizer.param_groups[0]["lr"]
        scheduler.step()
        if world > 1:
            dist.all_reduce(sums)
        train_seconds = time.perf_counter() - t0
        # the bare module: under DDP each forward of the wrapper is a collective (its buffer broadcast),
        # and the processes' validation shards may differ in length by a batch
        val = evaluate(model, val_loader, config, device, stage=1, progress=progress)
        if tc.select_metric not in val:
            raise ValueError(f"train.select_metric {tc.select_metric!r} is not a validation metric; "
                             f"known: {sorted(val)}")
        row: dict[str, Any] = {"epoch": epoch, "stage": stage, "lr": lr}
        row.update({f"train_{k}": float(sums[i] / sums[-1].clamp(min=1)) for i, k in enumerate(keys)})
        row.update({f"val_{k}": v for k, v in val.items()})
        row["train_samples_per_s"] = float(sums[-1]) / max(train_seconds, 1e-9)
        row["epoch_seconds"] = time.perf_counter() - t0
        history.append(row)
        score = val[tc.select_metric]
        improved = score < best
        if improved:
            best, best_epoch = score, epoch
        if rank == 0:
            opt_tensors, groups = optimizer_state_to_tensors(optimizer.state_dict())
            state = {"epoch": epoch, "best": best, "best_epoch": best_epoch, "history": history,
                     "scheduler": scheduler.state_dict(), "param_groups": groups, "world_size": world}
            if improved:
                save_checkpoint(out / "best.safetensors", model.state_dict(), config,
                                state={"epoch": epoch, "metrics": val, "select_metric": tc.select_metric})
            save_checkpoint(last_path, model.state_dict(), config, state=state, optim_tensors=opt_tensors)
            _write_csv(out / "metrics.csv", history)
            if writer is not None:
                for k, v in row.items():
                    if isinstance(v, (int, float)) and k != "epoch":
                        writer.add_scalar(k, v, epoch)
                writer.flush()
            if progress:
                # to stderr with the bars: stdout carries `irpred train`'s summary JSON (session 39)
                tqdm.write(f"epoch {epoch}: train loss {row['train_total']:.4f}, val {tc.select_metric} "
                           f"{score:.4f}{' (best)' if improved else ''}, {row['epoch_seconds']:.1f} s", file=sys.stderr)
        if world > 1:
            dist.barrier()
        epochs_run += 1
    if writer is not None:
        writer.close()
    return TrainResult(out, epochs_run, best, best_epoch, history, time.perf_counter() - t_start)


def evaluate_checkpoint(path: str | Path, *, split: str | Sequence[str] = "test",
                        config: ExperimentConfig | None = None, progress: bool = True) -> dict[str, dict[str, float]]:
    """Metrics of a checkpoint and of the constant-velocity baseline on one split of the data named
    in ``config`` (default: the checkpoint's own config), or on several pooled (``split`` a sequence of
    split names, each holding scenes): the figures of their scenes together, not a mean of per-split
    figures (a median or a recall is no weighted mean of the splits', session 38)."""
    from irpred.training.metrics import constant_velocity

    splits = (split,) if isinstance(split, str) else tuple(split)
    if not splits or len(set(splits)) != len(splits) or not all(isinstance(s, str) for s in splits):
        raise ValueError(f"evaluate_checkpoint: split must be a split name or a sequence of distinct ones, "
                         f"got {split!r}")
    ckpt = load_checkpoint(path)
    # the data, loader and batch settings from ``config``; the model (and so the clock the cache must be
    # on) is always the checkpoint's: a config with another model section checked the cache against that
    # one (session 38: a matching cache refused, a mismatching one accepted)
    cfg = replace(config or ckpt.config, model=ckpt.config.model)
    model = build_model(ckpt.config.model)
    load_model_weights(model, ckpt)
    model.eval()
    parts = build_datasets(cfg, splits=splits, progress=progress)
    ds: Dataset[Any] = parts[splits[0]] if len(splits) == 1 else ConcatDataset([parts[s] for s in splits])
    loader = DataLoader(ds, batch_size=cfg.train.batch_size, shuffle=False, collate_fn=collate_scenes)
    dt = ckpt.config.model.dt
    horizons = horizons_within(ckpt.config.model.future_steps, dt)
    ours, cv = TrajectoryMetrics(dt=dt, horizons_s=horizons), TrajectoryMetrics(dt=dt, horizons_s=horizons)
    with torch.no_grad():
        for batch in tqdm(loader, desc=f"evaluate {'+'.join(splits)}", disable=not progress):
            pred: Prediction = model(batch)
            ours.update(pred.means(), pred.mode_probs(), batch["future"], batch["future_mask"], pred.valid,
                        covariances=pred.covariances(), lateral_logits=pred.lateral_logits,
                        longitudinal_logits=pred.longitudinal_logits,
                        intention=batch[ckpt.config.loss.intention_target], current=batch["history"][:, :, -1, :2],
                        boxes=current_boxes(batch["history"]))
            base = constant_velocity(batch["history"], batch["history_mask"], ckpt.config.model.future_steps, dt)
            cv.update(base, torch.ones(base.shape[0], 1), batch["future"], batch["future_mask"], pred.valid,
                      current=batch["history"][:, :, -1, :2], boxes=current_boxes(batch["history"]))
    return {"irpred": ours.compute(), "constant_velocity": cv.compute(),
            "samples": {"count": float(len(ds))}}  # type: ignore[arg-type]


def _tensorboard(out: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except (ImportError, ModuleNotFoundError):
        return None
    return SummaryWriter(log_dir=str(out / "tensorboard"))


def summary_json(result: TrainResult) -> str:
    return json.dumps({"out_dir": str(result.out_dir), "epochs_run": result.epochs_run,
                       "best_metric": result.best_metric, "best_epoch": result.best_epoch,
                       "seconds": round(result.seconds, 2)}, indent=2)
