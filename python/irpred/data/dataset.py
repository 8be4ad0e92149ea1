"""A ``torch.utils.data.Dataset`` of scenes over a cache built by ``irpred data generate/convert``."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch.utils.data

from irpred.data.cache import load_records, read_index, shard_path
from irpred.data.config import SceneConfig
from irpred.data.shards import decode_scenes, load_shard
from irpred.scene import ARRAY_FIELDS, SPLITS, Scene


class SceneDataset(torch.utils.data.Dataset[Scene]):
    """Scenes of one split (or all) of a cache; use ``DataLoader(..., collate_fn=collate_scenes)``.

    Shards are decoded whole and kept in a small LRU (``cached_shards``), so reading in shard order
    (or shuffling within a few shards) touches each file once. A scene is the cached object itself, so
    its arrays are read-only: copy one before changing it (``np.array(scene.history)``); an in-place
    augmentation changed every later read of that scene before session 32.
    """

    def __init__(self, root: str | Path, split: str | None = None, cached_shards: int = 4) -> None:
        if split is not None and split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS} or None, got {split!r}")
        if cached_shards < 1:
            raise ValueError(f"cached_shards must be >= 1, got {cached_shards}")
        self.root = Path(root)
        self.split = split
        self.config = SceneConfig.from_dict(read_index(self.root)["plan"]["scene_config"],
                                            source=str(self.root / "index.json"))
        self._index: list[tuple[int, int]] = []
        for shard, record in enumerate(load_records(self.root)):
            self._index.extend((shard, i) for i, s in enumerate(record["splits"]) if split is None or s == split)
        self._cache: OrderedDict[int, list[Scene]] = OrderedDict()
        self._cached_shards = cached_shards

    def __len__(self) -> int:
        return len(self._index)

    def _shard(self, shard: int) -> list[Scene]:
        if shard in self._cache:
            self._cache.move_to_end(shard)
            return self._cache[shard]
        path = shard_path(self.root, shard)
        scenes = decode_scenes(load_shard(path), source=str(path))
        for scene in scenes:
            for name in ARRAY_FIELDS:
                getattr(scene, name).flags.writeable = False
        self._cache[shard] = scenes
        if len(self._cache) > self._cached_shards:
            self._cache.popitem(last=False)
        return scenes

    def __getitem__(self, index: int) -> Scene:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):  # ds[0:2] was a TypeError on '<='
            raise TypeError(f"index must be an integer, got {type(index).__name__}")
        if not -len(self) <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} scenes ({self.split or 'all splits'})")
        shard, local = self._index[index]
        return self._shard(shard)[local]
