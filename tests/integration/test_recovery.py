"""Recovery between real processes: a run under message loss on every channel is the clean run, byte for byte."""

from __future__ import annotations

import json
import subprocess

import pytest

from common.contract.trace import read_trace, step_lines

from .conftest import RUN_TIMEOUT_S, mts, set_args

pytestmark = pytest.mark.integration

# E1's grid and team with the lookahead (neighbours, coverage, negotiation-free), long enough that every channel
# loses messages, with a tiny alpha so that no early detection ends it.
SCENE = ("grid=[10,10]", "searchers.count=3", "alpha=1e-6", "max_steps=40")
LOSS = "".join(f"[messages.{channel}]\ndrop = {{drop}}\nduplicate = 0.1\nreorder = 0.1\n"
               for channel in ("belief", "coverage", "report", "sense"))


def _run(tmp_path, name: str, *extra: str, faults: str | None = None, secure=None) -> tuple[list[str], dict, list]:
    out = tmp_path / name
    args = ["--quiet", "--no-record", "--out", str(out), "--seed", "3", *set_args(*SCENE, *extra)]
    if secure is not None:
        args += ["--secure", str(secure)]
    if faults is not None:
        path = tmp_path / f"{name}.toml"
        path.write_text(faults)
        args += ["--faults", str(path)]
    run = subprocess.run(mts("run", *args), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr[-3000:]
    _, steps, _ = read_trace(out / "trace.jsonl")
    return step_lines(out / "trace.jsonl"), json.loads((out / "summary.json").read_text()), steps


@pytest.mark.parametrize("drop", [0.3, 0.5])
def test_a_run_that_loses_messages_on_every_channel_is_the_clean_run(drop, tmp_path):
    clean, clean_summary, _ = _run(tmp_path, "clean")
    lossy, summary, steps = _run(tmp_path, "lossy", faults=LOSS.format(drop=drop))
    assert lossy == clean
    m = summary["messages"]
    assert m["dropped"] > 0 and m["asked"] > 0 and m["recovered"] > 0
    assert all(entry["obs"] is not None for step in steps for entry in step["searchers"])  # nothing went missing
    # a clean run has next to nothing to recover (an early ask's answer may come before the publication)
    assert 10 * clean_summary["messages"]["recovered"] <= m["recovered"]
    # the receivers asked for copies (common.net.recovery.LossMeter), and a clean run for next to none
    assert m["copies"] > 0 and 10 * clean_summary["messages"]["copies"] <= m["copies"]


def test_without_recovery_a_lost_report_is_missing_evidence(tmp_path):
    faults = "[messages.report]\ndrop = 0.3\n"
    lines, summary, steps = _run(tmp_path, "off", "network.recover=false", "network.deadline_ms=100", faults=faults)
    missing = sum(entry["obs"] is None for step in steps for entry in step["searchers"])
    assert missing > 0
    assert summary["messages"]["asked"] == 0 and summary["messages"]["recovered"] == 0
    clean, _, _ = _run(tmp_path, "clean", "network.recover=false", "network.deadline_ms=100")
    assert lines != clean


def test_recovery_works_in_secure_mode_under_its_access_rules(tmp_path):
    """Each searcher may answer asks only on its own keys and ask only for its own belief and mailbox: enough."""
    folder = tmp_path / "creds"
    init = subprocess.run(mts("security", "init", str(folder), "--searchers", "3"), capture_output=True, text=True,
                          timeout=120)
    assert init.returncode == 0, init.stderr
    clean, _, _ = _run(tmp_path, "clean")
    lossy, summary, _ = _run(tmp_path, "secure", faults=LOSS.format(drop=0.3), secure=folder)
    assert lossy == clean and summary["messages"]["recovered"] > 0


@pytest.mark.parametrize("victim", ['role = "searcher"\nid = 1', 'role = "target"', 'role = "server"'])
def test_a_role_cut_off_for_a_while_changes_nothing_with_recovery(victim, tmp_path):
    """[[process]] partition_at_step + partition_ms: everything the role sends and receives is lost for 300 ms,
    well inside the deadline; asked again once the cut ends, every message comes, and the trace is the clean one."""
    clean, _, _ = _run(tmp_path, "clean")
    cut, summary, _ = _run(tmp_path, "cut", faults=f"[[process]]\n{victim}\npartition_at_step = 5\npartition_ms = 300\n")
    assert cut == clean
    [line] = summary["process_faults"]
    assert "cut" in line and "off from everyone for 300 ms" in line
    assert summary["messages"]["dropped"] > 0 and summary["messages"]["recovered"] > 0
