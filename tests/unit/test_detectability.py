"""Theorem homogeneous (eq_supermartingale), Corollary no false alarm, and `mts detectability`."""

from __future__ import annotations

import json
import math

import pytest

from common.errors import MtsError
from common.model.detection import delta_for_alpha, detectability


def h(p: float) -> float:
    return 0.0 if p in (0.0, 1.0) else -p * math.log2(p) - (1 - p) * math.log2(1 - p)


def bisect_delta(alpha: float) -> float:
    """Independent reference: delta in (0, 0.5) with h(delta) = alpha (h increases on [0, 0.5])."""
    lo, hi = 0.0, 0.5
    while hi - lo > 1e-15:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if h(mid) < alpha else (lo, mid)
    return (lo + hi) / 2


def bounds(pd, pf, lam, cells, rho, delta):
    lower = (1 - delta) * pf**lam / (delta * pd**lam + (1 - delta) * pf**lam)
    upper = rho * delta * (1 - pf) ** lam / (delta * (1 - pd) ** lam + (1 - delta) * (1 - pf) ** lam)
    return lower, rho / cells, upper


def test_delta_known_values():
    # h is flat at its maximum, so near alpha = 1 delta is only determined to ~sqrt(eps);
    # h(delta) still equals alpha to rounding.
    assert delta_for_alpha(1.0) == pytest.approx(0.5, abs=1e-7)
    assert h(delta_for_alpha(1.0)) == pytest.approx(1.0, abs=1e-15)
    assert h(delta_for_alpha(0.999)) == pytest.approx(0.999, abs=1e-15)
    assert delta_for_alpha(h(0.1)) == pytest.approx(0.1, abs=1e-12)
    assert delta_for_alpha(h(0.11)) == pytest.approx(0.11, abs=1e-12)  # h(0.11) = 0.4999...
    assert delta_for_alpha(h(1e-4)) == pytest.approx(1e-4, rel=1e-9)
    for alpha in (0.0, -0.1, 1.5):
        with pytest.raises(MtsError):
            delta_for_alpha(alpha)


def test_theorem_holds_hand_computed():
    # alpha = h(0.1) so delta = 0.1; pd = 0.9, pf = 0.01, lambda = 2, C = 12, rho = 1:
    # lower = 0.9 * 1e-4 / (0.1 * 0.81 + 0.9 * 1e-4) = 0.00110988...
    # upper = 0.1 * 0.9801 / (0.1 * 0.01 + 0.9 * 0.9801)  = 0.11098...
    # rho / C = 0.0833 lies between; h(1/12) = 0.4138 <= alpha = 0.4690.
    r = detectability(pd=0.9, pf=0.01, lam=2, cells=12, rho=1.0, alpha=h(0.1))
    assert r["delta"] == pytest.approx(0.1, abs=1e-12)
    assert r["lower"] == pytest.approx(0.9e-4 / (0.081 + 0.9e-4), rel=1e-9)
    assert r["upper"] == pytest.approx(0.09801 / (0.001 + 0.88209), rel=1e-9)
    assert r["ratio"] == pytest.approx(1 / 12, rel=1e-15)
    assert r["holds"] is True and r["alpha_ok"] is True and r["detectable"] is True
    assert r["h_ratio"] == pytest.approx(h(1 / 12), rel=1e-12)


@pytest.mark.parametrize(
    "params",
    [
        dict(pd=0.8, pf=0.1, lam=1, cells=9, rho=0.9, alpha=0.4),  # lower bound too high
        dict(pd=0.7, pf=0.3, lam=3, cells=20, rho=0.6, alpha=0.5),
        dict(pd=0.95, pf=0.02, lam=3, cells=30, rho=0.8, alpha=0.3),
        dict(pd=0.9, pf=0.01, lam=2, cells=9, rho=0.9, alpha=h(0.1)),  # rho/C just above upper
    ],
)
def test_theorem_against_hand_formulas(params):
    delta = bisect_delta(params["alpha"])
    lower, ratio, upper = bounds(params["pd"], params["pf"], params["lam"], params["cells"], params["rho"], delta)
    r = detectability(**params)
    assert r["delta"] == pytest.approx(delta, abs=1e-12)
    assert r["lower"] == pytest.approx(lower, rel=1e-9)
    assert r["upper"] == pytest.approx(upper, rel=1e-9)
    assert r["ratio"] == pytest.approx(ratio, rel=1e-15)
    assert r["holds"] is (lower <= ratio <= upper)
    assert r["alpha_ok"] is (params["alpha"] >= h(ratio))
    assert r["detectable"] is (r["holds"] and r["alpha_ok"])


def test_theorem_fails_when_false_alarms_dominate():
    r = detectability(pd=0.8, pf=0.1, lam=1, cells=9, rho=0.9, alpha=0.4)
    assert r["lower"] > r["ratio"] and r["holds"] is False and r["detectable"] is False


def test_the_corollary_is_the_papers_claim_not_the_exact_check():
    # The case: p_f = 0, C = 9, rho = 0.5, alpha = 0.4 (delta = 0.0794), rho/C = 0.0556: the
    # corollary's alpha > h(rho/C) = 0.31 holds, but the right side of eq_supermartingale is
    # rho delta / (delta (1-p_d) + 1 - delta) = 0.5 * 0.0794 / (0.0794 * 0.2 + 0.9206) = 0.0424 < rho/C.
    r = detectability(pd=0.8, pf=0.0, lam=1, cells=9, rho=0.5, alpha=0.4)
    delta = bisect_delta(0.4)
    assert r["upper"] == pytest.approx(0.5 * delta / (delta * 0.2 + 1 - delta), rel=1e-12)
    assert r["upper"] < r["ratio"] and r["holds"] is False
    assert r["corollary"] is True and r["detectable"] is False


def test_corollary_no_false_alarm():
    # p_f = 0, C = 5 > 1, alpha = 0.9 > h(0.1): detectable by the Corollary, and by the exact check.
    r = detectability(pd=0.7, pf=0.0, lam=1, cells=5, rho=0.5, alpha=0.9)
    assert r["lower"] == 0.0 and r["corollary"] is True and r["detectable"] is True
    # The Corollary needs C > 1.
    r = detectability(pd=0.7, pf=0.0, lam=1, cells=1, rho=0.5, alpha=0.9)
    assert r["corollary"] is False
    # ... and alpha strictly above h(rho / C): at equality it does not apply, and here
    # eq_supermartingale fails (upper = 0.05 / 0.93 < 0.1), so nothing is claimed.
    ratio_entropy = detectability(pd=0.7, pf=0.0, lam=1, cells=5, rho=0.5, alpha=0.5)["h_ratio"]
    r = detectability(pd=0.7, pf=0.0, lam=1, cells=5, rho=0.5, alpha=ratio_entropy)
    assert r["alpha_ok"] is True and r["corollary"] is False and r["holds"] is False and r["detectable"] is False


# ---------------------------------------------------------------- the CLI

ARGS = ["--pd", "0.9", "--pf", "0.01", "--lam", "2", "--cells", "12", "--rho", "1.0", "--alpha", repr(h(0.1))]


def test_cli_json(cli):
    code, out, err = cli("detectability", *ARGS, "--json")
    assert code == 0, err
    result = json.loads(out)
    for key in ("delta", "lower", "ratio", "upper", "holds", "alpha_ok", "detectable"):
        assert key in result
    for key in ("holds", "alpha_ok", "detectable"):
        assert isinstance(result[key], bool)
    assert result == pytest.approx(detectability(pd=0.9, pf=0.01, lam=2, cells=12, rho=1.0, alpha=h(0.1)))
    assert result["delta"] == pytest.approx(0.1, abs=1e-12) and result["detectable"] is True


def test_cli_human_output(cli):
    code, out, err = cli("detectability", *ARGS)
    assert code == 0, err
    assert "0.1" in out and "eq_supermartingale holds:           True" in out
    assert "exact check (this project):         detectable (Theorem homogeneous, sufficient only)" in out
    assert "Corollary" not in out  # only shown for p_f = 0
    code, out, _ = cli("detectability", "--pd", "0.7", "--pf", "0", "--lam", "1", "--cells", "5", "--rho", "0.5",
                       "--alpha", "0.9")
    assert code == 0 and "paper's claim (Corollary, p_f = 0): detectable (its proof is wrong" in out
    assert "-0" not in out
    # where they differ, each is printed under its own label
    code, out, _ = cli("detectability", "--pd", "0.8", "--pf", "0", "--lam", "1", "--cells", "9", "--rho", "0.5",
                       "--alpha", "0.4")
    assert code == 0
    assert "exact check (this project):         not certified" in out
    assert "paper's claim (Corollary, p_f = 0): detectable" in out


@pytest.mark.parametrize(
    ("change", "name"),
    [
        (("--pd", "1.5"), "--pd"),
        (("--pf", "-0.1"), "--pf"),
        (("--pf", "0.95"), "--pf"),  # p_f >= p_d
        (("--rho", "1.2"), "--rho"),
        (("--rho", "0"), "--rho"),  # Assumption homogeneous: rho > 0
        (("--lam", "0"), "--lam"),
        (("--cells", "0"), "--cells"),
        (("--alpha", "0"), "--alpha"),
        (("--alpha", "1"), "--alpha"),
        (("--alpha", "nan"), "--alpha"),
        (("--pd", "abc"), "--pd"),
        (("--lam", "1.5"), "--lam"),
    ],
)
def test_cli_bad_input(cli, change, name):
    args = list(ARGS)
    i = args.index(change[0])
    args[i + 1] = change[1]
    code, out, err = cli("detectability", *args)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert name in err


def test_cli_missing_argument(cli):
    code, out, err = cli("detectability", "--pd", "0.9")
    assert code == 2 and err.count("\n") == 1 and "--pf" in err


def test_empirical_rho_from_steps():
    from common.model.detection import empirical_rho

    steps = [
        # r_s = 1 on 4 x 4: (0, 0) covers 4 cells, (0, 1) covers 6 including those 4.
        {"searchers": [{"pos": [0, 0]}, {"pos": [0, 1]}], "target": [1, 1]},  # covered; 6 cells, lambda 10/6
        {"searchers": [{"pos": [0, 0]}, {"pos": [3, 3]}], "target": [2, 1]},  # not covered; 8 cells, lambda 1
    ]
    r = empirical_rho(steps, sensing_radius=1, shape=(4, 4))
    assert r["rho"] == 0.5 and r["steps"] == 2
    assert r["cells"] == pytest.approx((6 + 8) / 2)
    assert r["lam"] == pytest.approx((10 / 6 + 1) / 2)
    assert empirical_rho([], sensing_radius=1, shape=(4, 4))["rho"] == 0.0


def test_empirical_rho_equals_the_coverage_counts_on_the_grid():
    import numpy as np

    from common.model.detection import empirical_rho
    from common.model.geometry import coverage_count

    rng = np.random.default_rng(5)
    shape = (6, 7)
    steps = [{"searchers": [{"pos": [int(rng.integers(6)), int(rng.integers(7))]} for _ in range(int(rng.integers(1, 5)))],
              "target": [int(rng.integers(6)), int(rng.integers(7))]} for _ in range(300)]
    counts = [coverage_count([tuple(s["pos"]) for s in step["searchers"]], 2, shape) for step in steps]
    r = empirical_rho(steps, sensing_radius=2, shape=shape)
    assert r["rho"] == sum(bool(c[tuple(st["target"])]) for c, st in zip(counts, steps)) / 300
    assert r["cells"] == sum(float((c > 0).sum()) for c in counts) / 300
    assert r["lam"] == sum(float(c[c > 0].mean()) for c in counts) / 300  # bit for bit: exact integer counts


def test_rho_zero_claims_nothing():
    # With p_f = 0 and rho = 0 both sides of eq_supermartingale are 0, so it "holds",
    # but Assumption homogeneous (rho > 0) fails and no detectability follows.
    r = detectability(pd=0.9, pf=0.0, lam=1, cells=4, rho=0.0, alpha=0.5)
    assert r["holds"] is True and r["corollary"] is False and r["detectable"] is False
