"""Quaternion helpers the trajectory generator needs (scalar first, q = [η, ε1, ε2, ε3], seed §4.3).

Vectorised over leading axes. Signs are never normalised here: the generator relies on the sign of a quaternion to
tell a rotation of θ from one of θ − 2π (the spin cover), so "as written" rotations and flip-free sequences survive.
"""

from __future__ import annotations

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (Fossen 2011, eq. 2.63 convention), broadcasting over leading axes."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX Euler angles (rad) -> q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ) (Fossen 2011, §2.2.2)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quat(q: np.ndarray) -> np.ndarray:
    """q -> ZYX Euler angles [roll, pitch, yaw] (rad); pitch clipped at ±π/2."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """R(q), body -> NED (Fossen 2011, eq. 2.72), broadcasting over leading axes."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.stack(
        (
            1 - 2 * (y * y + z * z),
            2 * (x * y - z * w),
            2 * (x * z + y * w),
            2 * (x * y + z * w),
            1 - 2 * (x * x + z * z),
            2 * (y * z - x * w),
            2 * (x * z - y * w),
            2 * (y * z + x * w),
            1 - 2 * (x * x + y * y),
        ),
        axis=-1,
    )
    return r.reshape((*q.shape[:-1], 3, 3))


def quat_log(q: np.ndarray) -> np.ndarray:
    """Unit q -> rotation vector φ = θ·axis with θ = 2·atan2(|ε|, η) ∈ [0, 2π]: a negative η gives θ > π."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q[1:])
    if n < 1e-15:
        return np.zeros(3)
    return 2.0 * np.arctan2(n, q[0]) * q[1:] / n


def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) -> unit quaternions (..., 4): [cos(θ/2), sin(θ/2)·axis]."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1, keepdims=True)
    safe = np.where(theta > 1e-15, theta, 1.0)
    return np.concatenate((np.cos(theta / 2), np.sin(theta / 2) * phi / safe), axis=-1)


def attitude_error_angle(q: np.ndarray, q_ref: np.ndarray) -> float:
    """Angle (rad) of q_ref* ⊗ q: 2·atan2(|ε|, |η|), the same for q and −q."""
    e = quat_mul(quat_conj(q_ref), q)
    return float(2.0 * np.arctan2(np.linalg.norm(e[1:]), abs(e[0])))
