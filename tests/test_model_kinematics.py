"""Quaternion and Euler helpers of proc_control.model.kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proc_control.model import (
    KinematicsError,
    attitude_error_angle,
    euler_from_quat,
    quat_angle,
    quat_conj,
    quat_error,
    quat_from_euler,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    rotation_matrix,
)
from proc_control.model.kinematics import E, J, T_euler, rotation_from_euler, skew


def test_euler_round_trip_and_rotation_matrices_agree():
    rng = np.random.default_rng(1)
    for _ in range(50):
        e = rng.uniform([-3.1, -1.5, -3.1], [3.1, 1.5, 3.1])
        q = quat_from_euler(*e)
        assert abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(euler_from_quat(q), e, atol=1e-10)
        R = rotation_matrix(q)
        np.testing.assert_allclose(R, rotation_from_euler(*e), atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(R) - 1) < 1e-12


def test_rotation_conventions():
    # yaw +90°: body x (forward) points East in NED
    np.testing.assert_allclose(rotation_matrix(quat_from_euler(0, 0, math.pi / 2)) @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # pitch +90° nose up: body x points up (−z in NED)
    np.testing.assert_allclose(rotation_matrix(quat_from_euler(0, math.pi / 2, 0)) @ [1, 0, 0], [0, 0, -1], atol=1e-12)
    # roll +90°: body y (starboard) points down
    np.testing.assert_allclose(rotation_matrix(quat_from_euler(math.pi / 2, 0, 0)) @ [0, 1, 0], [0, 0, 1], atol=1e-12)


def test_quat_mul_composes_rotations():
    rng = np.random.default_rng(2)
    a, b = quat_normalize(rng.normal(size=4)), quat_normalize(rng.normal(size=4))
    np.testing.assert_allclose(rotation_matrix(quat_mul(a, b)), rotation_matrix(a) @ rotation_matrix(b), atol=1e-12)
    np.testing.assert_allclose(quat_mul(a, quat_conj(a)), [1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(skew([1, 2, 3]) @ [4, 5, 6], np.cross([1, 2, 3], [4, 5, 6]))


def test_attitude_error():
    q_ref = quat_from_euler(0.1, 0.2, 0.3)
    q = quat_mul(q_ref, quat_from_rotvec([0.0, 0.0, 0.4]))
    assert abs(attitude_error_angle(q, q_ref) - 0.4) < 1e-12
    np.testing.assert_allclose(quat_error(q, q_ref), quat_from_euler(0, 0, 0.4), atol=1e-12)
    assert attitude_error_angle(-q_ref, q_ref) < 1e-7  # same attitude, opposite sign
    assert quat_error(-q, q_ref)[0] >= 0
    assert abs(quat_angle(quat_from_euler(0, 0, 3.0)) - 3.0) < 1e-12
    assert abs(attitude_error_angle(quat_from_euler(0, 0, 3.0), quat_from_euler(0, 0, -3.0)) - (2 * math.pi - 6)) < 1e-9


def test_rotvec_exponential_matches_euler():
    np.testing.assert_allclose(quat_from_rotvec([0.3, 0, 0]), quat_from_euler(0.3, 0, 0), atol=1e-15)
    np.testing.assert_allclose(quat_from_rotvec([0, 0, 0]), [1, 0, 0, 0])


def test_kinematic_matrices_shapes_and_singularity():
    q = quat_from_euler(0.1, 0.2, 0.3)
    assert E(q).shape == (7, 6)
    Je = J([0.1, 0.2, 0.3])
    # J2 inverts the seed's J2⁻¹
    f, t = 0.1, 0.2
    J2_inv = np.array(
        [
            [1, 0, -math.sin(t)],
            [0, math.cos(f), math.cos(t) * math.sin(f)],
            [0, -math.sin(f), math.cos(f) * math.cos(t)],
        ]
    )
    np.testing.assert_allclose(Je[3:, 3:] @ J2_inv, np.eye(3), atol=1e-12)
    with pytest.raises(KinematicsError, match='singular'):
        T_euler(0.0, math.pi / 2)


def test_bad_quaternions_raise():
    with pytest.raises(KinematicsError, match='normalise'):
        quat_normalize([0, 0, 0, 0])
    with pytest.raises(KinematicsError, match='shape'):
        rotation_matrix([1, 0, 0])
    with pytest.raises(KinematicsError):
        quat_normalize([np.nan, 0, 0, 1])


def test_rotate_in_floats_equals_the_rotation_matrix() -> None:
    from proc_control.model.quaternion import quat_normalize, rotate, rotation_matrix

    rng = np.random.default_rng(7)
    for _ in range(50):
        q = quat_normalize(rng.normal(size=4))
        v = rng.normal(size=3)
        assert np.allclose(rotate(q.tolist(), v.tolist()), rotation_matrix(q) @ v, rtol=0, atol=1e-12)
