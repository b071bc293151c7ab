"""Linear time-varying MPC on OSQP for the 8-thruster AUV (seed §7, SONIA's weights and limits).

Each `step(x, reference)`:

1. **Disturbance estimate (offset-free tracking).** A constant body-frame generalized force d̂ (6,) (N, N·m) is
   estimated from the one-step prediction error of the nonlinear model: the previous state and command are integrated
   over Ts with RK4 (with d̂), and the velocity error updates d̂ ← d̂ + L·M·(ν_measured − ν_predicted)/Ts with
   L = 1 − exp(−Ts/τ) (τ = 1 s by default). For a constant disturbance this converges geometrically (rate 1 − L)
   to the force that makes the model reproduce the vehicle; it does not wind up under saturation (it observes
   forces, it does not integrate position errors). At steady state the model with d̂ is exact, and the thrust target
   of the mv weights is the thrust that holds the reference against d̂ and the restoring forces, so a constant
   buoyancy error, current or drift leaves no offset. The estimate assumes each returned command was applied for
   Ts: call `reset()` when the loop was interrupted (mode change, kill switch). The estimate is protected from bad
   measurements (issue 19): a step whose innovation force M·Δν/Ts exceeds ``limits.innovation_gate`` times the
   estimate's bound on any axis is not used (counted in ``gated``; the plan then starts from the predicted
   velocity, see `_screen_velocity`) and the estimate stays frozen for
   ``limits.fault_hold`` s (a spoofed value held constant after its jump would otherwise look consistent); while the
   caller says a sensor is faulty
   (``step(..., freeze_disturbance=True)``) it is frozen; after the fault the prediction restarts from the next
   state, and an estimate left at its bound is reset to zero. When the gate trips, the updates of the last
   fault_hold s are suspect too (a spoofed rate under the gate fed them): the estimate goes back to its value of
   fault_hold s before, and a jump that value explains is taken as the vehicle's real reaction, not screened.
2. **Linearisation** about the current estimate x0 and the last command u_prev (the model's analytic Jacobians),
   reduced to 12 error states [δp, φ, ν] with the attitude as a rotation vector about q0 (see `attitude`), then
   discretised exactly with a zero-order hold (`discretize.zoh`).
3. **Cost** in MATLAB MPC form (weights are squared, outputs at stages 1..p, inputs at 0..p−1):
   Σ ov²·(y − r)² + Σ mv²·(u − u_ss)² + Σ mvr²·Δu² + slack penalty. The quaternion weights ov[3:7] are mapped to a
   3 × 3 attitude weight with the same second-order meaning (`attitude.attitude_weights`); the attitude error is the
   shortest rotation to the reference (no unwinding, q ≡ −q). u_ss is the minimum-norm thrust that holds the last
   reference row (its velocity included) against the restoring forces and d̂; with no restoring force and no
   disturbance it is zero, as MATLAB's default target.
4. **Constraints**: thrust bounds [tmin, tmax] (hard), |u, v, w| ≤ max_linear_velocity and |p, q, r| ≤
   max_angular_velocity (soft, one slack per axis shared over the horizon, so the QP is always feasible); at
   stage 1 the bound is never tighter than the free response (what one step of thrust cannot change), and at
   every stage never below 1.1 × the reference's own velocity (a reference planned at the limit keeps room for the
   feedback to recover a lag).
5. **Solve** one QP with OSQP, condensed over the predicted states (`qp`: 8·m + 6 variables, a sparse matrix
   with a pattern fixed at set-up), set up once; each step updates q, l, u and the values of P and A in place,
   warm-started from the previous solution shifted by one stage (primal and dual, `_warm_start_shifted`).

Failure handling: if the data are not finite or OSQP does not return a usable solution (infeasible, iteration or
time limit, non-finite), the previous plan shifted by one stage is applied; after `cfg.mpc.max_failures`
consecutive failures the command is zero thrust. The returned thrust is always finite and within [tmin, tmax].

`MpcResult.status` (for sonia_common/MpcInfo.mpc_status, int8) is an `MpcStatus`:
    1 solved, 2 solved inaccurately (used), -1 iteration limit, -2 time limit, -3 infeasible, -4 non-finite data
    or solution, -5 other solver error (each of these reuses the shifted plan), -10 zero thrust after
    max_failures consecutive failures. `ok` is True for 1 and 2.

The controller's model is the constant-volume model (buoyancy ρ·g·V, no surface effect).
"""

from __future__ import annotations

import enum
import math
import operator
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import osqp

from proc_control.model import ModelError, VehicleModel, generalized_force
from proc_control.model.dynamics import rk4_floats
from proc_control.model.jacobians import ErrorStateJacobian
from proc_control.model.quaternion import canonical_batch, quat_from_rotvec_batch, quat_mul_batch, vector_norm
from proc_control.model.state import N_STATES, POSITION, QUATERNION, VELOCITY
from proc_control.mpc.attitude import attitude_weights, shortest_rotations
from proc_control.mpc.discretize import expm_taylor, expm_workspace
from proc_control.mpc.qp import E_ATTITUDE, E_POSITION, E_VELOCITY, NS, NX, SLACK_UNIT, QpLayout


class MpcError(ValueError):
    """Invalid controller input: wrong shape of the state, reference or gains, or an invalid configuration."""


class MpcStatus(enum.IntEnum):
    """Controller status, the value of sonia_common/MpcInfo.mpc_status."""

    SOLVED = 1
    SOLVED_INACCURATE = 2
    MAX_ITERATIONS = -1
    TIME_LIMIT = -2
    INFEASIBLE = -3
    NON_FINITE = -4
    SOLVER_ERROR = -5
    ZERO_THRUST = -10


_OSQP_STATUS = {
    osqp.SolverStatus.OSQP_SOLVED: MpcStatus.SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE: MpcStatus.SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED: MpcStatus.MAX_ITERATIONS,
    osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED: MpcStatus.TIME_LIMIT,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE: MpcStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_PRIMAL_INFEASIBLE_INACCURATE: MpcStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE: MpcStatus.INFEASIBLE,
    osqp.SolverStatus.OSQP_DUAL_INFEASIBLE_INACCURATE: MpcStatus.INFEASIBLE,
}

# Measured on simulation1 (benchmarks/bench_mpc.py): eps 1e-4 keeps the command within a few 0.01 N of the
# optimum; the warm start brings the median to ~5–10 iterations; max_iter bounds the cold first steps.
# osqp 1.x recomputes its Ruiz scaling at every matrix update: 2 passes instead of 10 save ~20 µs a step for the same
# iterations. rho adapts every 20 iterations (osqp's default 50 left the slow solves at their rho, often its
# minimum 1e-6 after steps with no bound active); termination is checked every 5 (bench_mpc --osqp, report of
# issue 17: OSQP p99 175 → 45 iterations with the shifted warm start, tracking within 0.2 %).
DEFAULT_SOLVER_SETTINGS: Mapping[str, Any] = {
    'verbose': False,
    'warm_starting': True,
    'polishing': False,
    'eps_abs': 1e-4,
    'eps_rel': 1e-4,
    'max_iter': 4000,
    'check_termination': 5,
    'adaptive_rho': True,
    'adaptive_rho_interval': 20,
    'scaling': 2,
}


def _shift_indices(lay: QpLayout) -> tuple[np.ndarray, np.ndarray]:
    """(x (n,), y (n_rows,)) index maps of a plan shifted by one stage: move block j takes block min(j + 1, m − 1)
    (the move of stage j + 1, move blocking), velocity rows of stage k ≥ 2 those of stage min(k + 1, p), slack
    variables and rows unchanged. Stage 1 keeps its own rows: its bound is the free response's (never tighter,
    `_solve`), not the limit the later stages share: stage 2's duals there cost OSQP 47 000 iterations in the 200
    steps of tests/test_mpc.py's 2 m, 90° set-point step, against 39 000 with its own (26 000 unshifted)."""
    blocks = np.minimum(np.arange(lay.m) + 1, lay.m - 1)
    moves = (blocks[:, None] * lay.n_u + np.arange(lay.n_u)).ravel()
    x = np.concatenate((moves, np.arange(lay.n_U, lay.n)))
    stages = np.minimum(np.arange(lay.p) + 1, lay.p - 1)
    stages[0] = 0
    vel = (lay.r_vel + stages[:, None] * 2 * NS + np.arange(2 * NS)).ravel()
    return x, np.concatenate((moves, np.arange(lay.r_slack, lay.r_vel), vel))


OSQP_INFTY = 1e30  # OSQP's infinity: bounds beyond it are none (its wrapper clips ±inf to it)

OsqpUpdateSolve = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[int, int, np.ndarray]]


def _osqp_update_solve(solver: osqp.OSQP) -> OsqpUpdateSolve:
    """update(q, l, u, Px, Ax) then solve on a set-up OSQP object -> (status value, iterations, x).

    Calls the compiled solver below osqp's Python wrapper when it has one (osqp 1.x keeps it as `OSQP._solver`): per
    step the wrapper spends ~15 µs clipping l and u to ±OSQP_INFTY, looking constants up, caching data for
    derivatives and building a results namespace; the controller's bounds already lie within ±OSQP_INFTY and it
    takes no derivatives. Falls back to the wrapper's update/solve otherwise (the same solver calls)."""
    ext = getattr(solver, '_solver', None)
    if ext is not None and not all(hasattr(ext, a) for a in ('update_data_vec', 'update_data_mat', 'solve', 'info')):
        ext = None

    def update_solve(
        q: np.ndarray,
        l: np.ndarray,  # noqa: E741
        u: np.ndarray,
        Px: np.ndarray,
        Ax: np.ndarray,
    ) -> tuple[int, int, np.ndarray]:
        if ext is None:
            solver.update(q=q, l=l, u=u, Px=Px, Ax=Ax)
            res = solver.solve(raise_error=False)
            return int(res.info.status_val), int(res.info.iter), res.x
        ext.update_data_vec(q=q, l=l, u=u)
        ext.update_data_mat(P_x=Px, P_i=None, A_x=Ax, A_i=None)
        ext.solve()
        info = ext.info
        return int(info.status_val), int(info.iter), ext.solution.x

    return update_solve


@dataclass(frozen=True)
class MpcResult:
    """One control step. thrust (n,) N, always finite and within [tmin, tmax]; status an `MpcStatus`; ok True when
    this step's QP was solved; failures the count of consecutive failed steps; solve_time_s the wall time of the
    whole step (estimate update, linearisation, update and solve); iterations OSQP's count (0 when not solved);
    `predicted` (p, 13) the predicted states of the solved plan (unit quaternions), None when the plan was not
    solved (computed on first access from `plan`, as `plan_errors`: the control loop does not pay for them)."""

    thrust: np.ndarray
    status: int
    ok: bool
    failures: int
    solve_time_s: float
    iterations: int
    plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(default=None, repr=False, compare=False)
    """(x0 (13,), Y (p, 12, n_U + 1), z): the linearisation state, the predictions [G_k | ξ_k] (δx_k = G_k·U + ξ_k)
    and the QP's solution (its first n_U entries are U), or None."""

    @cached_property
    def plan_errors(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(x0 (13,), δx (p, 12)): the linearisation state and the plan's predicted error states, or None."""
        if self.plan is None:
            return None
        x0, Y, z = self.plan
        n_U = Y.shape[2] - 1
        return x0, Y[:, :, :n_U] @ z[:n_U] + Y[:, :, n_U]

    @cached_property
    def predicted(self) -> np.ndarray | None:
        if self.plan_errors is None:
            return None
        x0, dx = self.plan_errors
        p = dx.shape[0]
        out = np.empty((p, N_STATES))
        out[:, POSITION] = x0[POSITION] + dx[:, E_POSITION]
        out[:, QUATERNION] = canonical_batch(quat_mul_batch(x0[QUATERNION], quat_from_rotvec_batch(dx[:, E_ATTITUDE])))
        out[:, VELOCITY] = x0[VELOCITY] + dx[:, E_VELOCITY]
        return out


@dataclass(frozen=True)
class _Weights:
    """Squared weights, as the cost uses them."""

    pos: np.ndarray  # 3
    quat: np.ndarray  # 4 (not squared: attitude_weights squares them)
    vel: np.ndarray  # 6
    mv: np.ndarray  # n
    mvr: np.ndarray  # n


def _weights(gains: Any, n_u: int) -> _Weights:
    arrays = {}
    for name, n in (('ov', N_STATES), ('mv', n_u), ('mvr', n_u)):
        a = np.asarray(getattr(gains, name, None), dtype=float)
        if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise MpcError(f'gains.{name}: expected {n} finite non-negative weights, got {np.asarray(a).tolist()}')
        arrays[name] = a
    ov = arrays['ov']
    return _Weights(ov[POSITION] ** 2, ov[QUATERNION].copy(), ov[VELOCITY] ** 2, arrays['mv'] ** 2, arrays['mvr'] ** 2)


@dataclass(frozen=True)
class _StepViews:
    """Views into the controller's per-step buffers, made once (each slice of a numpy array costs a call per step)."""

    aug_A: np.ndarray  # the linearisation's A and c in [[A, B, c], [0, 0, 0]]
    aug_c: np.ndarray
    aug_ts: np.ndarray  # ts·aug (a buffer)
    H0: np.ndarray  # m = 1: the first stage's top rows of E, the pairs (E^(k−1), E^k) and their [G_k | ξ_k]
    H_steps: list[tuple[np.ndarray, np.ndarray]] | None
    Y: np.ndarray  # (empty when m > 1)
    xi_velocity: np.ndarray  # ξ_k's velocity rows (p, 6) (empty when m > 1)
    target_position: np.ndarray  # the stage targets' blocks (p, 3), (p, 3), (p, 6)
    target_attitude: np.ndarray
    target_velocity: np.ndarray
    Z_rows: np.ndarray  # Z as (p·12, n_U + 1) and flat
    Z_flat: np.ndarray
    P_moves: np.ndarray  # P's and q's blocks of the moves, q's of the first move
    q_moves: np.ndarray
    q_first: np.ndarray

    @classmethod
    def of(cls, mpc: MpcController) -> _StepViews:
        lay, H = mpc.layout, mpc._H
        target = mpc._target[:, :, -1]
        Y = np.empty(0) if H is None else H[:, :, NX:]
        return cls(
            mpc._aug[:NX, :NX],
            mpc._aug[:NX, -1],
            np.empty_like(mpc._aug),
            np.empty(0) if H is None else H[0],
            None if H is None else [(H[k - 1], H[k]) for k in range(1, mpc.p)],
            Y,
            np.empty(0) if H is None else Y[:, E_VELOCITY, lay.n_U],
            target[:, E_POSITION],
            target[:, E_ATTITUDE],
            target[:, E_VELOCITY],
            mpc._Z.reshape(mpc.p * NX, lay.n_U + 1),
            mpc._Z.reshape(-1),
            mpc._P[lay.U, lay.U],
            mpc._q[lay.U],
            mpc._q[: mpc.n_u],
        )


STAGE1_MARGIN = 1e-3  # m/s, rad/s: stage 1 keeps this room above its free response (module docstring, item 4)
REFERENCE_HEADROOM = 0.1  # a stage's bound is never below (1 + this)·|its reference velocity| (docstring, item 4)


class MpcController:
    """The LTV MPC of the module docstring. `cfg` is a `VehicleConfig` (uses cfg.mpc), `model` the controller's
    `VehicleModel`. Optional: `gains` (a Gains, default cfg.mpc.gains['default']); `disturbance_time_constant` τ (s)
    of the disturbance estimate, L = 1 − exp(−Ts/τ) (None disables it); `slack_weights` (linear, quadratic) penalty
    per unit of velocity-limit violation; `solver_settings` overriding OSQP's (`DEFAULT_SOLVER_SETTINGS`; the
    default time limit is half the sample time)."""

    def __init__(
        self,
        cfg: Any,
        model: VehicleModel,
        gains: Any = None,
        disturbance_time_constant: float | None = 1.0,
        slack_weights: tuple[float, float] = (1e5, 1e7),
        solver_settings: Mapping[str, Any] | None = None,
    ) -> None:
        mpc = cfg.mpc
        self.model = model
        self.p, self.m, self.ts = int(mpc.p), int(mpc.m), float(mpc.ts)
        self.tmin, self.tmax = float(mpc.tmin), float(mpc.tmax)
        self.max_failures = int(mpc.max_failures)
        n_u = model.n_thrusters
        if self.p < 1 or not 1 <= self.m <= self.p:
            raise MpcError(f'mpc: need p ≥ 1 and 1 ≤ m ≤ p, got p={self.p}, m={self.m}')
        if not self.ts > 0 or not self.tmin < self.tmax:
            raise MpcError(f'mpc: need ts > 0 and tmin < tmax, got ts={self.ts}, tmin={self.tmin}, tmax={self.tmax}')
        if disturbance_time_constant is not None and not disturbance_time_constant > 0.0:
            raise MpcError(f'disturbance_time_constant: expected a positive time (s), got {disturbance_time_constant}')
        self.n_u = n_u
        self.v_max = np.array([mpc.max_linear_velocity] * 3 + [mpc.max_angular_velocity] * 3, dtype=float)
        # τ = 1 s: a step disturbance is 90 % estimated after 2.3 s; with 0.01 m/s of noise on the velocity estimate
        # the command then moves by about 1 N per step (0.3 s: 2 N), for the same tracking error
        self.disturbance_gain = (
            0.0 if disturbance_time_constant is None else 1.0 - math.exp(-self.ts / disturbance_time_constant)
        )
        self.slack_linear, self.slack_quadratic = (float(w) for w in slack_weights)
        self._zero_thrust = np.clip(np.zeros(n_u), self.tmin, self.tmax)
        self._u_ss_gain = -(np.linalg.pinv(model.T) @ model.M)  # u_ss = T⁺·(−M·ν̇) before the bounds (_steady_thrust)
        # bound of the disturbance estimate: what the thrusters can produce, with margin
        self._d_max = 2.0 * np.abs(model.T) @ np.full(n_u, max(abs(self.tmin), abs(self.tmax)))
        limits = getattr(cfg, 'limits', None)
        self._gate = self._d_max * float(getattr(limits, 'innovation_gate', 0.25))
        self._gate_floats, self._d_max_floats = self._gate.tolist(), self._d_max.tolist()  # (per-step float paths)
        self.gated = 0  # steps whose innovation was too large to be a disturbance
        self._gate_steps = max(1, math.ceil(float(getattr(limits, 'fault_hold', 1.0)) / self.ts))
        self._gate_hold = 0
        self._screened = 0
        self._screen_steps = max(1, math.ceil(float(getattr(limits, 'velocity_screen', 0.3)) / self.ts - 1e-9))
        self._frozen = False

        lay = self.layout = QpLayout(self.p, self.m, n_u)
        self._a_pattern = lay.a_pattern()
        self._p_pattern = lay.p_pattern()
        self._A = lay.a_fixed()
        self._P = np.zeros((lay.n, lay.n))
        # OSQP's infinity (its wrapper clips ±inf to it; the controller calls the solver below the wrapper)
        self._l = np.full(lay.n_rows, -OSQP_INFTY)
        self._u = np.full(lay.n_rows, OSQP_INFTY)
        self._l[lay.U], self._u[lay.U] = self.tmin, self.tmax
        self._lo: float | np.ndarray = self.tmin  # per-thruster bounds once a thruster is declared failed
        self._hi: float | np.ndarray = self.tmax
        self.failed = np.zeros(n_u, dtype=bool)
        self._l[lay.r_slack : lay.r_vel] = 0.0
        # per-step workspace and index maps (the QP's values are written in place, in OSQP's CSC order)
        self._p_flat = self._p_pattern.rows * lay.n + self._p_pattern.cols
        self._v_max_tiled = np.tile(self.v_max, self.p).reshape(self.p, NS)
        self._P[lay.s, lay.s] = 2.0 * self.slack_quadratic * SLACK_UNIT**2 * np.eye(NS)  # (qp: the slack's unit)
        # the bounds of the velocity rows as (p, NS) views: row r_vel + 2·NS·k + i is stage k's upper bound of axis i
        self._u_vel = self._u[lay.r_vel :].reshape(self.p, 2, NS)[:, 0, :]
        self._l_vel = self._l[lay.r_vel :].reshape(self.p, 2, NS)[:, 1, :]
        # the linearisation in the error state [δp, φ, ν] (x = x0 ⊕ δ, model.jacobians.ErrorStateJacobian)
        self._linearization = ErrorStateJacobian(model)
        # [[A, B, c], [0, 0, 0]] of the zero-order hold (discretize.zoh; B is constant, the last n_u + 1 rows zero)
        self._aug = np.zeros((NX + n_u + 1, NX + n_u + 1))
        self._aug[:NX, NX : NX + n_u] = self._linearization.B
        self._expm_work = expm_workspace(NX + n_u + 1)
        # per stage k (rows of δx_k): [G_k | ξ_k − target_k] (p, 12, n_U + 1); the cost is its weighted Gram matrix
        nz = lay.n_U + 1
        self._target = np.zeros((self.p, NX, nz))  # only the last column is written: the stage targets
        self._Z = np.empty((self.p, NX, nz))
        # A's values: constant entries, and the velocity rows' move entries taken from Z's G_ν
        a_rows, a_cols = self._a_pattern.rows, self._a_pattern.cols
        self._Ax = self._A[a_rows, a_cols]
        self._ax_var = np.flatnonzero((a_rows >= lay.r_vel) & (a_cols < lay.n_U))
        vr, vc = a_rows[self._ax_var] - lay.r_vel, a_cols[self._ax_var]
        stage, axis = vr // (2 * NS), vr % NS
        self._ax_src = (stage * NX + E_VELOCITY.start + axis) * nz + vc
        self._q = np.empty(lay.n)
        self._q[lay.s] = self.slack_linear * SLACK_UNIT
        self._H = np.empty((self.p, NX, NX + n_u + 1)) if self.m == 1 else None  # top rows of E^k (_solve)
        self._views = _StepViews.of(self)
        self._plan_Y: np.ndarray | None = None  # the last step's predictions [G_k | ξ_k] (δx_k = G_k·U + ξ_k)

        self.set_gains(mpc.gains['default'] if gains is None else gains)
        settings = {**DEFAULT_SOLVER_SETTINGS, 'time_limit': 0.5 * self.ts, **(solver_settings or {})}
        self._solver = osqp.OSQP()
        # set up once on the full pattern (zeros stored explicitly); every step overwrites all the values
        self._solver.setup(
            P=self._p_pattern.matrix(np.eye(lay.n)),
            q=np.zeros(lay.n),
            A=self._a_pattern.matrix(self._A),
            l=self._l.copy(),
            u=self._u.copy(),
            **settings,
        )
        self._osqp_solve = _osqp_update_solve(self._solver)
        self._shift_x, self._shift_y = _shift_indices(lay)
        self.reset()

    # --- public API ---------------------------------------------------------------------------------------------
    def set_failed(self, failed: Any) -> None:
        """Thrusters declared failed (one bool per thruster): their bounds become [0, 0] over the whole horizon
        and the steady-state thrust u_ss is allocated to the others only."""
        f = np.asarray(failed, dtype=bool)
        if f.shape != (self.n_u,):
            raise MpcError(f'failed thrusters: expected {self.n_u} flags, got shape {f.shape}')
        if f.all():
            raise MpcError('failed thrusters: at least one thruster must remain')
        self.failed = f.copy()
        self._lo = np.where(f, 0.0, self.tmin)
        self._hi = np.where(f, 0.0, self.tmax)
        lay = self.layout
        self._l[lay.U] = np.tile(self._lo, self.m)
        self._u[lay.U] = np.tile(self._hi, self.m)
        self._u_ss_gain = -(np.linalg.pinv(self.model.T * ~f) @ self.model.M)  # the others' allocation only
        plan = getattr(self, '_plan', None)
        if plan is not None:
            setattr(self, '_plan', np.clip(plan, self._lo, self._hi))  # noqa: B010  # declared in reset()

    @property
    def solver(self) -> osqp.OSQP:
        """The OSQP object, created once in the constructor."""
        return self._solver

    @property
    def gains(self) -> Any:
        return self._gains

    @property
    def disturbance(self) -> np.ndarray:
        """Current estimate of the constant body-frame disturbance (6,) in N and N·m (a copy)."""
        d: np.ndarray = self._d.copy()
        return d

    @property
    def plan(self) -> np.ndarray | None:
        """The current plan (p, n): the thrust of each stage of the last solved QP, shifted once per failed step."""
        return None if self._plan is None else self._plan.copy()

    def set_gains(self, gains: Any) -> None:
        """Replace the weights (a Gains with ov (13), mv (n), mvr (n) in SONIA's format). Never rebuilds OSQP:
        the next step writes the new values into the fixed pattern. Raises MpcError for invalid weights."""
        self._weights = w = _weights(gains, self.n_u)
        self._gains = gains
        # the cost's terms that depend on the weights only (see _solve)
        lay, p = self.layout, self.p
        Q = np.zeros((p, NX, NX))
        Q[:, [0, 1, 2], [0, 1, 2]] = w.pos
        Q[:, [6, 7, 8, 9, 10, 11], [6, 7, 8, 9, 10, 11]] = w.vel
        self._isotropic = bool(np.all(w.quat == w.quat[0]))
        if self._isotropic:  # attitude_weights does not depend on the reference then
            Q[:, E_ATTITUDE, E_ATTITUDE] = attitude_weights(w.quat, np.tile([1.0, 0.0, 0.0, 0.0], (p, 1)))
        self._Q = Q
        # a diagonal Q (every stage's, when the attitude weight is isotropic) weights the rows of Z as a column
        # (times 2: the factor of P and q in _solve)
        self._q2_diagonal: np.ndarray | None = (
            2.0 * np.diagonal(Q, axis1=1, axis2=2).reshape(p * NX, 1) if self._isotropic else None
        )
        # mv: Σ_i mv²·(u_b(i) − u_ss)²; mvr: mvr²·((u_0 − u_prev)² + Σ_j (u_j − u_{j−1})²)
        C = np.zeros((lay.n_U, lay.n_U))
        for j in range(self.m):
            uj = lay.u(j)
            C[uj, uj] = np.diag(2.0 * lay.counts[j] * w.mv + 2.0 * w.mvr * (2.0 if j < self.m - 1 else 1.0))
            if j > 0:
                prev = lay.u(j - 1)
                C[prev, uj] = -np.diag(2.0 * w.mvr)
                C[uj, prev] = -np.diag(2.0 * w.mvr)
        self._P_moves = C
        self._q_mv = np.concatenate([2.0 * lay.counts[j] * w.mv for j in range(self.m)])
        self._q_mvr = 2.0 * w.mvr

    def reset(self) -> None:
        """Forget the plan, the last command, the disturbance estimate and the failure count (e.g. on a mode
        change: the estimate assumes that every command returned by `step` was applied for Ts)."""
        self._d = np.zeros(6)
        # the estimate before each of the last fault_hold s of updates: when the gate trips, the updates just
        # before it are suspect too (a spoofed rate under the gate fed them), so the estimate goes back to the oldest
        self._d_history: deque[np.ndarray] = deque(maxlen=self._gate_steps)
        self._frozen = False
        self._gate_hold = 0
        self._screened = 0  # consecutive steps whose measured velocity was replaced by the prediction
        self._u_prev = self._zero_thrust.copy()
        self._x_prev: np.ndarray | None = None
        self._plan: np.ndarray | None = None
        self._failures = 0
        self._solver.warm_start(x=np.zeros(self.layout.n), y=np.zeros(self.layout.n_rows))

    def step(self, x: Any, reference: Any, gains: Any = None, freeze_disturbance: bool = False) -> MpcResult:
        """One control step: x (13,) state estimate [x y z qw qx qy qz u v w p q r]; reference (p, 13) rows of the
        same layout for stages 1..p (fewer rows are padded with the last one, more are cut; a single (13,) row is a
        set point); gains a Gains to use from now on, or None to keep the current ones; freeze_disturbance True
        while a sensor is faulty (the disturbance estimate is then neither updated nor trusted to move)."""
        t0 = time.perf_counter()
        if gains is not None and gains is not self._gains:
            self.set_gains(gains)
        x = np.asarray(x, dtype=float)
        if x.shape != (N_STATES,):
            raise MpcError(f'x: expected shape ({N_STATES},), got {x.shape}')
        ref = self._reference(reference)
        qn = math.sqrt(float(x[QUATERNION] @ x[QUATERNION])) if all(map(math.isfinite, x.tolist())) else math.nan
        ref_qn = vector_norm(ref[:, QUATERNION], axis=1) if np.isfinite(ref).all() else np.array([math.nan])
        if not (qn > 1e-9 and ref_qn.min() > 1e-9):
            self._x_prev = None
            return self._fallback(MpcStatus.NON_FINITE, t0)
        x0 = x.copy()
        x0[QUATERNION] = x[QUATERNION] / (-qn if x[3] < 0.0 else qn)  # canonical: unit, scalar part ≥ 0
        ref = ref.copy()
        ref[:, QUATERNION] = ref[:, QUATERNION] / ref_qn[:, None]
        try:
            innovation = self._screen_velocity(x0)
            self._update_disturbance(x0, freeze_disturbance, innovation)
            status, iterations, z = self._solve(x0, ref)
        except (ModelError, FloatingPointError, ValueError, np.linalg.LinAlgError):
            status, iterations, z = MpcStatus.NON_FINITE, 0, None
        self._x_prev = x0
        if z is None:
            return self._fallback(status, t0, iterations)
        lay = self.layout
        moves = np.minimum(np.maximum(z[lay.U].reshape(self.m, self.n_u), self._lo), self._hi)  # = np.clip
        self._plan = moves[lay.block_of]
        self._failures = 0
        self._warm_start_shifted()
        thrust = self._plan[0].copy()
        self._u_prev = thrust
        assert self._plan_Y is not None
        plan = (x0, self._plan_Y.copy(), z)  # (the predictions' buffer is the next step's)
        return MpcResult(thrust, int(status), True, 0, time.perf_counter() - t0, iterations, plan)

    # --- internals ----------------------------------------------------------------------------------------------

    def _reference(self, reference: Any) -> np.ndarray:
        ref = np.asarray(reference, dtype=float)
        if ref.ndim == 1:
            ref = ref[None, :]
        if ref.ndim != 2 or ref.shape[1] != N_STATES or ref.shape[0] < 1:
            raise MpcError(f'reference: expected shape (p, {N_STATES}) or ({N_STATES},), got {ref.shape}')
        if ref.shape[0] < self.p:
            ref = np.vstack([ref, np.repeat(ref[-1:], self.p - ref.shape[0], axis=0)])
        return ref[: self.p]

    def _screen_velocity(self, x0: np.ndarray) -> tuple[np.ndarray, bool] | None:
        """The innovation force M·(ν_measured − ν_predicted)/Ts of the one-step prediction and whether it exceeds the
        innovation gate (None without a previous step). A measured velocity that jumped beyond what any force
        explains (the gate) is replaced in ``x0`` by the prediction, for at most ``limits.velocity_screen`` s in a
        row: a spoofed rate within the gyro's range does not steer the plan, and a real change of velocity is taken
        after that time."""
        if self._x_prev is None:
            self._screened = 0
            return None
        predicted = self._predicted_velocity(self._d)
        force = self._innovation(x0, predicted)
        jumped = self._exceeds_gate(force)
        if jumped and self._gate_hold == 0 and self._d_history:
            # explained by the estimate of fault_hold s ago? Then the recent updates were wrong (fed by a spoofed
            # rate under the gate), not this measurement (the vehicle's real reaction to them): take it, roll back
            d_old = self._d_history[0]
            force_old = self._innovation(x0, self._predicted_velocity(d_old))
            if not self._exceeds_gate(force_old):
                self._d = d_old
                self._d_history.clear()
                self._screened = 0
                return force_old, False
        if jumped and self._screened < self._screen_steps:
            self._trip_gate()
            self._screened += 1
            x0[VELOCITY] = predicted
            force = self._innovation(x0, predicted)
            return force, self._exceeds_gate(force)
        self._screened = 0
        return force, jumped

    def _predicted_velocity(self, d: np.ndarray) -> list[float]:
        """ν (6 floats) one RK4 step of Ts after the previous state under the previous command and the disturbance
        d (the model's `rk4_floats`, the arithmetic of `rk4_step`, without its arrays)."""
        assert self._x_prev is not None
        tau = generalized_force(self.model, self._u_prev, d)
        return rk4_floats(self.model, self._x_prev.tolist(), tau, self.ts)[VELOCITY]

    def _innovation(self, x0: np.ndarray, predicted_velocity: list[float]) -> np.ndarray:
        """M·(ν_measured − ν_predicted)/Ts (6,), N and N·m."""
        force: np.ndarray = (self.model.M @ np.subtract(x0[VELOCITY], predicted_velocity)) / self.ts
        return force

    def _exceeds_gate(self, force: np.ndarray) -> bool:
        """True when the innovation force is non-finite or beyond the gate on an axis (no disturbance is that large:
        a bad measurement is). abs(nan) <= gate is False, so one comparison per axis covers both."""
        return not all(map(operator.le, map(abs, force.tolist()), self._gate_floats))

    def _trip_gate(self) -> None:
        """A velocity jump no force explains: count it, freeze the estimate for fault_hold s and, on a new fault,
        take it back to what it was fault_hold s before (benchmarks/bench_imu_attack.py: a 0.5 rad/s forged rate,
        under the gate, had moved the estimate by 2 N and 1.8 N·m before the vehicle's reaction tripped it, and the
        frozen wrong estimate then drove the station 0.32 m away)."""
        self.gated += 1
        if self._gate_hold == 0 and self._d_history:
            self._d = self._d_history[0]
            self._d_history.clear()
        self._gate_hold = self._gate_steps
        self._frozen = True

    def _update_disturbance(
        self, x0: np.ndarray, freeze: bool = False, innovation: tuple[np.ndarray, bool] | None = None
    ) -> None:
        if self._gate_hold > 0:
            self._gate_hold -= 1
            freeze = True
        if freeze:
            self._frozen = True
            return
        if self._frozen:  # the fault is over: restart the prediction here; a saturated estimate is not trusted
            self._frozen = False
            if not np.isfinite(self._d).all() or (np.abs(self._d) >= self._d_max).any():
                self._d = np.zeros(6)
            return
        if self._x_prev is None or self.disturbance_gain == 0.0:
            return
        if innovation is None:
            force = self._innovation(x0, self._predicted_velocity(self._d))
            exceeds = self._exceeds_gate(force)
        else:
            force, exceeds = innovation
        if exceeds:
            self._trip_gate()  # no disturbance is that large: a bad measurement is
            return
        self._d_history.append(self._d)
        # d̂ + L·force clipped to ±d_max, elementwise on floats (numpy's add, multiply and clip give the same values)
        gain = self.disturbance_gain
        d = [a + gain * b for a, b in zip(self._d.tolist(), force.tolist(), strict=True)]
        if all(map(math.isfinite, d)):
            self._d = np.array([min(max(a, -m), m) for a, m in zip(d, self._d_max_floats, strict=True)])

    def _steady_thrust(self, x_ref: np.ndarray) -> np.ndarray:
        """Minimum-norm thrust holding x_ref (its velocity included) against restoring forces and d̂."""
        acc = self._linearization.acceleration(x_ref, self._d)
        u_ss: np.ndarray = np.minimum(np.maximum(self._u_ss_gain @ acc, self.tmin), self.tmax)
        return u_ss  # = np.clip

    def _solve(self, x0: np.ndarray, ref: np.ndarray) -> tuple[MpcStatus, int, np.ndarray | None]:
        lay, n_u, n_U = self.layout, self.n_u, self.layout.n_U
        u_prev = self._u_prev
        q0 = x0[QUATERNION]
        # linearisation in the error state [δp, φ, ν] (x = x0 ⊕ δ): δ̇ = A·δ + B·u + c, B constant (set up once)
        v = self._views
        v.aug_A[...], v.aug_c[...] = self._linearization(x0, self._d)
        # [[A_d, B_d, c_d], [0, I, 0], [0, 0, 1]] (discretize.zoh)
        E = expm_taylor(np.multiply(self._aug, self.ts, out=v.aug_ts), self._expm_work)
        # predictions: rows of δx_k = G_k·U + ξ_k as Y[k − 1] = [G_k | ξ_k] (p, 12, n_U + 1)
        if v.H_steps is not None:  # m = 1: [δx_k; u; 1] = E^k·[0; u; 1], the top rows of E^k are E^(k−1)'s times E
            v.H0[...] = E[:NX]
            for previous, current in v.H_steps:
                np.matmul(previous, E, out=current)
            Y = v.Y
        else:
            G, xi = lay.predictions(E[:NX, :NX], E[:NX, NX : NX + n_u], E[:NX, -1])
            Y = np.concatenate((G, xi[:, :, None]), axis=2)

        # stage targets in error coordinates (the attitude: the shortest rotation q0 -> q_ref), and
        # Z = [G_k | ξ_k − target_k]: the tracking cost Σ_k (δx_k − target_k)ᵀ·Q_k·(δx_k − target_k) is, up to a
        # constant, Uᵀ·(Σ G_kᵀ·Q_k·G_k)·U + 2·Uᵀ·Σ G_kᵀ·Q_k·(ξ_k − target_k): blocks of Zᵀ·Q·Z
        np.subtract(ref[:, POSITION], x0[POSITION], out=v.target_position)
        v.target_attitude[...] = shortest_rotations(q0, ref[:, QUATERNION])
        np.subtract(ref[:, VELOCITY], x0[VELOCITY], out=v.target_velocity)
        Z = np.subtract(Y, self._target, out=self._Z)
        Zf = v.Z_rows
        if self._q2_diagonal is not None:
            QZ = Zf * self._q2_diagonal
        else:
            Q2 = 2.0 * self._Q
            Q2[:, E_ATTITUDE, E_ATTITUDE] = 2.0 * attitude_weights(self._weights.quat, ref[:, QUATERNION])
            QZ = (Q2 @ Z).reshape(self.p * NX, n_U + 1)
        ZQZ2 = Zf.T @ QZ  # 2·Zᵀ·Q·Z (the factor 2 of P and q, exact: a power of two)
        if not np.isfinite(ZQZ2).all():  # its diagonal sums every entry of Z (Y = Z + the finite targets) squared
            return MpcStatus.NON_FINITE, 0, None
        self._plan_Y = Y
        P, qv = self._P, self._q
        # the moves' block: tracking (from the predictions) + mv and mvr (constant, set_gains)
        np.add(ZQZ2[:n_U, :n_U], self._P_moves, out=v.P_moves)
        u_ss = self._steady_thrust(ref[-1])
        np.subtract(ZQZ2[:n_U, n_U], self._q_mv * (u_ss if self.m == 1 else np.tile(u_ss, self.m)), out=v.q_moves)
        np.subtract(v.q_first, self._q_mvr * u_prev, out=v.q_first)

        # soft velocity limits: ν0 + G_ν·U + ξ_ν ∓ s within ±v_max
        Ax = self._Ax
        Ax[self._ax_var] = v.Z_flat.take(self._ax_src)
        free = x0[VELOCITY] + (Y[:, E_VELOCITY, n_U] if v.H_steps is None else v.xi_velocity)
        # A reference at the limit (trajectory.feasible_limits plans it there) would leave the feedback no room to
        # recover a lag: with an exact model the vehicle fell behind simulation1's 90° turn, 1.7° on one seed.
        bound = np.maximum(self._v_max_tiled, (1.0 + REFERENCE_HEADROOM) * np.abs(ref[:, VELOCITY]))
        # Stage 1 is the current velocity's: one step of thrust cannot undo a free response already beyond the
        # limit, and the shared slack would then price that excess at any cost to the attitude (a vehicle coming
        # back from a large tilt faster than max_angular_velocity was braked into a limit cycle: issue 15's
        # plants v009/v024 held 60-70° of pitch). So stage 1's bound is never tighter than its free response.
        np.maximum(bound[0], np.abs(free[0]) + STAGE1_MARGIN, out=bound[0])
        np.subtract(bound, free, out=self._u_vel)
        np.subtract(-bound, free, out=self._l_vel)

        Px = P.take(self._p_flat)
        # (Ax and the bounds are entries of Y: finite); a sum is non-finite when any term is (or at ~1e308)
        if not math.isfinite(float(Px.sum()) + float(qv.sum())):
            return MpcStatus.NON_FINITE, 0, None
        status_val, iterations, x = self._osqp_solve(qv, self._l, self._u, Px, Ax)
        status = _OSQP_STATUS.get(status_val, MpcStatus.SOLVER_ERROR)
        if status not in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE):
            return status, iterations, None
        z = np.asarray(x, dtype=float)
        if z.shape != (lay.n,) or not np.isfinite(z).all():
            return MpcStatus.NON_FINITE, iterations, None
        return status, iterations, z

    def _fallback(self, status: MpcStatus, t0: float, iterations: int = 0) -> MpcResult:
        """Failed step: the previous plan shifted by one stage, or zero thrust after max_failures failures."""
        self._failures += 1
        if self._plan is not None:
            self._plan = np.vstack([self._plan[1:], self._plan[-1:]])
        if self._failures >= self.max_failures:
            thrust, status = self._zero_thrust.copy(), MpcStatus.ZERO_THRUST
        elif self._plan is None:
            thrust = self._zero_thrust.copy()  # nothing to reuse yet
        else:
            thrust = np.clip(self._plan[0], self._lo, self._hi)
        # a failed solve may leave OSQP's iterates anywhere: restart the next solve from zero
        self._solver.warm_start(x=np.zeros(self.layout.n), y=np.zeros(self.layout.n_rows))
        self._u_prev = thrust
        return MpcResult(thrust, int(status), False, self._failures, time.perf_counter() - t0, iterations)

    def _warm_start_shifted(self) -> None:
        """Warm start of the next solve: this solution shifted by one stage (moves and duals of the thrust rows by
        move block, the velocity rows' duals by stage, the last repeated; slacks kept). A velocity bound that becomes
        active at stage k is active at stage k − 1 one step later: unshifted, the dual of the wrong stage cost OSQP
        up to 270 iterations (bench_mpc's OSQP p99 175 → 80 iterations, report of issue 17). Needs the compiled
        solver's solution (osqp 1.x); without it OSQP keeps its own iterates, unshifted. With one move (m = 1) the
        primal is its own shift: only the duals are written (OSQP keeps x and z)."""
        ext = getattr(self._solver, '_solver', None)
        if ext is None:
            return
        sol = ext.solution
        ext.warm_start(None if self.m == 1 else sol.x.take(self._shift_x), sol.y.take(self._shift_y))
