"""Where a role container's start goes (docs/performance.md, "The image"): ``python scripts/container_start.py``.

Times, with the image (``--image``, default mts:local), ``--repeat`` times each, in turn (medians):

1. ``docker run --rm IMAGE echo up``: the engine's part (create, start), to the first line on stdout;
2. ``... python3 -c "print('up')"``: plus the interpreter (``site``: the venv's ``.pth`` files);
3. ``... python3 -c "import searcher.main; print('up')"``: plus the role's imports, the kernels' load in them;
4. a searcher container (``--network host``) from ``docker run`` to its join, timed by the server of
   this tree on the host (``--status``): its first status line comes as soon as the searcher has joined
   (the target, on the host, joined before), so 4 is the start to the join plus one 5x5 step.

Prints one JSON object (medians, and the minima as ``*_min_s``). Timings on a shared machine are noisy:
compare rows of one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SETTINGS = ["--set", "grid=[5,5]", "--set", "max_steps=2", "--set", "searcher_policy=greedy",
            "--set", "searchers.count=1", "--set", "network.join_timeout_ms=60000"]


def _timed(argv: list[str]) -> float:
    """From ``docker run`` to the container's first line on stdout (its exit and removal are not timed)."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    elapsed = time.perf_counter() - start
    if proc.wait(timeout=120) != 0 or not line:
        raise SystemExit(f"{' '.join(argv)} failed")
    return elapsed


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _line(proc: subprocess.Popen, word: str) -> None:
    """Read ``proc``'s stdout up to its first line that starts with ``word`` (the launcher's line protocol)."""
    for line in proc.stdout:
        if line.split(" ", 1)[0].strip() == word:
            return
    raise SystemExit(f"the server ended before a {word!r} line")


def _to_join(image: str, folder: Path) -> float:
    """``docker run`` of a searcher to the server's first status line (the server and target on the host)."""
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    server = subprocess.Popen([sys.executable, "-m", "server", "--listen", endpoint, "--status", "--out",
                               str(folder / f"run-{port}"), "--run-id", f"start{port}", *SETTINGS],
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    target = subprocess.Popen([sys.executable, "-m", "target", "--connect", endpoint, "--run-id", f"start{port}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _line(server, "listening")  # the server takes joins
        time.sleep(3.0)  # and the target has joined before the clock starts (not measured)
        start = time.perf_counter()
        searcher = subprocess.Popen(["docker", "run", "--rm", "--network", "host", image, "mts-searcher", "--connect",
                                     endpoint, "--id", "0", "--run-id", f"start{port}"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _line(server, "status")
        elapsed = time.perf_counter() - start
        searcher.wait(timeout=120)
        return elapsed
    finally:
        for proc in (server, target):
            proc.kill()
            proc.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--image", default=os.environ.get("MTS_IMAGE", "mts:local"))
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    run = ["docker", "run", "--rm", args.image]
    rows = {"engine": run + ["echo", "up"], "interpreter": run + ["python3", "-c", "print('up')"],
            "imports": run + ["python3", "-c", "import searcher.main; print('up')"]}
    result = {"image": args.image, "repeat": args.repeat}
    size = subprocess.run(["docker", "image", "inspect", "-f", "{{.Size}}", args.image], capture_output=True,
                          text=True, check=True).stdout
    result["image_mb"] = round(int(size) / 1e6)
    times: dict[str, list[float]] = {name: [] for name in [*rows, "to_join"]}
    kernels = ("import time, numpy; t = time.perf_counter(); from common.kernels import compiled; "
               "print(compiled.KIND, time.perf_counter() - t)")  # numpy before the clock: the load alone
    out = subprocess.run(run + ["python3", "-c", kernels], capture_output=True, text=True, check=True).stdout.split()
    result["kernels"], result["kernel_import_s"] = out[0], round(float(out[1]), 4)
    with tempfile.TemporaryDirectory() as tmp:  # the Phase 1 table trained (and cached) before any clock starts
        subprocess.run([sys.executable, "-m", "common.cli", "sim", "--quiet", "--no-record", "--out", f"{tmp}/sim",
                        *SETTINGS], check=True, capture_output=True, timeout=600)
        for _ in range(args.repeat):  # the rows in turn, so that each repetition's rows share the machine's load
            for name, argv in rows.items():
                times[name].append(_timed(argv))
            times["to_join"].append(_to_join(args.image, Path(tmp)))
    result.update({f"{name}_s": round(statistics.median(values), 3) for name, values in times.items()})
    result.update({f"{name}_min_s": round(min(values), 3) for name, values in times.items()})
    result["load"] = round(os.getloadavg()[0], 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
