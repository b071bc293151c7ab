"""The 12-state Euler variant against the quaternion model; its analytic Jacobians against central differences."""

from __future__ import annotations

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model import VehicleModel, f, quat_from_euler
from proc_control.model.euler import euler_state_to_quat, f_euler, jacobians_euler, quat_state_to_euler
from proc_control.model.quaternion import euler_from_quat


@pytest.fixture(scope='module')
def model():
    return VehicleModel.from_physics(load_vehicle('auv8').physics)


def random_euler_state(rng):
    x = np.zeros(12)
    x[:3] = rng.uniform(-5, 5, 3)
    x[3:6] = rng.uniform([-1.0, -1.2, -3.0], [1.0, 1.2, 3.0])
    x[6:] = rng.uniform(-1.5, 1.5, 6)
    return x


def test_euler_and_quaternion_models_agree(model):
    rng = np.random.default_rng(21)
    h = 1e-6
    for _ in range(20):
        xe, u = random_euler_state(rng), rng.uniform(-25, 30, 8)
        xq = euler_state_to_quat(xe)
        de, dq = f_euler(model, xe, u), f(model, xq, u)
        np.testing.assert_allclose(de[:3], dq[:3], atol=1e-12)
        np.testing.assert_allclose(de[6:], dq[7:], rtol=1e-12, atol=1e-12)
        # Euler rates = d/dt of the Euler angles of the integrated quaternion
        q_plus, q_minus = xq[3:7] + h * dq[3:7], xq[3:7] - h * dq[3:7]
        rates = (euler_from_quat(q_plus) - euler_from_quat(q_minus)) / (2 * h)
        np.testing.assert_allclose(de[3:6], rates, atol=1e-6)


def test_state_conversions_round_trip():
    rng = np.random.default_rng(22)
    xe = random_euler_state(rng)
    np.testing.assert_allclose(quat_state_to_euler(euler_state_to_quat(xe)), xe, atol=1e-12)
    np.testing.assert_allclose(euler_state_to_quat(xe)[3:7], quat_from_euler(*xe[3:6]))


@pytest.mark.parametrize('seed', range(8))
def test_euler_jacobians_match_central_differences(model, seed):
    rng = np.random.default_rng(200 + seed)
    x, u = random_euler_state(rng), rng.uniform(-25, 30, 8)
    A, B = jacobians_euler(model, x, u)
    cols = []
    for i in range(12):
        e = np.zeros(12)
        e[i] = 1e-6 * max(1.0, abs(x[i]))
        cols.append((f_euler(model, x + e, u) - f_euler(model, x - e, u)) / (2 * e[i]))
    A_fd = np.column_stack(cols)
    assert np.max(np.abs(A - A_fd)) / np.max(np.abs(A_fd)) <= 1e-5
    big = np.abs(A_fd) > 1e-3 * np.max(np.abs(A_fd))
    assert np.max(np.abs(A - A_fd)[big] / np.abs(A_fd)[big]) <= 1e-5
    B_fd = np.column_stack([(f_euler(model, x, u + d) - f_euler(model, x, u - d)) / 2e-3 for d in 1e-3 * np.eye(8)])
    np.testing.assert_allclose(B, B_fd, atol=1e-9)
