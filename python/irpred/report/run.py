"""``irpred report``: train what is missing, evaluate every model on the same scenes, write the tables.

Layout of the output folder (every step resumable: a finished model or evaluation is kept):

- ``models/NAME/``: each trained row's run folder (``best.safetensors`` is the one evaluated: the
  epoch with the best val ADE@5s; ``last.safetensors`` resumes an interrupted run);
- ``records/NAME/SET__ENV.npz``: per-agent evaluation records of each model on each environment's
  test split (``SET`` = ``benchmark`` or ``heldout``), reused while they are newer than the model;
- ``tables.md``, ``results.json``: Tables I-III and the extra metrics with bootstrap CIs; ``tables.csv``:
  the same tables' cells, one row each (:data:`irpred.evaluation.tables.CSV_FIELDS` after ``set``);
- ``plots/``: ADE vs horizon per subset, calibration curves, intention confusion matrices, example scenes.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from irpred.model.config import ExperimentConfig, load_config
from irpred.report.rows import ABLATIONS, BASELINES, ROWS, Budget, Row, row_config
from irpred.report.training import RowRun, train_rows
from irpred.training.checkpoint import atomic_write

__all__ = ["EXAMPLE_MODELS", "ReportResult", "discover_environments", "run_report"]

# the models drawn on the example page (all 14 on one scene would hide each other)
EXAMPLE_MODELS: tuple[str, ...] = ("reference", "irpred", "dipp", "s-lstm", "cv")


@dataclasses.dataclass
class ReportResult:
    out_dir: Path
    tables: Path
    results: Path
    plots: list[Path]
    train_seconds: dict[str, float]


def discover_environments(path: Path, option: str = "--data") -> list[Path]:
    """The scene caches under ``path``: ``path`` itself when it is one (has ``index.json``), else its
    sub-folders that are (a benchmark folder: one cache per environment), sorted by name. Errors name
    ``option``, the command-line option that gave ``path``."""
    path = Path(path)
    if (path / "index.json").is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"{option} {path}: no such folder")
    caches = sorted(p for p in path.iterdir() if (p / "index.json").is_file())
    if not caches:
        raise ValueError(f"{option} {path}: neither a scene cache (index.json) nor a folder of caches")
    return caches


def _checkpoint_path(row: Row, model_dir: Path) -> Path:
    """The checkpoint a trained or reference row is evaluated from (its best epoch; the shipped file)."""
    from irpred.predictor import reference_checkpoint_path

    return reference_checkpoint_path() if row.kind == "reference" else model_dir / "best.safetensors"


def _load_model(row: Row, model_dir: Path, config: ExperimentConfig) -> nn.Module:
    from irpred.baselines import build_model
    from irpred.training.checkpoint import load_checkpoint, load_model_weights

    if row.kind == "physics":
        return build_model(config.model).eval()
    ckpt = load_checkpoint(_checkpoint_path(row, model_dir))
    model = build_model(ckpt.config.model)
    load_model_weights(model, ckpt)
    return model.eval()


def _model_stamp(row: Row, model_dir: Path) -> float:
    """Modification time of what a row's records were computed from (0 for physics rows): the weights
    file itself, not the reference's folder (replacing the files in it leaves the folder's time)."""
    from irpred.training.checkpoint import resolve_checkpoint

    if row.kind == "physics":
        return 0.0
    return resolve_checkpoint(_checkpoint_path(row, model_dir)).stat().st_mtime


def _check_horizons(base: ExperimentConfig) -> None:
    """The report's tables are the paper's, at 1-5 s: a base config whose future is shorter trained
    every row and then failed in the evaluation (session 32); refused before any work."""
    from irpred.evaluation.horizons import DEFAULT_HORIZONS_S, horizon_steps

    need = horizon_steps(DEFAULT_HORIZONS_S[-1], base.model.dt)
    if base.model.future_steps < need:
        raise ValueError(f"--config: the report evaluates at {', '.join(f'{h:g}' for h in DEFAULT_HORIZONS_S)} s "
                         f"(the paper's tables), so model.future_steps must be >= {need} at dt "
                         f"{base.model.dt:g} s, got {base.model.future_steps}")


def _write_bytes(text: str, fh: Any) -> None:
    fh.write(text.encode())


def _key_path(records: Path) -> Path:
    return records.with_name(records.name + ".json")


def _records_key(cache: Path, split: str | None, cap: int, model_stamp: float, *, dt: float,
                 intention_key: str) -> dict[str, Any]:
    """What a row's saved records were computed from: a rerun into the same --out with another
    --test-samples, another cache of the same folder name or a retrained model reused the old records,
    checked against the model's file time only, before session 32."""
    index = Path(cache) / "index.json"
    return {"cache": str(Path(cache).resolve()), "cache_index_mtime_ns": index.stat().st_mtime_ns,
            "split": split, "test_samples": cap, "model_stamp": model_stamp, "dt": dt,
            "intention_key": intention_key}


def _saved_records(path: Path, key: dict[str, Any]) -> Any:
    """The records at ``path`` if they were computed from ``key``, else None (evaluated again)."""
    from irpred.evaluation import EvaluationRecords

    try:
        if not path.is_file() or json.loads(_key_path(path).read_text()) != key:
            return None
        return EvaluationRecords.load(path)
    except (OSError, ValueError):  # no key (an older report), or another version of the records
        return None


def _test_scenes(cache: Path, split: str | None, cap: int) -> list[Any]:
    """Up to ``cap`` (0: all) evenly spaced scenes of ``split`` of ``cache`` (None: every split)."""
    from irpred.data.dataset import SceneDataset

    ds = SceneDataset(cache, split=split)
    count = len(ds) if not cap else min(cap, len(ds))
    if not count:  # a report of empty tables (exit 0) or a failure after half its files were written
        raise ValueError(f"--data {cache}: the {split or 'whole'} split holds no scenes to evaluate on")
    picks = np.unique(np.linspace(0, len(ds) - 1, count).round().astype(np.int64))
    return [ds[int(i)] for i in picks]


def _evaluate(model: nn.Module, scenes: list[Any], env: str, *, batch_size: int, intention_key: str,
              dt: float) -> Any:
    from irpred.evaluation import EvaluationRecords
    from irpred.scene import collate_scenes

    records = EvaluationRecords(dt=dt, intention_key=intention_key)
    loader: DataLoader[Any] = DataLoader(scenes, batch_size=batch_size, shuffle=False,  # type: ignore[arg-type]
                                         collate_fn=collate_scenes)
    with torch.inference_mode():
        for batch in loader:
            records.update(model(batch), batch, env=env)
    return records


def run_report(data: Path, out: Path, *, models: Sequence[str] | None = None, budget: Budget | None = None,
               base_config: ExperimentConfig | None = None, heldout: Path | None = None, jobs: int = 1,
               bootstrap: int = 1000, examples: int = 6, progress: bool = True) -> ReportResult:
    """Train the missing rows of ``models`` on the benchmark at ``data``, evaluate every row on each
    environment's test split (and on every scene of ``heldout``: episodes of another seed, none
    trained on), write the report."""
    from irpred.evaluation import EvaluationRecords, plots, tables

    budget = budget or Budget()
    if models is not None and not list(models):  # "--models ," was the empty list, which meant every row
        raise ValueError("--models: names no model")
    names = list(models or ROWS)
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ValueError(f"--models: unknown {', '.join(unknown)}; known: {', '.join(ROWS)}")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:  # "cv,cv" pooled the row's records twice: every n doubled, every interval narrower
        raise ValueError(f"--models: {', '.join(twice)} named more than once")
    envs = discover_environments(data)
    sets: dict[str, list[Path]] = {"benchmark": envs}
    if heldout is not None:  # before the training (a missing one failed after it, naming --data, session 37)
        sets["heldout"] = discover_environments(heldout, "--heldout")
    data_path = ",".join(str(p) for p in envs)
    base = base_config or load_config("reference")
    _check_horizons(base)
    out = Path(out)
    from irpred._argtypes import check_output_folder

    check_output_folder(out, "--out")  # a parent that is a file: "[Errno 20] Not a directory" before session 37
    out.mkdir(parents=True, exist_ok=True)
    configs = {n: row_config(ROWS[n], base, data_path, budget) for n in names}
    runs = [RowRun(n, configs[n], out / "models" / n) for n in names if ROWS[n].kind == "trained"]
    train_seconds = train_rows(runs, jobs=jobs, progress=progress)

    records: dict[str, dict[str, Any]] = {s: {} for s in sets}  # set -> model -> all envs pooled
    per_env: dict[str, dict[str, dict[str, Any]]] = {s: {} for s in sets}  # set -> env -> model
    intention_key = base.loss.intention_target
    dt = base.model.dt
    for set_name, caches in sets.items():
        for cache in caches:
            env = cache.name
            scenes: list[Any] | None = None
            for name in tqdm(names, desc=f"evaluate {set_name}/{env}", disable=not progress, leave=False):
                row = ROWS[name]
                path = out / "records" / name / f"{set_name}__{env}.npz"
                # held-out episodes were never trained on: all their splits count
                split = base.data.test_split if set_name == "benchmark" else None
                key = _records_key(cache, split, budget.test_samples, _model_stamp(row, out / "models" / name),
                                   dt=dt, intention_key=intention_key)
                rec = _saved_records(path, key)
                if rec is None:
                    if scenes is None:
                        scenes = _test_scenes(cache, split, budget.test_samples)
                    model = _load_model(row, out / "models" / name, configs[name])
                    rec = _evaluate(model, scenes, env, batch_size=base.train.batch_size,
                                    intention_key=intention_key, dt=dt)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    rec.save(path)
                    atomic_write(_key_path(path), functools.partial(_write_bytes, json.dumps(key, sort_keys=True)))
                per_env[set_name].setdefault(env, {})[name] = rec
                pooled = records[set_name].setdefault(name, EvaluationRecords(dt=dt, intention_key=intention_key))
                pooled.merge(rec)
    results = {s: {n: r.compute(bootstrap=bootstrap, seed=budget.seed) for n, r in recs.items()}
               for s, recs in records.items()}
    labels = {n: ROWS[n].label for n in names}
    baselines = [n for n in BASELINES if n in names]
    ours = "irpred" if "irpred" in names else names[0]
    ablations = {k: v for k, v in ABLATIONS.items() if v in names}
    others = [n for n in names if n not in baselines and n != ours and n not in ablations.values()]
    text = [f"# irpred report: {data}\n",
            "Every trained row has the same budget (below); the shipped reference (`reference`) was trained "
            "on its own, larger budget (configs/reference.yaml). Subsets left / straight / right follow "
            f"each agent's `{intention_key}` label. Generated by `irpred report` on "
            f"{time.strftime('%Y-%m-%d')}; CIs are {bootstrap}-resample bootstrap 95 % intervals over scenes.\n"]
    for set_name in sets:
        comparisons = tables.report_comparisons(records[set_name], results[set_name], baselines=baselines,
                                                ours=ours, ablations=ablations, bootstrap=bootstrap,
                                                seed=budget.seed)
        which = "test split" if set_name == "benchmark" else "every split: episodes of another seed"
        text.append(f"\n## {set_name}: {', '.join(p.name for p in sets[set_name])} ({which})\n")
        text.append(tables.tables_markdown(results[set_name], labels=labels, baselines=baselines, ours=ours,
                                           ablations=ablations, budget=budget.describe(), others=others))
        text.append("\nAgainst the paper's targets:\n")
        text.extend(tables.margin_lines(results[set_name], comparisons, labels=labels, baselines=baselines,
                                        ours=ours, ablations=ablations))
        if "reference" in names and ours != "reference":  # the shipped model, on its own (larger) budget
            ref = tables.report_comparisons(records[set_name], results[set_name], baselines=baselines,
                                            ours="reference", ablations={}, bootstrap=bootstrap, seed=budget.seed)
            text.extend(tables.margin_lines(results[set_name], ref, labels=labels, baselines=baselines,
                                            ours="reference", ablations={}))
    training = _training_rows(names, out, configs)
    text.append(_training_table(training, labels))
    text.append(_per_environment(per_env, names, labels, baselines, ours, ablations, bootstrap, budget.seed))
    payload = {"data": str(data), "heldout": None if heldout is None else str(heldout),
               "budget": dataclasses.asdict(budget), "models": {n: dataclasses.asdict(ROWS[n]) for n in names},
               "train_seconds": train_seconds, "training": training,
               "results": {s: tables.results_json(r) for s, r in results.items()}}
    plot_dir = out / "plots"
    written = [plots.plot_ade_vs_horizon(results["benchmark"], plot_dir / "ade_vs_horizon.png", labels=labels),
               plots.plot_calibration(records["benchmark"], plot_dir / "calibration.png", labels=labels)]
    with_heads = {n: r for n, r in records["benchmark"].items() if r.has_lat_head}
    if with_heads:
        written.append(plots.plot_confusion(with_heads, plot_dir / "confusion.png", labels=labels))
    if examples:
        written.append(_examples_page(envs, names, configs, out, base, examples, labels, plot_dir / "examples.png"))
    # the tables and results last, each replaced whole: a report that failed on its plots left
    # complete-looking tables.md and results.json behind (session 32)
    tables_path, results_path = out / "tables.md", out / "results.json"
    tables_text = "\n".join(text)
    results_text = json.dumps(_rounded(payload), separators=(",", ":")) + "\n"
    # the spec's CSV of the tables (absent before session 38): every cell at full precision
    csv_text = tables.tables_csv(results, labels=labels, baselines=baselines, ours=ours, ablations=ablations,
                                 others=others)
    atomic_write(out / "tables.csv", lambda fh: fh.write(csv_text.encode()))
    atomic_write(tables_path, lambda fh: fh.write(tables_text.encode()))
    atomic_write(results_path, lambda fh: fh.write(results_text.encode()))
    return ReportResult(out, tables_path, results_path, written, train_seconds)


def _rounded(value: Any, digits: int = 6) -> Any:
    """``value`` with every float rounded to ``digits`` significant digits (results.json stays small)."""
    if isinstance(value, float):
        return float(f"{value:.{digits}g}") if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _rounded(v, digits) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, digits) for v in value]
    return value


def _training_rows(names: list[str], out: Path, configs: dict[str, ExperimentConfig]) -> dict[str, dict[str, Any]]:
    """Per row: parameters, and for trained rows the epochs run, their summed seconds (from the run's
    metrics.csv, whichever process trained it) and the epoch selected on validation."""
    import csv

    rows: dict[str, dict[str, Any]] = {}
    for name in names:
        row = ROWS[name]
        model = _load_model(row, out / "models" / name, configs[name])
        info: dict[str, Any] = {"kind": row.kind, "arch": row.arch,
                                "parameters": sum(p.numel() for p in model.parameters())}
        log = out / "models" / name / "metrics.csv"
        if row.kind == "trained" and log.is_file():
            epochs = list(csv.DictReader(log.open()))
            info["epochs"] = len(epochs)
            info["train_seconds"] = round(sum(float(e["epoch_seconds"]) for e in epochs), 1)
            # the epoch the trainer kept: train.select_metric's minimum (val_ade_5s whatever the metric,
            # before session 32); the trainer keeps the first of equal values, as min() does
            metric = configs[name].train.select_metric
            best = min(epochs, key=lambda e: float(e[f"val_{metric}"]))
            info["best_epoch"] = int(best["epoch"])
            info["select_metric"] = metric
            info["val_select"] = round(float(best[f"val_{metric}"]), 4)
            info["val_ade_5s"] = round(float(best["val_ade_5s"]), 4)
        rows[name] = info
    return rows


def _training_table(training: dict[str, dict[str, Any]], labels: dict[str, str]) -> str:
    lines = ["\n## Training of each row\n",
             "Epoch seconds on the shared 2-core CPU, one thread per row, two rows side by side (the machine "
             "also ran other work, so times are an order, not a benchmark).\n",
             "| Model | arch | parameters | epochs | training [s] | selected epoch (its val ADE@5s [m]; the "
             "selection metric where another) |",
             "|---|---|---:|---:|---:|---|"]
    for name, info in training.items():
        if info["kind"] == "trained":
            chosen = f"{info.get('best_epoch', '–')} ({info.get('val_ade_5s', float('nan')):.3f}"
            if info.get("select_metric", "ade_5s") != "ade_5s":
                chosen += f"; {info['select_metric']} {info['val_select']:.4g}"
            cells = [str(info.get("epochs", "–")), f"{info.get('train_seconds', float('nan')):,.0f}", chosen + ")"]
        else:
            cells = ["–", "–", "shipped checkpoint" if info["kind"] == "reference" else "nothing to train"]
        lines.append(f"| {labels[name]} | {info['arch']} | {info['parameters']:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _per_environment(per_env: dict[str, dict[str, dict[str, Any]]], names: list[str], labels: dict[str, str],
                     baselines: list[str], ours: str, ablations: dict[str, str], bootstrap: int, seed: int) -> str:
    """ADE@5s (normal / accident) of every model in each environment of each set, and the paper's
    targets checked there (the issue asks for them per environment and on another seed's episodes)."""
    from irpred.evaluation import tables

    cells = [(set_name, env) for set_name, envs in per_env.items() for env in envs]
    lines = ["\n## Per environment: ADE@5s [m], normal / accident scenes\n",
             "| Model | " + " | ".join(f"{env} ({set_name})" for set_name, env in cells) + " |",
             "|---|" + "---:|" * len(cells)]
    results = {(s, e): {n: r.compute(subsets=["normal", "accident"], bootstrap=bootstrap, seed=seed)
                        for n, r in per_env[s][e].items()} for s, e in cells}

    def value(res: dict[str, Any], name: str, subset: str) -> str:
        m = res[name].get(subset, {}).get("ade_5s")
        return "n/a" if m is None or not np.isfinite(m.value) else f"{m.value:.2f}"

    for name in names:
        row = [f"{value(results[c], name, 'normal')} / {value(results[c], name, 'accident')}" for c in cells]
        lines.append(f"| {labels[name]} | " + " | ".join(row) + " |")
    for s, e in cells:
        comparisons = tables.report_comparisons(per_env[s][e], results[(s, e)], baselines=baselines, ours=ours,
                                                ablations=ablations, bootstrap=bootstrap, seed=seed)
        lines.append(f"\n{e} ({s}):\n")
        lines.extend(tables.margin_lines(results[(s, e)], comparisons, labels=labels, baselines=baselines, ours=ours,
                                         ablations=ablations))
    return "\n".join(lines) + "\n"


def _examples_page(envs: list[Path], names: list[str], configs: dict[str, ExperimentConfig], out: Path,
                   base: ExperimentConfig, count: int, labels: dict[str, str], path: Path) -> Path:
    """A page of example test scenes (spread over the environments, accidents first) with each model's
    prediction."""
    from irpred.evaluation import plots
    from irpred.scene import collate_scenes

    scenes: list[Any] = []
    per_env = max(1, -(-count // len(envs)))
    for cache in envs:  # per environment: accident and normal scenes in turn, each from another episode
        pool = _test_scenes(cache, base.data.test_split, 200)
        kinds = ([s for s in pool if s.meta.accident], [s for s in pool if not s.meta.accident])
        seen: set[str] = set()
        picked: list[Any] = []
        for turn in range(4 * per_env):
            group = kinds[turn % 2]
            fresh = [s for s in group if s.meta.scenario_id not in seen]
            if fresh and len(picked) < per_env:
                pick = fresh[len(fresh) // 2]
                picked.append(pick)
                seen.add(pick.meta.scenario_id)
        scenes += picked
    scenes = scenes[:count]
    predictions: dict[str, list[Any]] = {}
    for name in [n for n in EXAMPLE_MODELS if n in names] or names[:4]:
        model = _load_model(ROWS[name], out / "models" / name, configs[name])
        with torch.inference_mode():
            predictions[name] = [model(collate_scenes([scene])) for scene in scenes]
    return plots.plot_examples(scenes, predictions, path, labels=labels)


def budget_from(values: dict[str, Any], base: Budget | None = None) -> Budget:
    """A :class:`Budget` from ``base`` with ``values`` (a budget file's keys) applied."""
    known = {f.name for f in dataclasses.fields(Budget)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"budget: unknown key(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return dataclasses.replace(base or Budget(), **values)


