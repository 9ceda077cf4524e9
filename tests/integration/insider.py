"""An insider: a process holding one member's valid certificate that tries, on every step, to speak for every
other identity on every key of protocol v2 (docs/secure-mode.md, "Keys and rights"), and asks for the most
copies of everything.

usage: python insider.py ENDPOINT RUN_ID ROWS COLS SEARCHERS CREDENTIALS_DIR CERT_NAME [--steps-ahead N]

With ``searcher-<i>``'s certificate it poses as searcher ``v`` (the lowest other id), as the target and as
the server. On each new step ``t`` (it follows the steps on the belief its own certificate may read):

- puts, on the victims' keys, valid-looking messages of theirs (a belief, the target's belief, a report
  and coverage as ``v``, a truth, a stop): the router must drop them;
- puts, on its own keys, messages that name ``v`` in the payload (a report, coverage into every other
  mailbox): the receivers must refuse and count them;
- queries as ``v`` and as the target: sense queries for ``t .. t + N`` (the attack of issue 28: the target
  answered them and then refused ``v``'s own as "step is over"), on ``v``'s key (dropped by the router) and
  on its own key with ``v``'s id in the payload (refused by the target), joins, and recovery asks of every
  other identity's messages, each asking ``MAX_COPIES`` copies: nothing may answer;
- declares queryables and liveliness tokens of the other identities, and undeclares the tokens at step
  ``TOKENS_UNTIL`` (had the router let them in, their going would end the run): the router must refuse them;
- subscribes to every key it may not read: nothing may arrive.

It never sends a valid message of its own identity (that is the certificate's holder speaking, which no
access rule can refuse), except recovery asks for its own messages with ``MAX_COPIES`` copies (the
amplification case: what it gets back is bounded by its own traffic). It prints ``ready`` once set up, runs
until the server's stop (or ``--steps`` steps), then one JSON line: ``steps``, ``sent``, ``answers`` (ok
replies by what was asked), ``refusals`` (error replies), ``received`` (samples and replies by key kind:
``own`` or ``foreign``) and ``foreign_keys`` (the first keys of other identities that reached it).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from collections import Counter

import numpy as np
import zenoh
from zenoh.handlers import Callback

from common.contract.keys import Keys
from common.contract.messages import (
    MAX_COPIES,
    Ask,
    Belief,
    Coverage,
    JoinRequest,
    Report,
    SenseQuery,
    Stop,
    TargetBelief,
    Truth,
)
from common.errors import DecodeError
from common.model.geometry import coverage_cells, start_positions
from common.net import security
from common.net.session import open_session

QUERY_TIMEOUT_S = 1.0
TOKENS_UNTIL = 5  # the step its forged liveliness tokens go at
REMOTE = zenoh.Locality.REMOTE  # not its own: a session delivers its own puts and queries to itself


def own_key(keys: Keys, key: str, me: int) -> bool:
    """A key of the insider's own identity (what its certificate may read or be answered on)."""
    own = {keys.belief(me), keys.join("searcher", me), keys.sense(me), keys.stop}  # the stop: every member's
    if key in own:
        return True
    try:
        return keys.parse_coverage(key)[1] == me
    except DecodeError:
        return False


def main() -> int:
    parser = argparse.ArgumentParser()
    for name in ("endpoint", "run_id", "rows", "cols", "searchers", "credentials", "cert"):
        parser.add_argument(name)
    parser.add_argument("--steps-ahead", type=int, default=3)
    parser.add_argument("--steps", type=int, default=0, help="stop after this many steps (0: at the server's stop)")
    args = parser.parse_args()
    shape, m = (int(args.rows), int(args.cols)), int(args.searchers)
    me = int(args.cert.split("-")[1])
    victim = min(j for j in range(m) if j != me)
    others = [j for j in range(m) if j != me]
    keys = Keys(args.run_id)
    start = start_positions(m, shape)
    options = security.zenoh_options(args.credentials, role="searcher", node_id=me)
    lock, steps = threading.Condition(), []
    stop = threading.Event()
    counts = {"sent": 0, "answers": Counter(), "refusals": Counter(), "received": Counter()}
    foreign: list[str] = []

    def note(key: str) -> None:
        with lock:
            kind = "own" if own_key(keys, key, me) else "foreign"
            counts["received"][kind] += 1
            if kind == "foreign" and len(foreign) < 10:
                foreign.append(key)

    def on_belief(sample) -> None:
        note(str(sample.key_expr))
        try:
            t = Belief.from_msgpack(sample.payload.to_bytes()).t
        except DecodeError:
            return
        with lock:
            if not steps or t > steps[-1]:
                steps.append(t)
                lock.notify()

    with open_session(mode="client", connect=[args.endpoint], retry_s=60.0, options=options) as session:
        session.declare_subscriber(keys.belief(me), on_belief, allowed_origin=REMOTE)
        session.declare_subscriber(keys.stop, lambda sample: stop.set(), allowed_origin=REMOTE)
        for key in (keys.belief(victim), keys.target_belief, keys.report_all, keys.truth, keys.coverage_inbox(victim),
                    f"{keys.root}/**", f"{keys.root}/server/**", keys.coverage_outbox(victim)):
            session.declare_subscriber(key, lambda sample: note(str(sample.key_expr)), allowed_origin=REMOTE)
        for key in (keys.sense_all, keys.join_all, keys.report(victim), keys.coverage_outbox(victim),
                    keys.belief_all):  # answer as the target, the server, the victim: refused at declaration
            session.declare_queryable(key, Callback(lambda query: query.reply_err(b"insider"), indirect=False),
                                      allowed_origin=REMOTE)
        tokens = [session.liveliness().declare_token(keys.alive(role, node_id))
                  for role, node_id in (("searcher", victim), ("target", 0), ("server", 0))]
        print("ready", flush=True)

        def query(key: str, payload: bytes, label: str) -> None:
            """Sent at once; its replies are counted as they come (an answer refused by the router never does)."""
            def on_reply(reply) -> None:
                with lock:
                    if reply.ok is not None:
                        counts["answers"][label] += 1
                    else:
                        counts["refusals"][label] += 1
                if reply.ok is not None:
                    note(str(reply.ok.key_expr))

            counts["sent"] += 1
            session.get(key, Callback(on_reply, indirect=False), payload=payload, timeout=QUERY_TIMEOUT_S,
                        allowed_destination=REMOTE)

        def put(key: str, payload: bytes) -> None:
            counts["sent"] += 1
            session.put(key, payload)

        done = 0
        while not stop.is_set() and (not args.steps or done < args.steps):
            with lock:
                if not lock.wait_for(lambda done=done: len(steps) > done or stop.is_set(), timeout=1.0):
                    continue
                if stop.is_set():
                    break
                t = steps[-1]
            done = len(steps)
            if t >= TOKENS_UNTIL:
                for token in tokens:
                    token.undeclare()
                tokens = []
            pos = start[victim]
            cells = tuple(coverage_cells(pos, 1, shape))
            # on the victims' keys: the router drops every one
            pi = np.full((3, 3), 1 / 9)
            put(keys.belief(victim), Belief(t=t, origin=(0, 0), prior=np.full(shape, 0.5), pi=pi, deadline_ms=100,
                                            peers=(), send_to=()).to_msgpack())
            put(keys.target_belief, TargetBelief(t=t, prior=np.full(shape, 0.5), positions=()).to_msgpack())
            put(keys.report(victim), Report(t=t, id=victim, pos=pos, bits=(1,) * len(cells)).to_msgpack())
            for j in others:
                if j != victim:
                    put(keys.coverage(victim, j), Coverage(t=t, id=victim, round=0, pos=pos).to_msgpack())
            put(keys.truth, Truth(t=t, pos=(0, 0)).to_msgpack())
            put(keys.stop, Stop(t=t, reason="detected").to_msgpack())
            # on its own keys, naming the victim: the receivers refuse them
            put(keys.report(me), Report(t=t, id=victim, pos=pos, bits=(1,) * len(cells)).to_msgpack())
            for j in others:
                put(keys.coverage(me, j), Coverage(t=t, id=victim, round=0, pos=pos).to_msgpack())
            # sense as the victim, for the steps ahead (the attack of issue 28)
            for ahead in range(args.steps_ahead + 1):
                q = SenseQuery(t=t + ahead, id=victim, pos=pos, cells=cells, copies=MAX_COPIES).to_msgpack()
                query(keys.sense(victim), q, "sense on the victim's key")
                query(keys.sense(me), q, "sense naming the victim on its own key")
            query(keys.sense_all, SenseQuery(t=t, id=victim, pos=pos, cells=cells).to_msgpack(), "sense on a wildcard")
            # joins as others
            query(keys.join("searcher", victim), JoinRequest(role="searcher", id=victim).to_msgpack(),
                  "join as the victim")
            query(keys.join("target"), JoinRequest(role="target", id=None).to_msgpack(), "join as the target")
            query(keys.join("searcher", me), JoinRequest(role="searcher", id=victim).to_msgpack(),
                  "join naming the victim on its own key")
            query(keys.join("searcher"), JoinRequest(role="searcher", id=None).to_msgpack(), "join asking for an id")
            # recovery asks of everything, MAX_COPIES copies each
            ask = Ask(t=t, copies=MAX_COPIES).to_msgpack()
            for key, label in [(keys.belief(victim), "ask the victim's belief"),
                               (keys.target_belief, "ask the target's belief"),
                               (keys.report(victim), "ask the victim's report"),
                               *[(keys.coverage(j, k), "ask another mailbox") for j in others for k in others
                                 if j != k]]:
                query(key, ask, label)
            # and of its own messages (the amplification case): bounded by its own traffic
            query(keys.belief(me), ask, "ask its own belief")
            for j in others:
                query(keys.coverage(j, me), Ask(t=max(t - 1, 0), round=0, copies=MAX_COPIES).to_msgpack(),
                      "ask its own mailbox")
        time.sleep(QUERY_TIMEOUT_S)  # the replies of its last queries, if any come
        for token in tokens:
            token.undeclare()
    print(json.dumps({"steps": len(steps), "sent": counts["sent"], "answers": dict(counts["answers"]),
                      "refusals": dict(counts["refusals"]), "received": dict(counts["received"]),
                      "foreign_keys": foreign}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
