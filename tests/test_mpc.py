"""MPC controller (issue 4, controller half): closed loop with the model's RK4 as the plant, solver hygiene,
failure handling, attitude without unwinding, offset-free tracking."""

from __future__ import annotations

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model import VehicleModel, quat_from_euler
from proc_control.mpc import MpcController, MpcResult, MpcStatus


@pytest.fixture(scope='module')
def cfg():
    return load_vehicle('auv8')


@pytest.fixture(scope='module')
def model(cfg):
    return VehicleModel.from_physics(cfg.physics)


def rest(z: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    x = np.zeros(13)
    x[2] = z
    x[3:7] = quat_from_euler(0.0, 0.0, yaw)
    return x


def setpoint(pos, yaw: float) -> np.ndarray:
    r = np.zeros(13)
    r[:3] = pos
    r[3:7] = quat_from_euler(0.0, 0.0, yaw)
    return r


def test_step_returns_bounded_result(cfg, model):
    mpc = MpcController(cfg, model)
    res = mpc.step(rest(), np.tile(setpoint([0.0, 0.0, 1.0], 0.0), (cfg.mpc.p, 1)))
    assert isinstance(res, MpcResult)
    assert res.ok and res.status in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE)
    assert res.thrust.shape == (8,)
    assert np.all(np.isfinite(res.thrust))
    assert np.all(res.thrust >= cfg.mpc.tmin) and np.all(res.thrust <= cfg.mpc.tmax)
    assert res.predicted is not None and res.predicted.shape == (cfg.mpc.p, 13)
    # going down: the net vertical force of the command is downwards (+z body, NED)
    assert (model.T @ res.thrust)[2] > 0.0
