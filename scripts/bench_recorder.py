"""The recorder alone: CPU ms per step of :class:`common.recording.recorder.Recorder`, by part, and its floors.

``python scripts/bench_recorder.py --set grid=[10,10] --set searchers.count=3 --steps 300`` runs
``mts sim``'s model once without recording, keeps its step records and lookahead values, then logs them
``--repeat`` times through a fresh Recorder into a temporary file and prints one JSON line a repeat, in
CPU ms of the logging thread per step (the machine may be shared: CPU, not wall): the step calls
(``step_ms``), the journal writes (``journal_ms``), the checkpoints (``checkpoint_ms``: columns to
rerun every 128 steps, the journal's rotation), the close, their sum (``cost``: the recorder's own
counters, as ``mts sim`` reports them), the process's CPU over the same calls (``process_cpu_ms_per_step``:
rerun's own threads too), the rerun calls per step, the bytes of the file per step;
and two floors: ``write_floor_ms``, a bare ``os.write`` of each step's journal record to a file, and
``searcher_ms`` / ``searcher_write_floor_ms``, searcher 0's part as a member of ``mts run`` records it
(journal only) against a bare ``os.write`` of its records.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.contract import configfile
from common.model.sim import Simulation
from common.runtime.tables import target_value
from common.runtime.warmup import warm_up


def records(config: dict) -> list[tuple[dict, dict]]:
    from common.recording.recorder import move_values

    sim = Simulation(config, target_value(config, quiet=True))
    seen = {sid: s.last_values for sid, s in sim.searchers.items()}
    prev = {sid: s.position for sid, s in sim.searchers.items()}
    out = []
    for step in sim.records():
        if step["type"] != "step":
            continue
        values = {}
        for sid, s in sim.searchers.items():
            fresh = s.last_values is not None and s.last_values is not seen[sid]
            values[sid] = move_values(prev[sid], s.last_values, config=config) if fresh else None
            seen[sid], prev[sid] = s.last_values, s.position
        out.append((step, values))
    return out


def _write_floor(tmp: Path, chunks: list[bytes]) -> float:
    """CPU ms per chunk of a bare ``os.write`` of each chunk to a fresh file (what a journal write cannot go below)."""
    fd = os.open(tmp / "floor", os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        cpu = time.thread_time()
        for chunk in chunks:
            os.write(fd, chunk)
        return 1e3 * (time.thread_time() - cpu) / max(len(chunks), 1)
    finally:
        os.close(fd)


def measure(config: dict, steps: list[tuple[dict, dict]]) -> dict:
    from common.recording import recorder
    from common.recording.recorder import Recorder

    with tempfile.TemporaryDirectory(prefix="mts-recbench-") as tmp:
        tmp = Path(tmp)
        path = tmp / "sim.rrd"
        rec = Recorder(path, recording_id="bench", role="sim", config=config)
        rec.open()  # rerun imported and the static data sent before the first step, as mts sim does
        calls = {"n": 0}
        for name in ("log", "send_columns"):
            original = getattr(rec.stream, name)

            def counted(*a, _f=original, **k):
                calls["n"] += 1
                return _f(*a, **k)
            setattr(rec.stream, name, counted)
        calls["n"] = 0
        spent = {"step": 0.0, "flush": 0.0, "checkpoint": 0.0}
        checkpoint = rec.checkpoint

        def timed_checkpoint():
            cpu = time.thread_time()
            checkpoint()
            spent["checkpoint"] += time.thread_time() - cpu
        rec.checkpoint = timed_checkpoint
        journal = []
        framed = recorder._framed

        def keep(record, _f=framed):
            data = _f(record)
            journal.append(data)
            return data
        recorder._framed = keep
        process0 = time.process_time()
        try:
            for step, values in steps:
                cpu = time.thread_time()
                rec.sim_step(step, values=values)
                mid = time.thread_time()
                rec.flush()
                spent["step"] += mid - cpu
                spent["flush"] += time.thread_time() - mid
            in_flushes = spent["checkpoint"]
            cpu = time.thread_time()
            rec.close()
            close_s = time.thread_time() - cpu
            process_s = time.process_time() - process0
        finally:
            recorder._framed = framed
        n = len(steps)
        out = {"step_ms": 1e3 * spent["step"] / n, "journal_ms": 1e3 * (spent["flush"] - in_flushes) / n,
               "checkpoint_ms": 1e3 * in_flushes / n, "close_ms": 1e3 * close_s,
               "cost_cpu_ms_per_step": rec.cost()["cpu_ms_per_step"],
               # the whole process: rerun's own threads (encoding, writing) besides the logging thread
               "process_cpu_ms_per_step": 1e3 * process_s / n, "calls_per_step": calls["n"] / n,
               "kb_per_step": os.path.getsize(path) / n / 1e3,
               "write_floor_ms": _write_floor(tmp, journal)}
        # searcher 0 as a member of mts run records it: its step call and journal write, no rerun
        sid = steps[0][0]["searchers"][0]["id"]
        member = Recorder(tmp / "searcher.rrd", recording_id="bench", role="searcher", role_id=sid, config=config,
                          checkpoint_steps=None)
        journal.clear()
        recorder._framed = keep
        try:
            for step, values in steps:
                pos = next(s["pos"] for s in step["searchers"] if s["id"] == sid)
                member.searcher_step(step["t"], searcher_id=sid, position=pos, values=values.get(sid))
                member.flush()
        finally:
            recorder._framed = framed
        member.close()
        out["searcher_ms"] = member.cost()["cpu_ms_per_step"]
        out["searcher_write_floor_ms"] = _write_floor(tmp, journal)
        return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], dest="sets")
    parser.add_argument("--steps", type=int, default=128)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    config = configfile.load(None, overrides=[*args.sets, f"max_steps={args.steps}", "alpha=1e-6"])
    warm_up()
    steps = records(config)
    for _ in range(args.repeat):
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v
                          for k, v in measure(config, steps).items()}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
