"""The MPC's QP in condensed form, with a sparsity pattern fixed at set-up.

The predicted error states are eliminated with the discretised model (δx_0 = 0, δx_{k+1} = A_d·δx_k +
B_d·u_{b(k)} + c_d), so δx_k = G_k·U + ξ_k with U the m free moves (move blocking: stage i uses move
b(i) = min(i, m − 1), as MATLAB's control horizon). Variables z = [u_0 … u_{m−1} | s]: thrusts (N) and one slack per
velocity axis shared by the horizon, in units of SLACK_UNIT (mm/s, mrad/s).

Why that unit: the slack's penalty (SONIA's 1e5 per m/s, 1e7 per (m/s)²) is 10⁵–10⁷ times the moves' Hessian
(eigenvalues ~1–100 on simulation1), and OSQP's own scaling (Ruiz, 10 passes when this was measured; the controller
now asks for 2, `DEFAULT_SOLVER_SETTINGS`) leaves enough of that spread for the
ADMM to need 150–500 iterations on the steps where a velocity bound becomes active. In mm/s the slack's weights are
100 and 20 and those solves are closer to the exact optimum (bench_mpc, report of issue 17); the optimum itself is
the same.

Why condensed: with the stage states as variables (the sparse form, 12·p + 8·m + 6 variables and the dynamics
as equality rows) OSQP needed a median of 300–1400 and up to 4700 ADMM iterations per step in the closed loop of
simulation1 (weights span 10⁻² to 10⁷), against a median of 10–20 and at most a few hundred (cold starts) for
the condensed QP, which has 8·m + 6 variables. It is still one sparse QP for OSQP: CSC matrices with a pattern
fixed at set-up (dense blocks stored explicitly), updated in place.

Constraints l ≤ A·z ≤ u, in row blocks:
    thrust     tmin ≤ u_j ≤ tmax                                    (hard)
    slack      s ≥ 0
    velocity   ν_k,i − c·s_i ≤ v_max,i   and   ν_k,i + c·s_i ≥ −v_max,i   k = 1..p, c = SLACK_UNIT   (soft: never
               infeasible)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

NX = 12  # error state [δp, φ, ν] of the QP (mpc.attitude): δp (m), φ (rad, frame of q0), ν as in the model
E_POSITION = slice(0, 3)  # δp
E_ATTITUDE = slice(3, 6)  # φ
E_VELOCITY = slice(6, 12)  # ν
NS = 6  # one slack per velocity axis
SLACK_UNIT = 1e-3  # m/s (rad/s) per unit of a slack variable (module docstring)


@dataclass(frozen=True)
class Pattern:
    """Structural non-zeros of a matrix in CSC order: the k-th stored entry is at (rows[k], cols[k])."""

    shape: tuple[int, int]
    rows: np.ndarray
    cols: np.ndarray
    indptr: np.ndarray

    @classmethod
    def from_mask(cls, mask: np.ndarray) -> Pattern:
        csc = sp.csc_matrix(mask.astype(float))  # placeholder ones: scipy would drop explicit zeros
        csc.sort_indices()
        cols = np.repeat(np.arange(mask.shape[1]), np.diff(csc.indptr))
        return cls(mask.shape, csc.indices.copy(), cols, csc.indptr.copy())

    def values(self, dense: np.ndarray) -> np.ndarray:
        """The pattern's entries of `dense` in CSC order (the `Px`/`Ax` vector OSQP expects)."""
        out: np.ndarray = dense[self.rows, self.cols]
        return out

    def matrix(self, dense: np.ndarray) -> sp.csc_matrix:
        """CSC matrix with exactly this pattern (zeros stored explicitly) and the values of `dense`."""
        return sp.csc_matrix((self.values(dense), self.rows.copy(), self.indptr.copy()), shape=self.shape)


class QpLayout:
    """Index arithmetic of the condensed QP for horizon p, m free moves and n_u thrusters."""

    def __init__(self, p: int, m: int, n_u: int) -> None:
        self.p, self.m, self.n_u = p, m, n_u
        self.n_U = n_u * m
        self.n = self.n_U + NS
        self.r_slack = self.n_U
        self.r_vel = self.r_slack + NS
        self.n_rows = self.r_vel + 2 * NS * p
        self.block_of = np.minimum(np.arange(p), m - 1)
        self.counts = np.bincount(self.block_of, minlength=m).astype(float)
        self.vel_upper = np.concatenate([self.r_vel + 2 * NS * k + np.arange(NS) for k in range(p)])
        self.vel_lower = self.vel_upper + NS

    def u(self, j: int) -> slice:
        """Columns of the thrust move j = 0..m−1."""
        return slice(self.n_u * j, self.n_u * (j + 1))

    @property
    def U(self) -> slice:
        return slice(0, self.n_U)

    @property
    def s(self) -> slice:
        return slice(self.n_U, self.n)

    def p_pattern(self) -> Pattern:
        """Upper triangle of P: dense over the moves, diagonal over the slacks."""
        mask = np.zeros((self.n, self.n), dtype=bool)
        mask[self.U, self.U] = True
        mask[self.s, self.s] = np.eye(NS, dtype=bool)
        return Pattern.from_mask(np.triu(mask))

    def a_pattern(self) -> Pattern:
        """A: identity rows for the thrust bounds and slacks; velocity rows dense over the moves plus ±1 slack."""
        return Pattern.from_mask((self.a_fixed() != 0.0) | self._vel_move_mask())

    def _vel_move_mask(self) -> np.ndarray:
        mask = np.zeros((self.n_rows, self.n), dtype=bool)
        mask[self.r_vel :, self.U] = True
        return mask

    def a_fixed(self) -> np.ndarray:
        """Dense A with the constant entries set and the velocity-move blocks zero."""
        A = np.zeros((self.n_rows, self.n))
        A[: self.n_U, self.U] = np.eye(self.n_U)
        A[self.r_slack : self.r_vel, self.s] = np.eye(NS)
        for k in range(self.p):
            r = self.r_vel + 2 * NS * k
            A[r : r + NS, self.s] = -SLACK_UNIT * np.eye(NS)
            A[r + NS : r + 2 * NS, self.s] = SLACK_UNIT * np.eye(NS)
        return A

    def predictions(
        self, Ad: np.ndarray, Bd: np.ndarray, cd: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(G (p, 12, n_U), ξ (p, 12)) with δx_k = G[k−1]·U + ξ[k−1] for stages k = 1..p; written into `out`
        (arrays of those shapes) when given, else new arrays."""
        G, xi = (np.empty((self.p, NX, self.n_U)), np.empty((self.p, NX))) if out is None else out
        g, x = np.zeros((NX, self.n_U)), np.zeros(NX)
        for k in range(self.p):
            gk, xk = G[k], xi[k]
            np.matmul(Ad, g, out=gk)
            j = int(self.block_of[k])
            gk[:, self.n_u * j : self.n_u * (j + 1)] += Bd
            np.matmul(Ad, x, out=xk)
            xk += cd
            g, x = gk, xk
        return G, xi
