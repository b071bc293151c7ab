"""Quaternion Fossen model: thruster matrix, dynamics against the textbook matrices, invariants, Jacobians, RK4."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from proc_control.config import load_vehicle
from proc_control.model import (
    C_A,
    C_RB,
    C,
    D,
    ModelError,
    VehicleModel,
    euler_from_quat,
    f,
    g,
    jacobians,
    kinetic_energy,
    quat_from_euler,
    rk4_step,
    rotation_matrix,
    thruster_matrix,
)
from proc_control.model.jacobians import ErrorStateJacobian
from proc_control.model.kinematics import T_q


@pytest.fixture(scope='module')
def physics():
    return load_vehicle('auv8').physics


@pytest.fixture(scope='module')
def model(physics):
    return VehicleModel.from_physics(physics)


def neutral(physics, **changes):
    """W = B and the centre of buoyancy straight above the centre of gravity (or on it): g(q) = 0 at rest level."""
    rb = np.array(physics.rg) - np.array([0.0, 0.0, 0.01])
    fields = {'volume': physics.mass / physics.rho, 'rb': rb, **changes}
    return VehicleModel.from_physics(dataclasses.replace(physics, **fields))


def random_state(rng, speed=1.0):
    x = np.zeros(13)
    x[:3] = rng.uniform(-5, 5, 3)
    q = rng.normal(size=4)
    x[3:7] = q / np.linalg.norm(q)
    x[7:10] = rng.uniform(-speed, speed, 3)
    x[10:] = rng.uniform(-speed, speed, 3) * 0.5
    return x


def readonly(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# --- thruster matrix ---------------------------------------------------------------------------------------------


def test_thruster_matrix_unit_forces_and_planes(model, physics):
    T = thruster_matrix(physics)
    assert T.shape == (6, 8)
    np.testing.assert_allclose(np.linalg.norm(T[:3], axis=0), 1.0, atol=1e-12)
    assert np.all(T[2, :4] == 0.0)  # T1–T4 horizontal
    assert np.all(T[:2, 4:] == 0.0)  # T5–T8 vertical
    np.testing.assert_allclose(np.abs(T[:2, :4]), math.sqrt(0.5), atol=1e-12)
    # directions from the angles: T1 (yaw −45°, y −90°) pushes the hull forward and to port
    np.testing.assert_allclose(T[:3, 0], [math.sqrt(0.5), -math.sqrt(0.5), 0.0], atol=1e-12)
    np.testing.assert_allclose(T[2, 4:], [-1.0, 1.0, -1.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(model.T, T)


def test_thruster_torque_arms_match_geometry(physics):
    T = thruster_matrix(physics)
    rg = np.array(physics.rg)
    for i, t in enumerate(physics.thrusters):
        dx, dy, dz = np.array(t.position) - rg
        fx, fy, fz = T[:3, i]
        np.testing.assert_allclose(T[3:, i], [dy * fz - dz * fy, dz * fx - dx * fz, dx * fy - dy * fx], atol=1e-12)
    # vertical T5 at (0.181, 0.159): an upward push (Fz = −1) rolls to port and pitches nose-up
    np.testing.assert_allclose(T[3:, 4], [-(0.159 - rg[1]), 0.181 - rg[0], 0.0], atol=1e-12)
    assert np.linalg.matrix_rank(T) == 6


# --- dynamics ----------------------------------------------------------------------------------------------------


def test_f_matches_textbook_matrices(model):
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = random_state(rng, 2.0)
        u = rng.uniform(-25, 30, 8)
        tau_ext = rng.normal(size=6)
        nu = x[7:]
        lhs = model.T @ u + tau_ext - C(model, nu) @ nu - D(model, nu) @ nu - g(model, x[3:7])
        xdot = f(model, x, u, tau_ext=tau_ext)
        np.testing.assert_allclose(xdot[7:], np.linalg.solve(model.M, lhs), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(xdot[:3], rotation_matrix(x[3:7]) @ nu[:3], atol=1e-12)
        w, p, q, r = x[3], *nu[3:]
        omega = np.array([[0, -p, -q, -r], [p, 0, r, -q], [q, -r, 0, p], [r, q, -p, 0]])
        np.testing.assert_allclose(xdot[3:7], 0.5 * omega @ x[3:7], atol=1e-12)
        assert w == x[3]


def test_coriolis_is_skew_symmetric_and_does_no_work(model):
    rng = np.random.default_rng(4)
    for _ in range(20):
        nu = rng.normal(size=6)
        Cm = C(model, nu)
        np.testing.assert_allclose(Cm + Cm.T, 0.0, atol=1e-12)
        assert abs(nu @ Cm @ nu) < 1e-12


def test_restoring_vector_level_and_rolled(model):
    q0 = np.array([1.0, 0, 0, 0])
    np.testing.assert_allclose(
        g(model, q0),
        [
            0,
            0,
            model.B - model.W,
            -(model.W * model.rg[1] - model.B * model.rb[1]),
            model.W * model.rg[0] - model.B * model.rb[0],
            0,
        ],
        atol=1e-12,
    )
    # Euler form of the seed (§4.11) at roll φ, pitch θ
    phi, th = 0.3, -0.2
    gq = g(model, quat_from_euler(phi, th, 1.0))
    net = model.W - model.B
    np.testing.assert_allclose(
        gq[:3],
        [net * math.sin(th), -net * math.cos(th) * math.sin(phi), -net * math.cos(th) * math.cos(phi)],
        atol=1e-12,
    )


def test_neutral_vehicle_at_rest_stays_put(physics):
    m = neutral(physics)
    x0 = np.concatenate([[1.0, -2.0, 3.0], quat_from_euler(0, 0, 0.7), np.zeros(6)])
    np.testing.assert_allclose(f(m, x0, np.zeros(8)), 0.0, atol=1e-13)
    x = x0
    for _ in range(1000):
        x = rk4_step(m, x, np.zeros(8), 0.01)
    np.testing.assert_allclose(x, x0, atol=1e-12)


def test_positive_buoyancy_rises(model):
    assert model.B > model.W
    x = np.concatenate([[0.0, 0.0, 2.0], [1.0, 0, 0, 0], np.zeros(6)])
    for _ in range(200):
        x = rk4_step(model, x, np.zeros(8), 0.01)
    assert x[2] < 2.0 - 0.05 and x[9] < 0  # z decreases, heave velocity upward


def test_kinetic_energy_never_increases_with_thrust_off(physics):
    m = neutral(physics, rb=physics.rg)  # g(q) ≡ 0: only C (no work) and D (dissipation) act
    rng = np.random.default_rng(5)
    x = random_state(rng, 1.5)
    energies = [kinetic_energy(m, x[7:])]
    for _ in range(2000):
        x = rk4_step(m, x, np.zeros(8), 0.01)
        energies.append(kinetic_energy(m, x[7:]))
    e = np.array(energies)
    assert np.all(np.diff(e) <= 1e-12 * e[0])
    assert e[-1] < 0.5 * e[0]


def test_undamped_energy_conserved(physics):
    m = neutral(physics, rb=physics.rg, cdl=np.zeros(6), cdq=np.zeros(6))
    rng = np.random.default_rng(6)
    x = random_state(rng, 1.0)
    e0 = kinetic_energy(m, x[7:])
    for _ in range(1000):
        x = rk4_step(m, x, np.zeros(8), 0.01)
    assert abs(kinetic_energy(m, x[7:]) - e0) < 1e-7 * e0


def test_pure_yaw_rate_integrates_to_heading(physics):
    m = neutral(
        physics, rg=np.zeros(3), rb=np.zeros(3), cdl=np.zeros(6), cdq=np.zeros(6), inertia=np.diag([0.5, 1.5, 1.7])
    )
    r = 0.3
    x = np.concatenate([[0.0, 0.0, 1.0], [1.0, 0, 0, 0], [0, 0, 0, 0, 0, r]])
    for _ in range(1000):
        x = rk4_step(m, x, np.zeros(8), 0.01)
    roll, pitch, yaw = euler_from_quat(x[3:7])
    assert abs(yaw - 3.0) < 1e-9 and abs(roll) < 1e-12 and abs(pitch) < 1e-12
    np.testing.assert_allclose(x[:3], [0, 0, 1.0], atol=1e-12)


def test_quaternion_norm_stays_unit_over_1e4_steps(model):
    rng = np.random.default_rng(7)
    x = random_state(rng, 1.0)
    u = rng.uniform(-20, 20, 8)
    worst = 0.0
    for _ in range(10_000):
        x = rk4_step(model, x, u, 0.01)
        worst = max(worst, abs(np.linalg.norm(x[3:7]) - 1.0))
    assert worst <= 1e-9
    assert np.all(np.isfinite(x))


def test_rk4_is_fourth_order_against_reference(model):
    rng = np.random.default_rng(8)
    x0 = random_state(rng, 1.0)
    u = rng.uniform(-20, 20, 8)
    ref = solve_ivp(lambda t, x: f(model, x, u), (0, 1.0), x0, rtol=1e-12, atol=1e-12, method='DOP853').y[:, -1]
    ref[3:7] /= np.linalg.norm(ref[3:7])

    def err(dt):
        x = x0
        for _ in range(round(1.0 / dt)):
            x = rk4_step(model, x, u, dt)
        return np.max(np.abs(x - ref))

    e1, e2 = err(0.05), err(0.025)
    assert e2 < 1e-6
    assert 10 < e1 / e2 < 24  # ≈ 2⁴


def test_constant_current_carries_a_neutral_vehicle(physics):
    m = neutral(physics, rb=physics.rg)
    current = np.array([0.3, -0.2, 0.05])
    q = quat_from_euler(0.1, -0.2, 0.9)
    nu1 = rotation_matrix(q).T @ current  # moving with the water: ν_r = 0
    x0 = np.concatenate([[0, 0, 2.0], q, nu1, np.zeros(3)])
    np.testing.assert_allclose(f(m, x0, np.zeros(8), current_ned=current), [*current, *np.zeros(10)], atol=1e-14)
    # at rest in a current, drag pushes the vehicle along the current
    xr = np.concatenate([[0, 0, 2.0], q, np.zeros(6)])
    acc_ned = rotation_matrix(q) @ f(m, xr, np.zeros(8), current_ned=current)[7:10]
    assert acc_ned @ current > 0


def test_tau_ext_and_buoyancy_options(model):
    rng = np.random.default_rng(9)
    x, u = random_state(rng), rng.uniform(-10, 10, 8)
    tau = rng.normal(size=6)
    # τ_ext is the same as thrust producing it
    u_eq = np.linalg.lstsq(model.T, tau, rcond=None)[0]
    np.testing.assert_allclose(f(model, x, u, tau_ext=tau), f(model, x, u + u_eq), atol=1e-10)
    nu = x[7:]
    lhs = model.T @ u - C(model, nu) @ nu - D(model, nu) @ nu - g(model, x[3:7], buoyancy=100.0)
    np.testing.assert_allclose(f(model, x, u, buoyancy=100.0)[7:], np.linalg.solve(model.M, lhs), atol=1e-10)
    np.testing.assert_allclose(f(model, x, u, buoyancy=lambda z: 100.0), f(model, x, u, buoyancy=100.0), atol=0)


def test_functions_do_not_mutate_inputs(model):
    rng = np.random.default_rng(10)
    x, u = readonly(random_state(rng)), readonly(rng.uniform(-10, 10, 8))
    x_copy, u_copy = x.copy(), u.copy()
    f(model, x, u, tau_ext=readonly(np.ones(6)), current_ned=readonly([0.1, 0, 0]))
    rk4_step(model, x, u, 0.1)
    jacobians(model, x, u)
    np.testing.assert_array_equal(x, x_copy)
    np.testing.assert_array_equal(u, u_copy)
    assert f(model, list(x), list(u)).tolist() == f(model, x, u).tolist()


def test_bad_inputs_raise_model_error(model, physics):
    x = np.concatenate([[0, 0, 1.0], [1.0, 0, 0, 0], np.zeros(6)])
    with pytest.raises(ModelError, match='x: expected 13'):
        f(model, x[:12], np.zeros(8))
    with pytest.raises(ModelError, match='u: expected 8'):
        f(model, x, np.zeros(6))
    with pytest.raises(ModelError, match='tau_ext'):
        f(model, x, np.zeros(8), tau_ext=[1, 2])
    with pytest.raises(ModelError, match='quaternion'):
        rk4_step(model, np.zeros(13), np.zeros(8), 0.1)
    with pytest.raises(ModelError, match='added_mass'):
        VehicleModel.from_physics(dataclasses.replace(physics, added_mass=np.ones(6)))
    with pytest.raises(ModelError, match='mass'):
        VehicleModel.from_physics(dataclasses.replace(physics, mass=-1.0))


# --- Jacobians ---------------------------------------------------------------------------------------------------


def central_differences(fun, x, h=1e-6):
    cols = []
    for i in range(len(x)):
        step = h * max(1.0, abs(x[i]))
        e = np.zeros(len(x))
        e[i] = step
        cols.append((fun(x + e) - fun(x - e)) / (2 * step))
    return np.column_stack(cols)


def max_relative_error(a, ref):
    return float(np.max(np.abs(a - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize('seed', range(10))
def test_jacobians_match_central_differences(model, seed):
    rng = np.random.default_rng(100 + seed)
    x, u = random_state(rng, 2.0), rng.uniform(-25, 30, 8)
    A, B = jacobians(model, x, u)
    A_fd = central_differences(lambda xx: f(model, xx, u), x)
    B_fd = central_differences(lambda uu: f(model, x, uu), u)
    assert A.shape == (13, 13) and B.shape == (13, 8)
    assert max_relative_error(A, A_fd) <= 1e-5
    assert max_relative_error(B, B_fd) <= 1e-5
    # element-wise too, where the entry is not negligible
    big = np.abs(A_fd) > 1e-3 * np.max(np.abs(A_fd))
    assert np.max(np.abs(A - A_fd)[big] / np.abs(A_fd)[big]) <= 1e-5


def test_jacobians_with_constant_buoyancy(model):
    rng = np.random.default_rng(11)
    x, u = random_state(rng), rng.uniform(-10, 10, 8)
    A, _ = jacobians(model, x, u, buoyancy=300.0)
    A_fd = central_differences(lambda xx: f(model, xx, u, buoyancy=300.0), x)
    assert max_relative_error(A, A_fd) <= 1e-5
    assert not np.allclose(A, jacobians(model, x, u)[0])


def error_state_reduction(model, x, u, tau_ext=None, buoyancy=None):
    """R·A·C, R·B and R·f − R·B·u of the 13-state `jacobians` in the error state [δp, φ, ν]: ∂q/∂φ = T_q(q0) (C),
    φ = 4·T_q(q0)ᵀ·δq (R): what `ErrorStateJacobian` writes directly."""
    A13, B13 = jacobians(model, x, u, tau_ext=tau_ext, buoyancy=buoyancy)
    f0 = f(model, x, u, tau_ext=tau_ext, buoyancy=buoyancy)
    tq = T_q(x[3:7])
    rows, cols = np.zeros((12, 13)), np.zeros((13, 12))
    rows[:3, :3], rows[3:6, 3:7], rows[6:, 7:] = np.eye(3), 4.0 * tq.T, np.eye(6)
    cols[:3, :3], cols[3:7, 3:6], cols[7:, 6:] = np.eye(3), tq, np.eye(6)
    Br = rows @ B13
    return rows @ A13 @ cols, Br, rows @ f0 - Br @ u


@pytest.mark.parametrize('buoyancy', [None, 300.0])
def test_error_state_jacobian_is_the_reduced_13_state_one(model, buoyancy):
    linearization = ErrorStateJacobian(model, buoyancy=buoyancy)
    rng = np.random.default_rng(23)
    for _ in range(50):
        x, u, d = random_state(rng, 2.0), rng.uniform(-25, 30, 8), rng.normal(size=6) * 5.0
        A, c = linearization(x, d)
        A_ref, B_ref, c_ref = error_state_reduction(model, x, u, d, buoyancy)
        assert A.shape == (12, 12) and c.shape == (12,)
        assert np.abs(A - A_ref).max() <= 1e-13 * np.abs(A_ref).max()
        assert np.abs(c - c_ref).max() <= 1e-13 * np.abs(c_ref).max()
        assert np.array_equal(linearization.B, B_ref)
        assert linearization.acceleration(x, d) == c.tolist()[6:]
    assert np.array_equal(linearization(x)[1], linearization(x, np.zeros(6))[1])
    with pytest.raises(ModelError):
        ErrorStateJacobian(model, buoyancy=lambda z: 300.0)
    with pytest.raises(ModelError):
        linearization(x[:12])


def test_coriolis_matrices_match_the_seed_expansion(model):
    """C_RB and C_A entry by entry as written out in seed §4.9 (SNAME added-mass derivatives, negative)."""
    u, v, w, p, q, r = nu = np.array([0.3, -0.2, 0.1, 0.05, -0.07, 0.02])
    m, (x, y, z), Ib = model.m, model.rg, model.I_b
    i1, i2, i3 = Ib[0] @ nu[3:], Ib[1] @ nu[3:], Ib[2] @ nu[3:]
    seed_rb = [
        [0, 0, 0, m * (y * q + z * r), m * (w - x * q), -m * (v + x * r)],
        [0, 0, 0, -m * (w + y * p), m * (x * p + z * r), m * (u - y * r)],
        [0, 0, 0, m * (v - z * p), -m * (u + z * q), m * (x * p + y * q)],
        [-m * (y * q + z * r), m * (w + y * p), -m * (v - z * p), 0, i3, -i2],
        [-m * (w - x * q), -m * (x * p + z * r), m * (u + z * q), -i3, 0, i1],
        [m * (v + x * r), -m * (u - y * r), -m * (x * p + y * q), i2, -i1, 0],
    ]
    np.testing.assert_allclose(C_RB(model, nu), seed_rb, atol=1e-14)
    Xu, Yv, Zw, Kp, Mq, Nr = -model.added  # SNAME signs
    seed_a = [
        [0, 0, 0, 0, -Zw * w, Yv * v],
        [0, 0, 0, Zw * w, 0, -Xu * u],
        [0, 0, 0, -Yv * v, Xu * u, 0],
        [0, -Zw * w, Yv * v, 0, -Nr * r, Mq * q],
        [Zw * w, 0, -Xu * u, Nr * r, 0, -Kp * p],
        [-Yv * v, Xu * u, 0, -Mq * q, Kp * p, 0],
    ]
    np.testing.assert_allclose(C_A(model, nu), seed_a, atol=1e-14)


def test_restoring_vector_matches_the_seed_quaternion_expansion(model):
    rng = np.random.default_rng(12)
    gr, mass, rv = model.gravity, model.m, model.rho * model.volume
    (g1, g2, g3), (b1, b2, b3) = model.rg, model.rb
    for _ in range(5):
        q = rng.normal(size=4)
        n, e1, e2, e3 = q = q / np.linalg.norm(q)
        a = 2 * e1**2 + 2 * e2**2 - 1
        bq = 2 * e2 * e3 + 2 * e1 * n
        c = 2 * e1 * e3 - 2 * e2 * n
        seed = [
            -2 * gr * (mass - rv) * (e1 * e3 - e2 * n),
            -2 * gr * (mass - rv) * (e2 * e3 + e1 * n),
            gr * (mass - rv) * a,
            g2 * gr * mass * a + g3 * gr * mass * bq - b2 * gr * rv * a - b3 * gr * rv * bq,
            b1 * gr * rv * a - g3 * gr * mass * c - g1 * gr * mass * a + b3 * gr * rv * c,
            g2 * gr * mass * c - g1 * gr * mass * bq + b1 * gr * rv * bq - b2 * gr * rv * c,
        ]
        np.testing.assert_allclose(g(model, q), seed, atol=1e-12)
