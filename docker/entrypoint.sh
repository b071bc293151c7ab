#!/usr/bin/env bash
# Container entry point, as sonia-deploy's: the vehicle comes from AUV=AUV8|AUV7|LOCAL (LOCAL uses LOCAL_AUV;
# the rule is proc_control.config.vehicle_from_environment); ROS_MASTER_URI and ROS_IP are honoured by the
# ROS 1 transport. Arguments are passed to `proc_control run`.
#   SIM_SCENARIO=simulation1  run against the simulator's plant instead of the sensors
#   PROC_CONTROL_TRANSPORT    ros1 (default when ROS_MASTER_URI is set) or inproc
#   PROC_CONTROL_PYTHON       the Python that has sonia-control installed (the image sets it); without it, the
#                             checkout's .venv (scripts/setup.sh makes it), else python3 if it has the project
set -euo pipefail
if [ -n "${PROC_CONTROL_PYTHON:-}" ]; then
    PYTHON=$PROC_CONTROL_PYTHON
elif [ -x "$(dirname "$0")/../.venv/bin/python" ]; then
    PYTHON=$(dirname "$0")/../.venv/bin/python
elif python3 -c 'import proc_control.cmd_run' >/dev/null 2>&1; then
    PYTHON=python3
else
    echo "entrypoint: no Python with sonia-control installed: set PROC_CONTROL_PYTHON=/path/to/.venv/bin/python," \
        "or run bash scripts/setup.sh in the checkout (it creates .venv next to docker/)" >&2
    exit 2
fi
if [ -n "${ROS_MASTER_URI:-}" ]; then
    transport=${PROC_CONTROL_TRANSPORT:-ros1}
else
    transport=${PROC_CONTROL_TRANSPORT:-inproc}
fi
args=(run --transport "$transport")
if [ -n "${SIM_SCENARIO:-}" ]; then
    args+=(--sim "$SIM_SCENARIO")
fi
echo "entrypoint: proc_control, AUV=${AUV:-unset} LOCAL_AUV=${LOCAL_AUV:-unset}, transport $transport," \
    "ROS_MASTER_URI=${ROS_MASTER_URI:-unset}, ROS_IP=${ROS_IP:-unset}" >&2
exec "$PYTHON" -m proc_control "${args[@]}" "$@"
