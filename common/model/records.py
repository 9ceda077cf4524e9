"""The trace's records as the model makes them: a header, one record per step, an end.

Their fields are the trace contract (docs/contracts.md, "Trace"); they are
built here, in the model, because :class:`common.model.agents.ServerModel`
returns a step's outcome as its record, so that ``mts sim`` and the server
process hand the very same dict to :mod:`common.contract.trace`, which writes
and reads the lines.
"""

from __future__ import annotations

import numpy as np

TRACE_VERSION = 1


def header_record(config: dict, **extra) -> dict:
    """The first line: the trace version, the resolved config, and what else the writer adds (mode, run id)."""
    return {"type": "header", "version": TRACE_VERSION, "config": config, **extra}


def step_record(
    *, t: int, searchers: list[dict], target, prior: np.ndarray, posterior: np.ndarray,
    pi_next: np.ndarray, entropy: float, max_cell_entropy: float, peak, detected: bool, **extra,
) -> dict:
    """A step line. ``searchers`` holds ``{"id", "pos", "obs"}`` with ``obs`` None for a lost report."""
    return {
        "type": "step", "t": int(t), "searchers": searchers, "target": [int(target[0]), int(target[1])],
        "prior": prior.tolist(), "posterior": posterior.tolist(), "pi_next": pi_next.tolist(),
        "entropy": float(entropy), "max_cell_entropy": float(max_cell_entropy),
        "peak": None if peak is None else [int(peak[0]), int(peak[1])], "detected": bool(detected), **extra,
    }


def end_record(*, steps: int, detected_at: int | None, correct: bool | None) -> dict:
    """The last line: how many steps ran, the detection step (or None) and whether its cell was the target's."""
    return {"type": "end", "steps": int(steps), "detected_at": detected_at, "correct": correct}
