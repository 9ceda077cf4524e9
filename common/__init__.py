"""mts common: the pure model core plus the shared edges (transport, recording, CLI).

The model modules (everything except ``transport``, ``recording``, ``cli``,
``launcher`` and the ``commands`` package) do no I/O and import neither zenoh
nor rerun; ``tests/unit/test_purity.py`` checks this.
"""

__version__ = "0.1.0"
