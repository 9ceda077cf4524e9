"""``mts bench``, the performance suite (docs/performance.md); :mod:`common.cli.bench` is its command line.

- :mod:`common.bench.rows`: the rows (grid, team, steps) and which ones are asked for;
- :mod:`common.bench.runner`: the rounds over the rows, each row in a child process, and the medians;
- :mod:`common.bench.measure`: one row measured in that child (sim, Phase 1, ``mts run``, floor);
- :mod:`common.bench.testbed`: the env and policy-protocol rows (:mod:`mts.env`, docs/policies.md);
- :mod:`common.bench.floor`: the protocol floor and the checked floor (bare processes on the wire);
- :mod:`common.bench.report`: the table, the ratio notes, the JSON and the figure;
- :mod:`common.bench.plot`: the figure (matplotlib, imported only to draw).
"""
