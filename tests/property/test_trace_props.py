"""``trace.dumps`` writes exactly what ``json.dumps(record, separators=(",", ":"), allow_nan=False)`` writes,
for step-like records (its fast path for the belief grids) and for anything else."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.contract.trace import dumps

floats = st.floats(allow_nan=False, allow_infinity=False) | st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 0.5])


def _plain(record) -> str:
    return json.dumps(record, separators=(",", ":"), allow_nan=False)


@st.composite
def grids(draw):
    rows, cols = draw(st.integers(1, 5)), draw(st.integers(1, 5))
    prior = [[draw(floats) for _ in range(cols)] for _ in range(rows)]
    # most posterior cells are the prior's own floats, as in a real step
    posterior = [[x if draw(st.booleans()) else draw(floats) for x in row] for row in prior]
    return prior, posterior


@given(grids(), st.dictionaries(st.text(max_size=5), st.integers() | st.text(max_size=8) | floats, max_size=3))
def test_step_like_records_equal_json_dumps(pair, extra):
    prior, posterior = pair
    record = {"type": "step", "t": 3, **extra, "prior": prior, "posterior": posterior, "pi_next": [[0.25, 0.75]]}
    assert dumps(record) == _plain(record)


@pytest.mark.parametrize("prior, posterior", [
    ([[0.0, -0.0]], [[-0.0, 0.0]]),  # equal floats that print differently
    ([[1, 0.5]], [[1, 0.5]]),  # an int in a grid
    ([[True, 0.5]], [[True, 0.5]]),
    ([[0.5, 0.25]], [[0.5]]),  # ragged
    ([[0.5]], [[0.5], [0.25]]),
    ([], []),
    ([[]], [[]]),
    ([[np.float64(0.1)]], [[0.1]]),  # a float subclass
    ([(0.5, 0.25)], [(0.5, 0.25)]),  # tuples, not lists
    (None, [[0.5]]),
])
def test_odd_grids_equal_json_dumps(prior, posterior):
    record = {"type": "step", "prior": prior, "posterior": posterior}
    assert dumps(record) == _plain(record)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_floats_are_refused_as_json_dumps_does(bad):
    record = {"prior": [[0.5, 0.5]], "posterior": [[0.5, bad]]}
    with pytest.raises(ValueError):
        _plain(record)
    with pytest.raises(ValueError):
        dumps(record)
