"""MPC controller (issue 4, controller half): closed loop with the model's RK4 as the plant, solver hygiene,
failure handling, attitude without unwinding, offset-free tracking."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from proc_control.config import Gains, load_vehicle
from proc_control.model import attitude_error_angle, euler_from_quat, quat_from_euler, rk4_step
from proc_control.mpc import MpcController, MpcError, MpcResult, MpcStatus


def rest(z: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    x = np.zeros(13)
    x[2] = z
    x[3:7] = quat_from_euler(0.0, 0.0, yaw)
    return x


def setpoint(pos, yaw: float) -> np.ndarray:
    r = np.zeros(13)
    r[:3] = pos
    r[3:7] = quat_from_euler(0.0, 0.0, yaw)
    return r


def test_step_returns_bounded_result(cfg, model):
    mpc = MpcController(cfg, model)
    res = mpc.step(rest(), np.tile(setpoint([0.0, 0.0, 1.0], 0.0), (cfg.mpc.p, 1)))
    assert isinstance(res, MpcResult)
    assert res.ok and res.status in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE)
    assert res.thrust.shape == (8,)
    assert np.all(np.isfinite(res.thrust))
    assert np.all(res.thrust >= cfg.mpc.tmin) and np.all(res.thrust <= cfg.mpc.tmax)
    assert res.predicted is not None and res.predicted.shape == (cfg.mpc.p, 13)
    # going down: the net vertical force of the command is downwards (+z body, NED)
    assert (model.T @ res.thrust)[2] > 0.0


def run_closed_loop(mpc, model, x, reference, seconds, tau_ext=None):
    """Plant = the model's RK4 at the controller's Ts. Returns the final state and the history of (x, result)."""
    history = []
    for _ in range(round(seconds / mpc.ts)):
        res = mpc.step(x, reference)
        history.append((x, res))
        x = rk4_step(model, x, res.thrust, mpc.ts, tau_ext=tau_ext)
    return x, history


def yaw_travelled(history, x_final) -> float:
    """Yaw actually travelled (deg), from the unwrapped yaw of the sampled states."""
    yaws = [euler_from_quat(xs[3:7])[2] for xs, _ in history] + [euler_from_quat(x_final[3:7])[2]]
    unwrapped = np.unwrap(yaws)
    return float(np.degrees(unwrapped[-1] - unwrapped[0]))


def bounded(res, cfg) -> bool:
    t = res.thrust
    return bool(np.all(np.isfinite(t)) and np.all(t >= cfg.mpc.tmin) and np.all(t <= cfg.mpc.tmax))


def test_closed_loop_reaches_depth_yaw_and_forward_target(cfg, model):
    # 1 m down, 90° yaw, 2 m forward (seed §10.1 as one set point): within 2 cm and 1° after 10 s, then settled
    mpc = MpcController(cfg, model)
    target = setpoint([2.0, 0.0, 1.0], np.pi / 2)
    x, hist = run_closed_loop(mpc, model, rest(), target, 20.0)
    assert all(bounded(r, cfg) and r.ok for _, r in hist)
    inside = [
        np.linalg.norm(xs[:3] - target[:3]) < 0.02 and attitude_error_angle(xs[3:7], target[3:7]) < np.radians(1.0)
        for xs, _ in hist
    ]
    first = next(i for i in range(len(inside)) if all(inside[i:]))
    assert first * mpc.ts <= 10.0
    assert np.linalg.norm(x[:3] - target[:3]) < 1e-3
    assert attitude_error_angle(x[3:7], target[3:7]) < np.radians(0.05)
    # soft velocity limits hold (slack penalty) up to a few percent; the angular one within 10 %: stage 1 is
    # bounded by its free response only (controller step 4), measured 0.215 rad/s for 0.2 on this 90° yaw step
    vel = np.array([xs[7:] for xs, _ in hist])
    assert np.max(np.abs(vel[:, :3])) < cfg.mpc.max_linear_velocity * 1.05
    assert np.max(np.abs(vel[:, 3:])) < cfg.mpc.max_angular_velocity * 1.10


@pytest.mark.parametrize('target_deg', [179.0, -179.0])
def test_yaw_near_180_takes_the_short_way(cfg, model, target_deg):
    mpc = MpcController(cfg, model)
    target = setpoint([0.0, 0.0, 0.0], np.radians(target_deg))
    x, hist = run_closed_loop(mpc, model, rest(), target, 25.0)
    turned = yaw_travelled(hist, x)
    assert np.sign(turned) == np.sign(target_deg)
    assert abs(turned) == pytest.approx(179.0, abs=0.5)
    assert attitude_error_angle(x[3:7], target[3:7]) < np.radians(0.5)


def test_crossing_180_does_not_unwind(cfg, model):
    # at +179°, a target at −179° is 2° away through ±180°, not 358° back
    mpc = MpcController(cfg, model)
    target = setpoint([0.0, 0.0, 0.0], np.radians(-179.0))
    x, hist = run_closed_loop(mpc, model, rest(yaw=np.radians(179.0)), target, 8.0)
    turned = yaw_travelled(hist, x)
    assert turned == pytest.approx(2.0, abs=0.1)
    assert attitude_error_angle(x[3:7], target[3:7]) < np.radians(0.1)


def test_q_and_minus_q_give_the_same_command(cfg, model):
    x = rest(z=0.3, yaw=0.7)
    x[7:] = [0.2, -0.1, 0.05, 0.01, -0.02, 0.05]
    target = setpoint([1.0, 0.5, 1.0], -2.5)
    a = MpcController(cfg, model).step(x, target)
    x_neg, target_neg = x.copy(), target.copy()
    x_neg[3:7] *= -1.0
    target_neg[3:7] *= -1.0
    b = MpcController(cfg, model).step(x_neg, target)
    c = MpcController(cfg, model).step(x, target_neg)
    assert a.ok and b.ok and c.ok
    np.testing.assert_allclose(b.thrust, a.thrust, atol=1e-9)
    np.testing.assert_allclose(c.thrust, a.thrust, atol=1e-9)
    assert np.abs(a.thrust).max() > 1.0  # a real command, not a trivial zero


def test_constant_disturbance_leaves_no_offset(cfg, model):
    tau = np.array([2.0, 0.0, 5.0, 0.0, 0.0, 0.0])  # 2 N surge + 5 N heave, body frame
    target = setpoint([0.0, 0.0, 1.0], 0.0)
    x0 = rest(z=1.0)
    mpc = MpcController(cfg, model)
    x, _ = run_closed_loop(mpc, model, x0, target, 30.0, tau_ext=tau)
    assert np.linalg.norm(x[:3] - target[:3]) < 0.01
    assert np.linalg.norm(x[:3] - target[:3]) < 1e-4  # in fact exact: the model is the plant
    np.testing.assert_allclose(mpc.disturbance, tau, atol=0.05)
    # without the estimate the same weights leave a visible offset: the estimate is what removes it
    plain = MpcController(cfg, model, disturbance_time_constant=None)
    x, _ = run_closed_loop(plain, model, x0, target, 30.0, tau_ext=tau)
    assert np.linalg.norm(x[:3] - target[:3]) > 0.01


def test_gains_change_at_run_time_without_rebuilding(cfg, model):
    x = rest(z=0.5)
    target = setpoint([1.0, 0.0, 1.0], 0.5)
    mpc = MpcController(cfg, model)
    solver, inner = mpc.solver, mpc.solver._solver
    first = mpc.step(x, target)
    mpc.reset()
    changed = mpc.step(x, target, gains=cfg.mpc.gains['c10'])
    assert mpc.solver is solver and mpc.solver._solver is inner
    assert mpc.gains is cfg.mpc.gains['c10']
    assert np.abs(changed.thrust - first.thrust).max() > 0.5
    # the same command as a controller built with those gains
    fresh = MpcController(cfg, model, gains=cfg.mpc.gains['c10']).step(x, target)
    np.testing.assert_allclose(changed.thrust, fresh.thrust, atol=0.05)
    # gains=None keeps the current set
    mpc.step(x, target)
    assert mpc.gains is cfg.mpc.gains['c10']


def test_non_finite_state_reuses_plan_then_zero_thrust(cfg, model):
    mpc = MpcController(cfg, model)
    target = setpoint([1.0, 0.0, 1.0], 0.3)
    x, hist = run_closed_loop(mpc, model, rest(), target, 1.0)
    last = hist[-1][1].thrust
    assert np.abs(last).max() > 0.5
    bad = x.copy()
    bad[8] = np.nan
    n = cfg.mpc.max_failures
    for i in range(1, n):
        res = mpc.step(bad, target)
        assert not res.ok and res.status == MpcStatus.NON_FINITE and res.failures == i
        np.testing.assert_array_equal(res.thrust, last)  # m = 1: the shifted plan holds the same move
        assert res.predicted is None
    res = mpc.step(bad, target)
    assert res.status == MpcStatus.ZERO_THRUST and res.failures == n and not res.ok
    np.testing.assert_array_equal(res.thrust, np.zeros(8))
    res = mpc.step(x, target)
    assert res.ok and res.failures == 0 and bounded(res, cfg)


def test_iteration_limit_is_a_failure_with_the_plan_reused(model):
    cfg2021 = load_vehicle('auv8', profile='seed2021')  # m = 2: the shift is visible
    mpc = MpcController(cfg2021, model)
    target = setpoint([1.0, 0.0, 1.0], 0.3)
    good = mpc.step(rest(), target)
    plan = mpc.plan
    assert good.ok and plan.shape == (4, 8)
    assert np.abs(plan[1] - plan[0]).max() > 0.1
    mpc.solver.update_settings(max_iter=1)
    res = mpc.step(rest(z=0.2), setpoint([-1.0, 1.0, 0.5], -1.0))
    assert res.status == MpcStatus.MAX_ITERATIONS and not res.ok and res.failures == 1
    np.testing.assert_allclose(res.thrust, plan[1])
    mpc.solver.update_settings(max_iter=4000)
    assert mpc.step(rest(z=0.2), target).ok


def test_bad_inputs_raise_clear_errors(cfg, model):
    mpc = MpcController(cfg, model)
    with pytest.raises(MpcError, match='x: expected shape'):
        mpc.step(np.zeros(12), setpoint([0, 0, 0], 0))
    with pytest.raises(MpcError, match='reference'):
        mpc.step(rest(), np.zeros((3, 12)))
    with pytest.raises(MpcError, match='gains.ov'):
        mpc.set_gains(Gains(ov=np.ones(12), mv=np.ones(8), mvr=np.ones(8)))
    with pytest.raises(MpcError, match='gains.mvr'):
        mpc.set_gains(Gains(ov=np.ones(13), mv=np.ones(8), mvr=-np.ones(8)))
    # a zero quaternion is bad data, not a crash
    zero_q = rest()
    zero_q[3:7] = 0.0
    res = mpc.step(zero_q, setpoint([0, 0, 0], 0))
    assert res.status == MpcStatus.NON_FINITE and bounded(res, cfg)
    bad_ref = setpoint([0, 0, 1], 0)
    bad_ref[0] = np.inf
    res = mpc.step(rest(), bad_ref)
    assert res.status == MpcStatus.NON_FINITE and bounded(res, cfg) and res.failures == 2


def test_status_values_fit_mpcinfo_int8():
    assert all(-128 <= s.value <= 127 for s in MpcStatus)
    assert len({s.value for s in MpcStatus}) == len(MpcStatus)


def test_seed2021_profile_runs(model):
    cfg2021 = load_vehicle('auv8', profile='seed2021')
    mpc = MpcController(cfg2021, model)
    assert (mpc.p, mpc.m, mpc.ts) == (4, 2, 0.25)
    target = setpoint([2.0, 0.0, 1.0], np.pi / 2)
    x, hist = run_closed_loop(mpc, model, rest(), target, 30.0)
    assert all(bounded(r, cfg2021) and r.ok for _, r in hist)
    assert max(np.abs(r.thrust).max() for _, r in hist) > 5.0
    assert all(np.all(r.thrust >= -24.0) and np.all(r.thrust <= 29.0) for _, r in hist)
    assert np.linalg.norm(x[:3] - target[:3]) < 0.02
    assert attitude_error_angle(x[3:7], target[3:7]) < np.radians(1.0)


quat_component = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    position=st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3),
    quat=st.lists(quat_component, min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 1e-3),
    nu=st.lists(st.floats(-20.0, 20.0), min_size=6, max_size=6),
    target=st.lists(st.floats(-50.0, 50.0), min_size=3, max_size=3),
    yaw=st.floats(-np.pi, np.pi),
    steps=st.integers(1, 3),
)
def test_command_is_finite_and_bounded_for_random_states(cfg, model, position, quat, nu, target, yaw, steps):
    mpc = MpcController(cfg, model)
    x = np.concatenate([position, quat, nu])
    ref = setpoint(target, yaw)
    for _ in range(steps):
        res = mpc.step(x, ref)
        assert bounded(res, cfg)
        x = x.copy()
        x[7:] *= 0.5


def test_zoh_matches_scipy_expm_and_integrates_an_affine_model():
    from scipy.linalg import expm

    from proc_control.mpc.discretize import expm_taylor, zoh

    rng = np.random.default_rng(4)
    for scale in (0.01, 0.3, 2.0, 20.0):
        M = rng.standard_normal((21, 21)) * scale
        ref = expm(M)
        assert np.abs(expm_taylor(M) - ref).max() <= 1e-11 * max(1.0, np.abs(ref).max())
    # ẋ = -x + u + 1 from 0 with u = 2 over 0.5 s: x = 3·(1 − e^(−0.5))
    Ad, Bd, cd = zoh(np.array([[-1.0]]), np.array([[1.0]]), np.array([1.0]), 0.5)
    assert (Ad @ [0.0] + Bd @ [2.0] + cd)[0] == pytest.approx(3.0 * (1.0 - np.exp(-0.5)), rel=1e-13)


def test_quaternion_weights_keep_sonias_meaning():
    # Σ wᵢ²·(qᵢ − q_ref,ᵢ)² of SONIA's cost equals φ_eᵀ·Q·φ_e to second order, for unequal weights (c10) too
    from proc_control.model import quat_from_rotvec, quat_mul
    from proc_control.mpc.attitude import attitude_weights

    rng = np.random.default_rng(7)
    for w in (np.array([30.0, 45.0, 45.0, 45.0]), np.array([90.0] * 4)):
        for _ in range(5):
            q_ref = quat_from_euler(*rng.uniform(-1.0, 1.0, 3))
            phi = rng.standard_normal(3) * 1e-3
            q = quat_mul(q_ref, quat_from_rotvec(phi))
            sonia = float(np.sum(w**2 * (q - q_ref) ** 2))
            Q = attitude_weights(w, q_ref[None, :])[0]
            assert float(phi @ Q @ phi) == pytest.approx(sonia, rel=1e-3)


def test_velocity_gains_c19_track_a_velocity_under_disturbance(cfg, model):
    # SpaceNav mode: weights on u..r only; 0.3 m/s surge held exactly despite a 5 N surge disturbance
    mpc = MpcController(cfg, model, gains=cfg.mpc.gains['c19'])
    ref = setpoint([0.0, 0.0, 1.0], 0.0)
    ref[7] = 0.3
    x, _ = run_closed_loop(mpc, model, rest(z=1.0), ref, 25.0, tau_ext=[-5.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert x[7] == pytest.approx(0.3, abs=1e-3)
    assert np.abs(x[8:]).max() < 1e-3


def test_a_reference_at_the_velocity_limit_leaves_room_to_recover_a_lag(cfg, model):
    # simulation1's turn: the trajectory is planned at max_angular_velocity; 3° behind it the plan may turn up to
    # 1.1 x the reference's rate to catch up (controller step 4), not faster (with a bound of 0.2 the vehicle lagged)
    def state(yaw: float, r: float) -> np.ndarray:
        x = rest(1.0, yaw)
        x[12] = r
        return x

    w = cfg.mpc.max_angular_velocity
    mpc = MpcController(cfg, model, gains=cfg.mpc.gains['c10'], disturbance_time_constant=None)
    reference = np.array([state(np.radians(3.0) + w * cfg.mpc.ts * k, w) for k in range(1, cfg.mpc.p + 1)])
    res = mpc.step(state(0.0, 0.95 * w), reference)
    assert res.ok and res.predicted is not None
    assert 1.05 * w < np.max(res.predicted[:, 12]) <= 1.1 * w + 1e-3
