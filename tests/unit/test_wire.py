"""The wire protocol without processes: keys, message round trips, and every decode failure a DecodeError."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.contract.faultsfile import MessageFault, ProcessFault, read_faults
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
    check_belief,
    check_coverage,
    check_join,
    check_report,
    check_sense_query,
    check_target_belief,
    check_window,
)
from common.errors import ConfigError, DecodeError
from common.model.config import resolve
from common.model.geometry import coverage_cells
from common.net.faults import MessageFaults

KEYS = Keys("r1")


def test_keys_have_the_contract_layout():
    assert KEYS.belief(2) == "mts/v2/r1/server/belief/searcher/2"
    assert KEYS.target_belief == "mts/v2/r1/server/belief/target"
    assert KEYS.coverage(3, 5) == "mts/v2/r1/searcher/3/coverage/5"
    assert KEYS.coverage_inbox(5) == "mts/v2/r1/searcher/*/coverage/5"
    assert KEYS.report(0) == "mts/v2/r1/searcher/0/report"
    assert KEYS.sense(3) == "mts/v2/r1/target/sense/3" and KEYS.truth == "mts/v2/r1/target/truth"
    assert KEYS.sense_all == "mts/v2/r1/target/sense/*" and KEYS.parse_sense(KEYS.sense(3)) == 3
    assert KEYS.join("searcher", 2) == "mts/v2/r1/control/join/searcher/2"
    assert KEYS.join("searcher") == "mts/v2/r1/control/join/searcher"
    assert KEYS.join("target") == "mts/v2/r1/control/join/target"
    for role, node_id in (("searcher", 2), ("searcher", None), ("target", None)):
        assert KEYS.parse_join(KEYS.join(role, node_id)) == (role, node_id)
    for bad in ("mts/v2/r1/control/join", "mts/v2/r1/control/join/searcher/x", "mts/v2/r1/control/join/king",
                "mts/v2/r1/control/join/searcher/1/2", "mts/v2/r2/control/join/target"):
        with pytest.raises(DecodeError):
            KEYS.parse_join(bad)
    for bad in ("mts/v2/r1/target/sense", "mts/v2/r1/target/sense/*", "mts/v2/r1/target/sense/1/2",
                "mts/v2/r2/target/sense/1"):
        with pytest.raises(DecodeError):
            KEYS.parse_sense(bad)
    assert KEYS.alive("searcher", 4) == "mts/v2/r1/alive/searcher/4"
    assert KEYS.searcher_id(KEYS.report(12)) == 12
    assert KEYS.parse_coverage(KEYS.coverage(3, 5)) == (3, 5)
    assert KEYS.parse_alive(KEYS.alive("target")) == ("target", 0)
    for bad in ("mts/v2/r2/searcher/1/report", "mts/v2/r1/searcher/-1/report", "mts/v2/r1/searcher/1"):
        with pytest.raises(DecodeError):
            KEYS.searcher_id(bad)
    for bad in ("mts/v2/r1/searcher/1/coverage", "mts/v1/r1/searcher/1/coverage/2", "mts/v2/r1/searcher/1/report/2",
                "mts/v2/r1/searcher/1/coverage/x"):
        with pytest.raises(DecodeError):
            KEYS.parse_coverage(bad)
    with pytest.raises(ConfigError):
        Keys("a/b")


def test_belief_round_trip_is_bit_exact():
    rng = np.random.default_rng(1)
    prior = rng.random((4, 7))
    msg = Belief(t=3, origin=(2, 0), prior=prior, pi=np.full((3, 3), 1 / 9), deadline_ms=50,
                 peers=((0, 1, 1), (2, 3, 6)), send_to=(0, 4))
    back = Belief.from_msgpack(msg.to_msgpack())
    assert back.prior.tobytes() == prior.tobytes() and back.prior.shape == (4, 7)
    assert back.peers == ((0, 1, 1), (2, 3, 6)) and back.send_to == (0, 4) and back.t == 3 and back.origin == (2, 0)
    target = TargetBelief(t=3, prior=prior, positions=((0, 1, 1),))
    assert TargetBelief.from_msgpack(target.to_msgpack()).prior.tobytes() == prior.tobytes()
    assert TargetBelief.from_msgpack(TargetBelief(t=1, prior=None, positions=()).to_msgpack()).prior is None


def test_belief_context_checks():
    shape = (10, 10)
    msg = Belief(t=3, origin=(2, 2), prior=np.full((5, 5), 0.5), pi=np.full((3, 3), 1 / 9), deadline_ms=50,
                 peers=((0, 1, 1),), send_to=(0, 2))
    assert check_belief(msg, shape=shape, target_mobility=1, ids=[0, 1, 2], searcher_id=1) is msg
    check_window(msg, position=(4, 4), radius=2, shape=shape)
    with pytest.raises(DecodeError, match="does not hold the cells within 2 of"):
        check_window(msg, position=(5, 4), radius=2, shape=shape)
    for kw, match in [(dict(searcher_id=0), "neighbour 0 is not another searcher"),
                      (dict(ids=[0, 1]), "neighbour 2 is not another searcher"),
                      (dict(shape=(6, 10)), "off the 6x10 grid"), (dict(target_mobility=2), "pi of shape")]:
        with pytest.raises(DecodeError, match=match):
            check_belief(msg, **{**dict(shape=shape, target_mobility=1, ids=[0, 1, 2], searcher_id=1), **kw})
    target = TargetBelief(t=1, prior=None, positions=((4, 0, 0),))
    with pytest.raises(DecodeError, match="no prior"):
        check_target_belief(target, shape=shape, ids=[4], needs_prior=True)
    with pytest.raises(DecodeError, match="unknown searcher"):
        check_target_belief(target, shape=shape, ids=[0], needs_prior=False)


@pytest.mark.parametrize("msg", [
    Coverage(t=1, id=2, round=0, pos=(3, 4)),
    Report(t=5, id=1, pos=(0, 0), bits=(0, 1, 1, 0)),
    SenseQuery(t=2, id=0, pos=(0, 0), cells=((0, 0), (0, 1))),
    SenseReply(t=2, id=0, presence=(0, 1)),
    Truth(t=9, pos=(2, 2)),
    JoinRequest(role="searcher", id=None),
    JoinRequest(role="searcher", id=3, asker="5f0c2a"),
    Stop(t=4, reason="detected"),
])
def test_round_trip(msg):
    assert type(msg).from_msgpack(msg.to_msgpack()) == msg


@pytest.mark.parametrize("asker", ["", "x" * 65, 7, ["a"]])
def test_a_join_request_with_a_bad_asker_is_refused(asker):
    payload = msgpack.packb({"v": 2, "kind": "join", "role": "searcher", "id": 1, "asker": asker})
    with pytest.raises(DecodeError, match="field 'asker'"):
        JoinRequest.from_msgpack(payload)


def test_join_reply_carries_the_resolved_config_and_the_sensor():
    config = resolve({"searchers": {"count": 2, "pd": 0.7, "pf": 0.2}})
    back = JoinReply.from_msgpack(JoinReply(role="searcher", id=1, config=config, pd=0.7, pf=0.2).to_msgpack())
    assert back.config == config and (back.pd, back.pf) == (0.7, 0.2)
    with pytest.raises(DecodeError, match="differ from the config"):
        JoinReply.from_msgpack(JoinReply(role="searcher", id=1, config=config, pd=0.9, pf=0.2).to_msgpack())
    bad = {**config, "alpha": 7}
    with pytest.raises(DecodeError, match="alpha"):
        JoinReply.from_msgpack(JoinReply(role="target", id=0, config=bad, pd=None, pf=None).to_msgpack())


@pytest.mark.parametrize("payload, match", [
    (b"\xc1", "not a msgpack payload"),
    (msgpack.packb([1]), "not a map"),
    (msgpack.packb({"v": 1, "kind": "report"}), "unsupported protocol version"),
    (msgpack.packb({"v": 2, "kind": "truth"}), "expected a report"),
    (msgpack.packb({"v": 2, "kind": "report", "t": -1, "id": 0, "pos": [0, 0], "bits": []}), "out of range"),
    (msgpack.packb({"v": 2, "kind": "report", "t": True, "id": 0, "pos": [0, 0], "bits": []}), "integer"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0], "bits": []}), "row, col"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0, 0], "bits": [2]}), "bits"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [True, 0], "bits": []}), "row, col"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0, 0.5], "bits": []}), "row, col"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0, 10**10], "bits": []}), "row, col"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0, 0], "bits": [True]}), "bits"),
    (msgpack.packb({"v": 2, "kind": "report", "t": 0, "id": 0, "pos": [0, 0], "bits": [1.0]}), "bits"),
])
def test_bad_reports_raise_decode_error(payload, match):
    with pytest.raises(DecodeError, match=match):
        Report.from_msgpack(payload)


def _belief_map(**changes):
    good = Belief(t=0, origin=(0, 0), prior=np.full((2, 2), 0.5), pi=np.full((3, 3), 1 / 9), deadline_ms=5,
                  peers=(), send_to=())
    m = msgpack.unpackb(good.to_msgpack())
    m.update(changes)
    return msgpack.packb(m)


@pytest.mark.parametrize("changes, match", [
    ({"prior": {"shape": [2, 2], "data": b"\0" * 31}}, "float64"),
    ({"prior": {"shape": [2, 2], "data": np.full(4, np.nan).tobytes()}}, "not finite"),
    ({"prior": {"shape": [2, 2], "data": np.full(4, 1.5).tobytes()}}, "outside"),
    ({"prior": {"shape": [2, 2], "data": np.array([0.5, -0.1, 0.5, 0.5]).tobytes()}}, "outside"),
    ({"prior": {"shape": [2, 2], "data": np.array([0.5, np.inf, 0.5, 0.5]).tobytes()}}, "not finite"),
    ({"pi": {"shape": [3, 3], "data": np.array([0.5, -0.25, 0.75] + [0.0] * 6).tobytes()}}, "distribution"),
    ({"pi": {"shape": [2, 2], "data": np.full(4, 0.25).tobytes()}}, "odd square"),
    ({"pi": {"shape": [3, 3], "data": np.full(9, 0.2).tobytes()}}, "distribution"),
    ({"pi": {"shape": [3, 3], "data": np.array([np.nan] + [0.125] * 8).tobytes()}}, "not finite"),
    ({"pi": {"shape": [3, 3], "data": np.array([np.inf, -np.inf] + [0.0] * 6 + [1.0]).tobytes()}}, "not finite"),
    ({"prior": {"shape": [2, 2], "data": np.array([0.5, -np.inf, 0.5, 0.5]).tobytes()}}, "not finite"),
    ({"send_to": [2, 1]}, "sorted"),
    ({"peers": [[1, 0, 0], [1, 2, 2]]}, "sorted"),
    ({"peers": [[1, 0]]}, r"\[id, row, col\]"),
    ({"origin": [0]}, "row, col"),
    ({"deadline_ms": 0}, "out of range"),
])
def test_bad_beliefs_raise_decode_error(changes, match):
    with pytest.raises(DecodeError, match=match):
        Belief.from_msgpack(_belief_map(**changes))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_decode_or_raise_decode_error(data):
    for cls in (Belief, TargetBelief, Coverage, Report, SenseQuery, SenseReply, Truth, JoinRequest, JoinReply, Stop):
        try:
            cls.from_msgpack(data)
        except DecodeError:
            pass


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["v", "kind", "t", "id", "pos", "bits", "round", "cells", "prior", "origin",
                                        "peers", "send_to", "positions"]),
                       st.one_of(st.integers(-3, 3), st.text(max_size=3), st.lists(st.integers(-1, 2), max_size=3),
                                 st.none(), st.booleans()), max_size=9))
def test_arbitrary_maps_decode_or_raise_decode_error(fields):
    data = msgpack.packb({"v": 2, **fields})
    for cls in (Belief, TargetBelief, Coverage, Report, SenseQuery, Truth):
        try:
            cls.from_msgpack(data)
        except DecodeError:
            pass


def test_context_checks():
    shape = (5, 5)
    ok = Report(t=2, id=1, pos=(1, 1), bits=(0,) * 9)
    check_report(ok, key_id=1, ids=[0, 1], shape=shape, radius=1, mobility=1, last=(1, (0, 0)))
    cases = [
        (dict(key_id=0), "id 1 in the payload differs from id 0 in the key"),
        (dict(ids=[0]), "unknown searcher"),
        (dict(last=(1, (3, 3))), "not a feasible move"),
    ]
    for change, match in cases:
        kw = {**dict(key_id=1, ids=[0, 1], shape=shape, radius=1, mobility=1, last=(1, (0, 0))), **change}
        with pytest.raises(DecodeError, match=match):
            check_report(ok, **kw)
    with pytest.raises(DecodeError, match="bits for a coverage square"):
        check_report(Report(t=2, id=1, pos=(0, 0), bits=(0,) * 9), key_id=1, ids=[1], shape=shape, radius=1,
                     mobility=1, last=None)
    with pytest.raises(DecodeError, match="off the"):
        check_coverage(Coverage(t=1, id=0, round=0, pos=(5, 0)), key_id=0, ids=[0], shape=shape, mobility=1,
                       rounds=0, last=None)
    with pytest.raises(DecodeError, match="above negotiation_rounds"):
        check_coverage(Coverage(t=1, id=0, round=2, pos=(0, 0)), key_id=0, ids=[0], shape=shape, mobility=1,
                       rounds=1, last=None)
    square = coverage_cells((2, 2), 1, shape)
    sense = {"key_id": 0, "ids": [0], "shape": shape, "radius": 1, "mobility": 1, "last": (0, (2, 2)), "target_t": 0}
    check_sense_query(SenseQuery(t=0, id=0, pos=(2, 2), cells=square), **sense)
    check_sense_query(SenseQuery(t=1, id=0, pos=(3, 3), cells=coverage_cells((3, 3), 1, shape)), **sense)
    with pytest.raises(DecodeError, match="coverage square"):
        check_sense_query(SenseQuery(t=0, id=0, pos=(2, 2), cells=square[:-1]), **sense)
    with pytest.raises(DecodeError, match="differs from id 1 in the key"):
        check_sense_query(SenseQuery(t=0, id=0, pos=(2, 2), cells=square), **{**sense, "key_id": 1})
    with pytest.raises(DecodeError, match="not a feasible move"):  # two cells in one step
        check_sense_query(SenseQuery(t=1, id=0, pos=(4, 2), cells=coverage_cells((4, 2), 1, shape)), **sense)
    with pytest.raises(DecodeError, match="ahead of the run"):
        check_sense_query(SenseQuery(t=2, id=0, pos=(2, 2), cells=square), **sense)
    check_join(JoinRequest(role="searcher", id=1), key_identity=("searcher", 1))
    check_join(JoinRequest(role="target", id=None), key_identity=("target", None))
    for request, identity in ((JoinRequest(role="searcher", id=0), ("searcher", 1)),
                              (JoinRequest(role="searcher", id=None), ("searcher", 1)),
                              (JoinRequest(role="searcher", id=1), ("target", None))):
        with pytest.raises(DecodeError, match="differs from"):
            check_join(request, key_identity=identity)


def test_faults_file_is_validated(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text("[messages.report]\ndrop = 0.5\ndelay_ms = 3\n[[process]]\nrole = \"searcher\"\nid = 1\n"
                    "kill_at_step = 4\n")
    faults = read_faults(str(path))
    assert dict(faults.messages) == {"report": MessageFault(drop=0.5, delay_ms=3.0)}
    assert faults.processes == (ProcessFault(role="searcher", id=1, kill_at_step=4),)
    path.write_text("[[process]]\nrole = \"searcher\"\nid = 0\nkill_at_step = 2\nrestart_after_s = 0.5\n")
    assert read_faults(str(path)).processes == (ProcessFault(role="searcher", id=0, kill_at_step=2, restart_after_s=0.5),)
    path.write_text("[[process]]\nrole = \"target\"\npartition_at_step = 4\npartition_ms = 250\n")
    assert read_faults(str(path)).processes == (ProcessFault(role="target", partition_at_step=4, partition_ms=250),)
    path.write_text("[[process]]\nrole = \"server\"\nstall_ms = 40\nstall_from_step = 5\n")
    assert read_faults(str(path)).processes == (ProcessFault(role="server", stall_ms=40, stall_from_step=5),)
    for text, match in [
        ("[messages.radio]\ndrop = 0.1\n", "unknown channel"),
        ("[messages.report]\ndrop = 1.5\n", r"messages.report.drop = 1.5"),
        ("[messages.report]\nloss = 0.1\n", "unknown key"),
        ("[[process]]\nrole = \"searcher\"\n", "needs its integer id"),
        ("[[process]]\nrole = \"target\"\npause_at_step = 3\n", "go together"),
        ("[[process]]\nrole = \"searcher\"\nid = 1\nrestart_after_s = 1\n", "needs kill_at_step"),
        ("[[process]]\nrole = \"searcher\"\nid = 1\nkill_at_step = 2\nrestart_after_s = -1\n",
         r"restart_after_s = -1: must be seconds"),
        ("[[process]]\nrole = \"target\"\nstall_ms = 0\n", r"stall_ms = 0: must be milliseconds in \(0, 800\]"),
        ("[[process]]\nrole = \"target\"\nstall_ms = 1200\n", "outlasts the 1 s liveliness lease"),
        ("[[process]]\nrole = \"target\"\nstall_ms = 50\npause_at_step = 1\npause_steps = 2\n", "cannot share"),
        ("[[process]]\nrole = \"target\"\nstall_from_step = 3\n", "needs stall_ms"),
        ("[[process]]\nrole = \"target\"\nstall_ms = 50\nstall_from_step = -1\n", "stall_from_step = -1"),
        ("[[process]]\nrole = \"server\"\npartition_at_step = 3\n", "partition_at_step and partition_ms go together"),
        ("[[process]]\nrole = \"server\"\npartition_at_step = 3\npartition_ms = 0\n",
         r"partition_ms = 0: must be milliseconds in \(0, 600000\]"),
        ("[[process]]\nrole = \"server\"\npartition_at_step = -2\npartition_ms = 10\n", "partition_at_step = -2"),
    ]:
        path.write_text(text)
        with pytest.raises(ConfigError, match=match):
            read_faults(str(path))


def test_message_faults_are_seeded():
    spec = {"report": MessageFault(drop=0.3, delay_ms=2.0, jitter_ms=1.0, duplicate=0.3, reorder=0.2)}

    def plans(name="searcher 1"):
        faults = MessageFaults(spec, seed=4, name=name)
        return [faults.plan("report") for _ in range(200)]

    first = plans()
    assert first == plans() and first != plans("searcher 2")
    assert any(p == [] for p in first) and any(len(p) == 2 for p in first)
    assert all(d >= 0.002 for p in first for d in p)
    assert MessageFaults(spec, seed=4, name="searcher 1").plan("belief") == [0.0]
