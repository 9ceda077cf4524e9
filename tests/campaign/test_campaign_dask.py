"""``--dask``: the same campaign on a Dask distributed cluster gives the same results as local workers."""

from __future__ import annotations

import csv

import pytest

from common.campaign.runner import run_campaign

distributed = pytest.importorskip("distributed", reason="the dask extra is part of .[test]; install it")


def _results(out):
    with open(out / "results.csv", newline="") as handle:
        return {(r["experiment"], r["scenario"], r["run"]): {k: v for k, v in r.items() if k not in ("wall_s", "cpu_s")}
                for r in csv.DictReader(handle)}


def test_dask_cluster_runs_the_same_campaign(tmp_path, cache_dir, tiny, png):
    tiny = [*tiny, "max_steps=30", "alpha=0.95"]  # some runs detect: the box plot has steps to draw
    local = run_campaign(["E2"], out=tmp_path / "local", runs=1, jobs=1, overrides=tiny, progress=False,
                         figures=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        remote = run_campaign(["E2"], out=tmp_path / "dask", runs=1, overrides=tiny, progress=False,
                              dask_address=cluster.scheduler_address)
    assert local.ran == remote.ran == 9
    assert _results(tmp_path / "dask") == _results(tmp_path / "local")
    assert (tmp_path / "dask" / "figures" / "E2_boxplot.png").exists()


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path, cache_dir, tiny, png):
    from common.errors import RunError

    with pytest.raises(RunError, match="cannot connect to the Dask scheduler at tcp://127.0.0.1:9"):
        run_campaign(["E2"], out=tmp_path / "x", runs=1, overrides=tiny, progress=False,
                     dask_address="tcp://127.0.0.1:9")
