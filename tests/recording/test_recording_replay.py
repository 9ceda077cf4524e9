"""``mts replay``: error lines and exit codes, the no-display message, and both viewers kept on 127.0.0.1.

The web viewer's serving process is a real process here: it listens on 127.0.0.1 only,
opens no connection to and looks up no name of another host, and sleeps when nothing is
asked of it; the page it serves may reach its own origin only (checked on what it
serves, without a browser). The native viewer is checked on what ``mts replay`` would
``exec`` (no display here).
"""

import argparse
import ipaddress
import json
import os
import re
import selectors
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest
from rec_helpers import mts, mts_env

from common.cli import replay
from common.errors import RunError
from common.recording import files
from common.runtime import webviewer

READY_DEADLINE_S = 60  # a bound on waiting for readiness, not a speed assertion
IDLE_WINDOW_S = 5.0  # how long the idle server is watched
IDLE_CPU_FRACTION = 0.02  # of one core, over the window
OUTSIDE = ("192.0.2.1", 9)  # TEST-NET-1 (RFC 5737): the negative control's peer, never really connected to
# Python's audit events of a process reaching for another host: a connection (TCP, or a UDP peer), a datagram
# to an address, a name looked up. Logged by the sitecustomize below, in processes started with NET_AUDIT_ENV.
NET_AUDIT_ENV = "MTS_TEST_NET_AUDIT"
NET_EVENTS = ("socket.connect", "socket.sendto", "socket.sendmsg", "socket.getaddrinfo", "socket.gethostbyname",
              "socket.gethostbyname_ex", "socket.gethostbyaddr")
SITECUSTOMIZE = f'''import json, os, sys
_LOG = os.environ.get({NET_AUDIT_ENV!r})
_EVENTS = {NET_EVENTS!r}
def _audit(event, args):
    if event in _EVENTS:
        target = args[1] if event in ("socket.connect", "socket.sendto", "socket.sendmsg") else args[0]
        with open(_LOG, "a") as log:
            log.write(json.dumps([os.getpid(), event, target], default=repr) + "\\n")
if _LOG:
    sys.addaudithook(_audit)
'''


def headless_env():
    env = mts_env()
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


@pytest.mark.integration
def test_missing_directory_is_one_line_and_exit_2(tmp_path):
    proc = mts("replay", str(tmp_path / "nope"), env=headless_env())
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"mts replay: no run directory {tmp_path / 'nope'}"]


@pytest.mark.integration
def test_directory_without_recording_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "trace.jsonl").write_text("")
    proc = mts("replay", str(tmp_path), env=headless_env())
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("mts replay: no recording in") and "--no-record" in line


@pytest.mark.integration
def test_without_a_display_it_says_how_to_open_the_file(greedy_run):
    out, *_ = greedy_run
    proc = mts("replay", str(out), env=headless_env())
    assert proc.returncode == 1
    assert "no display" in proc.stderr
    assert str(out / "recording.rrd") in proc.stderr
    assert f"mts replay {out} --web" in proc.stderr


@pytest.mark.integration
def test_unmerged_parts_are_merged_first(greedy_run, tmp_path):
    out, *_ = greedy_run
    (tmp_path / "recording").mkdir()
    shutil.copy(out / "recording.rrd", tmp_path / "recording" / "server.rrd")
    proc = mts("replay", str(tmp_path), env=headless_env())
    assert proc.returncode == 1
    assert "merging 1 recording part(s)" in proc.stderr
    assert (tmp_path / "recording.rrd").stat().st_size > 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the sockets listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as handle:
            for line in list(handle)[1:]:
                fields = line.split()
                address, hex_port = fields[1].split(":")
                if fields[3] == "0A" and int(hex_port, 16) == port:  # 0A = LISTEN
                    found.add(address)
    return found


# -- what a process tree does on the network, from /proc --------------------------------------------------------

def proc_address(hex_address: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address:
    """An address as /proc/net/{tcp,udp}[6] writes it: 32-bit words in host byte order (little-endian here)."""
    raw = bytes.fromhex(hex_address)
    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
    return ipaddress.ip_address(raw)


def is_outside(address: ipaddress.IPv4Address | ipaddress.IPv6Address) -> bool:
    """A peer beyond 127.0.0.0/8 (and ::1); the unspecified address is no peer (a listening or unconnected socket)."""
    if address.version == 6 and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return not (address.is_unspecified or address.is_loopback)


def outside_peers_in(table: str, lines: list[str], inodes: set[str]) -> set[str]:
    """``table address:port`` of each socket of ``inodes`` in a /proc/net table whose peer is outside."""
    found = set()
    for line in lines[1:]:
        fields = line.split()
        remote, hex_port = fields[2].split(":")
        if fields[9] in inodes and is_outside(proc_address(remote)):
            found.add(f"{table} {proc_address(remote)}:{int(hex_port, 16)}")
    return found


def process_tree(root: int) -> set[int]:
    """``root`` and its descendants that are alive now."""
    parent = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as handle:
                    parent[int(name)] = int(handle.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue  # gone meanwhile
    tree, grew = {root}, True
    while grew:
        new = {pid for pid, ppid in parent.items() if ppid in tree} - tree
        tree |= new
        grew = bool(new)
    return tree


def socket_inodes(pids: set[int]) -> set[str]:
    """The inodes of the sockets ``pids`` hold open."""
    inodes = set()
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(target[len("socket:["):-1])
        except OSError:
            continue  # gone meanwhile, or an fd closed between listing and reading
    return inodes


def listening_sockets(pids: set[int]) -> list[str]:
    """``address:port`` (hex, as in /proc/net/tcp*) of the TCP sockets of ``pids`` that listen."""
    inodes, found = socket_inodes(pids), []
    for table in ("tcp", "tcp6"):
        path = f"/proc/{min(pids)}/net/{table}"
        if os.path.exists(path):
            with open(path) as handle:
                found += [f[1] for f in map(str.split, handle.readlines()[1:]) if f[3] == "0A" and f[9] in inodes]
    return found


def outside_peers(pids: set[int]) -> set[str]:
    """The TCP and UDP sockets of ``pids`` (connected, connecting or with a UDP peer) whose peer is outside."""
    inodes = socket_inodes(pids)
    found = set()
    for table in ("tcp", "tcp6", "udp", "udp6"):
        path = f"/proc/{min(pids)}/net/{table}"
        if os.path.exists(path):
            with open(path) as handle:
                found |= outside_peers_in(table, handle.readlines(), inodes)
    return found


def cpu_seconds(pids: set[int]) -> float:
    """User plus system CPU time of ``pids`` so far (those still alive)."""
    ticks = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
            ticks += int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat)
        except OSError:
            continue
    return ticks / os.sysconf("SC_CLK_TCK")


def audited_reaches(log: str, pid: int | None = None) -> list[tuple[str, object]]:
    """(event, target) of the net audit log lines (of ``pid``) that reach for something beyond loopback.

    A connection or datagram to a non-loopback address, a lookup of any name but a loopback literal,
    and every reverse lookup (it may ask a DNS server) count; Unix sockets do not.
    """
    found = []
    if not os.path.exists(log):
        return found
    with open(log) as handle:
        for line in handle:
            who, event, target = json.loads(line)
            if pid is not None and who != pid:
                continue
            if event == "socket.gethostbyaddr":
                found.append((event, target))
                continue
            host = target[0] if isinstance(target, list) else target
            if host is None or (event in ("socket.connect", "socket.sendto", "socket.sendmsg")
                                and not isinstance(target, list)):
                continue  # no address (a connected socket's send), or a Unix socket's path
            try:
                outside = is_outside(ipaddress.ip_address(str(host).split("%")[0]))
            except ValueError:
                outside = True  # a name: a lookup that may leave the machine
            if outside:
                found.append((event, target))
    return found


def net_audit_env(tmp_path) -> tuple[dict, str]:
    """An environment whose Python processes log their net audit events, and the log's path."""
    folder = tmp_path / "net-audit"
    folder.mkdir(exist_ok=True)
    (folder / "sitecustomize.py").write_text(SITECUSTOMIZE)
    log = str(folder / "events.jsonl")
    env = headless_env()
    env["PYTHONPATH"] = os.pathsep.join([str(folder), *filter(None, [env.get("PYTHONPATH")])])
    env[NET_AUDIT_ENV] = log
    return env, log


# -- the web viewer as a real process -----------------------------------------------------------------------

NO_PROXY = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never a proxy from the environment


def fetch(url: str) -> tuple[int, dict, bytes]:
    with NO_PROXY.open(url, timeout=30) as response:
        return response.status, dict(response.headers), response.read()


def start_web_replay(run_dir, *, env: dict) -> tuple[subprocess.Popen, int]:
    """``mts replay run_dir --web --port 0`` and the port it chose, once its page answers (readiness, not sleeps)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "common.cli", "replay", str(run_dir), "--web", "--port", "0"],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + READY_DEADLINE_S
    with selectors.DefaultSelector() as selector:  # the first line names the URL, once the port is bound
        selector.register(proc.stdout, selectors.EVENT_READ)
        if not selector.select(timeout=READY_DEADLINE_S):
            stop(proc)
            pytest.fail(f"mts replay --web printed no URL within {READY_DEADLINE_S} s")
    first = proc.stdout.readline()
    match = re.search(r"open http://127\.0\.0\.1:(\d+)/\s", first)
    if not match:
        stop(proc)
        pytest.fail(f"no URL in the first line of mts replay --web: {first!r} {proc.stderr.read()!r}")
    port = int(match.group(1))
    while True:
        assert proc.poll() is None, f"mts replay --web exited with {proc.returncode}: {proc.stderr.read()}"
        try:
            status, _, page = fetch(f"http://127.0.0.1:{port}/")
            assert status == 200 and b"<html" in page.lower()
            return proc, port
        except OSError:
            if time.monotonic() > deadline:
                stop(proc)
                pytest.fail(f"the web viewer did not answer on 127.0.0.1:{port}")
            time.sleep(0.1)


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM to the process group it leads, SIGKILL if it lingers."""
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    except ProcessLookupError:
        proc.wait()
    proc.stdout.close()
    proc.stderr.close()


@pytest.mark.integration
def test_web_viewer_serves_on_loopback(greedy_run):
    out, *_ = greedy_run
    proc, port = start_web_replay(out, env=headless_env())
    try:
        assert fetch(f"http://127.0.0.1:{port}/recording.rrd")[2] == (out / "recording.rrd").read_bytes()
        status, headers, wasm = fetch(f"http://127.0.0.1:{port}/re_viewer_bg.wasm")
        assert status == 200 and headers["Content-Type"] == "application/wasm" and wasm[:4] == b"\0asm"
        if os.path.exists("/proc/net/tcp"):  # Linux: it listens on 127.0.0.1 only, not 0.0.0.0, and on one port
            assert listening_addresses(port) == {"0100007F"}
            assert listening_sockets(process_tree(proc.pid)) == [f"0100007F:{port:04X}"]
    finally:
        stop(proc)


@pytest.mark.skipif(not os.path.exists("/proc/self/net/tcp"), reason="reads /proc (Linux)")
@pytest.mark.integration
def test_web_viewer_process_reaches_no_other_host_and_sleeps(greedy_run, tmp_path):
    """For IDLE_WINDOW_S after it served the page and the recording, ``mts replay --web`` and its children hold no
    socket with a peer beyond 127.0.0.0/8 (sampled from /proc), its Python made no connection, datagram or name
    lookup beyond loopback since it started (audit hook), and it used under 2 % of a core.

    Both checks first catch what reaching out looks like: the audit log a process's attempt to connect to
    TEST-NET-1 (refused before the system call: nothing leaves), the socket table parser a line with such a peer.
    """
    out, *_ = greedy_run
    env, log = net_audit_env(tmp_path)
    # negative control: the audit log sees a process that asks to connect outside. The connect itself never
    # happens (an audit hook of the control refuses it after the logging hook saw it: nothing leaves this
    # machine, not even a UDP association), so the socket table is checked on a line with such a peer.
    control = subprocess.Popen(
        [sys.executable, "-c", "import socket, sys, time\n"
         "def refuse(event, args):\n"
         "    if event == 'socket.connect':\n"
         "        raise PermissionError('the negative control never really connects')\n"
         "sys.addaudithook(refuse)\n"
         "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
         f"try:\n    s.connect({OUTSIDE!r})\n    print('connected', flush=True)\n"
         "except OSError:\n    print('refused', flush=True)\n"
         "time.sleep(60)\n"],
        env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert control.stdout.readline().strip() == "refused"
        assert audited_reaches(log, control.pid) == [("socket.connect", list(OUTSIDE))]
        line = "  1: 0100007F:A000 010200C0:0009 01 00000000:00000000 00:00000000 00000000 0 0 4242"  # 192.0.2.1:9
        assert outside_peers_in("udp", ["header", line], {"4242"}) == {f"udp {OUTSIDE[0]}:{OUTSIDE[1]}"}
    finally:
        control.kill()
        control.wait()
        control.stdout.close()

    proc, port = start_web_replay(out, env=env)
    try:
        for path in ("/", "/re_viewer.js", "/favicon.ico", "/recording.rrd"):  # what a browser asks first
            assert fetch(f"http://127.0.0.1:{port}{path}")[0] == 200
        seen = set()
        tree = process_tree(proc.pid)
        cpu0, t0 = cpu_seconds(tree), time.monotonic()
        while time.monotonic() - t0 < IDLE_WINDOW_S:
            tree |= process_tree(proc.pid)
            seen |= outside_peers(tree)
            time.sleep(0.02)
        cpu, wall = cpu_seconds(tree) - cpu0, time.monotonic() - t0
        assert proc.poll() is None, f"mts replay --web exited with {proc.returncode}"
        assert not seen, f"sockets with a peer beyond 127.0.0.0/8: {sorted(seen)}"
        assert audited_reaches(log, proc.pid) == []
        assert cpu < IDLE_CPU_FRACTION * wall, f"{cpu:.3f} s of CPU in {wall:.1f} s idle ({100 * cpu / wall:.1f} %)"
    finally:
        stop(proc)


CSP_SOURCES = {"'self'", "'none'", "'unsafe-inline'", "'wasm-unsafe-eval'", "data:", "blob:"}


@pytest.mark.integration
def test_web_viewer_page_may_reach_only_its_own_origin(greedy_run):
    """What the served page would make a browser ask for stays on its origin (no browser needed).

    rerun's page loads Google Fonts, and its viewer checks api.github.com for a newer release, fetches the examples
    manifest from app.rerun.io for the welcome screen and posts analytics to tel.rerun.io, with no switch for the
    last. Served here: no fonts links, the update check and the welcome screen off, and a Content-Security-Policy
    without any host, under which the browser refuses the analytics posts before it looks the host up.
    """
    out, *_ = greedy_run
    proc, port = start_web_replay(out, env=headless_env())
    try:
        _, headers, page = fetch(f"http://127.0.0.1:{port}/")
        _, _, wasm = fetch(f"http://127.0.0.1:{port}/re_viewer_bg.wasm")
        _, js_headers, _ = fetch(f"http://127.0.0.1:{port}/re_viewer.js")
    finally:
        stop(proc)
    html = page.decode()
    policy = dict(directive.strip().split(None, 1) for directive in headers["Content-Security-Policy"].split(";"))
    assert js_headers["Content-Security-Policy"] == headers["Content-Security-Policy"]
    for directive in ("default-src", "connect-src", "script-src", "style-src", "font-src", "img-src"):
        assert set(policy[directive].split()) <= CSP_SOURCES, (directive, policy[directive])
    assert policy["default-src"] == "'self'"
    assert b"https://tel.rerun.io/api/pog" in wasm  # what the vendor's viewer posts to, stopped by the policy
    assert "fonts.googleapis.com" not in html and "fonts.gstatic.com" not in html
    assert not re.search(r"<(?:link|script|img|iframe)\b[^>]*\b(?:src|href)\s*=\s*[\"']?(?:https?:)?//", html)
    assert "check_for_updates_on_startup: false," in html and "hide_welcome_screen: true," in html
    assert 'url: [new URL("recording.rrd", location.href).href],' in html


def test_a_page_that_is_not_rerun_041s_is_refused():
    with pytest.raises(RunError, match="not rerun-sdk 0.41's"):
        webviewer.quiet_index_html("<html><head></head><body></body></html>")


class Exec(Exception):
    """Raised by the stand-in for os.execve: what replay would have become."""


def capture_exec(monkeypatch):
    def fake_execve(path, argv, env):
        raise Exec(path, list(argv), dict(env))
    monkeypatch.setattr(replay.os, "execve", fake_execve)


def replay_args(run_dir, *extra):
    parser = argparse.ArgumentParser()
    replay.add_parser(parser.add_subparsers())
    return parser.parse_args(["replay", str(run_dir), *extra])


@pytest.mark.integration
def test_with_a_display_it_becomes_the_native_viewer_quietly(greedy_run, monkeypatch, tmp_path):
    out, *_ = greedy_run
    capture_exec(monkeypatch)
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(replay, "display_reachable", lambda: True)  # as if an X server listened on :0
    monkeypatch.setenv("MTS_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setenv("FORCE_RERUN_ANALYTICS", "1")
    with pytest.raises(Exec) as info:
        replay.main(replay_args(out))
    path, argv, env = info.value.args
    assert argv == [files.rerun_cli(), "--bind", "127.0.0.1", "--hide-welcome-screen", str(out / "recording.rrd")]
    assert path == argv[0]
    # rerun 0.41's environment switch for analytics (any value), which FORCE_RERUN_ANALYTICS would override
    assert env["CI"] == "1" and "FORCE_RERUN_ANALYTICS" not in env and env["TELEMETRY_ENABLED"] == "false"
    # its settings apart from the user's rerun, with the startup check for a newer release (api.github.com) off
    assert env["XDG_DATA_HOME"] == str(tmp_path / "viewer")
    assert (tmp_path / "viewer" / "rerun" / "app.ron").read_text() == replay.QUIET_SETTINGS


@pytest.mark.integration
def test_a_display_that_does_not_answer_points_to_the_web_viewer(greedy_run, monkeypatch, capsys):
    out, *_ = greedy_run
    capture_exec(monkeypatch)  # the viewer must not be started
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("DISPLAY", ":987")  # no X server has that number here
    assert not replay.display_reachable()
    assert replay.main(replay_args(out)) == 1
    err = capsys.readouterr().err
    assert "':987'" in err and "does not answer" in err and f"mts replay {out} --web" in err


def test_native_viewer_settings_keep_the_update_check_off(tmp_path):
    settings = tmp_path / "rerun" / "app.ron"
    settings.parent.mkdir()
    written_by_rerun = ('{\n    "rerun.version": "0.41.0",\n    "app": "(app_options:(show_metrics:false,'
                        'check_for_updates_on_startup:true,custom_window_decorations:true))",\n}\n')
    settings.write_text(written_by_rerun)  # the user turned it back on in the viewer's settings
    replay.quiet_viewer_settings(tmp_path)
    assert settings.read_text() == written_by_rerun.replace("startup:true", "startup:false")
    replay.quiet_viewer_settings(tmp_path)
    assert settings.read_text() == written_by_rerun.replace("startup:true", "startup:false")
    settings.write_text("not rerun's")
    replay.quiet_viewer_settings(tmp_path)
    assert settings.read_text() == replay.QUIET_SETTINGS


@pytest.mark.integration
def test_bad_port_is_refused(greedy_run):
    out, *_ = greedy_run
    proc = mts("replay", str(out), "--web", "--port", "70000", env=headless_env())
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "mts replay: invalid --port 70000: must be a TCP port in 0..65535 (0: a free one)"]
