"""The candidate numba kernel of `bench_numba.py` (a measurement baseline, not part of the project): the simulation
plant's RK4 step, `proc_control.model.dynamics.rk4_floats` with the bounded buoyancy and a current, written for numba
in the same operation order. Module-level functions, so that numba's on-disk cache (cache=True) can be reused."""

import math

import numba
import numpy as np


@numba.njit(cache=True)
def nu_dot(c, k0, k1, k2, u, v, w, p, q, r, tau, B):
    m, xg, yg, zg = c[0], c[1], c[2], c[3]
    Ib, a, dl, dq, Mi = c[4:13], c[13:19], c[19:25], c[25:31], c[38:74]
    W, wx, wy, wz, bx, by, bz = c[31], c[32], c[33], c[34], c[35], c[36], c[37]
    c0, c1, c2 = q * w - r * v, r * u - p * w, p * v - q * u
    d0, d1, d2 = q * zg - r * yg, r * xg - p * zg, p * yg - q * xg
    h0 = Ib[0] * p + Ib[1] * q + Ib[2] * r
    h1 = Ib[3] * p + Ib[4] * q + Ib[5] * r
    h2 = Ib[6] * p + Ib[7] * q + Ib[8] * r
    au, av, aw, ap, aq, ar = a[0] * u, a[1] * v, a[2] * w, a[3] * p, a[4] * q, a[5] * r
    rx, ry, rz = wx - B * bx, wy - B * by, wz - B * bz
    wb = W - B
    s0 = m * (c0 + q * d2 - r * d1) + q * aw - r * av
    s1 = m * (c1 + r * d0 - p * d2) + r * au - p * aw
    s2 = m * (c2 + p * d1 - q * d0) + p * av - q * au
    s3 = q * h2 - r * h1 + m * (yg * c2 - zg * c1) + v * aw - w * av + q * ar - r * aq
    s4 = r * h0 - p * h2 + m * (zg * c0 - xg * c2) + w * au - u * aw + r * ap - p * ar
    s5 = p * h1 - q * h0 + m * (xg * c1 - yg * c0) + u * av - v * au + p * aq - q * ap
    e = np.empty(6)
    e[0] = tau[0] - s0 - (dl[0] + dq[0] * abs(u)) * u + wb * k0
    e[1] = tau[1] - s1 - (dl[1] + dq[1] * abs(v)) * v + wb * k1
    e[2] = tau[2] - s2 - (dl[2] + dq[2] * abs(w)) * w + wb * k2
    e[3] = tau[3] - s3 - (dl[3] + dq[3] * abs(p)) * p + (ry * k2 - rz * k1)
    e[4] = tau[4] - s4 - (dl[4] + dq[4] * abs(q)) * q + (rz * k0 - rx * k2)
    e[5] = tau[5] - s5 - (dl[5] + dq[5] * abs(r)) * r + (rx * k1 - ry * k0)
    out = np.empty(6)
    for i in range(6):
        j = 6 * i
        out[i] = Mi[j] * e[0] + Mi[j + 1] * e[1] + Mi[j + 2] * e[2] + Mi[j + 3] * e[3] + Mi[j + 4] * e[4]
        out[i] += Mi[j + 5] * e[5]
    return out


@numba.njit(cache=True)
def derivative(c, xs, tau, B, cur):
    qw, qx, qy, qz = xs[3], xs[4], xs[5], xs[6]
    u, v, w, p, q, r = xs[7], xs[8], xs[9], xs[10], xs[11], xs[12]
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz, wx, wy, wz = qx * qy, qx * qz, qy * qz, qw * qx, qw * qy, qw * qz
    R00, R01, R02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
    R10, R11, R12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
    R20, R21, R22 = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)
    n0, n1, n2 = cur[0], cur[1], cur[2]
    cu = R00 * n0 + R10 * n1 + R20 * n2
    cv = R01 * n0 + R11 * n1 + R21 * n2
    cw = R02 * n0 + R12 * n1 + R22 * n2
    acc = nu_dot(c, R20, R21, R22, u - cu, v - cv, w - cw, p, q, r, tau, B)
    out = np.empty(13)
    out[0] = R00 * u + R01 * v + R02 * w
    out[1] = R10 * u + R11 * v + R12 * w
    out[2] = R20 * u + R21 * v + R22 * w
    out[3] = 0.5 * (-qx * p - qy * q - qz * r)
    out[4] = 0.5 * (qw * p - qz * q + qy * r)
    out[5] = 0.5 * (qz * p + qw * q - qx * r)
    out[6] = 0.5 * (-qy * p + qx * q + qw * r)
    out[7] = acc[0] + (cv * r - cw * q)
    out[8] = acc[1] + (cw * p - cu * r)
    out[9] = acc[2] + (cu * q - cv * p)
    out[10], out[11], out[12] = acc[3], acc[4], acc[5]
    return out


@numba.njit(cache=True)
def buoyancy(z, hull):
    rho_g, volume, height = hull[0], hull[1], hull[2]
    return rho_g * (0.5 * volume * math.erf(4.0 / height * (z - 0.5 * height)) + 0.5 * volume)


@numba.njit(cache=True)
def rk4(c, xs, tau, h, hull, cur):
    h2 = 0.5 * h
    k1 = derivative(c, xs, tau, buoyancy(xs[2], hull), cur)
    x2 = xs + h2 * k1
    k2 = derivative(c, x2, tau, buoyancy(x2[2], hull), cur)
    x3 = xs + h2 * k2
    k3 = derivative(c, x3, tau, buoyancy(x3[2], hull), cur)
    x4 = xs + h * k3
    k4 = derivative(c, x4, tau, buoyancy(x4[2], hull), cur)
    out = xs + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
    n = math.sqrt(out[3] * out[3] + out[4] * out[4] + out[5] * out[5] + out[6] * out[6])
    out[3:7] = out[3:7] / n
    return out
