"""The pure model of the paper (docs/ARCHITECTURE.md, "The model"): numpy in, numpy out, no I/O.

Geometry, random streams, belief math, detection and detectability, the target's
strategy family, the policies, Phase 1 target learning, the three roles as state
machines (:mod:`common.model.agents`), the in-process simulator, config
validation and the trace's records. Every random draw comes from an explicit
``numpy.random.Generator`` passed in.

May import :mod:`common.errors` and :mod:`common.kernels`; never zenoh, rerun, or
anything that prints, reads or writes files (``tests/unit/test_layers.py``).
"""
