#!/usr/bin/env bash
# Set up a virtual environment in .venv with the project installed (editable).
#   scripts/setup.sh          runtime only
#   scripts/setup.sh test     + test tools, and (as root) the Debian packages of real ROS 1 used as test peers
# The Dockerfile runs this same script: one source of truth for installation.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
VENV=${VENV:-.venv}
# the one list of Debian test packages: first word of each non-comment line
ROS1_DEBS=$(sed -e 's/#.*//' scripts/debian-test-packages.txt | awk 'NF {print $1}' | tr '\n' ' ')

if ! "$PYTHON" -c 'import venv, ensurepip' >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv python3-pip >/dev/null
    else
        echo "setup: $PYTHON lacks venv/ensurepip; install python3-venv" >&2; exit 1
    fi
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip >/dev/null
if [ "${1:-}" = test ]; then
    "$VENV/bin/python" -m pip install -q -e '.[test]'
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        missing=""
        # installed, not only known: dpkg -s also succeeds for a removed package whose config files remain ("rc")
        for p in $ROS1_DEBS; do
            [ "$(dpkg-query -W -f='${db:Status-Status}' "$p" 2>/dev/null)" = installed ] || missing="$missing $p"
        done
        if [ -n "$missing" ]; then
            echo "setup: installing the Debian test packages (real ROS 1 peers, chromium):$missing" >&2
            apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $missing >/dev/null
        fi
    elif [ "${CI:-}" = true ]; then
        echo "setup: CI=true needs the ROS 1 Debian packages ($ROS1_DEBS); run as root" >&2; exit 1
    else
        echo "setup: not root: ROS 1 interoperability tests will skip unless $ROS1_DEBS are installed" >&2
    fi
else
    "$VENV/bin/python" -m pip install -q -e .
fi
