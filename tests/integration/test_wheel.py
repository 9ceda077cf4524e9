"""The package is whole when installed as a wheel: built, installed into a fresh virtual environment, and run
from a folder outside the source tree, as a new user would (``pip install .``, then ``mts campaign E1``).

The wheel's dependencies (numpy, zenoh, rerun, numba, ...) are not downloaded again: the fresh environment
sees this environment's site-packages through a ``.pth`` line, which puts them on ``sys.path`` without
running the ``.pth`` hooks there (so the editable install of this source tree stays out of it). Everything
of ``mts`` itself, its code and its data files, comes from the wheel.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TINY = ("max_steps=8", "training.episodes=2", "training.steps=4")

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(python, bin, env, workdir)`` of a fresh environment with only the wheel of this tree installed."""
    base = tmp_path_factory.mktemp("wheel")
    source, dist = base / "source", base / "dist"  # a copy: building writes build/ and *.egg-info into the tree
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".git", ".venv", ".cache", "runs", "build", "dist",
                                                                "*.egg-info", "__pycache__", ".pytest_cache"))
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                            "-w", str(dist), str(source)], capture_output=True, text=True, timeout=300, check=False)
    assert built.returncode == 0, built.stderr
    [wheel] = dist.glob("mts-*.whl")
    env_dir = base / "env"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (Path(purelib) / "mts-test-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    installed = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                                str(wheel)], capture_output=True, text=True, timeout=300, check=False)
    assert installed.returncode == 0, installed.stderr
    workdir = base / "elsewhere"
    workdir.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MTS_CACHE_DIR"] = str(base / "cache")
    return python, env_dir / "bin", env, workdir, wheel


def _run(installed, *argv: str, timeout_s: float = 300) -> subprocess.CompletedProcess:
    python, bin_dir, env, workdir, _ = installed
    return subprocess.run([str(bin_dir / argv[0]), *argv[1:]], cwd=workdir, env=env, capture_output=True,
                          text=True, timeout=timeout_s, check=False)


def test_the_wheel_holds_the_experiment_files(installed):
    names = zipfile.ZipFile(installed[4]).namelist()
    assert {f"common/campaign/experiments/E{k}.toml" for k in (1, 2, 3, 4)} <= set(names)
    assert not [n for n in names if n.startswith(("tests/", "experiments/"))]


def test_the_installed_package_is_not_the_source_tree(installed):
    where = _run(installed, "python", "-c", "import common, server; print(common.__file__, server.__file__)")
    assert where.returncode == 0, where.stderr
    assert str(ROOT) not in where.stdout and "site-packages" in where.stdout


def test_mts_sim_runs_from_the_wheel(installed):
    out = installed[3] / "sim"
    proc = _run(installed, "mts", "sim", "--out", str(out), "--seed", "1", "--no-record", *_sets())
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] >= 1 and (out / "trace.jsonl").is_file()


def test_mts_sim_takes_the_installed_campaign_file_of_one_scenario(installed):
    python, *_ = installed
    where = _run(installed, "python", "-c", "from common.campaign.experiment import default_experiments_dir as d; "
                                            "print(d())")
    e1, e2 = (Path(where.stdout.strip()) / f"E{k}.toml" for k in (1, 2))
    proc = _run(installed, "mts", "sim", "--config", str(e1), "--out", str(installed[3] / "e1"), "--no-record",
                "--quiet", *_sets())
    assert proc.returncode == 0, proc.stderr
    refused = _run(installed, "mts", "sim", "--config", str(e2), "--out", str(installed[3] / "e2"), "--quiet")
    assert refused.returncode == 2
    assert refused.stderr.count("\n") == 1 and "mts campaign E2" in refused.stderr


def test_a_small_campaign_runs_from_the_wheel(installed):
    out = installed[3] / "campaign"
    proc = _run(installed, "mts", "campaign", "E1", "--out", str(out), "--runs", "1", "--quiet", *_sets(),
                timeout_s=600)
    assert proc.returncode == 0, proc.stderr
    rows = (out / "results.csv").read_text().strip().splitlines()
    assert len(rows) == 2 and rows[1].startswith("E1,")
    assert (out / "report.md").is_file() and list((out / "figures").glob("*.png"))


def _sets() -> list[str]:
    return [x for kv in TINY for x in ("--set", kv)]
