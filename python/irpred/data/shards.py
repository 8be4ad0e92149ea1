"""One cache shard on disk: many scenes packed into a NumPy ``.npz`` that loads without pickle.

Agent fields are concatenated along the agent axis with ``agent_offsets``; map fields along the
polyline axis with ``map_offsets``; metadata is a unicode array of JSON strings. Files are written to a
temporary name, synced, then renamed, so a shard on disk is either complete or absent.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from irpred.data.config import SceneConfig
from irpred.scene import AGENT_FIELDS, ARRAY_FIELDS, FUTURE_FEATURES, HISTORY_FEATURES, MAP_FIELDS, Scene, SceneMeta

FORMAT_VERSION = 1


class ShardError(ValueError):
    """A shard file is missing, corrupt or of another format; the message names the file."""


def _empty_shapes(config: SceneConfig) -> dict[str, tuple[int, ...]]:
    h, t, s = config.history_steps, config.future_steps, config.points_per_polyline
    return {"history": (0, h, len(HISTORY_FEATURES)), "history_mask": (0, h), "future": (0, t, len(FUTURE_FEATURES)),
            "future_mask": (0, t), "agent_type": (0,), "agent_mask": (0,), "agent_id": (0,), "intention": (0, 2),
            "intention_rule": (0, 2), "intention_source": (0,), "map_polylines": (0, s, 3), "map_type": (0,),
            "map_mask": (0, s), "origin": (0, 3)}


def encode_scenes(scenes: Sequence[Scene], config: SceneConfig) -> dict[str, np.ndarray]:
    """Pack scenes into flat arrays (see module docstring)."""
    empty = _empty_shapes(config)
    arrays: dict[str, np.ndarray] = {}
    for name, dtype in ARRAY_FIELDS.items():
        parts = [getattr(s, name)[None] if name == "origin" else getattr(s, name) for s in scenes]
        arrays[name] = np.concatenate(parts, axis=0).astype(dtype, copy=False) if parts \
            else np.zeros(empty[name], dtype=dtype)
    arrays["agent_offsets"] = np.concatenate([[0], np.cumsum([s.num_agents for s in scenes])]).astype(np.int64)
    arrays["map_offsets"] = np.concatenate([[0], np.cumsum([s.num_polylines for s in scenes])]).astype(np.int64)
    arrays["meta_json"] = np.array([s.meta.to_json() for s in scenes], dtype=np.str_)
    arrays["format_version"] = np.array(FORMAT_VERSION, dtype=np.int64)
    return arrays


def decode_scenes(arrays: dict[str, np.ndarray], source: str = "<arrays>") -> list[Scene]:
    """The inverse of :func:`encode_scenes`."""
    missing = sorted((set(ARRAY_FIELDS) | {"agent_offsets", "map_offsets", "meta_json", "format_version"})
                     - set(arrays))
    if missing:
        raise ShardError(f"{source}: shard lacks arrays {missing}")
    if int(arrays["format_version"]) != FORMAT_VERSION:
        raise ShardError(f"{source}: shard format {int(arrays['format_version'])}, this code reads {FORMAT_VERSION}")
    a_off, m_off = arrays["agent_offsets"], arrays["map_offsets"]
    scenes = []
    for i, meta in enumerate(arrays["meta_json"]):
        fields: dict[str, Any] = {}
        for name in ARRAY_FIELDS:
            if name in AGENT_FIELDS:
                fields[name] = arrays[name][a_off[i]:a_off[i + 1]]
            elif name in MAP_FIELDS:
                fields[name] = arrays[name][m_off[i]:m_off[i + 1]]
            else:
                fields[name] = arrays[name][i]
        scenes.append(Scene(meta=SceneMeta.from_json(str(meta)), **fields))
    return scenes


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_shard(npz_path: Path, scenes: Sequence[Scene], config: SceneConfig, info: dict[str, Any]) -> dict[str, Any]:
    """Write the shard and then its JSON record (the record's presence marks the shard as done)."""
    arrays = encode_scenes(scenes, config)
    _atomic_write(npz_path, lambda handle: np.savez_compressed(handle, **arrays))  # type: ignore[arg-type]
    record = {
        **info,
        "file": npz_path.name,
        "bytes": npz_path.stat().st_size,
        "sha256": sha256_file(npz_path),
        "num_samples": len(scenes),
        "splits": [s.meta.split for s in scenes],
        "accident": [bool(s.meta.accident) for s in scenes],
    }
    text = json.dumps(record, indent=1, sort_keys=True).encode()
    _atomic_write(record_path(npz_path), lambda handle: handle.write(text))
    return record


def record_path(npz_path: Path) -> Path:
    return npz_path.with_suffix(".json")


def read_record(npz_path: Path, verify: bool = True) -> dict[str, Any] | None:
    """The shard's record if the shard is complete and intact, else None."""
    rec_path = record_path(npz_path)
    if not rec_path.exists() or not npz_path.exists():
        return None
    try:
        record = json.loads(rec_path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(record, dict) or record.get("bytes") != npz_path.stat().st_size:
        return None
    if verify and record.get("sha256") != sha256_file(npz_path):
        return None
    return record


def load_shard(npz_path: Path, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The shard's arrays (all or ``keys``), loaded without pickle."""
    try:
        with np.load(npz_path, allow_pickle=False) as data:
            return {k: data[k] for k in (keys if keys is not None else data.files)}
    # zlib.error: a damaged deflate stream inside an intact zip ("Error -3 while decompressing data",
    # naming no file, before session 37)
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ShardError(f"{npz_path}: cannot read shard: {exc}") from None
