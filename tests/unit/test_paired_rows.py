"""``scripts/paired_rows.py``'s statistics on made-up pairs: the t interval of the mean difference, the ratio's
geometric mean and the sign test (the runs themselves are bench rows, measured by ``mts bench``'s own tests)."""

import importlib.util
import math
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("paired_rows", Path(__file__).parents[2] / "scripts" / "paired_rows.py")
paired_rows = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(paired_rows)


def test_the_t_interval_of_a_mean():
    assert paired_rows.t_interval([1.0]) is None
    mean, lo, hi = paired_rows.t_interval([1.0, 2.0, 3.0])  # sd 1, n 3: t(2) = 4.303
    half = 4.303 / math.sqrt(3)
    assert mean == 2.0 and lo == pytest.approx(2.0 - half) and hi == pytest.approx(2.0 + half)
    assert paired_rows.t_interval([5.0] * 40)[1:] == (5.0, 5.0)  # past the table: the normal's 1.96 times sd 0


def test_the_summary_of_pairs_says_which_row_is_above_and_how_sure():
    pairs = [({"ms_per_step": 1.0}, {"ms_per_step": 1.1 + 0.01 * k}) for k in range(10)]  # B above in all 10
    pairs.append(({"ms_per_step": 1.0, "asked_per_step": 2.0}, {"ms_per_step": 1.0, "asked_per_step": 0.0}))
    out = paired_rows.summary(pairs)
    ms = out["ms_per_step"]
    assert ms["pairs"] == 11 and ms["b_above_in"] == [10, 10] and ms["sign_test_p"] == pytest.approx(2 / 2**10, abs=1e-4)
    assert ms["difference"][1] > 0 and ms["ratio"][1] > 1.0  # the interval leaves 0 (and 1) out
    asked = out["asked_per_step"]  # a 0 on one side: in the difference, not in the ratio
    assert asked["pairs"] == 1 and asked["difference"] is None and asked["ratio"] is None
    assert "late_per_step" not in out
