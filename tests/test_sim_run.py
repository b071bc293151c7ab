"""Closed-loop runs: the control node and the plant on one SimClock, with the issue's acceptance thresholds on the
full-length scenarios (disturbances and sensor noise on, default seed), the bag read back by the real rosbag,
determinism, and the ``python -m sim run`` command line."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import TopicMap
from sim.metrics import RunLog
from sim.report import PLOTS
from sim.runner import ClosedLoop, RunResult, run_scenario
from sim.scenario import load_scenario

CFG = load_vehicle('auv8')
TOPICS = TopicMap.default()


@pytest.fixture(scope='module')
def sim1(tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    out = tmp_path_factory.mktemp('sim1')
    return run_scenario(CFG, load_scenario('simulation1'), out / 'simulation1.bag')


@pytest.fixture(scope='module')
def station() -> RunResult:
    return run_scenario(CFG, load_scenario('station_keeping'))


@pytest.fixture(scope='module')
def prequal() -> RunResult:
    return run_scenario(CFG, load_scenario('prequalification'))


# -- acceptance (issue #4), full-length scenarios --------------------------------------------------------------
def test_simulation1_acceptance(sim1: RunResult):
    m = sim1.metrics
    assert m['disturbances'] is True and m['seed'] == 1 and m['duration_s'] == 45.0
    assert m['final_position_error_m'] <= 0.05
    assert m['final_attitude_error_deg'] <= 2.0
    assert m['rms_position_error_m'] <= 0.10
    assert m['max_thrust_violation_n'] == 0.0
    assert m['target_reached'] is True
    assert m['accepted'] is True
    # The run really moved: 1 m down, 2 m east, a quarter turn.
    x_end = sim1.log.x_truth[-1]
    assert x_end[1] == pytest.approx(2.0, abs=0.05) and x_end[2] == pytest.approx(1.0, abs=0.05)
    assert sim1.log.x_truth[0, 2] < 0.3  # started floating at the surface


def test_station_keeping_acceptance_with_the_current(station: RunResult):
    m = station.metrics
    assert np.linalg.norm(station.scenario.current_ned) == pytest.approx(0.1, abs=1e-6)
    assert m['disturbances'] is True
    assert m['final_position_error_m'] <= 0.03
    assert m['max_thrust_violation_n'] == 0.0
    # The current pushes: the thrusters hold against it (the mean commanded force is not zero).
    assert np.max(np.abs(np.mean(station.log.thrust[-100:], axis=0))) > 0.5


def test_prequalification_passes_the_gate_both_ways(prequal: RunResult):
    m = prequal.metrics
    crossings = m['gate_crossings']
    assert [c['direction'] for c in crossings] == ['forward', 'back']
    assert all(c['inside'] for c in crossings) and m['gate_passed_both_ways'] is True
    assert all(abs(c['offset_m']) <= 1.5 for c in crossings)
    assert m['rms_position_error_m'] <= 0.15
    assert m['max_thrust_violation_n'] == 0.0
    # It went around the pole: beyond it in x, on both sides of it in y.
    p = prequal.log.x_truth[:, :3]
    assert p[:, 0].max() > 20.5 and p[:, 1].min() < -1.0 and p[:, 1].max() > 1.0


def test_seed2021_profile_runs_simulation1_to_the_end():
    cfg = load_vehicle('auv8', profile='seed2021')
    assert (cfg.mpc.p, cfg.mpc.m, cfg.mpc.ts) == (4, 2, 0.25)
    r = run_scenario(cfg, load_scenario('simulation1'))
    m = r.metrics
    assert r.log.t_truth[-1] == pytest.approx(45.0)
    assert m['samples'] >= 170  # one reference per 0.25 s control step
    assert m['max_thrust_violation_n'] == 0.0
    assert np.all(np.isfinite(r.log.thrust)) and np.all(r.log.thrust <= 29.0) and np.all(r.log.thrust >= -24.0)
    assert m['final_position_error_m'] <= 0.10


# -- the loop itself ------------------------------------------------------------------------------------------
def test_the_plant_is_driven_by_the_exact_thrust_command():
    loop = ClosedLoop(CFG, load_scenario('simulation1').with_options(duration=4.0))
    result = loop.run()
    assert loop.thrust_commands == len(result.log.thrust) == 40
    assert np.array_equal(loop.u, result.log.thrust[-1])
    assert np.array_equal(loop.u, loop.node.thrust)
    # Not the rounded telemetry: the commands are not all integers.
    assert np.any(np.abs(result.log.thrust - np.rint(result.log.thrust)) > 1e-3)


def test_sensor_rates_in_the_loop(sim1: RunResult):
    loop = ClosedLoop(CFG, load_scenario('simulation1').with_options(duration=2.0))
    loop.run()
    counts = loop.sensors.counts
    assert (counts.imu, counts.dvl, counts.depth) == (201, 41, 41)  # ticks 0..200 at 100 Hz; 20 Hz; 20 Hz


def test_same_seed_same_run_other_seed_other_run():
    s = load_scenario('simulation1').with_options(duration=6.0)
    a, b = run_scenario(CFG, s), run_scenario(CFG, s)
    c = run_scenario(CFG, s.with_options(seed=2))
    assert np.array_equal(a.log.x_truth, b.log.x_truth) and np.array_equal(a.log.thrust, b.log.thrust)
    assert not np.array_equal(a.log.x_truth, c.log.x_truth)
    timing = {'realtime_factor', 'wall_s', 'mpc_solve_ms'}
    assert {k: v for k, v in a.metrics.items() if k not in timing} == {
        k: v for k, v in b.metrics.items() if k not in timing
    }


def test_no_disturbance_switch_changes_the_plant_forcing():
    s = load_scenario('station_keeping').with_options(duration=8.0)
    calm = ClosedLoop(CFG, s.with_options(disturbances=False))
    rough = ClosedLoop(CFG, s)
    assert calm.plant.disturbances is None and rough.plant.disturbances is not None
    calm.run()
    rough.run()
    assert np.all(calm.plant.last_disturbance == 0.0) and np.any(rough.plant.last_disturbance != 0.0)


# -- the bag, read back by the real ROS 1 rosbag -----------------------------------------------------------
ROSBAG_READER = textwrap.dedent(
    """
    import json, sys, collections
    import rosbag
    bag = rosbag.Bag(sys.argv[1])
    info = bag.get_type_and_topic_info()
    out = {'topics': {t: [v.msg_type, v.message_count] for t, v in info.topics.items()}}
    truth = [m for _, m, _ in bag.read_messages(topics=[sys.argv[2]])]
    out['truth_last'] = [truth[-1].pose.pose.position.y, truth[-1].pose.pose.position.z]
    imu = [m for _, m, _ in bag.read_messages(topics=[sys.argv[3]])]
    out['imu_first_stamp'] = imu[0].header.stamp.to_sec()
    out['duration'] = bag.get_end_time() - bag.get_start_time()
    print(json.dumps(out))
    """
)


def test_bag_is_read_by_real_rosbag_with_sonia_topics(sim1: RunResult, ros1: str):
    assert sim1.bag is not None and sim1.bag.exists()
    proc = subprocess.run(
        [ros1, '-c', ROSBAG_READER, str(sim1.bag), TOPICS.name('sim_truth'), TOPICS.name('imu')],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    topics = info['topics']
    expected = {
        'imu': 'sensor_msgs/Imu',
        'dvl': 'sonia_common/BodyVelocityDVL',
        'depth': 'std_msgs/Float32',
        'auv_states': 'nav_msgs/Odometry',
        'reference': 'nav_msgs/Odometry',
        'thrust_command': 'std_msgs/Float64MultiArray',
        'thruster_newton': 'std_msgs/Int8MultiArray',
        'thruster_pwm': 'std_msgs/UInt16MultiArray',
        'sim_truth': 'nav_msgs/Odometry',
        'set_mode': 'std_msgs/UInt8',
        'kill_switch': 'std_msgs/Bool',
        'multi_addpose': 'sonia_common/MultiAddPose',
        'controller_info': 'sonia_common/MpcInfo',
    }
    for key, typename in expected.items():
        assert topics[TOPICS.name(key)][0] == typename, key
    assert TOPICS.name('auv_states') == '/proc_nav/auv_states'
    count = {k: topics[TOPICS.name(k)][1] for k in ('imu', 'dvl', 'depth', 'sim_truth', 'thruster_pwm')}
    assert count == {'imu': 4501, 'dvl': 901, 'depth': 901, 'sim_truth': 2251, 'thruster_pwm': 450}
    assert info['truth_last'] == pytest.approx(list(sim1.log.x_truth[-1, 1:3]), abs=1e-9)
    assert info['duration'] == pytest.approx(45.0, abs=1e-6)


# -- command line ----------------------------------------------------------------------------------------------
def _sim(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'sim', 'run', *args], capture_output=True, text=True, timeout=300, check=False, cwd=cwd
    )


def test_cli_json_bag_plots_and_metrics_file(tmp_path: Path):
    out = tmp_path / 'run'
    proc = _sim('simulation1', '--vehicle', 'auv8', '--out', str(out), '--duration', '6', '--seed', '3', '--json')
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    m = json.loads(lines[0])
    for key in (
        'scenario', 'duration_s', 'rms_position_error_m', 'max_position_error_m', 'final_position_error_m',
        'rms_attitude_error_deg', 'final_attitude_error_deg', 'max_thrust_violation_n', 'max_velocity_violation',
        'target_reached', 'mpc_solve_ms', 'realtime_factor',
    ):  # fmt: skip
        assert key in m, key
    assert m['scenario'] == 'simulation1' and m['duration_s'] == 6.0 and m['seed'] == 3
    assert set(m['mpc_solve_ms']) >= {'p50', 'p99', 'max'} and m['mpc_solve_ms']['p50'] > 0
    assert json.loads((out / 'metrics.json').read_text()) == m
    assert (out / 'simulation1.bag').stat().st_size > 10_000
    assert m['plots'] == list(PLOTS)  # every closed-loop figure, listed in metrics.json
    for name in PLOTS:
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    assert not list(out.glob('.*.tmp'))


def test_cli_errors_are_one_line(tmp_path: Path):
    proc = _sim('no_such_scenario', '--out', str(tmp_path / 'x'))
    assert proc.returncode == 2 and 'unknown scenario' in proc.stderr and 'Traceback' not in proc.stderr
    proc = _sim('simulation1', '--vehicle', 'auv99', '--out', str(tmp_path / 'x'))
    assert proc.returncode == 2 and 'auv99' in proc.stderr and 'Traceback' not in proc.stderr
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: bad\nduration: 5\nmode: 10\nwaypoints: [{position: [0, 0, 1]}]\nnoise: {colour: 3}\n')
    proc = _sim(str(bad), '--out', str(tmp_path / 'x'))
    assert proc.returncode == 2 and 'colour' in proc.stderr and 'Traceback' not in proc.stderr
    assert list((tmp_path / 'x').iterdir()) == []  # no bag, not even a temporary one
    file_out = tmp_path / 'file'
    file_out.write_text('')
    proc = _sim('simulation1', '--out', str(file_out))
    assert proc.returncode == 2 and 'not a folder' in proc.stderr


@pytest.mark.slow
@pytest.mark.parametrize('seed', [2, 3, 4, 5, 6])
def test_acceptance_holds_for_other_seeds(seed: int):
    m = run_scenario(CFG, load_scenario('simulation1').with_options(seed=seed)).metrics
    assert m['final_position_error_m'] <= 0.05 and m['final_attitude_error_deg'] <= 2.0
    assert m['rms_position_error_m'] <= 0.10 and m['max_thrust_violation_n'] == 0.0
    m = run_scenario(CFG, load_scenario('station_keeping').with_options(seed=seed)).metrics
    assert m['final_position_error_m'] <= 0.03
    m = run_scenario(CFG, load_scenario('prequalification').with_options(seed=seed)).metrics
    assert m['gate_passed_both_ways'] is True and m['rms_position_error_m'] <= 0.15


def test_metrics_recomputed_from_the_bag_equal_the_live_ones(sim1: RunResult):
    from sim.metrics import Limits, compute_metrics

    log = _bag_log(sim1.bag)
    again = compute_metrics(log, Limits.from_mpc(CFG.mpc), 'simulation1', 45.0, gate=None, reference_lead_s=CFG.mpc.ts)
    live = {k: v for k, v in sim1.metrics.items() if k in again and k != 'realtime_factor'}
    assert {k: v for k, v in again.items() if k in live} == live
    assert np.array_equal(log.x_truth, sim1.log.x_truth)


def _bag_log(path: Path | None) -> RunLog:
    """The RunLog of a run's bag, read back with rosbags (not the project's reader)."""
    from rosbags.rosbag1 import Reader

    from proc_control.messages import default_types
    from sim.metrics import series_from_messages

    assert path is not None
    types = default_types()
    with Reader(path) as reader:
        messages = [
            (conn.topic, types.deserialize(raw, conn.msgtype), t_ns * 1e-9) for conn, t_ns, raw in reader.messages()
        ]
    return series_from_messages(messages, TOPICS)


def test_the_seed_figures_are_drawn_from_the_bag(sim1: RunResult, tmp_path: Path):
    """Figures 50–51 (the generated trajectory against the profile), Euler, body velocities, solve time, PWM:
    drawn from the bag read back, whose numbers are the live run's and within the vehicle's limits."""
    from proc_control.actuation import T200
    from sim.metrics import Limits
    from sim.report import FigureLimits, euler_deg, trajectory_series, write_plots

    log, ts = _bag_log(sim1.bag), CFG.mpc.ts
    fl = FigureLimits.from_config(CFG, sim1.scenario)
    names = ('trajectory', 'euler', 'velocity', 'solve_time', 'pwm')
    paths = write_plots(log, tmp_path, 's1', Limits.from_mpc(CFG.mpc), ts, sim1.scenario, figures=names,
                        figure_limits=fl)  # fmt: skip
    assert [p.name for p in paths] == [f'{n}.png' for n in names]
    assert all(p.read_bytes()[:4] == b'\x89PNG' and p.stat().st_size > 20_000 for p in paths)
    # the generated trajectory: the bag's is the live one; it ends at the last waypoint within the normal profile
    t, pos, vel, acc, rates = trajectory_series(log, ts)
    for a, b in zip((t, pos, vel, acc, rates), trajectory_series(sim1.log, ts), strict=True):
        assert np.array_equal(a, b)
    assert fl.linear_speed == 0.5 and fl.acceleration == 0.1 and fl.angular_speed == 0.5
    assert np.allclose(pos[-1], [0.0, 2.0, 1.0], atol=1e-6)
    assert 0.1 < np.max(np.abs(vel)) <= fl.linear_speed + 1e-6 and np.max(np.abs(rates)) <= fl.angular_speed + 1e-6
    assert 0.02 < np.max(np.abs(acc)) <= 1.1 * fl.acceleration  # central differences of the sampled spline
    assert abs(euler_deg(log.x_truth)[-1, 2] - 90.0) < 2.0  # the turn of simulation1, in degrees
    # PWM: what the T-200 table gives for each exact thrust command, inside [pwm_min, pwm_max]
    t200 = T200.from_power(CFG.power)
    assert log.pwm.shape == log.thrust.shape and len(log.pwm) > 400
    assert np.array_equal(log.pwm, np.array([t200.thrust_to_pwm(u) for u in log.thrust], dtype=float))
    assert fl.pwm_min <= log.pwm.min() < fl.pwm_neutral < log.pwm.max() <= fl.pwm_max
    # solve time: one per MPC step, as many as the metrics count
    assert len(log.solve_ms) == sim1.metrics['mpc_solve_ms']['count'] > 400 and np.all(log.solve_ms > 0)


def test_cli_check_exit_code_follows_the_acceptance(tmp_path: Path):
    text = (
        'name: strict\nduration: 4\nmode: 11\nstart: {position: [0, 0, 1]}\n'
        'waypoints: [{position: [0, 0, 1]}]\nacceptance: {final_position_error_m: %s}\n'
    )
    strict, lax = tmp_path / 'strict.yaml', tmp_path / 'lax.yaml'
    strict.write_text(text % '0.0')
    lax.write_text(text % '1.0')
    proc = _sim(str(strict), '--out', str(tmp_path / 's'), '--no-plots', '--check')
    assert proc.returncode == 1 and '[FAIL] final_position_error_m' in proc.stdout
    proc = _sim(str(lax), '--out', str(tmp_path / 'l'), '--no-plots', '--check')
    assert proc.returncode == 0 and '[pass] final_position_error_m' in proc.stdout
    assert not (tmp_path / 'l' / 'position.png').exists()
