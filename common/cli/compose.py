"""``mts compose``: the swarm under docker compose, with real faults applied to its containers.

``mts compose --out DIR --faults FILE.toml`` writes ``DIR/compose.yaml`` (one service per role and per
searcher, each with its checkpoint on a named volume), brings the project up, follows the server's status
lines and, at the step each ``[[container]]`` entry names, runs ``docker kill`` (and ``docker start`` after
``restart_after_s``), ``docker pause`` / ``unpause`` or ``docker network disconnect`` / ``connect`` on
that container. It waits for the server's container to exit, keeps ``trace.jsonl``, ``summary.json``
(with ``container_faults``, the faults as applied) and every container's log in ``DIR/logs``, and always
tears the project down (``down -v``). Every role records its part of the run's Rerun recording into
``DIR/recording/`` (a container started again after a kill, a part of its own), merged into
``DIR/recording.rrd`` for ``mts replay DIR`` once the project is down, as ``mts run`` does (``--no-record``:
none). Exit code 0 if the server and every container's last incarnation exited 0 (and the recording merged),
1 if not, 2 for bad input. The image is ``bash docker/build.sh``'s (``--image``).

``mts compose --hosts FILE.toml --out DIR`` runs nothing: it writes ``DIR/<host>.yaml`` for each host of
``mts run --hosts``'s hosts file (:mod:`common.contract.hostsfile`), a router per host and its roles beside
it, to be brought up on those machines (docs/hosts.md, "Compose across hosts"); the Phase 1 tables are
trained here.
"""

from __future__ import annotations

import argparse
import secrets
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

from common.cli.run import Signalled, merge_parts, on_signal, overrides_of, recording_parts, server_summary
from common.contract import configfile
from common.contract.faultsfile import Faults, messages_toml, read_compose_faults
from common.contract.hostsfile import read_hosts
from common.contract.rundir import PARTS_DIR, RECORDING_FILE, recording_id_for, write_json
from common.errors import ConfigError
from common.runtime import compose_faults as cf
from common.runtime.args import add_config_args
from common.runtime.compose import Swarm, hosts_texts
from common.runtime.logs import add_log_level_arg, logger
from common.runtime.tables import cache_dir, target_value

log = logger("compose")

DEFAULT_IMAGE = "mts:local"


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("compose", help="the swarm under docker compose, with container faults",
                                   description=__doc__)
    add_config_args(parser)
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="run directory: compose.yaml, trace.jsonl, summary.json, logs/ (a new or empty folder)")
    parser.add_argument("--faults", metavar="FILE.toml",
                        help="[[container]] entries: service, kill_at_step (+ restart_after_s), pause_at_step + "
                             "pause_steps, disconnect_at_step + disconnect_steps; [messages.<channel>] tables too")
    parser.add_argument("--searchers", type=int, metavar="N", help="number of searchers (overrides searchers.count)")
    parser.add_argument("--image", default=DEFAULT_IMAGE,
                        help=f"the mts image (default {DEFAULT_IMAGE}; bash docker/build.sh builds it)")
    parser.add_argument("--no-record", dest="record", action="store_false",
                        help=f"write no Rerun recording (default: DIR/{RECORDING_FILE}, merged from each container's "
                             f"part in DIR/{PARTS_DIR}/)")
    parser.add_argument("--plugin", action="append", default=[], metavar="PATH",
                        help="a package of plug-in policies (a wheel, or its folder: built into a wheel here) that "
                             "every container installs before its role starts (repeatable; docs/policies.md)")
    parser.add_argument("--hosts", metavar="FILE.toml",
                        help="write a compose file per host of FILE (mts run --hosts's hosts file) into --out, a "
                             "router per host, and run nothing")
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    add_log_level_arg(parser)
    parser.set_defaults(handler=main)


def _out_dir(path: str) -> Path:
    """``--out DIR``, checked: a new or empty folder (a run's files are not mixed with another's)."""
    out = Path(path).resolve()
    if out.exists() and not out.is_dir():
        raise ConfigError(f"invalid --out {path}: not a folder")
    if out.is_dir() and any(out.iterdir()):
        raise ConfigError(f"invalid --out {path}: the folder is not empty (give a new or empty one)")
    return out


def _plugin_wheels(paths: list[str], folder: Path) -> tuple[Path, ...]:
    """The wheels of ``--plugin PATH``: a wheel as it is; a package folder built into one in ``folder`` here,
    on the host (``pip wheel``), so that a container installs it offline without building anything."""
    out = []
    for path in map(Path, paths):
        if path.suffix == ".whl" and path.is_file():
            out.append(path.resolve())
            continue
        if not any((path / f).is_file() for f in ("pyproject.toml", "setup.py")):
            raise ConfigError(f"invalid --plugin {path}: neither a wheel nor a package folder (pyproject.toml)")
        before = set(folder.glob("*.whl"))
        build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(folder),
                                str(path)], capture_output=True, text=True, check=False)
        made = sorted(set(folder.glob("*.whl")) - before)
        if build.returncode != 0 or len(made) != 1:
            last = (build.stderr.strip().splitlines() or ["no wheel made"])[-1]
            raise ConfigError(f"invalid --plugin {path}: pip wheel failed: {last}")
        out.append(made[0].resolve())
    return tuple(out)


def _swarm(args: argparse.Namespace, config: dict, faults: Faults, out: Path) -> Swarm:
    """The swarm of this run: its roles' arguments, the message faults they apply, how long they wait for each
    other (a container started again takes its restart delay, the join and ``CONTAINER_START_S``)."""
    tables = cache_dir()
    tables.mkdir(parents=True, exist_ok=True)
    messages_file = None
    if faults.messages:  # the roles apply the message faults: they get only those tables
        messages_file = out / "message-faults.toml"
        messages_file.write_text(messages_toml(faults.messages), encoding="utf-8")
    restart_s = max((f.restart_after_s for f in faults.containers if f.restart_after_s is not None), default=0.0)
    wait_s = restart_s + config["network"]["join_timeout_ms"] / 1000.0 + cf.CONTAINER_START_S
    target_comes_back = any(f.service == "target" and (f.kind != "kill" or f.restart_after_s is not None)
                            for f in faults.containers)
    server_args = [*(["--config", "/config.toml"] if args.config else []),
                   *(item for o in overrides_of(args) for item in ("--set", o)),
                   *(["--seed", str(args.seed)] if args.seed is not None else [])]
    return Swarm(
        project=cf.new_project(), image=args.image, out=out, tables=tables.resolve(),
        run_id=f"compose-{secrets.token_hex(4)}", searcher_ids=[s["id"] for s in config["searchers"]],
        server_args=server_args, config_file=Path(args.config).resolve() if args.config else None,
        messages_file=messages_file, wait_server_s=wait_s, wait_target_s=wait_s if target_comes_back else 0.0,
        record=args.record, plugins=_plugin_wheels(args.plugin, out / "plugins"), log_level=args.log_level,
    )


def main(args: argparse.Namespace) -> int:
    overrides = overrides_of(args)
    config = configfile.load(args.config, overrides=overrides, seed=args.seed)
    ids = [s["id"] for s in config["searchers"]]
    faults = read_compose_faults(args.faults, searcher_ids=ids) if args.faults else Faults()
    if len(ids) > cf.MAX_SEARCHERS:
        raise ConfigError(f"invalid searchers.count = {len(ids)}: mts compose runs at most {cf.MAX_SEARCHERS} "
                          "searchers (one address each in the project's /24 network)")
    out = _out_dir(args.out)
    if args.hosts:
        return _write_hosts(args, config, out)
    compose = cf.check_docker(args.image)
    out.mkdir(parents=True, exist_ok=True)
    target_value(config, quiet=args.quiet)  # Phase 1 here, once, into the tables the containers mount
    swarm = _swarm(args, config, faults, out)
    project = swarm.project
    compose_file = out / "compose.yaml"
    (out / "logs").mkdir(exist_ok=True)
    tty = not args.quiet and sys.stderr.isatty()
    total = config["max_steps"]

    shown = [None, 0.0]  # the line on the terminal, when it was drawn

    def status(t: int) -> None:
        line = f"\rstep {t + 1}/{total}  fault actions {len(run.fault_log)} "
        if tty and t >= 0 and line != shown[0] and time.monotonic() - shown[1] >= 0.1:
            sys.stderr.write(line)
            sys.stderr.flush()
            shown[:] = [line, time.monotonic()]

    def say(line: str) -> None:
        if not args.quiet:
            print(("\n" if tty else "") + line, flush=True)

    run = cf.ComposeRun(swarm, compose_file, faults.containers, compose=compose, say=say, status=status)
    if not args.quiet:
        print(f"project {project}: {len(ids) + 2} containers from {args.image}; compose file {compose_file}",
              flush=True)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    signum, problem = None, None
    started = time.monotonic()
    try:
        try:
            run.run()
        except Signalled as exc:
            signum = exc.signum
        except cf.ComposeFailed as exc:
            problem = str(exc)
    except Signalled as exc:  # a second signal while tearing down: down -v ran or is running
        signum = signum or exc.signum
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if tty:
        sys.stderr.write("\n")
    merged, unmerged = None, None  # the recording, or why there is none
    if args.record and signum is None and problem is None:  # the project is down: every part is complete
        merged, unmerged = merge_parts(out, recording_parts(out), keep=False)
    summary = _summary(run, out, interrupted=signum is not None, elapsed_s=time.monotonic() - started)
    if signum is not None:
        log.error("stopped by %s; the project %s is down", signal.Signals(signum).name, project)
        return 128 + signum
    if problem is not None:
        log.error("%s", problem)
        return 1
    failed = run.failed()
    for c in failed:
        log.error("%s exited with code %s (its log: %s.log)", c.service, c.exit_code, out / "logs" / c.service)
    if unmerged is not None:
        log.error("no %s: %s", RECORDING_FILE, unmerged)
    if not args.quiet:
        _report(summary, out, merged=merged)
    return 1 if failed or unmerged is not None else 0


def _write_hosts(args: argparse.Namespace, config: dict, out: Path) -> int:
    """``--hosts``: a compose file per host in ``out`` (and the Phase 1 tables here); nothing is run."""
    if args.faults or args.plugin:
        raise ConfigError("--hosts writes the compose files only: --faults and --plugin are for a run on this host")
    hosts = read_hosts(args.hosts, searcher_ids=[s["id"] for s in config["searchers"]])
    secure = [h.name for h in hosts.hosts if not h.listen.startswith("tcp/")]
    if secure:
        raise ConfigError(f"invalid --hosts {args.hosts}: mts compose writes plain tcp/ routers; host {secure[0]} "
                          "listens on another (secure mode across hosts is mts run --hosts --secure's)")
    (out / "logs").mkdir(parents=True, exist_ok=True)
    target_value(config, quiet=args.quiet)
    swarm = replace(_swarm(args, config, Faults(), out), hosts=hosts,
                    wait_server_s=config["network"]["join_timeout_ms"] / 1000.0 + cf.CONTAINER_START_S)
    for name, text in hosts_texts(swarm).items():
        (out / f"{name}.yaml").write_text(text, encoding="utf-8")
        if not args.quiet:
            print(f"on {name}: docker-compose -p {swarm.project}-{name} -f {out / name}.yaml up")
    return 0


def _summary(run: cf.ComposeRun, out: Path, *, interrupted: bool, elapsed_s: float) -> dict:
    """``summary.json``: the server's own (or what the trace says), the containers and the faults as applied."""
    server_part = server_summary(out)
    summary = {
        **{k: v for k, v in server_part.items() if k != "processes"},
        "compose_project": run.swarm.project,
        "image": run.swarm.image,
        "containers": run.containers_summary(),
        "container_faults": run.fault_log,
        "startup_s": None if run.first_step_at is None or run.t_up is None else run.first_step_at - run.t_up,
        "elapsed_s": elapsed_s,
        "interrupted": interrupted,
        **({"recording_id": recording_id_for(run.swarm.run_id)} if run.swarm.record else {}),
    }
    write_json(out / "summary.json", summary)
    return summary


def _report(summary: dict, out: Path, *, merged: Path | None) -> None:
    steps = summary.get("steps") or 0
    if summary.get("detected_at") is not None:
        verdict = f"detected at step {summary['detected_at']} ({'correct' if summary['correct'] else 'WRONG cell'})"
    else:
        verdict = f"not detected within {steps} steps"
    wall = summary.get("wall_s")
    timing = f"; {wall:.2f} s for {steps} steps" if wall else ""
    restarts = sum(len(c["earlier_exit_codes"]) for c in summary["containers"])
    print(f"{verdict}{timing}; {len(summary['containers'])} containers, {restarts} restarted; "
          f"{len(summary['container_faults'])} fault actions; run directory {out}")
    if merged is not None:
        print(f"recording {merged}; replay it with: mts replay {out}")
