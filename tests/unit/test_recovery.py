"""Recovery (common/net/recovery.py and the roles' answers to asks): when a role asks again, and what it gets."""

from __future__ import annotations

import time

import msgpack
import numpy as np
import pytest

from common.contract.keys import Keys
from common.contract.messages import MAX_COPIES, Ask, Belief, Coverage, Report, SenseQuery, Stop, TargetBelief, Truth
from common.errors import DecodeError
from common.model.agents import initial_positions
from common.model.geometry import coverage_cells
from common.net.fake import FakeNode, FakeQuery
from common.net.node import Sample
from common.net.recovery import (
    FAST_ASKS,
    INITIAL_WAIT_S,
    LEASE,
    LOSS_SAMPLES,
    MAX_ASK_GAP_S,
    MIN_LOSS_SAMPLES,
    Asks,
    BeliefInbox,
    Leases,
    LossMeter,
    Patience,
    Wait,
    copies_for,
    retry_gap_s,
)
from searcher.main import Searcher
from server.main import Server
from target.main import Target
from tests.unit.test_roles import _presence_answer, belief_for, target_belief_for

RUN = "rec"


@pytest.fixture
def config(tiny_config):
    return tiny_config("max_steps=4", "network.deadline_ms=400", 'target_policy="random"')


# ------------------------------------------------------------------ copies on a lossy channel

@pytest.mark.parametrize(("loss", "copies"), [(0.0, 1), (0.19, 1), (0.2, 2), (0.3, 2), (0.31, 2), (0.47, 3),
                                              (0.5, 3), (0.9, 3), (1.0, 3)])
def test_copies_are_the_fewest_that_are_all_lost_at_most_a_tenth_of_the_time(loss, copies):
    assert copies_for(loss) == copies


def _noted(meter: LossMeter, pattern: str) -> LossMeter:
    for mark in pattern:  # "x": came only as the answer to an ask; ".": came as its publication
        meter.note(lost=mark == "x")
    return meter


def test_the_gap_between_asks_stays_capped_however_long_a_message_is_missing():
    """After about 1000 asks of one message 2.0 ** tries overflowed and the asking role died of it."""
    assert retry_gap_s(0, recover_s=0.01) == 0.01
    assert retry_gap_s(FAST_ASKS + 2, recover_s=0.01) == MAX_ASK_GAP_S
    assert [retry_gap_s(tries, recover_s=0.01) for tries in (1100, 10**6)] == [MAX_ASK_GAP_S] * 2


def test_a_receiver_that_loses_nothing_asks_for_one_copy():
    meter = _noted(LossMeter(), "." * 100)
    assert meter.loss() == 0.0 and meter.copies == 1


def test_a_few_losses_are_no_loss_rate_yet():
    meter = _noted(LossMeter(), "x" * (MIN_LOSS_SAMPLES - 1))
    assert meter.loss() == 0.0 and meter.copies == 1
    meter.note(lost=True)
    assert meter.loss() == 1.0 and meter.copies == MAX_COPIES


def _through_a_lossy_channel(meter: LossMeter, loss: float, messages: int, rng) -> list[int]:
    """Each message lost when all the copies in force are (each with probability ``loss``); the copies in force."""
    copies = []
    for _ in range(messages):
        copies.append(meter.copies)
        meter.note(lost=bool((rng.random(meter.copies) < loss).all()))
    return copies


def test_the_loss_is_per_copy_whatever_the_copies_in_force_and_copies_go_back_to_one_when_it_ends():
    meter = _noted(LossMeter(), "x..x..x.")  # 3 of 8 lost, with one copy in force
    assert meter.loss() == pytest.approx(3 / 8) and meter.copies == 3
    rng = np.random.default_rng(1)
    for loss, low, high in ((0.3, 2.0, 2.5), (0.5, 2.7, 3.0)):  # mostly 2 copies at 30 % (3 at times), 3 at 50 %
        in_force = _through_a_lossy_channel(meter, loss, 3000, rng)
        assert low <= np.mean(in_force[-2000:]) <= high
        estimates = [meter.loss() for _ in _through_a_lossy_channel(meter, loss, 1, rng)]
        assert estimates[0] == pytest.approx(loss, abs=0.2)
    _noted(meter, "." * LOSS_SAMPLES)  # the loss ended
    assert meter.loss() == 0.0 and meter.copies == 1


def test_a_message_whose_publication_came_after_its_answer_was_late_not_lost():
    meter = _noted(LossMeter(), "...x..x.")
    assert meter.copies == 2
    meter.came_late()
    meter.came_late()  # both publications came after all
    assert meter.loss() == 0.0 and meter.copies == 1
    meter.came_late()  # nothing left to take back
    assert meter.loss() == 0.0


def test_a_wait_takes_back_a_loss_only_for_the_item_whose_publication_came():
    patience = Patience(recover_s=0.001)
    _noted(patience.meter, "." * 7)
    asks = Asks(patience, ["a", "b"], now=0.0)
    for item in ("a", "b"):
        asks.hurry(item, 0.0)
    assert asks.due(["a", "b"], 0.0) == ["a", "b"]
    asks.arrived("a", 0.001, recovered=True)
    asks.arrived("b", 0.001, recovered=True)  # both came as answers
    assert patience.meter.loss() > 0.2
    patience.came_late("c")  # not one of them: nothing taken back
    patience.came_late("a")
    patience.came_late("a")  # once only
    assert patience.meter.loss() == pytest.approx(1 / 9, abs=0.01)  # b is still lost


def test_a_searcher_takes_back_a_loss_when_the_publication_comes_after_the_answer(config):
    node = FakeNode(Keys(RUN), name="searcher 0")
    searcher = Searcher(node, config, 0)
    patience = searcher.mailbox.patience
    _noted(patience.meter, "." * 7)
    slot = (1, 0, 1)
    searcher.mailbox.wait = Wait(lambda: [slot], now=time.monotonic(), patience=patience)  # 1's coverage of t = 1
    coverage = Coverage(t=1, id=1, round=0, pos=initial_positions(config)[1])
    node.inbox.put(Sample("coverage", node.keys.coverage(1, 0), coverage.to_msgpack(), True))  # the answer
    searcher.handle(node.next_event(0))
    assert node.counts["recovered"] == 1 and patience.meter.loss() > 0.0
    node.deliver_sample("coverage", node.keys.coverage(1, 0), coverage)  # then the publication
    searcher.handle(node.next_event(0))
    assert node.counts["dropped"] == 1 and patience.meter.loss() == 0.0


def test_an_early_ask_whose_publication_came_first_is_no_loss():
    patience = Patience(recover_s=0.001)
    for item in range(20):
        asks = Asks(patience, [item], now=0.0)
        asks.hurry(item, 0.0)  # evidence that it is out
        assert asks.due([item], 0.0) == [item]  # asked (early: the publication was on its way)
        asks.arrived(item, 0.001)  # and the publication came
    assert patience.meter.loss() == 0.0 and patience.meter.copies == 1
    for item in range(20, 30):
        asks = Asks(patience, [item], now=0.0)
        asks.hurry(item, 0.0)
        assert asks.due([item], 0.0) == [item]
        asks.arrived(item, 0.001, recovered=True)  # the answer came: the publication never did
    assert patience.meter.loss() > 0.2 and patience.meter.copies > 1


def test_a_lease_gives_a_key_its_copies_for_its_next_messages_then_one():
    leases = Leases()
    leases.grant("a", 3)
    assert [leases.take("a") for _ in range(LEASE)] == [3] * LEASE
    assert leases.take("a") == 1 and leases.take("b") == 1
    leases.grant("a", 2)
    leases.take("a")
    leases.grant("a", 2)  # renewed: LEASE more from here
    assert [leases.take("a") for _ in range(LEASE)] == [2] * LEASE
    leases.grant("a", 3)
    leases.grant("a", 1)  # the receiver's loss ended
    assert leases.take("a") == 1


@pytest.mark.parametrize("kind", [Ask, SenseQuery])
def test_copies_travel_with_an_ask_and_a_sense_query_and_are_checked(kind):
    fields = {"t": 3} if kind is Ask else {"t": 3, "id": 0, "pos": (1, 1), "cells": ((1, 1),)}
    assert kind.from_msgpack(kind(**fields, copies=2).to_msgpack()).copies == 2
    plain = {k: v for k, v in msgpack.unpackb(kind(**fields).to_msgpack()).items() if k != "copies"}
    assert kind.from_msgpack(msgpack.packb(plain)).copies == 1  # absent: one
    for bad in (0, MAX_COPIES + 1, True, "2"):
        with pytest.raises(DecodeError, match="copies"):
            kind.from_msgpack(msgpack.packb({**plain, "copies": bad}))


def test_a_key_whose_receiver_asked_for_copies_gets_them_through_the_fault_layer():
    node = FakeNode(Keys(RUN), name="sender")
    node.leases.grant(node.keys.report(0), 2)
    report = Report(t=0, id=0, pos=(1, 1), bits=(0,))
    node.publish(node.keys.report(0), report, channel="report")
    node.publish(node.keys.report(1), report, channel="report")  # nobody asked on this key
    node.publish(node.keys.report(0), report)  # no channel: never more than one
    assert [k for k, _ in node.sent] == [node.keys.report(0)] * 2 + [node.keys.report(1), node.keys.report(0)]
    query = FakeQuery(0)
    node.reply(query, node.keys.sense(0), report, channel="sense", copies=3)
    assert len(query.oks) == 3 and query.finalized
    assert node.counts["copies"] == 1 + 2 and node.counts["sent"] == 4 + 3


def test_the_server_sends_the_copies_a_searcher_asked_for_with_its_next_beliefs(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    server = Server(node, config, value_for(config), tmp_path, status=False)
    server.members.alive, server.members.target_alive, server.inbox.t = {0, 1, 2}, True, 0
    server.broadcast(0)
    query = node.deliver_request("ask_belief", Ask(t=0, copies=2), key=node.keys.belief(1))
    server.handle(node.next_event(0))
    assert len(query.oks) == 2  # the answer, in two copies
    server.broadcast(1)
    assert [b.t for b in node.sent_messages(node.keys.belief(1), Belief)] == [0, 1, 1]
    assert [b.t for b in node.sent_messages(node.keys.belief(0), Belief)] == [0, 1]
    # the target's first, then the searchers' in increasing ids (a later one shows an earlier one is out)
    assert [k for k, _ in node.sent[-5:]] == [node.keys.target_belief, node.keys.belief(0), node.keys.belief(1),
                                            node.keys.belief(1), node.keys.belief(2)]


def test_copies_are_granted_only_on_keys_the_role_publishes_on(config, value_for, tmp_path):
    """An ask's copies become a lease on its key only where the role puts messages: a valid ask on any other key
    under the queryable (a searcher id not in the run, another searcher's mailbox) leaves no lease behind, so
    asks from the network cannot grow the table; an ask that is not one is rejected and answered with why."""
    node = FakeNode(Keys(RUN), name="server")
    server = Server(node, config, value_for(config), tmp_path, status=False)
    server.members.alive, server.members.target_alive, server.inbox.t = {0, 1, 2}, True, 0
    server.broadcast(0)
    keys = (node.keys.belief(1), node.keys.target_belief, node.keys.belief(77))
    for key in keys:
        node.deliver_request("ask_belief", Ask(t=0, copies=2), key=key)
        server.handle(node.next_event(0))
    assert [node.leases.take(key) for key in keys] == [2, 2, 1]
    bad = node.deliver_request("ask_belief", b"\x93not an ask", key=node.keys.belief(1))
    server.handle(node.next_event(0))
    assert bad.errors and not bad.oks and bad.finalized and node.counts["rejected"] == 1

    node = FakeNode(Keys(RUN), name="searcher 0")
    searcher = Searcher(node, config, 0)
    asked = (("ask_report", node.keys.report(0)), ("ask_coverage", node.keys.coverage(0, 1)),
             ("ask_coverage", node.keys.coverage(1, 2)), ("ask_coverage", node.keys.coverage(0, 0)))
    for topic, key in asked:
        query = node.deliver_request(topic, Ask(t=0, copies=3), key=key)
        searcher.handle(node.next_event(0))
        assert query.finalized and not query.oks  # nothing sent yet
    assert [node.leases.take(key) for _, key in asked] == [3, 3, 1, 1]
    bad = node.deliver_request("ask_report", Ask(t=0, copies=4), key=node.keys.report(0))  # copies above 3
    searcher.handle(node.next_event(0))
    assert bad.errors and "copies" in bad.errors[0] and node.counts["rejected"] == 1


def test_the_target_answers_a_sense_query_in_the_copies_it_asks_for(config):
    node = FakeNode(Keys(RUN), name="target")
    target = Target(node, config)
    node.deliver_sample("belief", node.keys.target_belief, target_belief_for(config, 0))
    target.handle(node.next_event(0))
    cells = coverage_cells((0, 0), config["sensing_radius"], tuple(config["grid"]))
    query = node.deliver_request("sense", SenseQuery(t=0, id=0, pos=(0, 0), cells=cells, copies=3), key=node.keys.sense(0))
    target.handle(node.next_event(0))
    assert len(query.oks) == 3 and len({payload for _, payload in query.oks}) == 1


def test_a_searcher_asks_for_copies_once_its_belief_is_often_lost(config):
    def answer(key, message):
        if isinstance(message, Ask):
            return [belief_for(config, 0).to_msgpack()], []
        return _presence_answer(config, (0, 0))(key, message)

    node = FakeNode(Keys(RUN), name="searcher 0", answer=answer)
    searcher = Searcher(node, config, 0)
    _through_a_lossy_channel(searcher.inbox.patience.meter, 0.3, 200, np.random.default_rng(0))
    wanted = searcher.inbox.patience.meter.copies
    searcher.inbox.patience.sample(0.0)  # usually at once: the first ask comes after recover_ms
    node.on_send = lambda key, _: key == node.keys.coverage(0, 1) and node.deliver_sample(
        "stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    [(_, ask)] = node.recovery_asks
    assert ask.copies == wanted > 1


# ------------------------------------------------------------------ the timing

def test_the_first_ask_waits_twice_the_median_unasked_wait():
    patience = Patience(recover_s=0.002)
    assert patience.first_s() == pytest.approx(0.002 + INITIAL_WAIT_S)  # no sample yet
    for waited_s in (0.010, 0.011, 0.5, 0.009, 0.012):  # one wait made long by a loss upstream
        patience.sample(waited_s)
    assert patience.first_s() == pytest.approx(0.002 + 2 * 0.011)  # the median: the long one does not count


def test_asks_come_when_due_then_recover_s_apart_then_ever_further_apart():
    patience = Patience(recover_s=0.002)
    patience.sample(0.010)
    asks = Asks(patience, ["a", "b"], now=0.0)
    assert asks.due(["a", "b"], 0.021) == []
    assert asks.wake_s(["a", "b"], 0.021) == pytest.approx(0.001)
    times = []
    now = 0.022
    while now < 1.0:
        if asks.due(["a"], now):
            times.append(now)
        now = round(now + 0.0005, 6)
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert times[0] == pytest.approx(0.022)
    # the first FAST_ASKS asks recover_s apart (the message may only be late upstream), then the gaps double
    assert gaps[:FAST_ASKS + 3] == pytest.approx([0.002] * (FAST_ASKS - 1) + [0.004, 0.008, 0.016, 0.032], abs=6e-4)
    assert max(gaps) <= MAX_ASK_GAP_S + 6e-4 and gaps[-1] == pytest.approx(MAX_ASK_GAP_S, abs=6e-4)


def test_only_publications_are_samples_and_evidence_hurries():
    patience = Patience(recover_s=0.002)
    asks = Asks(patience, ["belief"], now=0.0)
    asks.hurry("belief", 0.001)  # a neighbour's coverage of the step: the belief is out
    assert asks.due(["belief"], 0.001) == ["belief"]
    asks.arrived("belief", 0.004, recovered=True)
    assert list(patience.waits_s) == []  # the answer to the ask: says how long the ask took, not the sender
    asks = Asks(patience, ["belief"], now=1.0)
    asks.hurry("belief", 1.001)
    assert asks.due(["belief"], 1.001) == ["belief"]  # premature: the sender was slow, not lost
    asks.arrived("belief", 1.030)  # ... and its publication came: a sample all the same
    assert list(patience.waits_s) == pytest.approx([0.030])


def test_a_restarted_wait_counts_from_the_evidence_and_samples_from_there():
    patience = Patience(recover_s=0.001)
    patience.sample(0.004)  # the first ask of a wait at 0.009 after it began
    asks = Asks(patience, ["belief"], now=0.0)
    asks.restart(0.006)  # the last neighbour's final coverage: the server is only now about to have every report
    assert asks.due(["belief"], 0.009) == [] and asks.wake_s(["belief"], 0.009) == pytest.approx(0.006)
    assert asks.due(["belief"], 0.0151) == ["belief"]
    asks.restart(0.016)  # asked already: its retries go on as they were
    assert asks.wake_s(["belief"], 0.016) == pytest.approx(0.0001)  # 0.0151 + recover_s, not a new first wait
    asks = Asks(patience, ["belief"], now=1.0)
    asks.restart(1.003)
    asks.arrived("belief", 1.005)
    assert list(patience.waits_s) == pytest.approx([0.004, 0.002])  # measured from the restart


def test_once_half_are_in_the_missing_ones_are_late_after_their_spread():
    patience = Patience(recover_s=0.002)
    for _ in range(5):
        patience.sample(0.100)  # usually slow: the first ask would be at 0.202
    asks = Asks(patience, [0, 1, 2, 3], now=0.0)
    asks.arrived(0, 0.010)
    assert asks.wake_s([1, 2, 3], 0.010) == pytest.approx(0.192)
    asks.arrived(1, 0.014)  # half in, 4 ms apart: the others are late at 0.014 + 0.002 + 0.004
    assert asks.due([2, 3], 0.0199) == []
    assert asks.due([2, 3], 0.020) == [2, 3]


# ------------------------------------------------------------------ the answers

def test_the_server_answers_an_ask_for_a_belief_it_sent_and_only_then(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    server = Server(node, config, value_for(config), tmp_path, status=False)
    server.members.alive = {0, 1, 2}
    server.members.target_alive = True
    early = node.deliver_request("ask_belief", Ask(t=0), key=node.keys.belief(1))
    server.handle(node.next_event(0))
    assert early.finalized and not early.oks and not early.errors  # no b(0) yet: no answer, not an error
    server.inbox.t = 0
    server.broadcast(0)
    for key, kind in ((node.keys.belief(1), Belief), (node.keys.target_belief, TargetBelief)):
        query = node.deliver_request("ask_belief", Ask(t=0), key=key)
        server.handle(node.next_event(0))
        [(reply_key, payload)] = query.oks
        assert reply_key == key and payload == dict(node.sent)[key]  # the very bytes it put
        assert kind.from_msgpack(payload).t == 0
    later = node.deliver_request("ask_belief", Ask(t=1), key=node.keys.belief(1))
    server.handle(node.next_event(0))
    assert not later.oks
    bad = node.deliver_request("ask_belief", Ask(t=0), key=f"mts/v2/{RUN}/server/belief/searcher/x")
    server.handle(node.next_event(0))
    assert bad.errors and node.counts["rejected"] == 1


def test_a_searcher_answers_asks_for_its_report_and_coverage_from_its_cache(config):
    presence = _presence_answer(config, (0, 0))
    node = FakeNode(Keys(RUN), name="searcher 0",  # it may ask for b(1) before the Stop: no answer
                    answer=lambda key, message: ([], []) if isinstance(message, Ask) else presence(key, message))
    searcher = Searcher(node, config, 0)
    early = node.deliver_request("ask_report", Ask(t=0), key=node.keys.report(0))
    node.deliver_sample("belief", node.keys.belief(0), belief_for(config, 0))
    asked_report = node.deliver_request("ask_report", Ask(t=0), key=node.keys.report(0))
    asked_coverage = node.deliver_request("ask_coverage", Ask(t=0), key=node.keys.coverage(0, 1))
    asked_wrong = node.deliver_request("ask_coverage", Ask(t=0), key=node.keys.coverage(1, 2))
    node.deliver_sample("stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    assert early.finalized and not early.oks  # before its step: none yet
    [report] = node.sent_messages(node.keys.report(0), Report)
    assert asked_report.oks == [(node.keys.report(0), report.to_msgpack())]
    [coverage] = node.sent_messages(node.keys.coverage(0, 1), Coverage)
    assert asked_coverage.oks == [(node.keys.coverage(0, 1), coverage.to_msgpack())]
    assert asked_wrong.finalized and not asked_wrong.oks  # not its own mailbox key


# ------------------------------------------------------------------ the wait (one for every role)

class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _waited(make, events=(), *, settled=True):
    """Run the :class:`Wait` that ``make(missing, clock, ask)`` builds on a fake clock, for the item ``"a"``: the pump
    sleeps its timeout (or until the next of ``events``, ``(at, what)``: ``"in"`` the item arrives, ``"hurry"``
    evidence of it); what was missing at the end, the asks' times and the pump's timeouts."""
    clock, asked, timeouts, got = _Clock(), [], [], set()
    pending = sorted(events)
    wait = make(lambda: [] if "a" in got else ["a"], clock, lambda item, copies: asked.append(round(clock.now, 6)))

    def pump(timeout_s):
        timeouts.append(None if timeout_s is None else round(timeout_s, 6))
        if pending and (timeout_s is None or pending[0][0] <= clock.now + timeout_s):
            clock.now, what = max(clock.now, pending[0][0]), pending.pop(0)[1]
            if what == "in":
                got.add("a")
                wait.arrived("a", clock.now)
            else:
                wait.hurry("a", clock.now)
        else:
            assert timeout_s is not None, "a wait forever with nothing to come"
            clock.now += max(timeout_s, 0.001)  # an inbox that is not settled: the next event takes a moment

    missing = wait.run(pump=pump, clock=clock, settled=lambda: settled)
    return missing, asked, timeouts


def _patience(usual_s=0.010):
    patience = Patience(recover_s=0.002)
    patience.sample(usual_s)  # the first ask at 0.002 + 2 * usual_s
    return patience


@pytest.mark.parametrize(("make", "events", "settled", "expected"), [
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, ask=ask, deadline_at=0.05), (), True,
                 (["a"], [], [0.05]), id="no recovery: never asks, to the deadline"),
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, ask=ask), [(0.3, "in")], True,
                 ([], [], [None]), id="no recovery, no deadline: waits for what comes"),
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, patience=_patience(), ask=ask, deadline_at=0.03),
                 (), True, (["a"], [0.022, 0.024, 0.026, 0.028], [0.022, 0.002, 0.002, 0.002, 0.002]),
                 id="asks when due, then recover_s apart, to the deadline"),
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, patience=_patience(), ask=ask, deadline_at=0.03),
                 (), False, (["a"], [], [0.022]),
                 id="an inbox that is not settled: no ask"),
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, patience=_patience(), ask=ask, deadline_at=0.03),
                 [(0.005, "hurry"), (0.006, "in")], True, ([], [0.005], [0.022, 0.002]),
                 id="evidence asks at once"),
    pytest.param(lambda missing, clock, ask: Wait(missing, now=0.0, patience=_patience(), ask=ask, deadline_at=0.03),
                 [(0.004, "in")], True, ([], [], [0.022]), id="in before it is due: nothing asked"),
])
def test_a_wait(make, events, settled, expected):
    missing, asked, timeouts = _waited(make, events, settled=settled)
    if not settled:  # it keeps polling an unsettled inbox without asking, until the deadline
        assert (missing, asked) == expected[:2] and timeouts[0] == expected[2][0]
    else:
        assert (missing, asked, timeouts) == expected


def test_a_wait_that_never_asks_changes_nothing_it_is_told():
    wait = Wait(lambda: ["a"], now=0.0, deadline_at=1.0)
    wait.hurry("a", 0.0)
    wait.restart(0.0)
    wait.arrived("a", 0.1, recovered=True)
    assert not wait.asks and not wait.asked("a") and wait.poll(0.5, settled=True) == pytest.approx(0.5)


@pytest.mark.parametrize(("seen", "recovered", "expected"), [
    (False, False, BeliefInbox.NEW), (False, True, BeliefInbox.NEW),
    (True, False, BeliefInbox.AGAIN), (True, True, BeliefInbox.DUPLICATE),
])
def test_what_a_belief_is(seen, recovered, expected):
    assert BeliefInbox(recover_s=0.001, keep=2).take(3, seen=seen, recovered=recovered) == expected


def test_a_belief_whose_answer_came_first_is_a_duplicate_when_its_publication_comes():
    inbox = BeliefInbox(recover_s=0.001, keep=2)
    _noted(inbox.patience.meter, "." * 7)
    inbox.patience.lost(3)  # b(3) came as the answer to an ask
    assert inbox.take(3, seen=False, recovered=True) == BeliefInbox.NEW and inbox.recovered
    assert inbox.take(3, seen=True, recovered=False) == BeliefInbox.DUPLICATE  # its publication: late, not lost
    assert inbox.patience.meter.loss() == 0.0
    assert inbox.take(3, seen=True, recovered=False) == BeliefInbox.AGAIN  # then: the server sent it again


# ------------------------------------------------------------------ each role's wait, on its keys

def _server_missing_a_report(config, value, tmp_path):
    """Searcher 2's report of step 0 was lost; asked, it sends it again."""
    reports = {}
    node = FakeNode(Keys(RUN), name="server", answer=lambda key, message: ([reports[key]] if key in reports else [], []))
    server = Server(node, config, value, tmp_path)
    server.members.alive, server.members.target_alive, server.inbox.t = {0, 1, 2}, True, 0
    if server.inbox.report_patience is not None:
        server.inbox.report_patience.sample(0.001)
    server.broadcast(0)
    for j, pos in initial_positions(config).items():
        bits = (0,) * len(coverage_cells(pos, config["sensing_radius"], tuple(config["grid"])))
        report = Report(t=0, id=j, pos=pos, bits=bits)
        if j < 2:
            node.deliver_sample("report", node.keys.report(j), report)
        else:
            reports[node.keys.report(j)] = report.to_msgpack()
    node.deliver_sample("truth", node.keys.truth, Truth(t=0, pos=(2, 2)))
    server.collect(0)
    return node, node.keys.report(2), set(server.inbox.reports) == {0, 1, 2}


def _searcher_missing_its_belief(config, value, tmp_path):
    """Its b(0) was lost; asked, the server sends it again, and the searcher steps on it."""
    def answer(key, message):
        if isinstance(message, Ask):
            return [belief_for(config, 0).to_msgpack()], []
        return _presence_answer(config, (0, 0))(key, message)

    node = FakeNode(Keys(RUN), name="searcher 0", answer=answer)
    searcher = Searcher(node, config, 0)
    searcher.inbox.patience.sample(0.0)  # usually at once: the first ask comes after recover_ms
    node.on_send = lambda key, _: key == node.keys.coverage(0, 1) and node.deliver_sample(
        "stop", node.keys.stop, Stop(t=0, reason="max_steps"))
    searcher.run()
    return node, node.keys.belief(0), len(node.sent_messages(node.keys.report(0), Report)) == 1


def _target_shown_its_belief_is_out(config, value, tmp_path):
    """Its b(0) is late by far less than its usual wait (20 s), but a sense query of step 0 shows it is out."""
    node = FakeNode(Keys(RUN), name="target", answer=lambda key, message: ([target_belief_for(config, 0).to_msgpack()],
                                                                          []),
                    on_send=lambda key, _: key == node.keys.truth and node.deliver_sample(
                        "stop", node.keys.stop, Stop(t=0, reason="max_steps")))
    target = Target(node, config)
    for _ in range(5):
        target.inbox.patience.sample(10.0)
    cells = coverage_cells((0, 0), config["sensing_radius"], tuple(config["grid"]))
    query = node.deliver_request("sense", SenseQuery(t=0, id=0, pos=(0, 0), cells=cells), key=node.keys.sense(0))
    started = time.monotonic()
    target.run()
    # at once, not after the usual wait; and the query that waited for the move is answered
    return node, node.keys.target_belief, time.monotonic() - started < 5.0 and target.t == 0 and len(query.oks) == 1


@pytest.mark.parametrize("lost", [_server_missing_a_report, _searcher_missing_its_belief,
                                  _target_shown_its_belief_is_out])
def test_each_role_asks_for_what_it_misses_on_its_key_and_counts_it_recovered(lost, config, value_for, tmp_path):
    node, key, done = lost(config, value_for(config), tmp_path)
    asked = [k for k, _ in node.recovery_asks]  # once, or again if its answer took 2 ms on a loaded machine
    assert done and asked and set(asked) == {key} and node.counts["asked"] == len(asked)
    assert node.counts["recovered"] == 1


def test_without_recovery_the_server_never_asks(value_for, tmp_path, tiny_config):
    config = tiny_config("max_steps=4", "network.deadline_ms=30", 'target_policy="random"', "network.recover=false")
    node, _, done = _server_missing_a_report(config, value_for(config), tmp_path)
    assert not done and node.recovery_asks == [] and node.counts["asked"] == 0  # its report missing at the deadline

