"""The MPC's sparse QP: variable and constraint layout with a sparsity pattern fixed at set-up.

Variables z = [δx_1 … δx_p | u_0 … u_{m−1} | s]: the 12-component error states of stages 1..p (position (m),
rotation vector (rad), body velocities), the m free thrust moves (N, move blocking: stage i uses move
min(i, m − 1)) and one slack per velocity axis shared by the horizon (m/s, rad/s).

Constraints l ≤ A·z ≤ u, in row blocks:
    dynamics   δx_{k+1} − A_d·δx_k − B_d·u_{b(k)} = c_d       k = 0..p−1 (δx_0 = 0)
    thrust     tmin ≤ u_j ≤ tmax
    slack      s ≥ 0
    velocity   ν_k,i − s_i ≤ v_max,i   and   ν_k,i + s_i ≥ −v_max,i     (soft limits, never infeasible)

The dense matrices `P` (full symmetric) and `A` are kept as numpy arrays and written block by block; OSQP receives
only the entries of the fixed pattern (`Px`, `Ax`, in CSC order), so every update keeps the sparsity of the set-up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

NX = 12  # δp (3), φ (3), ν (6)
NS = 6  # one slack per velocity axis


@dataclass(frozen=True)
class Pattern:
    """Structural non-zeros of a matrix, in CSC order: rows[k], cols[k] is the k-th stored entry."""

    shape: tuple[int, int]
    rows: np.ndarray
    cols: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray

    @classmethod
    def from_mask(cls, mask: np.ndarray) -> Pattern:
        # csc of the mask's positions with placeholder ones (explicit zeros would be dropped by scipy)
        csc = sp.csc_matrix(mask.astype(float))
        csc.sort_indices()
        cols = np.repeat(np.arange(mask.shape[1]), np.diff(csc.indptr))
        return cls(mask.shape, csc.indices.copy(), cols, csc.indices.copy(), csc.indptr.copy())

    def values(self, dense: np.ndarray) -> np.ndarray:
        """The pattern's entries of `dense`, in CSC order (the `Px`/`Ax` vector OSQP expects)."""
        return dense[self.rows, self.cols]

    def matrix(self, dense: np.ndarray) -> sp.csc_matrix:
        """A CSC matrix with exactly this pattern (zeros stored explicitly) and the values of `dense`."""
        return sp.csc_matrix((self.values(dense), self.indices, self.indptr), shape=self.shape)


class QpLayout:
    """Index arithmetic of the QP for horizon p, m free moves and n thrusters."""

    def __init__(self, p: int, m: int, n_u: int) -> None:
        self.p, self.m, self.n_u = p, m, n_u
        self.n_x_vars = NX * p
        self.u0 = self.n_x_vars
        self.s0 = self.u0 + n_u * m
        self.n = self.s0 + NS
        self.r_dyn = 0
        self.r_thrust = NX * p
        self.r_slack = self.r_thrust + n_u * m
        self.r_vel = self.r_slack + NS
        self.n_rows = self.r_vel + 2 * NS * p
        # stage i (0..p−1) uses move b(i); block j is held for counts[j] stages
        self.block_of = np.minimum(np.arange(p), m - 1)
        self.counts = np.bincount(self.block_of, minlength=m).astype(float)

    def x(self, k: int) -> slice:
        """Columns of δx_k, k = 1..p."""
        return slice(NX * (k - 1), NX * k)

    def u(self, j: int) -> slice:
        """Columns of the thrust move j, j = 0..m−1."""
        return slice(self.u0 + self.n_u * j, self.u0 + self.n_u * (j + 1))

    @property
    def s(self) -> slice:
        return slice(self.s0, self.s0 + NS)

    def dyn_rows(self, k: int) -> slice:
        """Rows of the dynamics δx_{k+1} = A_d·δx_k + B_d·u + c_d, k = 0..p−1."""
        return slice(NX * k, NX * (k + 1))

    def vel_rows(self, k: int) -> tuple[slice, slice]:
        """Rows of the upper and lower soft velocity limits of stage k = 1..p."""
        r = self.r_vel + 2 * NS * (k - 1)
        return slice(r, r + NS), slice(r + NS, r + 2 * NS)

    def a_pattern(self) -> Pattern:
        """Pattern of A: dense A_d/B_d blocks (their values change every step), fixed ±1 entries elsewhere."""
        mask = np.zeros((self.n_rows, self.n), dtype=bool)
        for k in range(self.p):
            rows = self.dyn_rows(k)
            mask[rows, self.x(k + 1)] |= np.eye(NX, dtype=bool)
            if k > 0:
                mask[rows, self.x(k)] = True
            mask[rows, self.u(int(self.block_of[k]))] = True
        for j in range(self.m):
            mask[self.r_thrust + self.n_u * j : self.r_thrust + self.n_u * (j + 1), self.u(j)] |= np.eye(
                self.n_u, dtype=bool
            )
        mask[self.r_slack : self.r_slack + NS, self.s] |= np.eye(NS, dtype=bool)
        for k in range(1, self.p + 1):
            c = self.x(k).start + 6
            for rows in self.vel_rows(k):
                mask[rows, c : c + NS] |= np.eye(NS, dtype=bool)
                mask[rows, self.s] |= np.eye(NS, dtype=bool)
        return Pattern.from_mask(mask)

    def p_pattern(self) -> Pattern:
        """Pattern of the upper triangle of P: per stage diagonal + a full 3 × 3 attitude block, thrust moves
        diagonal with the Δu coupling of consecutive moves, slacks diagonal."""
        mask = np.zeros((self.n, self.n), dtype=bool)
        for k in range(1, self.p + 1):
            c = self.x(k).start
            mask[c : c + NX, c : c + NX] |= np.eye(NX, dtype=bool)
            mask[c + 3 : c + 6, c + 3 : c + 6] = True
        for j in range(self.m):
            mask[self.u(j), self.u(j)] |= np.eye(self.n_u, dtype=bool)
            if j > 0:
                mask[self.u(j - 1), self.u(j)] |= np.eye(self.n_u, dtype=bool)
        mask[self.s, self.s] |= np.eye(NS, dtype=bool)
        return Pattern.from_mask(np.triu(mask))

    def a_fixed(self) -> np.ndarray:
        """Dense A with the constant entries set and the A_d/B_d blocks zero."""
        A = np.zeros((self.n_rows, self.n))
        for k in range(self.p):
            A[self.dyn_rows(k), self.x(k + 1)] = np.eye(NX)
        for j in range(self.m):
            A[self.r_thrust + self.n_u * j : self.r_thrust + self.n_u * (j + 1), self.u(j)] = np.eye(self.n_u)
        A[self.r_slack : self.r_slack + NS, self.s] = np.eye(NS)
        for k in range(1, self.p + 1):
            upper, lower = self.vel_rows(k)
            c = self.x(k).start + 6
            A[upper, c : c + NS] = np.eye(NS)
            A[upper, self.s] = -np.eye(NS)
            A[lower, c : c + NS] = np.eye(NS)
            A[lower, self.s] = np.eye(NS)
        return A
