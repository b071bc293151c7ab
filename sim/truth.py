"""The true state of a simulated run: where a scenario starts, and its nav_msgs/Odometry message (``sim_truth``,
as SONIA's /proc_nav/auv_states: NED pose, body twist)."""

from __future__ import annotations

from typing import Any

import numpy as np

from proc_control.messages.convert import ros_quat_fields, stamp_fields
from proc_control.model import VehicleModel
from proc_control.model.buoyancy import floating_depth
from proc_control.model.quaternion import quat_from_euler
from proc_control.model.state import N_STATES, POSITION, QUATERNION
from sim.scenario import Scenario

TRUTH_FRAME = 'ned'
TRUTH_CHILD_FRAME = 'base_link'


def initial_state(scenario: Scenario, model: VehicleModel) -> np.ndarray:
    """The plant's x0: the scenario's start pose, at rest (at the floating depth of the bounded-buoyancy plant
    when the scenario starts at the surface)."""
    roll, pitch, yaw = np.radians(scenario.start.orientation_deg)
    x0 = np.zeros(N_STATES)
    x0[POSITION] = scenario.start.position
    if scenario.start.at_surface:
        x0[2] = floating_depth(model)
    x0[QUATERNION] = quat_from_euler(float(roll), float(pitch), float(yaw))
    return x0


def truth_classes(types: Any) -> dict[str, Any]:
    """The message classes of the truth message, looked up once (it is built at the truth rate)."""
    return {
        n.split('/')[-1]: types.cls(n)
        for n in ('nav_msgs/Odometry', 'std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/Pose',
                  'geometry_msgs/Point', 'geometry_msgs/Quaternion', 'geometry_msgs/Twist', 'geometry_msgs/Vector3',
                  'geometry_msgs/PoseWithCovariance', 'geometry_msgs/TwistWithCovariance',
                  'geometry_msgs/WrenchStamped', 'geometry_msgs/Wrench')
    }  # fmt: skip


def _stamp(c: dict[str, Any], t: float) -> Any:
    """builtin_interfaces/Time of t (s) from the cached class (`stamp_fields` refuses t < 0)."""
    return c['Time'](**stamp_fields(t))


def truth_message(classes: dict[str, Any], t: float, x: np.ndarray) -> Any:
    """nav_msgs/Odometry of the true state, as /proc_nav/auv_states: NED pose, body twist; ``classes`` from
    :func:`truth_classes`."""
    c = classes
    stamp = _stamp(c, t)
    v = x.tolist()
    pose = c['Pose'](
        position=c['Point'](x=v[0], y=v[1], z=v[2]), orientation=c['Quaternion'](**ros_quat_fields(v[QUATERNION]))
    )
    twist = c['Twist'](linear=c['Vector3'](x=v[7], y=v[8], z=v[9]), angular=c['Vector3'](x=v[10], y=v[11], z=v[12]))
    return c['Odometry'](
        header=c['Header'](seq=0, stamp=stamp, frame_id=TRUTH_FRAME),
        child_frame_id=TRUTH_CHILD_FRAME,
        pose=c['PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=c['TwistWithCovariance'](twist=twist, covariance=np.zeros(36)),
    )


def wrench_message(classes: dict[str, Any], t: float, tau: np.ndarray) -> Any:
    """geometry_msgs/WrenchStamped of a body-frame generalized force τ (X, Y, Z in N, K, M, N in N·m) at time t;
    ``classes`` from :func:`truth_classes` (it is built at the truth rate)."""
    c = classes
    v = tau.tolist()
    return c['WrenchStamped'](
        header=c['Header'](seq=0, stamp=_stamp(c, t), frame_id=TRUTH_CHILD_FRAME),
        wrench=c['Wrench'](force=c['Vector3'](x=v[0], y=v[1], z=v[2]), torque=c['Vector3'](x=v[3], y=v[4], z=v[5])),
    )
