#!/usr/bin/env bash
# Container entry point, as sonia-deploy's: AUV=AUV8|AUV7|LOCAL (LOCAL uses LOCAL_AUV) picks the vehicle;
# ROS_MASTER_URI and ROS_IP are honoured by the ROS 1 transport. Arguments are passed to `proc_control run`.
#   SIM_SCENARIO=simulation1  run against the simulator's plant instead of the sensors
#   PROC_CONTROL_TRANSPORT    ros1 (default when ROS_MASTER_URI is set) or inproc
set -euo pipefail
PYTHON=${PROC_CONTROL_PYTHON:-python3}
auv=${AUV:-LOCAL}
if [ "$auv" = LOCAL ]; then
    auv=${LOCAL_AUV:-AUV8}
fi
case "${auv^^}" in
    AUV8) vehicle=auv8 ;;
    AUV7) vehicle=auv7 ;;
    *) echo "entrypoint: AUV must be AUV8, AUV7 or LOCAL (with LOCAL_AUV=AUV8|AUV7), got '${AUV:-}'" >&2; exit 2 ;;
esac
if [ -n "${ROS_MASTER_URI:-}" ]; then
    transport=${PROC_CONTROL_TRANSPORT:-ros1}
else
    transport=${PROC_CONTROL_TRANSPORT:-inproc}
fi
args=(run --vehicle "$vehicle" --transport "$transport")
if [ -n "${SIM_SCENARIO:-}" ]; then
    args+=(--sim "$SIM_SCENARIO")
fi
echo "entrypoint: proc_control for $vehicle, transport $transport, ROS_MASTER_URI=${ROS_MASTER_URI:-unset}, ROS_IP=${ROS_IP:-unset}" >&2
exec "$PYTHON" -m proc_control "${args[@]}" "$@"
