"""Checkpoints: safetensors (never pickle) plus the JSON config, written atomically.

One ``.safetensors`` file holds the model weights (``model.*``), optionally the optimiser state
(``optim.*``), and in its string metadata the format tag, the full experiment config and the training
state (epoch, best metric, scheduler, metrics history) as JSON, and ``weights_sha256``, the SHA-256
of the tensor data, which loading checks (files written before the digest existed load unchecked). A
sidecar ``<name>.json`` repeats the
config and the state for people and tools. Every file is written to a temporary name in the same
folder, flushed, fsynced and renamed, so a crash never leaves a half-written checkpoint under the real
name.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load as st_load
from safetensors.torch import save as st_save

from irpred._atomic import atomic_write
from irpred.model.config import ConfigError, ExperimentConfig

__all__ = ["FORMAT", "Checkpoint", "CheckpointError", "atomic_write", "load_checkpoint",
           "optimizer_state_from_tensors", "optimizer_state_to_tensors", "save_checkpoint"]

FORMAT = "irpred-checkpoint/1"
DIGEST_KEY = "weights_sha256"  # metadata key: SHA-256 of every byte after the safetensors header


def _tensor_data(blob: bytes) -> bytes:
    """The tensor bytes of a safetensors blob (everything after the 8-byte length and the header)."""
    return blob[8 + int.from_bytes(blob[:8], "little"):]


class CheckpointError(ValueError):
    """A checkpoint is missing, truncated, not an irpred checkpoint, or does not fit the model."""


@dataclass
class Checkpoint:
    path: Path
    config: ExperimentConfig
    model_state: dict[str, torch.Tensor]
    optim_tensors: dict[str, torch.Tensor]
    state: dict[str, Any]


def optimizer_state_to_tensors(state: dict[str, Any]) -> tuple[dict[str, torch.Tensor], list[Any]]:
    """Split ``optimizer.state_dict()`` into flat tensors and the JSON-safe param groups."""
    tensors: dict[str, torch.Tensor] = {}
    for idx, per_param in state["state"].items():
        for key, value in per_param.items():
            t = value if isinstance(value, torch.Tensor) else torch.tensor(value)
            tensors[f"optim.{idx}.{key}"] = t.detach().cpu().contiguous()
    return tensors, state["param_groups"]


def optimizer_state_from_tensors(tensors: dict[str, torch.Tensor], groups: list[Any]) -> dict[str, Any]:
    per: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        _, idx, key = name.split(".", 2)
        per.setdefault(int(idx), {})[key] = value
    return {"state": per, "param_groups": groups}


def save_checkpoint(path: str | Path, model_state: dict[str, torch.Tensor], config: ExperimentConfig,
                    *, state: dict[str, Any] | None = None,
                    optim_tensors: dict[str, torch.Tensor] | None = None) -> Path:
    """Write ``path`` (``.safetensors``) and its ``.json`` sidecar atomically."""
    path = Path(path)
    if path.suffix != ".safetensors":
        raise ValueError(f"checkpoint path must end in .safetensors, got {path}")
    tensors = {f"model.{k}": v.detach().cpu().contiguous().clone() for k, v in model_state.items()}
    tensors.update(optim_tensors or {})
    state = dict(state or {})
    meta = {"format": FORMAT, "config": config.to_json(), "state": json.dumps(state, sort_keys=True)}
    # the tensor bytes do not depend on the metadata, so the digest of a first serialisation holds
    # for the final one
    meta[DIGEST_KEY] = hashlib.sha256(_tensor_data(st_save(tensors, metadata=meta))).hexdigest()
    blob = st_save(tensors, metadata=meta)
    atomic_write(path, lambda fh: fh.write(blob))
    sidecar = {"format": FORMAT, "config": config.to_dict(), "state": state}
    text = json.dumps(sidecar, indent=2, sort_keys=True)
    atomic_write(path.with_suffix(".json"), lambda fh: fh.write(text.encode()))
    return path


def resolve_checkpoint(path: str | Path) -> Path:
    """A ``.safetensors`` file, or a folder holding ``best.safetensors`` / ``model.safetensors`` /
    ``last.safetensors`` (first found)."""
    p = Path(path)
    if p.is_dir():
        for name in ("best.safetensors", "model.safetensors", "last.safetensors"):
            if (p / name).is_file():
                return p / name
        raise CheckpointError(f"{p}: folder holds no best/model/last.safetensors checkpoint")
    if not p.is_file():
        raise CheckpointError(f"checkpoint not found: {p}")
    return p


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`; raise :class:`CheckpointError` when the
    file is missing, truncated, corrupt or not an irpred checkpoint. Never unpickles."""
    p = resolve_checkpoint(path)
    data = p.read_bytes()
    if len(data) < 8:
        raise CheckpointError(f"{p}: truncated ({len(data)} bytes): not a safetensors file")
    header_len = int.from_bytes(data[:8], "little")
    if header_len <= 0 or 8 + header_len > len(data):
        raise CheckpointError(f"{p}: truncated or not a safetensors file (header claims {header_len} "
                              f"bytes, file has {len(data)})")
    try:
        header = json.loads(data[8:8 + header_len].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{p}: corrupt safetensors header: {exc}") from None
    # valid JSON of another shape was an AttributeError ("'list' object has no attribute 'get'")
    if not isinstance(header, dict) or not isinstance(header.get("__metadata__", {}), (dict, type(None))):
        raise CheckpointError(f"{p}: corrupt safetensors header: the header and its __metadata__ must be "
                              "JSON objects")
    meta = header.get("__metadata__") or {}
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"{p}: not an irpred checkpoint (metadata format {meta.get('format')!r}, "
                              f"expected {FORMAT!r})")
    try:
        tensors = st_load(data)
    except (SafetensorError, RuntimeError, ValueError) as exc:
        raise CheckpointError(f"{p}: truncated or corrupt tensor data: {exc}") from None
    digest = meta.get(DIGEST_KEY)
    if digest is not None and hashlib.sha256(_tensor_data(data)).hexdigest() != digest:
        raise CheckpointError(f"{p}: the weights do not match the SHA-256 digest saved with them (the file "
                              "changed after it was written); use another copy or retrain")
    try:
        config = ExperimentConfig.from_dict(json.loads(meta["config"]), source=f"{p} (config)")
        state = json.loads(meta.get("state", "{}"))
    except (KeyError, json.JSONDecodeError, ConfigError) as exc:
        raise CheckpointError(f"{p}: bad embedded config or state: {exc}") from None
    model_state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    optim = {k: v for k, v in tensors.items() if k.startswith("optim.")}
    if not model_state:
        raise CheckpointError(f"{p}: holds no model weights")
    for name, tensor in model_state.items():  # else predict() blamed its input ("beyond float32 range?")
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise CheckpointError(f"{p}: weight {name!r} holds NaN or infinite values (a diverged run?)")
    return Checkpoint(p, config, model_state, optim, state)


def load_model_weights(model: torch.nn.Module, ckpt: Checkpoint) -> None:
    """Load weights strictly, turning a shape or key mismatch into a :class:`CheckpointError`."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(ckpt.model_state))
    extra = sorted(set(ckpt.model_state) - set(expected))
    if missing or extra:
        raise CheckpointError(f"{ckpt.path}: weights do not match the model built from its config "
                              f"(missing {missing[:5]}, unexpected {extra[:5]})")
    for k, v in expected.items():
        if tuple(v.shape) != tuple(ckpt.model_state[k].shape):
            raise CheckpointError(f"{ckpt.path}: weight {k} has shape {tuple(ckpt.model_state[k].shape)}, "
                                  f"the model expects {tuple(v.shape)}")
    model.load_state_dict(ckpt.model_state, strict=True)
