"""Rerun recordings of a run (docs/recording.md, "Recording"): an edge module, the only one that imports rerun.

It may import :mod:`common.errors`, :mod:`common.model` and :mod:`common.contract`; never zenoh
(:mod:`common.net` is the other edge, at the same layer).

Each process of a run owns one :class:`Recorder`, which streams what that
process knows into its own ``.rrd`` file (no whole-run buffer: memory stays
bounded), under the run's shared recording id, so that the viewer, or
:func:`merge_recordings`, makes all parts one recording.

Entity paths, all on the sequence timeline ``step`` (``world/legend/*`` static):

| path | logged by | archetype |
|---|---|---|
| ``world/belief/prior``, ``world/belief/posterior`` | server | uint8 ``DepthImage``, log levels (:func:`quantise_belief`) |
| ``world/belief/argmax`` | server | ``Boxes2D``: the posterior's argmax cell, outlined just inside |
| ``world/legend/card`` | sim, server | static ``LineStrips2D``: the legend's light card, right of the grid |
| ``world/legend/scale`` | sim, server | static ``DepthImage`` of all levels and a ``Transform3D``: the colour bar |
| ``world/legend/ticks`` | sim, server | static ``LineStrips2D``: the colour bar's ticks |
| ``world/legend/key`` | sim, server | static ``Ellipses2D``, ``Points2D``, ``Boxes2D``: one of each marker |
| ``world/legend/labels`` | sim, server | static ``Points2D`` with black labels: tick values, marker names |
| ``metrics/entropy``, ``metrics/max_cell_entropy``, ``metrics/alpha`` | server | ``Scalars`` |
| ``metrics/argmax_is_target`` | server | ``Scalars`` = the entropy where argmax == truth (markers on the curve) |
| ``events/detection`` | server | ``TextLog`` at the detection step |
| ``world/searchers/<id>`` | searcher | ``Points2D`` (a dot, the id as hidden label) and ``Ellipses2D`` (ring and halo) |
| ``world/searchers/<id>/track`` | searcher | ``LineStrips2D``: the segment from the previous cell, one per step |
| ``world/searchers/<id>/coverage`` | searcher | ``Boxes2D``: the sensed square, clipped to the grid |
| ``searchers/<id>/values`` | searcher | ``Tensor`` (2 r_ms + 1)^2 lookahead values by (dr, dc), NaN = infeasible |
| ``searchers/<id>/value`` | searcher | ``Scalars``: the smallest lookahead value (the move, unless inertia/exploration) |
| ``world/target``, ``world/target/track`` | target | ``Points2D`` (red, on top of all), ``LineStrips2D`` segments |

Cell (r, c) is drawn at x = c + 0.5, y = r + 0.5, the centre of pixel (r, c) of
the belief images. Tracks are logged as one segment per step (constant size
per step, so files grow linearly); the default blueprint gives the track
entities the visible time range "the last TRACK_STEPS steps up to the cursor",
so the viewer draws the recent track while the belief shows the current step.
Belief levels are round(255 (log10 b + 4) / 4) for b clipped to [1e-4, 1]: a 0.01
and a 0.1 belief are 64 levels apart (a linear scale put both at its dark end).
Each searcher has one colour (:data:`SEARCHER_COLORS`, by id) in every view, the
static ``SeriesLines`` of its lookahead values included; its ring's radius
depends on its id, so co-located searchers are concentric rings. Draw
orders (``DRAW_*``) put the target above the searchers' rings, the rings above the
argmax outline, and that above tracks and coverage: nothing hides the target, and
the argmax never hides the cell it marks. The legend's text is black on its own
light card because the viewer draws label text in the label's colour on a
translucent box of the theme's colour (light or dark), so no text colour reads on
the heatmap in both themes; the searchers are named in the key, not on the grid.
``scripts/screenshot.py`` shows the default layout as the web viewer draws it.

Only the ``sim`` and ``server`` roles embed the default blueprint and send
the recording name and config property (one copy per merged recording).

How the processes of ``mts run`` use it (each role with ``--record DIR``; see
:func:`common.runtime.role.open_recorder`), one call and a flush per step, on the
main loop thread, never in a zenoh callback::

    rid = recording.new_recording_id()  # launcher: one id per run, passed to every role in the
                                        # environment variable RECORDING_ID_ENV (or --recording-id);
                                        # roles started by hand default to recording_id_for(run_id)
    rec = recording.Recorder(recording.part_path(run_dir, "server"), recording_id=rid,
                             role="server", config=config)
    rec.server_step(record)          # server: the step record it writes to the trace
    rec = recording.Recorder(recording.part_path(run_dir, "searcher", sid), recording_id=rid,
                             role="searcher", role_id=sid, config=config)
    prev, before = model.position, model.last_values   # searcher, before the move of step t
    ...                              # begin_step / propose / commit (t = 0: no move), sense, report
    fresh = model.last_values if model.last_values is not before else None  # None: inertia/explore
    rec.searcher_step(t, searcher_id=sid, position=model.position,
                      values=recording.move_values(prev, fresh, config=config))
    rec = recording.Recorder(recording.part_path(run_dir, "target"), recording_id=rid,
                             role="target", config=config)
    rec.target_step(t, position=model.position)       # target, after its move for t
    rec.flush()                      # every role, every step
    rec.close()                      # at the end (also safe after an error)
    recording.merge_recordings(parts, run_dir / "recording.rrd", remove_parts=True)
                                     # launcher, after all roles ended (this run's parts only)

Part files have no RRD footer (bounded memory, see the note at the imports):
read them with ``RrdReader(path).stream()``, or open them in the viewer as
they are. A killed process's part merges with everything it flushed. A
restarted process gets a fresh part file from :func:`part_path` (the old one
is kept and merged too). ``mts sim`` streams ``DIR/recording/sim.rrd`` and
merges it into ``DIR/recording.rrd`` at the end (removing the part).

Log from one thread only: ``set_time`` is thread-local in rerun.

Usage analytics: the rerun CLI and native viewer (not the logging SDK) send usage
events unless ``rerun analytics disable`` was run; besides that setting the only
switch rerun 0.41's native code honours is the ``CI`` environment variable. mts starts
every rerun CLI process (merge, native viewer) with ``CI=1`` (:func:`rerun_env`). The
*web* viewer's page has no switch at all: ``mts replay --web`` serves it itself, with a
content security policy that lets it reach its own origin only
(:mod:`common.runtime.webviewer`).
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

# Part files are written without an RRD footer (see Recorder): with a footer, rerun keeps every chunk's
# metadata in memory for the life of the sink (measured: +45 MB per 1000 steps of a 10x10 run), so
# memory would grow with the run. rerun then warns about each footer-less file on stderr. Its logger
# reads RUST_LOG once, when rerun is imported: unless the user set RUST_LOG, set it for that import
# only (silencing just that warning), then remove it so no child process or other library sees it.
_USER_RUST_LOG = os.environ.get("RUST_LOG")
if _USER_RUST_LOG is None:
    os.environ["RUST_LOG"] = "warn,re_log_encoding::rrd::file_sink=error"
try:
    import rerun as rr
    import rerun.blueprint as rrb
finally:
    if _USER_RUST_LOG is None:
        os.environ.pop("RUST_LOG", None)

from common.contract.rundir import PARTS_DIR  # noqa: E402 - after rerun's import, which must come first (above)
from common.errors import RunError  # noqa: E402 - as above
from common.model.geometry import feasible_moves  # noqa: E402 - as above

APPLICATION_ID = "mts"
TIMELINE = "step"
ROLES = ("sim", "server", "searcher", "target")
BELIEF_COLORMAP = "Viridis"
# Beliefs are logged as uint8 levels of a log scale (quantise_belief): level = round(255 (log10 b + 4) / 4), so
# 1e-4 .. 1 spans the colormap, 63.75 levels a decade, and a belief of 0.01 and one of 0.1 are 64 levels apart
# (on a linear scale both would be the colormap's bottom end). b <= BELIEF_FLOOR is level 0.
BELIEF_LEVELS = 255
BELIEF_FLOOR = 1e-4
BELIEF_DECADES = 4  # -log10(BELIEF_FLOOR)
# dequantise_belief(quantise_belief(b)) is within this relative error of b for b >= BELIEF_FLOOR (half a level)
BELIEF_REL_TOL = 10 ** (0.5 * BELIEF_DECADES / BELIEF_LEVELS) - 1  # 1.8 %
LEGEND_TICKS = (1.0, 0.1, 0.01, 0.001, BELIEF_FLOOR)  # labelled beside the colour bar (world/legend)
TRACK_STEPS = 10  # the default layout draws the last this many steps of each track

TARGET_COLOR = (230, 30, 30)
# one colour per searcher (cycled by id) in every view: its ring, track, coverage and lookahead values;
# no red (the target), none of viridis's hues alone (each ring has a dark halo), none white (light plot backgrounds)
SEARCHER_COLORS = (
    (0, 170, 255), (235, 0, 235), (255, 130, 0), (120, 220, 0),
    (160, 100, 255), (255, 215, 0), (0, 210, 170), (255, 120, 170),
)
HALO_COLOR = (20, 20, 20)
ARGMAX_COLOR = (0, 0, 0)  # an outline of the peak cell, the brightest of the heatmap
TARGET_RADIUS = 0.14  # inside the smallest searcher ring
CARD_COLOR = (250, 250, 250)  # the legend's background
LABEL_COLOR = (0, 0, 0)  # legend text, on the card
LEGEND_WIDTH = 4.5  # grid units right of the grid: colour bar, tick labels, key
# draw order in the grid views (higher on top): the target is never hidden, the argmax is an outline only
DRAW_CARD, DRAW_COVERAGE, DRAW_TRACK, DRAW_ARGMAX, DRAW_SEARCHER, DRAW_TARGET, DRAW_LABEL = (
    1.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0)


def part_path(run_dir: str | Path, role: str, role_id: int | None = None) -> Path:
    """``DIR/recording/<role>-<id>.rrd`` (``<role>.rrd`` without an id), creating the folder.

    If that file exists (a restarted process), the next free ``<name>.<k>.rrd``,
    so a restart never overwrites what the previous incarnation recorded.
    """
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; expected one of {ROLES}")
    folder = Path(run_dir) / PARTS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    stem = role if role_id is None else f"{role}-{role_id}"
    path, k = folder / f"{stem}.rrd", 0
    while path.exists():
        k += 1
        path = folder / f"{stem}.{k}.rrd"
    return path


def cell_xy(cell: Sequence[int]) -> list[float]:
    """Viewer coordinates of cell (r, c): the centre of pixel (r, c), x = c + 0.5, y = r + 0.5."""
    return [float(cell[1]) + 0.5, float(cell[0]) + 0.5]


def quantise_belief(belief: np.ndarray) -> np.ndarray:
    """Log-scale uint8 levels: ``round(255 (log10 b + 4) / 4)``, b clipped to [1e-4, 1] (see BELIEF_LEVELS).

    :func:`dequantise_belief` inverts it within a relative error of
    :data:`BELIEF_REL_TOL` (1.8 %) for b >= :data:`BELIEF_FLOOR`; smaller beliefs are level 0.
    """
    b = np.clip(np.asarray(belief, dtype=np.float64), BELIEF_FLOOR, 1.0)
    return np.rint((np.log10(b) + BELIEF_DECADES) * (BELIEF_LEVELS / BELIEF_DECADES)).astype(np.uint8)


def dequantise_belief(levels: np.ndarray) -> np.ndarray:
    """The belief a level stands for: ``10 ** (4 level / 255 - 4)`` (level 0: b <= 1e-4)."""
    return 10.0 ** (np.asarray(levels, dtype=np.float64) * (BELIEF_DECADES / BELIEF_LEVELS) - BELIEF_DECADES)


def belief_image(levels: np.ndarray, *, draw_order: float = 0.0) -> rr.DepthImage:
    """A belief's levels as the depth image the views colour with :data:`BELIEF_COLORMAP` over all 256 levels."""
    return rr.DepthImage(levels, meter=BELIEF_LEVELS / BELIEF_DECADES, colormap=BELIEF_COLORMAP,
                         depth_range=[0.0, float(BELIEF_LEVELS)], draw_order=draw_order)


def searcher_color(searcher_id: int) -> tuple[int, int, int]:
    return SEARCHER_COLORS[int(searcher_id) % len(SEARCHER_COLORS)]


def searcher_ring(searcher_id: int) -> float:
    """Radius of a searcher's ring, by id (0.44, 0.36, 0.28, 0.20, then again): co-located searchers are
    concentric rings, none hidden, all outside the target's disc."""
    return 0.44 - 0.08 * (int(searcher_id) % 4)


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


def blueprint(config: dict) -> rrb.Blueprint:
    """The default layout: posterior and prior heatmaps with the agents and the colour scale, plots below.

    Sized for 1280x720 and up: the heatmap row takes two thirds of the height and the time panel is
    collapsed to its one row of controls. Tracks show their last :data:`TRACK_STEPS` steps up to the cursor.
    """
    rows, cols = config["grid"]
    u = marker_scale(config["grid"])
    ids = sorted(s["id"] for s in config["searchers"])
    trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seq=-TRACK_STEPS),
        end=rrb.TimeRangeBoundary.cursor_relative(seq=0),
    )
    tracks = [f"/world/searchers/{sid}/track" for sid in ids] + ["/world/target/track"]

    def world(name: str, hide: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(
            name=name, origin="/world", contents=["+ /world/**", f"- /world/belief/{hide}"],
            visual_bounds=rrb.VisualBounds2D(x_range=[-0.05 * u, cols + LEGEND_WIDTH * u],
                                             y_range=[-0.05 * u, rows + 0.05 * u]),
            overrides={path: trail for path in tracks},
        )

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world("posterior b~(t) and agents (log colour scale)", "prior"),
                           world("prior b(t) and agents (log colour scale)", "posterior")),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="entropy (markers: argmax = target)", origin="/metrics",
                    contents=["+ /metrics/entropy", "+ /metrics/argmax_is_target"], plot_legend=rrb.PlotLegend("RightTop"),
                ),
                rrb.TimeSeriesView(
                    name="max cell entropy vs alpha", origin="/metrics",
                    contents=["+ /metrics/max_cell_entropy", "+ /metrics/alpha"],
                ),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="searcher lookahead values", origin="/searchers",
                                       plot_legend=rrb.PlotLegend("RightTop")),
                    rrb.TextLogView(name="events", origin="/events"),
                ),
            ),
            row_shares=[2, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
    )


def marker_scale(shape: Sequence[int]) -> float:
    """Markers' and the legend's size in cells: 1 up to 12 cells a side, then growing with the grid.

    On a 64x64 grid a cell is a few pixels wide, so a marker one cell wide would vanish; there the
    markers are as large as on a 12x12 grid (in pixels), centred on their cells.
    """
    return max(1.0, max(int(shape[0]), int(shape[1])) / 12)


def log_legend(stream: rr.RecordingStream, shape: Sequence[int], searcher_ids: Iterable[int]) -> None:
    """The legend right of the grid (static, ``world/legend/*``): the colour scale and a key to the markers.

    On a light card of its own, so that its black text reads in the viewer's light and dark themes alike
    (the viewer draws label text in the label's colour on a translucent box of the theme's colour).
    Lengths are in units ``u`` of :func:`marker_scale` cells.
    """
    rows, cols = int(shape[0]), int(shape[1])
    u = marker_scale(shape)
    ids = list(searcher_ids)
    log = functools.partial(stream.log, static=True)
    left, right = cols + 0.25 * u, cols + (LEGEND_WIDTH - 0.05) * u
    # the card: side by side vertical strokes (rerun 0.41 has no filled rectangle), corners rounded by 0.1 u
    n = int(np.ceil((right - left - 0.2 * u) / (0.15 * u))) + 1
    log("world/legend/card", rr.LineStrips2D(
        [[[x, 0.1 * u], [x, rows - 0.1 * u]] for x in np.linspace(left + 0.1 * u, right - 0.1 * u, n)],
        radii=0.1 * u, colors=[CARD_COLOR], draw_order=DRAW_CARD))
    # the colour bar: every level, b = 1 at the top, b <= 1e-4 at the bottom
    bar = np.arange(BELIEF_LEVELS, -1, -1, dtype=np.uint8).reshape(-1, 1)
    x0, width, top, bottom = cols + 0.45 * u, 0.4 * u, 0.3 * u, rows - 0.55 * u
    log("world/legend/scale", belief_image(bar, draw_order=DRAW_CARD + 1))
    log("world/legend/scale", rr.Transform3D(translation=[x0, top, 0.0],
                                             scale=[width, (bottom - top) / bar.shape[0], 1.0]))
    ys = [bottom - (bottom - top) * float(quantise_belief(np.array(b))) / BELIEF_LEVELS for b in LEGEND_TICKS]
    log("world/legend/ticks", rr.LineStrips2D([[[x0 + width, y], [x0 + width + 0.15 * u, y]] for y in ys],
                                              radii=0.02 * u, colors=[LABEL_COLOR], draw_order=DRAW_LABEL))
    texts = [f"{b:g}" if b >= 1e-3 else f"1e{int(round(np.log10(b)))}" for b in LEGEND_TICKS]
    texts[LEGEND_TICKS.index(BELIEF_FLOOR)] = f"<= {texts[LEGEND_TICKS.index(BELIEF_FLOOR)]}"
    anchors = [[x0 + width + 0.75 * u, y - 0.25 * u] for y in ys]
    # the key: one row per marker, its glyph then its name
    step = min(0.8 * u, (rows - 0.6 * u) / (len(ids) + 2))
    gx, key_y = cols + 2.75 * u, [0.55 * u + step * i for i in range(len(ids) + 2)]
    shrink = min(1.0, step / (0.9 * u))
    rings = [searcher_ring(sid) * u * shrink for sid in ids]
    log("world/legend/key", rr.Ellipses2D(
        centers=[(gx, y) for y in key_y[:len(ids)] for _ in range(2)],
        half_sizes=[(r, r) for r in rings for _ in range(2)], line_radii=[0.05 * u * shrink, 0.03 * u * shrink] * len(ids),
        colors=[c for sid in ids for c in (HALO_COLOR, searcher_color(sid))], draw_order=DRAW_SEARCHER),
        rr.Points2D([(gx, key_y[len(ids)])], radii=TARGET_RADIUS * u, colors=[TARGET_COLOR], draw_order=DRAW_TARGET),
        rr.Boxes2D(centers=[(gx, key_y[len(ids) + 1])], half_sizes=[(0.3 * u * shrink,) * 2], radii=0.04 * u,
                   colors=[ARGMAX_COLOR], draw_order=DRAW_ARGMAX))
    texts += [f"s{sid}" for sid in ids] + ["target", "argmax"]
    anchors += [[gx + 0.95 * u, y - 0.25 * u] for y in key_y]
    log("world/legend/labels", rr.Points2D(anchors, radii=0.001 * u, colors=[LABEL_COLOR], labels=texts,
                                           show_labels=True, draw_order=DRAW_LABEL))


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


def rerun_cli() -> str:
    """The ``rerun`` CLI of the installed rerun-sdk.

    ``rerun`` next to ``sys.executable`` is a Python wrapper that runs the
    real binary (``rerun_cli/rerun`` in site-packages) as a child; the binary
    itself is used when present, so that signals reach the program that
    listens (and a Python start-up is saved). Then the wrapper, then PATH.
    """
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / "rerun"
        if os.access(binary, os.X_OK):
            return str(binary)
    wrapper = Path(sys.executable).parent / "rerun"
    if wrapper.exists():
        return str(wrapper)
    found = shutil.which("rerun")
    if found is None:
        raise RunError(f"the rerun CLI was found neither at {wrapper} nor on PATH (it comes with rerun-sdk)")
    return found


def rerun_env() -> dict:
    """The environment for the rerun CLI: this one with rerun's usage analytics and telemetry export off.

    rerun 0.41's native code sends no analytics when ``CI`` is set (any value), unless
    ``FORCE_RERUN_ANALYTICS`` is truthy, so that one is dropped; ``TELEMETRY_ENABLED=false``
    keeps its OpenTelemetry export off whatever the caller's environment says. (The web
    viewer's page has no such switch: see :mod:`common.runtime.webviewer`.)
    """
    env = {k: v for k, v in os.environ.items() if k != "FORCE_RERUN_ANALYTICS"}
    return {**env, "CI": "1", "TELEMETRY_ENABLED": "false"}


def merge_recordings(parts: Iterable[str | Path], out: str | Path, *, remove_parts: bool = False) -> Path:
    """Merge the part files of a run into ``out`` (one recording, compacted, with a footer).

    Runs ``rerun rrd optimize parts... -o out``: ``rrd optimize`` is ``rrd
    merge`` plus chunk compaction. Parts are flushed every step, so they hold
    many one-row chunks whose Arrow schemas dominate their size; compaction
    makes the merged file about 13 times smaller than plain ``rrd merge``
    (measured on E1: 3.95 MB -> 0.29 MB). The part of a killed process, which
    can end in a partly written message, merges with everything before that
    (tested on truncations at arbitrary bytes); a file that is not an RRD
    stream fails the merge with rerun's reason. Empty parts (a process killed
    before its first flush) are skipped. ``out`` is written under a temporary
    name and renamed, so it is never half-written. With ``remove_parts``, the
    parts (and their folder, if then empty) are deleted after a successful merge.
    """
    parts = [Path(p) for p in parts]
    missing = [str(p) for p in parts if not p.exists()]
    if missing:
        raise RunError(f"recording parts not found: {', '.join(missing)}")
    nonempty = [p for p in parts if p.stat().st_size > 0]
    if not nonempty:
        raise RunError(f"no recording data to merge: {len(parts)} part file(s), all empty")
    out = Path(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    cmd = [rerun_cli(), "rrd", "optimize", *map(str, nonempty), "-o", str(tmp)]
    try:
        proc = subprocess.run(cmd, env=rerun_env(), stdin=subprocess.DEVNULL, capture_output=True, text=True)
    except BaseException:  # interrupted (Ctrl-C): subprocess.run has killed rerun; leave no temporary
        tmp.unlink(missing_ok=True)
        raise
    if proc.returncode != 0 or not tmp.exists():
        tmp.unlink(missing_ok=True)
        raise RunError(f"merging the recording failed (rerun rrd optimize exit {proc.returncode}): "
                       f"{_reason(proc.stderr or proc.stdout)}")
    os.replace(tmp, out)
    if remove_parts:
        for p in parts:
            p.unlink()
        folders = {p.parent for p in parts}
        for folder in folders:
            if folder.name == PARTS_DIR and not any(folder.iterdir()):
                folder.rmdir()
    return out


def _reason(output: str) -> str:
    """The most telling line of rerun CLI output (ANSI colours stripped): the first error, else the last line."""
    lines = [re.sub(r"\x1b\[[0-9;]*m", "", line).strip() for line in output.splitlines()]
    lines = [line for line in lines if line]
    for line in lines:
        if "ERROR" in line or "couldn't" in line:
            return line
    return lines[-1] if lines else "no output"
