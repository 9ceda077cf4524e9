"""Trace format (docs/contracts.md, "Trace": a contract): header, step and end records, summary.json; and
their consistency."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.cli.sim import run_sim
from common.contract.trace import read_trace
from common.errors import DecodeError
from common.model.belief import entropy, fuse_report, transition
from common.model.geometry import chebyshev, coverage_cells

HEADER_CONFIG_KEYS = {
    "grid", "sensing_radius", "searcher_mobility", "target_mobility", "alpha", "initial_belief", "searchers",
    "max_steps", "seed", "searcher_policy", "target_policy",
}
STEP_KEYS = {"type", "t", "searchers", "target", "prior", "posterior", "pi_next", "entropy", "max_cell_entropy",
             "peak", "detected"}
END_KEYS = {"type", "steps", "detected_at", "correct"}


@pytest.fixture
def run(tiny_config, tmp_path):
    cfg = tiny_config("grid=[4,5]", "searchers.count=2", "max_steps=12", 'target_policy="random"', seed=2)
    out = tmp_path / "run"
    out.mkdir()
    summary = run_sim(cfg, out)
    return cfg, out, summary


def is_cell(x, shape) -> bool:
    return (isinstance(x, list) and len(x) == 2 and all(type(v) is int for v in x)
            and 0 <= x[0] < shape[0] and 0 <= x[1] < shape[1])


def is_grid(x, shape) -> bool:
    return (isinstance(x, list) and len(x) == shape[0]
            and all(isinstance(r, list) and len(r) == shape[1] and all(type(v) is float for v in r) for r in x))


def test_every_line_is_one_json_object(run):
    _, out, _ = run
    text = (out / "trace.jsonl").read_text()
    assert text.endswith("\n")
    lines = text.splitlines()
    kinds = [json.loads(line)["type"] for line in lines]
    assert kinds[0] == "header" and kinds[-1] == "end" and set(kinds[1:-1]) == {"step"}


def test_header_record(run):
    cfg, out, _ = run
    header, _, _ = read_trace(out / "trace.jsonl")
    assert header["type"] == "header" and header["version"] == 1
    assert set(header["config"]) >= HEADER_CONFIG_KEYS
    assert header["config"] == cfg  # every resolved parameter
    c = header["config"]
    assert c["grid"] == [4, 5] and isinstance(c["alpha"], float) and isinstance(c["seed"], int)
    assert all(set(s) == {"id", "pd", "pf"} for s in c["searchers"])


def test_step_records(run):
    cfg, out, _ = run
    _, steps, end = read_trace(out / "trace.jsonl")
    shape = tuple(cfg["grid"])
    size = 2 * cfg["target_mobility"] + 1
    assert [s["t"] for s in steps] == list(range(len(steps)))
    for step in steps:
        assert set(step) >= STEP_KEYS, STEP_KEYS - set(step)
        assert type(step["t"]) is int and is_cell(step["target"], shape)
        assert is_grid(step["prior"], shape) and is_grid(step["posterior"], shape)
        pi = np.array(step["pi_next"])
        assert pi.shape == (size, size) and np.all(pi >= 0) and pi.sum() == pytest.approx(1.0, abs=1e-12)
        assert type(step["entropy"]) is float and type(step["max_cell_entropy"]) is float
        assert step["peak"] is None or is_cell(step["peak"], shape)
        assert type(step["detected"]) is bool
        assert [s["id"] for s in step["searchers"]] == [s["id"] for s in cfg["searchers"]]
        for s in step["searchers"]:
            assert {"id", "pos", "obs"} <= set(s) and is_cell(s["pos"], shape)
            assert s["obs"] is None or all(
                isinstance(o, list) and len(o) == 3 and all(type(v) is int for v in o) and o[2] in (0, 1)
                for o in s["obs"]
            )
    assert set(end) == END_KEYS


def test_steps_follow_the_model(run):
    """Each step's numbers are what the model gives for the recorded reports (full float precision)."""
    cfg, out, _ = run
    _, steps, end = read_trace(out / "trace.jsonl")
    shape = tuple(cfg["grid"])
    sensors = {s["id"]: (s["pd"], s["pf"]) for s in cfg["searchers"]}
    assert np.array_equal(np.array(steps[0]["prior"]), np.full(shape, cfg["initial_belief"]))
    for before, step in zip([None, *steps], steps):
        post = np.array(step["prior"])
        for s in step["searchers"]:
            cells = [(r, c) for r, c, _ in s["obs"]]
            assert cells == list(coverage_cells(tuple(s["pos"]), cfg["sensing_radius"], shape))
            pd, pf = sensors[s["id"]]
            post = fuse_report(post, cells, [o for _, _, o in s["obs"]], pd=pd, pf=pf)
            if before is not None:
                old = next(p["pos"] for p in before["searchers"] if p["id"] == s["id"])
                assert chebyshev(tuple(old), tuple(s["pos"])) <= cfg["searcher_mobility"]
        assert np.array_equal(post, np.array(step["posterior"]))
        assert step["entropy"] == float(entropy(post).sum())
        assert step["max_cell_entropy"] == float(entropy(post).max())
        if before is not None:
            assert chebyshev(tuple(before["target"]), tuple(step["target"])) <= cfg["target_mobility"]
            assert np.array_equal(
                np.array(step["prior"]), transition(np.array(before["posterior"]), np.array(before["pi_next"]))
            )
    assert end["steps"] == len(steps)
    assert [s["detected"] for s in steps] == [False] * (len(steps) - 1) + [end["detected_at"] is not None]
    if end["detected_at"] is not None:
        assert end["detected_at"] == steps[-1]["t"]
        assert end["correct"] == (steps[-1]["peak"] == steps[-1]["target"])
    else:
        assert end["correct"] is None and end["steps"] == cfg["max_steps"]


def test_summary_json(run):
    _, out, summary = run
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    _, _, end = read_trace(out / "trace.jsonl")
    assert {k: v for k, v in end.items() if k != "type"} == {k: on_disk[k] for k in ("steps", "detected_at", "correct")}
    assert isinstance(on_disk["wall_s"], float) and on_disk["wall_s"] >= 0
    assert len(on_disk["processes"]) == 1
    assert set(on_disk["processes"][0]) >= {"role", "id", "pid", "exit_code"}
    assert set(on_disk["messages"]) >= {"sent", "received", "dropped", "rejected", "late"}


def test_read_trace_refuses_garbage(tmp_path):
    path = tmp_path / "t.jsonl"
    path.write_text('{"type":"step","t":0}\n')
    with pytest.raises(DecodeError, match="no header"):
        read_trace(path)
    path.write_text('{"type":"header","version":1,"config":{}}\nnot json\n')
    with pytest.raises(DecodeError, match=":2:"):
        read_trace(path)
    path.write_text('{"type":"header","version":1,"config":{}}\n{"type":"step","t":0')  # a partial last line
    header, steps, end = read_trace(path)
    assert header["version"] == 1 and steps == [] and end is None


def test_summary_records_how_the_lookahead_expectation_was_taken(tiny_config, tmp_path):
    for bound, expected in ((1, "monte_carlo"), (4096, "exact")):
        cfg = tiny_config('searcher_policy="lookahead"', f"lookahead.max_outcomes={bound}", "lookahead.mc_samples=4",
                          "max_steps=3", "grid=[4,4]", "searchers.count=1", "beta=0", "epsilon=0")
        out = tmp_path / str(bound)
        out.mkdir()
        assert run_sim(cfg, out)["lookahead_expectation"] == expected
