"""Analytic Jacobians A = ∂f/∂x (13 × 13) and B = ∂f/∂u (13 × n) of the quaternion model (seed §6.2, §7.2).

Used by the MPC to linearise at every sample. Derived by hand from the vectors evaluated in `dynamics.nu_dot`
(Newton–Euler form, Fossen 2011 eq. 3.49–3.50, 6.43, 4.6); checked against central differences in the tests.
The quaternion is treated as four free coordinates (no projection on the unit sphere), exactly as `f` does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from proc_control.model.dynamics import _nu_dot, _vector
from proc_control.model.quaternion import _rotation
from proc_control.model.state import N_STATES, POSE, QUATERNION, VELOCITY
from proc_control.model.vehicle import ModelError, VehicleModel


def coriolis_damping_jacobian(model: VehicleModel, nu: Sequence[float]) -> list[list[float]]:
    """∂/∂ν of C(ν)·ν + D(ν)·ν (6 × 6 nested lists): `coriolis_jacobian` plus the damping's diag(cdl + 2·cdq·|ν|)."""
    rows = coriolis_jacobian(model, nu)
    c = model.consts
    for i, x in enumerate(nu):
        rows[i][i] += c.cdl[i] + 2.0 * c.cdq[i] * abs(x)
    return rows


def coriolis_jacobian(model: VehicleModel, nu: Sequence[float]) -> list[list[float]]:
    """∂/∂ν of C(ν)·ν (6 × 6 nested lists; linear in ν, since C(ν)·ν is quadratic), with

    rigid body   ∂F1/∂ν1 = m·S(ω)        ∂F1/∂ω = m·(−S(ν1) + ω·rgᵀ + (ω·rg)·I − 2·rg·ωᵀ)
                 ∂F2/∂ν1 = m·S(rg)·S(ω)  ∂F2/∂ω = S(ω)·I − S(I·ω) − m·S(rg)·S(ν1)
    added mass   ∂/∂ν1 [ω×A1ν1; ν1×A1ν1] = [S(ω)·A1; S(ν1)·A1 − S(A1ν1)]
                 ∂/∂ω  [ω×A1ν1; ω×A2ω]   = [−S(A1ν1); S(ω)·A2 − S(A2ω)]
    using S(a)·S(b) = b·aᵀ − (a·b)·I.
    """
    c = model.consts
    m, rg, Ib, a = c.m, c.rg, c.I_b, c.added
    u, v, w, p, q, r = nu
    lin, om = (u, v, w), (p, q, r)
    S_om = ((0.0, -r, q), (r, 0.0, -p), (-q, p, 0.0))
    S_v = ((0.0, -w, v), (w, 0.0, -u), (-v, u, 0.0))
    a1, a2 = a[:3], a[3:]
    av = (a1[0] * u, a1[1] * v, a1[2] * w)
    aw = (a2[0] * p, a2[1] * q, a2[2] * r)
    S_av = ((0.0, -av[2], av[1]), (av[2], 0.0, -av[0]), (-av[1], av[0], 0.0))
    S_aw = ((0.0, -aw[2], aw[1]), (aw[2], 0.0, -aw[0]), (-aw[1], aw[0], 0.0))
    h = (Ib[0] * p + Ib[1] * q + Ib[2] * r, Ib[3] * p + Ib[4] * q + Ib[5] * r, Ib[6] * p + Ib[7] * q + Ib[8] * r)
    S_h = ((0.0, -h[2], h[1]), (h[2], 0.0, -h[0]), (-h[1], h[0], 0.0))
    og = om[0] * rg[0] + om[1] * rg[1] + om[2] * rg[2]
    vg = lin[0] * rg[0] + lin[1] * rg[1] + lin[2] * rg[2]
    # I' = I + A2 (added rotational inertia on the diagonal)
    Ip = ((Ib[0] + a2[0], Ib[1], Ib[2]), (Ib[3], Ib[4] + a2[1], Ib[5]), (Ib[6], Ib[7], Ib[8] + a2[2]))
    rows: list[list[float]] = []
    for i in range(3):
        so, sv, sav = S_om[i], S_v[i], S_av[i]
        top_left = [so[j] * (m + a1[j]) for j in range(3)]
        top_right = [m * (-sv[j] + om[i] * rg[j] - 2.0 * rg[i] * om[j]) - sav[j] for j in range(3)]
        top_right[i] += m * og
        rows.append(top_left + top_right)
    for i in range(3):
        sv, sav, saw, sh = S_v[i], S_av[i], S_aw[i], S_h[i]
        so = S_om[i]
        bottom_left = [m * om[i] * rg[j] + sv[j] * a1[j] - sav[j] for j in range(3)]
        bottom_left[i] -= m * og
        bottom_right = [
            so[0] * Ip[0][j] + so[1] * Ip[1][j] + so[2] * Ip[2][j] - sh[j] - saw[j] - m * lin[i] * rg[j]
            for j in range(3)
        ]
        bottom_right[i] += m * vg
        rows.append(bottom_left + bottom_right)
    return rows


def restoring_jacobian_rows(model: VehicleModel, dk: Sequence[Sequence[float]], B: float) -> list[list[float]]:
    """−∂g/∂ξ (6 × len(ξ)) from ∂k/∂ξ (3 rows), k = R(q)ᵀ·[0 0 1]ᵀ: −g = [(W − B)·k; (W·rg − B·rb) × k]."""
    c = model.consts
    W, (wx, wy, wz), (bx, by, bz) = c.W, c.W_rg, c.rb
    rx, ry, rz = wx - B * bx, wy - B * by, wz - B * bz
    wb = W - B
    k0, k1, k2 = dk
    return [
        [wb * c for c in k0],
        [wb * c for c in k1],
        [wb * c for c in k2],
        [ry * c2 - rz * c1 for c1, c2 in zip(k1, k2, strict=True)],
        [rz * c0 - rx * c2 for c0, c2 in zip(k0, k2, strict=True)],
        [rx * c1 - ry * c0 for c0, c1 in zip(k0, k1, strict=True)],
    ]


def jacobians(
    model: VehicleModel,
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    tau_ext: Sequence[float] | np.ndarray | None = None,
    buoyancy: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = (∂f/∂x (13 × 13), ∂f/∂u (13 × n)) of `dynamics.f(model, x, u)`; new arrays.

    f is affine in u and τ_ext, so B = [0; M⁻¹·T] is constant and τ_ext does not change A; `buoyancy` (N, a
    constant) is the same option as in `f`. The current is not part of the linearisation.
    """
    xs = _vector(x, N_STATES, 'x')
    ua = np.asarray(u, dtype=float)
    if ua.shape != (model.n_thrusters,):
        raise ModelError(f'u: expected {model.n_thrusters} thrusts, got shape {ua.shape}')
    if tau_ext is not None:
        _vector(tau_ext, 6, 'tau_ext')
    if callable(buoyancy):
        raise ModelError('buoyancy: jacobians take a constant buoyant force (N)')
    Bf = model.B if buoyancy is None else float(buoyancy)
    _, _, _, qw, qx, qy, qz, u1, v1, w1, p, q, r = xs
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz, wx, wy, wz = qx * qy, qx * qz, qy * qz, qw * qx, qw * qy, qw * qz
    # ∂(R(q)·ν1)/∂q: η column 2·ε×ν1; ε columns 2·(−η·S(ν1) + (ε·ν1)·I + ε·ν1ᵀ − 2·ν1·εᵀ)
    ev = qx * u1 + qy * v1 + qz * w1
    e, n1 = (qx, qy, qz), (u1, v1, w1)
    S_n1 = ((0.0, -w1, v1), (w1, 0.0, -u1), (-v1, u1, 0.0))
    cross = (qy * w1 - qz * v1, qz * u1 - qx * w1, qx * v1 - qy * u1)
    R = (
        (1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)),
        (2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)),
        (2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)),
    )
    A = np.zeros((N_STATES, N_STATES))
    top = []
    for i in range(3):
        row = [0.0, 0.0, 0.0, 2.0 * cross[i]]
        row += [2.0 * (-qw * S_n1[i][j] + e[i] * n1[j] - 2.0 * n1[i] * e[j]) for j in range(3)]
        row[4 + i] += 2.0 * ev
        row += R[i]
        row += (0.0, 0.0, 0.0)
        top.append(row)
    hp, hq, hr = 0.5 * p, 0.5 * q, 0.5 * r
    hw, hx, hy, hz = 0.5 * qw, 0.5 * qx, 0.5 * qy, 0.5 * qz
    z6 = [0.0] * 6
    top += [
        [0.0, 0.0, 0.0, 0.0, -hp, -hq, -hr, *z6[:3], -hx, -hy, -hz],
        [0.0, 0.0, 0.0, hp, 0.0, hr, -hq, *z6[:3], hw, -hz, hy],
        [0.0, 0.0, 0.0, hq, -hr, 0.0, hp, *z6[:3], hz, hw, -hx],
        [0.0, 0.0, 0.0, hr, hq, -hp, 0.0, *z6[:3], -hy, hx, hw],
    ]
    A[POSE] = top
    dk = (
        (-2.0 * qy, 2.0 * qz, -2.0 * qw, 2.0 * qx),
        (2.0 * qx, 2.0 * qw, 2.0 * qz, 2.0 * qy),
        (0.0, -4.0 * qx, -4.0 * qy, 0.0),
    )
    G = restoring_jacobian_rows(model, dk, Bf)
    N = coriolis_damping_jacobian(model, (u1, v1, w1, p, q, r))
    # ∂ν̇/∂[q; ν]: the position does not enter the dynamics
    rows = [gi + [-c for c in ni] for gi, ni in zip(G, N, strict=True)]
    A[VELOCITY, QUATERNION.start :] = model.M_inv @ np.array(rows)
    Bm = np.zeros((N_STATES, model.n_thrusters))
    Bm[VELOCITY] = model.M_inv_T
    return A, Bm


N_ERROR = 12  # error state [δp, φ, ν] (below)
# flat indices in [A | c] (12 × 13) of the entries `ErrorStateJacobian` writes from products: rows 0-2 columns 3-8
# and 12, then column 12 of rows 6-11
_PRODUCTS = np.array(
    [13 * i + j for i in range(3) for j in (3, 4, 5, 6, 7, 8, 12)] + [13 * i + 12 for i in range(6, 12)]
)


class ErrorStateJacobian:
    """δ̇ = A·δ + B·u + c, the linearisation of `dynamics.f` in the 12 error coordinates δ = [δp, φ, ν] about a
    state x0 with a unit quaternion q0: x = x0 ⊕ δ is p0 + δp, q0 ⊗ exp(φ/2) (φ in rad, body frame of q0), ν0 + δν
    (the MPC's error state, `proc_control.mpc.attitude`). The same matrices as R·[∂f/∂x]·C of `jacobians` with
    ∂q/∂φ = T_q(q0) and φ = 4·T_q(q0)ᵀ·δq, written directly (no 13 × 13 products, exact for a unit q0):

        ∂ṗ/∂φ = −R(q0)·S(ν1)   ∂ṗ/∂ν1 = R(q0)   ∂φ̇/∂φ = −½·S(ω)   ∂φ̇/∂ω = I   (Fossen 2011 eq. 2.84)
        ∂ν̇/∂φ = −M⁻¹·∂g/∂φ with ∂k/∂φ = S(k0), k = R(q)ᵀ·[0 0 1]ᵀ   ∂ν̇/∂ν = −M⁻¹·∂(C(ν)·ν + D(ν)·ν)/∂ν

    B = [0; 0; M⁻¹·T] (f is affine in u) and c = δ̇ at δ = 0, u = 0: [R(q0)·ν1; ω; ν̇(u = 0)] (with τ_ext).
    ∂ν̇/∂[φ, ν] is linear in [k0, ν, |ν|, 1] (the Coriolis Jacobian is linear in ν, the damping's in |ν|, the
    restoring one in k0): it is one product of that 16-vector with a table built here from `coriolis_jacobian` and
    `restoring_jacobian_rows` at unit vectors. `buoyancy` (N) is the constant B of `jacobians`.
    """

    def __init__(self, model: VehicleModel, buoyancy: float | None = None) -> None:
        if callable(buoyancy):
            raise ModelError('buoyancy: jacobians take a constant buoyant force (N)')
        self.model = model
        self.buoyancy = model.B if buoyancy is None else float(buoyancy)
        c = model.consts
        # [A | c] (12 × 13) is [k0, ν, |ν|, 1]·table (16 × 12 × 13) except the entries that are products of the
        # state's values (ṗ's rows and ν̇(u = 0), written at _PRODUCTS in __call__)
        table = np.zeros((16, N_ERROR, N_ERROR + 1))
        nu_rows = table[:, 6:, 3:12]  # ∂ν̇/∂[φ, ν]
        unit = np.eye(6).tolist()
        for i in range(3):
            k = unit[i][:3]
            dk = ((0.0, -k[2], k[1]), (k[2], 0.0, -k[0]), (-k[1], k[0], 0.0))  # S(k)
            nu_rows[i, :, :3] = model.M_inv @ np.array(restoring_jacobian_rows(model, dk, self.buoyancy))
        for j in range(6):
            nu_rows[3 + j, :, 3:] = -(model.M_inv @ np.array(coriolis_jacobian(model, unit[j])))
            nu_rows[9 + j, :, 3 + j] = -2.0 * c.cdq[j] * model.M_inv[:, j]
        nu_rows[15, :, 3:] = -(model.M_inv * np.array(c.cdl))
        # φ̇ = ω − ½·ω × φ: ∂φ̇/∂φ = −½·S(ω) (rows of p, q, r), ∂φ̇/∂ω = I and c_φ = ω
        for j, (row, col) in enumerate(((4, 5), (5, 3), (3, 4))):
            table[6 + j, row, col], table[6 + j, col, row] = 0.5, -0.5
            table[6 + j, 3 + j, N_ERROR] = 1.0
        table[15, 3:6, 9:12] = np.eye(3)
        self._table = table.reshape(16, N_ERROR * (N_ERROR + 1))
        self.B = np.zeros((N_ERROR, model.n_thrusters))
        self.B[6:] = model.M_inv_T
        self.B.flags.writeable = False

    def __call__(
        self, x: Sequence[float] | np.ndarray, tau_ext: Sequence[float] | np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(A (12 × 12), c (12,)) about the state x (13,), whose quaternion is taken as unit; new arrays."""
        xs = _vector(x, N_STATES, 'x')
        tau = [0.0] * 6 if tau_ext is None else _vector(tau_ext, 6, 'tau_ext')
        _, _, _, qw, qx, qy, qz, u, v, w, p, q, r = xs
        R00, R01, R02, R10, R11, R12, R20, R21, R22 = _rotation(qw, qx, qy, qz)
        basis = [R20, R21, R22, u, v, w, p, q, r, abs(u), abs(v), abs(w), abs(p), abs(q), abs(r), 1.0]
        out = (np.array(basis) @ self._table).reshape(N_ERROR, N_ERROR + 1)  # [A | c]
        # rows of δṗ: ∂ṗ/∂φ row i = ν1 × R_i, ∂ṗ/∂ν1 = R, c = R·ν1; then ν̇(u = 0)
        out.reshape(-1)[_PRODUCTS] = [
            v * R02 - w * R01, w * R00 - u * R02, u * R01 - v * R00, R00, R01, R02, R00 * u + R01 * v + R02 * w,
            v * R12 - w * R11, w * R10 - u * R12, u * R11 - v * R10, R10, R11, R12, R10 * u + R11 * v + R12 * w,
            v * R22 - w * R21, w * R20 - u * R22, u * R21 - v * R20, R20, R21, R22, R20 * u + R21 * v + R22 * w,
            *_nu_dot(self.model.consts, R20, R21, R22, u, v, w, p, q, r, tau, self.buoyancy),
        ]  # fmt: skip
        return out[:, :N_ERROR], out[:, N_ERROR]

    def acceleration(
        self, x: Sequence[float] | np.ndarray, tau_ext: Sequence[float] | np.ndarray | None = None
    ) -> list[float]:
        """ν̇ (6 floats, m/s², rad/s²) of `dynamics.f` at the state x (13,) with no thrust (u = 0), τ_ext applied:
        the last six entries of c."""
        xs = _vector(x, N_STATES, 'x')
        tau = [0.0] * 6 if tau_ext is None else _vector(tau_ext, 6, 'tau_ext')
        _, _, _, qw, qx, qy, qz, u, v, w, p, q, r = xs
        k0, k1, k2 = _rotation(qw, qx, qy, qz)[6:]
        return _nu_dot(self.model.consts, k0, k1, k2, u, v, w, p, q, r, tau, self.buoyancy)
