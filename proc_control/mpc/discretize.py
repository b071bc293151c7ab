"""Exact zero-order-hold discretisation of an affine continuous-time model (used once per control step)."""

from __future__ import annotations

import math

import numpy as np

_TAYLOR_ORDER = 14  # with the scaled 1-norm θ ≤ 3/4 the truncation error is below θ¹⁵/15! ≈ 1e-14
_SCALED_NORM = 0.75  # (the MPC's ts·[[A, B, c], [0, 0, 0]] has a 1-norm of 0.65–0.69 on simulation1: no squaring)
# Paterson–Stockmeyer split of the degree-14 Taylor polynomial with s = 4: Σ_k X^k/k! =
# B0 + X⁴·(B1 + X⁴·(B2 + X⁴·B3)), B_i = Σ_{j<4} X^j/(4i + j)!  (row i of this table holds the 1/(4i + j)!, zero
# beyond the degree)
_PS_COEFFICIENTS = np.array(
    [[1.0 / math.factorial(4 * i + j) if 4 * i + j <= _TAYLOR_ORDER else 0.0 for j in range(4)] for i in range(4)]
)


def expm_workspace(n: int) -> np.ndarray:
    """A workspace for `expm_taylor` of n × n matrices (reused by a caller that exponentiates every step)."""
    work = np.empty((4, n, n))
    work[0] = np.eye(n)
    return work


def expm_taylor(M: np.ndarray, work: np.ndarray | None = None) -> np.ndarray:
    """exp(M) by scaling and squaring of the degree-14 Taylor polynomial (Moler & Van Loan 2003, method 3).

    Only matrix products: scipy's Padé expm solves a linear system through LAPACK, whose thread pool made a 21 × 21
    exponential cost milliseconds on a loaded 2-core machine; products of this size stay on one thread. At this size
    the cost is the number of numpy calls, so the polynomial is evaluated by Paterson–Stockmeyer (Higham 2008,
    §4.4.3): X², X³, X⁴, the four blocks B_i in one product with the coefficient table, then three products by X⁴
    (6 matrix products instead of Horner's 14; the same polynomial, rounded differently). Degree 14 rather than 12:
    a norm up to 3/4 needs no squaring (the MPC's matrices: one product and two calls fewer than degree 12 with one
    squaring, for a smaller truncation bound). `work` is an `expm_workspace(n)` to reuse, else one is allocated.
    """
    norm = float(np.abs(M).sum(axis=0).max())  # 1-norm
    if not math.isfinite(norm):
        return np.full_like(M, np.nan)
    squarings = max(0, math.ceil(math.log2(norm / _SCALED_NORM))) if norm > _SCALED_NORM else 0
    n = M.shape[0]
    powers = expm_workspace(n) if work is None else work  # I, X, X², X³
    np.multiply(M, 2.0**-squarings, out=powers[1])  # exact: a power of two
    np.matmul(powers[1], powers[1], out=powers[2])
    np.matmul(powers[1], powers[2], out=powers[3])
    X4 = powers[2] @ powers[2]
    B = (_PS_COEFFICIENTS @ powers.reshape(4, n * n)).reshape(4, n, n)
    E: np.ndarray = B[2] + X4 @ B[3]
    E = B[1] + X4 @ E
    E = B[0] + X4 @ E
    for _ in range(squarings):
        E = E @ E
    out: np.ndarray = E  # (numpy ≥ 2.4's stubs type a product of ndarrays as Any)
    return out


def zoh(A: np.ndarray, B: np.ndarray, c: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_d, B_d, c_d) of ẋ = A·x + B·u + c with u and c held over ts seconds: x⁺ = A_d·x + B_d·u + c_d.

    exp(ts·[[A, B, c], [0, 0, 0]]) = [[A_d, B_d, c_d], [0, I, 0], [0, 0, 1]] (Van Loan 1978), exact for the
    linearised model, so the prediction is consistent with the continuous Jacobians at any Ts.
    """
    n, nu = B.shape
    aug = np.zeros((n + nu + 1, n + nu + 1))
    aug[:n, :n] = A
    aug[:n, n : n + nu] = B
    aug[:n, -1] = c
    e = expm_taylor(ts * aug)
    return e[:n, :n], e[:n, n : n + nu], e[:n, -1]
