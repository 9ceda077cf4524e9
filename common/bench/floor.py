"""The protocol floor (``mts bench`` rows ``floor-RxC-mM``): what the wire protocol v2 alone costs here.

N + 2 bare processes, a server, N searchers and a target, open the roles' zenoh
sessions (:mod:`common.net.node`: the same router and peers, publishers, inbox
and queries) and play a step in the order of the real roles, with real encoded
messages of protocol v2 (:mod:`common.contract.messages`, the run's shapes):

- the server publishes one ``TargetBelief`` (the whole prior for the ``learned``
  target, the default), then to each searcher ``j`` its own ``Belief`` of ``t`` on
  ``server/belief/searcher/<j>`` (the window of radius ``belief_radius`` around
  its position, its ``peers`` and ``send_to``), then spends the sim row's trace
  time;
- a searcher, on its belief of ``t``, waits for the coverage of ``t - 1`` of the
  peers it waits for in a run (those of its ``peers`` that it told to send theirs
  at ``t - 1``, ``searcher/<id>.../coverage``), spends the sim row's decision time
  per searcher, queries the target's presence, then publishes its report and its
  coverage of ``t`` into the mailbox of each of its ``send_to``;
- the target, on its belief of ``t``, publishes its truth and answers the queries of ``t``;
- the server, once every report and the truth of ``t`` are in, spends the rest of
  the sim row's model time per step (fusion, prediction, and the target's move,
  which in a real run overlaps the decisions), then publishes the beliefs of ``t + 1``.

**The searchers stay at their start positions** for the whole floor run (nobody
decides anything): the server knows each of them, at step ``t``, at its start
position as of step ``t - 1`` (as of step 0 at ``t = 0``), as a real server does
whose searchers report every step and never move. :class:`Plan` is what
``Server.broadcast`` sends then: every window has the belief radius
(:func:`common.model.geometry.window` on the start position), ``peers`` and
``send_to`` are :func:`common.model.neighbours.neighbour_sets` of those known positions with
horizons ``t - 1`` and ``t`` (the same sets at every ``t >= 1``). A floor row at
scale thus sends the messages of a run whose team is spread as at its start.

"Spends" is a busy loop until this thread has used that much CPU time, holding
the GIL as the model's kernels do. Receivers read only ``t`` from a payload: no
validation, no counters of bad input, no model, no trace. Since ``mts run`` sends
the same messages through the same layer and does all that work besides, the row
is a lower bound for ``mts run`` on this machine, and its ratio over the sim row
the best ``mts run``'s ratio could be here without fewer messages per step or
more CPUs. Every process counts the messages it takes (``received``; the payload
bytes as ``bytes_received``) as the roles do.

**The checked floor** (``--checked``, rows ``checked-RxC-mM``): the same processes, but every message a
process takes in is decoded and validated exactly as the roles do it (:class:`CheckedReader`: each message's
``from_msgpack`` and the ``check_*`` of :mod:`common.contract.messages` with the run's context, the
receiver's position and the sender's last one). Its ratio over the floor row is what the protocol's strict
validation costs on this machine: ``mts run`` validates the same messages the same way and does more (the
model in its processes, its bookkeeping, the trace), so the checked floor is a lower bound for it too.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgpack
import numpy as np

from common.contract.keys import Keys
from common.contract.messages import (
    Belief,
    Coverage,
    Report,
    SenseQuery,
    SenseReply,
    Stop,
    TargetBelief,
    Truth,
    check_belief,
    check_coverage,
    check_report,
    check_sense_query,
    check_sense_reply,
    check_target_belief,
    check_truth,
    check_window,
)
from common.errors import RunError
from common.model.agents import geometry_of, initial_positions
from common.model.geometry import coverage_cells, window
from common.model.neighbours import neighbour_sets_at, radii_of
from common.net.node import Liveliness, Node, Request, Sample
from common.net.session import listen_locators, open_member_session, open_session
from common.runtime.launcher import member_link

READY_TIMEOUT_S = 120.0  # N + 2 processes start on a shared machine (34 of them for 128x128 m = 32)
QUERY_TIMEOUT_S = 5.0


def spend(ms: float) -> None:
    """Busy-loop until this thread has used ``ms`` more milliseconds of CPU time."""
    end = time.thread_time() + ms / 1e3
    while time.thread_time() < end:
        pass


def _t(payload: bytes) -> int:
    return int(msgpack.unpackb(payload)["t"])


TRUTH_POS = (0, 0)  # the floor's target never moves


class Reader:
    """How a floor process reads the messages it takes in: their step ``t`` (and the ids the floor needs), no
    more. :class:`CheckedReader` reads them as the roles do."""

    def __init__(self, plan: Plan, keys: Keys):
        self.plan, self.keys = plan, keys

    def belief(self, me: int, payload: bytes) -> int:
        return _t(payload)

    def target_belief(self, payload: bytes) -> int:
        return _t(payload)

    def coverage(self, me: int, key: str, payload: bytes) -> tuple[int, int]:
        """``(t, sender id)``."""
        return _t(payload), self.keys.parse_coverage(key)[0]

    def sense_query(self, key: str, payload: bytes) -> tuple[int, int]:
        """``(t, searcher id)``."""
        body = msgpack.unpackb(payload)
        return int(body["t"]), int(body["id"])

    def sense_reply(self, me: int, t: int, payload: bytes) -> None:
        """Nothing to read: the floor only needs the answer to have come."""

    def report(self, key: str, payload: bytes) -> int:
        return _t(payload)

    def truth(self, payload: bytes) -> int:
        return _t(payload)


class CheckedReader(Reader):
    """The checked floor's reading: each message decoded and validated as the roles do, with the same
    ``from_msgpack`` and ``check_*`` calls of :mod:`common.contract.messages` and the context a role has (the
    grid, the ids, the receiver's position, the sender's last known one: the floor's searchers stay at their
    start positions). A message that fails is a :class:`common.errors.DecodeError` (the floor's messages are
    valid: it ends the row)."""

    def __init__(self, plan: Plan, keys: Keys):
        super().__init__(plan, keys)
        self.geo = geometry_of(plan.config)
        self.needs_prior = plan.config["target_policy"] == "learned"

    def _last(self, j: int, t: int):
        return max(t - 1, 0), self.plan.start[j]

    def belief(self, me: int, payload: bytes) -> int:
        msg = check_belief(Belief.from_msgpack(payload), shape=self.plan.shape,
                           target_mobility=self.geo.target_mobility, ids=self.plan.ids, searcher_id=me)
        check_window(msg, position=self.plan.start[me], radius=self.plan.belief_radius, shape=self.plan.shape)
        return msg.t

    def target_belief(self, payload: bytes) -> int:
        return check_target_belief(TargetBelief.from_msgpack(payload), shape=self.plan.shape, ids=self.plan.ids,
                                   needs_prior=self.needs_prior).t

    def coverage(self, me: int, key: str, payload: bytes) -> tuple[int, int]:
        from_id, _ = self.keys.parse_coverage(key)
        msg = Coverage.from_msgpack(payload)
        check_coverage(msg, key_id=from_id, ids=self.plan.ids, shape=self.plan.shape, mobility=self.plan.mobility,
                       rounds=self.plan.final_round, last=self._last(from_id, msg.t))
        return msg.t, from_id

    def sense_query(self, key: str, payload: bytes) -> tuple[int, int]:
        msg = SenseQuery.from_msgpack(payload)
        check_sense_query(msg, key_id=self.keys.parse_sense(key), ids=self.plan.ids, shape=self.plan.shape,
                          radius=self.geo.sensing_radius, mobility=self.plan.mobility, last=self._last(msg.id, msg.t),
                          target_t=msg.t)
        return msg.t, msg.id

    def sense_reply(self, me: int, t: int, payload: bytes) -> None:
        check_sense_reply(SenseReply.from_msgpack(payload), t=t, searcher_id=me, n_cells=len(self.plan.cells[me]))

    def report(self, key: str, payload: bytes) -> int:
        key_id = self.keys.searcher_id(key)
        msg = Report.from_msgpack(payload)
        check_report(msg, key_id=key_id, ids=self.plan.ids, shape=self.plan.shape, radius=self.geo.sensing_radius,
                     mobility=self.plan.mobility, last=self._last(msg.id, msg.t))
        return msg.t

    def truth(self, payload: bytes) -> int:
        msg = Truth.from_msgpack(payload)
        check_truth(msg, shape=self.plan.shape, mobility=self.geo.target_mobility, last=(max(msg.t - 1, 0), TRUTH_POS))
        return msg.t


def reader_of(plan: Plan, keys: Keys, *, checked: bool) -> Reader:
    """The floor's :class:`Reader`, or with ``checked`` the checked floor's :class:`CheckedReader`."""
    return (CheckedReader if checked else Reader)(plan, keys)


class Plan:
    """The messages of the floor's steps with the run's shapes: what ``Server.broadcast`` sends when
    the searchers stay at their start positions (and report every step), and the searchers' and the
    target's answers."""

    def __init__(self, config: dict):
        geo = geometry_of(config)
        self.config = config
        self.ids = sorted(s["id"] for s in config["searchers"])
        self.start = initial_positions(config)
        self.shape = rows, cols = geo.shape
        self.mobility = geo.searcher_mobility
        self.decision_radius, self.belief_radius = radii_of(config)
        self.deadline_ms = config["network"]["deadline_ms"]
        side = 2 * geo.target_mobility + 1
        self.prior = np.full((rows, cols), 1.0 / (rows * cols))
        self.pi = np.full((side, side), 1.0 / side**2)
        self.windows = {j: window(self.start[j], self.belief_radius, self.shape) for j in self.ids}
        self.cells = {j: coverage_cells(self.start[j], geo.sensing_radius, self.shape) for j in self.ids}
        policy = config["target_policy"]
        self.target_prior = self.prior if policy == "learned" else None
        self.target_positions = tuple((j, *self.start[j]) for j in self.ids) if policy == "max_distance" else ()
        # the members' links as mts run makes them: peers in a mesh for a small team, else clients of the router
        self.link = member_link(len(self.ids))
        self.final_round = config["negotiation_rounds"]  # the round of a final coverage (the floor plays no intents)
        # known as of t - 1 at every t >= 1: the sets of step 1 are those of every later step
        self._sets = {0: self._neighbours(0), 1: self._neighbours(1)}

    def known(self, t: int) -> dict[int, tuple[int, tuple[int, int]]]:
        """The server's last known ``(t_j, q_j)`` at the broadcast of ``t``: the start positions, reported at
        ``t - 1`` (at step 0, as of step 0)."""
        return {j: (max(t - 1, 0), self.start[j]) for j in self.ids}

    def _neighbours(self, t: int) -> tuple[dict[int, tuple[int, ...]], dict[int, tuple[int, ...]]]:
        """``(peers, send_to)`` of every searcher at ``t``, as ``Server.broadcast`` computes them."""
        return neighbour_sets_at(self.known(t), horizons=(t - 1, t), radius=self.decision_radius,
                                 mobility=self.mobility)

    def peers(self, j: int, t: int) -> tuple[int, ...]:
        """The ids in searcher ``j``'s ``peers`` at ``t`` (the decision radius at ``t - 1``)."""
        return self._sets[min(t, 1)][0][j]

    def send_to(self, j: int, t: int) -> tuple[int, ...]:
        """Searcher ``j``'s ``send_to`` at ``t``: whom it sends its coverage of ``t`` to."""
        return self._sets[min(t, 1)][1][j]

    def waits_for(self, j: int, t: int) -> tuple[int, ...]:
        """Whose coverage of ``t - 1`` searcher ``j`` waits for at ``t`` (as ``Searcher.step``: its peers
        that it told at ``t - 1`` to send theirs here)."""
        if t <= 0:
            return ()
        told = set(self.send_to(j, t - 1))
        return tuple(k for k in self.peers(j, t) if k in told)

    def belief(self, j: int, t: int) -> Belief:
        rows, cols = self.windows[j]
        return Belief(t=t, origin=(rows.start, cols.start), prior=self.prior[rows, cols], pi=self.pi,
                      deadline_ms=self.deadline_ms, peers=tuple((k, *self.start[k]) for k in self.peers(j, t)),
                      send_to=self.send_to(j, t))

    def target_belief(self, t: int) -> TargetBelief:
        return TargetBelief(t=t, prior=self.target_prior, positions=self.target_positions)

    def mean_neighbours(self) -> float:
        """The mean size of ``send_to`` over the searchers at a step ``t >= 1``: how many coverage messages
        a searcher sends, and takes, per step."""
        return sum(len(self.send_to(j, 1)) for j in self.ids) / max(len(self.ids), 1)


def _server(args, keys: Keys, plan: Plan, work: dict) -> dict:
    reader = reader_of(plan, keys, checked=args.checked)
    with open_session(mode="router", listen=["tcp/127.0.0.1:0"], adminspace=True) as session:
        node = Node(session, keys, name="floor server")
        node.subscribe(keys.report_all, "report")
        node.subscribe(keys.truth, "truth")
        node.watch_alive()
        print("ready", listen_locators(session)[0], flush=True)
        alive, give_up = set(), time.monotonic() + READY_TIMEOUT_S
        while len(alive) < len(plan.ids) + 1:
            event = node.next_event(max(give_up - time.monotonic(), 0.0))
            if event is None:
                raise RunError(f"floor: only {len(alive)} of {len(plan.ids) + 1} roles came up")
            if isinstance(event, Liveliness) and event.alive:
                alive.add(event.key)
        pre_ms = work["model_ms_per_step"] - work["decision_ms_per_step"]
        node.steps_begin()
        first_step_at = time.time()
        wall0 = time.perf_counter()
        for t in range(args.steps):
            node.publish(keys.target_belief, plan.target_belief(t))
            for j in plan.ids:
                node.publish(keys.belief(j), plan.belief(j, t))
            spend(work["trace_ms_per_step"])  # the trace line of t - 1, written after the broadcast
            reports, truth = set(), False
            while len(reports) < len(plan.ids) or not truth:
                event = node.next_event(QUERY_TIMEOUT_S)
                if event is None:
                    raise RunError(f"floor: step {t} got {len(reports)} reports, truth {truth}")
                if isinstance(event, Sample) and event.topic in ("report", "truth"):
                    node.received()
                    if event.topic == "truth":
                        if reader.truth(event.payload) == t:
                            truth = True
                    elif reader.report(event.key, event.payload) == t:
                        reports.add(event.key)
            spend(pre_ms)
        wall = time.perf_counter() - wall0
        node.publish(keys.stop, Stop(t=args.steps - 1, reason="max_steps"))
        return {"role": "server", "wall_s": wall, "first_step_at": first_step_at, "cpu_s": node.step_cpu_s(),
                **node.counts}


def _searcher(args, keys: Keys, plan: Plan, work: dict) -> dict:
    me = args.id
    reader = reader_of(plan, keys, checked=args.checked)
    with open_member_session(connect=[args.connect], listen=[], retry_s=READY_TIMEOUT_S, link=plan.link) as session:
        node = Node(session, keys, name=f"floor searcher {me}")
        node.subscribe(keys.belief(me), "belief")
        node.subscribe(keys.coverage_inbox(me), "coverage", remote_only=True)
        node.subscribe(keys.stop, "stop")
        if not node.wait_queryable(keys.sense(me), timeout_s=READY_TIMEOUT_S):
            raise RunError("floor: the target's sense queryable never appeared")
        node.declare_alive("searcher", me)
        coverage: set[tuple[int, int]] = set()  # (t, from id)
        pos, cells = plan.start[me], plan.cells[me]

        def take_coverage(sample: Sample) -> None:
            node.received()
            coverage.add(reader.coverage(me, sample.key, sample.payload))

        steps, last_t = 0, -1
        while True:
            event = node.next_event(None)
            if not isinstance(event, Sample):
                continue
            if event.topic == "stop":
                node.received()
                # the last step's coverage may come after the stop: take it in too, so the count is the exchange's
                if last_t >= 0:
                    due = [j for j in plan.ids if me in plan.send_to(j, last_t)]
                    while any((last_t, j) not in coverage for j in due):
                        more = node.next_event(QUERY_TIMEOUT_S)
                        if more is None:
                            raise RunError(f"floor: searcher {me} missed coverage of step {last_t}")
                        if isinstance(more, Sample) and more.topic == "coverage":
                            take_coverage(more)
                break
            if event.topic == "coverage":
                take_coverage(event)
                continue
            if event.topic != "belief":
                continue
            node.received()
            t = last_t = reader.belief(me, event.payload)
            node.steps_begin()
            steps += 1
            waited = plan.waits_for(me, t)
            while any((t - 1, j) not in coverage for j in waited):
                more = node.next_event(QUERY_TIMEOUT_S)
                if more is None:
                    raise RunError(f"floor: searcher {me} missed coverage of step {t - 1}")
                if isinstance(more, Sample) and more.topic == "coverage":
                    take_coverage(more)
            spend(work["decision_ms_per_searcher"])
            oks, _ = node.query(keys.sense(me), SenseQuery(t=t, id=me, pos=pos, cells=cells), timeout_s=QUERY_TIMEOUT_S)
            if not oks:
                raise RunError(f"floor: searcher {me} got no presence answer at step {t}")
            node.received()
            reader.sense_reply(me, t, oks[0])
            node.publish(keys.report(me), Report(t=t, id=me, pos=pos, bits=(0,) * len(cells)))
            final = Coverage(t=t, id=me, round=plan.final_round, pos=pos)
            node.publish_to([keys.coverage(me, j) for j in plan.send_to(me, t)], final)
            coverage = {c for c in coverage if c[0] >= t - 1}
        return {"role": "searcher", "id": me, "steps": steps, "cpu_s": node.step_cpu_s(), **node.counts}


def _target(args, keys: Keys, plan: Plan, work: dict) -> dict:
    reader = reader_of(plan, keys, checked=args.checked)
    with open_member_session(connect=[args.connect], listen=[], retry_s=READY_TIMEOUT_S, link=plan.link) as session:
        node = Node(session, keys, name="floor target")
        node.subscribe(keys.target_belief, "belief")
        node.queryable(keys.sense_all, "sense")
        node.subscribe(keys.stop, "stop")
        node.declare_alive("target")
        moved, pending = -1, []

        def answer(query, request_t: int, searcher_id: int) -> None:
            presence = (0,) * len(plan.cells.get(searcher_id, ()))
            node.reply(query, keys.sense(searcher_id), SenseReply(t=request_t, id=searcher_id, presence=presence))

        while True:
            event = node.next_event(None)
            if isinstance(event, Sample) and event.topic == "stop":
                node.received()
                break
            if isinstance(event, Sample) and event.topic == "belief":
                node.received()
                node.steps_begin()
                moved = reader.target_belief(event.payload)
                node.publish(keys.truth, Truth(t=moved, pos=TRUTH_POS))
                for query, request_t, searcher_id in pending:
                    answer(query, request_t, searcher_id)
                pending = []
            elif isinstance(event, Request) and event.topic == "sense":
                node.received()
                request_t, searcher_id = reader.sense_query(event.key, event.payload)
                if request_t <= moved:
                    answer(event.query, request_t, searcher_id)
                else:
                    pending.append((event.query, request_t, searcher_id))
        return {"role": "target", "cpu_s": node.step_cpu_s(), **node.counts}


def measure(*, config: dict, steps: int, work: dict, checked: bool = False) -> dict:
    """Run the floor (``checked``: the checked floor, :class:`CheckedReader`) for ``steps`` steps with the sim row's
    ``work`` times; its bench row fields."""
    base_argv = [sys.executable, "-m", "common.bench.floor", "--steps", str(steps),
                 "--work", json.dumps(work), "--config", json.dumps(config), *(["--checked"] if checked else [])]
    procs: list[tuple[str, subprocess.Popen]] = []
    launched_at = time.time()
    with tempfile.TemporaryDirectory(prefix="mts-floor-") as tmp:
        def spawn(label: str, argv: list[str]) -> subprocess.Popen:
            with open(Path(tmp) / f"{label}.err", "w", encoding="utf-8") as err:  # the child keeps its own copy
                proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True)
            procs.append((label, proc))
            return proc

        def why(label: str) -> str:
            lines = (Path(tmp) / f"{label}.err").read_text(encoding="utf-8", errors="replace").strip().splitlines()
            return lines[-1] if lines else "(no output)"

        try:
            server = spawn("server", [*base_argv, "--role", "server"])
            words = (server.stdout.readline() or "(exited)").split()
            if words[0] != "ready":
                raise RunError(f"floor: the server did not start ({' '.join(words)}; {why('server')})")
            for role, ids in (("target", [0]), ("searcher", [s["id"] for s in config["searchers"]])):
                for node_id in ids:
                    spawn(f"{role}-{node_id}", [*base_argv, "--role", role, "--id", str(node_id),
                                                "--connect", words[1]])
            results, failed = [], []
            for label, proc in procs:
                try:
                    out, _ = proc.communicate(timeout=READY_TIMEOUT_S + steps * QUERY_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    raise RunError(f"floor: {label} did not finish ({why(label)})") from None
                if proc.returncode != 0:
                    failed.append(f"{label} exited with {proc.returncode}: {why(label)}")
                else:
                    results.append(json.loads(out.strip().splitlines()[-1]))
            if failed:
                raise RunError(f"floor: {len(failed)} role(s) failed; " + "; ".join(failed[:3]))
        finally:
            for _, proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
    server_row = results[0]
    searchers = [r for r in results if r["role"] == "searcher"]
    m = max(len(searchers), 1)
    return {
        "ms_per_step": 1e3 * server_row["wall_s"] / steps,
        "cpu_ms_per_step": 1e3 * sum(r["cpu_s"] for r in results) / steps,
        "decision_ms_per_searcher": work["decision_ms_per_searcher"],
        "messages_per_step": sum(r["sent"] for r in results) / steps,
        "bytes_per_step": sum(r["bytes_sent"] for r in results) / steps,
        # messages (and payload bytes) each searcher took per step, the mean over the searchers
        "received_per_searcher_per_step": sum(r["received"] / steps for r in searchers) / m,
        "kb_received_per_searcher_per_step": sum(r["bytes_received"] / steps for r in searchers) / m / 1e3,
        "neighbours_per_searcher": Plan(config).mean_neighbours(),
        "startup_s": server_row["first_step_at"] - launched_at,
        "steps": steps,
        "processes": len(procs),
        "work": work,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m common.bench.floor", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--role", required=True, choices=("server", "searcher", "target"))
    parser.add_argument("--id", type=int, default=0)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--work", required=True, help="the sim row's times (JSON)")
    parser.add_argument("--config", required=True, help="the run config (JSON)")
    parser.add_argument("--connect", default=None)
    parser.add_argument("--checked", action="store_true",
                        help="decode and validate every message taken in as the roles do (the checked floor)")
    args = parser.parse_args(argv)
    config, work = json.loads(args.config), json.loads(args.work)
    keys = Keys("floor")
    role = {"server": _server, "searcher": _searcher, "target": _target}[args.role]
    print(json.dumps(role(args, keys, Plan(config), work)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
