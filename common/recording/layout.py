"""What a recording draws where: entity paths, colours, the belief's log scale, the legend and the default layout.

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
| ``metrics/log10_entropy`` | server | ``Scalars``: log10 of the entropy in bits (the plotted curve: it falls by decades) |
| ``metrics/argmax_is_target`` | server | ``Scalars`` = log10 entropy where argmax == truth (markers on the curve) |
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
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence

import numpy as np

from common.recording.sdk import rr, rrb

TIMELINE = "step"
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
ARGMAX_LINE = 0.04  # the argmax outline's half width, in marker units: a one-cell box on any grid
DETECTION_COLOR = (255, 60, 60)  # the detected cell's label in the grid views (reads on light and dark boxes)
RING_OUTER, RING_INNER = 0.44, 0.20  # searcher rings' radii span this, in marker units, whatever the team
RING_BAND, RING_HALO = 0.03, 0.05  # a ring's coloured band and dark halo, half widths at most
BELIEF_SPREAD = 2.0  # the colour range of a step: from this percentile of its levels to its largest
BELIEF_MIN_SPAN = 16  # levels: the colour range of a step is never narrower
TARGET_RADIUS = 0.14  # inside the smallest searcher ring
CARD_COLOR = (250, 250, 250)  # the legend's background
LABEL_COLOR = (0, 0, 0)  # legend text, on the card
LEGEND_WIDTH = 4.5  # grid units right of the grid: colour bar, tick labels, key
# draw order in the grid views (higher on top): the target is never hidden, the argmax is an outline only
DRAW_CARD, DRAW_COVERAGE, DRAW_TRACK, DRAW_ARGMAX, DRAW_SEARCHER, DRAW_TARGET, DRAW_LABEL = (
    1.0, 10.0, 15.0, 20.0, 30.0, 40.0, 50.0)



def cell_xy(cell: Sequence[int]) -> list[float]:
    """Viewer coordinates of cell (r, c): the centre of pixel (r, c), x = c + 0.5, y = r + 0.5."""
    return [float(cell[1]) + 0.5, float(cell[0]) + 0.5]


def quantise_belief(belief: np.ndarray) -> np.ndarray:
    """Log-scale uint8 levels: ``round(255 (log10 b + 4) / 4)``, b clipped to [1e-4, 1] (see BELIEF_LEVELS).

    :func:`dequantise_belief` inverts it within a relative error of
    :data:`BELIEF_REL_TOL` (1.8 %) for b >= :data:`BELIEF_FLOOR`; smaller beliefs are level 0.
    """
    b = np.array(belief, dtype=np.float64)  # a copy (0-d stays an array): the rest works in it
    np.clip(b, BELIEF_FLOOR, 1.0, out=b)
    np.log10(b, out=b)
    b += BELIEF_DECADES
    b *= BELIEF_LEVELS / BELIEF_DECADES
    return np.rint(b, out=b).astype(np.uint8)


def dequantise_belief(levels: np.ndarray) -> np.ndarray:
    """The belief a level stands for: ``10 ** (4 level / 255 - 4)`` (level 0: b <= 1e-4)."""
    return 10.0 ** (np.asarray(levels, dtype=np.float64) * (BELIEF_DECADES / BELIEF_LEVELS) - BELIEF_DECADES)


def belief_style(*, draw_order: float = 0.0) -> rr.DepthImage:
    """A belief image's constant components (static): the colour map and the level per decade. The
    levels (``buffer``, ``format``) and the step's colour range (``depth_range``) are logged per step."""
    return rr.DepthImage.from_fields(meter=BELIEF_LEVELS / BELIEF_DECADES, colormap=BELIEF_COLORMAP,
                                     draw_order=draw_order)


def searcher_color(searcher_id: int) -> tuple[int, int, int]:
    return SEARCHER_COLORS[int(searcher_id) % len(SEARCHER_COLORS)]


def searcher_rings(searcher_ids: Iterable[int]) -> dict[int, tuple[float, float, float]]:
    """Each searcher's ring (radius, band half width, halo half width, in marker units), by rank in the team.

    Every searcher of the team has its own radius, evenly spaced from :data:`RING_OUTER` to
    :data:`RING_INNER`, and bands and halos thin enough not to touch: co-located searchers are
    concentric rings, none hidden, at any team size, all outside the target's disc.
    """
    ids = sorted(int(i) for i in searcher_ids)
    gap = (RING_OUTER - RING_INNER) / max(len(ids) - 1, 1)
    band, halo = min(RING_BAND, 0.3 * gap), min(RING_HALO, 0.5 * gap)
    return {sid: (RING_OUTER - k * gap, band, halo) for k, sid in enumerate(ids)}


def colour_range(levels: np.ndarray) -> list[float]:
    """The levels a step's heatmaps (``levels``: all of them, in one array) colour from bottom to top: its
    :data:`BELIEF_SPREAD` percentile to its largest level, at least :data:`BELIEF_MIN_SPAN` levels wide, so they
    keep their contrast all run long."""
    counts = np.bincount(np.asarray(levels, dtype=np.uint8).ravel(), minlength=BELIEF_LEVELS + 1)
    cumulative = np.cumsum(counts)
    hi = float(np.flatnonzero(counts)[-1])
    # the lowest level at or above which all but BELIEF_SPREAD % of the cells lie (a histogram: 256 levels)
    lo = min(float(np.searchsorted(cumulative, cumulative[-1] * BELIEF_SPREAD / 100.0)), hi - BELIEF_MIN_SPAN)
    lo = max(lo, 0.0)
    return [lo, max(hi, lo + BELIEF_MIN_SPAN)]


def blueprint(config: dict) -> rrb.Blueprint:
    """The default layout: posterior and prior heatmaps with the agents and the colour scale, plots below.

    Sized for 1280x720 and up: the heatmap row takes three fifths of the height and the time panel is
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
                    name="log10 entropy in bits (markers: argmax = target)", origin="/metrics",
                    contents=["+ /metrics/log10_entropy", "+ /metrics/argmax_is_target", "+ /metrics/entropy"],
                    plot_legend=rrb.PlotLegend("RightTop"),
                    # the entropy itself, on a linear axis, is in the view but hidden (the eye in its row shows it)
                    overrides={"/metrics/entropy": rrb.EntityBehavior(visible=False)},
                ),
                rrb.TimeSeriesView(
                    name="max cell entropy vs alpha", origin="/metrics",
                    contents=["+ /metrics/max_cell_entropy", "+ /metrics/alpha"],
                ),
                rrb.Tabs(
                    # no legend: it would cover the data and not fit 8 names; each series has its searcher's colour,
                    # which the grid views' key names
                    rrb.TimeSeriesView(name="searcher lookahead values (colours: the key)", origin="/searchers",
                                       plot_legend=rrb.PlotLegend(visible=False)),
                    rrb.TextLogView(name="events", origin="/events"),
                ),
            ),
            row_shares=[3, 2],  # the plots tall enough for several y labels at 1280x720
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
    log("world/legend/scale", rr.DepthImage(bar, meter=BELIEF_LEVELS / BELIEF_DECADES, colormap=BELIEF_COLORMAP,
                                            draw_order=DRAW_CARD + 1))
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
    ring = searcher_rings(ids)
    rings = [RING_OUTER * u * shrink for _ in ids]  # the key shows each colour at one size
    log("world/legend/key", rr.Ellipses2D(
        centers=[(gx, y) for y in key_y[:len(ids)] for _ in range(2)],
        half_sizes=[(r, r) for r in rings for _ in range(2)],
        line_radii=[x for sid in ids for x in (max(ring[sid][2], 0.03) * u * shrink, max(ring[sid][1], 0.02) * u * shrink)],
        colors=[c for sid in ids for c in (HALO_COLOR, searcher_color(sid))], draw_order=DRAW_SEARCHER),
        rr.Points2D([(gx, key_y[len(ids)])], radii=TARGET_RADIUS * u, colors=[TARGET_COLOR], draw_order=DRAW_TARGET),
        rr.Boxes2D(centers=[(gx, key_y[len(ids) + 1])], half_sizes=[(0.3 * u * shrink,) * 2], radii=0.04 * u,
                   colors=[ARGMAX_COLOR], draw_order=DRAW_ARGMAX))
    texts += [f"s{sid}" for sid in ids] + ["target", "argmax"]
    anchors += [[gx + 0.95 * u, y - 0.25 * u] for y in key_y]
    log("world/legend/labels", rr.Points2D(anchors, radii=0.001 * u, colors=[LABEL_COLOR], labels=texts,
                                           show_labels=True, draw_order=DRAW_LABEL))

