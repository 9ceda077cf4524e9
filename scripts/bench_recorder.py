"""The recorder alone: ms per step and per rerun call of :class:`common.recording.recorder.Recorder`.

``python scripts/bench_recorder.py --set grid=[10,10] --set searchers.count=3 --steps 128`` runs
``mts sim``'s model once without recording, keeps its step records and lookahead values, then logs them
``--repeat`` times through a fresh Recorder into a temporary file and prints, per step: the wall ms of
the step calls, of the flushes, the rerun calls made, the µs per call and the bytes of the file.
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


def measure(config: dict, steps: list[tuple[dict, dict]], *, flush_every: int) -> dict:
    from common.recording.recorder import Recorder

    with tempfile.TemporaryDirectory(prefix="mts-recbench-") as tmp:
        path = Path(tmp) / "sim.rrd"
        rec = Recorder(path, recording_id="bench", role="sim", config=config)
        rec.open()  # rerun imported and the static data sent before the steps, as mts sim does
        calls = {"n": 0}
        for name in ("log", "send_columns"):
            original = getattr(rec.stream, name)

            def counted(*a, _f=original, **k):
                calls["n"] += 1
                return _f(*a, **k)
            setattr(rec.stream, name, counted)
        calls["n"] = 0
        step_s = flush_s = 0.0
        for i, (step, values) in enumerate(steps):
            t0 = time.perf_counter()
            rec.sim_step(step, values=values)
            t1 = time.perf_counter()
            if (i + 1) % flush_every == 0:
                rec.flush()
            step_s += t1 - t0
            flush_s += time.perf_counter() - t1
        t0 = time.perf_counter()
        rec.close()
        close_s = time.perf_counter() - t0
        n = len(steps)
        return {"step_ms": 1e3 * step_s / n, "flush_ms": 1e3 * flush_s / n, "close_ms": 1e3 * close_s,
                "calls_per_step": calls["n"] / n, "us_per_call": 1e6 * step_s / max(calls["n"], 1),
                "kb_per_step": os.path.getsize(path) / n / 1e3, "recorder_cost": rec.cost()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], dest="sets")
    parser.add_argument("--steps", type=int, default=128)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--flush-every", type=int, default=1)
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    config = configfile.load(None, overrides=[*args.sets, f"max_steps={args.steps}", "alpha=1e-6"])
    warm_up()
    steps = records(config)
    for _ in range(args.repeat):
        print(json.dumps(measure(config, steps, flush_every=args.flush_every)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
