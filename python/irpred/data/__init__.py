"""Data sources and the scene cache.

- :mod:`irpred.data.config` — :class:`SceneConfig`, every size and threshold of the scene format.
- :mod:`irpred.data.highway` / :mod:`irpred.data.generate` — the highway-env benchmark generator.
- :mod:`irpred.data.deepaccident` / :mod:`irpred.data.convert` — the DeepAccident reader.
- :mod:`irpred.data.cache`, :mod:`irpred.data.shards`, :mod:`irpred.data.splits` — the sharded cache.
- :mod:`irpred.data.dataset` — :class:`SceneDataset` (torch) over a cache.
- :mod:`irpred.data.stats`, :mod:`irpred.data.plot` — class balance and scene pictures.

Nothing heavy is imported here; import the submodule you need.
"""
