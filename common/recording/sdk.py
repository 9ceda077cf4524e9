"""The rerun SDK (``rr``, ``rrb``), imported here once, on first use, so that its footer warning stays silent.

``rr`` and ``rrb`` stand for ``rerun`` and ``rerun.blueprint`` and import them at their first attribute
access, not when this module is imported: importing rerun costs about 0.5 s of CPU, and a role process
pays it only when it first sends rerun data (``mts run`` starts m + 2 of them at once on two cores:
docs/recording.md, "How a step is logged, and what is on disk when"). :func:`load` imports it up front
(a role's start-up thread does, off its main thread).

Part files are written without an RRD footer (see :class:`common.recording.recorder.Recorder`):
with a footer, rerun keeps every chunk's metadata in memory for the life of the sink (measured:
+45 MB per 1000 steps of a 10x10 run), so memory would grow with the run. rerun then warns about
each footer-less file on stderr. Its logger reads RUST_LOG once, when rerun is imported: unless the
user set RUST_LOG, it is set for that import only (silencing just that warning), then removed so no
child process or other library sees it. Every module of :mod:`common.recording` that draws uses
rerun from here.
"""

from __future__ import annotations

import importlib
import os
import threading

_lock = threading.Lock()


def load():
    """Import rerun (once; the RUST_LOG of its import set as above) and return the module."""
    import sys

    if "rerun.blueprint" in sys.modules:
        return sys.modules["rerun"]
    with _lock:
        user_rust_log = os.environ.get("RUST_LOG")
        if user_rust_log is None:
            os.environ["RUST_LOG"] = "warn,re_log_encoding::rrd::file_sink=error"
        try:
            import rerun
            import rerun.blueprint
        finally:
            if user_rust_log is None:
                os.environ.pop("RUST_LOG", None)
    return rerun


class _Lazy:
    """A module imported on its first attribute access (through :func:`load`)."""

    def __init__(self, name: str):
        self._name = name

    def __getattr__(self, attr: str):
        load()
        value = getattr(importlib.import_module(self._name), attr)
        setattr(self, attr, value)  # found here from now on, without this call
        return value

    def __repr__(self) -> str:
        return f"<lazy module {self._name}>"


rr = _Lazy("rerun")
rrb = _Lazy("rerun.blueprint")

__all__ = ["load", "rr", "rrb"]
