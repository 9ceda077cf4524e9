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


def impurities(source: str, *, name: str) -> list[str]:
    """What makes the module ``source`` impure: each import of an edge library or an I/O module, and each
    call of an I/O builtin or method, one line each (none: it is pure)."""
    tree = ast.parse(source, filename=name)
    found = []
    for imported in imported_names(tree):
        root = imported.split(".")[0]
        if root in EDGE_LIBRARIES:
            found.append(f"{name} imports {imported}")
        elif root in IO_MODULES:
            found.append(f"{name} imports {imported} (I/O)")
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        if isinstance(node.func, ast.Name) and node.func.id in IO_CALLS:
            found.append(f"{name}:{node.lineno} calls {node.func.id}")
        if isinstance(node.func, ast.Attribute) and node.func.attr in IO_METHODS:
            found.append(f"{name}:{node.lineno} calls .{node.func.attr} (I/O)")
    return found


@pytest.mark.parametrize("module", MODEL_MODULES)
def test_model_module_is_pure(module):
    assert impurities((MODEL_DIR / f"{module}.py").read_text(), name=f"common/model/{module}.py") == []


@pytest.mark.parametrize(("source", "found"), [
    ("import numpy as np\ndef f(a, path):\n    np.save(path, a)\n", ["m.py:3 calls .save (I/O)"]),
    ("from pathlib import Path\n", ["m.py imports pathlib (I/O)"]),
    ("import os.path\n", ["m.py imports os.path (I/O)"]),
    ("import zenoh\n", ["m.py imports zenoh"]),
    ("from rerun.blueprint import Blueprint\n", ["m.py imports rerun.blueprint"]),
    ("def f():\n    print('x')\n", ["m.py:2 calls print"]),
    ("def f(p):\n    return open(p).read()\n", ["m.py:2 calls open"]),
    ("def f(p, s):\n    p.write_text(s)\n", ["m.py:2 calls .write_text (I/O)"]),
    ("import numpy as np\ndef f(a):\n    return np.sum(a)\n", []),
])
def test_the_io_check_catches_io(source, found):
    """The scan the model modules pass finds each kind of I/O in a module that has it (so it can fail at all),
    and nothing in one that has none."""
    assert impurities(source, name="m.py") == found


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
