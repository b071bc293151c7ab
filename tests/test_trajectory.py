"""Trajectory generation from waypoints (issue 5): passing through waypoints, corners, limits, continuity, yaw,
frames 0–4, and SONIA's status codes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model.quaternion import quat_from_euler, quat_mul_batch, rotation_matrix_batch
from proc_control.trajectory import Status, TrajectoryError, Waypoint, generate

CFG = load_vehicle('auv8')
TS = CFG.mpc.ts
Q0 = np.array([1.0, 0.0, 0.0, 0.0])
P0 = np.array([0.0, 0.0, 1.0])
SQUARE = [(2.0, 0.0, 1.0), (2.0, 2.0, 1.5), (0.0, 2.0, 1.5), (0.0, 0.0, 1.0)]


def _yaw(q: np.ndarray) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _square(speed: int = 0, fine: float = 0.0, yaws: tuple[float, ...] = (0, 90, 180, 270)) -> list[Waypoint]:
    return [Waypoint(p, (0.0, 0.0, y), 0, speed, fine) for p, y in zip(SQUARE, yaws, strict=True)]


@pytest.mark.parametrize('interpolation', [0, 1, 2])
def test_fine_zero_passes_through_each_waypoint_within_1mm(interpolation: int) -> None:
    tr = generate(P0, Q0, _square(), interpolation, CFG.trajectory, TS)
    for target in SQUARE:
        gap = np.min(np.linalg.norm(tr.position - np.array(target), axis=1))
        assert gap <= 1e-3, (target, gap)
    # ... and reaches each waypoint's attitude at the sample where it passes.
    for k, yaw in zip(tr.waypoint_index, (0, 90, 180, 270), strict=True):
        assert abs(((_yaw(tr.quaternion[k]) - yaw + 180) % 360) - 180) < 1e-6
    np.testing.assert_allclose(tr.position[0], P0)
    np.testing.assert_allclose(tr.position[-1], SQUARE[-1], atol=1e-12)


@pytest.mark.parametrize('interpolation', [0, 1, 2])
@pytest.mark.parametrize('fine', [0.1, 0.4])
def test_fine_rounds_the_corner_within_its_radius(interpolation: int, fine: float) -> None:
    tr = generate(P0, Q0, _square(fine=fine), interpolation, CFG.trajectory, TS)
    for corner in SQUARE[:-1]:  # interior corners; the last waypoint is an end point, reached exactly
        gap = np.min(np.linalg.norm(tr.position - np.array(corner), axis=1))
        assert gap <= fine + 1e-9
        assert gap > 0.02 * fine, 'the corner should be rounded, not passed through'
    np.testing.assert_allclose(tr.position[-1], SQUARE[-1], atol=1e-12)


@pytest.mark.parametrize('speed', [0, 1, 2])
@pytest.mark.parametrize('interpolation', [0, 1, 2])
def test_every_profile_limit_holds_on_every_sample(speed: int, interpolation: int) -> None:
    prof = CFG.trajectory.speed_profiles[speed]
    wps = [
        Waypoint((3.0, 0.5, 2.0), (0, 0, 120), 0, speed),
        Waypoint((3.2, 4.0, 1.0), (10, -5, -60), 0, speed, 0.3),
        Waypoint((0.0, 0.0, 0.0), (0, 0, 350), 1, speed, 0.0, False),
        Waypoint((-1.0, 1.0, 0.5), (0, 0, 0), 0, speed),
    ]
    tr = generate(P0, Q0, wps, interpolation, CFG.trajectory, TS)
    tol = 1.02
    assert np.max(np.abs(tr.world_velocity)) <= prof.linear_speed * tol
    assert np.max(np.abs(tr.world_acceleration)) <= prof.acceleration * tol
    assert np.max(np.abs(tr.angular_velocity)) <= prof.angular_speed * tol
    assert np.max(np.abs(tr.angular_acceleration)) <= prof.acceleration * tol
    # Independent of the analytic derivatives: finite differences of the sampled positions.
    fd_v = np.diff(tr.position, axis=0) / TS
    assert np.max(np.abs(fd_v)) <= prof.linear_speed * tol
    assert np.max(np.abs(np.diff(fd_v, axis=0) / TS)) <= prof.acceleration * tol
    # The limit is used, not just respected: some axis gets within 20 % of the speed or acceleration bound.
    used = max(
        np.max(np.abs(tr.world_velocity)) / prof.linear_speed, np.max(np.abs(tr.world_acceleration)) / prof.acceleration
    )
    assert used > 0.8


@pytest.mark.parametrize('interpolation', [0, 1, 2])
def test_position_velocity_and_attitude_are_continuous(interpolation: int) -> None:
    tr = generate(P0, Q0, _square(fine=0.2), interpolation, CFG.trajectory, TS)
    prof = CFG.trajectory.speed_profiles[0]
    # Velocity is the derivative of position (central differences) and changes by at most a·ts per sample.
    central = (tr.position[2:] - tr.position[:-2]) / (2 * TS)
    np.testing.assert_allclose(central, tr.world_velocity[1:-1], atol=prof.acceleration * TS)
    assert np.max(np.abs(np.diff(tr.world_velocity, axis=0))) <= prof.acceleration * TS * 1.02
    assert np.max(np.abs(np.diff(tr.angular_velocity, axis=0))) <= prof.acceleration * TS * 1.02
    np.testing.assert_allclose(tr.world_velocity[[0, -1]], 0.0, atol=1e-12)
    # Body velocity is Rᵀ ṗ of the sampled attitude.
    np.testing.assert_allclose(
        np.einsum('nji,nj->ni', rotation_matrix_batch(tr.quaternion), tr.world_velocity), tr.linear_velocity
    )
    # No hemisphere flip, unit norm, and ω integrates the attitude: q_{k+1} ≈ q_k ⊗ exp(ω ts / 2).
    assert np.all(np.sum(tr.quaternion[1:] * tr.quaternion[:-1], axis=1) > 0.99)
    np.testing.assert_allclose(np.linalg.norm(tr.quaternion, axis=1), 1.0, atol=1e-12)
    w_mid = 0.5 * (tr.angular_velocity[1:] + tr.angular_velocity[:-1])
    half = np.linalg.norm(w_mid, axis=1, keepdims=True) * TS / 2
    axis = w_mid / np.where(half > 0, 2 * half / TS, 1.0)
    step = np.hstack((np.cos(half), np.sin(half) * axis))
    predicted = quat_mul_batch(tr.quaternion[:-1], step)
    assert np.max(np.abs(predicted - tr.quaternion[1:])) < 1e-3


@pytest.mark.parametrize('rotation, turn', [(True, -10.0), (False, 350.0)])
def test_relative_350_degree_yaw(rotation: bool, turn: float) -> None:
    wp = Waypoint((0.0, 0.0, 0.0), (0.0, 0.0, 350.0), frame=1, rotation=rotation)
    tr = generate(P0, Q0, [wp], 0, CFG.trajectory, TS)
    turned = math.degrees(np.trapezoid(tr.angular_velocity[:, 2], dx=TS))
    assert turned == pytest.approx(turn, abs=0.5)
    assert abs(_yaw(tr.quaternion[-1]) - (-10.0)) < 1e-6  # the same final attitude either way
    np.testing.assert_allclose(tr.angular_velocity[:, :2], 0.0, atol=1e-12)


def test_absolute_angle_with_rotation_false_turns_as_written() -> None:
    long_way = generate(P0, Q0, [Waypoint((0, 0, 1), (0, 0, 350), 0, rotation=False)], 0, CFG.trajectory, TS)
    short_way = generate(P0, Q0, [Waypoint((0, 0, 1), (0, 0, 350), 0, rotation=True)], 0, CFG.trajectory, TS)
    assert math.degrees(np.trapezoid(long_way.angular_velocity[:, 2], dx=TS)) == pytest.approx(350, abs=0.5)
    assert math.degrees(np.trapezoid(short_way.angular_velocity[:, 2], dx=TS)) == pytest.approx(-10, abs=0.5)


START_P = np.array([1.0, 2.0, 1.0])
START_Q = quat_from_euler(0.0, 0.0, math.radians(90.0))  # facing east: body x = NED y


@pytest.mark.parametrize(
    'frame, position, yaw',
    [
        (0, (1.0, 0.0, 0.5), 30.0),  # absolute position and angle
        (1, (1.0, 3.0, 1.5), 120.0),  # body-relative position (forward = east), relative angle
        (2, (1.0, 3.0, 1.5), 30.0),  # relative position, absolute angle
        (3, (1.0, 0.0, 0.5), 120.0),  # absolute position, relative angle
        (4, (1.0, 3.0, 0.5), 120.0),  # absolute z, x y and angle relative
    ],
)
def test_each_frame_gives_its_documented_pose(frame: int, position: tuple[float, ...], yaw: float) -> None:
    wp = Waypoint((1.0, 0.0, 0.5), (0.0, 0.0, 30.0), frame)
    tr = generate(START_P, START_Q, [wp], 0, CFG.trajectory, TS)
    np.testing.assert_allclose(tr.position[-1], position, atol=1e-12)
    assert _yaw(tr.quaternion[-1]) == pytest.approx(yaw, abs=1e-9)


def test_relative_frames_chain_on_the_previous_waypoint() -> None:
    wps = [Waypoint((1.0, 0.0, 0.0), (0, 0, 90), 1), Waypoint((1.0, 0.0, 0.0), (0, 0, 90), 1)]
    tr = generate(P0, Q0, wps, 0, CFG.trajectory, TS)
    np.testing.assert_allclose(tr.position[tr.waypoint_index], [[1.0, 0.0, 1.0], [1.0, 1.0, 1.0]], atol=1e-12)
    assert _yaw(tr.quaternion[-1]) == pytest.approx(180.0, abs=1e-9)


@pytest.mark.parametrize(
    'waypoints, interpolation, start, code',
    [
        ([Waypoint((1, 0, 1))], 3, P0, Status.INTERPOLATION),
        ([], 0, P0, Status.INTERPOLATION),
        ([Waypoint((1, 0, 1)), Waypoint((math.nan, 0, 1))], 0, P0, Status.INTERPOLATION),
        ([Waypoint((1, 0, 1), (0, 0, math.inf))], 0, P0, Status.INTERPOLATION),
        ([Waypoint((1, 0, 1), frame=5)], 0, P0, Status.FRAME),
        ([Waypoint((1, 0, 1), speed=3)], 0, P0, Status.SPEED),
        ([Waypoint((1, 0, 1), fine=-0.1)], 0, P0, Status.RADIUS),
        ([Waypoint((1, 0, 1), fine=math.nan)], 0, P0, Status.RADIUS),
        ([Waypoint((1, 0, 1))], 0, np.array([0.0, math.nan, 1.0]), Status.INITIAL_CONDITION),
        ([Waypoint((1, 0, 1)), Waypoint((2, 0, 5.5))], 0, P0, Status.MAX_DEPTH),
        ([Waypoint((1, 0, 4)), Waypoint((0, 0, 2), frame=1)], 0, P0, Status.MAX_DEPTH),  # 4 + 2 m, relative
        ([Waypoint((1, 0, -0.2))], 0, P0, Status.MAY_SURFACE),
    ],
)
def test_each_invalid_input_gives_its_code(
    waypoints: list, interpolation: int, start: np.ndarray, code: Status
) -> None:
    with pytest.raises(TrajectoryError) as err:
        generate(start, Q0, waypoints, interpolation, CFG.trajectory, TS)
    assert err.value.status == code


def test_error_message_names_the_waypoint() -> None:
    with pytest.raises(TrajectoryError, match='waypoint 2'):
        generate(
            P0, Q0, [Waypoint((1, 0, 1)), Waypoint((2, 0, 1)), Waypoint((2, 1, 1), frame=7)], 0, CFG.trajectory, TS
        )


def test_interpolated_path_above_the_surface_is_refused() -> None:
    # Waypoints all at or below the surface, but the cubic spline overshoots between them.
    wps = [Waypoint((1, 0, 0.0)), Waypoint((2, 0, 3.0)), Waypoint((2.1, 0, 0.0)), Waypoint((3, 0, 0.0))]
    with pytest.raises(TrajectoryError) as err:
        generate(np.array([0.0, 0.0, 0.0]), Q0, wps, 1, CFG.trajectory, TS)
    assert err.value.status == Status.MAY_SURFACE
    assert 'interpolated path' in str(err.value)
    # pchip does not overshoot: the same waypoints are accepted.
    tr = generate(np.array([0.0, 0.0, 0.0]), Q0, wps, 0, CFG.trajectory, TS)
    assert tr.position[:, 2].min() >= 0.0


def test_addpose_messages_are_accepted_and_converted_from_degrees() -> None:
    from proc_control.messages import default_types

    types = default_types()
    msg = types.new(
        'sonia_common/AddPose',
        position=types.new('geometry_msgs/Point', x=1.0, y=0.0, z=1.0),
        orientation=types.new('geometry_msgs/Vector3', x=0.0, y=0.0, z=45.0),
        frame=0,
        speed=1,
        fine=0.0,
        rotation=True,
    )
    tr = generate(P0, Q0, [msg], 0, CFG.trajectory, TS)
    assert _yaw(tr.quaternion[-1]) == pytest.approx(45.0)
    assert np.max(np.abs(tr.world_velocity)) <= CFG.trajectory.speed_profiles[1].linear_speed * 1.02


def test_arrival_times_are_no_slower_than_needed_by_much() -> None:
    # A 4 m straight line on the normal profile: the bang-coast-bang minimum is 4/0.5 + 0.5/0.1 = 13 s; a smooth
    # spline at rest at both ends cannot do it faster, but should stay within a factor of the minimum.
    tr = generate(P0, Q0, [Waypoint((4.0, 0.0, 1.0))], 0, CFG.trajectory, TS)
    seed_estimate = 4.0 / 0.5  # the seed's linear-distance time
    assert seed_estimate < tr.duration < 2.0 * 13.0


def test_start_slightly_above_the_surface_is_not_held_against_the_path() -> None:
    # Depth-sensor noise at the surface: the vehicle reads −2 cm; going down to 1 m is valid.
    tr = generate(np.array([0.0, 0.0, -0.02]), Q0, [Waypoint((1.0, 0.0, 1.0))], 1, CFG.trajectory, TS)
    assert tr.position[0, 2] == pytest.approx(-0.02) and tr.position[-1, 2] == pytest.approx(1.0)
    # ... but a waypoint above the surface still is refused.
    with pytest.raises(TrajectoryError) as err:
        generate(np.array([0.0, 0.0, -0.02]), Q0, [Waypoint((1.0, 0.0, -0.01))], 0, CFG.trajectory, TS)
    assert err.value.status == Status.MAY_SURFACE
