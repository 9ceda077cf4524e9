"""One certificate, one voice (issue 28; docs/secure-mode.md, "Keys and rights"), at the receivers: the
target and the server refuse and count a query that names another identity than its key's, and the target
answers one square per searcher and step, reachable from the last it answered."""

from __future__ import annotations

import pytest

from common.contract.keys import Keys
from common.contract.messages import JoinReply, JoinRequest, SenseQuery, SenseReply, TargetBelief
from common.model.agents import initial_positions
from common.model.geometry import coverage_cells
from common.net.fake import FakeNode
from server.main import Server
from target.main import Target

RUN = "unit"


@pytest.fixture
def config(tiny_config):
    return tiny_config("max_steps=4", "network.deadline_ms=40", 'target_policy="random"')


def _moved(config, node: FakeNode, target: Target, *, to_step: int) -> None:
    for t in range(to_step + 1):
        positions = tuple((j, *p) for j, p in initial_positions(config).items())
        node.deliver_sample("belief", node.keys.target_belief, TargetBelief(t=t, prior=None, positions=positions))
        target.handle(node.next_event(0))


def _handle_all(node: FakeNode, role) -> None:
    while not node.inbox.empty():
        role.handle(node.next_event(0))


def _query(config, sid: int, t: int, pos) -> SenseQuery:
    return SenseQuery(t=t, id=sid, pos=pos, cells=tuple(coverage_cells(pos, config["sensing_radius"],
                                                                        tuple(config["grid"]))))


def test_a_sense_query_is_answered_only_for_its_own_keys_searcher(config):
    node = FakeNode(Keys(RUN), name="target")
    target = Target(node, config)
    _moved(config, node, target, to_step=0)
    start = initial_positions(config)
    forged = node.deliver_request("sense", _query(config, 0, 0, start[0]), key=node.keys.sense(1))
    real = node.deliver_request("sense", _query(config, 0, 0, start[0]), key=node.keys.sense(0))
    _handle_all(node, target)
    assert forged.oks == [] and "differs from id 1 in the key" in forged.errors[0] and forged.finalized
    [(key, payload)] = real.oks  # the forgery did not take its place
    assert key == node.keys.sense(0) and SenseReply.from_msgpack(payload).id == 0
    assert node.counts["rejected"] == 1


def test_the_target_answers_one_reachable_square_per_searcher_and_step(config):
    node = FakeNode(Keys(RUN), name="target")
    target = Target(node, config)
    _moved(config, node, target, to_step=1)
    start = initial_positions(config)[0]
    far = (start[0] + 2 * config["searcher_mobility"] + 1, start[1])
    near = (start[0] + config["searcher_mobility"], start[1])
    unreachable = node.deliver_request("sense", _query(config, 0, 1, far), key=node.keys.sense(0))
    first = node.deliver_request("sense", _query(config, 0, 1, near), key=node.keys.sense(0))
    second = node.deliver_request("sense", _query(config, 0, 1, start), key=node.keys.sense(0))  # another square
    again = node.deliver_request("sense", _query(config, 0, 1, near), key=node.keys.sense(0))
    ahead = node.deliver_request("sense", _query(config, 0, 3, near), key=node.keys.sense(0))  # two steps ahead
    _handle_all(node, target)
    assert unreachable.oks == [] and "not a feasible move" in unreachable.errors[0]
    assert len(first.oks) == 1 and again.oks == first.oks  # the same answer, cached
    assert second.oks == [] and "not a feasible move" in second.errors[0]  # one position per step
    assert ahead.oks == [] and "ahead of the run" in ahead.errors[0]
    assert node.counts["rejected"] == 3


def test_the_server_refuses_and_counts_a_join_that_names_another_identity(config, value_for, tmp_path):
    node = FakeNode(Keys(RUN), name="server")
    server = Server(node, config, value_for(config), tmp_path, status=False)
    forged = node.deliver_request("join", JoinRequest(role="searcher", id=0), key=node.keys.join("searcher", 1))
    as_target = node.deliver_request("join", JoinRequest(role="target", id=None), key=node.keys.join("searcher", 1))
    real = node.deliver_request("join", JoinRequest(role="searcher", id=0), key=node.keys.join("searcher", 0))
    _handle_all(node, server)
    for query in (forged, as_target):
        assert query.oks == [] and "differs from" in query.errors[0] and query.finalized
    [(key, payload)] = real.oks  # its id was not taken by the forgery
    assert key == node.keys.join("searcher", 0) and JoinReply.from_msgpack(payload).id == 0
    assert node.counts["rejected"] == 2
