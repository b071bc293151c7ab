#!/usr/bin/env bash
# Set everything up and run the main job: the closed-loop simulation of seed §10.1 (submerge 1 m, turn 90°, advance 2 m).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
OUT=${OUT:-out/simulation1}
if .venv/bin/python -c 'import sim.cmd_run' 2>/dev/null; then
    exec .venv/bin/python -m sim run simulation1 --vehicle auv8 --out "$OUT" "$@"
fi
exec .venv/bin/python -m proc_control analyze --vehicle auv8 "$@"
