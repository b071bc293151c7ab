"""The 13-state quaternion model ẋ = f(x, u) (seed §4.15) and its fixed-step RK4 integration.

x = [x y z η ε1 ε2 ε3 u v w p q r]: NED position (m), unit quaternion body -> NED, body velocities ν (m/s, rad/s);
the layout is named in `proc_control.model.state`.

    η̇ = E(q)·ν                                             (seed §4.5.2)
    M·ν̇_r + C(ν_r)·ν_r + D(ν_r)·ν_r + g(q) = T·u + τ_ext     (seed §4.7, Fossen 2011 eq. 10.1)

with ν_r = ν − [R(q)ᵀ·v_c; 0] the velocity relative to a constant irrotational NED current v_c (ν_r = ν without
current). For such a current the rigid-body terms may be written in ν_r (Fossen 2011 property 8.1), and
ν̇ = ν̇_r − [ω × R(q)ᵀ·v_c; 0].

The textbook matrices (C_RB, C_A, C, D, g) are written out below for reading and testing; `f` and `rk4_step`
evaluate the same vectors with plain floats because numpy's per-call overhead dominates at this size.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from proc_control.model.kinematics import skew
from proc_control.model.quaternion import rotation_matrix
from proc_control.model.state import N_STATES, QUATERNION
from proc_control.model.vehicle import HotConstants, ModelError, VehicleModel

Buoyancy = float | Callable[[float], float] | None


# --- textbook matrices (numpy, for reading and tests) -------------------------------------------------------------


def C_RB(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    """Rigid-body Coriolis-centripetal matrix as the seed expands it (§4.9), skew-symmetric:
    [[0, −m·S(ν1) − m·S(ν2)·S(rg)], [−m·S(ν1) + m·S(rg)·S(ν2), −S(I_b·ν2)]].

    C_RB(ν)·ν equals the Newton–Euler inertial forces m·(ω × ν1 + ω × (ω × rg)), ω × (I_b·ω) + m·rg × (ω × ν1)
    (Fossen 2011 eq. 3.49–3.50), which is what `nu_dot` evaluates.
    """
    nu = np.asarray(nu, dtype=float)
    v1, v2 = nu[:3], nu[3:]
    m, S_rg, S_v2 = model.m, skew(model.rg), skew(v2)
    out = np.zeros((6, 6))
    out[:3, 3:] = -m * skew(v1) - m * S_v2 @ S_rg
    out[3:, :3] = -m * skew(v1) + m * S_rg @ S_v2
    out[3:, 3:] = -skew(model.I_b @ v2)
    return out


def C_A(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    """Hydrodynamic Coriolis-centripetal matrix for diagonal M_A (Fossen 2011 eq. 6.43, seed §4.9):
    [[0, −S(A11·ν1)], [−S(A11·ν1), −S(A22·ν2)]]."""
    nu = np.asarray(nu, dtype=float)
    a = model.added * nu
    out = np.zeros((6, 6))
    out[:3, 3:] = -skew(a[:3])
    out[3:, :3] = -skew(a[:3])
    out[3:, 3:] = -skew(a[3:])
    return out


def C(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    """C(ν) = C_RB(ν) + C_A(ν) (seed §4.9); νᵀ·C(ν)·ν = 0."""
    out: np.ndarray = C_RB(model, nu) + C_A(model, nu)
    return out


def D(model: VehicleModel, nu: np.ndarray) -> np.ndarray:
    """D(ν) = D_l + D_q(|ν|) = diag(cdl) + diag(cdq·|ν|), positive coefficients (seed §4.10, Fossen 2011 eq. 6.60)."""
    return np.diag(model.cdl + model.cdq * np.abs(np.asarray(nu, dtype=float)))


def g(model: VehicleModel, q: np.ndarray, buoyancy: float | None = None) -> np.ndarray:
    """Restoring forces g(q) = −[f_G + f_B; rg × f_G + rb × f_B] with f_G = R(q)ᵀ·[0 0 W]ᵀ, f_B = −R(q)ᵀ·[0 0 B]ᵀ
    (seed §4.11, Fossen 2011 eq. 4.6). `buoyancy` (N) replaces B = ρ·g·V (the plant's bounded buoyancy)."""
    B = model.B if buoyancy is None else float(buoyancy)
    R = rotation_matrix(q)
    f_G = R.T @ np.array([0.0, 0.0, model.W])
    f_B = -R.T @ np.array([0.0, 0.0, B])
    return -np.concatenate([f_G + f_B, np.cross(model.rg, f_G) + np.cross(model.rb, f_B)])


def kinetic_energy(model: VehicleModel, nu: np.ndarray) -> float:
    """½·νᵀ·M·ν (J), including the added mass (Fossen 2011 eq. 3.39)."""
    nu = np.asarray(nu, dtype=float)
    return 0.5 * float(nu @ model.M @ nu)


# --- fast evaluation ---------------------------------------------------------------------------------------------


def _vector(a: Sequence[float] | np.ndarray, n: int, name: str) -> list[float]:
    out = a.tolist() if isinstance(a, np.ndarray) else [float(v) for v in a]
    if len(out) != n or (out and isinstance(out[0], list)):
        raise ModelError(f'{name}: expected {n} values, got shape {np.shape(a)}')
    return out


def generalized_force(
    model: VehicleModel, u: Sequence[float] | np.ndarray, tau_ext: Sequence[float] | np.ndarray | None = None
) -> list[float]:
    """τ = T·u (+ τ_ext), six plain floats (N, N·m) (seed §4.14)."""
    ua = np.asarray(u, dtype=float)
    if ua.shape != (model.n_thrusters,):
        raise ModelError(f'u: expected {model.n_thrusters} thrusts, got shape {ua.shape}')
    tau: list[float] = (model.T @ ua).tolist()
    if tau_ext is not None:
        e = _vector(tau_ext, 6, 'tau_ext')
        tau = [a + b for a, b in zip(tau, e, strict=True)]
    return tau


def nu_dot(model: VehicleModel, k: Sequence[float], nu: Sequence[float], tau: Sequence[float], B: float) -> list[float]:
    """ν̇ = M⁻¹·(τ − C(ν)·ν − D(ν)·ν − g) as plain floats (seed §4.15).

    k = R(q)ᵀ·[0 0 1]ᵀ, the down direction in the body frame; then g = −[(W − B)·k; (W·rg − B·rb) × k].
    """
    k0, k1, k2 = k
    u, v, w, p, q, r = nu
    return _nu_dot(model.consts, k0, k1, k2, u, v, w, p, q, r, tau, B)


def _nu_dot(
    c: HotConstants,
    k0: float,
    k1: float,
    k2: float,
    u: float,
    v: float,
    w: float,
    p: float,
    q: float,
    r: float,
    tau: Sequence[float],
    B: float,
) -> list[float]:
    """`nu_dot` on unpacked arguments (the per-stage call of `rk4_step`: no tuples built and unpacked again)."""
    m, (xg, yg, zg), Ib, a, dl, dq, W, (wx, wy, wz), (bx, by, bz), Mi = c  # HotConstants, in field order
    # Newton–Euler rigid body, Fossen 2011 eq. 3.49–3.50: m(ω×v + ω×(ω×rg)), ω×(Iω) + m·rg×(ω×v)
    c0, c1, c2 = q * w - r * v, r * u - p * w, p * v - q * u
    d0, d1, d2 = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg
    h0 = Ib[0] * p + Ib[1] * q + Ib[2] * r
    h1 = Ib[3] * p + Ib[4] * q + Ib[5] * r
    h2 = Ib[6] * p + Ib[7] * q + Ib[8] * r
    # added mass, Fossen 2011 eq. 6.43 times ν: ω×(A11ν1), ν1×(A11ν1) + ω×(A22ν2)
    au, av, aw, ap, aq, ar = a[0] * u, a[1] * v, a[2] * w, a[3] * p, a[4] * q, a[5] * r
    # restoring moment arm r = W·rg − B·rb
    rx, ry, rz = wx - B * bx, wy - B * by, wz - B * bz
    wb = W - B
    s0 = m * (c0 + q * d2 - r * d1) + q * aw - r * av
    s1 = m * (c1 + r * d0 - p * d2) + r * au - p * aw
    s2 = m * (c2 + p * d1 - q * d0) + p * av - q * au
    s3 = q * h2 - r * h1 + m * (yg * c2 - zg * c1) + v * aw - w * av + q * ar - r * aq
    s4 = r * h0 - p * h2 + m * (zg * c0 - xg * c2) + w * au - u * aw + r * ap - p * ar
    s5 = p * h1 - q * h0 + m * (xg * c1 - yg * c0) + u * av - v * au + p * aq - q * ap
    # rhs = τ − C(ν)ν − D(ν)ν − g(q)
    e0 = tau[0] - s0 - (dl[0] + dq[0] * abs(u)) * u + wb * k0
    e1 = tau[1] - s1 - (dl[1] + dq[1] * abs(v)) * v + wb * k1
    e2 = tau[2] - s2 - (dl[2] + dq[2] * abs(w)) * w + wb * k2
    e3 = tau[3] - s3 - (dl[3] + dq[3] * abs(p)) * p + (ry * k2 - rz * k1)
    e4 = tau[4] - s4 - (dl[4] + dq[4] * abs(q)) * q + (rz * k0 - rx * k2)
    e5 = tau[5] - s5 - (dl[5] + dq[5] * abs(r)) * r + (rx * k1 - ry * k0)
    # M⁻¹·e written out (the same sums, left to right, as a loop over the rows: bit-identical, without the indexing)
    (a00, a01, a02, a03, a04, a05, a10, a11, a12, a13, a14, a15, a20, a21, a22, a23, a24, a25,
     a30, a31, a32, a33, a34, a35, a40, a41, a42, a43, a44, a45, a50, a51, a52, a53, a54, a55) = Mi  # fmt: skip
    return [
        a00 * e0 + a01 * e1 + a02 * e2 + a03 * e3 + a04 * e4 + a05 * e5,
        a10 * e0 + a11 * e1 + a12 * e2 + a13 * e3 + a14 * e4 + a15 * e5,
        a20 * e0 + a21 * e1 + a22 * e2 + a23 * e3 + a24 * e4 + a25 * e5,
        a30 * e0 + a31 * e1 + a32 * e2 + a33 * e3 + a34 * e4 + a35 * e5,
        a40 * e0 + a41 * e1 + a42 * e2 + a43 * e3 + a44 * e4 + a45 * e5,
        a50 * e0 + a51 * e1 + a52 * e2 + a53 * e3 + a54 * e4 + a55 * e5,
    ]


def _buoyancy_value(model: VehicleModel, buoyancy: Buoyancy, z: float) -> float:
    if buoyancy is None:
        return model.B
    if callable(buoyancy):
        return float(buoyancy(z))
    return float(buoyancy)


def state_derivative(
    model: VehicleModel,
    xs: Sequence[float],
    tau: Sequence[float],
    buoyancy: Buoyancy = None,
    current: Sequence[float] | None = None,
) -> list[float]:
    """ẋ as 13 plain floats from a state `xs` (13 floats) and τ (6 floats, N and N·m)."""
    return _derivative(model.consts, xs, tau, _buoyancy_value(model, buoyancy, xs[2]), current)


def _derivative(
    c: HotConstants, xs: Sequence[float], tau: Sequence[float], B: float, current: Sequence[float] | None
) -> list[float]:
    """`state_derivative` with the buoyant force B (N) already evaluated."""
    _, _, _, qw, qx, qy, qz, u, v, w, p, q, r = xs
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz, wx, wy, wz = qx * qy, qx * qz, qy * qz, qw * qx, qw * qy, qw * qz
    R00, R01, R02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    R10, R11, R12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    R20, R21, R22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    if current is None:
        acc = _nu_dot(c, R20, R21, R22, u, v, w, p, q, r, tau, B)
    else:
        n0, n1, n2 = current
        cu = R00 * n0 + R10 * n1 + R20 * n2  # ν_c1 = R(q)ᵀ·v_c
        cv = R01 * n0 + R11 * n1 + R21 * n2
        cw = R02 * n0 + R12 * n1 + R22 * n2
        acc = _nu_dot(c, R20, R21, R22, u - cu, v - cv, w - cw, p, q, r, tau, B)
        acc[0] += cv * r - cw * q  # −ω × ν_c1
        acc[1] += cw * p - cu * r
        acc[2] += cu * q - cv * p
    return [
        R00 * u + R01 * v + R02 * w,
        R10 * u + R11 * v + R12 * w,
        R20 * u + R21 * v + R22 * w,
        0.5 * (-qx * p - qy * q - qz * r),
        0.5 * (qw * p - qz * q + qy * r),
        0.5 * (qz * p + qw * q - qx * r),
        0.5 * (-qy * p + qx * q + qw * r),
        *acc,
    ]


def f(
    model: VehicleModel,
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    tau_ext: Sequence[float] | np.ndarray | None = None,
    buoyancy: Buoyancy = None,
    current_ned: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """ẋ = f(x, u) of the 13-state quaternion model (seed §4.15, eq. 4.14); returns a new (13,) array.

    x (13,) NED state with a scalar-first quaternion; u (n,) thrusts in N; tau_ext (6,) body-frame generalized
    force (N, N·m) added to T·u; buoyancy: the buoyant force in N replacing ρ·g·V, or a function of depth z (m)
    returning it; current_ned (3,) constant ocean current in NED (m/s).
    """
    xs = _vector(x, N_STATES, 'x')
    tau = generalized_force(model, u, tau_ext)
    cur = None if current_ned is None else _vector(current_ned, 3, 'current_ned')
    return np.array(state_derivative(model, xs, tau, buoyancy, cur))


def _renormalized(xs: list[float]) -> list[float]:
    n = math.sqrt(xs[3] * xs[3] + xs[4] * xs[4] + xs[5] * xs[5] + xs[6] * xs[6])
    if not n > 1e-12 or not math.isfinite(n):
        raise ModelError(f'x: degenerate quaternion {xs[QUATERNION]}')
    xs[QUATERNION] = [xs[3] / n, xs[4] / n, xs[5] / n, xs[6] / n]
    return xs


def rk4_step(
    model: VehicleModel,
    x: Sequence[float] | np.ndarray,
    u: Sequence[float] | np.ndarray,
    dt: float,
    tau_ext: Sequence[float] | np.ndarray | None = None,
    buoyancy: Buoyancy = None,
    current_ned: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """One classical RK4 step of length dt (s) with u, τ_ext and the current held constant; the quaternion is
    renormalised afterwards (seed §4.6). Returns a new (13,) array."""
    xs = _vector(x, N_STATES, 'x')
    tau = generalized_force(model, u, tau_ext)
    cur = None if current_ned is None else _vector(current_ned, 3, 'current_ned')
    return np.array(rk4_floats(model, xs, tau, dt, buoyancy, cur))


def rk4_floats(
    model: VehicleModel,
    xs: list[float],
    tau: list[float],
    dt: float,
    buoyancy: Buoyancy = None,
    current: list[float] | None = None,
) -> list[float]:
    """`rk4_step` on plain floats for a caller that checked its inputs (the simulation plant, every tick): xs the
    13 state values, tau = T·u + τ_ext (6 values, N and N·m, `generalized_force`), current the NED current (3
    values, m/s) or None. Returns the 13 new values, quaternion renormalised; the same arithmetic as `rk4_step`."""
    return _renormalized(_rk4(model, xs, tau, float(dt), buoyancy, current))


def _rk4(
    model: VehicleModel, xs: list[float], tau: list[float], h: float, buoyancy: Buoyancy, cur: list[float] | None
) -> list[float]:
    """The four stages of `rk4_step` on plain floats (before the renormalisation)."""
    c = model.consts
    # a depth-dependent buoyancy is evaluated at each stage's depth; a constant one once
    of_depth = buoyancy if callable(buoyancy) else None
    fixed = 0.0 if of_depth is not None else _buoyancy_value(model, buoyancy, 0.0)
    h2 = 0.5 * h
    B = fixed if of_depth is None else float(of_depth(xs[2]))
    k1 = _derivative(c, xs, tau, B, cur)
    x2 = [a + h2 * b for a, b in zip(xs, k1, strict=True)]
    B = fixed if of_depth is None else float(of_depth(x2[2]))
    k2 = _derivative(c, x2, tau, B, cur)
    x3 = [a + h2 * b for a, b in zip(xs, k2, strict=True)]
    B = fixed if of_depth is None else float(of_depth(x3[2]))
    k3 = _derivative(c, x3, tau, B, cur)
    x4 = [a + h * b for a, b in zip(xs, k3, strict=True)]
    B = fixed if of_depth is None else float(of_depth(x4[2]))
    k4 = _derivative(c, x4, tau, B, cur)
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(xs, k1, k2, k3, k4, strict=True)]
