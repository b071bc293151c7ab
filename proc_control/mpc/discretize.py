"""Exact zero-order-hold discretisation of an affine continuous-time model (used once per control step)."""

from __future__ import annotations

import math

import numpy as np

_TAYLOR_ORDER = 12  # with the scaled norm ≤ 1/2 the truncation error is below 1e-14
_SCALED_NORM = 0.5


def expm_taylor(M: np.ndarray) -> np.ndarray:
    """exp(M) by scaling and squaring of a Taylor polynomial (Moler & Van Loan 2003, method 3).

    Only matrix products: scipy's Padé expm solves a linear system through LAPACK, whose thread pool made a 21 × 21
    exponential cost milliseconds on a loaded 2-core machine; products of this size stay on one thread. The
    products are written into two buffers (the per-step cost at this size is the number of numpy calls).
    """
    norm = float(np.max(np.sum(np.abs(M), axis=0)))  # 1-norm
    if not math.isfinite(norm):
        return np.full_like(M, np.nan)
    squarings = max(0, math.ceil(math.log2(norm / _SCALED_NORM))) if norm > _SCALED_NORM else 0
    X = M / (2.0**squarings)
    n = M.shape[0]
    eye = np.eye(n)
    E = np.eye(n)
    T = np.empty_like(E)
    for k in range(_TAYLOR_ORDER, 0, -1):  # Horner: I + X/1·(I + X/2·(I + …))
        np.matmul(X, E, out=T)
        np.divide(T, k, out=T)
        np.add(eye, T, out=E)
    for _ in range(squarings):
        np.matmul(E, E, out=T)
        E, T = T, E
    return E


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
