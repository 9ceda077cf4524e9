"""Resuming: a rerun skips finished runs; an interrupted folder is completed with the same results."""

from __future__ import annotations

import pytest

from common.campaign.runner import run_campaign
from common.errors import RunError


def _lines(path):
    return path.read_text().splitlines()


def test_rerun_runs_nothing_and_changes_nothing(tmp_path, cache_dir, tiny, png):
    out = tmp_path / "c"
    first = run_campaign(["E3"], out=out, runs=2, jobs=1, overrides=tiny, progress=False, figures=False)
    assert first.ran == 6
    csv_before, curves_before = (out / "results.csv").read_bytes(), (out / "curves.jsonl").read_bytes()
    again = run_campaign(["E3"], out=out, runs=2, jobs=1, overrides=tiny, progress=False, figures=False)
    assert (again.ran, again.done_before, again.trained) == (0, 6, 0)
    assert (out / "results.csv").read_bytes() == csv_before
    assert (out / "curves.jsonl").read_bytes() == curves_before


def test_an_interrupted_folder_is_completed_with_identical_results(tmp_path, cache_dir, tiny, png):
    out = tmp_path / "c"
    run_campaign(["E3"], out=out, runs=2, jobs=2, overrides=tiny, progress=False, figures=False)
    full = _lines(out / "results.csv")
    header, rows = full[0], full[1:]
    # The state a crash leaves: two runs recorded, the third's line half written, its curve line written.
    kept = rows[:2]
    (out / "results.csv").write_text("\n".join([header, *kept]) + "\n" + rows[2][:17])
    curves = _lines(out / "curves.jsonl")
    (out / "curves.jsonl").write_text("\n".join(curves[:3]) + "\n" + curves[3][:40])
    resumed = run_campaign(["E3"], out=out, runs=2, jobs=2, overrides=tiny, progress=False, figures=False)
    assert (resumed.done_before, resumed.ran) == (2, 4)
    after = _lines(out / "results.csv")
    assert after[0] == header and after[1:3] == kept
    assert len(after) == 7 and len(set(after)) == 7

    def key_and_result(line):  # wall_s, cpu_s differ between runs of the same seed; everything else must not
        cells = line.split(",")
        return tuple(cells[:13]), tuple(cells[15:])

    assert sorted(map(key_and_result, after[1:])) == sorted(map(key_and_result, rows))
    # every curve line is whole again, and the redone runs' curves are there
    curves_after = _lines(out / "curves.jsonl")
    assert all(line.endswith("}") for line in curves_after)
    assert {line.split(',"entropy"')[0] for line in curves_after} == {line.split(',"entropy"')[0] for line in curves}


def test_more_runs_later_only_adds_the_new_ones(tmp_path, cache_dir, tiny, png):
    out = tmp_path / "c"
    run_campaign(["E4"], out=out, runs=1, jobs=1, overrides=tiny, progress=False, figures=False)
    more = run_campaign(["E4"], out=out, runs=2, jobs=1, overrides=tiny, progress=False, figures=False)
    assert (more.done_before, more.ran) == (3, 3)


def test_a_folder_of_another_config_is_refused(tmp_path, cache_dir, tiny, png):
    out = tmp_path / "c"
    run_campaign(["E4"], out=out, runs=1, jobs=1, overrides=tiny, progress=False, figures=False)
    with pytest.raises(RunError, match="max_steps: 8 there, 9 now"):
        run_campaign(["E4"], out=out, runs=1, jobs=1, overrides=[*tiny, "max_steps=9"], progress=False)


def test_two_campaigns_cannot_write_one_folder_at_once(tmp_path, cache_dir, tiny, png):
    from common.campaign.store import Store

    holder = Store(tmp_path / "c")
    try:
        with pytest.raises(RunError, match="another mts campaign is writing"):
            run_campaign(["E4"], out=tmp_path / "c", runs=1, jobs=1, overrides=tiny, progress=False)
    finally:
        holder.close()
    assert run_campaign(["E4"], out=tmp_path / "c", runs=1, jobs=1, overrides=tiny, progress=False,
                        figures=False).ran == 3
