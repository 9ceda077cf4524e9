"""The compiled hot loops the model calls: the searcher's lookahead, the belief prediction, the target's scores.

- :mod:`common.kernels.source`: the numba functions (pure functions of arrays).
- :mod:`common.kernels.compiled`: which build of them this process uses (the
  ahead-of-time C extension where one was built for this machine, else numba's
  just-in-time dispatchers), and the ahead-of-time build itself.

Imports :mod:`common.errors` only. Loading a build reads the cache folder; that is
this package's I/O, and the reason it is its own layer below the pure model.
"""
