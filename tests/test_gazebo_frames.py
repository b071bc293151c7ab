"""Gazebo bridge (seed Tableau 16): the NED pose and body twist become Gazebo's ENU/FLU pose and world twist."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types, quat_from_ros
from proc_control.model import euler_from_quat, quat_from_euler, rotation_matrix
from proc_control.model.quaternion import enu_from_ned, pose_enu_flu, pose_ned_frd, twist_enu
from proc_control.node import ControlNode, NodeOptions

DEG = math.pi / 180


def test_known_poses() -> None:
    # facing east in NED (yaw 90°) is facing east in ENU: yaw 0°; 1 m deep is z = −1 m
    p, q = pose_enu_flu([2.0, 3.0, 1.0], quat_from_euler(0.0, 0.0, 90 * DEG))
    np.testing.assert_allclose(p, [3.0, 2.0, -1.0])
    np.testing.assert_allclose(euler_from_quat(q), [0.0, 0.0, 0.0], atol=1e-12)
    # facing north (yaw 0° NED) is yaw 90° ENU; facing west (−90°) is 180°
    np.testing.assert_allclose(euler_from_quat(pose_enu_flu([0, 0, 0], quat_from_euler(0, 0, 0))[1]), [0, 0, 90 * DEG])
    yaw = euler_from_quat(pose_enu_flu([0, 0, 0], quat_from_euler(0, 0, -90 * DEG))[1])[2]
    assert abs(abs(yaw) - math.pi) < 1e-12
    # nose up (pitch +10° NED, z down) is pitch −10° in ENU/FLU (y left); starboard down stays roll +0.2 (left up)
    np.testing.assert_allclose(
        euler_from_quat(pose_enu_flu([0, 0, 0], quat_from_euler(0.2, 10 * DEG, 90 * DEG))[1]), [0.2, -10 * DEG, 0.0],
        atol=1e-12,
    )  # fmt: skip
    # the body axes, seen in the world: forward stays forward, starboard becomes −left, down becomes −up
    q_ned = quat_from_euler(0.3, -0.4, 1.1)
    R_ned, R_enu = rotation_matrix(q_ned), rotation_matrix(pose_enu_flu([0, 0, 0], q_ned)[1])
    for body_frd, body_flu in (([1, 0, 0], [1, 0, 0]), ([0, 1, 0], [0, -1, 0]), ([0, 0, 1], [0, 0, -1])):
        np.testing.assert_allclose(R_enu @ body_flu, enu_from_ned(R_ned @ body_frd), atol=1e-12)


def test_round_trip_and_twist() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        p = rng.normal(size=3)
        back_p, back_q = pose_ned_frd(*pose_enu_flu(p, q))
        np.testing.assert_allclose(back_p, p, atol=1e-12)
        np.testing.assert_allclose(back_q, q if q[0] >= 0 else -q, atol=1e-12)
    # heading east (yaw 90° NED) at 0.5 m/s forward and sinking 0.1 m/s: world ENU velocity (0.5, 0, −0.1);
    # a yaw rate of +0.2 rad/s NED (turning right, clockwise from above) is −0.2 rad/s about ENU's up axis
    lin, ang = twist_enu(quat_from_euler(0, 0, 90 * DEG), [0.5, 0.0, 0.1], [0.0, 0.0, 0.2])
    np.testing.assert_allclose(lin, [0.5, 0.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(ang, [0.0, 0.0, -0.2], atol=1e-12)
    with pytest.raises(ValueError, match='shape'):
        pose_enu_flu([0, 0], [1, 0, 0, 0])


def test_node_sends_gazebo_the_enu_pose_on_the_bus() -> None:
    """The gazebo_bridge publishes /gazebo/set_model_state from the estimate, in Gazebo's frames."""
    types, topics, cfg = default_types(), TopicMap.default(), load_vehicle('auv8')
    bus = Bus(types, SimClock(0.0))
    node = ControlNode(cfg, bus, topics, NodeOptions(gazebo_bridge=True))
    got: list = []
    bus.subscribe(topics.name('gazebo_model_state'), 'gazebo_msgs/ModelState', got.append, queue_size=None)
    q = quat_from_euler(0.0, 0.0, 90 * DEG)
    pose = types.new(
        'geometry_msgs/Pose',
        position=types.new('geometry_msgs/Point', x=4.0, y=-1.0, z=1.0),
        orientation=types.new('geometry_msgs/Quaternion', w=q[0], x=q[1], y=q[2], z=q[3]),
    )
    bus.publish(topics.name('initial_condition'), pose)
    Executor(bus).run_until(0.5)
    node.close()
    assert got, 'no ModelState published'
    m = got[-1]
    assert (m.model_name, m.reference_frame) == ('auv8', 'world')
    p = m.pose.position
    assert (p.x, p.y, p.z) == pytest.approx((-1.0, 4.0, -1.0))
    np.testing.assert_allclose(euler_from_quat(quat_from_ros(m.pose.orientation)), [0, 0, 0], atol=1e-9)
    t = m.twist
    assert [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z] == pytest.approx([0.0] * 6)
