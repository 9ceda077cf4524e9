"""The model modules of common/ are pure (DESIGN.md 2): no zenoh, no rerun, no print."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import common

MODEL_MODULES = ("geometry", "belief", "strategies", "policies", "target_learning", "detection", "rng", "agents",
                 "sim", "config", "errors")
EDGE_LIBRARIES = ("zenoh", "rerun")
ROOT = Path(common.__file__).parent


def imported_names(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "__import__":
            names += [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
    return names


@pytest.mark.parametrize("module", MODEL_MODULES)
def test_model_module_is_pure(module):
    tree = ast.parse((ROOT / f"{module}.py").read_text(), filename=f"{module}.py")
    for name in imported_names(tree):
        assert name.split(".")[0] not in EDGE_LIBRARIES, f"common/{module}.py imports {name}"
        assert name.split(".")[0] not in ("importlib",), f"common/{module}.py imports dynamically ({name})"
    prints = [n.lineno for n in ast.walk(tree)
              if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id == "print"]
    assert not prints, f"common/{module}.py calls print on lines {prints}"


def test_importing_the_model_loads_no_edge_library():
    """Also transitively: importing every model module pulls in neither zenoh nor rerun."""
    code = (
        "import sys\n"
        + "".join(f"import common.{m}\n" for m in MODEL_MODULES)
        + f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {EDGE_LIBRARIES!r})\n"
        + "print(','.join(bad))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""
