"""Routing neighbour coverage by zenoh key expressions: per-neighbour mailboxes or spatial tiles?

usage: cd /work/main && .venv/bin/python experiments/routing.py [--scenarios 128x32 256x64] [--steps 100]
       [--variants mailbox-peer mailbox-client tiles8-peer ...] [--lookahead 8] [--repeats 3] [--json FILE]

The message pattern of a step, no model: a zenoh router process and m searcher processes (peers linked by
gossip, or clients) on loopback. Searchers start on row 0 and random-walk (seeded, biased downwards); i's
neighbours at step t are the searchers within Chebyshev R = 7 of it at t - 1. A searcher publishes its
coverage ({t, id, pos}) and waits for the step-t coverage of all its neighbours; no central clock.
- mailbox: j puts once per neighbour i on ``mts/v2/<run>/searcher/<j>/coverage/<i>``; i subscribes once to
  ``searcher/*/coverage/<i>``. ``-client``: all sessions clients, all traffic through the router.
- tilesS: j puts once on ``coverage/<tile_row>/<tile_col>/<j>`` (side S); i subscribes to each tile within
  R + 1 (a neighbour moves before it publishes) of its positions of t - 1 .. t - 1 + lookahead (declared
  ahead: a searcher can be steps ahead of a new neighbour, and would publish before i's subscriber reached it).
Measures, after the warm-up: wall ms per step (step t ends when its last searcher has all its neighbours'),
coverage received per searcher per step (and from non-neighbours), subscriber (un)declares per searcher per
step, CPU ms per step of all our processes, the machine's busy CPU meanwhile (/proc/stat: shows other load)
and start-up (launch to all ready). A coverage missing for 0.5 s is fetched from its sender's history
queryable ("recovered": lost to a subscription its sender did not know yet).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import socket
import subprocess
import sys
import time
from collections import Counter

import msgpack
import numpy as np

R = 7
STALL_S = 0.5
READY_TIMEOUT_S = 150.0
HERE = os.path.dirname(os.path.abspath(__file__))
VARIANTS = ["mailbox-peer", "mailbox-client", "tiles8-peer", "tiles16-peer", "tiles8-client", "tiles16-client"]
COLUMNS = [("ms/step median", "wall_ms_median", ".2f"), ("mean", "wall_ms_mean", ".2f"),
           ("recv/searcher/step", "received_per_searcher_step", ".2f"), ("from non-nbrs", "non_neighbour_per_searcher_step",
           ".2f"), ("sub (un)declares/searcher/step", "sub_changes_per_searcher_step", ".3f"), ("CPU ms/step",
           "cpu_ms_per_step", ".1f"), ("of which router", "router_cpu_ms_per_step", ".1f"), ("machine busy ms/step",
           "machine_busy_ms_per_step", ".0f"), ("start-up s", "startup_s", ".1f"), ("recovered", "recovered", "d")]


def positions(rows: int, m: int, steps: int, seed: int) -> np.ndarray:
    """(steps, m, 2) positions: row 0 and evenly spread columns at t = 0, then one random move a step."""
    rng = np.random.default_rng(seed)
    pos = np.empty((steps, m, 2), dtype=np.int64)
    pos[0, :, 0], pos[0, :, 1] = 0, [int((k + 0.5) * rows / m) for k in range(m)]
    for t in range(1, steps):
        dr = rng.choice([-1, 0, 1], size=m, p=[0.2, 0.3, 0.5])  # spread downwards
        dc = rng.integers(-1, 2, size=m)
        pos[t] = np.clip(pos[t - 1] + np.stack([dr, dc], axis=1), 0, rows - 1)
    return pos


def neighbours(pos: np.ndarray, i: int) -> list[frozenset[int]]:
    """The neighbours of ``i`` at each step t: within Chebyshev R at t - 1 (the start positions at t = 0)."""
    out = []
    for t in range(len(pos)):
        prev = pos[max(t - 1, 0)]
        near = np.flatnonzero(np.abs(prev - prev[i]).max(axis=1) <= R)
        out.append(frozenset(int(j) for j in near if j != i))
    return out


def busy_s() -> float:
    """The machine's busy CPU seconds so far (all processes, all cores)."""
    with open("/proc/stat", encoding="ascii") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v[:8]) - v[3] - v[4]) / os.sysconf("SC_CLK_TCK")


def router(a) -> None:
    import zenoh

    from common.net.session import open_session
    root = f"mts/v2/{a.run}"
    q: queue.SimpleQueue = queue.SimpleQueue()
    with open_session(mode="router", listen=[f"tcp/127.0.0.1:{a.port}"]) as session:
        sub = session.liveliness().declare_subscriber(
            f"{root}/alive/**", lambda s: q.put((str(s.key_expr), s.kind == zenoh.SampleKind.PUT)), history=True)
        print("ready", flush=True)
        seen: dict[str, set[str]] = {"ready": set(), "done": set()}
        cpu0 = cpu1 = busy0 = None
        while cpu1 is None:
            key, alive = q.get(timeout=READY_TIMEOUT_S + 60 * a.steps)
            if alive:
                seen[key.split("/")[-2]].add(key)
            if cpu0 is None and len(seen["ready"]) == a.m:
                cpu0, busy0 = time.process_time(), busy_s()
            if len(seen["done"]) == a.m:
                cpu1, busy1 = time.process_time(), busy_s()
        sub.undeclare()
    print(json.dumps({"router_cpu_s": cpu1 - cpu0, "machine_busy_s": busy1 - busy0}), flush=True)


def searcher(a) -> None:
    import zenoh

    from common.net.session import open_session
    root, i, m, total = f"mts/v2/{a.run}", a.id, a.m, a.warmup + a.steps
    pos, tiles, peer = positions(a.rows, m, total, a.seed), a.variant.startswith("tiles"), a.variant.endswith("-peer")
    nbrs, side = neighbours(pos, i), int(a.variant[5:].split("-")[0]) if tiles else 0
    endpoint = f"tcp/127.0.0.1:{a.port}"
    session = (open_session(mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], peer_retry=True) if peer
               else open_session(mode="client", connect=[endpoint], retry_s=READY_TIMEOUT_S))
    q: queue.SimpleQueue = queue.SimpleQueue()
    pubs, subs, sent, got, handles = {}, {}, {}, {}, []
    seen: dict[str, set[str]] = {"ready": set(), "done": set()}
    matched: set[int] = set()
    counts = {"received": 0, "non_neighbour": 0, "recovered": 0, "duplicates": 0}

    def mesh() -> int:
        return len(list(session.info.peers_zid()))

    def on_sample(s) -> None:  # zenoh thread: enqueue only
        q.put(("s", s.payload.to_bytes()))

    def pub(key: str):
        if key not in pubs:
            pubs[key] = session.declare_publisher(key, express=True, congestion_control=zenoh.CongestionControl.BLOCK)
        return pubs[key]

    def tiles_of(t: int) -> set[tuple[int, int]]:  # tiles within R + 1 of the position of t - 1
        lo, hi = (np.clip(pos[max(t - 1, 0), i] + d, 0, a.rows - 1) // side for d in (-R - 1, R + 1))
        return {(tr, tc) for tr in range(lo[0], hi[0] + 1) for tc in range(lo[1], hi[1] + 1)}

    def update_tiles(t: int) -> int:  # the declares + undeclares
        want = set().union(*(tiles_of(s) for s in range(t, min(t + a.lookahead + 1, total))))
        change = len(want ^ set(subs))
        for tile in set(subs) - want:
            subs.pop(tile).undeclare()
        for tile in want - set(subs):
            subs[tile] = session.declare_subscriber(f"{root}/coverage/{tile[0]}/{tile[1]}/*", on_sample,
                                                    allowed_origin=zenoh.Locality.REMOTE)
        return change

    def handle(kind, body) -> None:
        if kind == "l":  # a liveliness token: ready/<id> or done/<id>
            seen[body.split("/")[-2]].add(body)
        elif kind == "m":  # a mailbox's subscriber became known
            matched.add(body)
        elif kind == "q":  # a history query: answered if this searcher has published that step
            t = int(str(body.key_expr).split("/")[-1])
            if t in sent:
                body.reply(body.key_expr, sent[t])
            body.drop()
        else:  # a coverage: "s" from a subscriber, "r" a history reply
            msg = msgpack.unpackb(body)
            t, j = msg["t"], msg["id"]
            if j in got.setdefault(t, set()):
                counts["duplicates"] += 1
                return
            got[t].add(j)
            counts["recovered"] += kind == "r"
            if kind == "s" and t >= a.warmup:
                counts["received"] += 1
                counts["non_neighbour"] += j not in nbrs[t]

    def pump(done, timeout_s: float, stalled=None, what=lambda: "") -> None:
        give_up = time.monotonic() + timeout_s
        stall = time.monotonic() + STALL_S if stalled else give_up
        while not done():
            try:
                handle(*q.get(timeout=max(min(stall, give_up) - time.monotonic(), 1e-4)))
            except queue.Empty:
                if time.monotonic() > give_up:
                    raise RuntimeError(f"timed out {what()}") from None
                if stalled and time.monotonic() >= stall:
                    stalled()
                    stall = time.monotonic() + STALL_S

    try:
        if tiles:
            update_tiles(0)
        else:
            handles.append(session.declare_subscriber(f"{root}/searcher/*/coverage/{i}", on_sample,
                                                      allowed_origin=zenoh.Locality.REMOTE))
        handles.append(session.declare_queryable(f"{root}/searcher/{i}/history/*", lambda qr: q.put(("q", qr))))
        handles.append(session.liveliness().declare_subscriber(
            f"{root}/alive/**", lambda s: q.put(("l", str(s.key_expr))) if s.kind == zenoh.SampleKind.PUT else None,
            history=True))
        mailboxes = [] if tiles else [pub(f"{root}/searcher/{i}/coverage/{j}") for j in range(m) if j != i]
        listeners = [mailbox.declare_matching_listener(lambda st, k=k: q.put(("m", k)) if st.matching else None)
                     for k, mailbox in enumerate(mailboxes)]  # ready: a route to every mailbox (no polling)
        give_up = time.monotonic() + READY_TIMEOUT_S
        while peer and mesh() < m - 1 and time.monotonic() < give_up:
            time.sleep(0.02)  # ready: a direct link to every other peer (gossip has no event for it)
        pump(lambda: len(matched) == len(mailboxes), READY_TIMEOUT_S,
             what=lambda: f"before ready: no route to {len(mailboxes) - len(matched)} mailboxes, mesh {mesh()}")
        for listener in listeners:
            listener.undeclare()
        handles.append(session.liveliness().declare_token(f"{root}/alive/ready/{i}"))
        pump(lambda: len(seen["ready"]) == m, READY_TIMEOUT_S, what=lambda: "waiting for the others to be ready")
        ready_wall, finish, cpu0, changes, held = time.time(), [], 0.0, 0, 0
        for t in range(total):
            if t == a.warmup:
                cpu0, changes, held = time.process_time(), 0, 0
            if tiles:
                changes += update_tiles(t)
                held += len(subs)
            sent[t] = msgpack.packb({"t": t, "id": i, "pos": [int(pos[t, i, 0]), int(pos[t, i, 1])]})
            if tiles:
                pub(f"{root}/coverage/{pos[t, i, 0] // side}/{pos[t, i, 1] // side}/{i}").put(sent[t])
            for j in [] if tiles else nbrs[t]:
                pub(f"{root}/searcher/{i}/coverage/{j}").put(sent[t])

            def recover(t=t) -> None:  # ask each missing neighbour for its step-t coverage
                for j in nbrs[t] - got.get(t, set()):
                    session.get(f"{root}/searcher/{j}/history/{t}", timeout=1.0,
                                handler=lambda rep: q.put(("r", rep.ok.payload.to_bytes())) if rep.ok else None)

            pump(lambda t=t: nbrs[t] <= got.get(t, set()), 60.0, recover, lambda: "in a step")
            finish.append(time.time())
        cpu = time.process_time() - cpu0
        handles.append(session.liveliness().declare_token(f"{root}/alive/done/{i}"))
        pump(lambda: len(seen["done"]) == m, 60.0,  # still answering history queries meanwhile
             what=lambda: f"waiting for the others to finish ({len(seen['done'])} of {m} done)")
        print(json.dumps({"id": i, "ready_wall": ready_wall, "finish": finish, "cpu_s": cpu, "changes": changes,
                          "held": held, "mesh": mesh(), **counts}), flush=True)
    finally:
        session.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_variant(variant: str, rows: int, m: int, a) -> dict:
    port, run = free_port(), f"{variant}-{rows}-{m}-{os.getpid()}"
    base = [sys.executable, os.path.join(HERE, "routing.py"), "--port", str(port), "--run", run, "--m", str(m),
            "--rows", str(rows), "--steps", str(a.steps), "--warmup", str(a.warmup), "--seed", str(a.seed),
            "--variant", variant, "--lookahead", str(a.lookahead)]
    procs: list[subprocess.Popen] = []
    load = os.getloadavg()[0]
    try:
        launch = time.time()
        rt = subprocess.Popen([*base, "--role", "router"], stdout=subprocess.PIPE, text=True, cwd=os.path.dirname(HERE))
        procs.append(rt)
        if rt.stdout.readline().strip() != "ready":
            raise RuntimeError("the router did not start")
        for k in range(m):
            procs.append(subprocess.Popen([*base, "--role", "searcher", "--id", str(k)], stdout=subprocess.PIPE,
                                          text=True, cwd=os.path.dirname(HERE)))
        results = [json.loads((p.communicate(timeout=READY_TIMEOUT_S + 60 * (a.steps + a.warmup))[0].strip()
                                or '{"error": "no output"}').splitlines()[-1]) for p in procs[1:]]
        errors = Counter(r["error"] for r in results if "error" in r)
        if errors:
            raise RuntimeError(f"{sum(errors.values())} of {m} searchers failed: "
                               + "; ".join(f"{n} x {e}" for e, n in errors.most_common(3)))
        out, _ = rt.communicate(timeout=30)
        rtr = json.loads(out.strip().splitlines()[-1])
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    total = a.warmup + a.steps
    walk = positions(rows, m, total, a.seed)
    ends = np.array([r["finish"] for r in results]).max(axis=0)  # step t ends when its last searcher is done
    step_ms = 1e3 * np.diff(ends[a.warmup - 1:])
    per = m * a.steps

    def mean(key: str) -> float:  # per searcher per step
        return sum(r[key] for r in results) / per

    return {
        "variant": variant, "grid": f"{rows}x{rows}", "m": m, "steps": a.steps, "warmup": a.warmup, "seed": a.seed,
        "lookahead": a.lookahead if variant.startswith("tiles") else None,
        "wall_ms_median": float(np.median(step_ms)), "wall_ms_mean": float(step_ms.mean()),
        "received_per_searcher_step": mean("received"), "non_neighbour_per_searcher_step": mean("non_neighbour"),
        "sub_changes_per_searcher_step": mean("changes"), "tiles_held_per_searcher": mean("held"),
        "cpu_ms_per_step": 1e3 * (sum(r["cpu_s"] for r in results) / a.steps + rtr["router_cpu_s"] / total),
        "router_cpu_ms_per_step": 1e3 * rtr["router_cpu_s"] / total,
        "machine_busy_ms_per_step": 1e3 * rtr["machine_busy_s"] / total, "loadavg_1m_before": load,
        "startup_s": max(r["ready_wall"] for r in results) - launch,
        "recovered": sum(r["recovered"] for r in results), "duplicates": sum(r["duplicates"] for r in results),
        "mesh_min": min(r["mesh"] for r in results),
        "neighbours_per_searcher_step": sum(len(n) for k in range(m) for n in neighbours(walk, k)[a.warmup:]) / per,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--role", choices=("main", "router", "searcher"), default="main")
    p.add_argument("--scenarios", nargs="+", default=["128x32", "256x64"], help="ROWSxM")
    p.add_argument("--variants", nargs="+", default=VARIANTS, choices=VARIANTS)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--lookahead", type=int, default=8, help="tiles: steps ahead a searcher declares its tiles")
    p.add_argument("--json", default=os.path.join(HERE, "routing-results.json"))
    for name, kind in (("port", int), ("id", int), ("m", int), ("rows", int), ("run", str), ("variant", str)):
        p.add_argument(f"--{name}", type=kind, default=kind(), help=argparse.SUPPRESS)  # the children's
    a = p.parse_args(argv)
    if a.role != "main":
        try:
            (router if a.role == "router" else searcher)(a)
        except RuntimeError as exc:
            print(json.dumps({"id": a.id, "error": str(exc)}), flush=True)
            return 1
        return 0
    rows_out = []
    for scenario in a.scenarios:  # each variant --repeats times, interleaved; a row holds the medians of its runs
        rows, m = (int(v) for v in scenario.split("x"))
        runs: dict[str, list[dict]] = {v: [] for v in a.variants}
        for _ in range(a.repeats):
            for variant in [v for v in a.variants if not runs[v] or "error" not in runs[v][0]]:
                try:
                    runs[variant].append(run_variant(variant, rows, m, a))
                except (RuntimeError, subprocess.TimeoutExpired, ValueError) as exc:
                    runs[variant].append({"variant": variant, "grid": f"{rows}x{rows}", "m": m, "error": str(exc)[:400]})
                print(json.dumps(runs[variant][-1]), file=sys.stderr, flush=True)
        for rs in runs.values():  # recovered, duplicates: the sums over the runs
            ok = [r for r in rs if "error" not in r] or rs
            rows_out.append({k: float(np.median([r[k] for r in ok])) if isinstance(v, float) else
                             sum(r[k] for r in ok) if k in ("recovered", "duplicates") else v
                             for k, v in ok[0].items()} | {"repeats": len(ok), "runs": rs})
        with open(a.json, "w", encoding="utf-8") as f:
            json.dump(rows_out, f, indent=1)
    print("| grid | m | variant | " + " | ".join(head for head, _, _ in COLUMNS) + " |\n|" + "---|" * (3 + len(COLUMNS)))
    for r in rows_out:
        cells = [r["error"]] if "error" in r else [format(r[key], fmt) for _, key, fmt in COLUMNS]
        print("| " + " | ".join([r["grid"], str(r["m"]), r["variant"], *cells]) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
