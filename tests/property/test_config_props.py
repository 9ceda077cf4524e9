"""A resolved config is a fixed point of resolve (a trace header's config can be fed back in)."""

from __future__ import annotations

from hypothesis import assume, given
from hypothesis import strategies as st

from common.model.config import resolve


@st.composite
def overrides(draw):
    rows, cols = draw(st.integers(1, 30)), draw(st.integers(1, 30))
    out = [f"grid=[{rows},{cols}]", f"sensing_radius={draw(st.integers(0, 4))}", f"seed={draw(st.integers(0, 2**31))}",
           f"alpha={draw(st.floats(0.01, 0.99))!r}",
           f'searcher_policy="{draw(st.sampled_from(["lookahead", "greedy", "max_coverage"]))}"']
    if draw(st.booleans()):
        pf = draw(st.floats(0.0, 0.9))
        pd = draw(st.floats(pf, 1.0, exclude_min=True))
        assume(pf < pd)
        out += [f"searchers.count={draw(st.integers(1, 6))}", f"searchers.pd={pd!r}", f"searchers.pf={pf!r}"]
    else:
        ids = draw(st.lists(st.integers(0, 99), min_size=1, max_size=4, unique=True))
        each = ",".join(f"{{id={i},pd=0.9,pf={0.1 * (k % 3)!r}}}" for k, i in enumerate(ids))
        out.append(f"searchers.each=[{each}]")
    return out


@given(overrides=overrides())
def test_resolve_is_idempotent(overrides):
    cfg = resolve(overrides=overrides)
    assert resolve(cfg) == cfg
    assert [s["id"] for s in cfg["searchers"]] == sorted(s["id"] for s in cfg["searchers"])
