"""``mts sim`` recordings read back: entity paths, one row per step, and values equal to the trace's."""

import math

import numpy as np
import pytest
from rec_helpers import Recording, assert_beliefs_decode, config_json, mts

from common.model.geometry import feasible_moves
from common.recording import layout, recorder

XY_TOL = 1e-6  # positions are stored as float32
COLLAPSED = 2  # rerun.blueprint.components.PanelState.Collapsed, as stored


def packed(rgb) -> int:
    """An opaque colour as rerun stores it (0xRRGGBBAA)."""
    return (rgb[0] << 24) | (rgb[1] << 16) | (rgb[2] << 8) | 0xFF


def cell_xy(cell):
    """Where cell (r, c) must be drawn: the centre of belief-image pixel (r, c)."""
    return [cell[1] + 0.5, cell[0] + 0.5]


@pytest.mark.integration
def test_one_recording_with_its_config_and_a_blueprint(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    (store,) = rec.recordings()
    assert store.application_id == "mts"
    assert len(rec.reader.blueprints()) == 1
    assert config_json(rec) == header["config"]
    ids = [s["id"] for s in header["config"]["searchers"]]
    expected = {"/world/belief/prior", "/world/belief/posterior", "/world/belief/argmax", "/metrics/entropy",
                "/metrics/max_cell_entropy", "/metrics/alpha", "/world/target", "/world/target/track"}
    expected |= {f"/world/legend/{part}" for part in ("card", "scale", "ticks", "key", "labels")}
    for sid in ids:
        expected |= {f"/world/searchers/{sid}", f"/world/searchers/{sid}/track", f"/world/searchers/{sid}/coverage"}
    assert expected <= rec.entities()
    assert not (out / "recording").exists(), "the sim's part file is removed once merged"
    rec.reader.store()  # the merged file has a footer (store() refuses files without one)


@pytest.mark.integration
def test_metrics_one_row_per_step_equal_to_the_trace(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    for key in ("entropy", "max_cell_entropy"):
        rows = rec.temporal(f"/metrics/{key}", "Scalars:scalars")
        assert sorted(rows) == [s["t"] for s in steps] == list(range(end["steps"]))
        assert [rows[s["t"]][0] for s in steps] == [s[key] for s in steps]
    alpha = rec.temporal("/metrics/alpha", "Scalars:scalars")
    assert {v[0] for v in alpha.values()} == {header["config"]["alpha"]}


@pytest.mark.integration
def test_positions_and_tracks_equal_to_the_trace(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    paths = {f"/world/searchers/{s['id']}": [] for s in steps[0]["searchers"]}
    paths["/world/target"] = []
    for s in steps:
        for entry in s["searchers"]:
            paths[f"/world/searchers/{entry['id']}"].append(entry["pos"])
        paths["/world/target"].append(s["target"])
    for entity, cells in paths.items():
        points = rec.temporal(entity, "Points2D:positions")
        assert sorted(points) == list(range(len(steps)))
        for t, cell in enumerate(cells):
            np.testing.assert_allclose(points[t], [cell_xy(cell)], atol=XY_TOL)
        if entity != "/world/target":  # a ring around the searcher's cell centre, its radius by id
            rings = rec.temporal(entity, "Ellipses2D:centers")
            for t, cell in enumerate(cells):
                np.testing.assert_allclose(rings[t], [cell_xy(cell)] * 2, atol=XY_TOL)
        strips = rec.temporal(f"{entity}/track", "LineStrips2D:strips")
        assert sorted(strips) == list(range(1, len(steps)))  # one segment per move
        for t in range(1, len(steps)):
            np.testing.assert_allclose(strips[t], [[cell_xy(cells[t - 1]), cell_xy(cells[t])]], atol=XY_TOL)


@pytest.mark.integration
def test_coverage_squares_are_the_sensed_cells(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    rows, cols = header["config"]["grid"]
    for entry_index, entry in enumerate(steps[0]["searchers"]):
        boxes = rec.temporal(f"/world/searchers/{entry['id']}/coverage", "Boxes2D:centers")
        halves = rec.temporal(f"/world/searchers/{entry['id']}/coverage", "Boxes2D:half_sizes")
        for s in steps:
            cells = [(r, c) for r, c, _ in s["searchers"][entry_index]["obs"]]
            (cx, cy), (hx, hy) = boxes[s["t"]][0], halves[s["t"]][0]
            # the box spans exactly the observed cells: x in [c_min, c_max + 1], y in [r_min, r_max + 1]
            assert math.isclose(cx - hx, min(c for _, c in cells)) and math.isclose(cx + hx, max(c for _, c in cells) + 1)
            assert math.isclose(cy - hy, min(r for r, _ in cells)) and math.isclose(cy + hy, max(r for r, _ in cells) + 1)
            assert cx - hx >= 0 and cx + hx <= cols and cy - hy >= 0 and cy + hy <= rows


@pytest.mark.integration
def test_beliefs_decode_to_the_trace_within_the_quantisation_step(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    rows, cols = header["config"]["grid"]
    for name in ("prior", "posterior"):
        buffers = rec.temporal(f"/world/belief/{name}", "DepthImage:buffer")
        formats = rec.temporal(f"/world/belief/{name}", "DepthImage:format")
        assert sorted(buffers) == list(range(len(steps)))
        for s in steps:
            fmt = formats[s["t"]][0]
            assert (fmt["height"], fmt["width"]) == (rows, cols)
            assert_beliefs_decode(np.asarray(buffers[s["t"]][0]).reshape(rows, cols), s[name])


def test_belief_levels_are_a_log_scale_from_1e_4_to_1():
    """round(255 (log10 b + 4) / 4): 0.01 and 0.1 are 64 levels apart (a linear scale had them 23 apart,
    both in the colormap's darkest tenth); beliefs at or below 1e-4 are level 0, 1 is level 255."""
    b = np.array([0.0, 1e-6, 1e-4, 1e-3, 0.01, 0.1, 0.5, 1.0])
    assert layout.quantise_belief(b).tolist() == [0, 0, 0, 64, 128, 191, 236, 255]
    grid = np.logspace(-4, 0, 2001)
    levels = layout.quantise_belief(grid)
    assert (np.diff(levels.astype(int)) >= 0).all() and levels.dtype == np.uint8
    np.testing.assert_allclose(layout.dequantise_belief(levels), grid, rtol=layout.BELIEF_REL_TOL * (1 + 1e-9))
    assert layout.BELIEF_REL_TOL < 0.019
    assert layout.dequantise_belief(np.arange(256)).tolist() == sorted(layout.dequantise_belief(np.arange(256)))


@pytest.mark.parametrize("team", [1, 3, 4, 5, 8, 32, 64])
def test_markers_never_hide_the_target_or_each_other(team):
    """Co-located searchers are concentric rings (distinct radii, bands and halos apart) at any team size, the
    target's disc sits inside the smallest, and the draw order puts the target over the rings and the rings
    over the argmax outline."""
    rings = layout.searcher_rings(range(100, 100 + team))
    assert sorted(rings) == list(range(100, 100 + team))
    radii = sorted(r for r, _, _ in rings.values())
    assert len(set(radii)) == team and radii[-1] + max(h for _, _, h in rings.values()) < 0.5
    for (a, band_a, halo_a), (b, band_b, halo_b) in zip(sorted(rings.values()), sorted(rings.values())[1:]):
        assert b - a >= band_a + band_b  # the coloured bands do not touch
        assert b - a >= halo_a + halo_b - 1e-12  # nor do the halos cover a neighbour's band
    assert radii[0] - max(h for _, _, h in rings.values()) > layout.TARGET_RADIUS
    assert layout.DRAW_TARGET > layout.DRAW_SEARCHER > layout.DRAW_ARGMAX > layout.DRAW_TRACK


@pytest.mark.integration
def test_argmax_marks_and_the_detection_event(greedy_run):
    out, header, steps, end = greedy_run
    assert end["detected_at"] is not None, "the fixture run should detect (raise max_steps if the model changed)"
    rec = Recording(out / "recording.rrd")
    marks = rec.temporal("/metrics/argmax_is_target", "Scalars:scalars")
    hits = [s for s in steps if s["argmax"] == s["target"]]
    assert sorted(marks) == [s["t"] for s in hits]
    assert all(marks[s["t"]][0] == recorder.log10_entropy(s["entropy"]) for s in hits)  # on the plotted curve
    plotted = rec.temporal("/metrics/log10_entropy", "Scalars:scalars")
    assert [plotted[s["t"]][0] for s in steps] == [math.log10(s["entropy"]) for s in steps]
    centers = rec.temporal("/world/belief/argmax", "Boxes2D:centers")
    halves = rec.temporal("/world/belief/argmax", "Boxes2D:half_sizes")
    for s in steps:  # an outline around the argmax cell, just inside it (it hides nothing there)
        np.testing.assert_allclose(centers[s["t"]], [cell_xy(s["argmax"])], atol=XY_TOL)
        assert all(0.4 <= h < 0.5 for h in halves[s["t"]][0])
    assert not any("Points2D" in name for name in rec.components("/world/belief/argmax"))
    events = rec.temporal("/events/detection", "TextLog:text")
    assert list(events) == [end["detected_at"]]
    peak = steps[-1]["peak"]
    assert f"cell ({peak[0]}, {peak[1]})" in events[end["detected_at"]][0]
    assert ("NOT the target" in events[end["detected_at"]][0]) == (not end["correct"])


@pytest.mark.integration
def test_greedy_searchers_log_no_decision_values(greedy_run):
    out, *_ = greedy_run
    rec = Recording(out / "recording.rrd")
    assert not any(e.startswith("/searchers/") for e in rec.entities())


@pytest.mark.integration
def test_lookahead_values_are_recorded_and_explain_each_move(lookahead_run):
    """Values are logged exactly when the searcher computed them (not when inertia kept it still or it
    explored); then its move is the argmin of the logged values (first in move order on ties)."""
    out, header, steps, end = lookahead_run
    config = header["config"]
    assert len(steps) >= 4
    rec = Recording(out / "recording.rrd")
    m = config["searcher_mobility"]
    computed = 0
    for sid in [s["id"] for s in config["searchers"]]:
        tensors = rec.temporal(f"/searchers/{sid}/values", "Tensor:data")
        scalars = rec.temporal(f"/searchers/{sid}/value", "Scalars:scalars")
        assert sorted(tensors) == sorted(scalars) and set(tensors) <= set(range(1, len(steps)))
        computed += len(tensors)
        for t in tensors:
            prev = tuple(next(e["pos"] for e in steps[t - 1]["searchers"] if e["id"] == sid))
            now = tuple(next(e["pos"] for e in steps[t]["searchers"] if e["id"] == sid))
            square = np.asarray(tensors[t][0]["buffer"], dtype=np.float64).reshape(2 * m + 1, 2 * m + 1)
            moves = feasible_moves(prev, m, tuple(config["grid"]))
            feasible = {(r - prev[0] + m, c - prev[1] + m) for r, c in moves}
            for i in range(2 * m + 1):
                for j in range(2 * m + 1):
                    assert np.isnan(square[i, j]) == ((i, j) not in feasible)
            values = [square[r - prev[0] + m, c - prev[1] + m] for r, c in moves]
            assert moves[int(np.argmin(values))] == now
            assert math.isclose(scalars[t][0], float(np.nanmin(square)), rel_tol=1e-6)
    # P(no lookahead in 3 searchers x 3+ steps) = (1 - 0.8 * 0.95) ** 9 < 1e-5 at the default beta, epsilon
    assert computed > 0
    for sid in [s["id"] for s in config["searchers"]]:  # each searcher's series in its colour of the grid views
        (_, colors), = rec.rows(f"/searchers/{sid}/value", "SeriesLines:colors")
        (_, rings), = rec.rows(f"/world/searchers/{sid}", "Ellipses2D:colors")[:1]
        assert colors == [packed(layout.searcher_color(sid))] == rings[1:]


@pytest.mark.integration
def test_no_record_writes_no_recording(tmp_path):
    proc = mts("sim", "--out", str(tmp_path), "--quiet", "--no-record", "--set", "grid=[5,5]",
               "--set", "searcher_policy=greedy", "--set", "max_steps=5")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "trace.jsonl").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json", "trace.jsonl"]


@pytest.mark.integration
def test_default_blueprint_overlays_agents_on_the_heatmaps_and_keeps_tracks(greedy_run):
    out, header, steps, end = greedy_run
    rec = Recording(out / "recording.rrd")
    (store,) = rec.reader.blueprints()
    views, queries, overrides, panels = {}, {}, {}, {}
    for chunk in rec.reader.stream(store=store):
        rb = chunk.to_record_batch()
        path = chunk.entity_path
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            views[path] = (rb.column("ViewBlueprint:class_identifier").to_pylist()[0][0],
                           rb.column("ViewBlueprint:space_origin").to_pylist()[0][0])
        elif "VisibleTimeRanges:ranges" in rb.schema.names:
            view, _, entity = path.partition("/ViewContents/overrides")
            overrides.setdefault(view, {})[entity.removesuffix("/visualizers")] = \
                rb.column("VisibleTimeRanges:ranges").to_pylist()[0]
        elif "ViewContents:query" in rb.schema.names:
            queries[path.removesuffix("/ViewContents")] = tuple(rb.column("ViewContents:query").to_pylist()[0])
        elif "TimePanelBlueprint:state" in rb.schema.names:
            panels[path] = rb.column("TimePanelBlueprint:state").to_pylist()[0][0]
    spatial = [v for v, (kind, origin) in views.items() if kind == "2D" and origin == "/world"]
    assert len(spatial) == 2
    assert sorted(queries[v] for v in spatial) == [("+ /world/**", "- /world/belief/posterior"),
                                                   ("+ /world/**", "- /world/belief/prior")]
    tracks = {f"/world/searchers/{s['id']}/track" for s in header["config"]["searchers"]} | {"/world/target/track"}
    for v in spatial:
        assert set(overrides[v]) == tracks
        for ranges in overrides[v].values():  # the last TRACK_STEPS steps up to the time cursor
            assert ranges == [{"timeline": "step", "range": {"start": -layout.TRACK_STEPS, "end": 0}}]
    assert any(kind == "TimeSeries" and "+ /metrics/entropy" in queries[v] for v, (kind, _) in views.items())
    assert panels["/time_panel"] == COLLAPSED  # one row of controls, not a third of a 720-pixel window
