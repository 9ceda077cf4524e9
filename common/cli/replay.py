"""``mts replay DIR``: open a run's Rerun recording (``DIR/recording.rrd``) in the Rerun viewer.

Without a display (neither DISPLAY nor WAYLAND_DISPLAY set) it prints how to
open the file elsewhere and exits 1; ``--web`` serves the web viewer instead,
bound to 127.0.0.1 only, on one port, and prints its URL (Ctrl-C stops it). A
run whose parts were never merged (``DIR/recording/*.rrd`` only, e.g. a launcher
that was killed) is merged first.

Neither viewer reaches beyond 127.0.0.1 (docs/recording.md, "Nothing beyond 127.0.0.1"): rerun
runs with its usage analytics off (``CI=1``); the native viewer listens on 127.0.0.1
and keeps its settings in ``$MTS_CACHE_DIR/viewer``, where "check for updates on
startup" is off; the web viewer is served by :mod:`common.runtime.webviewer`, whose
page may reach its own origin only and whose process sleeps between requests.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from common.contract.rundir import PARTS_DIR, RECORDING_FILE
from common.errors import RunError
from common.recording.files import merge_recordings, rerun_cli, rerun_env

WEB_PORT = 9090
# rerun 0.41's native viewer keeps its settings (a RON map of strings) in $XDG_DATA_HOME/rerun/app.ron
VIEWER_SETTINGS = Path("rerun") / "app.ron"
NO_UPDATE_CHECK = "check_for_updates_on_startup:false"
QUIET_SETTINGS = '{\n    "app": "(app_options:(' + NO_UPDATE_CHECK + '))",\n}\n'


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("replay", help="open a run's recording in the Rerun viewer", description=__doc__)
    parser.add_argument("dir", metavar="DIR", help="run directory (holds recording.rrd)")
    parser.add_argument("--web", action="store_true",
                        help="serve the web viewer on 127.0.0.1 instead of opening the native viewer")
    parser.add_argument("--port", type=int, default=WEB_PORT,
                        help=f"web viewer HTTP port (default {WEB_PORT}; 0: a free one, printed)")
    parser.set_defaults(handler=main)


def recording_of(run_dir: str | Path) -> Path:
    """``DIR/recording.rrd``, merged from ``DIR/recording/*.rrd`` if only the parts exist."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"no run directory {run_dir}")
    path = run_dir / RECORDING_FILE
    if path.is_file():
        return path
    parts = sorted((run_dir / PARTS_DIR).glob("*.rrd"))
    if not parts:
        raise RunError(f"no recording in {run_dir} (no {RECORDING_FILE}; was the run made with --no-record?)")
    print(f"merging {len(parts)} recording part(s) into {path}", file=sys.stderr)
    return merge_recordings(parts, path)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def display_reachable() -> bool:
    """Whether the display named by WAYLAND_DISPLAY or DISPLAY is there: its socket exists (Wayland, local
    X11 ``:N``) or its X11 port answers (``host:N``). The native viewer fails deep inside winit otherwise."""
    wayland = os.environ.get("WAYLAND_DISPLAY")
    if wayland:
        socket_path = Path(wayland) if wayland.startswith("/") else Path(os.environ.get("XDG_RUNTIME_DIR", "/")) / wayland
        if socket_path.exists():
            return True
    display = os.environ.get("DISPLAY", "")
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return False
    if host in ("", "unix"):
        return Path(f"/tmp/.X11-unix/X{number}").exists()
    import socket

    try:
        with socket.create_connection((host, 6000 + int(number)), timeout=1.0):
            return True
    except OSError:
        return False


def web_url(*, port: int) -> str:
    """The URL of the web viewer served on ``port`` (the page opens the recording by itself)."""
    return f"http://127.0.0.1:{port}/"


def viewer_home() -> Path:
    """The native viewer's ``XDG_DATA_HOME``: its settings and layouts, apart from the user's own rerun."""
    from common.kernels.compiled import cache_root

    return cache_root() / "viewer"


def quiet_viewer_settings(data_home: Path) -> Path:
    """Make the native viewer's settings under ``data_home`` say "check for updates on startup: off".

    The viewer writes its whole state there on exit, so the file is rerun's own after the
    first run; a setting turned back on in the viewer is turned off again here. A file
    without the setting (not one rerun 0.41 wrote) is replaced by one that has only it.
    """
    path = data_home / VIEWER_SETTINGS
    try:
        text = path.read_text()
    except (FileNotFoundError, UnicodeDecodeError):
        text = ""
    if NO_UPDATE_CHECK in text:
        return path
    on = NO_UPDATE_CHECK.replace("false", "true")
    text = text.replace(on, NO_UPDATE_CHECK) if on in text else QUIET_SETTINGS
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _check_port(name: str, value: int) -> None:
    if not 0 <= value <= 65535:
        raise RunError(f"invalid {name} {value}: must be a TCP port in 0..65535 (0: a free one)")


def _stop_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)  # unwinds, so that a rerun started to copy the viewer's files is stopped


def serve_web(path: Path, *, port: int, cli: str, env: dict) -> int:
    """Serve the web viewer for ``path`` on 127.0.0.1:``port`` until interrupted (see :mod:`common.runtime.webviewer`)."""
    from common.kernels.compiled import cache_root
    from common.runtime import webviewer

    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    assets = webviewer.viewer_assets(cli=cli, env=env, cache=cache_root())
    with webviewer.make_server(path, assets=assets, port=port) as server:
        port = server.server_address[1]
        print(f"serving {path} on 127.0.0.1 only; open {web_url(port=port)}\n"
              f"(from another machine: ssh -L {port}:127.0.0.1:{port} THIS_HOST, then open the same URL there); "
              f"Ctrl-C stops it", flush=True)
        server.serve_forever()
    return 0


def main(args: argparse.Namespace) -> int:
    if args.web:
        _check_port("--port", args.port)
    path = recording_of(args.dir)
    cli = rerun_cli()
    if args.web:
        return serve_web(path, port=args.port, cli=cli, env=rerun_env())
    if not has_display():
        print(
            f"no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the native viewer cannot open.\n"
            f"  - copy {path} to a machine with a display and run: rerun {path.name}\n"
            f"    (pip install rerun-sdk==0.41.0 provides `rerun`), or\n"
            f"  - serve the web viewer from here, bound to 127.0.0.1: mts replay {args.dir} --web",
            file=sys.stderr,
        )
        return 1
    if not display_reachable():
        shown = os.environ.get("WAYLAND_DISPLAY") or os.environ.get("DISPLAY")
        print(
            f"the display {shown!r} (from {'WAYLAND_DISPLAY' if os.environ.get('WAYLAND_DISPLAY') else 'DISPLAY'}) "
            f"does not answer, so the native viewer cannot open there.\n"
            f"  - serve the web viewer from here, bound to 127.0.0.1: mts replay {args.dir} --web, or\n"
            f"  - copy {path} to a machine with a display and run: rerun {path.name}",
            file=sys.stderr,
        )
        return 1
    home = viewer_home()
    quiet_viewer_settings(home)
    # --bind: its SDK server on loopback only; --hide-welcome-screen: no examples manifest from app.rerun.io
    cmd = [cli, "--bind", "127.0.0.1", "--hide-welcome-screen", str(path)]
    env = {**rerun_env(), "XDG_DATA_HOME": str(home)}
    sys.stdout.flush()
    sys.stderr.flush()
    # become the viewer: signals (Ctrl-C, kill) reach it directly and nothing is left behind
    try:
        os.execve(cmd[0], cmd, env)
    except OSError as exc:
        raise RunError(f"could not start the rerun viewer {cmd[0]}: {exc.strerror}") from None
    return 0  # not reached
