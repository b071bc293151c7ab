"""Vectorised quaternion operations over many samples (scalar first, q = [η, ε1, ε2, ε3], seed §4.3).

The single-pose helpers (quat_mul, quat_from_euler, rotation_matrix, ...) live in proc_control.model.kinematics;
these are their batch forms for sampling a trajectory, plus the logarithm. Signs are never normalised here: the
generator relies on the sign of a quaternion to tell a turn of θ from one of θ − 2π (the spin cover).
"""

from __future__ import annotations

import numpy as np


def quat_mul_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b (Fossen 2011 eq. 2.58) over (..., 4) arrays, broadcasting."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def rotation_matrix_batch(q: np.ndarray) -> np.ndarray:
    """R(q), body -> NED (Fossen 2011 eq. 2.72), for (n, 4) unit quaternions -> (n, 3, 3)."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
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
    return r.reshape((*w.shape, 3, 3))


def quat_exp_batch(phi: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) -> unit quaternions (..., 4): [cos(θ/2), sin(θ/2)·axis], θ = |φ| (may exceed π)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1, keepdims=True)
    safe = np.where(theta > 1e-15, theta, 1.0)
    return np.concatenate((np.cos(theta / 2), np.sin(theta / 2) * phi / safe), axis=-1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Unit q -> rotation vector φ = θ·axis with θ = 2·atan2(|ε|, η) ∈ [0, 2π]: a negative η gives θ > π."""
    q = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(q[1:]))
    if n < 1e-15:
        return np.zeros(3)
    return 2.0 * np.arctan2(n, q[0]) * q[1:] / n
