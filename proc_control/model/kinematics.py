"""Attitude kinematics: the transformations E(q) (quaternion, seed §4.5.2) and J(η) (ZYX Euler, seed §4.5.1).

The quaternion algebra itself (product, R(q), conversions to and from Euler angles, exp/log) lives in
`proc_control.model.quaternion`. Euler angles (φ, θ, ψ) in radians, rotation order ZYX: R = Rz(ψ)·Ry(θ)·Rx(φ)
(seed §4.5.1, Fossen 2011 eq. 2.18). Every function returns new arrays and leaves its inputs untouched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypeVar

import numpy as np

from proc_control.model.quaternion import KinematicsError, _vec, rotation_matrix

ArrayLike = Sequence[float] | np.ndarray
_T = TypeVar('_T', float, np.ndarray)


def skew(a: ArrayLike) -> np.ndarray:
    """S(a), the skew-symmetric matrix with S(a)·b = a × b (Fossen 2011 eq. 2.9)."""
    a0, a1, a2 = _vec(a, 3, 'a').tolist()
    return np.array([[0.0, -a2, a1], [a2, 0.0, -a0], [-a1, a0, 0.0]])


def _e2_rows(w: _T, x: _T, y: _T, z: _T) -> tuple[tuple[_T, _T, _T], ...]:
    """The four rows of 2·E2(q) (Fossen 2011 eq. 2.84), over floats or numpy columns."""
    return ((-x, -y, -z), (w, -z, y), (z, w, -x), (-y, x, w))


def T_q(q: ArrayLike) -> np.ndarray:
    """E2(q) (4 × 3): ė = E2(q)·ν2 with ν2 = [p q r] in rad/s (seed §4.5.2, Fossen 2011 eq. 2.84)."""
    out: np.ndarray = 0.5 * np.array(_e2_rows(*_vec(q, 4, 'q').tolist()))
    return out


def T_q_batch(q: np.ndarray) -> np.ndarray:
    """T_q(q) (n, 4, 3) for rows of quaternions (n, 4): ė = T_q(q)·ω (seed §4.5.2, Fossen 2011 eq. 2.84)."""
    rows = _e2_rows(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    out: np.ndarray = 0.5 * np.stack([np.stack(row, axis=1) for row in rows], axis=1)
    return out


def E(q: ArrayLike) -> np.ndarray:
    """E(q) (7 × 6) = diag(E1(q), E2(q)): η̇_q = E(q)·ν (seed §4.5.2, Fossen 2011 eq. 2.87)."""
    out = np.zeros((7, 6))
    out[:3, :3] = rotation_matrix(q)
    out[3:, 3:] = T_q(q)
    return out


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """J1(η2) = Rz(ψ)·Ry(θ)·Rx(φ), body -> NED (seed §4.5.1, Fossen 2011 eq. 2.18)."""
    cf, sf = math.cos(roll), math.sin(roll)
    ct, st = math.cos(pitch), math.sin(pitch)
    cp, sp = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cp * ct, cp * sf * st - cf * sp, sf * sp + cf * cp * st],
            [ct * sp, cf * cp + sf * sp * st, cf * sp * st - cp * sf],
            [-st, ct * sf, cf * ct],
        ]
    )


def T_euler(roll: float, pitch: float) -> np.ndarray:
    """J2(η2): η̇2 = J2·ν2, singular at θ = ±π/2 (seed §4.5.1, Fossen 2011 eq. 2.29). Raises near the singularity."""
    ct = math.cos(pitch)
    if abs(ct) < 1e-9:
        raise KinematicsError(f'pitch {pitch} rad: Euler kinematics singular at ±π/2')
    cf, sf, tt = math.cos(roll), math.sin(roll), math.tan(pitch)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def J(eta2: ArrayLike) -> np.ndarray:
    """J(η) (6 × 6) = diag(J1(η2), J2(η2)): η̇ = J(η)·ν (seed §4.5.1, Fossen 2011 eq. 2.40). eta2 = [φ, θ, ψ]."""
    roll, pitch, yaw = _vec(eta2, 3, 'eta2').tolist()
    out = np.zeros((6, 6))
    out[:3, :3] = rotation_from_euler(roll, pitch, yaw)
    out[3:, 3:] = T_euler(roll, pitch)
    return out
