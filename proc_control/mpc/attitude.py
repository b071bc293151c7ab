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
