"""Screenshots of a run's recording in the Rerun web viewer, at chosen steps, in headless Chromium.

    python scripts/screenshot.py DIR [--steps 10 40 ...] [--size 1280x720] [--out OUT] [--timeout 240]

Serves ``DIR``'s recording with ``mts replay DIR --web`` on free ports of 127.0.0.1,
opens the viewer it serves in headless Chromium (SwiftShader WebGL) and writes
``OUT/step-NNNN.png`` (default ``OUT``: ``DIR/screenshots``), one per step, each
exactly ``--size`` pixels: the whole page, as a person at that window size sees it.
Without ``--steps``, the last step. Chromium reaches nothing but 127.0.0.1: every
other host resolves to nothing and would go to a closed local port as its proxy.

How the step is chosen, exactly: the web viewer's page keeps its handle in
``window._handle``, whose ``viewer_control(bytes)`` takes an encoded
``ViewerControlRequest`` of rerun 0.41's viewer-control API (``viewer_control.proto``:
the API that ``rerun.experimental.ViewerClient`` speaks over gRPC to a native viewer;
a web viewer has no server to take it) and whose ``viewer_state()`` returns the
encoded viewer state. For each step the script sends *set the time cursor of
timeline ``step`` to k, paused*, then reads the state back until the recording's
cursor is at k and paused. The time series keep the whole run on their axes, with
the cursor at k (a copy of the recording cut at k would show them only up to k, and
the blueprint's time panel has no cursor field; a ``#when=`` URL fragment is ignored
for a recording that is not on a catalog server).

Rendered means: the viewer reports the recording loaded (nothing left loading, every
entity of the file, the ``step`` timeline over all of the file's steps); then, after
the cursor is set, screenshots are taken until two in a row are identical and have
many colours.

Exit codes: 0; 2 for bad arguments (a folder without a recording, a step the
recording does not have, no ``chromium``), with a one-line message; 1 when the
viewer did not render in time or a process failed (one line too). Everything
started (the viewer's server, Chromium and its children) is stopped in every case.

Uses the standard library, numpy, rerun's ``.rrd`` reader and Pillow (a dependency
of rerun-sdk) only.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
import warnings
from pathlib import Path

import numpy as np

from common.cli.replay import recording_of
from common.contract.rundir import PARTS_DIR, RECORDING_FILE
from common.errors import ConfigError, RunError

TIMELINE = "step"
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
MIN_COLOURS = 64  # a rendered viewer page has thousands; a blank or loading page a handful
POLL_S = 0.4
STABLE_SHOTS = 2  # identical screenshots in a row that count as "rendered"

# rerun 0.41's viewer_control.proto (package rerun.viewer_control.v1alpha1) and common.proto:
# the field numbers this script uses, read from the descriptors embedded in rerun_bindings 0.41.0
REQ_GET_RECORDING_SCHEMA, REQ_SET_TIME_CURSOR = 7, 6  # ViewerControlRequest.kind
SET_TIME_TIMELINE, SET_TIME_TIME, SET_TIME_PLAY_STATE = 2, 3, 5  # SetTimeCursorRequest
SCHEMA_MAX_ENTITIES = 3  # GetRecordingSchemaRequest.max_entities
SCHEMA_ENTITIES, ENTITY_PATH = 2, 1  # GetRecordingSchemaResponse.entities, RecordingEntitySchema.entity_path
STATE_RECORDINGS, STATE_LOADING = 3, 7  # GetStateResponse.recordings, .loading (sources still loading)
REC_STORE_ID, REC_TIMELINES, REC_CURRENT_TIME, REC_PLAY_STATE = 1, 2, 3, 5  # ViewerRecording
VTL_TIMELINE, VTL_RANGE = 1, 3  # ViewerTimeline.timeline, .time_range
CURSOR_TIMELINE, CURSOR_TIME = 1, 3  # TimeCursor
TIMELINE_NAME, TIMELINE_TIME = 1, 1  # Timeline.name, TimelineTime.time
RANGE_START, RANGE_END = 1, 2  # TimeRange
PLAY_STATE_PAUSED = 1


# -- protobuf wire format (just what the requests and the state need) ---------------------------

def _varint(n: int) -> bytes:
    n &= (1 << 64) - 1  # int64 as two's complement
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _pb_int(field: int, value: int) -> bytes:
    return _varint(field << 3) + _varint(value)


def _pb_bytes(field: int, payload: bytes) -> bytes:
    return _varint(field << 3 | 2) + _varint(len(payload)) + payload


def _pb_decode(data: bytes) -> dict[int, list]:
    """Field number -> values (ints for varints, bytes for length-delimited fields; fixed-size ones skipped)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(data):
        key, i = _read_varint(data, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _read_varint(data, i)
        elif wire == 2:
            n, i = _read_varint(data, i)
            value, i = data[i:i + n], i + n
        elif wire in (1, 5):
            i += 8 if wire == 1 else 4
            continue
        else:
            raise RunError(f"the viewer answered with a malformed message (wire type {wire})")
        out.setdefault(field, []).append(value)
    return out


def _read_varint(data: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if i >= len(data):
            raise RunError("the viewer answered with a truncated message")
        byte = data[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return (value - (1 << 64) if value >= 1 << 63 else value), i


def _one(msg: dict[int, list], field: int, default=None):
    values = msg.get(field)
    return values[-1] if values else default


# -- a minimal WebSocket client for the Chrome DevTools protocol ---------------------------------

class DevTools:
    """One Chrome DevTools protocol connection (a page's WebSocket), synchronous calls only."""

    def __init__(self, ws_url: str, *, timeout_s: float):
        m = re.fullmatch(r"ws://127\.0\.0\.1:(\d+)(/.*)", ws_url)
        if m is None:
            raise RunError(f"unexpected DevTools address {ws_url!r} (expected ws://127.0.0.1:PORT/...)")
        self.sock = socket.create_connection(("127.0.0.1", int(m[1])), timeout=timeout_s)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {m[2]} HTTP/1.1\r\nHost: 127.0.0.1:{m[1]}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            self.buf += self._recv_some()
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise RunError(f"Chromium refused the DevTools connection: {head.splitlines()[0].decode(errors='replace')}")
        self.next_id = 0

    def _recv_some(self) -> bytes:
        data = self.sock.recv(1 << 20)
        if not data:
            raise RunError("Chromium closed the DevTools connection (did it crash?)")
        return data

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            self.buf += self._recv_some()
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = b"\x81" + (bytes([0x80 | n]) if n < 126 else
                          bytes([0x80 | 126]) + struct.pack(">H", n) if n < 1 << 16 else
                          bytes([0x80 | 127]) + struct.pack(">Q", n))
        mask = os.urandom(4)
        masked = (np.frombuffer(data, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
        self.sock.sendall(head + mask + masked)

    def _message(self) -> str:
        parts = []
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._read(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._read(8))
            payload = self._read(n)
            opcode = b0 & 0x0F
            if opcode == 8:
                raise RunError("Chromium closed the DevTools connection (did it crash?)")
            if opcode in (0, 1, 2):
                parts.append(payload)
                if b0 & 0x80:
                    return b"".join(parts).decode()
            # ping/pong: Chromium does not ping its DevTools clients; ignore them if it does

    def call(self, method: str, **params) -> dict:
        """Send one command and return its result (events in between are skipped)."""
        self.next_id += 1
        try:
            self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
            while True:
                msg = json.loads(self._message())
                if msg.get("id") == self.next_id:
                    break
        except TimeoutError:
            raise RunError(f"Chromium did not answer {method} within {self.sock.gettimeout():g} s") from None
        except OSError as exc:
            raise RunError(f"the DevTools connection to Chromium failed during {method}: {exc}") from None
        if "error" in msg:
            raise RunError(f"Chromium refused {method}: {msg['error'].get('message', msg['error'])}")
        return msg["result"]

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (awaited if it is a promise)."""
        result = self.call("Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            text = details.get("exception", {}).get("description") or details.get("text", "error")
            raise RunError(f"the viewer page failed: {text.splitlines()[0]}")
        return result["result"].get("value")

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


_TO_B64 = ("(a => { let s = ''; for (let i = 0; i < a.length; i += 8192) "
           "s += String.fromCharCode.apply(null, a.subarray(i, i + 8192)); return btoa(s); })")


class Viewer:
    """The web viewer page in Chromium, driven through its handle's viewer-control API."""

    def __init__(self, devtools: DevTools):
        self.dt = devtools

    def started(self) -> bool:
        """Whether the viewer app runs (raises with rerun's message if it panicked)."""
        panic = self.dt.evaluate("window._handle && window._handle.has_panicked() ? "
                                 "String(window._handle.panic_message()) : null")
        if panic:
            raise RunError(f"the web viewer crashed: {panic.splitlines()[0]}")
        return bool(self.dt.evaluate("typeof window._handle === 'object' && window._handle !== null"))

    def control(self, request: bytes) -> dict[int, list]:
        b64 = base64.b64encode(request).decode()
        answer = self.dt.evaluate(f"window._handle.viewer_control(Uint8Array.from(atob('{b64}'), c => "
                                  f"c.charCodeAt(0))).then({_TO_B64})")
        return _pb_decode(base64.b64decode(answer))

    def state(self) -> dict[int, list]:
        """The viewer's state (``GetStateResponse``), read at once."""
        return _pb_decode(base64.b64decode(self.dt.evaluate(f"{_TO_B64}(window._handle.viewer_state())")))

    def recording(self, state: dict[int, list] | None = None) -> dict[int, list] | None:
        """The viewer's state of the one recording (``ViewerRecording``), or None before it arrived."""
        state = self.state() if state is None else state
        recordings = [_pb_decode(r) for r in state.get(STATE_RECORDINGS, [])]
        recordings = [r for r in recordings if _one(r, REC_STORE_ID, b"").startswith(b"Recording:")]
        return recordings[0] if recordings else None

    def step_range(self, rec: dict[int, list]) -> tuple[int, int] | None:
        for timeline in map(_pb_decode, rec.get(REC_TIMELINES, [])):
            name = _one(_pb_decode(_one(timeline, VTL_TIMELINE, b"")), TIMELINE_NAME, b"")
            if name == TIMELINE.encode() and VTL_RANGE in timeline:
                span = _pb_decode(_one(timeline, VTL_RANGE))
                return _one(span, RANGE_START, 0), _one(span, RANGE_END, 0)
        return None

    def cursor(self, rec: dict[int, list]) -> tuple[str, int | None, int]:
        """(timeline, time, play state) of the recording's time cursor."""
        cur = _pb_decode(_one(rec, REC_CURRENT_TIME, b""))
        name = _one(_pb_decode(_one(cur, CURSOR_TIMELINE, b"")), TIMELINE_NAME, b"").decode()
        time_msg = _one(cur, CURSOR_TIME)
        at = None if time_msg is None else _one(_pb_decode(time_msg), TIMELINE_TIME, 0)
        return name, at, _one(rec, REC_PLAY_STATE, 0)

    def entities(self) -> set[str]:
        answer = self.control(_pb_bytes(REQ_GET_RECORDING_SCHEMA, _pb_int(SCHEMA_MAX_ENTITIES, 100_000)))
        schema = _pb_decode(_one(answer, REQ_GET_RECORDING_SCHEMA, b""))
        return {_one(_pb_decode(e), ENTITY_PATH, b"").decode() for e in schema.get(SCHEMA_ENTITIES, [])}

    def set_step(self, step: int) -> None:
        request = (_pb_bytes(SET_TIME_TIMELINE, _pb_bytes(TIMELINE_NAME, TIMELINE.encode()))
                   + _pb_bytes(SET_TIME_TIME, _pb_int(TIMELINE_TIME, step))
                   + _pb_int(SET_TIME_PLAY_STATE, PLAY_STATE_PAUSED))
        self.control(_pb_bytes(REQ_SET_TIME_CURSOR, request))

    def screenshot(self) -> bytes:
        return base64.b64decode(self.dt.call("Page.captureScreenshot", format="png", fromSurface=True)["data"])


# -- what the recording holds -------------------------------------------------------------------

def recording_contents(path: Path) -> tuple[int, int, set[str]]:
    """(first step, last step, entity paths) of an ``.rrd`` file, read with rerun's reader."""
    from rerun.chunk import RrdReader  # lazy: rerun is heavy, and argument errors need not wait for it

    first = last = None
    entities: set[str] = set()
    with warnings.catch_warnings():  # unmerged parts have no footer
        warnings.simplefilter("ignore")
        chunks = RrdReader(path).stream()
        for chunk in chunks:
            if chunk.entity_path.startswith("/__"):
                continue  # recording properties: not entities of the views
            entities.add(chunk.entity_path)
            batch = chunk.to_record_batch()
            if TIMELINE in batch.schema.names:
                steps = [s for s in batch.column(TIMELINE).to_pylist() if s is not None]
                if steps:
                    first = min(steps) if first is None else min(first, min(steps))
                    last = max(steps) if last is None else max(last, max(steps))
    if first is None:
        raise ConfigError(f"the recording {path} has no data on the {TIMELINE!r} timeline")
    return first, last, entities


# -- processes ----------------------------------------------------------------------------------

def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 right now (the kernel's choice)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process this script started in a session of its own, and the rest of its process group.

    SIGTERM first (``mts replay`` then stops what it started), SIGKILL after 5 s; then SIGKILL to what
    is left of the group (Chromium's helper processes).
    """
    def send(sig: int) -> None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)  # the group this script created for it (start_new_session), by its id

    send(signal.SIGTERM)
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        send(signal.SIGKILL)
        proc.wait(timeout=5)
    send(signal.SIGKILL)


def _last_line(path: Path) -> str:
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", x).strip() for x in path.read_text(errors="replace").splitlines()]
    lines = [x for x in lines if x]
    return lines[-1] if lines else "no output"


class Deadline:
    def __init__(self, seconds: float):
        self.seconds, self.end = seconds, time.monotonic() + seconds

    def check(self, waiting_for: str) -> None:
        if time.monotonic() > self.end:
            raise RunError(f"timed out after {self.seconds:g} s waiting for {waiting_for}")


def serve(run_dir: Path, log: Path, deadline: Deadline, stack: contextlib.ExitStack) -> str:
    """``mts replay run_dir --web`` on free ports, stopped when ``stack`` closes; the viewer's URL once it listens."""
    for attempt in range(3):  # a port taken between choosing and binding it: choose again
        ports = free_ports(1)
        cmd = [sys.executable, "-m", "common.cli", "replay", str(run_dir), "--web", "--port", str(ports[0])]
        with log.open("w") as out:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
        stack.callback(_stop, proc)
        while proc.poll() is None and not all(map(_listening, ports)):
            deadline.check("the web viewer's server (mts replay --web) to listen")
            time.sleep(0.1)
        if proc.poll() is None:
            printed = re.search(rf"http://127\.0\.0\.1:{ports[0]}/\S*", log.read_text(errors="replace"))
            return printed[0] if printed else f"http://127.0.0.1:{ports[0]}/"
        if "in use" not in log.read_text(errors="replace") or attempt == 2:
            raise RunError(f"mts replay --web exited with code {proc.returncode}: {_last_line(log)}")
    raise AssertionError("not reached")


def launch_chromium(binary: str, *, size: tuple[int, int], profile: Path, log: Path, deadline: Deadline,
                    stack: contextlib.ExitStack) -> DevTools:
    """Headless Chromium with a DevTools port on 127.0.0.1, stopped when ``stack`` closes; a connection to its page."""
    width, height = size
    cmd = [
        binary, "--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        f"--window-size={width},{height}", "--hide-scrollbars", "--force-device-scale-factor=1",
        "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0", f"--user-data-dir={profile}",
        # nothing but 127.0.0.1: other hosts resolve to nothing and would go to a closed local port as proxy
        "--proxy-server=http://127.0.0.1:9", "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
        "--no-first-run", "--no-default-browser-check", "--disable-background-networking", "--disable-sync",
        "--disable-component-update", "--disable-default-apps", "--disable-extensions", "--mute-audio",
        "--disable-breakpad", "--disable-crash-reporter",
        "about:blank",
    ]
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
    stack.callback(_stop, proc)
    active = profile / "DevToolsActivePort"
    while True:
        if proc.poll() is not None:
            raise RunError(f"chromium exited with code {proc.returncode}: {_last_line(log)}")
        lines = active.read_text().splitlines() if active.exists() else []
        if len(lines) >= 2:
            break
        deadline.check("Chromium to start")
        time.sleep(0.1)
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never a proxy from the environment
    try:
        with opener.open(f"http://127.0.0.1:{int(lines[0])}/json/list", timeout=30) as answer:
            pages = [t for t in json.load(answer) if t.get("type") == "page"]
        if not pages:
            raise RunError("chromium started without a page")
        devtools = DevTools(pages[0]["webSocketDebuggerUrl"], timeout_s=60)
    except (OSError, ValueError) as exc:
        raise RunError(f"could not connect to Chromium's DevTools on 127.0.0.1:{lines[0]}: {exc}") from None
    stack.callback(devtools.close)
    return devtools


# -- taking the screenshots ---------------------------------------------------------------------

def colour_count(png: bytes, *, limit: int = 1 << 16) -> int:
    """Distinct RGB colours of a PNG (``limit`` if there are more)."""
    from PIL import Image

    colours = Image.open(io.BytesIO(png)).convert("RGB").getcolors(maxcolors=limit)
    return limit if colours is None else len(colours)


@dataclasses.dataclass(frozen=True)
class Plan:
    """What to capture: the recording, the steps (checked against it), and what the viewer must show of it."""

    path: Path
    steps: list[int]
    first: int
    last: int
    entities: frozenset[str]


def plan(run_dir: Path, steps: list[int]) -> Plan:
    """The recording of ``run_dir`` (merged first if only its parts exist) and the steps, checked."""
    if not run_dir.is_dir():
        raise ConfigError(f"no run directory {run_dir}")
    if not (run_dir / RECORDING_FILE).is_file() and not any((run_dir / PARTS_DIR).glob("*.rrd")):
        raise ConfigError(f"no recording in {run_dir} (no {RECORDING_FILE}; was the run made with --no-record?)")
    path = recording_of(run_dir)
    first, last, entities = recording_contents(path)
    bad = [k for k in steps if not first <= k <= last]
    if bad:
        raise ConfigError(f"step {bad[0]} is not in {path}: it has steps {first}..{last}")
    return Plan(path, list(dict.fromkeys(steps)) or [last], first, last, frozenset(entities))


def take(run_dir: Path, shots: Plan, *, size: tuple[int, int], out: Path, chromium: str, timeout_s: float,
         theme: str | None = None, verbose: bool = False) -> list[Path]:
    """Write ``out/step-NNNN.png`` for each planned step; returns the paths (see the module docstring)."""
    t0 = time.monotonic()

    def note(msg: str) -> None:
        if verbose:
            print(f"[{time.monotonic() - t0:6.1f} s] {msg}", file=sys.stderr, flush=True)

    path, first, last, entities = shots.path, shots.first, shots.last, shots.entities
    deadline = Deadline(timeout_s)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory(prefix="mts-screenshot-") as tmp, contextlib.ExitStack() as stack:
        tmp = Path(tmp)
        url = serve(run_dir, tmp / "replay.log", deadline, stack)
        if theme:
            url += f"{'&' if '?' in url else '?'}theme={theme}"
        note(f"viewer served at {url}")
        devtools = launch_chromium(chromium, size=size, profile=tmp / "profile", log=tmp / "chromium.log",
                                   deadline=deadline, stack=stack)
        devtools.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                      mobile=False)
        devtools.call("Page.navigate", url=url)
        viewer = Viewer(devtools)
        while not viewer.started():
            deadline.check("the web viewer to start in Chromium")
            time.sleep(POLL_S)
        note("viewer started")
        while True:
            state = viewer.state()
            rec = viewer.recording(state)
            span = rec and viewer.step_range(rec)
            if (span and span[0] <= first and span[1] >= last and not state.get(STATE_LOADING)
                    and entities <= viewer.entities()):
                break
            deadline.check(f"the viewer to load {path} (steps {first}..{last}, {len(entities)} entities)")
            time.sleep(POLL_S)
        note("recording loaded")
        for k in shots.steps:
            viewer.set_step(k)
            while viewer.cursor(viewer.recording()) != (TIMELINE, k, PLAY_STATE_PAUSED):
                deadline.check(f"the viewer's time cursor to stop at step {k}")
                time.sleep(POLL_S / 4)
            frames = [viewer.screenshot()]
            while (len(frames) < STABLE_SHOTS or len(set(frames[-STABLE_SHOTS:])) > 1
                   or colour_count(frames[-1]) < MIN_COLOURS):
                deadline.check(f"the viewer to render step {k}")
                time.sleep(POLL_S)
                frames.append(viewer.screenshot())
            target = out / f"step-{k:04d}.png"
            target.write_bytes(frames[-1])
            written.append(target)
            note(f"step {k}: {len(frames)} screenshot(s)")
            print(target, flush=True)
    return written


def parse_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)x(\d+)", text.strip())
    if m is None or not (200 <= int(m[1]) <= 7680 and 200 <= int(m[2]) <= 4320):
        raise argparse.ArgumentTypeError(f"invalid size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720 "
                                         "(200..7680 x 200..4320)")
    return int(m[1]), int(m[2])


def step_arg(text: str) -> int:
    if not re.fullmatch(r"\d+", text.strip()):
        raise argparse.ArgumentTypeError(f"invalid step {text!r}: expected a step number >= 0")
    return int(text)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="screenshot.py", description=__doc__.split("\n\n")[0],
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dir", metavar="DIR", type=Path, help="run directory (holds recording.rrd)")
    parser.add_argument("--steps", type=step_arg, nargs="+", default=[], metavar="K",
                        help="steps to capture (default: the last step)")
    parser.add_argument("--size", type=parse_size, default=(1280, 720), metavar="WxH",
                        help="viewport size in pixels (default 1280x720)")
    parser.add_argument("--out", type=Path, help="folder for step-NNNN.png (default DIR/screenshots)")
    parser.add_argument("--timeout", type=float, default=240.0, metavar="S",
                        help="give up after S seconds in all (default 240: SwiftShader is slow on 2 cores)")
    parser.add_argument("--chromium", help=f"the browser binary (default: the first of {', '.join(CHROMIUM_NAMES)} "
                                           "on PATH)")
    parser.add_argument("--theme", choices=("light", "dark"),
                        help="the viewer's theme (default: the browser's preference, light in headless Chromium)")
    parser.add_argument("-v", "--verbose", action="store_true", help="progress lines with timings on stderr")
    return parser


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)  # unwinds, so that what was started is stopped


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        if args.timeout <= 0:
            raise ConfigError(f"invalid --timeout {args.timeout:g}: must be > 0")
        shots = plan(args.dir, args.steps)
        chromium = args.chromium or next(filter(None, map(shutil.which, CHROMIUM_NAMES)), None)
        if chromium is None or shutil.which(chromium) is None:
            raise ConfigError(f"no Chromium {'at ' + args.chromium if args.chromium else 'on PATH'} "
                              "(Debian: apt-get install chromium)")
        take(args.dir, shots, size=args.size, out=args.out or args.dir / "screenshots", chromium=chromium,
             timeout_s=args.timeout, theme=args.theme, verbose=args.verbose)
    except ConfigError as exc:
        print(f"screenshot.py: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"screenshot.py: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("screenshot.py: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
