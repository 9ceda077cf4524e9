"""``scripts/screenshot.py``: the web viewer in headless Chromium, at chosen steps, as PNG files.

Skipped only where no ``chromium`` is installed; ``.ci/run`` installs Debian's and sets
``MTS_REQUIRE_CHROMIUM=1``, and then a missing browser is a failure, not a skip.
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rec_helpers import mts, mts_env

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "screenshot.py"
SIZE = (1280, 720)
SETTINGS = ["--seed", "1", "--set", "grid=[6,6]", "--set", "max_steps=30", "--set", "searcher_policy=greedy",
            "--set", "training.episodes=2", "--set", "training.steps=4"]


def screenshot(*args: str, timeout_s: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], env=mts_env(), capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=timeout_s)


@pytest.fixture(scope="module")
def chromium():
    found = shutil.which("chromium")
    if found is None:
        if os.environ.get("MTS_REQUIRE_CHROMIUM") == "1":
            pytest.fail("MTS_REQUIRE_CHROMIUM=1 but no chromium on PATH")
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium)")
    return found


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("screenshot-run")
    proc = mts("sim", "--out", str(out), "--quiet", *SETTINGS)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.integration
def test_pngs_at_the_chosen_steps_are_rendered_views(chromium, small_run, tmp_path):
    out = tmp_path / "shots"
    proc = screenshot(str(small_run), "--steps", "2", "5", "--size", f"{SIZE[0]}x{SIZE[1]}", "--out", str(out),
                      "--chromium", chromium)
    assert proc.returncode == 0, proc.stderr
    paths = [out / "step-0002.png", out / "step-0005.png"]
    assert proc.stdout.split() == [str(p) for p in paths]
    images = []
    for path in paths:
        image = Image.open(io.BytesIO(path.read_bytes()))
        assert image.format == "PNG" and image.size == SIZE
        pixels = np.asarray(image.convert("RGB"))
        # a rendered viewer page: thousands of colours (a blank or loading page has a handful)
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 500, path
        # the posterior heatmap: the left view's upper part, not one colour (the log scale spreads the beliefs)
        heatmap = pixels[int(0.15 * SIZE[1]):int(0.55 * SIZE[1]), int(0.05 * SIZE[0]):int(0.3 * SIZE[0])]
        assert len(np.unique(heatmap.reshape(-1, 3), axis=0)) > 20 and heatmap.std(axis=(0, 1)).max() > 10, path
        images.append(pixels)
    assert (images[0] != images[1]).any(), "steps 2 and 5 look the same: the time cursor did not move"


@pytest.mark.integration
def test_bad_arguments_are_one_line_and_exit_2(small_run, tmp_path):
    for args, starts in [
        ([str(tmp_path / "nope")], "screenshot.py: no run directory"),
        ([str(tmp_path)], "screenshot.py: no recording in"),
        ([str(small_run), "--size", "big"], "screenshot.py: argument --size: invalid size"),
        ([str(small_run), "--steps", "-3"], "screenshot.py: argument --steps"),
        ([str(small_run), "--steps", "999"], "screenshot.py: step 999 is not in"),
        ([str(small_run), "--chromium", str(tmp_path / "no-browser")], "screenshot.py: no Chromium at"),
    ]:
        proc = screenshot(*args, timeout_s=60)
        assert proc.returncode == 2, (args, proc.stderr)
        (line,) = proc.stderr.strip().splitlines()
        assert line.startswith(starts), (args, line)
