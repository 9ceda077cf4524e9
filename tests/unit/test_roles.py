"""The roles' protocol logic in one process, on a FakeNode (docs/ARCHITECTURE.md, "The role shell").

The server, a searcher and the target are built exactly as their processes build
them, on a :class:`common.net.fake.FakeNode` instead of a zenoh session; the tests
feed them typed events and read what they sent. The peers are played by the test,
with the same models ``mts sim`` steps, so what a role sends can be checked against
the in-process model value for value.
"""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from common.contract.keys import Keys
from common.contract.messages import (
    Belief,
    Coverage,
    JoinReply,
    JoinRequest,
    Report,
    SenseQuery,
    SenseReply,
    Stop,
    TargetBelief,
    Truth,
)
from common.contract.trace import dumps, read_trace
from common.model.agents import SearcherModel, ServerModel, TargetModel, initial_positions
from common.model.geometry import coverage_cells
from common.model.rng import streams
from common.model.strategies import uniform_strategy
from common.net.fake import FakeNode
from common.runtime.checkpoint import ServerCheckpoint, config_hash
from searcher.main import Searcher
from server.main import Server
from target.main import Target

RUN = "unit"


@pytest.fixture
def config(tiny_config):
    return tiny_config("max_steps=4", "network.deadline_ms=40", 'target_policy="random"')


def belief_for(config, t: int, *, sid: int = 0, prior=None, origin=(0, 0), peers=None) -> Belief:
    """Searcher ``sid``'s belief of ``t``: the whole grid (or ``prior`` at ``origin``), every other searcher
    a peer at its start (or ``peers``: ids), to send to."""
    start = initial_positions(config)
    peers = tuple(j for j in start if j != sid) if peers is None else tuple(peers)
    return Belief(t=t, origin=origin, prior=np.full(tuple(config["grid"]), 0.5) if prior is None else prior,
                  pi=uniform_strategy(config["target_mobility"]), deadline_ms=config["network"]["deadline_ms"],
                  peers=tuple((j, *start[j]) for j in peers), send_to=peers)


def target_belief_for(config, t: int) -> TargetBelief:
    return TargetBelief(t=t, prior=None, positions=tuple((j, *p) for j, p in initial_positions(config).items()))


# ------------------------------------------------------------------ the server

def _join(node: FakeNode, searcher_id: int | None, *, asker: str | None = None):
    """A searcher's join request, on its own join key."""
    request = JoinRequest(role="searcher", id=searcher_id, asker=asker)
    return node.deliver_request("join", request, key=node.keys.join("searcher", searcher_id))


def _sense(node: FakeNode, query: SenseQuery):
    """A sense query, on its searcher's own sense key."""
    return node.deliver_request("sense", query, key=node.keys.sense(query.id))


def _server(config, value, tmp_path, node):
    return Server(node, config, value, tmp_path, status=False)


def test_the_server_hands_out_the_config_and_refuses_what_it_must(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    server = _server(config, value_for(config), tmp_path, node)
    ok = _join(node, 1)
    unknown = _join(node, 7)
    broken = node.deliver_request("join", b"\x93not a map", key=node.keys.join("searcher", 2))
    while not node.inbox.empty():
        server.handle(node.next_event(0))
    [(key, payload)] = ok.oks
    reply = JoinReply.from_msgpack(payload)
    assert (key, reply.role, reply.id, reply.config) == (node.keys.join("searcher", 1), "searcher", 1, config)
    assert (reply.pd, reply.pf) == (config["searchers"][1]["pd"], config["searchers"][1]["pf"])
    assert unknown.oks == [] and "not in the run's config" in unknown.errors[0]
    assert broken.oks == [] and broken.errors and node.counts["rejected"] == 1
    assert ok.finalized and unknown.finalized and broken.finalized  # nobody waits for a timeout


def test_the_server_rejects_counts_and_drops_bad_reports(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    server = _server(config, value_for(config), tmp_path, node)
    server.inbox.t = 0
    start = initial_positions(config)
    bits = (0,) * len(coverage_cells(start[0], config["sensing_radius"], tuple(config["grid"])))
    good = Report(t=0, id=0, pos=start[0], bits=bits)
    node.deliver_sample("report", node.keys.report(1), good)  # searcher 0's report on searcher 1's key
    node.deliver_sample("report", node.keys.report(0), Report(t=3, id=0, pos=start[0], bits=bits))  # later step
    node.deliver_sample("report", node.keys.report(0), Report(t=0, id=0, pos=start[0], bits=bits[:-1]))  # cells
    node.deliver_sample("report", node.keys.report(0), good)
    node.deliver_sample("report", node.keys.report(0), good)  # again
    while not node.inbox.empty():
        server.handle(node.next_event(0))
    assert server.inbox.reports == {0: good}
    assert node.counts["rejected"] == 3 and node.counts["dropped"] == 1 and node.counts["received"] == 5
    server.inbox.t = 1
    node.deliver_sample("report", node.keys.report(0), good)  # step 0 is over
    server.handle(node.next_event(0))
    assert node.counts["late"] == 1


def _play_peers(config, node: FakeNode, *, silent: set[int] = frozenset()):
    """The searchers and the target as ``mts sim`` steps them, answering each broadcast on ``node``."""
    ids = [s["id"] for s in config["searchers"]]
    rngs = streams(config["seed"], ids)
    searchers = {i: SearcherModel(config=config, searcher_id=i, policy_rng=rngs.searcher_policy[i],
                                  sensor_rng=rngs.searcher_sensor[i]) for i in ids}
    target = TargetModel(config=config, start_rng=rngs.target_start, policy_rng=rngs.target_policy, value=None)
    sent: dict[int, dict[int, tuple]] = {}
    windows: dict[int, Belief] = {}  # each searcher's belief of the step being sent

    def on_send(key: str, payload: bytes) -> None:
        if key == node.keys.stop:  # the peers go, as processes do on the server's Stop
            for i in ids:
                node.deliver_alive("searcher", i, alive=False)
            node.deliver_alive("target", alive=False)
        for i in ids:
            if key == node.keys.belief(i):
                windows[i] = Belief.from_msgpack(payload)
        if key != node.keys.belief(ids[-1]):  # the target's first, then the searchers' in increasing ids
            return
        t = windows[ids[-1]].t
        if t > 0:
            others = {i: searchers[i].position for i in ids}
            for i in ids:
                belief = windows[i]
                assert belief.t == t
                peers = {j: others[j] for j, _, _ in belief.peers}
                searchers[i].begin_step(prior=belief.prior, pi=belief.pi, others_prev=peers, origin=belief.origin)
                searchers[i].commit(searchers[i].propose(peers))
            target.move(prior=None, searchers_prev=list(others.values()))
        node.deliver_sample("truth", node.keys.truth, Truth(t=t, pos=target.position))
        sent[t] = {}
        for i in ids:
            bits = tuple(searchers[i].sense(target.presence(searchers[i].coverage())))
            sent[t][i] = (searchers[i].position, bits)
            if i not in silent:
                node.deliver_sample("report", node.keys.report(i), Report(t=t, id=i, pos=searchers[i].position,
                                                                             bits=bits))

    node.on_send = on_send
    for i in ids:
        node.deliver_alive("searcher", i)
    node.deliver_alive("target")
    return sent


def test_a_server_step_is_the_models_step(config, value_for, tmp_path):
    """The server's trace, fed the reports of ``mts sim``'s models, is ServerModel's records line for line."""
    value = value_for(config)
    node = FakeNode(Keys(RUN), name="server")
    sent = _play_peers(config, node)
    result = _server(config, value, tmp_path, node).run()
    header, steps, end = read_trace(tmp_path / "trace.jsonl")
    assert header["mode"] == "run" and header["config"] == config
    model = ServerModel(config=config, value=value)
    expected = [model.step(t=t, reports={i: (pos, list(bits)) for i, (pos, bits) in sent[t].items()},
                           target=tuple(steps[t]["target"])) for t in range(len(steps))]
    assert [dumps(s) for s in steps] == [dumps(e) for e in expected]
    assert len(steps) == config["max_steps"] and result["steps"] == config["max_steps"]
    for sid in [s["id"] for s in config["searchers"]]:  # b(0) .. b(T-1), once each, to every searcher
        beliefs = node.sent_messages(node.keys.belief(sid), Belief)
        assert [b.t for b in beliefs] == list(range(config["max_steps"]))
        # the window of the server's prior, bit for bit: that of b(t) = the prior of step t's record
        for b in beliefs:
            (r0, c0), (rows, cols) = b.origin, b.prior.shape
            assert np.array_equal(np.array(steps[b.t]["prior"])[r0:r0 + rows, c0:c0 + cols], b.prior)
    assert [b.t for b in node.sent_messages(node.keys.target_belief, TargetBelief)] == list(range(config["max_steps"]))
    assert node.sent_messages(node.keys.stop, Stop)[0].reason == "max_steps"
    assert end["steps"] == config["max_steps"]


def test_a_missing_report_is_missing_evidence_at_the_deadline(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    _play_peers(config, node, silent={1})
    _server(config, value_for(config), tmp_path, node).run()
    _, steps, _ = read_trace(tmp_path / "trace.jsonl")
    assert [step["t"] for step in steps] == list(range(config["max_steps"]))  # every step ran: none passes vacuously
    for step in steps:
        obs = {s["id"]: s["obs"] for s in step["searchers"]}
        assert obs[1] is None and obs[0] is not None


# ------------------------------------------------------------------ a searcher

def _searcher(config, node, sid=0):
    return Searcher(node, config, sid)


def _presence_answer(config, target_cell):
    def answer(key, message):
        assert isinstance(message, SenseQuery)
        presence = tuple(int(tuple(c) == target_cell) for c in message.cells)
        return [SenseReply(t=message.t, id=message.id, presence=presence).to_msgpack()], []
    return answer


def test_a_searcher_senses_reports_and_publishes_its_coverage(config):
    node = FakeNode(Keys(RUN), name="searcher 0", answer=_presence_answer(config, (0, 0)))
    searcher = _searcher(config, node)
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0))
    node.deliver_sample("stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    rngs = streams(config["seed"], [s["id"] for s in config["searchers"]])
    model = SearcherModel(config=config, searcher_id=0, policy_rng=rngs.searcher_policy[0],
                          sensor_rng=rngs.searcher_sensor[0])
    expected_bits = model.sense([int(tuple(c) == (0, 0)) for c in model.coverage()])
    [(key, query)] = node.asked
    assert key == node.keys.sense(0) and query.cells == tuple(model.coverage())
    [report] = node.sent_messages(node.keys.report(0), Report)
    assert (report.t, report.pos, list(report.bits)) == (0, model.position, expected_bits)
    for j in belief_for(config, 0).send_to:  # into each neighbour's mailbox
        [coverage] = node.sent_messages(node.keys.coverage(0, j), Coverage)
        assert (coverage.t, coverage.pos, coverage.round) == (0, model.position, config["negotiation_rounds"])


@pytest.mark.parametrize(("first", "asks", "reported"), [
    (([], ["Timeout"]), 2, True),  # lost with a killed target: asked again, and the report goes out
    (([], []), 2, True),  # nobody answers yet (a target restarting): asked again
    (([], ["the query is stale"]), 1, False),  # a refusal: asking again would not help
])
def test_a_sense_query_that_times_out_is_asked_again(config, first, asks, reported):
    answers = [first]
    presence = _presence_answer(config, (0, 0))

    def answer(key, message):
        assert node.asked[-1][1] == message  # the same query every time (idempotent by (t, id))
        return answers.pop(0) if answers else presence(key, message)

    node = FakeNode(Keys(RUN), name="searcher 0", answer=answer)
    searcher = _searcher(config, node)
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0))
    # the Stop comes once the step is over (its final coverage out): not while the query is being asked again
    node.on_send = lambda key, _: key == node.keys.coverage(0, 1) and node.deliver_sample(
        "stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    assert len(node.asked) == asks
    assert len(node.sent_messages(node.keys.report(0), Report)) == (1 if reported else 0)


def test_a_resent_broadcast_gets_the_cached_report(config):
    node = FakeNode(Keys(RUN), name="searcher 0", answer=_presence_answer(config, (4, 4)))
    searcher = _searcher(config, node)
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0))
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0))
    node.deliver_sample("stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    first, again = node.sent_messages(node.keys.report(0), Report)
    assert first == again and len(node.asked) == 1  # asked the target once, answered the server twice
    assert len(node.sent_messages(node.keys.coverage(0, 1), Coverage)) == 2  # and its neighbours again
    assert node.counts["dropped"] == 1


def test_a_searcher_rejects_what_it_must(config):
    node = FakeNode(Keys(RUN), name="searcher 0")
    searcher = _searcher(config, node)
    start = initial_positions(config)
    rows, cols = config["grid"]
    node.deliver_sample("coverage", node.keys.coverage(0, 0), Coverage(t=0, id=0, round=0, pos=start[0]))  # its own
    node.deliver_sample("coverage", node.keys.coverage(1, 0), Coverage(t=0, id=2, round=0, pos=start[2]))  # key != id
    node.deliver_sample("coverage", node.keys.coverage(1, 2), Coverage(t=0, id=1, round=0, pos=start[1]))  # not for it
    node.deliver_sample("coverage", f"{node.keys.root}/searcher/1/coverage", b"")  # a v1 key
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0, prior=np.full((rows + 1, cols), 0.5)))
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0, peers=[0, 1]))  # itself a peer
    node.deliver_sample("belief", node.keys.belief(0), b"\xc1")  # not msgpack
    while not node.inbox.empty():
        searcher.handle(node.next_event(0))
    assert node.counts["rejected"] == 7 and not searcher.beliefs and not searcher.mailbox.buffer


def test_a_belief_whose_window_misses_the_decision_is_rejected_at_its_step(config):
    """Checked when its step comes (a belief may arrive while the step before is still deciding): nothing
    done for it, the next one is stepped."""
    node = FakeNode(Keys(RUN), name="searcher 0", answer=_presence_answer(config, (0, 0)))
    searcher = _searcher(config, node)
    rows, cols = config["grid"]
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0, prior=np.full((1, 1), 0.5),
                                                                 origin=(rows - 1, cols - 1)))
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 1))
    node.deliver_sample("stop", node.keys.stop, Stop(t=1, reason="max_steps"))
    searcher.run()
    assert node.counts["rejected"] == 1
    assert [r.t for r in node.sent_messages(node.keys.report(0), Report)] == [1]


# ------------------------------------------------------------------ the target

def _target(config, node):
    return Target(node, config)


def test_the_target_moves_tells_the_truth_and_answers_presence(config):
    node = FakeNode(Keys(RUN), name="target")
    target = _target(config, node)
    start = initial_positions(config)[0]
    cells = tuple(coverage_cells(start, config["sensing_radius"], tuple(config["grid"])))
    early = _sense(node, SenseQuery(t=0, id=0, pos=start, cells=cells))  # before b(0)
    node.deliver_sample("belief", node.keys.target_belief, target_belief_for(config, 0))
    again = _sense(node, SenseQuery(t=0, id=0, pos=start, cells=cells))
    while not node.inbox.empty():
        target.handle(node.next_event(0))
    rngs = streams(config["seed"], [s["id"] for s in config["searchers"]])
    model = TargetModel(config=config, start_rng=rngs.target_start, policy_rng=rngs.target_policy, value=None)
    [truth] = node.sent_messages(node.keys.truth, Truth)
    assert (truth.t, truth.pos) == (0, model.position)
    expected = tuple(model.presence(cells))
    for query in (early, again):  # the early one was held until the move, the repeated one cached
        [(key, payload)] = query.oks
        assert key == node.keys.sense(0) and SenseReply.from_msgpack(payload).presence == expected
        assert query.finalized
    assert node.counts["dropped"] == 1


def test_the_target_refuses_a_bad_or_stale_query(config):
    node = FakeNode(Keys(RUN), name="target")
    target = _target(config, node)
    node.deliver_sample("belief", node.keys.target_belief, target_belief_for(config, 0))
    target.handle(node.next_event(0))
    node.deliver_sample("belief", node.keys.target_belief, target_belief_for(config, 1))
    target.handle(node.next_event(0))
    start = initial_positions(config)[1]
    square = tuple(coverage_cells(start, config["sensing_radius"], tuple(config["grid"])))
    stale = _sense(node, SenseQuery(t=0, id=1, pos=start, cells=square))  # step 0 is over
    wrong = _sense(node, SenseQuery(t=1, id=1, pos=start, cells=square[:2]))  # not the square
    while not node.inbox.empty():
        target.handle(node.next_event(0))
    assert stale.oks == [] and "is over" in stale.errors[0]
    assert wrong.oks == [] and wrong.errors and node.counts["rejected"] == 1
    assert node.counts["late"] == 1


def test_a_join_asked_again_by_the_same_process_gets_the_same_answer(config, value_for, tmp_path):
    """A join whose answer came after the asker's timeout is asked again: the same process (asker) gets the same
    id again; another process asking for that id is still refused."""
    node = FakeNode(Keys(RUN), name="server")
    server = _server(config, value_for(config), tmp_path, node)
    first = _join(node, None, asker="a")
    again = _join(node, None, asker="a")
    other = _join(node, None, asker="b")
    by_id = _join(node, 1, asker="b")
    by_id_again = _join(node, 1, asker="b")
    stolen = _join(node, 0, asker="c")
    while not node.inbox.empty():
        server.handle(node.next_event(0))
    ids = [JoinReply.from_msgpack(q.oks[0][1]).id for q in (first, again, other, by_id, by_id_again)]
    assert ids == [0, 0, 1, 1, 1]
    assert stolen.oks == [] and "cannot join now" in stolen.errors[0]


def test_a_neighbours_intent_that_comes_after_its_final_of_the_same_step_is_taken(tiny_config):
    """Its final coverage of ``t`` may overtake its intent of ``t`` (another route, or an ask's answer): the
    intent is a feasible move from its final of ``t - 1``, not from the one of ``t``."""
    config = tiny_config("max_steps=4", "network.deadline_ms=40", 'target_policy="random"', "negotiation_rounds=1")
    node = FakeNode(Keys(RUN), name="searcher 0")
    searcher = Searcher(node, config, 0)
    start = initial_positions(config)[1]
    final = (start[0], min(start[1] + 1, config["grid"][1] - 1))
    intent = (start[0], max(start[1] - 1, 0))
    assert final != intent
    node.deliver_sample("coverage", node.keys.coverage(1, 0), Coverage(t=1, id=1, round=1, pos=final))
    node.deliver_sample("coverage", node.keys.coverage(1, 0), Coverage(t=1, id=1, round=0, pos=intent))
    while not node.inbox.empty():
        searcher.handle(node.next_event(0))
    assert node.counts["rejected"] == 0
    assert searcher.mailbox.buffer[(1, 0, 1)] == intent and searcher.mailbox.buffer[(1, 1, 1)] == final
    assert searcher.mailbox.last_final[1] == (1, final)
    # a move that is not feasible from the final of t - 1 is still refused
    far = (final[0], final[1] - 2 if final[1] >= 2 else final[1] + 2)
    node.deliver_sample("coverage", node.keys.coverage(1, 0), Coverage(t=2, id=1, round=0, pos=far))
    searcher.handle(node.next_event(0))
    assert node.counts["rejected"] == 1


def test_a_lost_searcher_whose_token_comes_back_is_counted_again_from_the_next_broadcast(config, value_for, tmp_path):
    """A searcher frozen or cut off past the lease is lost; when its token comes back (the same process: no join),
    the server counts it again from its next broadcast, not from the step it is collecting; a token that comes
    back while the server is finishing the run changes nothing."""
    node = FakeNode(Keys(RUN), name="server")
    server = _server(config, value_for(config), tmp_path, node)
    node.deliver_alive("target")
    for sid in (0, 1):
        node.deliver_alive("searcher", sid)
    while not node.inbox.empty():
        server.handle(node.next_event(0))
    server.inbox.t = 3
    node.deliver_alive("searcher", 1, alive=False)
    server.handle(node.next_event(0))
    assert server.members.alive == {0} and server.members.lost == {1}
    node.deliver_alive("searcher", 1)
    server.handle(node.next_event(0))
    assert server.members.back == {1} and server.members.alive == {0}  # not a member of step 3: its report of 3 is late
    node.deliver_sample("report", node.keys.report(1), Report(t=3, id=1, pos=initial_positions(config)[1],
                                                            bits=(0,) * 9))
    server.handle(node.next_event(0))
    assert 1 not in server.inbox.reports and node.counts["late"] == 1
    node.deliver_alive("searcher", 1, alive=False)  # gone again before the next broadcast: not back
    server.handle(node.next_event(0))
    assert server.members.back == set() and server.members.lost == {1}
    server.members.finishing = True
    node.deliver_alive("searcher", 1)
    server.handle(node.next_event(0))
    assert server.members.back == set() and server.members.lost == {1}


def test_a_resumed_server_whose_searchers_were_all_lost_goes_on(config, value_for, tmp_path):
    """Its checkpoint has no member: it waits for the target only, and the steps go on without a report (the lost
    searchers may join again), instead of 'no searcher joined'."""
    value = value_for(config)
    start = initial_positions(config)
    resume = ServerCheckpoint(run_id=RUN, t=1, model=ServerModel(config=config, value=value).state(),
                              last={j: (0, pos) for j, pos in start.items()}, truth_last=(1, (2, 2)), members=(),
                              lost=tuple(start), trace_bytes=0, wall_s=0.0, config_hash=config_hash(config))
    (tmp_path / "trace.jsonl").write_text("")
    node = FakeNode(Keys(RUN), name="server")

    def on_send(key, payload):
        if key == node.keys.target_belief:
            node.deliver_sample("truth", node.keys.truth, Truth(t=TargetBelief.from_msgpack(payload).t, pos=(2, 2)))
        elif key == node.keys.stop:
            node.deliver_alive("target", alive=False)

    node.on_send = on_send
    node.deliver_alive("target")
    result = Server(node, config, value, tmp_path, resume=resume).run()
    assert result["steps"] == config["max_steps"]
    lines = (tmp_path / "trace.jsonl").read_text().splitlines()
    steps = [json.loads(line) for line in lines[:-1]]
    assert [s["t"] for s in steps] == list(range(2, config["max_steps"]))
    assert all(s["obs"] is None for step in steps for s in step["searchers"])


# ------------------------------------------------------------------ their size

ROOT = Path(__file__).resolve().parents[2]
MAX_LINES, MAX_ATTRIBUTES = 250, 15


def _self_attributes(cls: ast.ClassDef) -> set[str]:
    """The ``self.x`` a class's methods assign (``self.a, self.b = ...``, ``self.a: T = ...``, ``self.a += ...``)."""
    out = set()
    for node in ast.walk(cls):
        targets = node.targets if isinstance(node, ast.Assign) else \
            [node.target] if isinstance(node, (ast.AnnAssign, ast.AugAssign)) else []
        for target in targets:
            out.update(n.attr for n in ast.walk(target) if isinstance(n, ast.Attribute)
                       and isinstance(n.value, ast.Name) and n.value.id == "self")
    return out


@pytest.mark.parametrize(("path", "name"), [("server/main.py", "Server"), ("searcher/main.py", "Searcher"),
                                            ("target/main.py", "Target")])
def test_the_role_classes_stay_thin(path, name):
    """A role is a shell: its state lives in modules of its own (server/membership.py, searcher/mailbox.py, ...)."""
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    [cls] = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == name]
    attributes = _self_attributes(cls)
    assert {"node", "model"} <= attributes  # the scan sees the attributes (a check that can fail)
    assert cls.end_lineno - cls.lineno + 1 <= MAX_LINES
    assert len(attributes) <= MAX_ATTRIBUTES, sorted(attributes)


def test_no_function_of_the_roles_and_their_shell_is_over_80_lines():
    paths = [*ROOT.glob("server/*.py"), *ROOT.glob("searcher/*.py"), *ROOT.glob("target/*.py"),
             *ROOT.glob("common/net/*.py"), ROOT / "common/runtime/role.py"]
    lengths = {f"{path.relative_to(ROOT)}:{node.name}": node.end_lineno - node.lineno + 1
               for path in paths for node in ast.walk(ast.parse(path.read_text(encoding="utf-8")))
               if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))}
    assert len(lengths) > 100  # the scan sees them
    assert {name: n for name, n in lengths.items() if n > 80} == {}
