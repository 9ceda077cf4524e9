"""``mts replay``: error lines and exit codes, the no-display message, and the web viewer on 127.0.0.1."""

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import pytest
from rec_helpers import mts, mts_env

from common import recording
from common.cli import replay

READY_DEADLINE_S = 60  # a bound on waiting for readiness, not a speed assertion


def headless_env():
    env = mts_env()
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def test_missing_directory_is_one_line_and_exit_2(tmp_path):
    proc = mts("replay", str(tmp_path / "nope"), env=headless_env())
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"mts replay: no run directory {tmp_path / 'nope'}"]


def test_directory_without_recording_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "trace.jsonl").write_text("")
    proc = mts("replay", str(tmp_path), env=headless_env())
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("mts replay: no recording in") and "--no-record" in line


def test_without_a_display_it_says_how_to_open_the_file(greedy_run):
    out, *_ = greedy_run
    proc = mts("replay", str(out), env=headless_env())
    assert proc.returncode == 1
    assert "no display" in proc.stderr
    assert str(out / "recording.rrd") in proc.stderr
    assert f"mts replay {out} --web" in proc.stderr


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


def test_web_viewer_serves_on_loopback(greedy_run):
    out, *_ = greedy_run
    port, grpc_port = free_port(), free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "common.cli", "replay", str(out), "--web", "--port", str(port),
         "--grpc-port", str(grpc_port)],
        env=headless_env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        start_new_session=True,
    )
    try:
        first = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy" in first
        deadline = time.monotonic() + READY_DEADLINE_S
        while True:  # wait for readiness: the HTTP port answers
            assert proc.poll() is None, f"the viewer exited with {proc.returncode}"
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as page:
                    assert page.status == 200
                    assert b"<html" in page.read(4096).lower()
                break
            except OSError:
                if time.monotonic() > deadline:
                    pytest.fail(f"the web viewer did not answer on 127.0.0.1:{port}")
                time.sleep(0.1)
        with socket.create_connection(("127.0.0.1", grpc_port), timeout=5):
            pass  # the gRPC server the page reads the recording from
        if os.path.exists("/proc/net/tcp"):  # Linux: both servers listen on 127.0.0.1 only, not 0.0.0.0
            assert listening_addresses(port) == listening_addresses(grpc_port) == {"0100007F"}
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()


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


def test_with_a_display_it_becomes_the_native_viewer_with_analytics_off(greedy_run, monkeypatch):
    out, *_ = greedy_run
    capture_exec(monkeypatch)
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(Exec) as info:
        replay.main(replay_args(out))
    path, argv, env = info.value.args
    assert argv == [recording.rerun_cli(), str(out / "recording.rrd")] and path == argv[0]
    assert env["CI"] == "1"  # rerun 0.41's only environment switch that turns analytics off


def test_web_mode_binds_loopback_only(greedy_run, monkeypatch):
    out, *_ = greedy_run
    capture_exec(monkeypatch)
    with pytest.raises(Exec) as info:
        replay.main(replay_args(out, "--web", "--port", "18080", "--grpc-port", "18081"))
    _, argv, env = info.value.args
    assert argv[argv.index("--bind") + 1] == "127.0.0.1"
    assert argv[argv.index("--web-viewer-port") + 1] == "18080" and argv[argv.index("--port") + 1] == "18081"
    assert "--web-viewer" in argv and env["CI"] == "1"


def test_bad_port_is_refused(greedy_run):
    out, *_ = greedy_run
    proc = mts("replay", str(out), "--web", "--port", "70000", env=headless_env())
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["mts replay: invalid --port 70000: must be a TCP port in 1..65535"]
