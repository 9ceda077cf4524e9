"""``mts run``: one run as N + 2 OS processes (server, N searchers, target) over zenoh on this machine.

Writes the same run directory as ``mts sim`` (``trace.jsonl``, ``summary.json``,
``recording.rrd``) plus ``logs/`` (each role's stderr and message counters). With
no arguments it runs E1 (the defaults) into a new folder under ``runs/``. Exits
non-zero if any role failed; Ctrl-C or SIGTERM stops every role.

Recording (unless ``--no-record``): every role logs what it knows to its own part
``DIR/recording/<role>[-<id>].rrd`` under one recording id made here, flushed every
step; once every role has ended (also after a failure, a killed role or Ctrl-C)
the parts are merged into ``DIR/recording.rrd`` for ``mts replay DIR``.

``--hosts FILE.toml`` spreads the roles over hosts, each with its own router
(docs/hosts.md, "mts run --hosts").
"""

from __future__ import annotations

import argparse
import json
import secrets
import signal
import sys
import time
from pathlib import Path

from common.contract import configfile
from common.contract.faultsfile import read_run_faults
from common.contract.hostsfile import read_hosts
from common.contract.rundir import PARTS_DIR, RECORDING_FILE, new_recording_id, new_run_dir, write_json
from common.contract.trace import read_trace
from common.errors import ConfigError, DecodeError, RunError
from common.kernels import compiled
from common.net import security
from common.net.node import COUNTERS
from common.recording.files import merge_recordings
from common.runtime.args import add_config_args
from common.runtime.launcher import Launcher
from common.runtime.logs import add_log_level_arg, logger
from common.runtime.tables import target_value
from common.runtime.warmup import warm_up

DEFAULT_LISTEN = "tcp/127.0.0.1:0"
log = logger("run")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("run", help="one run as N + 2 OS processes over zenoh", description=__doc__)
    add_config_args(parser)
    parser.add_argument("--out", metavar="DIR", help="run directory (default: a new folder under runs/)")
    parser.add_argument("--searchers", type=int, metavar="N", help="number of searchers (overrides searchers.count)")
    parser.add_argument("--listen", default=DEFAULT_LISTEN, metavar="ENDPOINT",
                        help="the server (zenoh router) listens here and every role connects here "
                             f"(default {DEFAULT_LISTEN}: a free loopback port)")
    parser.add_argument("--faults", metavar="FILE.toml",
                        help="seeded faults: [messages.<channel>] drop/delay/duplicate/reorder, "
                             "[[process]] kill/pause/restart/stall")
    parser.add_argument("--secure", metavar="DIR",
                        help="secure mode: TLS, a certificate per role and access control, with the credentials "
                             "of mts security init DIR (the roles then all go through the server's router)")
    parser.add_argument("--hosts", metavar="FILE.toml",
                        help="run the roles on these hosts ([[host]]: its command prefix, its router's endpoint, "
                             "its roles), an mts router on each host but the server's (docs/hosts.md)")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_log_level_arg(parser)
    parser.add_argument("--no-record", dest="record", action="store_false",
                        help=f"write no Rerun recording (default: DIR/{RECORDING_FILE}, merged from one "
                             f"part per process)")
    parser.add_argument("--keep-parts", action="store_true",
                        help=f"keep the per-process parts DIR/{PARTS_DIR}/*.rrd after merging them")
    parser.set_defaults(handler=main)


class Signalled(BaseException):
    """Raised in the launcher's main thread by SIGINT / SIGTERM (:func:`on_signal`): stop every role, then exit."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def on_signal(signum, _frame) -> None:
    raise Signalled(signum)


class StatusLine:
    """One live line on stderr (terminals only): step, entropies, live searchers, messages per second."""

    def __init__(self, launcher: Launcher, total_steps: int, *, enabled: bool):
        self.launcher, self.total, self.enabled = launcher, total_steps, enabled
        self.last = (time.monotonic(), 0)
        self.rate = 0.0

    def __call__(self) -> None:
        if not self.enabled:
            return
        out = self.launcher.server_out
        with out.lock:
            status = dict(out.status)
        if not status:
            return
        now, count = time.monotonic(), status["messages"]
        if now - self.last[0] >= 0.5:
            self.rate = (count - self.last[1]) / (now - self.last[0])
            self.last = (now, count)
        sys.stderr.write(
            f"\rstep {status['t'] + 1}/{self.total}  entropy {status['entropy']:7.2f}  "
            f"max cell {status['max_cell_entropy']:.3f}  searchers {status['live']}/{status['searchers']}  "
            f"{self.rate:5.0f} msg/s at the server "
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.launcher.server_out.status:
            self()
            sys.stderr.write("\n")


def _prepare_kernels(*, quiet: bool) -> None:
    """Build the kernels ahead of time here, once (common/kernels/compiled.py): the roles then load them in a
    millisecond. Where that cannot be done, or ``MTS_KERNELS=jit``, compile the just-in-time kernels here
    so that the roles load numba's cache instead of compiling."""
    if not compiled.jit_forced():
        try:
            compiled.build(quiet=quiet)
            return
        except compiled.KernelBuildError as exc:
            log.warning("%s; the roles use numba's just-in-time kernels", exc)
    warm_up()


def server_summary(out: Path) -> dict:
    """The server's ``summary.json`` in ``out``; if it wrote none (it failed), what its trace says."""
    try:
        return json.loads((out / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        try:
            _, steps, end = read_trace(out / "trace.jsonl")
        except (OSError, DecodeError):
            steps, end = [], None
        server_part = {"steps": len(steps), "detected_at": None, "correct": None, "wall_s": None}
        if end is not None:
            server_part.update({k: v for k, v in end.items() if k != "type"})
        return server_part


def _summary(launcher: Launcher, out: Path, *, interrupted: bool) -> dict:
    """``summary.json``: the server's end keys and ``wall_s``, every process, the summed counters."""
    server_part = server_summary(out)
    messages = dict.fromkeys(COUNTERS, 0)
    expectation = None
    for stats in launcher.role_stats():
        for key in COUNTERS:
            messages[key] += int(stats.get("messages", {}).get(key, 0))
        if (stats.get("role") == "searcher" and "lookahead_expectation" in stats
                and expectation != "monte_carlo"):
            expectation = stats["lookahead_expectation"]
    so = launcher.server_out
    summary = {
        **{k: v for k, v in server_part.items() if k not in ("processes", "messages")},
        "processes": launcher.processes(),
        "messages": messages,
        "startup_s": None if so.first_step_at is None else so.first_step_at - launcher.t_launch,
        "interrupted": interrupted,
    }
    if expectation is not None:
        summary["lookahead_expectation"] = expectation
    if launcher.fault_log:
        summary["process_faults"] = launcher.fault_log
    if launcher.recording_id is not None:
        summary["recording_id"] = launcher.recording_id
        # per process: what logging and flushing its part cost its main loop, per step
        summary["recording_cost"] = {stats.get("name", "?"): stats["recording"]
                                     for stats in launcher.role_stats() if "recording" in stats}
    write_json(out / "summary.json", summary)
    return summary


def overrides_of(args: argparse.Namespace) -> list[str]:
    """The ``--set`` assignments of ``args``, with ``--searchers N`` as ``searchers.count=N``."""
    return [*args.overrides, *([f"searchers.count={args.searchers}"] if args.searchers is not None else [])]


def main(args: argparse.Namespace) -> int:
    overrides = overrides_of(args)
    config = configfile.load(args.config, overrides=overrides, seed=args.seed)
    ids = [s["id"] for s in config["searchers"]]
    process_faults = read_run_faults(args.faults, searcher_ids=ids).processes if args.faults else ()
    listen, secure = args.listen, None
    hosts = read_hosts(args.hosts, searcher_ids=ids) if args.hosts else None
    if hosts is not None and listen != DEFAULT_LISTEN:
        raise ConfigError("--listen and --hosts: the server listens on its host's endpoint in the hosts file")
    routers = [h.name for h in hosts.routers] if hosts is not None else []
    for fault in process_faults:
        if fault.role == "router" and fault.host not in routers:
            raise ConfigError(f"invalid faults: no router on host {fault.host!r} (the routers of --hosts: {routers})")
    if args.secure:  # every role's credentials are there, checked before any process starts
        secure = str(Path(args.secure).resolve())
        for role, node_id in [("server", None), ("target", None), *(("searcher", i) for i in ids)]:
            security.zenoh_options(secure, role=role, node_id=node_id)
        for host in hosts.routers if hosts is not None else ():
            security.zenoh_options(secure, role="router", name=host.name)
        listen = security.secure_endpoint(listen)
    out = new_run_dir(args.out)
    target_value(config, quiet=args.quiet)  # Phase 1 here, once: no role trains
    _prepare_kernels(quiet=args.quiet)
    config_argv = (["--config", args.config] if args.config else []) + [
        item for o in overrides for item in ("--set", o)
    ] + (["--seed", str(args.seed)] if args.seed is not None else [])
    old_parts = set(recording_parts(out))  # a reused --out: earlier runs' parts are not this run's
    launcher = Launcher(
        out=out, run_id=f"run-{secrets.token_hex(4)}", config_argv=config_argv,
        searcher_ids=ids, listen=listen, faults=args.faults and str(Path(args.faults).resolve()), secure=secure,
        join_timeout_s=config["network"]["join_timeout_ms"] / 1000.0,
        process_faults=process_faults, recording_id=new_recording_id() if args.record else None,
        log_level=args.log_level, hosts=hosts,
    )
    status = StatusLine(launcher, config["max_steps"], enabled=not args.quiet and sys.stderr.isatty())
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    signum = None
    merged: Path | None = None
    problem: str | None = None  # why there is no merged recording (when recording)
    try:
        try:
            launcher.start()
            launcher.wait(on_status=status)
        except Signalled as exc:
            signum = exc.signum
        finally:
            try:
                launcher.stop()
            except Signalled:
                launcher.stop(grace_s=0.5)
            status.close()
        if args.record:  # every role has ended: the parts are complete (a killed role's up to its last flush)
            merged, problem = merge_parts(out, [p for p in recording_parts(out) if p not in old_parts],
                                          keep=args.keep_parts)
    except Signalled as exc:  # a signal while merging: the parts stay for mts replay to merge
        signum = signum or exc.signum
        problem = f"merging was interrupted by {signal.Signals(exc.signum).name}"
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    summary = _summary(launcher, out, interrupted=signum is not None)
    failed = launcher.failed()
    if problem is not None:
        log.error("no %s: %s", RECORDING_FILE, problem)
    if not args.quiet or failed or signum is not None:
        _report(summary, launcher, out, signum=signum, merged=merged, recorded=args.record)
    if signum is not None:
        return 128 + signum
    return 1 if failed or problem is not None else 0


def recording_parts(out: Path) -> list[Path]:
    """The recording parts in the run directory ``out`` (``recording/*.rrd``), one per process incarnation."""
    return sorted((out / PARTS_DIR).glob("*.rrd"))


def merge_parts(out: Path, parts: list[Path], *, keep: bool) -> tuple[Path | None, str | None]:
    """Merge this run's parts into ``out/recording.rrd``: (its path, None) or (None, why not)."""
    if not any(p.stat().st_size > 0 for p in parts):
        return None, f"no process recorded anything ({len(parts)} part file(s) in {out / PARTS_DIR})"
    try:
        return merge_recordings(parts, out / RECORDING_FILE, remove_parts=not keep), None
    except RunError as exc:
        return None, f"{exc}; the parts are in {out / PARTS_DIR} (mts replay {out} merges them)"


def _report(summary: dict, launcher: Launcher, out: Path, *, signum: int | None, merged: Path | None,
            recorded: bool) -> None:
    if signum is not None:
        log.error("stopped by %s; every role was stopped", signal.Signals(signum).name)
    for role in launcher.failed():
        if signum is None:
            log.error("%s exited with code %s: %s", role.label, role.proc.returncode, launcher.tail(role))
    steps = summary.get("steps") or 0
    if signum is not None:
        verdict = f"interrupted after {steps} steps"
    elif launcher.roles and launcher.roles[0].proc.returncode != 0:
        verdict = f"the run failed after {steps} steps"
    elif summary.get("detected_at") is not None:
        verdict = f"detected at step {summary['detected_at']} ({'correct' if summary['correct'] else 'WRONG cell'})"
    else:
        verdict = f"not detected within {steps} steps"
    wall = summary.get("wall_s")
    timing = f"; {wall:.2f} s for {steps} steps ({1000 * wall / max(steps, 1):.1f} ms/step)" if wall else ""
    m = summary["messages"]
    restarts = sum(len(r.earlier) for r in launcher.roles)
    restarted = f" ({restarts} restart{'s' if restarts > 1 else ''})" if restarts else ""
    print(f"{verdict}{timing}; {len(launcher.roles)} processes{restarted}; messages sent {m['sent']}, received "
          f"{m['received']}, dropped {m['dropped']}, rejected {m['rejected']}, late {m['late']}, asked again "
          f"{m['asked']} (recovered {m['recovered']}), extra copies {m['copies']} ({m['bytes_sent'] / 1e3:.0f} kB sent)")
    if merged is not None:
        print(f"run directory {out}; recording {merged}; replay it with: mts replay {out}")
    else:
        print(f"run directory {out} ({'no recording' if recorded else 'no recording: --no-record'})")
