"""What ``mts bench`` prints: the table of the rows, the notes on their ratios, and the JSON and figure files."""

from __future__ import annotations

import os
from pathlib import Path

from common.bench.rows import FLOOR_MODES, RECORDED, ROWS, sim_row_of
from common.contract.rundir import write_json


def _num(r: dict, key: str, fmt: str, scale: float = 1.0) -> str:
    value = r.get(key)
    return "-" if value is None else format(value * scale, fmt)


def table(rows: list[dict]) -> str:
    head = ("row", "mode", "grid", "m", "steps", "ms/step", "x sim", "cpu ms/step", "decide ms/searcher", "msgs/step",
            "kB/step", "recv/searcher", "kB/searcher", "start s", "RSS MB")
    lines = []
    for r in rows:
        if r["name"].startswith("phase1"):
            decide = f"Phase 1 {r['phase1_s']:.2f} s"
        else:
            decide = _num(r, "decision_ms_per_searcher", ".3f")
        lines.append((
            r["name"], r["mode"], "x".join(map(str, r["grid"])), str(r["searchers"]), str(r["steps"]),
            f"{r['ms_per_step']:.2f}" + (f" ({r['ms_per_step_runs'][0]:.2f}-{r['ms_per_step_runs'][-1]:.2f})"
                                         if "ms_per_step_runs" in r else ""),
            _num(r, "overhead_vs_sim", ".2f"), _num(r, "cpu_ms_per_step", ".2f"), decide,
            _num(r, "messages_per_step", ".1f"), _num(r, "bytes_per_step", ".2f", 1e-3),
            _num(r, "received_per_searcher_per_step", ".2f"), _num(r, "kb_received_per_searcher_per_step", ".2f"),
            _num(r, "startup_s", ".1f"), f"{r['peak_rss_mb']:.0f}",
        ))
    widths = [max(len(x) for x in col) for col in zip(head, *lines)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*x) for x in lines])


def _size(row: dict) -> str:
    return f"{row['grid'][0]}x{row['grid'][1]} m={row['searchers']}"


def _over(row: dict, by_name: dict[str, dict], mode: str, key: str) -> float | None:
    """Set ``row[key]`` to its ms per step over that of the row of ``mode`` of its grid and team; the ms per step
    it adds to that row (None, and no ratio, if that row was not measured)."""
    other = by_name.get(sim_row_of(row["name"], mode))
    if other is None:
        return None
    row[key] = row["ms_per_step"] / other["ms_per_step"]
    return row["ms_per_step"] - other["ms_per_step"]


def _hosts_note(row: dict, by_name: dict[str, dict]) -> str:
    """The note of a hosts row: the bytes between hosts, and its ms per step over its one-router run row's."""
    hosts = ", ".join(f"{h} {v / 1e3:.1f}" for h, v in row["between_bytes_per_step"].items())
    text = (f"3 hosts ({_size(row)}): {row['cross_bytes_per_step'] / 1e3:.1f} kB and "
            f"{row['cross_packets_per_step']:.0f} packets a step crossing between hosts (kB a step between two "
            f"hosts: {hosts}; the server is on a)")
    if _over(row, by_name, "run", "overhead_vs_run") is not None:
        text += f"; 3 hosts / one router, ms per step: {row['overhead_vs_run']:.2f}"
    return text


def ratio_notes(by_name: dict[str, dict]) -> list[str]:
    """Set ``overhead_vs_sim`` on every run and floor row whose sim row (:func:`sim_row_of`) was measured,
    ``overhead_vs_floor`` on every run and checked row whose floor row was, and ``overhead_vs_checked`` on every
    run row whose checked row was; the notes that say so."""
    notes = []
    cpus = os.cpu_count() or 1
    for name, row in by_name.items():
        mode = ROWS[name][0]
        sim = by_name.get(sim_row_of(name)) if mode in ("run", "env", *FLOOR_MODES) else None
        if mode == "protocol":
            notes.append(f"policy protocol ({name}): {row['protocol_ms_per_decision']:.4f} ms per decision over the "
                         f"trivial plug-in's own decide ({row['decide_alone_ms']:.4f} ms)")
        if mode == "hosts":
            notes.append(_hosts_note(row, by_name))
        if sim is None:
            continue
        row["overhead_vs_sim"] = ratio = row["ms_per_step"] / sim["ms_per_step"]
        extra = row["ms_per_step"] - sim["ms_per_step"]
        if mode == "run":
            text = (f"mts run / mts sim ({_size(row)}, ms per step): {ratio:.2f}; the run's extra {extra:.2f} ms per "
                    f"step goes to its {row['messages_per_step']:.1f} messages ("
                    f"{row.get('received_per_searcher_per_step', 0.0):.1f} taken in per searcher) and their hand-overs "
                    f"between processes (its decisions: {row['decision_ms_per_searcher']:.3f} ms per searcher, of which "
                    f"{row['decision_cpu_ms_per_searcher']:.3f} ms on a CPU); its processes kept "
                    f"{row['cpu_ms_per_step'] / (row['ms_per_step'] * cpus):.0%} of the {cpus} CPUs busy")
            added = _over(row, by_name, "floor", "overhead_vs_floor")
            if added is not None:
                text += (f"; mts run / protocol floor: {row['overhead_vs_floor']:.2f} (mts run adds {added:.2f} ms per "
                         f"step to the floor: validation, bookkeeping, the real model in processes)")
            added = _over(row, by_name, "checked", "overhead_vs_checked")
            if added is not None:
                text += (f"; mts run / checked floor: {row['overhead_vs_checked']:.2f} (the model in processes and "
                         f"the roles' bookkeeping: {added:.2f} ms per step)")
        elif mode == "env":
            bare = sim["ms_per_step"] - sim["decision_ms_per_step"]
            row["overhead_vs_sim_without_decisions"] = row["ms_per_step"] / bare
            text = (f"env.step / mts sim ({_size(row)}, ms per step): {ratio:.2f} (the sim's steps with the paper's "
                    f"decisions and its trace); over the sim's steps without the decisions ({bare:.2f} ms): "
                    f"{row['overhead_vs_sim_without_decisions']:.2f}")
        elif mode == "checked":
            text = (f"checked floor / mts sim ({_size(row)}): {ratio:.2f} (the floor with every message decoded and "
                    f"validated as the roles do)")
            added = _over(row, by_name, "floor", "overhead_vs_floor")
            if added is not None:
                text += (f"; checked floor / protocol floor: {row['overhead_vs_floor']:.2f} (the protocol's validation "
                         f"costs {added:.2f} ms per step here)")
        else:
            text = (f"protocol floor / mts sim ({_size(row)}): {ratio:.2f}, the lowest mts run's ratio can be on this "
                    f"machine ({row['ms_per_step']:.2f} ms per step for its {row['messages_per_step']:.1f} messages, "
                    f"the run's pattern with the searchers at their start, and the sim's work as busy loops)")
        notes.append(text)
    for name, row in by_name.items():
        plain = by_name.get(name.removesuffix("-rec")) if name in RECORDED else None
        if plain is None:
            continue
        row["overhead_vs_unrecorded"] = ratio = row["ms_per_step"] / plain["ms_per_step"]
        per_searcher = row.get("recorder_ms_per_searcher_step")
        notes.append(
            f"recorded / unrecorded ({ROWS[name][0]}, {_size(row)}, ms per step): {ratio:.2f}; the recorder's own "
            f"{row.get('recorder_ms_per_step', 0.0):.3f} ms per step"
            + ("" if per_searcher is None else f" ({per_searcher:.3f} ms per searcher-step in a searcher's process)")
            + f", {row.get('record_bytes_per_step', 0.0) / 1e3:.2f} kB per step of recording.rrd")
    return notes


def show(rows: list[dict], notes: list[str], *, json_path: str | None, png_path: str | None) -> None:
    """Print the table and the notes; write the rows to ``json_path`` and draw them into ``png_path`` (by default
    the JSON file's name with ``.png``)."""
    print(table(rows))
    for note in notes:
        print(note)
    print(f"({os.cpu_count()} CPUs; ms/step is wall time, cpu ms/step the CPU time of the row's processes, for "
          f"mts run all of them together: in a sim row their gap is contention; recv/searcher and kB/searcher: "
          f"messages and payload kB each searcher process took in per step)")
    if json_path:
        write_json(Path(json_path), rows)
    png = png_path or (str(Path(json_path).with_suffix(".png")) if json_path else None)
    if png:
        from common.bench.plot import plot  # matplotlib: imported only to draw

        print(f"figure: {plot(rows, Path(png))}")
