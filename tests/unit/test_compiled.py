"""The ahead-of-time kernels (common/kernels/compiled.py): built by ``mts build-kernels`` (``--portable``: the docker
image's), loaded without numba, bit-identical to numba's just-in-time kernels, and never loaded when they are not
this machine's build (or, where numba is not installed, the portable one)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.contract.configfile import load
from common.kernels import compiled
from common.model import belief, policies, target_learning
from common.model.sim import Simulation
from common.runtime import warmup
from common.runtime.tables import target_value

ROOT = Path(__file__).parents[2]
_JIT = compiled.jit_kernels()


def _mts(*args: str, env: dict | None = None, timeout_s: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "common.cli", *args], cwd=ROOT, capture_output=True, text=True,
                          env=env, check=False, timeout=timeout_s)


@pytest.fixture(scope="module")
def aot():
    """This machine's build (``scripts/test.sh`` made it; made here if not), loaded as a module."""
    proc = _mts("build-kernels")
    assert proc.returncode == 0, proc.stderr
    assert str(compiled.build_path()) in proc.stdout
    module = compiled._load_built()
    assert module is not None
    return module


@pytest.fixture(scope="module")
def portable():
    """The portable builds (the image's), made here if not yet in the tests' kernel folder, loaded as modules."""
    proc = _mts("build-kernels", "--portable", timeout_s=1200)  # two builds, once per machine and kernel source
    assert proc.returncode == 0, proc.stderr
    modules = {}
    for cpu in compiled.PORTABLE_CPUS:
        assert str(compiled.build_path(cpu=cpu)) in proc.stdout
        modules[cpu] = compiled._load_built(cpu=cpu)
    assert len({module.__name__ for module in modules.values()} | {compiled._load_built().__name__}) == 3
    return modules


@pytest.mark.integration
def test_the_build_loads_without_importing_numba(aot):
    probe = ("import sys; from common.kernels import compiled; from common.model import policies, belief, target_learning; "
             "print(compiled.KIND, 'numba' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True)
    assert proc.stdout.split() == ["aot", "False"]
    forced = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=True,
                            env={**os.environ, "MTS_KERNELS": "jit"})
    assert forced.stdout.split() == ["jit", "True"]


class _Recording:
    """The just-in-time kernels, keeping a copy of every call's arguments."""

    def __init__(self):
        self.calls: list[tuple[str, tuple]] = []

    def __getattr__(self, name):
        kernel = getattr(_JIT, name)

        def call(*args):
            self.calls.append((name, tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)))
            return kernel(*args)

        return call


@pytest.mark.integration
def test_every_kernel_call_of_a_run_is_bit_identical(aot, portable, monkeypatch):
    recording = _Recording()
    for module, attribute in ((policies, "kernel"), (belief, "kernels"), (target_learning, "kernels"),
                              (warmup, "kernel")):
        monkeypatch.setattr(module, attribute, recording)
    monkeypatch.setattr(warmup, "KERNEL_KIND", "jit")
    # the warm-up (every kernel, the lookahead with both expectations) runs inside the recording whatever this
    # process ran before: an earlier in-process run that warmed the just-in-time kernels left this run's own
    # lookahead calls all Monte Carlo, and the test then failed for its history
    monkeypatch.setattr(warmup, "_WARM", set())
    # two sensor types, neighbours overlapping: exact and Monte Carlo expectations both occur
    config = load(None, overrides=[
        "grid=[7,7]", "max_steps=25", "alpha=1e-6", "searchers.count=3",
        'searchers.each=[{id=0,pd=0.8,pf=0.1},{id=1,pd=0.9,pf=0.2},{id=2,pd=0.8,pf=0.1}]', "lookahead.max_outcomes=600",
        "training.episodes=2", "training.steps=5", "training.belief_points=11",
    ])
    value = target_value(config, quiet=True)
    warmup.warm_up()  # as mts sim does before its first step
    for _ in Simulation(config, value).records():
        pass
    names = {name for name, _ in recording.calls}
    assert names == set(compiled.KERNEL_NAMES)
    mc = [args[15] for name, args in recording.calls if name == "second_kernel"]
    assert any(m.any() for m in mc) and any(not m.all() for m in mc)
    for name, args in recording.calls:
        expected = getattr(_JIT, name)(*args)
        assert np.array_equal(getattr(aot, name)(*args), expected), name
        for module in portable.values():  # x86-64-v3's and v2's code, this CPU's values
            assert np.array_equal(getattr(module, name)(*args), expected), name


@pytest.mark.integration
def test_sim_traces_are_byte_identical_with_either_kernels(aot, tmp_path):
    runs = {}
    for kind in ("aot", "jit"):
        env = {**os.environ, "MTS_KERNELS": kind}
        proc = _mts("sim", "--out", str(tmp_path / kind), "--set", "max_steps=40", "--set", "alpha=1e-6", env=env)
        assert proc.returncode == 0, proc.stderr
        runs[kind] = [line for line in (tmp_path / kind / "trace.jsonl").read_text().splitlines() if '"step"' in line]
    assert len(runs["aot"]) == 40
    assert runs["aot"] == runs["jit"]


def test_a_build_of_other_kernels_or_a_damaged_one_is_not_loaded(tmp_path, monkeypatch):
    monkeypatch.setenv("MTS_KERNEL_DIR", str(tmp_path / "kernels"))
    key = compiled.build_key()
    sources = compiled._SOURCES
    for i, source in enumerate(sources):  # an edit of any kernel module makes another key
        edited = tmp_path / source.name
        edited.write_bytes(source.read_bytes() + b"\n# edited\n")
        monkeypatch.setattr(compiled, "_SOURCES", (*sources[:i], edited, *sources[i + 1:]))
        assert compiled.build_key() != key, source.name
    monkeypatch.setattr(compiled, "_SOURCES", sources)
    assert compiled.build_key() == key
    path = compiled.build_path()
    assert compiled._load_built() is None  # none built in this cache
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an extension module")
    assert compiled._load_built() is None


@pytest.mark.integration
def test_an_unwritable_cache_is_one_line_and_exit_code_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be")
    proc = _mts("build-kernels", env={**os.environ, "MTS_KERNEL_DIR": str(blocker / "kernels")})
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1
    assert "mts build-kernels: cannot write the ahead-of-time kernels to" in proc.stderr


@pytest.mark.integration
def test_without_numba_the_portable_build_of_this_cpus_level_loads(portable, monkeypatch, tmp_path):
    """As in the docker image's run stage: numba not installed, so only a portable build can be loaded."""
    monkeypatch.setattr(compiled, "numba_installed", lambda: False)
    level = compiled.portable_cpu()
    assert level in compiled.PORTABLE_CPUS  # this machine has one of them (x86-64 with SSE4.2 at least)
    assert compiled._load_built().__name__ == portable[level].__name__
    monkeypatch.setenv("MTS_KERNEL_DIR", str(tmp_path / "kernels"))  # none there: no kernels, and why, in one line
    with pytest.raises(compiled.KernelBuildError, match="numba is not installed and there is no portable build"):
        compiled._select()
