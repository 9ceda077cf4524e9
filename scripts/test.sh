#!/usr/bin/env bash
# Create the environment (.venv) and run the whole test suite. This is the README's test command.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
# the linter first (configured in pyproject.toml): seconds, and a lint error fails the run
.venv/bin/ruff check --quiet .
export MTS_CACHE_DIR="${MTS_CACHE_DIR:-$PWD/.cache/mts}"
# the kernels ahead of time (common/kernels/compiled.py); without them every process compiles just in time
.venv/bin/mts build-kernels --quiet || echo "warning: no ahead-of-time kernels; the just-in-time ones are used" >&2
.venv/bin/python -m pytest -q "$@"
