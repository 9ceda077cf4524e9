"""An intruder that poses as searcher 0: on every belief broadcast it publishes a valid-looking report
(every covered cell a detection, at searcher 0's last known position) and coverage for searcher 0.

usage: python spoofer.py ENDPOINT RUN_ID [CREDENTIALS_DIR CERT_NAME]

With a credentials folder it connects over TLS with that folder's certificate CERT_NAME (a real
searcher's, say): secure mode's access control must then drop everything it publishes. Without
one it is a plain client, and its reports beat searcher 0's to the server and change the run (the
control that shows the spoof would matter). It prints ``ready`` once subscribed, runs until the
server's stop, and prints how many spoofs it sent.
"""

import sys
import threading

from common.contract.keys import Keys
from common.contract.messages import Belief, Coverage, Report
from common.model.geometry import coverage_cells
from common.net.session import open_session


def main() -> int:
    endpoint, run_id = sys.argv[1], sys.argv[2]
    options = None
    if len(sys.argv) > 3:
        from common.net import security

        options = security.zenoh_options(sys.argv[3], role="searcher", node_id=int(sys.argv[4].split("-")[1]))
    keys = Keys(run_id)
    stop, sent = threading.Event(), [0]
    with open_session(mode="client", connect=[endpoint], retry_s=60.0, options=options) as session:
        report = session.declare_publisher(keys.report(0))
        coverage = session.declare_publisher(keys.coverage(0))

        def on_belief(sample) -> None:
            belief = Belief.from_msgpack(sample.payload.to_bytes())
            pos = next(((r, c) for sid, r, c in belief.positions if sid == 0), None)
            if pos is None:
                return
            cells = coverage_cells(pos, 1, belief.prior.shape)
            report.put(Report(t=belief.t, id=0, pos=pos, bits=(1,) * len(cells)).to_msgpack())
            coverage.put(Coverage(t=belief.t, id=0, round=0, pos=pos).to_msgpack())
            sent[0] += 1

        session.declare_subscriber(keys.belief, on_belief)
        session.declare_subscriber(keys.stop, lambda sample: stop.set())
        print("ready", flush=True)
        stop.wait(600)
    print(f"spoofed {sent[0]} steps", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
