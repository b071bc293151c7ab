"""Attitude in the MPC: a 3-parameter error state instead of raw quaternion components (no unwinding).

The QP does not carry the four quaternion components of the 13-state model (seed §4.5.2). About the linearisation
attitude q0 it carries a rotation vector φ (rad, body frame of q0): q = q0 ⊗ exp(φ/2), so that

    ∂q/∂φ = T_q(q0)  (4 × 3, Fossen 2011 eq. 2.84)    and    φ ≈ 4·T_q(q0)ᵀ·(q − q0),

since T_q(q0)ᵀ·T_q(q0) = I/4 and T_q(q0)ᵀ·q0 = 0 for a unit q0. The reference attitude enters as the shortest
rotation vector from q0 to q_ref (the error quaternion with a non-negative scalar part): q and −q give the same φ,
and targets at +179° and −179° are reached the short way.

SONIA's output weights on (qw, qx, qy, qz) keep their meaning: to second order in the error φ_e (frame of q_ref),
q − q_ref = T_q(q_ref)·φ_e, so Σ wᵢ²·(qᵢ − q_ref,ᵢ)² = φ_eᵀ·T_q(q_ref)ᵀ·diag(w²)·T_q(q_ref)·φ_e. With four equal
weights w this is (w²/4)·|φ_e|², i.e. w²/4 per rad² about every axis.

All functions are vectorised over the horizon (rows) and return new arrays.
"""

from __future__ import annotations

import numpy as np


def canonical(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (rows, scalar first) with a non-negative scalar part: one representative of ±q."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = q / n
    return np.where(out[..., :1] < 0.0, -out, out)


def conj_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a* ⊗ b for one quaternion a (4,) and rows b (n, 4), scalar first (Fossen 2011 eq. 2.58)."""
    aw, ax, ay, az = a[0], -a[1], -a[2], -a[3]
    bw, bx, by, bz = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def mul_exp(q0: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Rows q0 ⊗ exp(φ/2) for one unit quaternion q0 (4,) and rotation vectors φ (n, 3) in rad."""
    angle = np.linalg.norm(phi, axis=1)
    half = 0.5 * angle
    # sin(|φ|/2)/|φ| → 1/2 as |φ| → 0
    s = np.where(angle > 1e-9, np.sin(half) / np.where(angle > 1e-9, angle, 1.0), 0.5)
    bw = np.cos(half)
    bx, by, bz = s * phi[:, 0], s * phi[:, 1], s * phi[:, 2]
    aw, ax, ay, az = q0
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3), rad, of unit quaternions (n, 4), taking the short way (angle ≤ π)."""
    q = np.where(q[:, :1] < 0.0, -q, q)
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    # angle/sin(angle/2) → 2 as the angle → 0
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return k[:, None] * v


def T_q_rows(q: np.ndarray) -> np.ndarray:
    """T_q(q) (n, 4, 3) for rows of quaternions: ė = T_q(q)·ω (seed §4.5.2, Fossen 2011 eq. 2.84)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return 0.5 * np.stack(
        [
            np.stack([-x, -y, -z], axis=1),
            np.stack([w, -z, y], axis=1),
            np.stack([z, w, -x], axis=1),
            np.stack([-y, x, w], axis=1),
        ],
        axis=1,
    )


def attitude_weights(w_q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Attitude cost matrices (n, 3, 3) for SONIA's quaternion weights w_q (4,) at the reference attitudes q_ref (n, 4).

    Σ wᵢ²·(qᵢ − q_ref,ᵢ)² ≈ φ_eᵀ·T_q(q_ref)ᵀ·diag(w²)·T_q(q_ref)·φ_e (module docstring). The QP's error is
    φ − φ_ref in the frame of q0, which equals φ_e exactly for an error about the axis of φ_ref and to first order
    when φ_ref is small (the SO(3) right Jacobian is taken as I); with equal weights the matrix is isotropic.
    """
    w2 = np.asarray(w_q, dtype=float) ** 2
    if np.all(w2 == w2[0]):
        return np.broadcast_to(0.25 * w2[0] * np.eye(3), (q_ref.shape[0], 3, 3)).copy()
    tq = T_q_rows(q_ref)
    return np.einsum('nia,i,nib->nab', tq, w2, tq)
