"""TrajectoryManager: the buffer the controller reads (horizon, advance, append, clear) and its message inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import default_types
from proc_control.trajectory import Status, TrajectoryManager, Waypoint, generate
from proc_control.trajectory.manager import feasible_limits

CFG = load_vehicle('auv8')
TS = CFG.mpc.ts
P0 = np.array([0.0, 0.0, 1.0])
Q0 = np.array([1.0, 0.0, 0.0, 0.0])
TYPES = default_types()


def _addpose(x: float, y: float, z: float, yaw: float = 0.0, frame: int = 0) -> object:
    return TYPES.new(
        'sonia_common/AddPose',
        position=TYPES.new('geometry_msgs/Point', x=x, y=y, z=z),
        orientation=TYPES.new('geometry_msgs/Vector3', x=0.0, y=0.0, z=yaw),
        frame=frame,
        speed=0,
        fine=0.0,
        rotation=True,
    )


def test_empty_manager() -> None:
    mgr = TrajectoryManager(CFG, ts=TS)
    assert mgr.horizon(10) is None
    assert mgr.is_done and mgr.last_sample is None
    mgr.advance()  # harmless when empty
    assert mgr.horizon(10) is None


def test_horizon_advance_padding_and_done() -> None:
    mgr = TrajectoryManager(CFG, ts=TS)
    status, message = mgr.add_poses(P0, Q0, [_addpose(1.0, 0.0, 1.0)], 0)
    assert status == 0, message
    ref = generate(P0, Q0, [Waypoint((1.0, 0.0, 1.0), rotation=True)], 0, CFG.trajectory, TS).reference()
    p = CFG.mpc.p
    h = mgr.horizon(p)
    assert h.shape == (p, 13)
    np.testing.assert_allclose(h, ref[:p])
    mgr.advance()
    np.testing.assert_allclose(mgr.horizon(p), ref[1 : p + 1])
    for _ in range(len(ref) - 4):
        mgr.advance()
    assert not mgr.is_done
    h = mgr.horizon(p)  # 3 samples left, then padded with the last one
    np.testing.assert_allclose(h[:3], ref[-3:])
    np.testing.assert_allclose(h[3:], np.repeat(ref[-1:], p - 3, axis=0))
    for _ in range(5):
        mgr.advance()
    assert mgr.is_done
    np.testing.assert_allclose(mgr.horizon(p), np.repeat(ref[-1:], p, axis=0))
    np.testing.assert_allclose(mgr.last_sample, ref[-1])
    np.testing.assert_allclose(mgr.last_sample[:3], [1.0, 0.0, 1.0])


def test_trajectory_sent_while_one_runs_is_appended_relative_to_its_end() -> None:
    mgr = TrajectoryManager(CFG, ts=TS)
    mgr.add_poses(P0, Q0, [_addpose(2.0, 0.0, 1.0, 90.0)], 0)
    first = generate(P0, Q0, [Waypoint((2.0, 0.0, 1.0), (0, 0, 90))], 0, CFG.trajectory, TS).reference()
    for _ in range(20):
        mgr.advance()
    # Relative 1 m forward: from the END of the running trajectory (facing east), not from the given start pose.
    status, _ = mgr.add_poses(np.array([9.0, 9.0, 2.0]), Q0, [_addpose(1.0, 0.0, 0.0, 0.0, frame=1)], 0)
    assert status == 0
    np.testing.assert_allclose(mgr.horizon(1)[0], first[20])  # the running one continues where it was
    np.testing.assert_allclose(mgr.last_sample[:3], [2.0, 1.0, 1.0], atol=1e-12)
    steps = 0
    while not mgr.is_done:
        prev = mgr.horizon(1)[0]
        mgr.advance()
        cur = mgr.horizon(1)[0]
        assert np.linalg.norm(cur[:3] - prev[:3]) <= 0.5 * TS * 1.02  # no jump at the junction
        assert np.dot(cur[3:7], prev[3:7]) > 0.99
        steps += 1
    assert steps > len(first) - 20


def test_after_the_end_a_new_trajectory_starts_from_the_given_pose() -> None:
    mgr = TrajectoryManager(CFG, ts=TS)
    mgr.add_poses(P0, Q0, [Waypoint((0.5, 0.0, 1.0))], 0)
    while not mgr.is_done:
        mgr.advance()
    start = np.array([0.4, 0.1, 1.1])
    mgr.add_poses(start, Q0, [Waypoint((1.0, 0.0, 0.0), frame=1)], 0)
    np.testing.assert_allclose(mgr.horizon(1)[0, :3], start)
    np.testing.assert_allclose(mgr.last_sample[:3], [1.4, 0.1, 1.1], atol=1e-12)


@pytest.mark.parametrize(
    'poses, code',
    [
        ([Waypoint((1, 0, 1)), Waypoint((1, 0, 7))], Status.MAX_DEPTH),
        ([Waypoint((1, 0, 1), frame=9)], Status.FRAME),
        ([Waypoint((1, 0, -1))], Status.MAY_SURFACE),
        ([Waypoint((math.nan, 0, 1))], Status.INTERPOLATION),
    ],
)
def test_invalid_input_applies_nothing(poses: list, code: Status) -> None:
    mgr = TrajectoryManager(CFG, ts=TS)
    mgr.add_poses(P0, Q0, [Waypoint((1.0, 0.0, 1.0))], 0)
    mgr.advance()
    before = mgr.horizon(500)
    status, message = mgr.add_poses(P0, Q0, poses, 0)
    assert status == int(code) and message
    np.testing.assert_array_equal(mgr.horizon(500), before)
    empty = TrajectoryManager(CFG, ts=TS)
    assert empty.add_poses(P0, Q0, poses, 0)[0] == int(code)
    assert empty.horizon(3) is None


def test_clear_and_reset_drop_everything() -> None:
    for action in ('clear', 'reset'):
        mgr = TrajectoryManager(CFG)
        mgr.add_poses(P0, Q0, [Waypoint((1.0, 0.0, 1.0))], 0)
        mgr.add_pending(Waypoint((2.0, 0.0, 1.0)))
        getattr(mgr, action)()
        assert mgr.horizon(5) is None and mgr.is_done and mgr.last_sample is None and mgr.pending == ()


def test_seed_flow_add_pose_compute_clear_waypoints() -> None:
    mgr = TrajectoryManager(CFG)
    assert mgr.add_pending(_addpose(1.0, 0.0, 1.0))[0] == 0
    assert mgr.add_pending(_addpose(1.0, 1.0, 1.0))[0] == 0
    assert mgr.add_pending(Waypoint((1.0, 1.0, 1.0), speed=4))[0] == int(Status.SPEED)
    assert len(mgr.pending) == 2
    mgr.clear_waypoints()
    assert mgr.pending == ()
    mgr.add_pending(_addpose(1.0, 0.0, 1.0))
    status, _ = mgr.compute(P0, Q0, 0)
    assert status == 0 and mgr.pending == ()  # generating empties the list, as in the seed
    np.testing.assert_allclose(mgr.last_sample[:3], [1.0, 0.0, 1.0])


def _planner_point(samples: list[tuple[float, float, float, float]]) -> object:
    """A trajectory_msgs/MultiDOFJointTrajectoryPoint as SONIA's planner sends it: one transform per sample."""
    transforms, velocities = [], []
    for x, y, z, yaw in samples:
        q = TYPES.new('geometry_msgs/Quaternion', x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
        transforms.append(
            TYPES.new(
                'geometry_msgs/Transform', translation=TYPES.new('geometry_msgs/Vector3', x=x, y=y, z=z), rotation=q
            )
        )
        lin = TYPES.new('geometry_msgs/Vector3', x=0.1, y=0.0, z=0.0)
        velocities.append(TYPES.new('geometry_msgs/Twist', linear=lin, angular=TYPES.new('geometry_msgs/Vector3')))
    return TYPES.new('trajectory_msgs/MultiDOFJointTrajectoryPoint', transforms=transforms, velocities=velocities)


def test_planner_points_are_buffered_and_survive_the_wire() -> None:
    point = _planner_point([(0.1 * k, 0.0, 1.0, 0.05 * k) for k in range(30)])
    point = TYPES.deserialize(TYPES.serialize(point), 'trajectory_msgs/MultiDOFJointTrajectoryPoint')
    mgr = TrajectoryManager(CFG)
    status, _ = mgr.add_points(point)
    assert status == 0
    h = mgr.horizon(40)
    np.testing.assert_allclose(h[:30, 0], 0.1 * np.arange(30))
    np.testing.assert_allclose(h[:30, 7], 0.1)
    np.testing.assert_allclose(h[30:], np.repeat(h[29:30], 10, axis=0))
    np.testing.assert_allclose(np.linalg.norm(h[:, 3:7], axis=1), 1.0)


def test_planner_points_refused_when_invalid() -> None:
    mgr = TrajectoryManager(CFG)
    assert mgr.add_points(_planner_point([(0, 0, 1, 0), (0, 0, math.nan, 0)]))[0] == int(Status.INTERPOLATION)
    assert mgr.add_points(_planner_point([(0, 0, 1, 0), (0, 0, 6, 0)]))[0] == int(Status.MAX_DEPTH)
    assert mgr.add_points(_planner_point([]))[0] == int(Status.INTERPOLATION)
    assert mgr.horizon(1) is None


def test_planner_quaternions_do_not_flip_hemisphere() -> None:
    # The planner may send q and −q for neighbouring samples; the buffer keeps one continuous sign.
    point = _planner_point([(0, 0, 1, 0.0), (0, 0, 1, 0.1)])
    point.transforms[1].rotation.w *= -1
    point.transforms[1].rotation.z *= -1
    mgr = TrajectoryManager(CFG)
    mgr.add_points([point])
    h = mgr.horizon(2)
    assert np.dot(h[0, 3:7], h[1, 3:7]) > 0.99


def test_multi_addpose_message_from_the_wire() -> None:
    multi = TYPES.new(
        'sonia_common/MultiAddPose',
        interpolation_method=1,
        pose=[_addpose(1.0, 0.0, 1.0), _addpose(1.0, 1.0, 1.5, 90.0), _addpose(0.0, 0.0, 0.0, 350.0, frame=1)],
    )
    multi = TYPES.deserialize(TYPES.serialize(multi), 'sonia_common/MultiAddPose')
    mgr = TrajectoryManager(CFG)
    status, message = mgr.add_multi(P0, Q0, multi)
    assert status == 0, message
    expected = generate(P0, Q0, list(multi.pose), 1, feasible_limits(CFG), TS).reference()
    np.testing.assert_allclose(mgr.horizon(len(expected)), expected)
    multi.interpolation_method = 4
    assert mgr.add_multi(P0, Q0, multi)[0] == int(Status.INTERPOLATION)


def test_manager_caps_the_profiles_at_the_controllers_velocity_limits() -> None:
    limits = feasible_limits(CFG)
    for p, capped in zip(CFG.trajectory.speed_profiles, limits.speed_profiles, strict=True):
        assert capped.angular_speed == min(p.angular_speed, CFG.mpc.max_angular_velocity)
        assert capped.linear_speed == min(p.linear_speed, CFG.mpc.max_linear_velocity)
        assert capped.acceleration == p.acceleration
    mgr = TrajectoryManager(CFG)
    status, message = mgr.add_poses(P0, Q0, [_addpose(0.0, 0.0, 1.0, 90.0)], 0)
    assert status == 0, message
    ref = mgr.horizon(10_000)
    # SONIA's normal profile says 0.5 rad/s; the reference turns no faster than the MPC's 0.2 rad/s
    assert np.max(np.abs(ref[:, 12])) <= CFG.mpc.max_angular_velocity * 1.02
