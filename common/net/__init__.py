"""The zenoh edge (docs/decisions.md, "Topology"): sessions, the node and its typed events, faults, security.

- :mod:`~common.net.session`: hermetic session configs, the router and its members.
- :mod:`~common.net.node`: one process's inbox of typed events, its sends and counters;
  :mod:`~common.net.fake`: the same in one process, for unit tests of the roles.
- :mod:`~common.net.faults`: seeded message faults (``--faults FILE``).
- :mod:`~common.net.security`: certificates, TLS and access control of secure mode.

May import :mod:`common.errors`, :mod:`common.model` and :mod:`common.contract`; not rerun.
"""
