"""Statistics of a campaign (pure: plain values and numpy in, plain values out; no I/O).

A *run* here is one row of ``results.csv`` as a dict (see
:data:`common.campaign.store.CSV_COLUMNS`): ``detected_at`` is an int or ``None``
(censored at ``max_steps``), ``correct`` a bool or ``None``.

Conventions (docs/experiments.md, "Running a campaign" and "The campaign folder"):
- detection rate = detected runs / runs; quartiles of the detection step are
  taken among the detected runs only (numpy's linear interpolation, the same as
  the box plots);
- false-detection rate = detections at a cell that is not the target's / detected runs;
- the *censored median* counts a censored run as "after the limit" (+inf) and
  takes the middle data point (``inverted_cdf``): it is ``None`` (i.e. "beyond
  the step limit") when more than half the runs never detected. Comparisons
  between policies use it, so a policy that often fails cannot look fast on the
  few runs it detected.
- entropy curves: a run stops at its detection step (as the paper's plots);
  the band at step t is over the runs still searching at t.

The paper's claims, tested on these numbers, are in :mod:`common.campaign.claims`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from common.model.detection import delta_for_alpha, detectability, prediction_weights, sensors_to_detect

Q = (25.0, 50.0, 75.0)


def quartiles(values: Sequence[float]) -> tuple[float, float, float] | None:
    """``(q1, median, q3)`` of ``values`` (linear interpolation), or None when empty."""
    if len(values) == 0:
        return None
    q1, med, q3 = np.percentile(np.asarray(values, dtype=np.float64), Q)
    return float(q1), float(med), float(q3)


def censored_quantile(detected_at: Sequence[int | None], q: float) -> float | None:
    """The ``q``-quantile of detection steps with censored runs as +inf; None if it is +inf."""
    if len(detected_at) == 0:
        return None
    x = np.array([math.inf if d is None else float(d) for d in detected_at])
    value = float(np.quantile(x, q, method="inverted_cdf"))
    return None if math.isinf(value) else value


def group_stats(rows: Sequence[dict], *, bootstrap_seed: int = 0) -> dict:
    """Per cell of a table: detection rate, quartiles among detected, false-detection rate, and their uncertainty.

    ``rate_lo``/``rate_hi`` and ``wrong_lo``/``wrong_hi``: Wilson 95 % intervals of the detection and
    false-detection rates. ``censored_median`` (and ``km_q1``, ``km_q3``): the Kaplan-Meier quantiles of the time
    to detection, censored runs counted (None: beyond the limit); ``median_lo``/``median_hi``: the bootstrap 95 %
    interval of that median over the runs (:func:`km_bootstrap`, a Generator seeded with ``bootstrap_seed``, so
    the report is the same on every rewrite). ``by_run``: each run's ``(time, event)``
    (:func:`detection_times`) by its run index, for the paired tests over seeds.
    """
    n = len(rows)
    steps = [r["detected_at"] for r in rows if r["detected_at"] is not None]
    wrong = sum(1 for r in rows if r["detected_at"] is not None and not r["correct"])
    qs = quartiles(steps)
    times, events = detection_times([r["detected_at"] for r in rows], [int(r["max_steps"]) for r in rows])
    rate_lo, rate_hi = wilson_interval(len(steps), n)
    wrong_lo, wrong_hi = wilson_interval(wrong, len(steps))
    median_lo, median_hi = km_bootstrap(times, events, rng=np.random.default_rng(bootstrap_seed))
    return {
        "runs": n,
        "detected": len(steps),
        "censored": n - len(steps),
        "detection_rate": len(steps) / n if n else math.nan,
        "rate_lo": rate_lo, "rate_hi": rate_hi,
        "q1": qs[0] if qs else None,
        "median": qs[1] if qs else None,
        "q3": qs[2] if qs else None,
        "iqr": (qs[2] - qs[0]) if qs else None,
        "false_detections": wrong,
        "false_detection_rate": wrong / len(steps) if steps else None,
        "wrong_lo": wrong_lo, "wrong_hi": wrong_hi,
        "censored_median": km_quantile(times, events, 0.5) if n else None,
        "km_q1": km_quantile(times, events, 0.25) if n else None,
        "km_q3": km_quantile(times, events, 0.75) if n else None,
        "median_lo": median_lo, "median_hi": median_hi,
        "by_run": {int(r.get("run", i)): (float(t), bool(e)) for i, (r, t, e) in enumerate(zip(rows, times, events))},
        "max_steps": max((int(r["max_steps"]) for r in rows), default=None),
        "mean_wall_s": float(np.mean([r["wall_s"] for r in rows])) if rows else None,
        "mean_cpu_s": float(np.mean([r["cpu_s"] for r in rows])) if rows else None,
        "mean_steps": float(np.mean([r["steps"] for r in rows])) if rows else None,
    }


def paired_cells(a: dict, b: dict) -> dict:
    """:func:`paired_order` of two :func:`group_stats` cells on the runs (seeds) both have: is ``a`` sooner?"""
    common = sorted(set(a["by_run"]) & set(b["by_run"]))

    def arrays(cell):
        return (np.array([cell["by_run"][k][0] for k in common], dtype=np.float64),
                np.array([cell["by_run"][k][1] for k in common], dtype=bool))

    return {**paired_order(arrays(a), arrays(b)), "pairs": len(common)}


def reading_rows(rows: Sequence[dict], curves: dict, *, experiment: str, reading: tuple[str, float]) -> list[dict]:
    """``rows`` (one scenario's runs) as scored for ``reading = (detection_rule, alpha)``: each row with the
    ``detected_at`` and ``correct`` of that reading, from its curve line's ``readings``; rows without one are left
    out. :func:`group_stats` of the result is the reading's cell of the table."""
    rule, alpha = reading
    out = []
    for row in rows:
        curve = curves.get((experiment, row["scenario"], row["run"]))
        found = next((r for r in (curve or {}).get("readings", ())
                      if r["detection_rule"] == rule and r["alpha"] == alpha), None)
        if found is not None:
            out.append({**row, "detected_at": found["detected_at"], "correct": found["correct"]})
    return out


def pooled_coverage(rows: Sequence[dict]) -> dict:
    """Step-weighted means over runs of the per-run ``rho``, ``C`` and ``lambda`` columns.

    ``rho`` = fraction of all steps whose true target cell was covered (the
    empirical coverage probability of Assumption homogeneous), ``cells`` = mean
    number of covered cells C, ``lam`` = mean coverage count of covered cells.
    """
    total = sum(int(r["steps"]) for r in rows)
    if total == 0:
        return {"rho": 0.0, "cells": 0.0, "lam": 0.0, "steps": 0}
    return {
        key: sum(float(r[col]) * int(r["steps"]) for r in rows) / total
        for key, col in (("rho", "rho"), ("cells", "mean_cells"), ("lam", "mean_lambda"))
    } | {"steps": total}


def theorem_check(rows: Sequence[dict], *, pd: float, pf: float, alpha: float) -> dict:
    """Theorem homogeneous (``eq_supermartingale``) with the empirical rho of ``rows``.

    The theorem assumes every covered cell is covered exactly lambda times and
    |C(t)| = C at every step; our runs do not, so we use C = the mean number of
    covered cells rounded to an integer and lambda = the mean coverage count
    rounded to an integer (at least 1), and rho = the pooled empirical coverage
    probability (an average, hence an optimistic stand-in for the theorem's
    uniform lower bound).
    """
    cov = pooled_coverage(rows)
    cells = max(1, int(round(cov["cells"])))
    lam = max(1, int(round(cov["lam"])))
    result = detectability(pd=pd, pf=pf, lam=lam, cells=cells, rho=cov["rho"], alpha=alpha)
    return {"rho": cov["rho"], "mean_cells": cov["cells"], "mean_lambda": cov["lam"],
            "cells": cells, "lam": lam, **result}


def curve_band(curves: Sequence[Sequence[float]], *, min_active: int = 1) -> dict:
    """Median and quartile band of per-step curves of different lengths.

    A run stops at its detection step, so at step t the statistics are over the
    runs still searching at t (``active[t]``); steps with fewer than
    ``min_active`` such runs are left out.
    """
    length = max((len(c) for c in curves), default=0)
    t, q1, med, q3, active = [], [], [], [], []
    for step in range(length):
        values = [c[step] for c in curves if len(c) > step]
        if len(values) < min_active:
            break
        a, b, c = np.percentile(values, Q)
        t.append(step)
        q1.append(float(a))
        med.append(float(b))
        q3.append(float(c))
        active.append(len(values))
    return {"t": t, "q1": q1, "median": med, "q3": q3, "active": active}


def entropy_shape(entropy: Sequence[float], hits: Sequence[bool], *, early_steps: int = 40,
                  persist: int = 5) -> dict:
    """What E1's claim is about, read off one run's total posterior entropy curve.

    ``h0`` = entropy at t = 0; ``early_min`` and ``t_min`` = the lowest entropy in
    the first ``early_steps`` steps and where; ``rebound`` = the highest rise after
    ``t_min``; ``rises`` = how many climbs of 5% of ``h0`` or more from a running low,
    each ended by a fall of as much (cycles of decline and increase); ``first_persistent_hit``
    = the first t from which the argmax cell is the target for ``persist``
    consecutive steps (None if never).
    """
    h = np.asarray(entropy, dtype=np.float64)
    if h.size == 0:
        return {}
    early = h[: max(1, min(early_steps, h.size))]
    t_min = int(np.argmin(early))
    rebound = float(np.max(h[t_min:]) - h[t_min])
    step_up = 0.05 * h[0]
    rises, low, high, rising = 0, h[0], h[0], False
    for value in h[1:]:
        if rising:
            high = max(high, value)
            if high - value >= step_up:  # the climb is over: a new decline
                rising, low = False, value
        else:
            low = min(low, value)
            if value - low >= step_up:
                rises += 1
                rising, high = True, value
    first = None
    run = 0
    for t, hit in enumerate(hits):
        run = run + 1 if hit else 0
        if run == persist:
            first = t - persist + 1
            break
    return {"h0": float(h[0]), "early_min": float(early[t_min]), "t_min": t_min, "rebound": rebound,
            "rises": rises, "first_persistent_hit": first, "hit_steps": int(sum(bool(x) for x in hits)),
            "final": float(h[-1])}


def one_fusion_test(*, pd: float, pf: float, alpha: float, pi: np.ndarray, shape: tuple[int, int],
                    sensors: int, model: str = "bernoulli") -> dict:
    """Can one fusion lift a cell to ``1 - delta`` (``h(delta) = alpha``) under the prediction ``pi``?

    Per cell ``a``: ``lambda*_a`` = :func:`common.model.detection.sensors_to_detect` with the weight
    ``w_a`` of :func:`common.model.detection.prediction_weights`. The ``max_cell`` rule (and ``total``, which
    implies it) can hold only at a cell the team can put ``lambda*_a`` sensors on in one step: with ``sensors``
    (the team size, every searcher covering the cell) the test is *open* iff ``sensors >= min_a lambda*_a``,
    else *barred*. It neglects the belief that flows in from the neighbours (small once one peak stands out), so
    it is the test of the issue's analysis, not a theorem; E5 sets it beside the measured rates.
    ``prior_needed`` is the prior from which ``sensors`` positive reports reach ``1 - delta``
    (``odds = (1 - delta) / delta / (p_d / p_f)^sensors``), to set beside ``w_max``, the most the prediction
    leaves on any cell: the gap is what the neglected inflow would have to supply. ``model``: the belief
    (:func:`common.model.detection.sensors_to_detect`; under ``categorical`` each report's best factor is
    ``p_d (1 - p_f) / (p_f (1 - p_d))``).
    """
    weights = prediction_weights(pi, shape)
    need = np.array([[sensors_to_detect(pd=pd, pf=pf, alpha=alpha, weight=float(w), model=model) for w in row]
                     for row in weights])
    rows, cols = shape
    corner, edge, inside = float(need[0, 0]), float(need[0, cols // 2]), float(need[rows // 2, cols // 2])
    delta = delta_for_alpha(alpha)
    if pf == 0.0 or (model == "categorical" and pd == 1.0):
        factor = math.inf
    else:
        factor = pd * (1.0 - pf) / (pf * (1.0 - pd)) if model == "categorical" else pd / pf
    odds = (1.0 - delta) / delta / factor ** sensors
    return {"min": float(need.min()), "max": float(need.max()), "corner": corner, "edge": edge, "inside": inside,
            "sensors": sensors, "open": bool(sensors >= need.min()), "prior_needed": odds / (1.0 + odds),
            "w_max": float(weights.max())}


# Uncertainty (docs/experiments.md, "Uncertainty"): Wilson intervals for rates, Kaplan-Meier for times to detection
# with a seeded bootstrap over runs for their median, and the exact sign test over paired seeds for orderings.

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile: two-sided 95 % intervals
Z80 = 0.8416212335729143  # ... its 80 % quantile: 80 % power in the sample sizes
BOOTSTRAP_RESAMPLES = 2000


def wilson_interval(successes: int, n: int, *, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval for a binomial rate ``successes / n`` (95 % for the default ``z``).

    Unlike the normal (Wald) interval it stays inside [0, 1] and is not empty at 0 or n successes: 0/900 gives
    [0, 0.43 %], 12/30 gives [25 %, 58 %]. ``n = 0`` says nothing: [0, 1].
    """
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes = {successes} outside [0, {n}]")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def rate_runs_needed(p: float, threshold: float, *, z: float = Z95) -> int | None:
    """Runs after which a rate ``p`` (as observed) would have a 95 % interval clear of ``threshold``:
    ``n = z^2 p (1 - p) / (p - threshold)^2`` (the normal approximation; at least 1). None when ``p == threshold``
    (no run count tells). At ``p`` = 0 or 1 the Wilson interval's width ``z^2 / n`` is used instead."""
    gap = abs(p - threshold)
    if gap == 0.0:
        return None
    var = p * (1 - p)
    n = z * z * var / (gap * gap) if var > 0 else z * z * (1 - gap) / gap
    return max(1, math.ceil(n))


def detection_times(detected_at: Sequence[int | None], max_steps: Sequence[int] | int) -> tuple[np.ndarray, np.ndarray]:
    """``(times, events)`` for survival analysis: a detected run's time is its detection step (event True); a
    censored run's is its ``max_steps`` (event False: it had not detected in steps 0 .. max_steps - 1)."""
    limits = np.broadcast_to(np.asarray(max_steps, dtype=np.float64), (len(detected_at),))
    events = np.array([d is not None for d in detected_at], dtype=bool)
    times = np.array([float(d) if d is not None else float(lim) for d, lim in zip(detected_at, limits)])
    return times, events


def _km_weighted(times: np.ndarray, events: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kaplan-Meier over runs counted ``weights[b, i]`` times (``weights`` of shape (B, n)): the distinct event
    times ``u`` and the survival ``S[b, j] = P(T > u[j])`` of each weighting."""
    u = np.unique(times[events])
    if u.size == 0:
        return u, np.ones((weights.shape[0], 0))
    order = np.argsort(times, kind="stable")
    t_sorted, w_sorted = times[order], weights[:, order]
    at_risk_all = np.cumsum(w_sorted[:, ::-1], axis=1)[:, ::-1]  # weight with time >= t_sorted[i]
    first = np.searchsorted(t_sorted, u, side="left")
    at_risk = at_risk_all[:, first]
    dead = np.where(events[order], w_sorted, 0.0)
    cum = np.concatenate([np.zeros((weights.shape[0], 1)), np.cumsum(dead, axis=1)], axis=1)
    died = cum[:, np.searchsorted(t_sorted, u, side="right")] - cum[:, first]
    factor = np.where(at_risk > 0, 1.0 - died / np.where(at_risk > 0, at_risk, 1.0), 1.0)
    return u, np.cumprod(factor, axis=1)


def kaplan_meier(times: np.ndarray, events: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kaplan-Meier estimate of ``P(T > t)``: the distinct event times ``t`` and the survival just after each
    (a step function, 1 before the first). Censored runs count in the risk set up to their time."""
    times, events = np.asarray(times, dtype=np.float64), np.asarray(events, dtype=bool)
    u, s = _km_weighted(times, events, np.ones((1, times.size)))
    return u, s[0]


def _km_quantiles(u: np.ndarray, surv: np.ndarray, q: float) -> np.ndarray:
    """Per row of ``surv``: the smallest event time with ``S <= 1 - q``; +inf if the curve never gets there."""
    if u.size == 0:
        return np.full(surv.shape[0], math.inf)
    reached = surv <= 1.0 - q + 1e-12
    first = np.argmax(reached, axis=1)
    return np.where(reached.any(axis=1), u[first], math.inf)


def km_quantile(times: np.ndarray, events: np.ndarray, q: float) -> float | None:
    """The ``q``-quantile of the time to detection from Kaplan-Meier (the smallest t with ``S(t) <= 1 - q``);
    None when the curve stays above ``1 - q`` (beyond the step limit). With every run censored at the same limit
    this equals :func:`censored_quantile`."""
    u, s = kaplan_meier(times, events)
    value = float(_km_quantiles(u, s[None, :], q)[0])
    return None if math.isinf(value) else value


def km_bootstrap(times: np.ndarray, events: np.ndarray, *, rng: np.random.Generator, q: float = 0.5,
                 resamples: int = BOOTSTRAP_RESAMPLES, level: float = 0.95) -> tuple[float | None, float | None]:
    """Percentile bootstrap interval of :func:`km_quantile`: ``resamples`` resamples of the runs with replacement
    (a censored run stays censored), the Kaplan-Meier ``q``-quantile of each, and their ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles. A bound that is beyond the step limit is None."""
    times, events = np.asarray(times, dtype=np.float64), np.asarray(events, dtype=bool)
    n = times.size
    if n == 0:
        return None, None
    picks = rng.integers(0, n, size=(resamples, n)) + n * np.arange(resamples)[:, None]
    weights = np.bincount(picks.ravel(), minlength=resamples * n).reshape(resamples, n).astype(np.float64)
    u, s = _km_weighted(times, events, weights)
    values = _km_quantiles(u, s, q)
    lo, hi = np.quantile(values, [(1 - level) / 2, (1 + level) / 2], method="inverted_cdf")
    return (None if math.isinf(lo) else float(lo)), (None if math.isinf(hi) else float(hi))


def paired_signs(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> tuple[int, int, int]:
    """``(a_sooner, b_sooner, ties)`` over paired runs (the same seed): ``a`` and ``b`` are ``(times, events)``
    of :func:`detection_times`, index ``i`` of each the same seed. A censored time ``L`` means "not before L", so
    a pair orders whenever that is enough (a detection before the other's limit); two censored runs, equal
    times, or a detection after the other's limit tie."""
    ta, ea = np.asarray(a[0], dtype=np.float64), np.asarray(a[1], dtype=bool)
    tb, eb = np.asarray(b[0], dtype=np.float64), np.asarray(b[1], dtype=bool)
    if ta.shape != tb.shape:
        raise ValueError(f"paired samples of different sizes: {ta.size} and {tb.size}")
    a_first = ea & (ta < tb)  # a detected before b's time (b's detection, or b's limit)
    b_first = eb & (tb < ta)
    return int(a_first.sum()), int(b_first.sum()), int(ta.size - a_first.sum() - b_first.sum())


def sign_test_p(k: int, n: int) -> float:
    """The exact two-sided sign test's p-value: ``k`` of ``n`` untied pairs one way, under Binomial(n, 1/2)
    (twice the smaller tail, at most 1). ``n = 0``: 1."""
    if n == 0:
        return 1.0
    lo = min(k, n - k)
    tail = sum(math.comb(n, i) for i in range(lo + 1)) / 2**n  # exact integers: 2.0**n overflows past n = 1023
    return min(1.0, 2.0 * tail)


def sign_runs_needed(a_sooner: int, b_sooner: int, ties: int, *, z_alpha: float = Z95,
                     z_beta: float = Z80) -> int | None:
    """Paired runs after which the sign test (two-sided 5 %) would find the observed effect with 80 % power:
    with ``p`` = the share of untied pairs where ``a`` is sooner and ``d`` = the share of pairs untied,
    ``n_untied = ((z_a / 2 + z_b sqrt(p (1 - p))) / (p - 1/2))^2`` (the normal approximation to the binomial), at
    least 6 (fewer untied pairs cannot reach p < 0.05 even all one way), and runs = ``n_untied / d``. None when
    the runs show no effect (``p = 1/2``) or no pair orders (no run count tells at this effect)."""
    untied = a_sooner + b_sooner
    total = untied + ties
    if untied == 0 or 2 * a_sooner == untied:
        return None
    p = a_sooner / untied
    n_untied = ((z_alpha * 0.5 + z_beta * math.sqrt(p * (1 - p))) / (p - 0.5)) ** 2
    return math.ceil(max(6, math.ceil(n_untied)) * total / untied)


def paired_order(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], *,
                 level: float = 0.05) -> dict:
    """Is ``a`` sooner than ``b`` over paired seeds? The exact sign test on :func:`paired_signs`:
    ``verdict`` is "holds" (``a`` sooner, p < ``level``), "fails" (``b`` sooner, p < ``level``) or
    "cannot tell"; ``runs_needed`` (:func:`sign_runs_needed`) when it cannot tell."""
    a_first, b_first, ties = paired_signs(a, b)
    p = sign_test_p(a_first, a_first + b_first)
    verdict = "cannot tell" if p >= level else ("holds" if a_first > b_first else "fails")
    return {"a_sooner": a_first, "b_sooner": b_first, "ties": ties, "p": p, "verdict": verdict,
            "runs_needed": sign_runs_needed(a_first, b_first, ties) if verdict == "cannot tell" else None}


def rate_verdict(successes: int, n: int, *, threshold: float, above: bool) -> dict:
    """Is a rate above (``above``) or below ``threshold``? "holds" when its Wilson 95 % interval lies on that
    side (a bound on the threshold counts, as for ">= 90 %"), "fails" when it lies on the other, else
    "cannot tell" with ``runs_needed`` (:func:`rate_runs_needed` at the observed rate)."""
    lo, hi = wilson_interval(successes, n)
    if (lo >= threshold) if above else (hi < threshold):
        verdict = "holds"
    elif (hi < threshold) if above else (lo >= threshold):
        verdict = "fails"
    else:
        verdict = "cannot tell"
    p = successes / n if n else math.nan
    return {"rate": p, "lo": lo, "hi": hi, "verdict": verdict,
            "runs_needed": rate_runs_needed(p, threshold) if verdict == "cannot tell" and n else None}


def combine_verdicts(verdicts: Sequence[str]) -> str:
    """A claim resting on several tests (e.g. an ordering of three): it holds when every test holds, fails when
    any fails, and otherwise cannot be told."""
    if any(v == "fails" for v in verdicts):
        return "fails"
    return "holds" if verdicts and all(v == "holds" for v in verdicts) else "cannot tell"


def paired_spread(a: dict, b: dict, *, rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES,
                  level: float = 0.05) -> dict:
    """Is ``a``'s spread of time to detection smaller than ``b``'s? The paired bootstrap of the difference of the
    Kaplan-Meier interquartile ranges (``km_q3 - km_q1``; a quartile beyond the step limit makes the range
    infinite, two infinite ranges tie) of two :func:`group_stats` cells over the runs (seeds) both have, resampled
    together. ``verdict``: "holds" when the ``1 - level`` interval of ``iqr_a - iqr_b`` lies below 0, "fails" above,
    else "cannot tell", with ``runs_needed`` = ``pairs * (half width / |difference|)^2`` (intervals narrow as
    ``1 / sqrt(n)``; None without a finite difference)."""
    common = sorted(set(a["by_run"]) & set(b["by_run"]))
    n = len(common)
    if n == 0:
        return {"diff": None, "lo": None, "hi": None, "pairs": 0, "verdict": "cannot tell", "runs_needed": None,
                "both_unbounded": False}

    def iqr(cell, weights):
        t = np.array([cell["by_run"][k][0] for k in common], dtype=np.float64)
        e = np.array([cell["by_run"][k][1] for k in common], dtype=bool)
        u, s = _km_weighted(t, e, weights)
        with np.errstate(invalid="ignore"):  # both quartiles beyond the limit: nan, a tie below
            return _km_quantiles(u, s, 0.75) - _km_quantiles(u, s, 0.25)

    def diff(weights):
        x, y = iqr(a, weights), iqr(b, weights)
        with np.errstate(invalid="ignore"):
            d = x - y
        return np.where(np.isnan(d), 0.0, d)  # both beyond the limit: a tie

    picks = rng.integers(0, n, size=(resamples, n)) + n * np.arange(resamples)[:, None]
    weights = np.bincount(picks.ravel(), minlength=resamples * n).reshape(resamples, n).astype(np.float64)
    ones = np.ones((1, n))
    both_unbounded = bool(not np.isfinite(iqr(a, ones)[0]) and not np.isfinite(iqr(b, ones)[0]))
    estimate = float(diff(ones)[0])
    lo, hi = (float(v) for v in np.quantile(diff(weights), [level / 2, 1 - level / 2], method="inverted_cdf"))
    verdict = "holds" if hi < 0 else ("fails" if lo > 0 else "cannot tell")
    needed = None
    if verdict == "cannot tell" and math.isfinite(estimate) and estimate != 0.0 and math.isfinite(hi - lo):
        needed = math.ceil(n * ((hi - lo) / 2 / abs(estimate)) ** 2)
    return {"diff": estimate, "lo": lo, "hi": hi, "pairs": n, "verdict": verdict, "runs_needed": needed,
            "both_unbounded": both_unbounded}


def combine_tests(tests: Sequence[dict], *, level: float = 0.05) -> dict:
    """The verdict of a claim that rests on several tests (each a dict with ``verdict`` and ``runs_needed``, as
    :func:`paired_order`, :func:`paired_spread`, :func:`rate_verdict`): it *holds* when every test holds at
    ``level`` (an intersection-union test needs no correction), *fails* when one fails (a :func:`paired_order`
    test counts as failing only at ``level / len(tests)``, Bonferroni, as any one of them may), else it *cannot
    tell*; ``runs_needed`` is then the largest of the tests' that do not hold, None if one of those cannot be told
    by any run count."""
    k = max(1, len(tests))
    verdicts = []
    for t in tests:
        v = t["verdict"]
        if v == "fails" and "p" in t and t["p"] >= level / k:
            v = "cannot tell"
        verdicts.append(v)
    verdict = combine_verdicts(verdicts)
    needed = None
    if verdict == "cannot tell":
        open_ = [t for t, v in zip(tests, verdicts) if v != "holds"]
        counts = [t.get("runs_needed") or (sign_runs_needed(t["a_sooner"], t["b_sooner"], t["ties"])
                                           if "a_sooner" in t else None) for t in open_]
        needed = None if any(c is None for c in counts) else max(counts, default=None)
    return {"verdict": verdict, "runs_needed": needed}


def rate_difference(k1: int, n1: int, k2: int, n2: int) -> dict:
    """Is the rate ``k1 / n1`` below ``k2 / n2`` (two independent samples)? Newcombe's hybrid score interval for
    ``p1 - p2`` from the two Wilson 95 % intervals: ``verdict`` "holds" when it lies below 0, "fails" above 0,
    else "cannot tell" with ``runs_needed``, the size of each sample after which the normal test (two-sided 5 %,
    80 % power) would tell at the observed rates (None when they are equal, or a sample is empty)."""
    if n1 == 0 or n2 == 0:
        return {"diff": math.nan, "lo": -1.0, "hi": 1.0, "verdict": "cannot tell", "runs_needed": None}
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1)
    l2, u2 = wilson_interval(k2, n2)
    diff = p1 - p2
    lo = diff - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2)
    hi = diff + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)
    verdict = "holds" if hi < 0.0 else "fails" if lo > 0.0 else "cannot tell"
    needed = None
    if verdict == "cannot tell" and p1 != p2:
        needed = math.ceil((Z95 + Z80) ** 2 * (p1 * (1 - p1) + p2 * (1 - p2)) / diff**2)
    return {"diff": diff, "lo": lo, "hi": hi, "verdict": verdict, "runs_needed": needed}
