#!/usr/bin/env bash
# Create the environment (.venv) with mts installed; prints how to activate it.
set -euo pipefail
cd "$(dirname "$0")/.."
python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
echo "ready: . .venv/bin/activate   (then: mts --help)"
