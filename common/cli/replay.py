"""``mts replay DIR``: open a run's Rerun recording (``DIR/recording.rrd``) in the Rerun viewer.

Without a display (neither DISPLAY nor WAYLAND_DISPLAY set) it prints how to
open the file elsewhere and exits 1; ``--web`` serves the web viewer instead,
bound to 127.0.0.1 only, and prints its URL (Ctrl-C stops it). A run whose
parts were never merged (``DIR/recording/*.rrd`` only, e.g. a launcher that
was killed) is merged first. The viewer runs with rerun's usage analytics off.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from urllib.parse import quote

from common.contract.rundir import PARTS_DIR, RECORDING_FILE
from common.errors import RunError

WEB_PORT = 9090
GRPC_PORT = 9876


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("replay", help="open a run's recording in the Rerun viewer", description=__doc__)
    parser.add_argument("dir", metavar="DIR", help="run directory (holds recording.rrd)")
    parser.add_argument("--web", action="store_true",
                        help="serve the web viewer on 127.0.0.1 instead of opening the native viewer")
    parser.add_argument("--port", type=int, default=WEB_PORT, help=f"web viewer HTTP port (default {WEB_PORT})")
    parser.add_argument("--grpc-port", type=int, default=GRPC_PORT,
                        help=f"port of the gRPC server the web viewer reads from (default {GRPC_PORT})")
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
    from common import recording  # lazy: rerun is heavy

    return recording.merge_recordings(parts, path)


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def web_url(*, port: int, grpc_port: int) -> str:
    return f"http://127.0.0.1:{port}/?url={quote(f'rerun+http://127.0.0.1:{grpc_port}/proxy', safe='')}"


def _check_port(name: str, value: int) -> None:
    if not 1 <= value <= 65535:
        raise RunError(f"invalid {name} {value}: must be a TCP port in 1..65535")


def main(args: argparse.Namespace) -> int:
    from common import recording  # lazy: rerun is heavy

    path = recording_of(args.dir)
    cli = recording.rerun_cli()
    if args.web:
        _check_port("--port", args.port)
        _check_port("--grpc-port", args.grpc_port)
        cmd = [cli, "--web-viewer", "--bind", "127.0.0.1", "--web-viewer-port", str(args.port),
               "--port", str(args.grpc_port), str(path)]
        print(f"serving {path} on 127.0.0.1 only; open {web_url(port=args.port, grpc_port=args.grpc_port)}\n"
              f"(from another machine: ssh -L {args.port}:127.0.0.1:{args.port} -L {args.grpc_port}:127.0.0.1:"
              f"{args.grpc_port} THIS_HOST, then open the same URL there); Ctrl-C stops it", flush=True)
    elif not has_display():
        print(
            f"no display here (DISPLAY and WAYLAND_DISPLAY are unset), so the native viewer cannot open.\n"
            f"  - copy {path} to a machine with a display and run: rerun {path.name}\n"
            f"    (pip install rerun-sdk==0.41.0 provides `rerun`), or\n"
            f"  - serve the web viewer from here, bound to 127.0.0.1: mts replay {args.dir} --web",
            file=sys.stderr,
        )
        return 1
    else:
        cmd = [cli, str(path)]
    sys.stdout.flush()
    sys.stderr.flush()
    # become the viewer: signals (Ctrl-C, kill) reach it directly and nothing is left behind
    try:
        os.execve(cmd[0], cmd, recording.rerun_env())
    except OSError as exc:
        raise RunError(f"could not start the rerun viewer {cmd[0]}: {exc.strerror}") from None
    return 0  # not reached
