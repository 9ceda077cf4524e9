"""The paper's experiments as resumable Monte Carlo campaigns (docs/experiments.md, "Running a campaign").

- :mod:`~common.campaign.runner`: experiment files (``experiments/E1.toml`` .. shipped in
  this package), seeds, workers (processes or Dask) and the results folder.
- :mod:`~common.campaign.analysis`: the statistics (pure).
- :mod:`~common.campaign.figures`: PNG figures (matplotlib, the ``campaign`` extra).
- :mod:`~common.campaign.report`: ``report.md`` with a verdict per claim of the paper.

May import every layer above it but the command line.
"""
