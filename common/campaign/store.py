"""A campaign's output folder: ``results.csv``, ``curves.jsonl``, ``configs.json`` and the kept traces.

Only the main process writes here (workers compute and return). A finished run is a
line of ``results.csv`` (written last, after its curve line and its trace),
so a rerun into the same folder skips it; a run cut short is redone, and a
line cut short by a crash is dropped when the folder is reopened. The folder refuses
runs of another config or another campaign seed (:func:`register`).

Output folder: ``results.csv`` (one row per run, :data:`CSV_COLUMNS`),
``curves.jsonl`` (per run: total posterior entropy, max cell entropy and
argmax == target per step, the steps per predicted strategy, the readings' scores),
``configs.json`` (the resolved configs per scenario), ``traces/<E>/<scenario>/run-NNNN/trace.jsonl``
for runs that keep their trace (E1, or all with ``--traces``), ``figures/*.png`` and ``report.md``
(:mod:`common.campaign.report`).
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from pathlib import Path

from common.campaign.experiment import Experiment
from common.contract.rundir import write_json
from common.errors import RunError
from common.model.target_learning import training_hash

CSV_COLUMNS = (
    "experiment", "scenario", "run", "searcher_policy", "target_policy", "pd", "pf", "m", "seed",
    "detected_at", "correct", "final_entropy", "steps", "wall_s", "cpu_s",
    "max_steps", "rho", "mean_cells", "mean_lambda", "training_hash", "monte_carlo",
)


def _drop_partial_line(path: Path) -> None:
    """Cut a file back to its last complete line (a crash may leave half a line)."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as handle:
            handle.truncate(data.rfind(b"\n") + 1)


def _parse_row(raw: dict) -> dict:
    def opt(text, kind):
        return None if text == "" else kind(text)

    return {
        "experiment": raw["experiment"], "scenario": raw["scenario"], "run": int(raw["run"]),
        "searcher_policy": raw["searcher_policy"], "target_policy": raw["target_policy"],
        "pd": opt(raw["pd"], float), "pf": opt(raw["pf"], float), "m": int(raw["m"]), "seed": int(raw["seed"]),
        "detected_at": opt(raw["detected_at"], int),
        "correct": None if raw["correct"] == "" else raw["correct"] == "true",
        "final_entropy": float(raw["final_entropy"]), "steps": int(raw["steps"]), "wall_s": float(raw["wall_s"]),
        "cpu_s": float(raw["cpu_s"]), "max_steps": int(raw["max_steps"]), "rho": float(raw["rho"]),
        "mean_cells": float(raw["mean_cells"]),
        "mean_lambda": float(raw["mean_lambda"]), "training_hash": raw["training_hash"],
        "monte_carlo": raw["monte_carlo"] == "true",
    }


def _format_row(row: dict) -> str:
    def cell(value):
        if value is None:
            return ""
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, float):
            return repr(value)
        return str(value)

    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow([cell(row[c]) for c in CSV_COLUMNS])
    return buffer.getvalue()


class Store:
    """``results.csv``, ``curves.jsonl``, ``configs.json`` and traces of one campaign folder."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.results = self.out / "results.csv"
        self.curves_path = self.out / "curves.jsonl"
        self.configs_path = self.out / "configs.json"
        self._lock = open(self.out / ".campaign.lock", "w")  # noqa: SIM115 - held (locked) for the life of the store
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            raise RunError(f"another mts campaign is writing {self.out}; wait for it or use another --out") from None
        for path in (self.results, self.curves_path):
            _drop_partial_line(path)
        header = ",".join(CSV_COLUMNS) + "\n"
        if not self.results.exists() or self.results.stat().st_size == 0:
            self.results.write_text(header, encoding="utf-8")
        else:
            with open(self.results, encoding="utf-8") as handle:
                first = handle.readline()
            if first != header:
                raise RunError(f"{self.results} has other columns than this version writes; use a new --out folder")

    def close(self) -> None:
        self._lock.close()  # releases the lock

    def rows(self) -> dict[tuple[str, str, int], dict]:
        with open(self.results, encoding="utf-8", newline="") as handle:
            return {(r["experiment"], r["scenario"], r["run"]): r
                    for r in (_parse_row(raw) for raw in csv.DictReader(handle))}

    def curves(self) -> dict[tuple[str, str, int], dict]:
        out = {}
        if self.curves_path.exists():
            with open(self.curves_path, encoding="utf-8") as handle:
                for line in handle:
                    c = json.loads(line)
                    out[(c["experiment"], c["scenario"], c["run"])] = c  # the last line of a redone run wins
        return out

    def trace_dir(self, experiment: str, scenario: str, run: int) -> Path:
        return self.out / "traces" / experiment / scenario / f"run-{run:04d}"

    def record(self, result: dict) -> None:
        """Write one finished run: its trace (if kept), its curve line, and last its CSV row."""
        row = result["row"]
        if result["trace"] is not None:
            folder = self.trace_dir(row["experiment"], row["scenario"], row["run"])
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / "trace.jsonl.tmp"
            tmp.write_text("\n".join(result["trace"]) + "\n", encoding="utf-8")
            os.replace(tmp, folder / "trace.jsonl")
            write_json(folder / "summary.json", result["summary"])
        with open(self.curves_path, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(result["curve"], separators=(",", ":")) + "\n")
        with open(self.results, "a", encoding="utf-8") as handle:
            handle.write(_format_row(row))

    def load_configs(self) -> dict:
        if self.configs_path.exists():
            return json.loads(self.configs_path.read_text(encoding="utf-8"))
        return {"experiments": {}}

    def save_configs(self, data: dict) -> None:
        write_json(self.configs_path, data)


def _stored_config(config: dict) -> dict:
    return {k: v for k, v in config.items() if k != "seed"}


def _first_difference(a: dict, b: dict, prefix: str = "") -> str:
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            if isinstance(a.get(key), dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}: {a.get(key)!r} there, {b.get(key)!r} now"
    return ""


def register(store: Store, experiments: list[Experiment], *, runs: dict[tuple[str, str], int], campaign_seed: int,
             keep_traces: bool) -> dict:
    """Check the folder's stored configs agree with these (resume safety) and record them."""
    data = store.load_configs()
    if data.get("campaign_seed", campaign_seed) != campaign_seed:
        raise RunError(f"{store.out} was run with --seed {data['campaign_seed']}, not {campaign_seed}; use a new --out")
    data["campaign_seed"] = campaign_seed
    data["seed_rule"] = ("run k of every scenario of experiment E: first 4 bytes (little endian) of "
                         "sha256('mts-campaign:<campaign seed>:<E>:<k>')")
    for exp in experiments:
        old = data["experiments"].get(exp.id, {}).get("scenarios", {})
        for sc in exp.scenarios:
            if sc.name in old and old[sc.name]["config"] != _stored_config(sc.config):
                diff = _first_difference(old[sc.name]["config"], _stored_config(sc.config))
                raise RunError(f"{store.out} holds {exp.id}/{sc.name} runs of another config ({diff}); "
                               "use a new --out folder")
        data["experiments"][exp.id] = {
            "title": exp.title, "claim": exp.claim, "runs": max(runs[exp.id, sc.name] for sc in exp.scenarios),
            "traces": exp.traces or keep_traces, "heatmap_steps": list(exp.heatmap_steps),
            "readings": [list(r) for r in exp.readings],
            "scenarios": {sc.name: {"label": sc.label, "runs": runs[exp.id, sc.name],
                                    "training_hash": training_hash(sc.config),
                                    "config": _stored_config(sc.config)} for sc in exp.scenarios},
        }
    store.save_configs(data)
    return data
