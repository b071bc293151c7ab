"""The MPC step's fast numerics (issue 17) against the plain formulas they replace: the shortest rotations, the
reused exponential workspace, the condensed predictions and cost, OSQP below its Python wrapper, and the slack's unit
(which must not move the QP's optimum)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.linalg import expm

from proc_control.model import quat_from_euler
from proc_control.model.quaternion import canonical_batch, quat_conj, quat_mul_batch, rotvec_batch
from proc_control.mpc import MpcController, controller, qp
from proc_control.mpc.attitude import shortest_rotations
from proc_control.mpc.discretize import expm_taylor, expm_workspace, zoh


def quaternion_path(q0: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """rotvec(canonical(q0* ⊗ q_ref)): the composition `shortest_rotations` replaces."""
    return rotvec_batch(canonical_batch(quat_mul_batch(quat_conj(q0), rows)))


def test_shortest_rotations_equal_the_quaternion_path():
    rng = np.random.default_rng(17)
    for _ in range(300):
        q0 = canonical_batch(rng.normal(size=4))
        rows = canonical_batch(rng.normal(size=(8, 4))) * rng.choice([-1.0, 1.0], size=(8, 1))
        rows[0], rows[1] = q0, -q0  # no rotation, either sign
        rows[2] = canonical_batch(q0 + 1e-9 * rng.normal(size=4))  # a tiny one
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        rows[3] = quat_mul_batch(q0, np.r_[np.cos(1.5), np.sin(1.5) * axis])  # 171.9°, the short way
        phi = shortest_rotations(q0, rows)
        assert np.abs(phi - quaternion_path(q0, rows)).max() < 1e-14
        assert np.abs(phi[:2]).max() < 1e-15 and np.array_equal(phi[0], phi[1])  # q ≡ −q
        assert np.linalg.norm(phi[3]) == pytest.approx(3.0, abs=1e-12)


def test_expm_with_a_reused_workspace_matches_scipy():
    rng = np.random.default_rng(3)
    work = expm_workspace(21)
    for scale in (0.01, 0.3, 0.66, 2.0, 9.0):
        M = rng.normal(size=(21, 21)) * scale / 5.0
        ref = expm(M)
        got = expm_taylor(M, work)
        assert np.abs(got - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())
        assert np.array_equal(got, expm_taylor(M))
        assert np.array_equal(work[0], np.eye(21))  # the workspace's identity survives each call


def test_condensed_predictions_and_cost_match_the_stage_recursion(cfg, model):
    """The step's [G_k | ξ_k] (top rows of E^k for m = 1) and its Gram-matrix cost against δx_k = A_d·δx_{k−1} +
    B_d·u + c_d and Σ_k G_kᵀ·Q_k·G_k, Σ_k G_kᵀ·Q_k·(ξ_k − target_k) written stage by stage."""
    mpc = MpcController(cfg, model)
    x = np.zeros(13)
    x[2], x[3:7], x[7:] = 1.0, quat_from_euler(0.1, -0.05, 0.4), [0.2, -0.1, 0.05, 0.02, -0.03, 0.1]
    ref = np.zeros(13)
    ref[:3], ref[3:7] = [2.0, 0.5, 1.5], quat_from_euler(0.0, 0.0, 1.2)
    captured = {}
    solve = mpc._osqp_solve

    def capture(q, l, u, Px, Ax):  # noqa: E741
        captured.update(q=q.copy(), Px=Px.copy())
        return solve(q, l, u, Px, Ax)

    mpc._osqp_solve = capture
    res = mpc.step(x, ref)
    assert res.ok
    lay, p, n_U = mpc.layout, mpc.p, mpc.layout.n_U
    Y = mpc._plan_Y
    E = expm_taylor(mpc.ts * mpc._aug)
    Ad, Bd, cd = E[:12, :12], E[:12, 12:20], E[:12, 20]
    assert np.allclose(zoh(mpc._aug[:12, :12], mpc._aug[:12, 12:20], mpc._aug[:12, 20], mpc.ts)[0], Ad, atol=1e-14)
    g, xi = np.zeros((12, n_U)), np.zeros(12)
    P_track, q_track = np.zeros((n_U, n_U)), np.zeros(n_U)
    target = mpc._target[:, :, -1]
    for k in range(p):
        g, xi = Ad @ g + Bd, Ad @ xi + cd
        assert np.allclose(Y[k, :, :n_U], g, rtol=1e-12, atol=1e-15)
        assert np.allclose(Y[k, :, n_U], xi, rtol=1e-12, atol=1e-15)
        P_track += g.T @ mpc._Q[k] @ g
        q_track += g.T @ mpc._Q[k] @ (xi - target[k])
    P_full = mpc._P.copy()
    P_full[lay.U, lay.U] = 2.0 * P_track + mpc._P_moves
    assert np.allclose(captured['Px'], P_full.take(mpc._p_flat), rtol=1e-12, atol=1e-12)
    # q's moves block: 2·Σ G_kᵀ·Q_k·(ξ_k − target_k) − mv²-term·u_ss − mvr²-term·u_prev (u_prev = 0 at the first step)
    q_moves = captured['q'][lay.U] + mpc._q_mv * mpc._steady_thrust(ref)
    assert np.allclose(q_moves, 2.0 * q_track, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize('p', [1, 2, 3, 5, 9, 10, 17])
def test_single_move_predictions_match_the_recursion(cfg, model, p):
    """m = 1: [G_k | ξ_k] (the top rows of E^k) for several horizons against `QpLayout.predictions` (δx_k =
    A_d·δx_{k−1} + B_d·u + c_d)."""
    cfg_p = dataclasses.replace(cfg, mpc=dataclasses.replace(cfg.mpc, p=p, m=1))
    mpc = MpcController(cfg_p, model)
    x = np.zeros(13)
    x[2], x[3:7], x[7:] = 1.0, quat_from_euler(0.1, -0.05, 0.4), [0.2, -0.1, 0.05, 0.02, -0.03, 0.1]
    assert mpc.step(x, np.r_[2.0, 0.5, 1.5, quat_from_euler(0.0, 0.0, 1.2), np.zeros(6)]).ok
    E = expm_taylor(mpc.ts * mpc._aug)
    G, xi = mpc.layout.predictions(E[:12, :12], E[:12, 12:20], E[:12, 20])
    Y = mpc._plan_Y
    assert Y.shape == (p, 12, 9)
    assert np.allclose(Y[:, :, :8], G, rtol=1e-12, atol=1e-15) and np.allclose(Y[:, :, 8], xi, rtol=1e-12, atol=1e-15)


class _WrapperOnly:
    """osqp.OSQP's public update/solve and nothing else: makes `_osqp_update_solve` take its fallback path."""

    def __init__(self, solver) -> None:
        self.update, self.solve = solver.update, solver.solve


def test_osqp_below_the_wrapper_gives_the_wrapper_results(cfg, model):
    direct, wrapped = MpcController(cfg, model), MpcController(cfg, model)
    wrapped._osqp_solve = controller._osqp_update_solve(_WrapperOnly(wrapped.solver))
    x = np.zeros(13)
    x[3] = 1.0
    ref = np.zeros(13)
    ref[:3], ref[3:7] = [1.0, -0.5, 1.0], quat_from_euler(0.0, 0.0, 0.8)
    for _ in range(15):
        a, b = direct.step(x, ref), wrapped.step(x, ref)
        assert np.array_equal(a.thrust, b.thrust) and a.iterations == b.iterations and a.status == b.status
        x = x.copy()
        x[7:10] += 0.01  # a moving state: new QPs, warm-started


def test_the_slack_unit_does_not_move_the_optimum(cfg, model, monkeypatch):
    """Solved tightly, the QP in m/s and in mm/s has the same thrust (the unit is a scaling for OSQP only), also when
    a velocity bound is active (a far target at once)."""
    tight = {'eps_abs': 1e-10, 'eps_rel': 1e-10, 'polishing': True, 'max_iter': 200000, 'time_limit': 10.0}
    x = np.zeros(13)
    x[2], x[3:7], x[7:] = 0.5, quat_from_euler(0.0, 0.0, 0.3), [0.45, 0.0, 0.0, 0.0, 0.0, 0.55]
    ref = np.zeros(13)
    ref[:3], ref[3:7] = [8.0, 3.0, 2.0], quat_from_euler(0.0, 0.0, 2.5)
    thrust = {}
    for unit in (1.0, qp.SLACK_UNIT):
        monkeypatch.setattr(qp, 'SLACK_UNIT', unit)
        monkeypatch.setattr(controller, 'SLACK_UNIT', unit)
        mpc = MpcController(cfg, model, solver_settings=tight)
        res = mpc.step(x, ref)
        assert res.ok
        thrust[unit] = res.thrust
        assert mpc.solver._solver.solution.x[mpc.layout.s].max() * unit > 1e-3  # a bound is active: slack > 1 mm/s
    a, b = thrust.values()
    assert np.abs(a - b).max() < 1e-5
