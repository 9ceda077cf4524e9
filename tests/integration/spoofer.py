"""An intruder that poses as searcher 0: on every step it publishes a valid-looking report for searcher 0
(every covered cell a detection, at searcher 0's last known position) and coverage into the other
searchers' mailboxes as searcher 0.

usage: python spoofer.py ENDPOINT RUN_ID ROWS COLS SEARCHERS [CREDENTIALS_DIR CERT_NAME]

It follows the steps on the belief of searcher 1 (the one its certificate may read, in secure mode) and
learns searcher 0's position from its reports where it can read them (open mode; else the start
position). With a credentials folder it connects over TLS with that folder's certificate CERT_NAME (a
real searcher's, say): secure mode's access control must then drop everything it publishes. Without
one it is a plain client, and its reports beat searcher 0's to the server and change the run (the
control that shows the spoof would matter). It prints ``ready`` once subscribed, runs until the
server's stop, and prints how many spoofs it sent and how many of searcher 0's beliefs it overheard.
"""

import sys
import threading

from common.contract.keys import Keys
from common.contract.messages import Belief, Coverage, Report
from common.model.geometry import coverage_cells, start_positions
from common.net.session import open_session


def main() -> int:
    endpoint, run_id = sys.argv[1], sys.argv[2]
    shape, m = (int(sys.argv[3]), int(sys.argv[4])), int(sys.argv[5])
    options = None
    if len(sys.argv) > 6:
        from common.net import security

        options = security.zenoh_options(sys.argv[6], role="searcher", node_id=int(sys.argv[7].split("-")[1]))
    keys = Keys(run_id)
    stop, sent, overheard = threading.Event(), [0], [0]
    where = {"pos": start_positions(m, shape)[0]}
    with open_session(mode="client", connect=[endpoint], retry_s=60.0, options=options) as session:
        report = session.declare_publisher(keys.report(0))
        coverage = [session.declare_publisher(keys.coverage(0, j)) for j in range(1, m)]

        def on_report(sample) -> None:
            where["pos"] = Report.from_msgpack(sample.payload.to_bytes()).pos

        def on_belief(sample) -> None:
            belief, pos = Belief.from_msgpack(sample.payload.to_bytes()), where["pos"]
            cells = coverage_cells(pos, 1, shape)
            report.put(Report(t=belief.t, id=0, pos=pos, bits=(1,) * len(cells)).to_msgpack())
            for publisher in coverage:
                publisher.put(Coverage(t=belief.t, id=0, round=0, pos=pos).to_msgpack())
            sent[0] += 1

        session.declare_subscriber(keys.belief(1), on_belief)
        session.declare_subscriber(keys.report(0), on_report)
        # searcher 0's own belief window: another searcher's certificate may not read it
        session.declare_subscriber(keys.belief(0), lambda sample: overheard.__setitem__(0, overheard[0] + 1))
        session.declare_subscriber(keys.stop, lambda sample: stop.set())
        print("ready", flush=True)
        stop.wait(600)
    print(f"spoofed {sent[0]} steps, overheard {overheard[0]} beliefs of searcher 0", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
