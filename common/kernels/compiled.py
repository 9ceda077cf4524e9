"""The exported kernels of :mod:`common.kernels`, compiled ahead of time where that has been done.

The model modules call the kernels through :data:`kernels` (``kernels.second_kernel(...)``).
It is one of two things, chosen when this module is imported:

- the **ahead-of-time** build: a C extension that ``numba.pycc`` compiled from the
  same functions (:func:`build`; ``bash scripts/setup.sh`` and ``mts run`` build it,
  ``mts build-kernels`` does it by hand). Loading it takes about a millisecond and
  does not import numba. Importing numba and loading its cached kernels takes about
  0.8 s of CPU per process, and ``mts run`` starts five processes on a two-core
  machine at once: this is most of its start-up.
- otherwise numba's just-in-time dispatchers (:func:`jit_kernels`), which compile
  on first use or load numba's on-disk cache.

A build is one of two kinds. **This machine's** (``mts build-kernels``) is for this
CPU (its model and features), as the just-in-time kernels are. The **portable** builds
(``mts build-kernels --portable``) are for the x86-64 levels of :data:`PORTABLE_CPUS`:
v3 (AVX2 and FMA, the servers since about 2015) and v2 (every x86-64 since 2009, the small
boards of robots too). They are the docker image's, made in its builder stage, which has
the C compiler, and loaded in the run stage, which has no numba (docker/Dockerfile): the
highest level this CPU has. Where numba is installed, only this machine's build is
loaded; where it is not, only a portable one (there is nothing else to fall back to).
All are the same LLVM code of the same functions with no fast-math, so no CPU changes a
value: LLVM then neither reorders floating-point operations nor fuses them into FMAs, and
the other calls (``log``, ``exp``) go to the same C library. A test checks that they all
give bit-identical values and traces.

The build is stored under ``$MTS_CACHE_DIR/kernels`` (``~/.cache/mts/kernels``; ``$MTS_KERNEL_DIR`` if set),
named by a key over everything its machine code depends on: the source of
every module of ``common/kernels/``, the numpy version, and for this machine's
build the Python, numba and llvmlite versions and this CPU (model and feature
flags), for a portable build the Python ABI and its level (numba is not there to be
upgraded under it). A build for another key is never loaded,
so editing the kernels or moving the cache to another machine falls back to the
just-in-time kernels until :func:`build` runs again. ``MTS_KERNELS=jit`` forces
the just-in-time kernels (used by the equality test).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.machinery
import importlib.util
import logging
import os
import sys
import sysconfig
import time
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np

from common.errors import MtsError

_log = logging.getLogger("mts.kernels")

# The exported kernels, in build order, and the module of :mod:`common.kernels` that defines each.
MODULES = {"immediate_kernel": "lookahead", "outcome_counts": "lookahead", "second_kernel": "lookahead",
           "kl_sum_kernel": "score", "transition_kernel": "prediction", "score_kernel": "score"}
KERNEL_NAMES = tuple(MODULES)
_F2, _I2 = "f8[:,::1]", "i8[:,::1]"
# The exported signatures: the argument types the callers in common.model.policies and common.model.belief pass.
SIGNATURES = {
    "immediate_kernel": f"f8[::1]({_F2}, i8, i8, i8, i8, i8, i8, i8, i8, {_I2}, {_I2}, {_F2})",
    "outcome_counts": f"i8[::1](i8, i8, i8, i8, i8, i8, i8, i8, {_I2}, {_I2}, {_I2}, {_F2}, i8)",
    "second_kernel": (f"f8[::1]({_F2}, {_F2}, i8, i8, i8, i8, i8, i8, i8, i8, i8, {_I2}, {_I2}, {_I2}, {_F2}, "
                      f"b1[::1], {_F2})"),
    "kl_sum_kernel": f"f8[::1]({_F2}, f8)",
    "transition_kernel": "f8[:,:,::1](f8[:,::1], f8[:,:,::1], f8[:,:,::1], b1[:,:,::1], b1, f8)",
    "score_kernel": f"f8[::1]({_F2}, f8[:,:,::1], f8[:,:,::1], b1[:,:,::1], b1, f8, f8[::1], {_F2}, f8[::1], f8)",
}
_SOURCES = tuple(sorted(Path(__file__).parent.glob("*.py")))  # every kernel module (and this build's settings)
# The portable builds' CPUs (LLVM's x86-64 levels), best first, each with the /proc/cpuinfo flags it needs. v2's
# kernels take about 1.5 x v3's, and v3's as long as this machine's build (docs/performance.md, "The image").
PORTABLE_CPUS = {"x86-64-v3": {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"},
                 "x86-64-v2": {"cx16", "popcnt", "sse4_1", "sse4_2", "ssse3"}}


class KernelBuildError(MtsError):
    """The ahead-of-time build failed (no C compiler, say); the just-in-time kernels still work."""


def cache_root() -> Path:
    """The project's cache folder: ``$MTS_CACHE_DIR``, else ``~/.cache/mts``."""
    return Path(os.environ.get("MTS_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "mts"))


def kernel_dir() -> Path:
    """Where the builds live: ``$MTS_KERNEL_DIR``, else ``kernels`` in :func:`cache_root`. (Builds are keyed by
    their source, so they are never stale; the tests keep one kernel folder while each test's cache is new.)"""
    return Path(os.environ.get("MTS_KERNEL_DIR") or cache_root() / "kernels")


def _cpu_identity() -> str:
    """This CPU's model name and feature flags (the build uses every feature the CPU has)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as info:
            lines = [line for line in info if line.startswith(("model name", "flags", "vendor_id"))]
    except OSError:
        import platform

        return platform.processor() or platform.machine()
    return "".join(sorted(set(lines)))


def numba_installed() -> bool:
    """numba can be imported here (it is not, in the docker image's run stage)."""
    return importlib.util.find_spec("numba") is not None


def portable_cpu() -> str | None:
    """The best level of :data:`PORTABLE_CPUS` this CPU has (None: none, or no ``/proc/cpuinfo``)."""
    flags = {flag for line in _cpu_identity().splitlines() if line.startswith("flags") for flag in line.split()}
    return next((cpu for cpu, needs in PORTABLE_CPUS.items() if needs <= flags), None)


def build_key(*, cpu: str = "host") -> str:
    """The key of the build for ``cpu`` ("host": this machine's; or a level of :data:`PORTABLE_CPUS`) of this
    source (hex, 16 digits)."""
    parts = [*(path.read_bytes() for path in _SOURCES), np.__version__.encode()]
    if cpu != "host":  # the extension's ABI is the Python minor version's: the image's two stages may differ in a patch
        parts += [sysconfig.get_config_var("EXT_SUFFIX").encode(), cpu.encode()]
    else:
        parts += [sys.version.encode(), _cpu_identity().encode()]
        for package in ("numba", "llvmlite"):  # their version files, found without importing them
            spec = importlib.util.find_spec(package)  # (importlib.metadata takes 40 ms, numba 0.25 s)
            version_file = Path(spec.origin).with_name("_version.py") if spec and spec.origin else None
            parts.append(version_file.read_bytes() if version_file and version_file.is_file() else b"-")
    digest = hashlib.sha256()
    for part in parts:
        digest.update(len(part).to_bytes(8, "little") + part)
    return digest.hexdigest()[:16]


def _module_name(key: str) -> str:
    return f"mts_kernels_{key}"


def build_path(key: str | None = None, *, cpu: str = "host") -> Path:
    """Where the build of ``key`` (default: the build for ``cpu``, see :func:`build_key`) lives."""
    key = key or build_key(cpu=cpu)
    return kernel_dir() / (_module_name(key) + sysconfig.get_config_var("EXT_SUFFIX"))


def jit_forced() -> bool:
    """``MTS_KERNELS=jit``: use numba's just-in-time kernels even where an ahead-of-time build exists."""
    return os.environ.get("MTS_KERNELS", "").lower() == "jit"


def _load_built(*, cpu: str | None = None) -> ModuleType | None:
    """The build for ``cpu``, loaded; by default this machine's where numba is installed, else the portable one
    of :func:`portable_cpu`."""
    if jit_forced():
        return None
    cpu = cpu or ("host" if numba_installed() else portable_cpu())
    if cpu is None:
        return None
    key = build_key(cpu=cpu)
    path = build_path(key)
    if not path.is_file():
        return None
    name = _module_name(key)
    loader = importlib.machinery.ExtensionFileLoader(name, str(path))
    spec = importlib.util.spec_from_file_location(name, path, loader=loader)
    try:
        module = importlib.util.module_from_spec(spec)
        loader.exec_module(module)
    except ImportError:  # a damaged file or another numpy ABI: the just-in-time kernels do the same work
        return None
    return module


def build(*, quiet: bool = False, cpu: str = "host") -> Path:
    """Compile the kernels ahead of time for ``cpu`` (this machine's, or a level of :data:`PORTABLE_CPUS`), once
    per :func:`build_key` (about 20 s).

    Idempotent, and safe when several processes call it at once (a file lock; the
    file appears atomically). Returns the build's path. Raises
    :class:`KernelBuildError` if numba cannot build (the just-in-time kernels are
    then used, as before). Where numba is not installed the portable build is the
    only one there can be: its path if it is there, else that error.
    """
    import fcntl
    import tempfile

    if not numba_installed():
        path = build_path(cpu=portable_cpu() or "x86-64-v2")
        if path.is_file():
            return path
        raise KernelBuildError(f"numba is not installed, so no kernels can be built here, and {path} is not there")
    path = build_path(cpu=cpu)
    if path.is_file():
        return path
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.parent / ".build.lock", "a")  # noqa: SIM115 - held for the whole build
    except OSError as exc:
        raise KernelBuildError(f"cannot write the ahead-of-time kernels to {path.parent}: {exc}") from exc
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file():  # another process built it while this one waited
            return path
        if not quiet:
            _log.info("compiling the kernels ahead of time for this machine (once, a minute or so) ...")
        start = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix=".build-", dir=path.parent) as tmp:
            _compile(Path(tmp), _module_name(build_key(cpu=cpu)), cpu)
            built = Path(tmp) / path.name
            if not built.is_file():
                raise KernelBuildError(f"the ahead-of-time kernel build left no {built.name}")
            os.replace(built, path)
        if not quiet:
            _log.info("kernels compiled in %.1f s: %s", time.perf_counter() - start, path)
    return path


def _compile(out_dir: Path, module_name: str, cpu: str) -> None:
    """Build in a child process whose numba cache is new (in ``out_dir``, deleted with it). numba checks a
    cached function against its own file only: a cache made before an edit of a module it inlines
    (``logarithm``, ``entropy`` ...) would otherwise be compiled into the build."""
    import subprocess

    env = {**os.environ, "NUMBA_CACHE_DIR": str(out_dir / "numba-cache"), "MTS_KERNELS": "jit"}
    code = "import sys; from common.kernels.compiled import _compile_child; _compile_child(*sys.argv[1:])"
    proc = subprocess.run([sys.executable, "-c", code, str(out_dir), module_name, cpu], env=env, capture_output=True,
                          text=True, check=False)
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines()
        raise KernelBuildError(lines[-1] if lines else f"the ahead-of-time kernel build exited with {proc.returncode}")


def _compile_child(out_dir: str, module_name: str, cpu: str) -> None:
    """:func:`_compile`'s child: the build, or its error as one line on stderr and exit code 2."""
    try:
        _compile_here(Path(out_dir), module_name, cpu)
    except KernelBuildError as exc:
        print(exc, file=sys.stderr)
        raise SystemExit(2) from exc


def _compile_here(out_dir: Path, module_name: str, cpu: str) -> None:
    import warnings

    jit = jit_kernels()

    try:
        from numba.core.errors import NumbaPendingDeprecationWarning
        from numba.pycc import CC
    except ImportError as exc:  # numba plans to move pycc out of numba
        raise KernelBuildError(f"this numba cannot compile ahead of time: {exc}") from exc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)  # pycc's notice that it may move
        cc = CC(module_name)
    cc.output_dir = str(out_dir)
    cc.target_cpu = cpu  # "host": as the just-in-time kernels; or a level of PORTABLE_CPUS
    cc.verbose = False
    for name in KERNEL_NAMES:
        cc.export(name, SIGNATURES[name])(getattr(jit, name).py_func)
    try:
        cc.compile()
    except Exception as exc:  # numba and distutils raise many kinds; one error names it
        raise KernelBuildError(f"ahead-of-time kernel build failed: {type(exc).__name__}: {exc}") from exc


def jit_kernels() -> SimpleNamespace:
    """numba's just-in-time dispatchers of the exported kernels, by name (as the attributes of a build).

    Imports numba (0.8 s of CPU), which loading a build does not."""
    modules = {name: importlib.import_module(f"common.kernels.{name}") for name in dict.fromkeys(MODULES.values())}
    return SimpleNamespace(**{name: getattr(modules[module], name) for name, module in MODULES.items()})


def _select() -> tuple[ModuleType | SimpleNamespace, str]:
    built = _load_built()
    if built is not None:
        return built, "aot"
    if not numba_installed() and not jit_forced():
        cpu = portable_cpu()
        where = build_path(cpu=cpu) if cpu else f"this CPU has none of the levels {', '.join(PORTABLE_CPUS)}"
        raise KernelBuildError(f"no kernels: numba is not installed and there is no portable build ({where}; "
                               "mts build-kernels --portable makes them where numba is)")
    return jit_kernels(), "jit"


kernels, KIND = _select()  # KIND: "aot" (ahead of time) or "jit"
