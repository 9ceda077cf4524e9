"""Process plumbing (docs/ARCHITECTURE.md, "The role shell"): what a running process needs around the model.

- :mod:`~common.runtime.role`: the role shell the server, searcher and target share.
- :mod:`~common.runtime.launcher`: ``mts run``'s launcher and its process faults.
- :mod:`~common.runtime.checkpoint`: per-process checkpoints for restarts.
- :mod:`~common.runtime.tables`: the Phase 1 table cache; :mod:`~common.runtime.warmup`: kernels warmed
  before a deadline; :mod:`~common.runtime.args`: shared command-line arguments;
  :mod:`~common.runtime.progress`: progress lines; :mod:`~common.runtime.webviewer`: rerun's web viewer
  served on 127.0.0.1 for ``mts replay --web``.

May import every layer above it: errors, kernels, model, contract, net and recording.
"""
