"""A misbehaving zenoh client for the tests: floods a run with invalid messages until the run stops.

usage: python intruder.py ENDPOINT RUN_ID ROWS COLS

Every message it sends must be rejected by its receiver (schema, types, shapes,
bounds, feasible move, coverage square, key id = payload id, on the report, coverage, sense
and join keys); none may change
the run. It learns the current step from searcher 0's belief so that its
reports are for the step being collected (and reach the checks, not the
late/duplicate filter).
"""

import sys
import time

import msgpack
import numpy as np
import zenoh

from common.contract.keys import Keys
from common.contract.messages import Belief, Coverage, JoinRequest, Report, SenseQuery, TargetBelief, encode_array
from common.errors import DecodeError
from common.net.session import open_session


def bad_messages(keys: Keys, t: int, shape) -> list[tuple[str, bytes]]:
    rows, cols = shape
    out = [
        (keys.report(0), b"\xc1 not msgpack"),
        (keys.report(0), msgpack.packb({"v": 99, "kind": "report", "t": t})),
        (keys.report(0), msgpack.packb([1, 2, 3])),
        (keys.report(0), msgpack.packb({"v": 2, "kind": "report", "t": "seven", "id": 0, "pos": [0, 0], "bits": []})),
        (keys.report(0), Report(t=t, id=1, pos=(0, 0), bits=(0,) * 4).to_msgpack()),        # key id 0, payload id 1
        (keys.report(0), Report(t=t, id=0, pos=(rows + 3, 0), bits=(0,) * 4).to_msgpack()),  # off the grid
        (keys.report(0), Report(t=t, id=0, pos=(0, 0), bits=(1,) * 7).to_msgpack()),        # not the coverage size
        (keys.report(0), Report(t=t, id=0, pos=(rows - 1, cols - 1), bits=(0,) * 4).to_msgpack()) if t <= 1 else
        (keys.report(0), b""),
        (f"{keys.root}/searcher/x1/report", Report(t=t, id=0, pos=(0, 0), bits=(0,) * 4).to_msgpack()),
        (keys.report(77), Report(t=t, id=77, pos=(0, 0), bits=(0,) * 4).to_msgpack()),      # unknown searcher
        (keys.coverage(0, 1), Coverage(t=t, id=0, round=0, pos=(-1, 2)).to_msgpack()),
        (keys.coverage(0, 1), Coverage(t=t, id=2, round=0, pos=(0, 0)).to_msgpack()),
        (keys.coverage(1, 2), Coverage(t=t, id=1, round=50, pos=(0, 0)).to_msgpack()),
        (keys.coverage(0, 0), Coverage(t=t, id=0, round=0, pos=(0, 0)).to_msgpack()),  # into its own mailbox
        (keys.belief(0), Belief(t=t + 1, origin=(0, 0), prior=np.full((rows + 1, cols), 0.5), pi=np.full((3, 3), 1 / 9),
                                deadline_ms=100, peers=(), send_to=()).to_msgpack()),
        (keys.belief(1), Belief(t=t + 1, origin=(0, 0), prior=np.full((rows, cols), 1.5), pi=np.full((3, 3), 1 / 9),
                                deadline_ms=100, peers=(), send_to=()).to_msgpack()),
        (keys.belief(2), msgpack.packb({"v": 2, "kind": "belief", "t": t + 1, "origin": [0, 0],
                                        "prior": {"shape": [rows, cols], "data": b"x"},
                                        "pi": encode_array(np.full((3, 3), 1 / 9)), "deadline_ms": 5,
                                        "peers": [], "send_to": []})),
        (keys.target_belief, TargetBelief(t=t + 1, prior=np.full((rows + 1, cols), 0.5), positions=()).to_msgpack()),
        (keys.truth, msgpack.packb({"v": 2, "kind": "truth", "t": t, "pos": [rows, cols]})),
    ]
    return out


def main() -> int:
    endpoint, run_id = sys.argv[1], sys.argv[2]
    shape = (int(sys.argv[3]), int(sys.argv[4]))
    keys = Keys(run_id)
    state = {"t": 0, "stop": False, "pos0": None}

    def on_belief(sample):
        try:
            b = Belief.from_msgpack(sample.payload.to_bytes())
        except DecodeError:  # our own garbage arrives here too
            return
        if b.prior.shape[0] <= shape[0]:  # the server's, not one of ours
            state["t"] = max(state["t"], b.t)

    def on_report(sample):  # searcher 0's own reports (not ours: remote only): where it is
        try:
            state["pos0"] = Report.from_msgpack(sample.payload.to_bytes()).pos
        except DecodeError:
            return

    with open_session(mode="client", connect=[endpoint], retry_s=60.0) as session:
        session.declare_subscriber(keys.belief(0), on_belief)
        session.declare_subscriber(keys.report(0), on_report, allowed_origin=zenoh.Locality.REMOTE)
        session.declare_subscriber(keys.stop, lambda s: state.update(stop=True))
        state["token"] = session.liveliness().declare_token(f"{keys.root}/alive/searcher/99")  # kept alive
        print("ready", flush=True)
        sent = 0
        while not state["stop"]:
            for key, payload in bad_messages(keys, state["t"], shape):
                session.put(key, payload)
                sent += 1
            # searcher 0's last reported position, reachable at this step: the cells are what is wrong
            for cells in ([(0, 0)], [(0, 0), (0, 1), (1, 0), (1, 1), (9, 9)]) if state["pos0"] is not None else ():
                q = SenseQuery(t=state["t"], id=0, pos=state["pos0"], cells=tuple(cells))
                list(session.get(keys.sense(0), payload=q.to_msgpack(), timeout=2.0))
                list(session.get(keys.sense(1), payload=q.to_msgpack(), timeout=2.0))  # key id 1, payload id 0
            list(session.get(keys.join("target"), payload=msgpack.packb({"v": 2, "kind": "join", "role": "king"}),
                             timeout=2.0))
            list(session.get(keys.join("searcher", 42), payload=JoinRequest(role="searcher", id=42).to_msgpack(),
                             timeout=2.0))
            list(session.get(keys.join("searcher", 1), payload=JoinRequest(role="searcher", id=0).to_msgpack(),
                             timeout=2.0))  # key id 1, payload id 0
            time.sleep(0.005)
        print(f"sent {sent}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
