#!/usr/bin/env bash
# Create the environment (.venv) with mts installed; prints how to activate it.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
# the kernels ahead of time for this machine (common/kernels/compiled.py); without them every process compiles just in time
.venv/bin/mts build-kernels || echo "warning: no ahead-of-time kernels; the just-in-time ones are used" >&2
echo "ready: . .venv/bin/activate   (then: mts --help)"
