#!/usr/bin/env bash
# Container entry point, as sonia-deploy's: the vehicle comes from AUV=AUV8|AUV7|LOCAL (LOCAL uses LOCAL_AUV;
# the rule is proc_control.config.vehicle_from_environment); ROS_MASTER_URI and ROS_IP are honoured by the
# ROS 1 transport. Arguments are passed to `proc_control run`.
#   SIM_SCENARIO=simulation1  run against the simulator's plant instead of the sensors
#   PROC_CONTROL_TRANSPORT    ros1 (default when ROS_MASTER_URI is set) or inproc
set -euo pipefail
PYTHON=${PROC_CONTROL_PYTHON:-python3}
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
