"""The campaign's uncertainty (common.campaign.statistics): Wilson intervals, Kaplan-Meier with its bootstrap, and
the sign test over paired seeds, against known values and as properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.campaign.statistics import (
    censored_quantile,
    combine_verdicts,
    detection_times,
    kaplan_meier,
    km_bootstrap,
    km_quantile,
    paired_order,
    paired_signs,
    rate_difference,
    rate_runs_needed,
    rate_verdict,
    sign_runs_needed,
    sign_test_p,
    wilson_interval,
)

# ------------------------------------------------------------------ Wilson

def test_wilson_known_values():
    lo, hi = wilson_interval(0, 900)
    assert lo == 0.0 and hi == pytest.approx(0.004250, abs=1e-6)  # "0/900 means at most 0.4 %"
    lo, hi = wilson_interval(12, 30)
    assert lo == pytest.approx(0.2459, abs=1e-4) and hi == pytest.approx(0.5768, abs=1e-4)  # "25-58 %"
    # Wilson (1927) / Newcombe (1998), table I: 81/263 -> 0.2553 .. 0.3662
    lo, hi = wilson_interval(81, 263)
    assert lo == pytest.approx(0.2553, abs=1e-4) and hi == pytest.approx(0.3662, abs=1e-4)
    assert wilson_interval(30, 30)[1] == 1.0 and wilson_interval(30, 30)[0] == pytest.approx(0.8865, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(5, 4)


@given(st.integers(1, 2000), st.data())
def test_wilson_contains_the_rate_and_is_symmetric(n, data):
    k = data.draw(st.integers(0, n))
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    lo2, hi2 = wilson_interval(n - k, n)
    assert lo2 == pytest.approx(1 - hi, abs=1e-12) and hi2 == pytest.approx(1 - lo, abs=1e-12)
    if n >= 4:  # more runs, narrower (same rate)
        lo4, hi4 = wilson_interval(4 * k, 4 * n)
        assert hi4 - lo4 < hi - lo


def test_rate_verdicts():
    assert rate_verdict(0, 900, threshold=0.5, above=True)["verdict"] == "fails"
    assert rate_verdict(30, 30, threshold=0.9, above=True)["verdict"] == "cannot tell"  # lower bound 0.886
    assert rate_verdict(60, 60, threshold=0.9, above=True)["verdict"] == "holds"
    r = rate_verdict(12, 30, threshold=0.5, above=False)
    assert r["verdict"] == "cannot tell" and r["runs_needed"] == math.ceil(Z2 * 0.24 / 0.01)
    assert rate_runs_needed(0.5, 0.5) is None


Z2 = 1.959963984540054**2


# ------------------------------------------------------------------ Kaplan-Meier

def test_kaplan_meier_by_hand():
    # 10, 20+ (censored), 30, 40, 50+: at 10, 1 of 5 -> 0.8; at 30, 1 of 3 -> 0.8 * 2/3; at 40, 1 of 2 -> 0.2667
    t = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    e = np.array([True, False, True, True, False])
    u, s = kaplan_meier(t, e)
    assert u.tolist() == [10.0, 30.0, 40.0]
    assert s == pytest.approx([0.8, 0.8 * 2 / 3, 0.8 * 2 / 3 * 0.5])
    assert km_quantile(t, e, 0.5) == 40.0  # the first time S <= 0.5
    assert km_quantile(t, e, 0.25) == 30.0


@given(st.lists(st.one_of(st.none(), st.integers(0, 49)), min_size=1, max_size=40), st.sampled_from([0.25, 0.5, 0.75]))
def test_kaplan_meier_equals_the_censored_quantile_under_a_common_limit(detected, q):
    t, e = detection_times(detected, 50)
    assert km_quantile(t, e, q) == censored_quantile(detected, q)
    _, s = kaplan_meier(t, e)
    assert np.all(np.diff(s) <= 0) and np.all((s >= 0) & (s <= 1))


def test_bootstrap_is_seeded_and_brackets_the_median():
    rng = np.random.default_rng(7)
    detected = [int(x) for x in rng.integers(10, 100, size=60)] + [None] * 20
    t, e = detection_times(detected, 300)
    a = km_bootstrap(t, e, rng=np.random.default_rng(1))
    assert a == km_bootstrap(t, e, rng=np.random.default_rng(1))
    med = km_quantile(t, e, 0.5)
    assert a[0] <= med <= a[1]
    # mostly censored: the upper bound is beyond the limit, not dropped
    t, e = detection_times([5, 9] + [None] * 8, 300)
    lo, hi = km_bootstrap(t, e, rng=np.random.default_rng(1))
    assert hi is None and km_quantile(t, e, 0.5) is None
    assert km_bootstrap(np.array([]), np.array([], dtype=bool), rng=np.random.default_rng(1)) == (None, None)


# ------------------------------------------------------------------ paired sign test

def test_paired_signs_under_censoring():
    a = detection_times([5, 7, None, 20, 9, None], [30, 30, 30, 30, 10, 30])
    b = detection_times([6, None, 3, 20, None, None], [30, 30, 30, 30, 8, 30])
    # run 0: a; 1: a (b censored at 30); 2: b; 3: equal; 4: a detected at 9 after b's limit 8: unknown; 5: both censored
    assert paired_signs(a, b) == (2, 1, 3)
    with pytest.raises(ValueError):
        paired_signs(a, detection_times([1], 30))


def test_sign_test_known_values():
    assert sign_test_p(0, 0) == 1.0
    assert sign_test_p(0, 5) == pytest.approx(2 / 32)
    assert sign_test_p(6, 6) == pytest.approx(2 / 64)
    assert sign_test_p(2, 10) == pytest.approx(2 * (1 + 10 + 45) / 1024)
    assert sign_test_p(5, 10) == 1.0


@given(st.integers(0, 60), st.integers(0, 60))
def test_sign_test_is_symmetric_and_a_probability(k, extra):
    n = k + extra
    assert sign_test_p(k, n) == pytest.approx(sign_test_p(n - k, n))
    assert 0.0 < sign_test_p(k, n) <= 1.0


def test_paired_order_verdicts_and_runs_needed():
    sooner = detection_times(list(range(10, 40)), 300)
    later = detection_times([None] * 30, 300)
    assert paired_order(sooner, later)["verdict"] == "holds"
    assert paired_order(later, sooner)["verdict"] == "fails"
    tied = paired_order(later, later)
    assert tied["verdict"] == "cannot tell" and tied["runs_needed"] is None  # no pair orders: no count tells
    few = paired_order(detection_times([1, 2, 3, None], 9), detection_times([5, None, None, None], 9))
    assert (few["a_sooner"], few["b_sooner"], few["ties"]) == (3, 0, 1) and few["verdict"] == "cannot tell"
    assert few["runs_needed"] == 8  # at least 6 untied pairs, 3 in 4 pairs untied
    # 12 of 20 untied pairs one way (p = 0.6), 10 ties: ((0.98 + 0.8416 * 0.4899) / 0.1)^2 = 193.8 untied
    assert sign_runs_needed(12, 8, 10) == math.ceil(194 * 30 / 20)


@settings(max_examples=50)
@given(st.lists(st.tuples(st.one_of(st.none(), st.integers(0, 99)), st.one_of(st.none(), st.integers(0, 99))),
                min_size=1, max_size=50))
def test_paired_order_is_antisymmetric(pairs):
    a = detection_times([x for x, _ in pairs], 100)
    b = detection_times([y for _, y in pairs], 100)
    ab, ba = paired_order(a, b), paired_order(b, a)
    assert (ab["a_sooner"], ab["b_sooner"], ab["ties"]) == (ba["b_sooner"], ba["a_sooner"], ba["ties"])
    assert {ab["verdict"], ba["verdict"]} in ({"cannot tell"}, {"holds", "fails"})


def test_combine_verdicts():
    assert combine_verdicts(["holds", "holds"]) == "holds"
    assert combine_verdicts(["holds", "cannot tell"]) == "cannot tell"
    assert combine_verdicts(["cannot tell", "fails"]) == "fails"
    assert combine_verdicts([]) == "cannot tell"


# ------------------------------------------------------------------ Newcombe


def test_rate_difference_is_newcombes_hybrid_score_interval():
    """Newcombe (1998), Statistics in Medicine 17, Table II, method 10: 56/70 - 48/80 = 0.2 [0.0524, 0.3339];
    9/10 - 3/10 = 0.6 [0.1705, 0.8090]."""
    d = rate_difference(56, 70, 48, 80)
    assert d["diff"] == pytest.approx(0.2) and d["lo"] == pytest.approx(0.0524, abs=1e-4)
    assert d["hi"] == pytest.approx(0.3339, abs=1e-4) and d["verdict"] == "fails"  # the first is not below
    d = rate_difference(9, 10, 3, 10)
    assert (round(d["lo"], 4), round(d["hi"], 4)) == (0.1705, 0.809)
    assert rate_difference(3, 10, 9, 10)["verdict"] == "holds"
    same = rate_difference(0, 10, 0, 20)
    assert same["verdict"] == "cannot tell" and same["runs_needed"] is None and same["lo"] < 0 < same["hi"]
    close = rate_difference(10, 100, 15, 100)
    assert close["verdict"] == "cannot tell" and close["runs_needed"] > 100
    assert rate_difference(0, 0, 1, 2)["verdict"] == "cannot tell"


def test_the_sign_test_takes_more_pairs_than_a_float_power_of_two_holds():
    """Pooled over many cells a test can have thousands of untied pairs: 2.0 ** 1100 overflows a float."""
    assert sign_test_p(0, 1100) == 0.0 and sign_test_p(550, 1100) == 1.0
    assert 0.0 < sign_test_p(500, 1100) < 0.01
