"""Rerun's web viewer served on 127.0.0.1 (docs/recording.md, "Nothing beyond 127.0.0.1"): what ``mts replay --web`` runs.

Why not ``rerun --web-viewer FILE`` (rerun-sdk 0.41), which ``mts replay --web`` used to become:

- Its gRPC server, fed from a file, keeps one core busy once the file is read: the
  thread that forwards the file's messages (``re_grpc_server::spawn_from_rx_set``)
  loops on a receiver set whose finished file source still counts as connected, so
  each ``recv`` fails at once, forever. Served without a file it idles.
- ``--web-viewer`` also starts a browser of its own on the page.
- The page it serves reaches out to the internet once open in a browser: it loads
  Google Fonts (``fonts.googleapis.com``, ``fonts.gstatic.com``), checks
  ``api.github.com`` for a newer release, fetches the examples manifest from
  ``app.rerun.io`` and posts usage analytics (``viewer_started`` and more) to
  ``https://tel.rerun.io/api/pog``. ``CI=1`` and ``rerun analytics disable`` turn
  analytics off in rerun's native code only; the viewer's web build has no switch.

So this module serves instead, from one Python process on 127.0.0.1 and one port:

- the viewer's files, copied once per rerun binary out of rerun's own web server
  (run briefly, without a file, on loopback ports the kernel picks) into
  ``$MTS_CACHE_DIR/rerun-web/<key>/`` (:func:`viewer_assets`);
- its ``index.html`` without the Google Fonts links, with the viewer options
  ``check_for_updates_on_startup: false`` and ``hide_welcome_screen: true`` (no
  examples manifest), opening ``recording.rrd`` from the same origin
  (:func:`quiet_index_html`);
- the recording itself, which the page loads over HTTP (no gRPC server);
- every response with :data:`CONTENT_SECURITY_POLICY`, which lets the page reach its
  own origin only: the browser refuses what is left (the analytics posts) before any
  DNS lookup, and says so in its console.

Between requests the process sleeps in ``select`` (about 0 % of a core).
"""

from __future__ import annotations

import hashlib
import os
import re
import selectors
import shutil
import socketserver
import subprocess
import sys
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from common.errors import RunError

HOST = "127.0.0.1"
RECORDING_PATH = "/recording.rrd"
# the files of rerun's web viewer server that the page loads (sw.js, signed-in and signed-out are not used here)
ASSETS = {
    "index.html": "text/html; charset=utf-8",
    "re_viewer.js": "text/javascript",
    "re_viewer_bg.wasm": "application/wasm",
    "favicon.ico": "image/x-icon",
    "apple-touch-icon.png": "image/png",
}
# Only the page's own origin (and in-memory blob:/data: URLs): no host, no scheme source. Inline scripts and
# styles are rerun's index.html; 'wasm-unsafe-eval' lets the viewer compile its WebAssembly.
CONTENT_SECURITY_POLICY = "; ".join([
    "default-src 'self'",
    "script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "font-src 'self' data:",
    "connect-src 'self' data: blob:",
    "worker-src 'self' blob:",
    "media-src 'self' blob:",
    "object-src 'none'",
    "frame-src 'none'",
    "base-uri 'none'",
    "form-action 'none'",
])
EXTRACT_TIMEOUT_S = 60.0
_COMPLETE = ".complete"
_FONT_LINK = re.compile(r"\s*<link\b[^>]*https://fonts\.(?:googleapis|gstatic)\.com[^>]*>", re.S)
_WEB_VIEWER_AT = re.compile(r"web-viewer at http://127\.0\.0\.1:(\d+)\D")  # \D: the whole number
# (what rerun 0.41's index.html says, what the served page says instead)
_OPTION_EDITS = (
    ('url: query.getAll("url"),', 'url: [new URL("recording.rrd", location.href).href],'),
    ('hide_welcome_screen: query.has("hide_welcome_screen"),', "hide_welcome_screen: true,"),
    ("enable_history: true,", "enable_history: true,\n          check_for_updates_on_startup: false,"),
)


def quiet_index_html(html: str) -> str:
    """rerun's ``index.html`` as served here: no Google Fonts, no update check, no welcome screen, our recording.

    Raises :class:`RunError` if the page is not the one of rerun 0.41 (an edit finds nothing to change).
    """
    html, fonts = _FONT_LINK.subn("", html)
    if fonts != 3:
        raise RunError(f"rerun's web viewer page is not rerun-sdk 0.41's: {fonts} Google Fonts links, expected 3")
    for old, new in _OPTION_EDITS:
        if html.count(old) != 1:
            raise RunError(f"rerun's web viewer page is not rerun-sdk 0.41's: no single {old!r} to change")
        html = html.replace(old, new)
    return html


def _cache_key(cli: str) -> str:
    """One key per rerun binary (its path, size and modification time)."""
    st = os.stat(cli)
    return hashlib.sha256(f"{os.path.realpath(cli)}\0{st.st_size}\0{st.st_mtime_ns}".encode()).hexdigest()[:16]


def viewer_assets(*, cli: str, env: dict, cache: Path) -> Path:
    """The folder of the web viewer's files of the rerun binary ``cli``, copied out of it on first use.

    rerun serves its viewer without a file (``--serve-web``, so it idles and opens no
    browser) on kernel-chosen ports of 127.0.0.1 while the files are read from it, then is
    stopped. The copy is written to a temporary folder and renamed, so it is whole or absent.
    """
    folder = cache / "rerun-web" / _cache_key(cli)
    if (folder / _COMPLETE).is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(f".{folder.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    cmd = [cli, "--serve-web", "--bind", HOST, "--web-viewer-port", "0", "--port", "0"]
    try:
        proc = subprocess.Popen(cmd, env={**env, "NO_COLOR": "1"}, stdin=subprocess.DEVNULL,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise RunError(f"could not start {cli} to copy its web viewer: {exc.strerror}") from None
    try:
        port = _web_port_of(proc)
        opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never a proxy from the environment
        for name in ASSETS:
            with opener.open(f"http://{HOST}:{port}/{name}", timeout=EXTRACT_TIMEOUT_S) as response:
                data = response.read()
            expected = response.headers.get("rerun-final-length")
            if not data or (expected is not None and int(expected) != len(data)):
                raise RunError(f"rerun's web viewer server sent {len(data)} bytes of {name} (expected {expected})")
            (tmp / name).write_bytes(data)
        (tmp / _COMPLETE).write_text(" ".join(cmd) + "\n")
        if folder.exists() and not (folder / _COMPLETE).is_file():
            shutil.rmtree(folder)  # not a copy of ours: renames make whole ones
        try:
            os.replace(tmp, folder)
        except OSError:  # another process copied it first
            if not (folder / _COMPLETE).is_file():
                raise
    except OSError as exc:
        raise RunError(f"could not copy the web viewer out of {cli}: {exc}") from None
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _web_port_of(proc: subprocess.Popen) -> int:
    """The HTTP port rerun reports (``Hosting a web-viewer at http://127.0.0.1:PORT``), read from its log."""
    deadline = time.monotonic() + EXTRACT_TIMEOUT_S
    fd = proc.stdout.fileno()
    log = b""  # read from the descriptor, not the buffered file, so that select() sees every byte not yet read
    with selectors.DefaultSelector() as selector:
        selector.register(fd, selectors.EVENT_READ)
        while time.monotonic() < deadline:
            if not selector.select(timeout=0.5):
                continue
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                lines = log.decode(errors="replace").strip().splitlines() or ["no output"]
                raise RunError(f"rerun exited with code {proc.wait()} before serving its web viewer: {lines[-1]}")
            log += chunk
            match = _WEB_VIEWER_AT.search(log.decode(errors="replace"))
            if match:
                return int(match.group(1))
    raise RunError(f"rerun did not serve its web viewer within {EXTRACT_TIMEOUT_S:g} s")


def make_server(recording: Path, *, assets: Path, port: int) -> ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1:``port`` (0: the kernel picks) for the quiet viewer page and ``recording``.

    Call ``serve_forever()`` on it. Raises :class:`RunError` if the page cannot be made quiet or the port
    cannot be bound.
    """
    index = quiet_index_html((assets / "index.html").read_text()).encode()
    files = {f"/{name}": (assets / name, mime) for name, mime in ASSETS.items() if name != "index.html"}
    files[RECORDING_PATH] = (Path(recording), "application/octet-stream")

    class Handler(BaseHTTPRequestHandler):
        server_version = "mts-replay"

        def do_GET(self):
            self._respond(body=True)

        def do_HEAD(self):
            self._respond(body=False)

        def _respond(self, *, body: bool) -> None:
            path = self.path.split("?", 1)[0].split("#", 1)[0]
            if path in ("/", "/index.html"):
                self._head(ASSETS["index.html"], len(index))
                if body:
                    self.wfile.write(index)
                return
            if path not in files:
                self.send_error(404)
                return
            file, mime = files[path]
            try:
                handle = file.open("rb")
            except OSError:
                self.send_error(404)
                return
            with handle:
                self._head(mime, os.fstat(handle.fileno()).st_size)
                if body:
                    shutil.copyfileobj(handle, self.wfile, 1 << 20)

        def _head(self, mime: str, size: int) -> None:
            self.send_response(200)
            self.send_header("Content-Type", mime)
            self.send_header("Content-Length", str(size))
            self.send_header("rerun-final-length", str(size))  # the page's download progress reads it
            self.send_header("Cache-Control", "no-cache")
            self.end_headers()

        def end_headers(self):
            self.send_header("Content-Security-Policy", CONTENT_SECURITY_POLICY)
            self.send_header("X-Content-Type-Options", "nosniff")
            super().end_headers()

        def log_message(self, format, *args):
            pass  # one line per request would bury the URL line

    class Server(ThreadingHTTPServer):
        daemon_threads = True
        request_queue_size = 64  # a browser opens several connections at once

        def server_bind(self):
            # HTTPServer's own also looks up the host's name (socket.getfqdn), which may ask a DNS server
            socketserver.TCPServer.server_bind(self)
            self.server_name, self.server_port = self.server_address[:2]

        def handle_error(self, request, client_address):
            if not isinstance(sys.exc_info()[1], ConnectionError):  # a browser that went away mid-download is fine
                super().handle_error(request, client_address)

    try:
        return Server((HOST, port), Handler)
    except OSError as exc:
        raise RunError(f"could not listen on {HOST}:{port}: {exc.strerror}") from None
