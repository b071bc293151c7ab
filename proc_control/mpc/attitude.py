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

All functions are vectorised over the horizon (rows) and return new arrays; the quaternion algebra they use is
`proc_control.model.quaternion`.
"""

from __future__ import annotations

import numpy as np

from proc_control.model.kinematics import T_q_batch


def attitude_weights(w_q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Attitude cost matrices (n, 3, 3) for SONIA's quaternion weights w_q (4,) at the reference attitudes q_ref (n, 4).

    Σ wᵢ²·(qᵢ − q_ref,ᵢ)² ≈ φ_eᵀ·T_q(q_ref)ᵀ·diag(w²)·T_q(q_ref)·φ_e (module docstring). The QP's error is
    φ − φ_ref in the frame of q0, which equals φ_e exactly for an error about the axis of φ_ref and to first order
    when φ_ref is small (the SO(3) right Jacobian is taken as I); with equal weights the matrix is isotropic.
    """
    w2 = np.asarray(w_q, dtype=float) ** 2
    if np.all(w2 == w2[0]):
        isotropic: np.ndarray = np.broadcast_to(0.25 * w2[0] * np.eye(3), (q_ref.shape[0], 3, 3)).copy()
        return isotropic
    tq = T_q_batch(q_ref)
    weights: np.ndarray = np.einsum('nia,i,nib->nab', tq, w2, tq)
    return weights


# L(q0*)ᵀ, transposed matrix of left multiplication by the conjugate: q0* ⊗ b = L(q0*)·b with, for q0 = [w, x, y, z],
# L(q0*) = [[w, x, y, z], [−x, w, z, −y], [−y, −z, w, x], [−z, y, −x, w]]: entries q0[index]·sign
_LEFT_T_INDEX = np.array([[0, 1, 2, 3], [1, 0, 3, 2], [2, 3, 0, 1], [3, 2, 1, 0]])
_LEFT_T_SIGN = np.array([[1.0, -1.0, -1.0, -1.0], [1.0, 1.0, -1.0, 1.0], [1.0, 1.0, 1.0, -1.0], [1.0, -1.0, 1.0, 1.0]])
_TINY = float(np.finfo(float).tiny)
_LEFT_T_INDEX.flags.writeable = False
_LEFT_T_SIGN.flags.writeable = False


def shortest_rotations(q0: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Rotation vectors (n, 3), rad, frame of q0, of the shortest rotations from the unit quaternion q0 (4,) to the
    rows of q_ref (n, 4): rotvec(q_e) of the error quaternion q_e = q0* ⊗ q_ref taken with a non-negative scalar
    part (q ≡ −q: an angle ≤ π, the module docstring's no-unwinding rule).

    q0* ⊗ q_ref is one product by the 4 × 4 matrix of left multiplication by q0* (Fossen 2011 eq. 2.58), and
    rotvec(q_e) = 2·atan2(‖ε‖, |η|)·sign(η)·ε/‖ε‖ does not depend on ‖q_e‖, so the rows are not renormalised.
    """
    left_t = q0.take(_LEFT_T_INDEX) * _LEFT_T_SIGN  # L(q0*)ᵀ
    e = q_ref @ left_t
    eta, eps = e[:, 0], e[:, 1:]
    s = np.sqrt(np.add.reduce(eps * eps, axis=1))
    # atan2(s, |η|)/s keeps its precision as s → 0 (→ 1/|η|); the floor only turns 0/0 into 0 (then ε = 0)
    k = np.where(eta < 0.0, -2.0, 2.0) * np.arctan2(s, np.abs(eta)) / np.maximum(s, _TINY)
    phi: np.ndarray = k[:, None] * eps
    return phi
