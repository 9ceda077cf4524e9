"""A soak: a long recorded E1 run (``alpha = 1e-6``, so it never detects) with loss on every channel, as real
``mts run`` processes; its step lines against ``mts sim``'s, and every process's RSS over the run.

usage: python experiments/soak.py [--steps 20000] [--loss 0.1] [--insider] [--no-record] [--seed 1]
                                  [--out DIR] [--json FILE]

It samples each role process's resident set size (``/proc/<pid>/status`` ``VmRSS``) once a second, with the
step the trace is at, and reports per process the RSS at the first sample from step ``--from-step`` (1,000
by default, past the start-up's growth) and at the end, and their ratio. ``--insider`` runs it in secure
mode (``mts security init`` in a temporary folder) beside ``tests/integration/insider.py`` holding searcher
1's certificate and forging, on every key, as every other identity for the whole run: the receivers'
``rejected`` counts are reported too. The trace is compared with ``mts sim``'s of the same seed and config
(run after, in this process). The numbers are in docs/faults.md ("Soak").
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.cli.sim import run_sim
from common.contract import configfile
from common.contract.trace import step_lines
from common.net import security

CHANNELS = ("belief", "coverage", "report", "sense")
INSIDER = Path(__file__).resolve().parents[1] / "tests" / "integration" / "insider.py"
ROLE_MODULES = ("server", "target", "searcher")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _roles(launcher_pid: int) -> dict[int, str]:
    """The role processes under ``launcher_pid``: pid -> name (``server``, ``target``, ``searcher-<id>``)."""
    out = {}
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":\t", 1) for line in status.read_text().splitlines() if ":\t" in line)
            if int(fields["PPid"]) != launcher_pid:
                continue
            argv = (status.parent / "cmdline").read_bytes().split(b"\0")
        except (OSError, KeyError, ValueError):
            continue
        words = [w.decode() for w in argv if w]
        module = words[words.index("-m") + 1] if "-m" in words else ""
        if module in ROLE_MODULES:
            out[int(status.parent.name)] = module if module != "searcher" else f"searcher-{words[words.index('--id') + 1]}"
    return out


def _steps(trace: Path) -> int:
    try:
        with open(trace, "rb") as handle:
            return max(sum(1 for _ in handle) - 1, 0)  # the header line
    except OSError:
        return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--loss", type=float, default=0.1, help="the share of messages dropped on every channel")
    parser.add_argument("--insider", action="store_true", help="secure mode, beside an insider forging on every key")
    parser.add_argument("--no-record", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--from-step", type=int, default=1000, help="RSS growth is measured from this step")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="soak-"))
    out = args.out or work / "run"
    faults = work / "faults.toml"
    faults.write_text("".join(f"[messages.{c}]\ndrop = {args.loss}\n" for c in CHANNELS))
    assignments = [f"max_steps={args.steps}", "alpha=1e-6"]
    argv = [sys.executable, "-m", "common.cli", "run", "--quiet", "--out", str(out), "--seed", str(args.seed),
            "--faults", str(faults), *(["--no-record"] if args.no_record else [])]
    for assignment in assignments:
        argv += ["--set", assignment]
    insider = None
    if args.insider:
        credentials = work / "credentials"
        security.init(credentials, searcher_ids=[0, 1, 2], hosts=[])
        port = _free_port()
        argv += ["--secure", str(credentials), "--listen", f"tcp/127.0.0.1:{port}"]
    began = time.monotonic()
    logs = [open(work / name, "wb") for name in ("run.stderr", "insider.out", "insider.err")]  # noqa: SIM115
    run = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=logs[0])
    samples: list[dict] = []
    roles: dict[int, str] = {}
    trace = out / "trace.jsonl"
    while run.poll() is None:
        roles.update(_roles(run.pid))
        steps = _steps(trace)
        if args.insider and insider is None and trace.exists():
            run_id = json.loads(trace.read_text().splitlines()[0])["run_id"]
            insider = subprocess.Popen([sys.executable, str(INSIDER), f"tls/127.0.0.1:{port}", run_id, "10", "10",
                                        "3", str(credentials), "searcher-1"],
                                       stdout=logs[1], stderr=logs[2])
        samples.append({"t": steps, "s": round(time.monotonic() - began, 1),
                        "rss_mb": {name: _rss_mb(pid) for pid, name in roles.items()}})
        time.sleep(1.0)
    wall_s = time.monotonic() - began
    if insider is not None:
        insider.wait(timeout=60)
    for handle in logs:
        handle.close()
    sim_out = work / "sim"
    sim_out.mkdir()
    run_sim(configfile.load(None, overrides=assignments, seed=args.seed), sim_out)
    identical = run.returncode == 0 and step_lines(trace) == step_lines(sim_out / "trace.jsonl")
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    growth = {}
    for name in sorted(set(roles.values())):
        series = [(s["t"], s["rss_mb"].get(name)) for s in samples if s["rss_mb"].get(name) is not None]
        later = [rss for t, rss in series if t >= args.from_step]
        if later:
            growth[name] = {"from_mb": round(later[0], 1), "end_mb": round(later[-1], 1),
                            "growth": round(later[-1] / later[0] - 1.0, 4)}
    rejected = {path.name.split(".")[0]: json.loads(path.read_text())["messages"]["rejected"]
                for path in sorted((out / "logs").glob("*.stats.json"))}
    result = {
        "steps": len(step_lines(trace)) if trace.exists() else 0, "loss": args.loss, "insider": args.insider,
        "recorded": not args.no_record,
        "exit_code": run.returncode, "identical_to_sim": identical, "wall_s": round(wall_s, 1),
        "ms_per_step": round(1000.0 * summary.get("wall_s", wall_s) / max(summary.get("steps", 1), 1), 2),
        "rss": growth, "rejected": rejected, "messages": summary.get("messages"),
        "insider_counts": (json.loads((work / "insider.out").read_text().strip().splitlines()[-1])
                           if insider is not None and (work / "insider.out").read_text().strip() else None),
        "work": str(work),
    }
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps({**result, "samples": samples}) + "\n")
    return 0 if identical and run.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
