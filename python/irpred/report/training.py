"""Training the report's rows: what is missing is trained, what was interrupted is resumed, what is
done is kept (the run folder's ``last.safetensors`` says how many epochs it holds)."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from irpred.model.config import ExperimentConfig

__all__ = ["RowRun", "check_existing", "epochs_done", "train_rows"]


@dataclass(frozen=True)
class RowRun:
    name: str
    config: ExperimentConfig
    out_dir: Path


def epochs_done(out_dir: Path) -> int:
    """Epochs the run at ``out_dir`` has finished (0 when it holds none)."""
    from irpred.training.checkpoint import load_checkpoint

    last = out_dir / "last.safetensors"
    if not last.is_file():
        return 0
    return int(load_checkpoint(last).state.get("epoch", 0))


def check_existing(run: RowRun) -> None:
    """Raise ValueError when ``run.out_dir`` holds a run of another config than ``run.config`` (other than
    fewer epochs, which resuming extends): the report would otherwise describe rows it did not train.

    A finished run (nothing left to train) matches whatever order its environments are listed in
    (``data.path``): the report's own order is alphabetical, a run trained from a config may list them
    in the config's order, and evaluation does not depend on it. A run to resume must match exactly, so
    that the resumed epochs see the same mixture in the same order."""
    from irpred.training.checkpoint import load_checkpoint

    last = run.out_dir / "last.safetensors"
    if not last.is_file():
        return
    saved = load_checkpoint(last)
    have, want = saved.config.to_dict(), run.config.to_dict()
    saved_epochs = int(saved.state.get("epoch", 0))
    have["train"].pop("epochs")
    want["train"].pop("epochs")
    if saved_epochs >= run.config.train.epochs:
        for cfg in (have, want):
            cfg["data"]["path"] = sorted(str(cfg["data"]["path"]).split(","))
    if have != want or saved_epochs > run.config.train.epochs:
        raise ValueError(f"{run.out_dir} holds row {run.name!r} trained with another config or budget "
                         f"({saved_epochs} epochs done); use another --out, or the budget it was trained with")


def _train_one(name: str, config_json: str, out_dir: str, progress: bool = False) -> tuple[str, float]:
    # a worker process: one thread for torch (the rows run side by side on the cores)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import json

    import torch

    from irpred.training.trainer import train

    torch.set_num_threads(1)
    config = ExperimentConfig.from_dict(json.loads(config_json), source=f"report row {name}")
    out = Path(out_dir)
    resume = (out / "last.safetensors").is_file()
    result = train(config, out, resume=resume, progress=progress)
    return name, result.seconds


def train_rows(runs: list[RowRun], *, jobs: int = 1, progress: bool = True) -> dict[str, float]:
    """Train every run not yet at its ``train.epochs``, ``jobs`` at a time in worker processes;
    returns the seconds each trained run took (runs already complete are left out). A failed row
    raises after the others have finished (their folders stay resumable)."""
    for run in runs:
        check_existing(run)
    todo = [r for r in runs if epochs_done(r.out_dir) < r.config.train.epochs]
    seconds: dict[str, float] = {}
    if not todo:
        return seconds
    errors: list[tuple[str, BaseException]] = []
    bar = tqdm(total=len(todo), desc="train rows", unit="model", disable=not progress)
    ctx = mp.get_context("spawn")  # torch and fork do not mix; a clean interpreter per row
    with cf.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx) as pool:
        futures: dict[cf.Future[Any], str] = {
            # one row at a time: its epoch bars too (side by side, their bars would overwrite each other)
            pool.submit(_train_one, r.name, r.config.to_json(), str(r.out_dir), progress and jobs == 1): r.name
            for r in todo}
        for fut in cf.as_completed(futures):
            name = futures[fut]
            try:
                _, secs = fut.result()
                seconds[name] = secs
                bar.set_postfix_str(f"{name} {secs:.0f} s")
            except BaseException as exc:  # noqa: BLE001 - reported after the other rows finish
                errors.append((name, exc))
            bar.update()
    bar.close()
    if errors:
        names = ", ".join(n for n, _ in errors)
        raise RuntimeError(f"training failed for {names}: {errors[0][1]!r}") from errors[0][1]
    return seconds
