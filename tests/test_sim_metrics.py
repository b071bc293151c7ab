"""Metrics on synthetic runs with known answers: tracking errors, thrust and velocity violations, gate crossings,
solve-time statistics, and the same numbers from the live bus and from messages read back."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import Bus, SimClock, TopicMap, default_types
from proc_control.messages.convert import header, quat_to_ros
from proc_control.model.quaternion import quat_from_euler
from sim.metrics import (
    Limits,
    LogCollector,
    MetricsError,
    RunLog,
    check_acceptance,
    compute_metrics,
    gate_crossings,
    series_from_messages,
    thrust_violation,
    tracking_errors,
    velocity_violation,
)
from sim.scenario import Gate

CFG = load_vehicle('auv8')
LIMITS = Limits.from_mpc(CFG.mpc)


def _states(t: np.ndarray, pos: np.ndarray, yaw_deg: np.ndarray, nu: np.ndarray | None = None) -> np.ndarray:
    x = np.zeros((len(t), 13))
    x[:, 0:3] = pos
    x[:, 3:7] = [quat_from_euler(0.0, 0.0, math.radians(y)) for y in yaw_deg]
    if nu is not None:
        x[:, 7:13] = nu
    return x


def _log(offset=(0.0, 0.0, 0.0), yaw_offset=0.0, thrust=None, nu=None) -> RunLog:
    t_truth = np.arange(0.0, 10.0 + 1e-9, 0.02)
    t_ref = np.arange(0.0, 10.0 + 1e-9, 0.1)
    ref_pos = np.column_stack([0.1 * t_ref, np.zeros_like(t_ref), np.ones_like(t_ref)])
    true_pos = np.column_stack([0.1 * t_truth, np.zeros_like(t_truth), np.ones_like(t_truth)]) + offset
    x_ref = _states(t_ref, ref_pos, 9.0 * t_ref)
    x_truth = _states(t_truth, true_pos, 9.0 * t_truth + yaw_offset, nu)
    thrust = np.zeros((len(t_ref), 8)) if thrust is None else thrust
    return RunLog(t_truth=t_truth, x_truth=x_truth, t_ref=t_ref, x_ref=x_ref, t_thrust=t_ref, thrust=thrust)


def test_perfect_tracking_gives_zero_errors():
    m = compute_metrics(_log(), LIMITS, 'synthetic', 10.0)
    for key in ('rms_position_error_m', 'max_position_error_m', 'final_position_error_m'):
        assert m[key] == pytest.approx(0.0, abs=1e-9)
    assert m['rms_attitude_error_deg'] == pytest.approx(0.0, abs=1e-5)
    assert m['max_thrust_violation_n'] == 0.0 and m['max_velocity_violation'] == 0.0
    assert m['samples'] == 101
    json.dumps(m, allow_nan=False)


def test_constant_offsets_are_measured_exactly():
    m = compute_metrics(_log(offset=(0.03, -0.04, 0.0), yaw_offset=1.5), LIMITS, 'synthetic', 10.0)
    assert m['rms_position_error_m'] == pytest.approx(0.05, abs=1e-9)
    assert m['final_position_error_m'] == pytest.approx(0.05, abs=1e-9)
    assert m['rms_attitude_error_deg'] == pytest.approx(1.5, abs=1e-4)
    assert m['final_attitude_error_deg'] == pytest.approx(1.5, abs=1e-4)


def test_truth_is_interpolated_at_the_reference_times():
    log = _log()
    # Shift the truth grid by half a sample: linear motion, so interpolation keeps the error at zero.
    shifted = RunLog(
        t_truth=log.t_truth + 0.01,
        x_truth=log.x_truth + np.r_[0.001, np.zeros(12)],
        t_ref=log.t_ref[1:-1],
        x_ref=log.x_ref[1:-1],
    )
    _, e_pos, _ = tracking_errors(shifted)
    assert np.max(e_pos) == pytest.approx(0.0, abs=1e-9)


def test_rms_max_final_differ_for_a_transient():
    log = _log()
    x_truth = log.x_truth.copy()
    x_truth[:, 2] += 0.2 * np.exp(-log.t_truth)  # a decaying depth error: max at start, ~0 at the end
    m = compute_metrics(RunLog(log.t_truth, x_truth, log.t_ref, log.x_ref), LIMITS, 's', 10.0)
    assert m['max_position_error_m'] == pytest.approx(0.2, abs=1e-6)
    assert m['final_position_error_m'] == pytest.approx(0.2 * math.exp(-10), abs=1e-6)
    expected = math.sqrt(np.mean((0.2 * np.exp(-log.t_ref)) ** 2))
    assert m['rms_position_error_m'] == pytest.approx(expected, abs=1e-5)


def test_attitude_error_has_no_unwinding():
    log = _log()
    flipped = RunLog(log.t_truth, log.x_truth * np.r_[1, 1, 1, -1, -1, -1, -1, np.ones(6)], log.t_ref, log.x_ref)
    _, _, e_att = tracking_errors(flipped)  # −q is the same attitude
    assert np.max(e_att) == pytest.approx(0.0, abs=1e-5)
    t = np.array([0.0, 1.0])
    a = _states(t, np.zeros((2, 3)), np.array([179.0, 179.0]))
    b = _states(t, np.zeros((2, 3)), np.array([-179.0, -179.0]))
    _, _, e_att = tracking_errors(RunLog(t, a, t, b))
    assert e_att == pytest.approx([2.0, 2.0], abs=1e-6)


def test_thrust_violation_in_newtons():
    assert thrust_violation(np.array([[30.0, -25.0]]), -25.0, 30.0) == 0.0
    assert thrust_violation(np.array([[30.5, 0.0], [0.0, -26.25]]), -25.0, 30.0) == pytest.approx(1.25)
    assert thrust_violation(np.array([[np.nan]]), -25.0, 30.0) == math.inf
    thrust = np.zeros((101, 8))
    thrust[50, 3] = 31.0
    assert compute_metrics(_log(thrust=thrust), LIMITS, 's', 10.0)['max_thrust_violation_n'] == pytest.approx(1.0)


def test_velocity_violation_is_relative_to_the_soft_limits():
    x = np.zeros((3, 13))
    x[0, 7] = 0.9
    x[1, 12] = -0.19
    assert velocity_violation(x, 1.0, 0.2) == 0.0
    x[2, 8] = -1.1  # 10 % above 1 m/s
    assert velocity_violation(x, 1.0, 0.2) == pytest.approx(0.1)
    x[2, 11] = 0.25  # 25 % above 0.2 rad/s
    assert velocity_violation(x, 1.0, 0.2) == pytest.approx(0.25)


def test_gate_crossings_both_ways():
    # Out along y = 0.5 through x = 10, around, back along y = -1.0: both inside a 3 m gate.
    t = np.linspace(0.0, 40.0, 401)
    x = np.where(t <= 20, t, 40 - t)
    y = np.where(t <= 20, 0.5, -1.0)
    pos = np.column_stack([x, y, np.full_like(t, 1.2)])
    crossings = gate_crossings(t, pos, np.array([10.0, 0.0, 1.0]), 3.0)
    assert [c.direction for c in crossings] == [1, -1]
    assert crossings[0].t == pytest.approx(10.0) and crossings[1].t == pytest.approx(30.0)
    assert crossings[0].offset_m == pytest.approx(0.5) and crossings[1].offset_m == pytest.approx(-1.0)
    assert all(c.inside for c in crossings)
    assert crossings[0].depth_m == pytest.approx(1.2)
    # A 1.5 m gate: the return at −1.0 m passes outside; a height check catches a too-deep pass.
    assert [c.inside for c in gate_crossings(t, pos, np.array([10.0, 0.0, 1.0]), 1.5)] == [True, False]
    assert [c.inside for c in gate_crossings(t, pos, np.array([10.0, 0.0, 1.0]), 3.0, height=0.2)] == [False, False]


def test_gate_crossing_interpolates_between_samples_and_counts_touching_once():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    pos = np.array([[9.0, 0.0, 1.0], [10.0, 1.0, 1.0], [10.0, 1.0, 1.0], [12.0, 2.0, 1.0]])
    crossings = gate_crossings(t, pos, np.array([10.0, 0.0, 1.0]), 3.0)
    assert len(crossings) == 1 and crossings[0].t == pytest.approx(1.0)
    t = np.array([0.0, 1.0])
    pos = np.array([[9.0, -2.0, 1.0], [11.0, 0.0, 1.0]])
    (c,) = gate_crossings(t, pos, np.array([10.0, 0.0, 1.0]), 3.0)
    assert c.t == pytest.approx(0.5) and c.offset_m == pytest.approx(-1.0)
    # Touching the plane and turning back is not a crossing.
    pos = np.array([[9.0, 0.0, 1.0], [10.0, 0.0, 1.0], [9.0, 0.0, 1.0]])
    assert gate_crossings(np.arange(3.0), pos, np.array([10.0, 0.0, 1.0]), 3.0) == []


def test_metrics_report_the_gate():
    t = np.linspace(0.0, 40.0, 401)
    x = np.where(t <= 20, t, 40 - t)
    pos = np.column_stack([x, np.zeros_like(t), np.ones_like(t)])
    xs = _states(t, pos, np.zeros_like(t))
    log = RunLog(t_truth=t, x_truth=xs, t_ref=t[::10], x_ref=xs[::10])
    m = compute_metrics(log, LIMITS, 'gate', 40.0, gate=Gate(np.array([10.0, 0.0, 1.0]), 3.0))
    assert m['gate_passed_both_ways'] is True
    assert [c['direction'] for c in m['gate_crossings']] == ['forward', 'back']
    one_way = RunLog(t_truth=t[:150], x_truth=xs[:150], t_ref=t[:150:10], x_ref=xs[:150:10])
    assert (
        compute_metrics(one_way, LIMITS, 'gate', 15.0, gate=Gate(np.array([10.0, 0, 1]), 3.0))['gate_passed_both_ways']
        is False
    )


def test_solve_time_statistics_and_target_reached():
    log = _log()
    solve = np.arange(1.0, 101.0)  # 1..100 ms
    full = RunLog(
        log.t_truth, log.x_truth, log.t_ref, log.x_ref,
        t_solve=np.arange(100) * 0.1, solve_ms=solve,
        t_target=np.array([1.0, 5.0, 6.0]), target=np.array([False, True, True]),
    )  # fmt: skip
    m = compute_metrics(full, LIMITS, 's', 10.0, realtime_factor=42.123)
    assert m['mpc_solve_ms']['p50'] == pytest.approx(50.5)
    assert m['mpc_solve_ms']['p99'] == pytest.approx(99.01)
    assert m['mpc_solve_ms']['max'] == 100.0
    assert m['target_reached'] is True and m['target_reached_t'] == 5.0
    assert m['realtime_factor'] == 42.12
    m = compute_metrics(_log(), LIMITS, 's', 10.0)
    assert m['mpc_solve_ms']['p50'] is None and m['target_reached'] is False and m['target_reached_t'] is None
    json.dumps(m, allow_nan=False)


def test_missing_data_is_an_error():
    log = _log()
    with pytest.raises(MetricsError, match='no reference'):
        tracking_errors(RunLog(log.t_truth, log.x_truth))
    with pytest.raises(MetricsError, match='no true state'):
        tracking_errors(RunLog(t_ref=log.t_ref, x_ref=log.x_ref))


def test_acceptance_checks():
    metrics = {'final_position_error_m': 0.04, 'rms_position_error_m': 0.2, 'gate_passed_both_ways': True}
    checks = check_acceptance(
        metrics, {'final_position_error_m': 0.05, 'rms_position_error_m': 0.15, 'gate_passed_both_ways': True}
    )
    assert {k: c['passed'] for k, c in checks.items()} == {
        'final_position_error_m': True,
        'rms_position_error_m': False,
        'gate_passed_both_ways': True,
    }
    assert check_acceptance({}, {'final_position_error_m': 0.05})['final_position_error_m']['passed'] is False


def _odometry(types, t, x):
    return types.new(
        'nav_msgs/Odometry',
        header=header(types, t, 'ned'),
        pose=types.new(
            'geometry_msgs/PoseWithCovariance',
            pose=types.new(
                'geometry_msgs/Pose',
                position=types.new('geometry_msgs/Point', x=x[0], y=x[1], z=x[2]),
                orientation=quat_to_ros(types, x[3:7]),
            ),
        ),
    )


def test_collector_from_the_bus_equals_messages_read_back():
    types = default_types()
    topics = TopicMap.default()
    clock = SimClock(0.0)
    bus = Bus(types, clock)
    collector = LogCollector(topics)
    raw = []
    bus.add_tap(collector.add)
    bus.add_tap(lambda env: raw.append((env.topic, types.serialize(env.msg), env.typename, env.t)))
    truth = bus.advertise(topics.name('sim_truth'), 'nav_msgs/Odometry')
    ref = bus.advertise(topics.name('reference'), 'nav_msgs/Odometry')
    thrust = bus.advertise(topics.name('thrust_command'), 'std_msgs/Float64MultiArray')
    solve = bus.advertise(topics.name('mpc_solve_time'), 'std_msgs/Float32')
    log = _log(offset=(0.01, 0.0, 0.0))
    for t, x in zip(log.t_truth, log.x_truth, strict=True):
        clock.set(t)
        truth.publish(_odometry(types, t, x))
        k = round(t / 0.1, 9)
        if k == int(k):
            ref.publish(_odometry(types, t, log.x_ref[int(k)]))
            thrust.publish(types.new('std_msgs/Float64MultiArray', data=np.full(8, 1.5)))
            solve.publish(types.new('std_msgs/Float32', data=2.5))
    live = compute_metrics(collector.log(), LIMITS, 's', 10.0)
    back = series_from_messages((topic, types.deserialize(b, tn), t) for topic, b, tn, t in raw)
    assert compute_metrics(back, LIMITS, 's', 10.0) == live
    assert live['final_position_error_m'] == pytest.approx(0.01, abs=1e-9)
    assert live['mpc_solve_ms']['p50'] == 2.5 and live['samples'] == 101


def test_reference_lead_compares_the_row_with_the_truth_one_step_later():
    # The node publishes at t the MPC's target for t + Ts: a vehicle exactly on that schedule has zero error
    # with the lead, and a lag error v·Ts without it.
    t_truth = np.arange(0.0, 10.0 + 1e-9, 0.02)
    t_ref = np.arange(0.0, 9.9 + 1e-9, 0.1)
    speed, ts = 0.3, 0.1
    x_truth = _states(t_truth, np.column_stack([speed * t_truth, 0 * t_truth, 1 + 0 * t_truth]), 0 * t_truth)
    x_ref = _states(t_ref, np.column_stack([speed * (t_ref + ts), 0 * t_ref, 1 + 0 * t_ref]), 0 * t_ref)
    log = RunLog(t_truth=t_truth, x_truth=x_truth, t_ref=t_ref, x_ref=x_ref)
    assert compute_metrics(log, LIMITS, 's', 10.0, reference_lead_s=ts)['max_position_error_m'] == pytest.approx(0)
    assert compute_metrics(log, LIMITS, 's', 10.0)['rms_position_error_m'] == pytest.approx(speed * ts, abs=1e-9)
    # A row whose target time is after the last truth sample is dropped.
    late = RunLog(t_truth=t_truth, x_truth=x_truth, t_ref=np.r_[t_ref, 9.95], x_ref=np.vstack([x_ref, x_ref[-1]]))
    assert compute_metrics(late, LIMITS, 's', 10.0, reference_lead_s=ts)['samples'] == len(t_ref)


def test_navigation_error_is_estimate_against_truth():
    log = _log()
    est = log.x_truth[::5].copy()
    est[:, 0] += np.linspace(0.0, 0.06, len(est))  # a dead-reckoning drift of 6 cm at the end
    drifted = RunLog(log.t_truth, log.x_truth, log.t_ref, log.x_ref, t_est=log.t_truth[::5], x_est=est)
    m = compute_metrics(drifted, LIMITS, 's', 10.0)
    assert m['final_navigation_error_m'] == pytest.approx(0.06, abs=1e-9)
    assert compute_metrics(log, LIMITS, 's', 10.0)['final_navigation_error_m'] is None
