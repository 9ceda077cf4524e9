"""``mts run`` (N + 2 OS processes over zenoh) and ``mts sim`` give byte-identical step lines."""

from __future__ import annotations

import json
import subprocess

import pytest

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import read_trace, step_lines
from common.model.neighbours import radii_of
from common.runtime.launcher import PEER_MESH_MAX, member_link

from .conftest import FAST_TRAINING, RUN_TIMEOUT_S, mts, set_args

pytestmark = pytest.mark.integration

HETERO_3 = "searchers=[{id=0,pd=0.9,pf=0.05},{id=2,pd=0.7,pf=0.2},{id=5,pd=0.8,pf=0.1}]"
HETERO_6 = ("searchers=[{id=0,pd=0.9,pf=0.1},{id=1,pd=0.8,pf=0.1},{id=2,pd=0.9,pf=0.1},{id=3,pd=0.8,pf=0.1},"
            "{id=4,pd=0.7,pf=0.2},{id=7,pd=0.8,pf=0.2}]")
HETERO_5 = ("searchers=[{id=0,pd=0.9,pf=0.1},{id=1,pd=0.8,pf=0.1},{id=2,pd=0.9,pf=0.1},{id=3,pd=0.8,pf=0.1},"
            "{id=4,pd=0.7,pf=0.2}]")

# Every searcher policy, every target policy, m = 2..6, homogeneous and heterogeneous teams,
# negotiation rounds K = 0, 1, 2: each value at least once, not the full product.
CASES = {
    "m2-lookahead-learned": ("grid=[5,5]", "searchers.count=2", "max_steps=25"),
    "m3-hetero-greedy-random": ("grid=[6,6]", HETERO_3, "searcher_policy=\"greedy\"", "target_policy=\"random\"",
                                "max_steps=25"),
    "m4-maxcov-maxdist": ("grid=[6,6]", "searchers.count=4", "searcher_policy=\"max_coverage\"",
                          "target_policy=\"max_distance\"", "max_steps=25"),
    "m5-hetero-lookahead-maxdist": ("grid=[6,6]", HETERO_5, "target_policy=\"max_distance\"", "max_steps=15"),
    "m6-lookahead-random": ("grid=[6,6]", "searchers.count=6", "target_policy=\"random\"", "max_steps=15"),
    "m3-K1-lookahead-learned": ("grid=[6,6]", "searchers.count=3", "negotiation_rounds=1", "max_steps=20"),
    "m3-K2-maxcov-learned": ("grid=[5,5]", "searchers.count=3", "negotiation_rounds=2",
                             "searcher_policy=\"max_coverage\"", "max_steps=20", "searchers.pf=0.2"),
    # at scale, where protocol v2 cuts: every searcher has a few neighbours and a window of the belief
    "m16-64x64-lookahead-learned": ("grid=[64,64]", "searchers.count=16", "max_steps=12", "alpha=1e-6"),
    "m6-24x24-hetero-K1-maxdist": ("grid=[24,24]", HETERO_6, "negotiation_rounds=1",
                                   "target_policy=\"max_distance\"", "max_steps=20", "alpha=1e-6"),
    "m8-32x32-greedy-random": ("grid=[32,32]", "searchers.count=8", "searcher_policy=\"greedy\"",
                               "target_policy=\"random\"", "max_steps=20", "alpha=1e-6"),
    # the categorical belief (docs/modelling.md, "The categorical belief"): the server's one distribution, the
    # searchers' windows of it, a heterogeneous team; at scale with windows and a negotiation round; the
    # expected-peak baseline (docs/modelling.md, "Baselines") on it
    "m3-hetero-categorical-learned": ("grid=[6,6]", HETERO_3, "belief_model=\"categorical\"", "max_steps=25",
                                      "alpha=0.05"),
    "m6-24x24-categorical-K1-greedy": ("grid=[24,24]", HETERO_6, "belief_model=\"categorical\"",
                                       "negotiation_rounds=1", "searcher_policy=\"greedy\"", "max_steps=20",
                                       "alpha=1e-6"),
    "m4-expected_peak-categorical-maxdist": ("grid=[8,8]", "searchers.count=4", "searcher_policy=\"expected_peak\"",
                                             "belief_model=\"categorical\"", "target_policy=\"max_distance\"",
                                             "max_steps=25", "alpha=0.05"),
}


def _sim(assignments, out) -> None:
    config = configfile.load(None, overrides=[*FAST_TRAINING, *assignments], seed=3)
    out.mkdir()
    run_sim(config, out)


@pytest.mark.parametrize("case", sorted(CASES))
def test_run_matches_sim(case, tmp_path):
    assignments = CASES[case]
    _sim(assignments, tmp_path / "sim")
    run = subprocess.run(
        mts("run", "--quiet", "--out", str(tmp_path / "run"), "--seed", "3", *set_args(*assignments)),
        capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
    )
    assert run.returncode == 0, run.stderr
    sim_lines = step_lines(tmp_path / "sim" / "trace.jsonl")
    run_lines = step_lines(tmp_path / "run" / "trace.jsonl")
    assert len(run_lines) == len(sim_lines) > 0
    assert run_lines == sim_lines

    header, steps, end = read_trace(tmp_path / "run" / "trace.jsonl")
    _, _, sim_end = read_trace(tmp_path / "sim" / "trace.jsonl")
    assert header["mode"] == "run" and end == sim_end
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    ids = [s["id"] for s in header["config"]["searchers"]]
    assert sorted(p["id"] for p in summary["processes"] if p["role"] == "searcher") == ids
    assert {p["role"] for p in summary["processes"]} == {"server", "target", "searcher"}
    assert all(p["exit_code"] == 0 for p in summary["processes"])
    assert summary["steps"] == end["steps"] and summary["detected_at"] == end["detected_at"]
    assert summary["wall_s"] > 0
    messages = summary["messages"]
    # nothing invalid; each copy that came twice (dropped as a duplicate, or late once its step was over) is
    # explained by an ask made before the publication came: an ask brings two copies more at most (its answer;
    # or, for a belief the server sends the target again, that belief and the truth the target sends again), or
    # by a copy a receiver asked for (none in a clean run, but on a machine so loaded that answers overtake
    # publications again and again)
    assert messages["rejected"] == 0
    assert messages["late"] + messages["dropped"] <= 2 * messages["asked"] + messages["copies"]
    # every searcher reported every step: one report per searcher and step at least
    assert messages["sent"] >= len(ids) * len(steps)
    # protocol v2: a searcher receives its window of the belief, not the grid (bytes per step, with 200 bytes
    # a message for the rest: keys are not counted, only payloads)
    _, window_radius = radii_of(header["config"])
    rows, cols = header["config"]["grid"]
    window_bytes = 8 * min(rows, 2 * window_radius + 1) * min(cols, 2 * window_radius + 1)
    for path in (tmp_path / "run" / "logs").glob("searcher-*.stats.json"):
        stats = json.loads(path.read_text())
        counts = stats["messages"]
        # (and one window more for each belief it asked for again: an early ask's answer is a second copy; and for
        # each copy sent)
        assert counts["bytes_received"] <= (len(steps) + counts["asked"] + messages["copies"]) * window_bytes \
            + 200 * counts["received"], path.name
        # a small team links as a mesh of peers, a big one (more than 8 members) as clients of the router
        assert stats["zenoh_mode"] == ("client" if len(ids) + 1 > PEER_MESH_MAX else "peer"), path.name
        assert member_link(len(ids)) == ("client" if stats["zenoh_mode"] == "client" else "auto")
