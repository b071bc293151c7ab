"""Attitude kinematics: unit quaternions (scalar first, seed §4.3) and ZYX Euler angles (seed §4.5).

Conventions: q = [η, ε1, ε2, ε3] rotates body vectors into NED, R(q) = I + 2η·S(ε) + 2·S(ε)² (seed §4.5.2,
Fossen 2011 eq. 2.72). Euler angles (φ, θ, ψ) in radians, rotation order ZYX: R = Rz(ψ)·Ry(θ)·Rx(φ)
(seed §4.5.1, Fossen 2011 eq. 2.18). Every function returns new arrays and leaves its inputs untouched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

ArrayLike = Sequence[float] | np.ndarray


class KinematicsError(ValueError):
    """An attitude input has the wrong shape or is degenerate (zero quaternion, non-finite values)."""


def _vec(v: ArrayLike, n: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise KinematicsError(f'{name}: expected shape ({n},), got {a.shape}')
    return a


def skew(a: ArrayLike) -> np.ndarray:
    """S(a), the skew-symmetric matrix with S(a)·b = a × b (Fossen 2011 eq. 2.9)."""
    a0, a1, a2 = _vec(a, 3, 'a').tolist()
    return np.array([[0.0, -a2, a1], [a2, 0.0, -a0], [-a1, a0, 0.0]])


def quat_normalize(q: ArrayLike) -> np.ndarray:
    """e / ‖e‖ (seed §4.6); the sign is kept. Raises KinematicsError for a zero or non-finite quaternion."""
    a = _vec(q, 4, 'q')
    n = math.sqrt(float(a @ a))
    if not math.isfinite(n) or n < 1e-12:
        raise KinematicsError(f'q: cannot normalise {a.tolist()}')
    return a / n


def quat_conj(q: ArrayLike) -> np.ndarray:
    """Conjugate [η, −ε] (the inverse rotation for a unit quaternion)."""
    w, x, y, z = _vec(q, 4, 'q').tolist()
    return np.array([w, -x, -y, -z])


def quat_mul(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product a ⊗ b, scalar first (Fossen 2011 eq. 2.58): rotation b followed by a in the fixed frame."""
    aw, ax, ay, az = _vec(a, 4, 'a').tolist()
    bw, bx, by, bz = _vec(b, 4, 'b').tolist()
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def rotation_matrix(q: ArrayLike) -> np.ndarray:
    """R(q) = E1(q), body -> NED (seed §4.5.2 "E1", Fossen 2011 eq. 2.72). Assumes ‖q‖ = 1."""
    w, x, y, z = _vec(q, 4, 'q').tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R(q)·v (body -> NED) in plain floats, for per-sample paths where a 3 × 3 array costs more than the math.

    Same formula as ``rotation_matrix``; assumes ‖q‖ = 1."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def T_q(q: ArrayLike) -> np.ndarray:
    """E2(q) (4 × 3): ė = E2(q)·ν2 with ν2 = [p q r] in rad/s (seed §4.5.2, Fossen 2011 eq. 2.84)."""
    w, x, y, z = _vec(q, 4, 'q').tolist()
    return 0.5 * np.array([[-x, -y, -z], [w, -z, y], [z, w, -x], [-y, x, w]])


def E(q: ArrayLike) -> np.ndarray:
    """E(q) (7 × 6) = diag(E1(q), E2(q)): η̇_q = E(q)·ν (seed §4.5.2, Fossen 2011 eq. 2.87)."""
    out = np.zeros((7, 6))
    out[:3, :3] = rotation_matrix(q)
    out[3:, 3:] = T_q(q)
    return out


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Unit quaternion of the ZYX Euler angles (rad): q = qz(ψ) ⊗ qy(θ) ⊗ qx(φ) (MATLAB eul2quat 'ZYX')."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return np.array(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ]
    )


def euler_from_quat(q: ArrayLike) -> np.ndarray:
    """ZYX Euler angles [φ, θ, ψ] (rad) of a quaternion (normalised first); θ clamped at ±π/2 (Fossen 2011 eq. 2.96)."""
    w, x, y, z = quat_normalize(q).tolist()
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - x * z))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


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


def quat_from_rotvec(phi: ArrayLike) -> np.ndarray:
    """Exact quaternion exponential exp(φ/2) of a rotation vector φ (rad): [cos(|φ|/2), sin(|φ|/2)·φ/|φ|]."""
    a = _vec(phi, 3, 'phi')
    angle = math.sqrt(float(a @ a))
    if angle < 1e-12:
        return np.array([1.0, *(0.5 * a).tolist()])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), *(s * a).tolist()])


def quat_error(q: ArrayLike, q_ref: ArrayLike) -> np.ndarray:
    """Error quaternion q_e = q_ref* ⊗ q (rotation from the reference to q, in the reference frame), sign chosen so
    that η ≥ 0 (the shortest rotation; q and −q are the same attitude)."""
    qe = quat_mul(quat_conj(quat_normalize(q_ref)), quat_normalize(q))
    return -qe if qe[0] < 0 else qe


def quat_angle(q: ArrayLike) -> float:
    """Rotation angle 2·atan2(|ε|, |η|) in [0, π] of a quaternion (rad)."""
    w, x, y, z = _vec(q, 4, 'q').tolist()
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


def attitude_error_angle(q: ArrayLike, q_ref: ArrayLike) -> float:
    """Angle (rad, in [0, π]) of the rotation between two attitudes: 2·atan2(|ε_e|, η_e) with q_e = quat_error."""
    return quat_angle(quat_error(q, q_ref))
