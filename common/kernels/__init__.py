"""The compiled hot loops the model calls: the searcher's lookahead, the belief prediction, the target's scores.

The numba functions (pure functions of arrays), one module per family:

- :mod:`~common.kernels.lookahead`: the lookahead of ``eq_lookahead_cost`` (the exported
  ``immediate_kernel``, ``outcome_counts`` and ``second_kernel``, and the latter's stages), on
  :mod:`~common.kernels.entropy` (``Phi``, ``eq_Phi_def``), :mod:`~common.kernels.scenarios` (passes over
  the scenario rows), :mod:`~common.kernels.geometry` (the feasible moves) and
  :mod:`~common.kernels.logarithm` (a logarithm that vectorises).
- :mod:`~common.kernels.prediction`: the belief prediction of ``eq_transition`` (``transition_kernel``).
- :mod:`~common.kernels.score`: the target's scores (``kl_sum_kernel``, ``score_kernel``), on
  :mod:`~common.kernels.numpy_exact` (numpy's mean and interpolation, bit for bit).

:mod:`common.kernels.compiled` picks which build of the exported kernels this process uses (the
ahead-of-time C extension where one was built for this machine, else numba's just-in-time
dispatchers), and makes the ahead-of-time build itself.

numba's on-disk cache of a just-in-time kernel notices edits of that kernel's own file only: after
editing a module that others import (``logarithm``, ``entropy`` ...), delete ``common/kernels/__pycache__``.
(The ahead-of-time build is keyed by every module and compiled with a cache of its own, so it is never
stale; the equality test of tests/unit/test_compiled.py fails on stale just-in-time kernels.)

Imports :mod:`common.errors` only. Loading a build reads the cache folder; that is
this package's I/O, and the reason it is its own layer below the pure model.
"""
