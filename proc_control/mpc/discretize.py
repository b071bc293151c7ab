"""Exact zero-order-hold discretisation of an affine continuous-time model (used once per control step)."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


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
    e = expm(ts * aug)
    return e[:n, :n], e[:n, n : n + nu], e[:n, -1]
