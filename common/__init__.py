"""mts: the paper's model and the networked swarm that runs it, in packages by concern.

Layers, each importing only from the ones above it in this list (a test checks it;
docs/ARCHITECTURE.md, "Code map", says what each holds):

- :mod:`common.errors`: the one error hierarchy.
- :mod:`common.kernels`: the compiled hot loops and their ahead-of-time build.
- :mod:`common.model`: the pure model (numpy in, numpy out, no I/O).
- :mod:`common.contract`: the formats others rely on: keys, messages, trace, run directory, config files.
- :mod:`common.net` and :mod:`common.recording`: the two edges, zenoh and rerun (neither imports the other).
- :mod:`common.runtime`: process plumbing: the role shell, the launcher, checkpoints, caches.
- :mod:`common.campaign` and :mod:`common.bench`: the paper's experiments as Monte Carlo campaigns,
  their statistics and report; the performance suite (neither imports the other).
- :mod:`common.cli`: the ``mts`` command line.

The role packages ``server``, ``searcher`` and ``target`` sit on top of all of them and import
none of each other; ``common`` never imports them (the launcher starts them by command).
"""

__version__ = "0.1.0"
