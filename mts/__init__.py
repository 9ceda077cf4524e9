"""The public API of mts for a researcher's own code (docs/policies.md).

- :mod:`mts.policy`: the policy protocol a plug-in searcher or target policy follows.
- :mod:`mts.env`: the PettingZoo ``ParallelEnv`` over the in-process model,
  ``from mts.env import parallel_env`` (needs the extra ``pip install 'mts[env]'``).
"""
