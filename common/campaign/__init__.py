"""The paper's experiments as resumable Monte Carlo campaigns (docs/experiments.md, "Running a campaign").

- :mod:`~common.campaign.experiment`: experiment files (``experiments/E1.toml`` .. shipped in
  this package), their scenarios and the seed of every run.
- :mod:`~common.campaign.runner`: the runs on workers (processes or Dask) and Phase 1 before them.
- :mod:`~common.campaign.store`: the campaign folder (``results.csv``, ``curves.jsonl``, traces).
- :mod:`~common.campaign.statistics`: the statistics (pure).
- :mod:`~common.campaign.claims`: the paper's claims beside our numbers, with verdicts (pure).
- :mod:`~common.campaign.figures`: PNG figures (matplotlib, the ``campaign`` extra).
- :mod:`~common.campaign.report`: ``report.md`` with a verdict per claim of the paper;
  :mod:`~common.campaign.sensitivity` its E5 section.

May import every layer above it but the command line.
"""
