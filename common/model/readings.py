"""Scoring one run for many readings of the detection test: every ``(detection_rule, alpha)`` at once.

A run does not depend on ``alpha`` or the detection rule until it stops: they enter
only the server's test on ``b~(t)`` (:func:`common.model.detection.detection`). So a
run that goes on after its own detection (:meth:`common.model.sim.Simulation.records`
with ``until``) can be scored afterwards for the first step that meets each reading;
that step, and whether its peak was the target's cell, are exactly what a run
configured with that reading would report (``tests/unit/test_readings.py`` checks it
against separate runs).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from common.errors import ModelError
from common.model.belief import entropy
from common.model.config import DETECTION_RULES
from common.model.detection import argmax_cell, rule_statistic

Reading = tuple[str, float]  # (detection_rule, alpha)


class ReadingScorer:
    """The first detection step of a run under each reading, fed the run's step records in order."""

    def __init__(self, readings: Iterable[Reading]):
        self.readings: tuple[Reading, ...] = tuple(dict.fromkeys((str(r), float(a)) for r, a in readings))
        for rule, alpha in self.readings:
            if rule not in DETECTION_RULES or not 0.0 < alpha < 1.0:
                raise ModelError(f"a reading is a rule of {DETECTION_RULES} and an alpha in (0, 1), got "
                                 f"({rule!r}, {alpha!r})")
        self._found: dict[Reading, tuple[int, bool]] = {}
        self._seen = -1

    def add(self, record: dict) -> None:
        """Score step ``record["t"]`` (records must come in step order, each once)."""
        t = int(record["t"])
        if t != self._seen + 1:
            raise ModelError(f"step records must come in order: got step {t} after {self._seen}")
        self._seen = t
        if self.done:
            return
        posterior = np.asarray(record["posterior"], dtype=np.float64)
        if np.count_nonzero(posterior > 0.5) != 1:
            return  # every rule needs exactly one cell above 0.5
        target = tuple(record["target"])
        # The step record carries max_a h(b~_a) and sum_a h(b~_a), computed by the server from the same values
        # (common.model.agents.ServerModel.step): the max_cell and total statistics without recomputing the
        # entropies; non_peak needs them.
        statistics: dict[str, tuple] = {}  # per rule, computed once for all its alphas
        for reading in self.readings:
            if reading in self._found:
                continue
            rule, alpha = reading
            if rule not in statistics:
                if rule == "max_cell":
                    statistics[rule] = (argmax_cell(posterior), float(record["max_cell_entropy"]))
                elif rule == "total":
                    statistics[rule] = (argmax_cell(posterior), float(record["entropy"]))
                else:
                    statistics[rule] = rule_statistic(posterior, rule=rule, cell_entropy=entropy(posterior))
            peak, statistic = statistics[rule]
            if peak is not None and statistic <= alpha:
                self._found[reading] = (t, peak == target)

    @property
    def done(self) -> bool:
        """Every reading has detected (the run need not go on for them)."""
        return len(self._found) == len(self.readings)

    def results(self) -> list[dict]:
        """Per reading: ``detection_rule``, ``alpha``, ``detected_at`` (None: not within the steps seen),
        ``correct`` (None when not detected)."""
        out = []
        for rule, alpha in self.readings:
            found = self._found.get((rule, alpha))
            out.append({"detection_rule": rule, "alpha": alpha,
                        "detected_at": None if found is None else found[0],
                        "correct": None if found is None else found[1]})
        return out
