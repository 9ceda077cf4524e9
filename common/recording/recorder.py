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
                   role="searcher", role_id=sid, config=config)
    prev, before = model.position, model.last_values   # searcher, before the move of step t
    ...                              # begin_step / propose / commit (t = 0: no move), sense, report
    fresh = model.last_values if model.last_values is not before else None  # None: inertia/explore
    rec.searcher_step(t, searcher_id=sid, position=model.position,
                      values=move_values(prev, fresh, config=config))
    rec = Recorder(files.part_path(run_dir, "target"), recording_id=rid,
                   role="target", config=config)
    rec.target_step(t, position=model.position)       # target, after its move for t
    rec.flush()                      # every role, every step
    rec.close()                      # at the end (also safe after an error)
    files.merge_recordings(parts, run_dir / "recording.rrd", remove_parts=True)
                                     # launcher, after all roles ended (this run's parts only)

Only the ``sim`` and ``server`` roles embed the default blueprint and send
the recording name and config property (one copy per merged recording).
Log from one thread only: ``set_time`` is thread-local in rerun.
"""

from __future__ import annotations

import functools
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from common.model.geometry import feasible_moves
from common.recording.files import ROLES
from common.recording.layout import (
    ARGMAX_COLOR,
    DRAW_ARGMAX,
    DRAW_COVERAGE,
    DRAW_SEARCHER,
    DRAW_TARGET,
    DRAW_TRACK,
    HALO_COLOR,
    TARGET_COLOR,
    TARGET_RADIUS,
    TIMELINE,
    belief_image,
    blueprint,
    cell_xy,
    log_legend,
    marker_scale,
    quantise_belief,
    searcher_color,
    searcher_ring,
)
from common.recording.sdk import rr

APPLICATION_ID = "mts"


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


class Recorder:
    """One process's part of a run's recording, streamed to ``path`` (file sink set before logging).

    ``role`` is ``sim`` (logs every role's part itself), ``server``,
    ``searcher`` or ``target``. Log from one thread; :meth:`flush` at every
    checkpoint; :meth:`close` at the end.
    """

    def __init__(self, path: str | Path, *, recording_id: str, application_id: str = APPLICATION_ID,
                 role: str, role_id: int | None = None, config: dict):
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}; expected one of {ROLES}")
        self.path = Path(path)
        self.role, self.role_id = role, role_id
        self.shape = tuple(int(x) for x in config["grid"])
        self.sensing_radius = int(config["sensing_radius"])
        self.mobility = int(config["searcher_mobility"])
        self.alpha = float(config["alpha"])
        self.u = marker_scale(self.shape)  # marker sizes in cells
        self._last: dict[str, list[float]] = {}  # entity -> last logged cell centre (for track segments)
        self._closed = False
        # what recording costs this process: wall and CPU time of its thread in the step calls and flushes
        self.busy_s = self.busy_cpu_s = 0.0
        self.flushes = 0
        self.stream = rr.RecordingStream(application_id, recording_id=recording_id)
        primary = role in ("sim", "server")
        # the sink before any log call, so nothing is buffered in RAM; no footer, so nothing grows
        # with the run (the merged file gets one from merge_recordings)
        self.stream.save(self.path, default_blueprint=blueprint(config) if primary else None, write_footer=False)
        if primary:
            self.stream.send_recording_name(f"mts seed {config['seed']} grid {self.shape[0]}x{self.shape[1]}")
            self.stream.send_property("config", rr.AnyValues(json=json.dumps(config, sort_keys=True)))
            self.stream.log("metrics/entropy", rr.SeriesLines(names=["entropy (bits)"], colors=[(255, 160, 0)]),
                            static=True)
            self.stream.log("metrics/argmax_is_target",
                            rr.SeriesPoints(names=["argmax = target"], colors=[TARGET_COLOR], markers=["diamond"],
                                            marker_sizes=[4.0]), static=True)
            self.stream.log("metrics/max_cell_entropy",
                            rr.SeriesLines(names=["max cell entropy"], colors=[(0, 200, 255)]), static=True)
            self.stream.log("metrics/alpha", rr.SeriesLines(names=["alpha"], colors=[(150, 150, 150)]), static=True)
            log_legend(self.stream, self.shape, sorted(s["id"] for s in config["searchers"]))
        self._styled: set[str] = set()  # entities whose constant components (their style) were logged, static

    # -- time ---------------------------------------------------------------------------------------

    def _at(self, t: int) -> None:
        self.stream.set_time(TIMELINE, sequence=int(t))

    # -- server -------------------------------------------------------------------------------------

    @_costed
    def server_step(self, record: dict) -> None:
        """The server's view of step ``t`` from its trace step record (docs/contracts.md, "Trace")."""
        self._at(record["t"])
        log = self.stream.log
        for name in ("prior", "posterior"):
            log(f"world/belief/{name}", belief_image(quantise_belief(np.asarray(record[name]))))
        log("metrics/entropy", rr.Scalars(record["entropy"]))
        log("metrics/max_cell_entropy", rr.Scalars(record["max_cell_entropy"]))
        log("metrics/alpha", rr.Scalars(self.alpha))
        argmax = record.get("argmax")
        if argmax is not None:
            # an outline just inside the cell (around it on large grids): it never hides what is in the cell
            self._style("world/belief/argmax",
                        rr.Boxes2D.from_fields(radii=0.04 * self.u, colors=[ARGMAX_COLOR], draw_order=DRAW_ARGMAX))
            log("world/belief/argmax", rr.Boxes2D(centers=[cell_xy(argmax)], half_sizes=[(0.45 * self.u,) * 2]))
            if record.get("target") is not None and list(argmax) == list(record["target"]):
                log("metrics/argmax_is_target", rr.Scalars(record["entropy"]))
        if record["detected"]:
            peak, truth = record["peak"], record.get("target")
            verdict = ("the true target cell is unknown here" if truth is None
                       else "the target cell" if list(peak) == list(truth) else "NOT the target cell")
            log("events/detection", rr.TextLog(
                f"detected at step {record['t']}: cell ({peak[0]}, {peak[1]}), {verdict}",
                level="WARN" if verdict.startswith("NOT") else "INFO",
            ))

    # -- searcher -----------------------------------------------------------------------------------

    @_costed
    def searcher_step(self, t: int, *, searcher_id: int, position: Sequence[int],
                      values: dict | None = None) -> None:
        """Searcher ``searcher_id`` at ``position`` for step ``t``; ``values`` from :func:`move_values`."""
        self._at(t)
        color = searcher_color(searcher_id)
        base = f"world/searchers/{searcher_id}"
        xy = cell_xy(position)
        log = self.stream.log
        u = self.u
        ring = searcher_ring(searcher_id) * u  # a dark halo under the coloured ring: visible on any belief colour
        self._style(base, rr.Points2D.from_fields(radii=0.05 * u, colors=[color], labels=[f"s{searcher_id}"],
                                                  show_labels=False, draw_order=DRAW_SEARCHER),
                    rr.Ellipses2D.from_fields(half_sizes=[(ring, ring)] * 2, line_radii=[0.05 * u, 0.03 * u],
                                              colors=[HALO_COLOR, color], draw_order=DRAW_SEARCHER))
        log(base, rr.Points2D([xy]), rr.Ellipses2D(centers=[xy, xy]))
        self._segment(base, xy, color=color, width=0.06 * u)
        r, c = int(position[0]), int(position[1])
        rs, (rows, cols) = self.sensing_radius, self.shape
        lo = (max(c - rs, 0), max(r - rs, 0))
        hi = (min(c + rs + 1, cols), min(r + rs + 1, rows))
        self._style(f"{base}/coverage",
                    rr.Boxes2D.from_fields(radii=0.03 * u, colors=[(*color, 140)], draw_order=DRAW_COVERAGE))
        log(f"{base}/coverage", rr.Boxes2D(mins=[lo], sizes=[(hi[0] - lo[0], hi[1] - lo[1])]))
        if values:
            m = self.mobility
            square = np.full((2 * m + 1, 2 * m + 1), np.nan, dtype=np.float32)
            for (dr, dc), v in values.items():
                square[dr + m, dc + m] = v
            log(f"searchers/{searcher_id}/values", rr.Tensor(square, dim_names=["dr", "dc"]))
            # the searcher's colour in the lookahead plot too
            self._style(f"searchers/{searcher_id}/value",
                        rr.SeriesLines(colors=[color], names=[f"s{searcher_id} lookahead value"]))
            log(f"searchers/{searcher_id}/value", rr.Scalars(min(values.values())))

    # -- target -------------------------------------------------------------------------------------

    @_costed
    def target_step(self, t: int, *, position: Sequence[int]) -> None:
        """The true target position at step ``t`` (a red disc, drawn over everything)."""
        self._at(t)
        xy = cell_xy(position)
        self._style("world/target", rr.Points2D.from_fields(radii=TARGET_RADIUS * self.u, colors=[TARGET_COLOR],
                                                            labels=["target"], show_labels=False,
                                                            draw_order=DRAW_TARGET))
        self.stream.log("world/target", rr.Points2D([xy]))
        self._segment("world/target", xy, color=TARGET_COLOR, width=0.08 * self.u)

    def _segment(self, base: str, xy: list[float], *, color, width: float) -> None:
        prev = self._last.get(base)
        if prev is not None:
            self._style(f"{base}/track", rr.LineStrips2D.from_fields(radii=width / 2, colors=[(*color, 200)],
                                                                     draw_order=DRAW_TRACK))
            self.stream.log(f"{base}/track", rr.LineStrips2D([[prev, xy]]))
        self._last[base] = xy

    def _style(self, entity: str, *archetypes) -> None:
        """Log an entity's constant components (its style) once, static, so each step logs only what moves."""
        if entity not in self._styled:
            self._styled.add(entity)
            self.stream.log(entity, *archetypes, static=True)

    # -- sim: every role from one step record -----------------------------------------------------

    def sim_step(self, record: dict, *, values: dict[int, dict | None] | None = None) -> None:
        """All roles' parts of one step of ``mts sim`` (one process logs them all)."""
        self.server_step(record)
        for s in record["searchers"]:
            self.searcher_step(record["t"], searcher_id=s["id"], position=s["pos"],
                               values=(values or {}).get(s["id"]))
        self.target_step(record["t"], position=record["target"])

    # -- lifecycle ----------------------------------------------------------------------------------

    @_costed
    def flush(self, *, timeout_s: float = 10.0) -> None:
        """Push everything logged so far to the file (blocking): call at every checkpoint."""
        self.stream.flush(timeout_sec=timeout_s)
        self.flushes += 1

    def cost(self) -> dict:
        """Per flushed step: wall ms (waits for rerun's writer threads included) and CPU ms of this thread."""
        n = max(self.flushes, 1)
        return {"steps": self.flushes, "ms_per_step": 1000.0 * self.busy_s / n,
                "cpu_ms_per_step": 1000.0 * self.busy_cpu_s / n}

    def close(self) -> None:
        """Flush, write the footer and close the file sink (idempotent)."""
        if not self._closed:
            self._closed = True
            self.stream.disconnect()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

