"""Independent implementations of the risk model that the tests and the benchmarks check the Rust core
(and the torch twin) against: test oracles, in the spirit of ``numpy.testing``.

- :mod:`irpred.testing.reference_numpy` — the whole pipeline (paper mode) vectorised in NumPy/SciPy,
  also the benchmark's "NumPy" baseline;
- :mod:`irpred.testing.reference_scipy` — the same per call with ``scipy.stats``, the style of the
  published reference implementation (the benchmark's "per-call SciPy" baseline);
- :mod:`irpred.testing.bvn_numpy` — the bivariate-normal kernel of the NumPy reference.

They live in the package (not in ``benches/`` or ``tests/``) so that both import them by name, with
no ``sys.path`` edits. They need SciPy, which is in the ``test`` and ``bench`` extras, not in the
runtime dependencies; nothing in the rest of the package imports them.
"""
