"""One process's part of a run's recording: the :class:`Recorder`, one call and a flush per step.

How the processes of ``mts run`` use it (each role with ``--record DIR``; see
:func:`common.runtime.role.open_recorder`), one call and a flush per step, on the
main loop thread, never in a zenoh callback::

    rid = rundir.new_recording_id()     # launcher: one id per run, passed to every role in the
                                        # environment variable RECORDING_ID_ENV (or --recording-id);
                                        # roles started by hand default to recording_id_for(run_id)
    rec = Recorder(files.part_path(run_dir, "server"), recording_id=rid,
                   role="server", config=config)
    rec.server_step(record)          # server: the step record it writes to the trace
    rec = Recorder(files.part_path(run_dir, "searcher", sid), recording_id=rid,
                   role="searcher", role_id=sid, config=config,
                   checkpoint_steps=None)  # a member: its journal only, no rerun in its process
    prev, before = model.position, model.last_values   # searcher, before the move of step t
    ...                              # begin_step / propose / commit (t = 0: no move), sense, report
    fresh = model.last_values if model.last_values is not before else None  # None: inertia/explore
    rec.searcher_step(t, searcher_id=sid, position=model.position,
                      values=move_values(prev, fresh, config=config))
    rec = Recorder(files.part_path(run_dir, "target"), recording_id=rid,
                   role="target", config=config, checkpoint_steps=None)
    rec.target_step(t, position=model.position)       # target, after its move for t
    rec.flush()                      # every role, every step
    rec.close()                      # at the end (also safe after an error)
    files.merge_recordings(parts, run_dir / "recording.rrd", remove_parts=True)
                                     # launcher, after all roles ended (this run's parts only; the
                                     # members' journals become their parts here)

Only the ``sim`` and ``server`` roles embed the default blueprint and send
the recording name and config property (one copy per merged recording).
Log from one thread only: ``set_time`` is thread-local in rerun.
"""

from __future__ import annotations

import functools
import json
import math
import mmap
import os
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import msgpack
import numpy as np

from common.model.geometry import feasible_moves
from common.recording.files import JOURNAL_SUFFIX, ROLES
from common.recording.layout import (
    ARGMAX_COLOR,
    ARGMAX_LINE,
    DETECTION_COLOR,
    DRAW_ARGMAX,
    DRAW_COVERAGE,
    DRAW_LABEL,
    DRAW_SEARCHER,
    DRAW_TARGET,
    DRAW_TRACK,
    HALO_COLOR,
    RING_BAND,
    RING_HALO,
    RING_OUTER,
    TARGET_COLOR,
    TARGET_RADIUS,
    TIMELINE,
    belief_style,
    blueprint,
    cell_xy,
    colour_range,
    log_legend,
    marker_scale,
    quantise_belief,
    searcher_color,
    searcher_rings,
)
from common.recording.sdk import rr

APPLICATION_ID = "mts"
# a checkpoint every this many steps: the buffered rows to rerun as columns, the part flushed, the journal emptied
CHECKPOINT_STEPS = 128


def move_values(previous: Sequence[int], values: np.ndarray | None, *, config: dict) -> dict | None:
    """Lookahead values by displacement: ``{(dr, dc): value}`` for the feasible moves from ``previous``.

    ``values`` is :attr:`SearcherModel.last_values`, aligned with
    ``feasible_moves(previous, ...)`` (the fixed move order); None stays None.
    """
    if values is None:
        return None
    moves = feasible_moves(tuple(previous), config["searcher_mobility"], tuple(config["grid"]))
    if len(moves) != len(values):
        raise ValueError(f"{len(values)} values for {len(moves)} feasible moves from {tuple(previous)}")
    return {(m[0] - previous[0], m[1] - previous[1]): float(v) for m, v in zip(moves, values)}



def _costed(method):
    """Charge a :class:`Recorder` method's wall and thread CPU time to the recorder's cost counters."""

    @functools.wraps(method)
    def timed(self, *args, **kwargs):
        wall, cpu = time.perf_counter(), time.thread_time()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.busy_s += time.perf_counter() - wall
            self.busy_cpu_s += time.thread_time() - cpu

    return timed


def log10_entropy(entropy_bits: float) -> float:
    """The plotted entropy: log10 of the entropy in bits, floored at 1e-12 bits."""
    return math.log10(max(float(entropy_bits), 1e-12))


def journal_path(part: str | Path) -> Path:
    """The journal beside a part: the rows of the steps flushed since the part's last checkpoint."""
    part = Path(part)
    return part.with_name(part.name + JOURNAL_SUFFIX)


class Recorder:
    """One process's part of a run's recording, streamed to ``path`` (file sink set before logging).

    ``role`` is ``sim`` (logs every role's part itself), ``server``,
    ``searcher`` or ``target``. Log from one thread; :meth:`flush` at every
    step; :meth:`close` at the end.

    The step calls only append plain rows (entity, step, kind, values) to the step's list. :meth:`flush`
    packs them into one record (msgpack bytes), appends it to the part's journal (:func:`journal_path`;
    from then on the step survives a kill of the process) and keeps it: rows held
    as bytes until the checkpoint cost the garbage collector nothing. Every ``checkpoint_steps``
    flushes (and at :meth:`close`) the kept records go to rerun as one ``send_columns`` per entity,
    which rerun writes to the part in the background (rerun is imported, the stream opened and the
    styles logged at the first checkpoint, or at :meth:`open`); a checkpoint also cuts the journal
    down to what the part may still lack (the records since the previous checkpoint). :meth:`close`
    waits for rerun, then removes the journal.
    A killed process leaves its journal: :func:`common.recording.journal.recover` turns the rows the
    part lacks into rerun data at the merge (each step once). ``checkpoint_steps=None`` (a member of
    ``mts run``): the journal only (through a memory map, :class:`MappedJournal`), never rerun; the step
    calls journal their arguments (:func:`replay` expands them) and :meth:`close` keeps the journal for
    the merge to turn into the part.
    ``skip`` (for that recovery): (entity, step) pairs not to log again, step None for static rows;
    ``statics=False`` leaves out the recording's own static data (properties, legend, layout).
    """

    def __init__(self, path: str | Path, *, recording_id: str, application_id: str = APPLICATION_ID,
                 role: str, role_id: int | None = None, config: dict, checkpoint_steps: int | None = CHECKPOINT_STEPS,
                 journal: bool = True, statics: bool = True, skip: frozenset = frozenset()):
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}; expected one of {ROLES}")
        self.path = Path(path)
        self.role, self.role_id = role, role_id
        self.shape = tuple(int(x) for x in config["grid"])
        self.sensing_radius = int(config["sensing_radius"])
        self.mobility = int(config["searcher_mobility"])
        self.alpha = float(config["alpha"])
        self.u = marker_scale(self.shape)  # marker sizes in cells
        self.ring = searcher_rings(sorted(s["id"] for s in config["searchers"]))
        # None: the journal only (a member of mts run: never rerun in the process; the merge converts it)
        self.checkpoint_steps = None if checkpoint_steps is None else max(int(checkpoint_steps), 1)
        self.skip = skip
        self._last: dict[str, list[float]] = {}  # entity -> last logged cell centre (for track segments)
        self._closed = False
        # what recording costs this process: wall and CPU time of its thread in the step calls and flushes
        self.busy_s = self.busy_cpu_s = 0.0
        self.flushes = self.checkpoints = 0
        self._step_rows: list[list] = []  # rows since the last flush (the next journal record)
        self._since = 0  # flushes since the last checkpoint
        self.stream = None  # rerun's, opened at the first checkpoint (:meth:`open`)
        self.opened: dict | None = None  # when :meth:`open` finished, and its thread's CPU
        self._opening = threading.Lock()
        self._identity = (application_id, recording_id)
        self._primary = role in ("sim", "server") and statics
        self._config = config
        self._styled: set[str] = {e for e, t in skip if t is None}  # entities whose style was logged, static
        self.path.parent.mkdir(parents=True, exist_ok=True)
        open(self.path, "ab").close()  # the part's name is taken from here on (a restart picks the next one)
        self._journal = None
        # the step records (journal bytes) since the last checkpoint: what the next one sends to rerun, and what the
        # part may lack; bytes, so the rows held for up to a checkpoint's steps cost the garbage collector nothing
        self._pending: list[bytes] = []
        if journal:
            self._header = {"recording_id": recording_id, "application_id": application_id, "role": role,
                            "role_id": role_id, "config": config}
            self._header_bytes = _framed([self._header])
            if self.checkpoint_steps is None:  # a member: its whole part, one record a step, through a memory map
                self._journal = MappedJournal(journal_path(self.path))
            else:  # rotated at every checkpoint (_rotate)
                self._journal = open(journal_path(self.path), "wb", buffering=0)  # noqa: SIM115 (closed in close)
            self._journal.write(self._header_bytes)

    def open(self) -> None:
        """rerun's stream to the part, and the recording's static data (idempotent; the first checkpoint
        calls it): rerun is imported and its threads started only here, not when a role starts. It may
        run on another thread (the server's start-up thread does): the stream is set once complete."""
        if self.checkpoint_steps is None:  # journal only: rerun is never opened in this process
            return
        with self._opening:
            if self.stream is None:
                cpu = time.thread_time()
                self.stream = self._open_stream()
                # when and at what CPU of its thread the stream was ready (the role's stats: is it before the steps?)
                self.opened = {"at": round(time.time(), 3), "cpu_s": round(time.thread_time() - cpu, 4)}

    def _open_stream(self):
        config, primary = self._config, self._primary
        stream = rr.RecordingStream(self._identity[0], recording_id=self._identity[1])
        # the sink before any log call, so nothing is buffered in RAM; no footer, so nothing grows
        # with the run (the merged file gets one from merge_recordings)
        stream.save(self.path, default_blueprint=blueprint(config) if primary else None, write_footer=False)
        if primary:
            stream.send_recording_name(f"mts seed {config['seed']} grid {self.shape[0]}x{self.shape[1]}")
            stream.send_property("config", rr.AnyValues(json=json.dumps(config, sort_keys=True)))
            stream.log("metrics/entropy", rr.SeriesLines(names=["entropy (bits)"], colors=[(255, 160, 0)]),
                       static=True)
            stream.log("metrics/log10_entropy", rr.SeriesLines(names=["log10 entropy (bits)"],
                                                               colors=[(255, 160, 0)]), static=True)
            stream.log("metrics/argmax_is_target",
                       rr.SeriesPoints(names=["argmax = target"], colors=[TARGET_COLOR], markers=["diamond"],
                                       marker_sizes=[4.0]), static=True)
            stream.log("metrics/max_cell_entropy",
                       rr.SeriesLines(names=["max cell entropy"], colors=[(0, 200, 255)]), static=True)
            stream.log("metrics/alpha", rr.SeriesLines(names=["alpha"], colors=[(150, 150, 150)]), static=True)
            for name in ("prior", "posterior"):
                stream.log(f"world/belief/{name}", belief_style(), static=True)
            log_legend(stream, self.shape, sorted(s["id"] for s in config["searchers"]))
            # the styles of the entities this process logs, and the column templates, now and not in a step:
            # the server opens its stream on its start-up thread, mts sim before its first step
            for entity in self._entities():
                if entity not in self._styled:
                    self._style(entity, stream)
            import pyarrow.compute  # noqa: F401 (a column's first cast imports it: about 20 ms of CPU, not in a step)

            for kind in _SAMPLES:
                _templates(kind)
            _templates("image", self.shape[1], self.shape[0])
        return stream

    def _entities(self) -> list[str]:
        """The styled entities this role logs rows for (the server's; the sim's: every role's), but for the
        lookahead plots: only a lookahead policy logs those (their styles come at their first checkpoint)."""
        out = ["world/belief/argmax", "world/detection"]
        if self.role == "sim":
            for sid in sorted(self.ring):
                out += [f"world/searchers/{sid}", f"world/searchers/{sid}/track", f"world/searchers/{sid}/coverage"]
            out += ["world/target", "world/target/track"]
        return out

    # -- rows -------------------------------------------------------------------------------------

    def _add(self, entity: str, t: int, kind: str, values: list) -> None:
        if self.skip and (entity, t) in self.skip:
            return
        self._step_rows.append([entity, int(t), kind, values])

    # -- server -------------------------------------------------------------------------------------

    @_costed
    def server_step(self, record: dict) -> None:
        """The server's view of step ``t`` from its trace step record (docs/contracts.md, "Trace")."""
        self._server(record)

    def _server(self, record: dict) -> None:
        t = record["t"]
        rows, cols = self.shape
        levels = quantise_belief(np.array((record["prior"], record["posterior"]), dtype=np.float64))
        span = colour_range(levels)  # both heatmaps and the colour bar colour this step's levels alike
        for name, level in zip(("prior", "posterior"), levels):
            self._add(f"world/belief/{name}", t, "image", [level.tobytes(), cols, rows, span])
        self._add("world/legend/scale", t, "range", span)
        self._add("metrics/entropy", t, "scalar", [float(record["entropy"])])
        log_entropy = log10_entropy(record["entropy"])
        self._add("metrics/log10_entropy", t, "scalar", [log_entropy])
        self._add("metrics/max_cell_entropy", t, "scalar", [float(record["max_cell_entropy"])])
        self._add("metrics/alpha", t, "scalar", [self.alpha])
        argmax = record.get("argmax")
        if argmax is not None:
            # a one-cell outline just inside the cell, whatever the grid: it never hides what is in the cell
            half = max(0.5 - ARGMAX_LINE * self.u, 0.25)  # its line's outer edge on the cell's border
            self._add("world/belief/argmax", t, "box", [*cell_xy(argmax), half, half])
            if record.get("target") is not None and list(argmax) == list(record["target"]):
                self._add("metrics/argmax_is_target", t, "scalar", [log_entropy])
        if record["detected"]:
            peak, truth = record["peak"], record.get("target")
            verdict = ("the true target cell is unknown here" if truth is None
                       else "the target cell" if list(peak) == list(truth) else "NOT the target cell")
            text = f"detected at step {t}: cell ({peak[0]}, {peak[1]}), {verdict}"
            self._add("events/detection", t, "text", [text, "WARN" if verdict.startswith("NOT") else "INFO"])
            # and in the main view: the detected cell, named, from its step on
            self._add("world/detection", t, "label",
                      [cell_xy(peak), f"DETECTED t={t}" + ("" if verdict == "the target cell" else " (wrong cell)"
                                                          if verdict.startswith("NOT") else "")])

    # -- searcher -----------------------------------------------------------------------------------

    @_costed
    def searcher_step(self, t: int, *, searcher_id: int, position: Sequence[int],
                      values: dict | None = None) -> None:
        """Searcher ``searcher_id`` at ``position`` for step ``t``; ``values`` from :func:`move_values`."""
        if self.checkpoint_steps is None:  # journal only: the call is the row (:func:`replay` expands it at the merge)
            self._step_rows.append(["", "searcher", int(t), int(searcher_id), [int(position[0]), int(position[1])],
                                    [[*move, v] for move, v in values.items()] if values else None])
            return
        self._searcher(t, searcher_id, position, values)

    def _searcher(self, t: int, searcher_id: int, position: Sequence[int], values: dict | None) -> None:
        base = f"world/searchers/{searcher_id}"
        xy = cell_xy(position)
        self._add(base, t, "agent", xy)
        self._segment(base, t, xy)
        r, c = int(position[0]), int(position[1])
        rs, (rows, cols) = self.sensing_radius, self.shape
        lo = (max(c - rs, 0), max(r - rs, 0))
        hi = (min(c + rs + 1, cols), min(r + rs + 1, rows))
        self._add(f"{base}/coverage", t, "box",
                  [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2])
        if values:
            m = self.mobility
            square = np.full((2 * m + 1, 2 * m + 1), np.nan, dtype=np.float32)
            for (dr, dc), v in values.items():
                square[dr + m, dc + m] = v
            self._add(f"searchers/{searcher_id}/values", t, "tensor", [square.tobytes(), 2 * m + 1])
            self._add(f"searchers/{searcher_id}/value", t, "scalar", [min(values.values())])

    # -- target -------------------------------------------------------------------------------------

    @_costed
    def target_step(self, t: int, *, position: Sequence[int]) -> None:
        """The true target position at step ``t`` (a red disc, drawn over everything)."""
        if self.checkpoint_steps is None:  # journal only, as in searcher_step
            self._step_rows.append(["", "target", int(t), [int(position[0]), int(position[1])]])
            return
        self._target(t, position)

    def _target(self, t: int, position: Sequence[int]) -> None:
        xy = cell_xy(position)
        self._add("world/target", t, "point", xy)
        self._segment("world/target", t, xy)

    def _segment(self, base: str, t: int, xy: list[float]) -> None:
        prev = self._last.get(base)
        if prev is not None:
            self._add(f"{base}/track", t, "segment", [*prev, *xy])
        self._last[base] = xy

    def _style(self, entity: str, stream=None) -> None:
        """Log an entity's constant components (its style, :meth:`_style_of`) once, static, before its first row."""
        self._styled.add(entity)
        archetypes = self._style_of(entity)
        if archetypes:
            (stream or self.stream).log(entity, *archetypes, static=True)

    def _style_of(self, entity: str) -> tuple:
        """An entity's style from its path and the config alone, so that a recovery (which has only the rows)
        logs the very same: colours, radii, draw orders."""
        u, parts = self.u, entity.split("/")
        if entity == "world/belief/argmax":
            return (rr.Boxes2D.from_fields(radii=ARGMAX_LINE * u, colors=[ARGMAX_COLOR], draw_order=DRAW_ARGMAX),)
        if entity == "world/detection":
            return (rr.Points2D.from_fields(radii=0.001 * u, colors=[DETECTION_COLOR], show_labels=True,
                                            draw_order=DRAW_LABEL),)
        if entity == "world/target":
            return (rr.Points2D.from_fields(radii=TARGET_RADIUS * u, colors=[TARGET_COLOR], labels=["target"],
                                            show_labels=False, draw_order=DRAW_TARGET),)
        if entity == "world/target/track":
            return (rr.LineStrips2D.from_fields(radii=0.04 * u, colors=[(*TARGET_COLOR, 200)], draw_order=DRAW_TRACK),)
        if parts[:2] == ["world", "searchers"] or parts[0] == "searchers":
            sid = int(parts[2] if parts[0] == "world" else parts[1])
            color = searcher_color(sid)
            if entity == f"world/searchers/{sid}":
                radius, band, halo = self.ring.get(sid, (RING_OUTER, RING_BAND, RING_HALO))
                ring = radius * u  # a dark halo under the coloured ring: visible on any belief colour
                return (rr.Points2D.from_fields(radii=0.05 * u, colors=[color], labels=[f"s{sid}"], show_labels=False,
                                                draw_order=DRAW_SEARCHER),
                        rr.Ellipses2D.from_fields(half_sizes=[(ring, ring)] * 2, line_radii=[halo * u, band * u],
                                                  colors=[HALO_COLOR, color], draw_order=DRAW_SEARCHER))
            if parts[-1] == "track":
                return (rr.LineStrips2D.from_fields(radii=0.03 * u, colors=[(*color, 200)], draw_order=DRAW_TRACK),)
            if parts[-1] == "coverage":
                return (rr.Boxes2D.from_fields(radii=0.03 * u, colors=[(*color, 140)], draw_order=DRAW_COVERAGE),)
            if entity == f"searchers/{sid}/value":  # the searcher's colour in the lookahead plot too
                return (rr.SeriesLines(colors=[color], names=[f"s{sid} lookahead value"]),)
        return ()

    # -- sim: every role from one step record -----------------------------------------------------

    @_costed
    def sim_step(self, record: dict, *, values: dict[int, dict | None] | None = None) -> None:
        """All roles' parts of one step of ``mts sim`` (one process logs them all; its cost counted once)."""
        self._server(record)
        values = values or {}
        for s in record["searchers"]:
            self._searcher(record["t"], s["id"], s["pos"], values.get(s["id"]))
        self._target(record["t"], record["target"])

    # -- lifecycle ----------------------------------------------------------------------------------

    @_costed
    def flush(self) -> None:
        """The end of a step: its rows to the journal (one ``write``, or for a member one copy into its mapped
        file: on disk from here on, whatever kills the process), and every ``checkpoint_steps`` steps a
        checkpoint (:meth:`checkpoint`)."""
        if self._step_rows and (self._journal is not None or self.checkpoint_steps is not None):
            record = _framed(self._step_rows)
            if self._journal is not None:
                self._journal.write(record)
            if self.checkpoint_steps is not None:
                self._pending.append(record)
        self._step_rows = []
        self.flushes += 1
        self._since += 1
        if self.checkpoint_steps is not None and self._since >= self.checkpoint_steps:
            self.checkpoint()

    def checkpoint(self) -> None:
        """The rows since the last checkpoint to rerun, one ``send_columns`` per entity (each entity's style
        first, once). It does not wait for rerun to write them; it waits for the previous checkpoint's
        (long written by then), and then the journal keeps only what the part may still lack: its header
        and the records since the previous checkpoint (a new file, renamed over the old one)."""
        if self.stream is None:
            self.open()
        elif self._journal is not None:
            self.stream.flush()  # the previous checkpoint's columns are in the part now
            self._rotate()
        by_entity: dict[str, list[list]] = {}
        for record in self._pending:
            for row in msgpack.unpackb(memoryview(record)[4:], raw=False, use_list=False):
                by_entity.setdefault(row[0], []).append(row)
        self._pending = []
        for entity, rows in by_entity.items():
            if entity not in self._styled:
                self._style(entity)
            self.stream.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE, sequence=[r[1] for r in rows])],
                                     columns=fast_columns(rows[0][2], [r[3] for r in rows]))
        self._since = 0
        self.checkpoints += 1

    def _rotate(self) -> None:
        """The journal from here on: its header and :attr:`_pending` (the rows not sent to rerun yet), written
        beside it and renamed over it, so that at every moment one whole journal is there."""
        path = journal_path(self.path)
        fresh = path.with_name(path.name + ".new")
        with open(fresh, "wb", buffering=0) as handle:
            handle.write(self._header_bytes + b"".join(self._pending))
        self._journal.close()
        os.replace(fresh, path)
        self._journal = open(path, "ab", buffering=0)  # noqa: SIM115 (closed in close)

    def cost(self) -> dict:
        """Per flushed step: wall ms (waits for rerun's writer threads included) and CPU ms of this thread."""
        n = max(self.flushes, 1)
        return {"steps": self.flushes, "ms_per_step": 1000.0 * self.busy_s / n,
                "cpu_ms_per_step": 1000.0 * self.busy_cpu_s / n, "checkpoints": self.checkpoints,
                "opened": self.opened}

    def close(self) -> None:
        """The last checkpoint, the file sink closed (waiting for rerun to write it all), and only then the
        journal removed (idempotent). Journal only (``checkpoint_steps=None``): the journal closed and
        kept, for the merge to convert."""
        if self._closed:
            return
        self._closed = True
        if self.checkpoint_steps is None and self._journal is not None:
            if self._step_rows:
                self.flush()
            self._journal.close()
            return
        written = False
        try:
            if self._step_rows:
                self.flush()
            wall, cpu = time.perf_counter(), time.thread_time()
            self.checkpoint()
            self.stream.disconnect()
            written = True
            self.busy_s += time.perf_counter() - wall
            self.busy_cpu_s += time.thread_time() - cpu
        finally:
            if not written and self.stream is not None:
                self.stream.disconnect()
            if self._journal is not None:
                self._journal.close()
                if written:  # else the merge recovers the steps from it
                    journal_path(self.path).unlink(missing_ok=True)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def replay(rec: Recorder, row: list) -> None:
    """One journal row into ``rec``: a row as buffered (entity, step, kind, values), or a member's step call
    (entity ``""``: ``searcher_step``'s or ``target_step``'s arguments), expanded into its rows."""
    if row[0] != "":
        rec._add(*row)
    elif row[1] == "searcher":
        _, _, t, sid, position, values = row
        rec._searcher(t, sid, position, None if values is None else {(dr, dc): v for dr, dc, v in values})
    elif row[1] == "target":
        rec._target(row[2], row[3])
    else:
        raise ValueError(f"unknown journal call {row[1]!r}")


class MappedJournal:
    """A member's journal written through a shared memory map of its file: a step's record is a copy into the
    file's pages, not a ``write`` call. At 128x128, m = 32, the members' 33 ``write`` calls a step cost about 5 ms
    of CPU on this project's machines (each one updates its file's times; docs/performance.md, "Recording").

    The map is the file's page cache, so what is copied in survives a kill of the process, as a ``write`` does.
    The file grows in chunks of zeros; :func:`common.recording.journal.records` stops at a length of 0. A record's
    bytes go in before its 4-byte length, so a kill between the two leaves no half record. :meth:`close` cuts the
    file down to its records.
    """

    CHUNK_BYTES = 1 << 16

    def __init__(self, path: str | Path):
        self._fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        self._map: mmap.mmap | None = None
        self._size = self._used = 0
        self._grow(self.CHUNK_BYTES)

    def _grow(self, need: int) -> None:
        size = max(2 * self._size, self.CHUNK_BYTES)
        while size < need:
            size *= 2
        if self._map is not None:
            self._map.close()
        os.ftruncate(self._fd, size)
        self._map, self._size = mmap.mmap(self._fd, size), size

    def write(self, record: bytes) -> None:
        end = self._used + len(record)
        if end > self._size:
            self._grow(end)
        self._map[self._used + 4:end] = record[4:]
        self._map[self._used:self._used + 4] = record[:4]
        self._used = end

    def close(self) -> None:
        if self._map is None:
            return
        self._map.close()
        self._map = None
        os.ftruncate(self._fd, self._used)
        os.close(self._fd)


def _framed(record) -> bytes:
    """One journal record: its msgpack bytes after their length (4 bytes, little-endian)."""
    data = msgpack.packb(record, use_bin_type=True)
    return len(data).to_bytes(4, "little") + data


def columns(kind: str, values: list[list]) -> list:
    """The rerun columns of one entity's rows of ``kind`` (the values :class:`Recorder` buffers)."""
    n = len(values)
    if kind == "image":  # levels, width, height, colour range
        return rr.DepthImage.columns(buffer=[v[0] for v in values], format=[_image_format(values[0][1], values[0][2])] * n,
            depth_range=np.array([v[3] for v in values], dtype=np.float64))
    if kind == "range":  # the colour bar's range
        return rr.DepthImage.columns(depth_range=np.array(values, dtype=np.float64))
    if kind == "scalar":
        return rr.Scalars.columns(scalars=np.array([v[0] for v in values], dtype=np.float64))
    if kind == "box":  # centre x, y, half width, height (coverage, argmax)
        a = np.array(values, dtype=np.float32)
        return rr.Boxes2D.columns(centers=a[:, :2], half_sizes=a[:, 2:])
    if kind == "agent":  # a searcher's dot and its two rings (halo, colour)
        xy = np.array(values, dtype=np.float32)
        return [*rr.Points2D.columns(positions=xy),
                *rr.Ellipses2D.columns(centers=np.repeat(xy, 2, axis=0)).partition([2] * n)]
    if kind == "point":
        return rr.Points2D.columns(positions=np.array(values, dtype=np.float32))
    if kind == "label":  # a named point
        return rr.Points2D.columns(positions=np.array([v[0] for v in values], dtype=np.float32),
                                   labels=[v[1] for v in values])
    if kind == "segment":  # from x0, y0 to x1, y1
        return rr.LineStrips2D.columns(strips=np.array(values, dtype=np.float32).reshape(n, 2, 2))
    if kind == "tensor":  # float32 square, its side
        return [_tensor_column([v[0] for v in values], int(values[0][1]))]
    if kind == "text":
        return rr.TextLog.columns(text=[v[0] for v in values], level=[v[1] for v in values])
    raise ValueError(f"unknown row kind {kind!r}")


def fast_columns(kind: str, values: list[list]) -> list:
    """:func:`columns`, with each component's Arrow array built from numpy in one go (tested equal): rerun's
    own ``.columns()`` convert value by value in Python, about 0.7 ms an entity and checkpoint at E1
    (docs/performance.md, "Recording")."""
    import pyarrow as pa

    n = len(values)
    if kind == "tensor":
        return columns(kind, values)
    key = (kind, values[0][1], values[0][2]) if kind == "image" else (kind,)
    template = _templates(*key)

    def pairs(a, i: int = 0) -> pa.Array:  # (k, 2) numbers -> the fixed-size lists of template component i
        kind = template[i][1].type
        return pa.FixedSizeListArray.from_arrays(pa.array(np.asarray(a).reshape(-1)), type=kind)

    if kind == "scalar":
        arrays = [pa.array(np.fromiter((v[0] for v in values), np.float64, n))]
    elif kind == "range":
        arrays = [pairs(np.array(values, dtype=np.float64))]
    elif kind == "image":
        levels = pa.array(np.frombuffer(b"".join(v[0] for v in values), dtype=np.uint8))
        sizes = np.fromiter((len(v[0]) for v in values), np.int32, n)
        offsets = pa.array(np.concatenate(([0], np.cumsum(sizes, dtype=np.int32))).astype(np.int32))
        fmt = template[1][1]
        arrays = [pa.ListArray.from_arrays(offsets, levels), fmt.take(pa.array(np.zeros(n, np.int32))),
                  pairs(np.array([v[3] for v in values], dtype=np.float64), 2)]
    elif kind == "box":  # the template's order: half sizes, centres
        a = np.array(values, dtype=np.float32)
        arrays = [pairs(a[:, 2:]), pairs(a[:, :2], 1)]
    elif kind == "agent":
        xy = np.array(values, dtype=np.float32)
        arrays = [pairs(xy), pairs(np.repeat(xy, 2, axis=0), 1)]
    elif kind == "point":
        arrays = [pairs(np.array(values, dtype=np.float32))]
    elif kind == "label":
        arrays = [pairs(np.array([v[0] for v in values], dtype=np.float32)), pa.array([v[1] for v in values], pa.utf8())]
    elif kind == "segment":
        kind = template[0][1].type.value_type
        points = pa.FixedSizeListArray.from_arrays(pa.array(np.array(values, dtype=np.float32).reshape(-1)), type=kind)
        arrays = [pa.ListArray.from_arrays(pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32)), points)]
    elif kind == "text":
        arrays = [pa.array([v[0] for v in values], pa.utf8()), pa.array([v[1] for v in values], pa.utf8())]
    else:
        raise ValueError(f"unknown row kind {kind!r}")
    out = []
    for (descriptor, sample, per_row), array in zip(template, arrays):
        if array.type != sample.type:
            array = array.cast(sample.type)
        out.append(rr.ComponentColumn(descriptor, _Arrow(array, descriptor),
                                      offsets=np.arange(0, per_row * n + 1, per_row, dtype=np.int32)))
    return out


_SAMPLES = {"range": [0.0, 255.0], "scalar": [1.0], "box": [1.0, 2.0, 0.5, 0.5], "agent": [1.5, 2.5],
            "point": [1.5, 2.5], "label": [[1.5, 2.5], "x"], "segment": [0.0, 0.0, 1.0, 1.0], "text": ["x", "INFO"]}


@functools.cache
def _templates(kind: str, width: int = 0, height: int = 0) -> list:
    """Per component of ``kind`` (rerun's order): its descriptor, its values' Arrow array for one row (by
    rerun's own :func:`columns`) and its instances per row."""
    sample = [bytes(width * height), width, height, [0.0, 255.0]] if kind == "image" else _SAMPLES[kind]
    out = []
    for column in columns(kind, [sample]):
        out.append((column.descriptor, column.component_batch.as_arrow_array(), int(column._offsets[1])))
    return out


class _Arrow:
    """A component batch that is an Arrow array already (what :class:`rr.ComponentColumn` needs of one)."""

    def __init__(self, array, descriptor):
        self.array, self.descriptor = array, descriptor

    def as_arrow_array(self):
        return self.array

    def component_descriptor(self):
        return self.descriptor


@functools.cache
def _image_format(width: int, height: int):
    return rr.components.ImageFormat(width=width, height=height, channel_datatype="U8")


@functools.cache
def _tensor_template(side: int):
    """The ``Tensor:data`` column of one float32 square: its Arrow type and its component descriptor."""
    (column,) = rr.Tensor.columns(data=np.zeros((side, side), dtype=np.float32))
    return column.component_batch.as_arrow_array().type, column.descriptor


@functools.lru_cache(maxsize=64)
def _tensor_labels(side: int, n: int):
    """The ``shape`` and ``names`` children of ``n`` squares' ``Tensor:data`` (the same every checkpoint)."""
    import pyarrow as pa

    kind, _ = _tensor_template(side)
    return (pa.array([[side, side]] * n, type=kind.field("shape").type),
            pa.array([["dr", "dc"]] * n, type=kind.field("names").type))


def _tensor_column(squares: list[bytes], side: int):
    """``Tensor:data`` with one (side x side) float32 square a row, built as Arrow in one go: rerun 0.41
    builds no column of several tensors (``TensorDataBatch``: "Tensors do not support batches"), and a
    ``log`` call per tensor costs about 0.5 ms."""
    import pyarrow as pa

    n, cells = len(squares), side * side
    kind, descriptor = _tensor_template(side)
    shape, names = _tensor_labels(side, n)
    union = kind.field("buffer").type
    f32 = union.type_codes[[f.name for f in union].index("F32")]
    values = pa.array(np.frombuffer(b"".join(squares), dtype=np.float32))
    children = [pa.ListArray.from_arrays(pa.array(np.arange(0, n * cells + 1, cells, dtype=np.int32)), values).cast(f.type)
                if f.name == "F32" else pa.array([], type=f.type) for f in union]
    buffer = pa.Array.from_buffers(union, n, [None, pa.py_buffer(np.full(n, f32, np.int8).tobytes()),
                                              pa.py_buffer(np.arange(n, dtype=np.int32).tobytes())], children=children)
    data = pa.StructArray.from_arrays([shape, names, buffer], fields=list(kind))
    return rr.ComponentColumn(descriptor, _Arrow(data, descriptor))


def recorded_steps(sim, rec: Recorder):
    """``sim.records()`` of a :class:`common.model.sim.Simulation`, each step logged to ``rec`` and flushed
    before it is yielded (``mts sim`` and its bench rows)."""
    # lookahead values are fresh for a step only if propose() computed a new array in its move
    seen = {sid: s.last_values for sid, s in sim.searchers.items()}
    prev = {sid: s.position for sid, s in sim.searchers.items()}
    for step in sim.records():
        if step["type"] == "step":
            values = {}
            for sid, s in sim.searchers.items():
                fresh = s.last_values is not None and s.last_values is not seen[sid]
                values[sid] = move_values(prev[sid], s.last_values, config=sim.config) if fresh else None
                seen[sid], prev[sid] = s.last_values, s.position
            rec.sim_step(step, values=values)
            rec.flush()
        yield step
