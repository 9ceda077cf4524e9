"""A stand-in for one process of ``mts run`` that logs its part of a recording (used by test_parts.py).

usage: python role_proc.py RUN_DIR ROLE ID STEPS [--hang-after K]
The recording id comes from the environment (``MTS_RECORDING_ID``), as the launcher would pass it.
After each step it flushes and prints ``flushed <t>``; with ``--hang-after K`` it stops after
step K and blocks on stdin (the test then SIGKILLs it, leaving a part without a footer).
"""

import os
import sys

import numpy as np

from common.contract import rundir
from common.recording import files, recorder

CONFIG = {"grid": [4, 6], "sensing_radius": 1, "searcher_mobility": 1, "alpha": 0.4, "seed": 3,
          "searchers": [{"id": 0, "pd": 0.8, "pf": 0.1}, {"id": 1, "pd": 0.8, "pf": 0.1}]}


def position(role: str, role_id: int, t: int) -> tuple[int, int]:
    """A deterministic path per process, so the test can predict every logged value."""
    return (t + role_id) % 4, (2 * t + 3 * role_id + (role == "target")) % 6


def belief(t: int) -> np.ndarray:
    return (np.arange(24, dtype=np.float64).reshape(4, 6) / 23.0 + 0.1 * t) % 1.0


def main() -> None:
    run_dir, role, role_id, steps = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    hang_after = int(sys.argv[6]) if len(sys.argv) > 6 and sys.argv[5] == "--hang-after" else None
    rid = os.environ[rundir.RECORDING_ID_ENV]
    path = files.part_path(run_dir, role, None if role != "searcher" else role_id)
    rec = recorder.Recorder(path, recording_id=rid, role=role, role_id=role_id, config=CONFIG)
    for t in range(steps):
        if role == "server":
            rec.server_step({"t": t, "prior": belief(t), "posterior": belief(t + 1), "entropy": 10.0 - t,
                             "max_cell_entropy": 1.0 / (t + 1), "argmax": [0, 0], "target": None,
                             "detected": False, "peak": None})
        elif role == "searcher":
            rec.searcher_step(t, searcher_id=role_id, position=position(role, role_id, t),
                              values={(0, 0): float(t), (1, 1): float(t) + 0.5})
        else:
            rec.target_step(t, position=position(role, role_id, t))
        rec.flush()
        print(f"flushed {t}", flush=True)
        if hang_after is not None and t == hang_after:
            sys.stdin.readline()  # block until killed
    rec.close()
    print("closed", flush=True)


if __name__ == "__main__":
    main()
