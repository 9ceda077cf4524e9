"""The formats other programs and processes rely on (docs/contracts.md, "Contracts").

Key expressions (:mod:`~common.contract.keys`), wire messages
(:mod:`~common.contract.messages`), ``trace.jsonl`` (:mod:`~common.contract.trace`),
the run directory and recording names (:mod:`~common.contract.rundir`), and config
and campaign files (:mod:`~common.contract.configfile`). Changed only by adding.

May import :mod:`common.errors` and :mod:`common.model`; neither zenoh nor rerun.
"""
