"""The rerun SDK (``rr``, ``rrb``), imported here once so that its footer warning stays silent.

Part files are written without an RRD footer (see :class:`common.recording.recorder.Recorder`):
with a footer, rerun keeps every chunk's metadata in memory for the life of the sink (measured:
+45 MB per 1000 steps of a 10x10 run), so memory would grow with the run. rerun then warns about
each footer-less file on stderr. Its logger reads RUST_LOG once, when rerun is imported: unless the
user set RUST_LOG, it is set for that import only (silencing just that warning), then removed so no
child process or other library sees it. Every module of :mod:`common.recording` that draws imports
rerun from here.
"""

from __future__ import annotations

import os

_USER_RUST_LOG = os.environ.get("RUST_LOG")
if _USER_RUST_LOG is None:
    os.environ["RUST_LOG"] = "warn,re_log_encoding::rrd::file_sink=error"
try:
    import rerun as rr
    import rerun.blueprint as rrb
finally:
    if _USER_RUST_LOG is None:
        os.environ.pop("RUST_LOG", None)

__all__ = ["rr", "rrb"]
