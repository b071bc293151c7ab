#!/usr/bin/env bash
# Set everything up and run the whole test suite (lint first). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh test
.venv/bin/python -m ruff check .
exec .venv/bin/python -m pytest -q "$@"
