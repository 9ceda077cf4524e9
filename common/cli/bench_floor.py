"""The protocol floor (``mts bench`` row ``floor-10x10-m3``): what the wire protocol alone costs here.

N + 2 bare processes, a server, N searchers and a target, open the roles' zenoh
sessions (:mod:`common.net.node`: the same router and peers, publishers, inbox
and queries) and play an E1 step in the order of the real roles, with real
encoded messages (:mod:`common.contract.messages`, the run's shapes):

- the server broadcasts ``b(t)``, then spends the sim row's trace time;
- a searcher, on ``b(t)``, waits for its peers' coverage of ``t - 1``, spends the
  sim row's decision time per searcher, queries the target's presence, then
  publishes its report and its coverage;
- the target, on ``b(t)``, publishes its truth and answers the queries of ``t``;
- the server, once every report and the truth of ``t`` are in, spends the rest of
  the sim row's model time per step (fusion, prediction, and the target's move,
  which in a real run overlaps the decisions), then broadcasts ``b(t + 1)``.

"Spends" is a busy loop until this thread has used that much CPU time, holding
the GIL as the model's kernels do. Receivers read only ``t`` from a payload: no
validation, no counters of bad input, no model, no trace. Since ``mts run`` sends
the same messages through the same layer and does all that work besides, the row
is a lower bound for ``mts run`` on this machine, and its ratio over the sim row
the best ``mts run``'s ratio could be here without fewer messages per step or
more CPUs.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace

import msgpack
import numpy as np

from common.contract.keys import Keys
from common.contract.messages import Belief, Coverage, Report, SenseQuery, SenseReply, Stop, Truth
from common.errors import RunError
from common.model.agents import geometry_of, initial_positions
from common.net.node import Liveliness, Node, Request, Sample
from common.net.session import listen_locators, open_member_session, open_session

READY_TIMEOUT_S = 60.0
QUERY_TIMEOUT_S = 5.0


def spend(ms: float) -> None:
    """Busy-loop until this thread has used ``ms`` more milliseconds of CPU time."""
    end = time.thread_time() + ms / 1e3
    while time.thread_time() < end:
        pass


def _t(payload: bytes) -> int:
    return int(msgpack.unpackb(payload)["t"])


class _Step:
    """The messages of one step with the run's shapes (``at(t)`` re-stamps them)."""

    def __init__(self, config: dict):
        geo = geometry_of(config)
        self.ids = [s["id"] for s in config["searchers"]]
        self.start = initial_positions(config)
        rows, cols = geo.shape
        side = 2 * geo.target_mobility + 1
        self.belief = Belief(t=0, prior=np.full((rows, cols), 1.0 / (rows * cols)),
                             pi=np.full((side, side), 1.0 / side**2), deadline_ms=config["network"]["deadline_ms"],
                             members=tuple(self.ids), positions=tuple((j, *self.start[j]) for j in self.ids))
        r = geo.sensing_radius
        self.cells = tuple((rows // 2 + dr, cols // 2 + dc) for dr in range(-r, r + 1) for dc in range(-r, r + 1))


def _server(args, keys: Keys, step: _Step, work: dict) -> dict:
    with open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True) as session:
        node = Node(session, keys, name="floor server")
        node.subscribe(keys.report_all, "report")
        node.subscribe(keys.truth, "truth")
        node.watch_alive()
        print("ready", listen_locators(session)[0], flush=True)
        alive, give_up = set(), time.monotonic() + READY_TIMEOUT_S
        while len(alive) < len(step.ids) + 1:
            event = node.next_event(max(give_up - time.monotonic(), 0.0))
            if event is None:
                raise RunError(f"floor: only {len(alive)} of {len(step.ids) + 1} roles came up")
            if isinstance(event, Liveliness) and event.alive:
                alive.add(event.key)
        pre_ms = work["model_ms_per_step"] - work["decision_ms_per_step"]
        node.steps_begin()
        wall0 = time.perf_counter()
        for t in range(args.steps):
            node.publish(keys.belief, replace(step.belief, t=t))
            spend(work["trace_ms_per_step"])  # the trace line of t - 1, written after the broadcast
            reports, truth = set(), False
            while len(reports) < len(step.ids) or not truth:
                event = node.next_event(QUERY_TIMEOUT_S)
                if event is None:
                    raise RunError(f"floor: step {t} got {len(reports)} reports, truth {truth}")
                if isinstance(event, Sample) and event.topic in ("report", "truth") and _t(event.payload) == t:
                    node.received()
                    if event.topic == "truth":
                        truth = True
                    else:
                        reports.add(event.key)
            spend(pre_ms)
        wall = time.perf_counter() - wall0
        node.publish(keys.stop, Stop(t=args.steps, reason="floor done"))
        return {"wall_s": wall, "cpu_s": node.step_cpu_s(), **node.counts}


def _searcher(args, keys: Keys, step: _Step, work: dict) -> dict:
    with open_member_session(connect=[args.connect], listen=[], retry_s=READY_TIMEOUT_S) as session:
        node = Node(session, keys, name=f"floor searcher {args.id}")
        node.subscribe(keys.belief, "belief")
        node.subscribe(keys.coverage_all, "coverage", remote_only=True)
        node.subscribe(keys.stop, "stop")
        if not node.wait_queryable(keys.sense, timeout_s=READY_TIMEOUT_S):
            raise RunError("floor: the target's sense queryable never appeared")
        node.declare_alive("searcher", args.id)
        peers = [j for j in step.ids if j != args.id]
        coverage: set[tuple[int, int]] = set()  # (t, id)
        pos = step.start[args.id]
        while True:
            event = node.next_event(None)
            if not isinstance(event, Sample):
                continue
            if event.topic == "stop":
                break
            if event.topic == "coverage":
                coverage.add((_t(event.payload), keys.searcher_id(event.key)))
                continue
            if event.topic != "belief":
                continue
            t = _t(event.payload)
            node.steps_begin()
            while t > 0 and any((t - 1, j) not in coverage for j in peers):
                more = node.next_event(QUERY_TIMEOUT_S)
                if more is None:
                    raise RunError(f"floor: searcher {args.id} missed coverage of step {t - 1}")
                if isinstance(more, Sample) and more.topic == "coverage":
                    coverage.add((_t(more.payload), keys.searcher_id(more.key)))
            spend(work["decision_ms_per_searcher"])
            oks, _ = node.query(keys.sense, SenseQuery(t=t, id=args.id, pos=pos, cells=step.cells),
                                timeout_s=QUERY_TIMEOUT_S)
            if not oks:
                raise RunError(f"floor: searcher {args.id} got no presence answer at step {t}")
            node.received()
            node.publish(keys.report(args.id), Report(t=t, id=args.id, pos=pos, bits=(0,) * len(step.cells)))
            node.publish(keys.coverage(args.id), Coverage(t=t, id=args.id, round=0, pos=pos))
            coverage = {c for c in coverage if c[0] >= t - 1}
        return {"cpu_s": node.step_cpu_s(), **node.counts}


def _target(args, keys: Keys, step: _Step, work: dict) -> dict:
    with open_member_session(connect=[args.connect], listen=[], retry_s=READY_TIMEOUT_S) as session:
        node = Node(session, keys, name="floor target")
        node.subscribe(keys.belief, "belief")
        node.queryable(keys.sense, "sense")
        node.subscribe(keys.stop, "stop")
        node.declare_alive("target")
        moved, pending = -1, []

        def answer(query, request_t: int) -> None:
            node.reply(query, keys.sense, SenseReply(t=request_t, id=0, presence=(0,) * len(step.cells)))

        while True:
            event = node.next_event(None)
            if isinstance(event, Sample) and event.topic == "stop":
                break
            if isinstance(event, Sample) and event.topic == "belief":
                node.steps_begin()
                moved = _t(event.payload)
                node.publish(keys.truth, Truth(t=moved, pos=(0, 0)))
                for query, request_t in pending:
                    answer(query, request_t)
                pending = []
            elif isinstance(event, Request) and event.topic == "sense":
                request_t = _t(event.payload)
                if request_t <= moved:
                    answer(event.query, request_t)
                else:
                    pending.append((event.query, request_t))
        return {"cpu_s": node.step_cpu_s(), **node.counts}


def measure(*, config: dict, steps: int, work: dict) -> dict:
    """Run the floor for ``steps`` steps with the sim row's ``work`` times; its bench row fields."""
    base_argv = [sys.executable, "-m", "common.cli.bench_floor", "--steps", str(steps),
              "--work", json.dumps(work), "--config", json.dumps(config)]
    procs: list[subprocess.Popen] = []
    try:
        server = subprocess.Popen([*base_argv, "--role", "server"], stdout=subprocess.PIPE, text=True)
        procs.append(server)
        words = (server.stdout.readline() or "(exited)").split()
        if words[0] != "ready":
            raise RunError(f"floor: the server did not start ({' '.join(words)})")
        for role, ids in (("target", [0]), ("searcher", [s["id"] for s in config["searchers"]])):
            for node_id in ids:
                procs.append(subprocess.Popen([*base_argv, "--role", role, "--id", str(node_id), "--connect", words[1]],
                                              stdout=subprocess.PIPE, text=True))
        results = []
        for proc in procs:
            out, _ = proc.communicate(timeout=READY_TIMEOUT_S + steps * QUERY_TIMEOUT_S)
            if proc.returncode != 0:
                raise RunError(f"floor: a role exited with {proc.returncode}")
            results.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    wall_s = results[0]["wall_s"]
    return {
        "ms_per_step": 1e3 * wall_s / steps,
        "cpu_ms_per_step": 1e3 * sum(r["cpu_s"] for r in results) / steps,
        "decision_ms_per_searcher": work["decision_ms_per_searcher"],
        "messages_per_step": sum(r["sent"] for r in results) / steps,
        "bytes_per_step": sum(r["bytes_sent"] for r in results) / steps,
        "steps": steps,
        "processes": len(procs),
        "work": work,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m common.cli.bench_floor", description=__doc__)
    parser.add_argument("--role", required=True, choices=("server", "searcher", "target"))
    parser.add_argument("--id", type=int, default=0)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--work", required=True, help="the sim row's times (JSON)")
    parser.add_argument("--config", required=True, help="the run config (JSON)")
    parser.add_argument("--connect", default=None)
    args = parser.parse_args(argv)
    config, work = json.loads(args.config), json.loads(args.work)
    keys = Keys("floor")
    role = {"server": _server, "searcher": _searcher, "target": _target}[args.role]
    print(json.dumps(role(args, keys, _Step(config), work)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
