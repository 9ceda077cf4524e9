"""The model of common/model/ is pure (docs/ARCHITECTURE.md, "Code map"): no zenoh, no rerun, no I/O."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import common.model

MODEL_DIR = Path(common.model.__file__).parent
MODEL_MODULES = sorted(p.stem for p in MODEL_DIR.glob("*.py") if p.stem != "__init__")
EDGE_LIBRARIES = ("zenoh", "rerun")
# modules whose only use is I/O (files, processes, sockets, the interpreter's streams) or loading code
IO_MODULES = ("os", "io", "sys", "pathlib", "shutil", "tempfile", "fcntl", "subprocess", "socket", "importlib",
              "glob", "pickle", "csv", "logging", "urllib", "http", "multiprocessing", "threading")
IO_CALLS = ("print", "open", "input", "exec", "eval", "__import__", "breakpoint")
IO_METHODS = ("save", "savez", "savez_compressed", "load", "loadtxt", "savetxt", "genfromtxt", "tofile", "fromfile",
              "read_text", "write_text", "read_bytes", "write_bytes", "mkdir", "unlink", "touch", "dump")


def imported_names(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


def test_the_model_modules_are_found():
    assert {"agents", "belief", "config", "geometry", "policies", "sim", "target_learning"} <= set(MODEL_MODULES)


@pytest.mark.parametrize("module", MODEL_MODULES)
def test_model_module_is_pure(module):
    tree = ast.parse((MODEL_DIR / f"{module}.py").read_text(), filename=f"{module}.py")
    for name in imported_names(tree):
        root = name.split(".")[0]
        assert root not in EDGE_LIBRARIES, f"common/model/{module}.py imports {name}"
        assert root not in IO_MODULES, f"common/model/{module}.py imports {name} (I/O)"
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        if isinstance(node.func, ast.Name):
            assert node.func.id not in IO_CALLS, f"common/model/{module}.py:{node.lineno} calls {node.func.id}"
        if isinstance(node.func, ast.Attribute):
            assert node.func.attr not in IO_METHODS, \
                f"common/model/{module}.py:{node.lineno} calls .{node.func.attr} (I/O)"


def test_the_io_check_catches_io():
    """The check above would fail on a module that writes a file (so it can fail at all)."""
    tree = ast.parse("import numpy as np\ndef f(a, path):\n    np.save(path, a)\n")
    calls = [n.func.attr for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)]
    assert set(calls) & set(IO_METHODS)


@pytest.mark.integration
def test_importing_the_model_loads_no_edge_library():
    """Also transitively: importing every model module pulls in neither zenoh nor rerun."""
    code = (
        "import sys\n"
        + "".join(f"import common.model.{m}\n" for m in MODEL_MODULES)
        + f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {EDGE_LIBRARIES!r})\n"
        + "print(','.join(bad))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""
