#!/usr/bin/env bash
# Set everything up and run the whole test suite (lint and type check first). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh test
.venv/bin/python -m ruff check .
.venv/bin/python -m mypy  # scope and per-package strictness: [tool.mypy] in pyproject.toml
exec .venv/bin/python -m pytest -q "$@"
