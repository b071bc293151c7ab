"""Nonlinear MPC reference for benchmarks/bench_mpc.py: CasADi + IPOPT, multiple shooting (optional 'bench' extra).

Same problem as `proc_control.mpc.MpcController`, without its linearisation:
- model: the project's own equations (`proc_control.model.dynamics.state_derivative`, evaluated on CasADi symbols),
  one RK4 step per sample Ts with the quaternion renormalised, as `rk4_step`;
- cost: SONIA's form, squared weights: Σ_{k=1..p} ov²·(y_k − r_k)² on the 13 outputs, the reference quaternion
  taken in the hemisphere of the current attitude (q ≡ −q), + Σ_{i=0..p−1} mv²·(u_b(i) − u_ss)² + mvr²·Δu², with the
  same steady thrust u_ss (minimum-norm thrust that holds the last reference row) and the same slack penalty;
- constraints: thrust bounds, soft velocity limits with one slack per axis, move blocking b(i) = min(i, m − 1).
Warm-started from the previous solution shifted by one stage. Never imported by the package or the tests.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from proc_control.model import VehicleModel, f
from proc_control.model.dynamics import state_derivative
from proc_control.mpc import MpcController

NX = 13


def _dynamics(model: VehicleModel) -> ca.Function:
    x = ca.SX.sym('x', NX)
    u = ca.SX.sym('u', model.n_thrusters)
    tau = ca.mtimes(ca.DM(np.asarray(model.T)), u)
    xdot = state_derivative(model, [x[i] for i in range(NX)], [tau[i] for i in range(6)], None, None)
    return ca.Function('f', [x, u], [ca.vertcat(*xdot)])


def _rk4(fc: ca.Function, n_u: int, ts: float) -> ca.Function:
    x = ca.SX.sym('x', NX)
    u = ca.SX.sym('u', n_u)
    k1 = fc(x, u)
    k2 = fc(x + 0.5 * ts * k1, u)
    k3 = fc(x + 0.5 * ts * k2, u)
    k4 = fc(x + ts * k3, u)
    xn = x + ts / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = xn[3:7] / ca.norm_2(xn[3:7])
    return ca.Function('F', [x, u], [ca.vertcat(xn[:3], q, xn[7:])])


class NonlinearMpc:
    """Full NMPC with the LTV controller's configuration (`ltv` gives gains, bounds, slack weights)."""

    def __init__(self, cfg, model: VehicleModel, ltv: MpcController, max_iter: int = 200) -> None:
        self.model = model
        self.p, self.m, self.ts = ltv.p, ltv.m, ltv.ts
        self.n_u = n_u = model.n_thrusters
        self.tmin, self.tmax = ltv.tmin, ltv.tmax
        self.failures = 0
        gains = ltv.gains
        ov2, mv2, mvr2 = (np.asarray(gains.ov) ** 2, np.asarray(gains.mv) ** 2, np.asarray(gains.mvr) ** 2)
        block_of = np.minimum(np.arange(self.p), self.m - 1)
        self._T_pinv = np.linalg.pinv(model.T)
        F = _rk4(_dynamics(model), n_u, self.ts)

        X = ca.SX.sym('X', NX, self.p)
        U = ca.SX.sym('U', n_u, self.m)
        s = ca.SX.sym('s', 6)
        x0 = ca.SX.sym('x0', NX)
        R = ca.SX.sym('R', NX, self.p)
        u_prev = ca.SX.sym('u_prev', n_u)
        u_ss = ca.SX.sym('u_ss', n_u)
        v_max = ltv.v_max

        J = 0
        g, lbg, ubg = [], [], []
        x_k = x0
        for k in range(self.p):
            u_k = U[:, int(block_of[k])]
            g.append(X[:, k] - F(x_k, u_k))
            lbg += [0.0] * NX
            ubg += [0.0] * NX
            x_k = X[:, k]
            e = x_k - R[:, k]
            J += ca.dot(ca.DM(ov2), e * e)
            du = u_k - u_ss
            J += ca.dot(ca.DM(mv2), du * du)
            nu = x_k[7:]
            g.append(nu - s)
            lbg += [-ca.inf] * 6
            ubg += list(v_max)
            g.append(nu + s)
            lbg += list(-v_max)
            ubg += [ca.inf] * 6
        for j in range(self.m):
            d = U[:, j] - (u_prev if j == 0 else U[:, j - 1])
            J += ca.dot(ca.DM(mvr2), d * d)
        J += ltv.slack_linear * ca.sum1(s) + ltv.slack_quadratic * ca.dot(s, s)

        w = ca.vertcat(ca.vec(X), ca.vec(U), s)
        par = ca.vertcat(x0, ca.vec(R), u_prev, u_ss)
        self._solver = ca.nlpsol(
            'nmpc',
            'ipopt',
            {'x': w, 'p': par, 'f': J, 'g': ca.vertcat(*g)},
            {
                'ipopt.print_level': 0,
                'print_time': False,
                'ipopt.sb': 'yes',
                'ipopt.tol': 1e-6,
                'ipopt.max_iter': max_iter,
            },
        )
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        n_x = NX * self.p
        self._lbw = np.concatenate([np.full(n_x, -np.inf), np.full(n_u * self.m, self.tmin), np.zeros(6)])
        self._ubw = np.concatenate([np.full(n_x, np.inf), np.full(n_u * self.m, self.tmax), np.full(6, np.inf)])
        self._w = None
        self._u_prev = np.zeros(n_u)

    def step(self, x: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Thrust (n,) for the state x (13,) and the reference rows (p, 13)."""
        ref = np.array(reference, dtype=float)
        q = x[3:7]
        ref[:, 3:7] *= np.where(ref[:, 3:7] @ q < 0.0, -1.0, 1.0)[:, None]  # same hemisphere as the state
        acc = f(self.model, ref[-1], np.zeros(self.n_u))[7:]
        u_ss = np.clip(self._T_pinv @ (-(self.model.M @ acc)), self.tmin, self.tmax)
        n_x = NX * self.p
        if self._w is None:
            X0 = np.tile(x, self.p)
            U0 = np.tile(self._u_prev, self.m)
            w0 = np.concatenate([X0, U0, np.zeros(6)])
        else:
            Xp = self._w[:n_x].reshape(self.p, NX)
            Up = self._w[n_x : n_x + self.n_u * self.m].reshape(self.m, self.n_u)
            X0 = np.vstack([Xp[1:], Xp[-1:]]).ravel()
            U0 = np.vstack([Up[1:], Up[-1:]]).ravel() if self.m > 1 else Up.ravel()
            w0 = np.concatenate([X0, U0, self._w[-6:]])
        par = np.concatenate([x, ref.ravel(), self._u_prev, u_ss])  # vec(R) is column-major: stage rows
        sol = self._solver(x0=w0, p=par, lbx=self._lbw, ubx=self._ubw, lbg=self._lbg, ubg=self._ubg)
        if not self._solver.stats()['success']:
            self.failures += 1
        w = np.array(sol['x']).ravel()
        self._w = w
        thrust = np.clip(w[n_x : n_x + self.n_u], self.tmin, self.tmax)
        self._u_prev = thrust
        return thrust
