"""Where a role container's start goes (docs/performance.md, "The image"): ``python scripts/container_start.py``.

Times, with the image (``--image``, default mts:local), ``--repeat`` times each (medians):

1. ``docker run --rm IMAGE true``: the engine's part (create, start, wait, remove);
2. ``... python3 -c pass``: plus the interpreter (``site``: the venv's ``.pth`` files);
3. ``... python3 -c "import searcher.main"``: plus the role's imports, and the kernels' load inside them;
4. a searcher container (``--network host``) from ``docker run`` to its join, timed by the server of
   this tree on the host (``--status``): its first status line comes as soon as the searcher has joined
   (the target, on the host, joined before), so 4 is the start to the join plus one 5x5 step.

Prints one JSON object. Timings on a shared machine are noisy: compare rows of one run only.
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
    start = time.perf_counter()
    subprocess.run(argv, check=True, capture_output=True, timeout=120)
    return time.perf_counter() - start


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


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
        time.sleep(5.0)  # the server and the target up and linked before the clock starts (not measured)
        start = time.perf_counter()
        searcher = subprocess.Popen(["docker", "run", "--rm", "--network", "host", image, "mts-searcher", "--connect",
                                     endpoint, "--id", "0", "--run-id", f"start{port}"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        line = server.stdout.readline()
        elapsed = time.perf_counter() - start
        if not line:
            raise SystemExit("the server ended before its first status line")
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
    rows = {"engine": run + ["true"], "interpreter": run + ["python3", "-c", "pass"],
            "imports": run + ["python3", "-c", "import searcher.main"]}
    result = {"image": args.image, "repeat": args.repeat}
    size = subprocess.run(["docker", "image", "inspect", "-f", "{{.Size}}", args.image], capture_output=True,
                          text=True, check=True).stdout
    result["image_mb"] = round(int(size) / 1e6)
    for name, argv in rows.items():
        result[f"{name}_s"] = round(statistics.median(_timed(argv) for _ in range(args.repeat)), 3)
    kernels = ("import time, numpy; t = time.perf_counter(); from common.kernels import compiled; "
               "print(compiled.KIND, time.perf_counter() - t)")  # numpy before the clock: the load alone
    out = subprocess.run(run + ["python3", "-c", kernels], capture_output=True, text=True, check=True).stdout.split()
    result["kernels"], result["kernel_import_s"] = out[0], round(float(out[1]), 4)
    with tempfile.TemporaryDirectory() as tmp:  # the Phase 1 table trained (and cached) before any clock starts
        subprocess.run([sys.executable, "-m", "common.cli", "sim", "--quiet", "--no-record", "--out", f"{tmp}/sim",
                        *SETTINGS], check=True, capture_output=True, timeout=600)
        result["to_join_s"] = round(statistics.median(_to_join(args.image, Path(tmp)) for _ in range(args.repeat)), 3)
    result["load"] = round(os.getloadavg()[0], 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
