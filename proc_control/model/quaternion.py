"""The one home of the quaternion algebra: unit quaternions scalar first, q = [η, ε1, ε2, ε3] (seed §4.3).

q rotates body vectors into NED, R(q) = I + 2η·S(ε) + 2·S(ε)² (seed §4.5.2, Fossen 2011 eq. 2.72); Euler angles
(φ, θ, ψ) are ZYX in radians (seed §4.5.1). Each formula is written once, over components, and serves both forms:
- single quaternions (`quat_mul`, `rotation_matrix`, ...) unpack to plain floats: per-sample paths pay no numpy
  call per component;
- rows of quaternions (`*_batch`, (..., 4) arrays) evaluate the same expressions on numpy columns.
Every function returns new values and leaves its inputs untouched. Signs are only normalised where a docstring says
so: the trajectory generator relies on the sign of a quaternion to tell a turn of θ from one of θ − 2π.

Gazebo's world ENU / body FLU frames convert here too (`pose_enu_flu`, `pose_ned_frd`, `twist_enu`). The order of
components on ROS messages and VectorNav frames (scalar last) is converted in `proc_control.messages.convert`,
nowhere else. `scipy.spatial.transform.Rotation` serves the batch conversions where
bit-for-bit agreement with the control path does not matter (`euler_from_quat_batch`, for plots and reports); it is
not used for one pose, where its per-call overhead is larger than the math.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import TypeVar

import numpy as np

ArrayLike = Sequence[float] | np.ndarray
_T = TypeVar('_T', float, np.ndarray)


class KinematicsError(ValueError):
    """An attitude input has the wrong shape or is degenerate (zero quaternion, non-finite values)."""


def _vec(v: ArrayLike, n: int, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise KinematicsError(f'{name}: expected shape ({n},), got {a.shape}')
    return a


def _columns(q: ArrayLike) -> list[np.ndarray]:
    a = np.asarray(q, dtype=float)
    return [a[..., i] for i in range(a.shape[-1])]


def vector_norm(a: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """Euclidean norms along ``axis``: np.linalg.norm(a, axis=axis, keepdims=keepdims) of a real array, the same
    sum (bit-identical), without its dispatch (a few µs per call at the MPC's sizes)."""
    squares = np.add.reduce(a * a, axis=axis, keepdims=True) if keepdims else np.add.reduce(a * a, axis=axis)
    out: np.ndarray = np.sqrt(squares)
    return out


def _stack_last(parts: tuple[np.ndarray, ...]) -> np.ndarray:
    """np.stack(parts, axis=-1) for arrays of one shape (cheaper than np.stack at the MPC's sizes)."""
    out = np.empty((*np.shape(parts[0]), len(parts)))
    for i, part in enumerate(parts):
        out[..., i] = part
    return out


# --- the formulas, over components (floats or numpy columns) ---------------------------------------------------


def _hamilton(aw: _T, ax: _T, ay: _T, az: _T, bw: _T, bx: _T, by: _T, bz: _T) -> tuple[_T, _T, _T, _T]:
    """a ⊗ b, scalar first (Fossen 2011 eq. 2.58)."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _rotation(w: _T, x: _T, y: _T, z: _T) -> tuple[_T, _T, _T, _T, _T, _T, _T, _T, _T]:
    """R(q) row by row (Fossen 2011 eq. 2.72); assumes ‖q‖ = 1."""
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - w * z),
        2 * (x * z + w * y),
        2 * (x * y + w * z),
        1 - 2 * (x * x + z * z),
        2 * (y * z - w * x),
        2 * (x * z - w * y),
        2 * (y * z + w * x),
        1 - 2 * (x * x + y * y),
    )


# --- single quaternions ----------------------------------------------------------------------------------------


def quat_normalize(q: ArrayLike) -> np.ndarray:
    """e / ‖e‖ (seed §4.6); the sign is kept. Raises KinematicsError for a zero or non-finite quaternion."""
    a = _vec(q, 4, 'q')
    n = math.sqrt(float(a @ a))
    if not math.isfinite(n) or n < 1e-12:
        raise KinematicsError(f'q: cannot normalise {a.tolist()}')
    out: np.ndarray = a / n
    return out


def quat_conj(q: ArrayLike) -> np.ndarray:
    """Conjugate [η, −ε] (the inverse rotation for a unit quaternion)."""
    w, x, y, z = _vec(q, 4, 'q').tolist()
    return np.array([w, -x, -y, -z])


def quat_mul(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product a ⊗ b, scalar first (Fossen 2011 eq. 2.58): rotation b followed by a in the fixed frame."""
    return np.array(_hamilton(*_vec(a, 4, 'a').tolist(), *_vec(b, 4, 'b').tolist()))


def quat_mul_floats(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """`quat_mul` of two plain-float quaternions (4 values each, not checked), for per-sample paths."""
    return _hamilton(*a, *b)


def rotation_matrix(q: ArrayLike) -> np.ndarray:
    """R(q) = E1(q), body -> NED (seed §4.5.2 "E1", Fossen 2011 eq. 2.72). Assumes ‖q‖ = 1."""
    return np.array(_rotation(*_vec(q, 4, 'q').tolist())).reshape(3, 3)


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R(q)·v (body -> NED) in plain floats, for per-sample paths where a 3 × 3 array costs more than the math.

    The entries of ``_rotation`` written out in the products: the estimator calls this at every sensor sample, and
    building the nine entries first costs ~0.4 µs more per call. Assumes ‖q‖ = 1."""
    w, x, y, z = q
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


# Gazebo's frames (REP 103): world ENU (x east, y north, z up), body FLU (x forward, y left, z up). Both changes of
# axes are proper rotations by π, so poses convert with two quaternion products and vectors with one rotation.
_Q_ENU_NED = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)  # π about (1, 1, 0)/√2: NED coordinates -> ENU (y, x, −z)
_Q_FRD_FLU = (0.0, 1.0, 0.0, 0.0)  # π about x: FLU coordinates -> FRD (x, −y, −z)


def enu_from_ned(v: ArrayLike) -> np.ndarray:
    """A world vector in NED -> ENU: (n, e, d) -> (e, n, −d). Its own inverse (ned_from_enu is the same map)."""
    n, e, d = _vec(v, 3, 'v').tolist()
    return np.array([e, n, -d])


ned_from_enu = enu_from_ned


def pose_enu_flu(position_ned: ArrayLike, q_ned_frd: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """The model's pose (NED position, q body FRD -> NED) -> Gazebo's (ENU position, q body FLU -> ENU):
    q_enu = q_ENU←NED ⊗ q ⊗ q_FRD←FLU, sign normalised to η ≥ 0. A yaw of 90° NED (facing east) is a yaw of 0° ENU;
    a depth of 1 m is z = −1 m."""
    q = quat_mul(quat_mul(_Q_ENU_NED, _vec(q_ned_frd, 4, 'q')), _Q_FRD_FLU)
    return enu_from_ned(position_ned), q if q[0] >= 0 else -q


def pose_ned_frd(position_enu: ArrayLike, q_enu_flu: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of `pose_enu_flu`: Gazebo's (ENU position, q FLU -> ENU) -> the model's (NED position, q FRD -> NED)."""
    q = quat_mul(quat_mul(quat_conj(_Q_ENU_NED), _vec(q_enu_flu, 4, 'q')), quat_conj(_Q_FRD_FLU))
    return ned_from_enu(position_enu), q if q[0] >= 0 else -q


def twist_enu(q_ned_frd: ArrayLike, linear_body: ArrayLike, angular_body: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Body velocities (u v w in m/s, p q r in rad/s, FRD) -> the same motion in world ENU coordinates, as
    gazebo_msgs/ModelState's twist with reference_frame 'world' expects: ENU←NED · R(q) · ν."""
    R = rotation_matrix(q_ned_frd)
    return enu_from_ned(R @ _vec(linear_body, 3, 'linear')), enu_from_ned(R @ _vec(angular_body, 3, 'angular'))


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


def quat_from_rotvec(phi: ArrayLike) -> np.ndarray:
    """Exact quaternion exponential exp(φ/2) of a rotation vector φ (rad): [cos(|φ|/2), sin(|φ|/2)·φ/|φ|]."""
    return np.array(rotvec_quat(*_vec(phi, 3, 'phi').tolist()))


def rotvec_quat(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """`quat_from_rotvec` of φ = (x, y, z) (rad) as plain floats, for per-sample paths. |φ|² is summed left to right,
    as numpy's dot of three values (OpenBLAS's ddot below its block size)."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), s * x, s * y, s * z)


def quat_log(q: ArrayLike) -> np.ndarray:
    """Unit q -> rotation vector φ = θ·axis with θ = 2·atan2(|ε|, η) ∈ [0, 2π]: a negative η gives θ > π."""
    a = np.asarray(q, dtype=float)
    n = float(np.linalg.norm(a[1:]))
    if n < 1e-15:
        return np.zeros(3)
    phi: np.ndarray = 2.0 * np.arctan2(n, a[0]) * a[1:] / n
    return phi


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


# --- rows of quaternions (..., 4) ------------------------------------------------------------------------------


def quat_mul_batch(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product a ⊗ b (Fossen 2011 eq. 2.58) over (..., 4) arrays, broadcasting."""
    return _stack_last(_hamilton(*_columns(a), *_columns(b)))


def rotation_matrix_batch(q: ArrayLike) -> np.ndarray:
    """R(q), body -> NED (Fossen 2011 eq. 2.72), for (..., 4) unit quaternions -> (..., 3, 3)."""
    cols = _columns(q)
    return np.stack(_rotation(*cols), axis=-1).reshape((*cols[0].shape, 3, 3))


def quat_exp_batch(phi: ArrayLike) -> np.ndarray:
    """Rotation vectors (..., 3) -> unit quaternions (..., 4): [cos(θ/2), sin(θ/2)·axis], θ = |φ| (may exceed π)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1, keepdims=True)
    safe = np.where(theta > 1e-15, theta, 1.0)
    return np.concatenate((np.cos(theta / 2), np.sin(theta / 2) * phi / safe), axis=-1)


def quat_from_rotvec_batch(phi: np.ndarray) -> np.ndarray:
    """Rows of rotation vectors φ (n, 3), rad -> exp(φ/2) (n, 4), the batch form of `quat_from_rotvec` (the MPC's).

    Same exponential as `quat_exp_batch` (the trajectory generator's) with the products in another order; the two
    differ in the last bit, and merging them would change the simulator's results, so both are kept."""
    angle = vector_norm(phi, axis=1)
    half = 0.5 * angle
    # sin(|φ|/2)/|φ| → 1/2 as |φ| → 0
    s = np.where(angle > 1e-9, np.sin(half) / np.where(angle > 1e-9, angle, 1.0), 0.5)
    return _stack_last((np.cos(half), s * phi[:, 0], s * phi[:, 1], s * phi[:, 2]))


def rotvec_batch(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3), rad, of unit quaternions (n, 4), taking the short way (angle ≤ π)."""
    q = np.where(q[:, :1] < 0.0, -q, q)
    v = q[:, 1:]
    s = vector_norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    # angle/sin(angle/2) → 2 as the angle → 0
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    phi: np.ndarray = k[:, None] * v
    return phi


def euler_from_quat_batch(q: ArrayLike) -> np.ndarray:
    """ZYX Euler angles (n, 3) [φ, θ, ψ] in rad of quaternions (n, 4), normalised first (scipy's Rotation).

    At θ = ±π/2 the split between φ and ψ is arbitrary (scipy's gimbal-lock warning is silenced)."""
    from scipy.spatial.transform import Rotation  # here: the control process never pays for the import

    with warnings.catch_warnings():
        warnings.simplefilter('ignore', UserWarning)
        ypr = Rotation.from_quat(np.asarray(q, dtype=float), scalar_first=True).as_euler('ZYX')
    rpy: np.ndarray = ypr[:, ::-1]
    return rpy


def continuous_batch(q: ArrayLike, prev: ArrayLike | None = None) -> np.ndarray:
    """Rows (n, 4) with each sign (q ≡ −q) chosen closest to the row before, the first to ``prev`` when given:
    a sequence without hemisphere jumps (a new array)."""
    out = np.array(q, dtype=float)
    if len(out) == 0:
        return out
    last = out[0] if prev is None else np.asarray(prev, dtype=float)
    for k in range(len(out)):
        if out[k] @ last < 0:
            out[k] = -out[k]
        last = out[k]
    return out


def canonical_batch(q: ArrayLike) -> np.ndarray:
    """Unit quaternions (rows, scalar first) with a non-negative scalar part: one representative of ±q."""
    a = np.asarray(q, dtype=float)
    out = a / vector_norm(a, axis=-1, keepdims=True)
    canonical: np.ndarray = np.where(out[..., :1] < 0.0, -out, out)
    return canonical
