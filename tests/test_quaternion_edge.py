"""One quaternion module, one place for the component order, one name for each part of the state (issue 20)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from proc_control.messages import default_types, odometry_state, quat_from_ros, quat_to_ros, ros_quat_fields
from proc_control.messages.convert import wxyz_from_xyzw, xyzw_from_wxyz
from proc_control.model import quaternion as qm
from proc_control.model import state

TYPES = default_types()
RNG = np.random.default_rng(20)
Q = RNG.normal(size=(64, 4))
Q /= np.linalg.norm(Q, axis=1, keepdims=True)


def test_single_and_batch_forms_agree_bit_for_bit() -> None:
    """The scalar and batch functions evaluate the same formula: identical results, not merely close ones."""
    a, b = Q[:32], Q[32:]
    batch = qm.quat_mul_batch(a, b)
    assert all(np.array_equal(qm.quat_mul(x, y), row) for x, y, row in zip(a, b, batch, strict=True))
    rows = qm.rotation_matrix_batch(a)
    assert all(np.array_equal(qm.rotation_matrix(x), r) for x, r in zip(a, rows, strict=True))
    v = (0.3, -1.2, 2.5)
    assert np.allclose([qm.rotate(x.tolist(), v) for x in a], rows @ np.array(v), atol=1e-14)


def test_the_algebra_matches_scipy() -> None:
    a, b = Q[:32], Q[32:]
    ref = (Rotation.from_quat(a, scalar_first=True) * Rotation.from_quat(b, scalar_first=True)).as_quat(
        scalar_first=True
    )
    ours = qm.quat_mul_batch(a, b)
    assert np.allclose(ours * np.sign(ours[:, :1]), ref * np.sign(ref[:, :1]), atol=1e-12)
    assert np.allclose(qm.rotation_matrix_batch(a), Rotation.from_quat(a, scalar_first=True).as_matrix(), atol=1e-12)
    e = RNG.uniform(-1.5, 1.5, size=(20, 3))
    q = np.array([qm.quat_from_euler(*r) for r in e])
    assert np.allclose(qm.euler_from_quat_batch(q), e, atol=1e-12)
    assert np.allclose(np.array([qm.euler_from_quat(x) for x in q]), e, atol=1e-12)
    phi = RNG.normal(size=(20, 3))
    assert np.allclose(qm.quat_from_rotvec_batch(phi), [qm.quat_from_rotvec(p) for p in phi], atol=1e-15)
    short = qm.rotvec_batch(qm.quat_from_rotvec_batch(phi))
    assert np.allclose(Rotation.from_rotvec(short).as_matrix(), Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    assert np.all(np.linalg.norm(short, axis=1) <= np.pi + 1e-12)


def test_scalar_last_and_scalar_first_meet_in_convert_only() -> None:
    q = (0.9, 0.1, -0.3, 0.3)
    assert xyzw_from_wxyz(q) == (0.1, -0.3, 0.3, 0.9)
    assert wxyz_from_xyzw(xyzw_from_wxyz(q)) == q
    msg = quat_to_ros(TYPES, q)
    assert (msg.x, msg.y, msg.z, msg.w) == (0.1, -0.3, 0.3, 0.9)
    assert ros_quat_fields(q) == {'x': 0.1, 'y': -0.3, 'z': 0.3, 'w': 0.9}
    assert quat_from_ros(msg).tolist() == list(q)


def test_odometry_fills_the_named_state() -> None:
    x = np.arange(13.0) + 1.0
    c = TYPES.new
    odom = c(
        'nav_msgs/Odometry',
        pose=c(
            'geometry_msgs/PoseWithCovariance',
            pose=c(
                'geometry_msgs/Pose',
                position=c('geometry_msgs/Point', x=x[0], y=x[1], z=x[2]),
                orientation=quat_to_ros(TYPES, x[state.QUATERNION]),
            ),
        ),
        twist=c(
            'geometry_msgs/TwistWithCovariance',
            twist=c(
                'geometry_msgs/Twist',
                linear=c('geometry_msgs/Vector3', x=x[7], y=x[8], z=x[9]),
                angular=c('geometry_msgs/Vector3', x=x[10], y=x[11], z=x[12]),
            ),
        ),
    )
    assert odometry_state(odom).tolist() == x.tolist()


def test_the_state_slices_tile_the_13_states() -> None:
    parts = (state.POSITION, state.QUATERNION, state.LINEAR_VELOCITY, state.ANGULAR_VELOCITY)
    covered = np.concatenate([np.arange(state.N_STATES)[s] for s in parts])
    assert covered.tolist() == list(range(state.N_STATES))
    assert np.arange(13)[state.POSE].tolist() == list(range(7))
    assert np.arange(13)[state.VELOCITY].tolist() == list(range(7, 13))
    x = state.rest_state()
    assert x[state.QW] == 1.0 and np.count_nonzero(x) == 1 and x[state.DEPTH] == 0.0


@pytest.mark.parametrize('bad', [(0.0, 0.0, 0.0, 0.0), (np.nan, 0.0, 0.0, 1.0)])
def test_degenerate_quaternions_are_refused(bad: tuple[float, ...]) -> None:
    with pytest.raises(qm.KinematicsError, match='cannot normalise'):
        qm.quat_normalize(bad)


def test_continuous_rows_never_jump_hemisphere() -> None:
    rows = np.array([qm.quat_from_euler(0.0, 0.0, a) for a in np.linspace(0.0, 6.0, 40)])
    signs = np.where(RNG.random(40) < 0.5, -1.0, 1.0)[:, None]
    out = qm.continuous_batch(rows * signs)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)
    assert np.array_equal(np.abs(out), np.abs(rows))  # only signs change
    assert np.array_equal(out[0], (rows * signs)[0])  # the first row is kept without prev
    assert qm.continuous_batch(rows[:1], prev=-rows[0])[0].tolist() == (-rows[0]).tolist()
    assert qm.continuous_batch(np.zeros((0, 4))).shape == (0, 4)
