"""The 12-state Euler (ZYX) variant x = [x y z φ θ ψ u v w p q r] used for the linear study (seed §4.15, §6).

    η̇ = J(η)·ν,   M·ν̇ + C(ν)·ν + D(ν)·ν + g(η) = T·u + τ_ext

The dynamics are the quaternion model's (`dynamics.nu_dot`), only the attitude parametrisation differs;
J(η) is singular at θ = ±π/2 (seed §4.5.1).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from proc_control.model.dynamics import Buoyancy, _buoyancy_value, _vector, generalized_force, nu_dot
from proc_control.model.jacobians import coriolis_damping_jacobian, restoring_jacobian_rows
from proc_control.model.kinematics import T_euler, rotation_from_euler
from proc_control.model.quaternion import euler_from_quat, quat_from_euler
from proc_control.model.state import N_STATES, POSITION, QUATERNION, VELOCITY
from proc_control.model.vehicle import ModelError, VehicleModel

N_STATES_EULER = 12


def down_in_body(roll: float, pitch: float) -> tuple[float, float, float]:
    """k = J1(η2)ᵀ·[0 0 1]ᵀ = [−sθ, cθ·sφ, cθ·cφ], the NED down direction in the body frame (seed §4.11)."""
    cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    return (-st, ct * sf, ct * cf)


def f_euler(
    model: VehicleModel,
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    tau_ext: Sequence[float] | np.ndarray | None = None,
    buoyancy: Buoyancy = None,
) -> np.ndarray:
    """ẋ of the Euler model (seed §4.15); same options as `dynamics.f` (no current). Returns a new (12,) array."""
    xs = _vector(x, N_STATES_EULER, 'x')
    tau = generalized_force(model, u, tau_ext)
    _, _, z, roll, pitch, yaw = xs[:6]
    nu = xs[6:]
    R = rotation_from_euler(roll, pitch, yaw)
    J2 = T_euler(roll, pitch)
    acc = nu_dot(model, down_in_body(roll, pitch), nu, tau, _buoyancy_value(model, buoyancy, z))
    return np.concatenate([R @ nu[:3], J2 @ nu[3:], acc])


def jacobians_euler(
    model: VehicleModel,
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    buoyancy: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = (∂f/∂x (12 × 12), ∂f/∂u (12 × n)) of `f_euler` (seed §6.2), analytic.

    ∂(J1·ν1)/∂φ = J1·(e1 × ν1), ∂/∂θ = J1·([0, cφ, −sφ] × ν1), ∂/∂ψ = e3 × (J1·ν1) (from J1 = Rz·Ry·Rx).
    """
    xs = _vector(x, N_STATES_EULER, 'x')
    generalized_force(model, u)  # validates u
    if callable(buoyancy):
        raise ModelError('buoyancy: jacobians take a constant buoyant force (N)')
    Bf = model.B if buoyancy is None else float(buoyancy)
    roll, pitch, yaw = xs[3:6]
    nu = np.array(xs[6:])
    v1, (q, r) = nu[:3], xs[10:]
    cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    R = rotation_from_euler(roll, pitch, yaw)
    J2 = T_euler(roll, pitch)
    A = np.zeros((N_STATES_EULER, N_STATES_EULER))
    A[0:3, 3] = R @ np.cross([1.0, 0.0, 0.0], v1)
    A[0:3, 4] = R @ np.cross([0.0, cf, -sf], v1)
    A[0:3, 5] = np.cross([0.0, 0.0, 1.0], R @ v1)
    A[0:3, 6:9] = R
    a, b = sf * q + cf * r, cf * q - sf * r
    A[3:6, 3] = [b * st / ct, -sf * q - cf * r, b / ct]
    A[3:6, 4] = [a / ct**2, 0.0, a * st / ct**2]
    A[3:6, 9:12] = J2
    dk = ((0.0, -ct, 0.0), (ct * cf, -st * sf, 0.0), (-ct * sf, -st * cf, 0.0))
    G = np.array(restoring_jacobian_rows(model, dk, Bf))
    N = np.array(coriolis_damping_jacobian(model, nu.tolist()))
    A[6:, 3:6] = model.M_inv @ G
    A[6:, 6:] = -model.M_inv @ N
    Bm = np.zeros((N_STATES_EULER, model.n_thrusters))
    Bm[6:] = model.M_inv_T
    return A, Bm


def quat_state_to_euler(x: Sequence[float] | np.ndarray) -> np.ndarray:
    """13-state [p, q, ν] -> 12-state [p, (φ, θ, ψ), ν]."""
    xs = np.array(_vector(x, N_STATES, 'x'))
    return np.concatenate([xs[POSITION], euler_from_quat(xs[QUATERNION]), xs[VELOCITY]])


def euler_state_to_quat(x: Sequence[float] | np.ndarray) -> np.ndarray:
    """12-state [p, (φ, θ, ψ), ν] -> 13-state [p, q, ν]."""
    xs = np.array(_vector(x, N_STATES_EULER, 'x'))
    return np.concatenate([xs[:3], quat_from_euler(*xs[3:6]), xs[6:]])
