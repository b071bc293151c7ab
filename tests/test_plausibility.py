"""Issue 19 item 1 (and the VN-100 part of item 7): finite but absurd values never steer the vehicle.

Each defect is driven through the bus: at the driver edge (real decoder bytes -> SensorDriver -> bus) and at the
node's inputs, with the closed loop of the simulator (plant, emulated sensors, node on one SimClock) holding a pose
in station keeping. The IMU-rate attack through a real rosmaster and rospy peer is in test_plausibility_ros1.py.
"""

from __future__ import annotations

import json
import logging
import math
import time

import jsonschema
import numpy as np
import pytest

from conftest import ROOT
from drivers import pathfinder as pf
from drivers import vn100
from drivers.adapters import SensorDriver
from drivers.bus_messages import depth_message, dvl_message, imu_message
from drivers.depth import DepthDecoder
from drivers.framing import decode_all
from drivers.pathfinder import PathfinderDecoder
from drivers.vn100 import Vn100Decoder
from proc_control.config import ConfigError, load_vehicle
from proc_control.limits import DEFAULT_LIMITS, Limits, LimitsError, check_imu
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types
from sim.runner import ClosedLoop
from sim.scenario import load_scenario

TYPES = default_types()
TOPICS = TopicMap.default()
CFG = load_vehicle('auv8')


# ---- configuration -------------------------------------------------------------------------------------------
def test_limits_come_from_the_vehicle_file_with_cited_defaults(tmp_path) -> None:
    assert CFG.limits.angular_rate == pytest.approx(math.radians(2000.0))  # VN-100 gyro range
    assert CFG.limits.acceleration == pytest.approx(16 * 9.80665)  # VN-100 accelerometer range
    assert CFG.limits.dvl_speed == 10.0
    cfg = load_vehicle('auv8', overrides={'limits': {'angular_rate': 5.0, 'depth_max': 20.0}})
    assert (cfg.limits.angular_rate, cfg.limits.depth_max) == (5.0, 20.0)
    with pytest.raises(ConfigError, match='limits/angular_rat: unknown limit'):
        load_vehicle('auv8', overrides={'limits': {'angular_rat': 5.0}})
    with pytest.raises(ConfigError, match='limits/depth_min .* must be below depth_max'):
        load_vehicle('auv8', overrides={'limits': {'depth_min': 5.0, 'depth_max': 2.0}})
    with pytest.raises(ConfigError, match='limits/weight: must be finite'):
        load_vehicle('auv8', overrides={'limits': {'weight': float('inf')}})
    with pytest.raises(LimitsError):
        Limits(fault_hold=0.0)
    # SONIA's own parameter files name the DVL limit safety/dvl_max_speed: still read
    assert load_vehicle('auv8', overrides={'safety': {'dvl_max_speed': 4.0}, 'limits': {}}).limits.dvl_speed == 10.0
    flat = tmp_path / 'sonia.yaml'
    flat.write_text('base: auv8\n/proc_control/safety/dvl_max_speed: 4.0\n')
    data = load_vehicle(str(flat))
    assert data.limits.dvl_speed == 10.0  # the shipped limits/dvl_speed wins over the legacy key


# ---- driver edge ---------------------------------------------------------------------------------------------
def _driver(typename_key: str, build) -> tuple[SensorDriver, list]:
    bus = Bus(TYPES, SimClock(0.0))
    spec = TOPICS[typename_key]
    seen: list = []
    bus.subscribe(spec.name, spec.typename, seen.append, queue_size=None)
    return SensorDriver(bus, spec.name, spec.typename, build), seen


def _feed(driver: SensorDriver, decoder, data: bytes) -> None:
    for item in decode_all(decoder, data):
        driver.handle(item)
    driver.bus.spin_once()


@pytest.mark.parametrize(
    'fields',
    [
        {'common.quaternion': (0.0, 0.0, 0.0, 1.0), 'common.angular_rate': (100.0, 0.0, 0.0)},  # 100 rad/s
        {'common.quaternion': (0.0, 0.0, 0.0, 0.0), 'common.angular_rate': (0.0, 0.0, 0.0)},  # zero quaternion
        {'common.quaternion': (0.0, 0.0, 0.0, 1e30), 'common.angular_rate': (0.0, 0.0, 0.0)},  # float32 max order
        {'common.quaternion': (0.0, 0.0, 0.0, 1.0), 'common.accel': (0.0, 0.0, 1e6)},  # beyond ±16 g
    ],
    ids=['rate-100', 'quat-zero', 'quat-huge', 'accel'],
)
def test_vn100_driver_never_publishes_an_implausible_crc_valid_frame(fields, caplog) -> None:
    driver, seen = _driver('imu', imu_message)
    good = vn100.encode_binary({'common.quaternion': (0.0, 0.0, 0.0, 1.0), 'common.angular_rate': (0.1, 0.0, 0.0)})
    with caplog.at_level(logging.WARNING, logger='drivers.adapters'):
        _feed(driver, Vn100Decoder(), vn100.encode_binary(fields) + good)
    assert driver.rejected == 0  # the CRC is valid: the decoder accepted both frames
    assert driver.implausible == 1 and driver.published == 1 and len(seen) == 1
    assert seen[0].angular_velocity.x == pytest.approx(0.1)
    assert any('dropped (implausible, 1 so far)' in r.getMessage() for r in caplog.records)


def test_vn100_quaternion_1e300_cannot_reach_the_bus() -> None:
    """1e300 is no float32: a frame cannot carry it, but an ASCII VNQMR line can; the driver drops it."""
    driver, seen = _driver('imu', imu_message)
    _feed(driver, Vn100Decoder(), vn100.encode_ascii('VNQMR', [0.0, 0.0, 0.0, 1e300] + [0.0] * 9))
    assert driver.implausible == 1 and seen == []


def test_vn100_ypr_inf_frame_is_dropped_not_raised() -> None:
    """Item 7: a CRC-valid binary YPR frame holding inf made imu_message raise (math.cos(inf))."""
    frame = decode_all(Vn100Decoder(), vn100.encode_binary({'common.ypr': (math.inf, 0.0, 0.0)}))[0]
    assert isinstance(frame, vn100.VnBinary) and math.isinf(frame.fields['common.ypr'][0])
    assert imu_message(TYPES, frame, 0.0) is None
    driver, seen = _driver('imu', imu_message)
    _feed(driver, Vn100Decoder(), vn100.encode_binary({'common.ypr': (10.0, -math.inf, 0.0)}))
    assert driver.skipped == 1 and seen == []
    _feed(driver, Vn100Decoder(), vn100.encode_binary({'common.ypr': (10.0, 0.0, 0.0)}))
    assert len(seen) == 1


def test_pd6_dvl_velocity_of_1e96_m_s_is_not_published() -> None:
    """PD6 has no checksum: ``:BI`` with a 99-digit component is 1e96 m/s once in m/s."""
    driver, seen = _driver('dvl', dvl_message)
    huge = '+1' + '0' * 98
    line = f':BI,{huge},+0,+0,+0,A\r\n'.encode()
    _feed(driver, PathfinderDecoder(), line + b':BI,+24,-6,-20,-4,A\r\n')
    assert driver.implausible == 1 and len(seen) == 1
    assert seen[0].xVelBtm == pytest.approx(0.024)
    assert isinstance(decode_all(PathfinderDecoder(), line)[0], pf.Pd6Line)  # the decoder itself accepts it


@pytest.mark.parametrize('value', ['1e300', '1e39', '-50.0', '1000.0'])
def test_depth_driver_drops_unserialisable_and_implausible_depths(value: str) -> None:
    from drivers.framing import xor8

    def sentence(depth: str) -> bytes:
        body = f'ISDPT,{depth},M,1.0,B,20.0'.encode()
        return b'$' + body + b'*' + f'{xor8(body):02X}'.encode() + b'\r\n'

    driver, seen = _driver('depth', depth_message)
    _feed(driver, DepthDecoder(), sentence(value) + sentence('2.5'))
    assert driver.implausible == 1 and [m.data for m in seen] == [2.5]
    assert len(TYPES.serialize(seen[0], 'std_msgs/Float32')) == 4  # what is published serialises
    if value == '1e300':  # what the driver published before: a message that cannot be serialised
        with pytest.raises(Exception):  # noqa: B017 - whatever the serialiser raises, it is not a message
            TYPES.serialize(TYPES.new('std_msgs/Float32', data=1e300), 'std_msgs/Float32')


def test_hil_drivers_bound_what_they_publish_by_the_vehicle_limits(tmp_path) -> None:
    """`sim hil`'s control process: its drivers apply the vehicle file's limits (here depth_max 3 m), not the
    sensors' specifications (100 m)."""
    import dataclasses

    from drivers.framing import xor8
    from sim.hil import ControlProcess, Ports

    def sentence(depth: str) -> bytes:
        body = f'ISDPT,{depth},M,1.0,B,20.0'.encode()
        return b'$' + body + b'*' + f'{xor8(body):02X}'.encode() + b'\r\n'

    cfg = dataclasses.replace(CFG, limits=Limits(depth_max=3.0))
    ports = Ports(imu=str(tmp_path / 'imu'), depth=str(tmp_path / 'depth'), rs485=str(tmp_path / 'rs485'))
    proc = ControlProcess(cfg, TopicMap.default(), ports)
    try:
        spec = TopicMap.default()['depth']
        sub = proc.bus.subscribe(spec.name, spec.typename, queue_size=None)
        driver = proc.drivers['depth']
        _feed(driver, DepthDecoder(), sentence('4.0') + sentence('2.5'))  # 4 m: plausible by the datasheet
        assert driver.implausible == 1 and [e.msg.data for e in sub.take()] == [2.5]
    finally:
        proc.close()


def test_one_check_serves_driver_and_node() -> None:
    """The node's estimator rejects exactly what the driver edge rejects (same function, same limits)."""
    from proc_control.estimation import StateEstimator

    est = StateEstimator(CFG)
    frame = decode_all(
        Vn100Decoder(),
        vn100.encode_binary({'common.quaternion': (0, 0, 0, 1), 'common.angular_rate': (40.0, 0.0, 0.0)}),
    )[0]
    msg = imu_message(TYPES, frame, 0.0)
    reason = check_imu(DEFAULT_LIMITS, msg)
    assert reason == 'angular_velocity.x = 40 rad/s beyond ±34.9066 rad/s'
    assert not est.on_imu(msg, 0.0) and est.last_reason == reason


# ---- the node, in station keeping (sim plant + emulated sensors + node on one SimClock) --------------------------
HOLD_T = 8.0  # s: the station_keeping waypoint is sent at 1 s, the vehicle holds it well before this


class Station:
    """The shipped station_keeping scenario's closed loop, advanced by hand; ``excursion`` is the largest distance
    of the true position from where it was at ``mark()``; ``saturated_s`` the longest run of saturated thrust."""

    def __init__(self, duration: float = 30.0) -> None:
        self.loop = ClosedLoop(CFG, load_scenario('station_keeping').with_options(duration=duration))
        self.node = self.loop.node
        self.bus = self.loop.bus
        self.executor = Executor(self.bus)
        self.health: list[dict] = []
        self.excursion = 0.0
        self.saturated_s = 0.0
        self._run = 0.0
        self.p0 = np.zeros(3)

    @property
    def t(self) -> float:
        return self.bus.clock.now()

    def run_until(self, t_end: float, dt: float = 0.05) -> None:
        lim = CFG.mpc
        while self.t < t_end - 1e-9:
            self.executor.run_until(min(self.t + dt, t_end))
            x = np.asarray(self.loop.plant.state, dtype=float)
            self.excursion = max(self.excursion, float(np.linalg.norm(x[:3] - self.p0)))
            u = self.node.thrust
            sat = bool(np.any((u >= lim.tmax - 1e-6) | (u <= lim.tmin + 1e-6)))
            self._run = self._run + dt if sat else 0.0
            self.saturated_s = max(self.saturated_s, self._run)
            self.health.append(self.node.health())
            assert np.all(np.isfinite(self.node.estimator.state()))

    def mark(self) -> None:
        self.p0 = np.asarray(self.loop.plant.state[:3], dtype=float).copy()
        self.excursion, self.saturated_s, self._run, self.health = 0.0, 0.0, 0.0, []

    def send(self, key: str, msg) -> None:
        self.bus.publish(TOPICS.name(key), msg)


def test_imu_rate_of_100_rad_s_for_0_3_s_does_not_move_the_station(caplog) -> None:
    """The issue's attack: 0.3 s of a 100 rad/s rate drove the vehicle 2-5 m away, health healthy."""
    st = Station()
    sensors = st.loop.sensors
    genuine = sensors.imu_message

    def broken(t, x, x_prev):
        msg = genuine(t, x, x_prev)
        if HOLD_T <= t < HOLD_T + 0.3:
            msg.angular_velocity.x = msg.angular_velocity.y = msg.angular_velocity.z = 100.0
        return msg

    sensors.imu_message = broken
    st.run_until(HOLD_T - 0.5)
    st.mark()
    with caplog.at_level(logging.WARNING, logger='proc_control.node'):
        st.run_until(HOLD_T + 0.3)
        during = st.health[-1]
        st.run_until(HOLD_T + 6.0)
    assert st.excursion < 0.03  # before: 2.03 m (issue: 5 m)
    assert st.saturated_s <= 0.2  # before: 1.6 s
    assert during['healthy'] is False and during['degraded'] == ['imu']
    schema = json.loads((ROOT / 'docs' / 'status.schema.json').read_text())
    jsonschema.validate(json.loads(json.dumps(during, allow_nan=False)), schema, cls=jsonschema.Draft202012Validator)
    assert during['rejected'] == {'imu': 30}
    assert 'angular_velocity.x = 100 rad/s beyond ±34.9066 rad/s' in during['last_rejection']['reason']
    assert st.health[-1]['healthy'] is True and st.health[-1]['degraded'] == []
    assert any('imu dropped (implausible, 1 so far)' in r.getMessage() for r in caplog.records)
    d = st.node.mpc.disturbance
    assert np.all(np.isfinite(d)) and np.all(np.abs(d) < 5.0)


def test_in_range_rate_spoof_is_gated_by_the_disturbance_estimate() -> None:
    """5 rad/s is within the gyro's range: the innovation gate refuses the jump (the plan starts from the predicted
    velocity, the disturbance estimate ignores it; before: 2.9 m excursion); health reports it."""
    st = Station()
    genuine = st.loop.sensors.imu_message

    def spoof(t, x, x_prev):
        msg = genuine(t, x, x_prev)
        if HOLD_T <= t < HOLD_T + 0.3:
            msg.angular_velocity.z = 5.0
        return msg

    st.loop.sensors.imu_message = spoof
    st.run_until(HOLD_T - 0.5)
    st.mark()
    st.run_until(HOLD_T + 0.5)
    assert st.node.mpc.gated >= 1
    assert any(not h['healthy'] and 'velocity_innovation' in h['degraded'] for h in st.health)
    st.run_until(HOLD_T + 8.0)
    assert np.all(np.abs(st.node.mpc.disturbance) < 5.0)
    assert st.excursion < 0.03 and st.saturated_s == 0.0


def test_a_small_rate_spoof_is_not_made_worse_by_screening_the_vehicles_reaction() -> None:
    """0.5 rad/s on three axes for 0.3 s, under the gate, cannot be told from motion and moves the vehicle; its real
    reaction afterwards is what the estimate of fault_hold s before explains: it is taken, not screened (screened,
    here 0.18 m instead of 0.14 m; at the benchmark's time 0.32 m instead of 0.20 m: bench_imu_attack.py)."""
    st = Station()
    genuine = st.loop.sensors.imu_message

    def spoof(t, x, x_prev):
        msg = genuine(t, x, x_prev)
        if HOLD_T <= t < HOLD_T + 0.3:
            msg.angular_velocity.x = msg.angular_velocity.y = msg.angular_velocity.z = 0.5
        return msg

    st.loop.sensors.imu_message = spoof
    st.run_until(HOLD_T - 0.01)
    st.mark()
    st.run_until(HOLD_T + 6.0)
    print(f'0.5 rad/s spoof: excursion {st.excursion:.3f} m (0.181 m screened), gated {st.node.mpc.gated}')
    assert st.node.mpc.gated == 0 and st.excursion < 0.16  # deterministic (simulated time, seeded)


def _imu(q_xyzw, w=(0.0, 0.0, 0.0)):
    T = TYPES
    return T.new(
        'sensor_msgs/Imu',
        orientation=T.new('geometry_msgs/Quaternion', x=q_xyzw[0], y=q_xyzw[1], z=q_xyzw[2], w=q_xyzw[3]),
        angular_velocity=T.new('geometry_msgs/Vector3', x=w[0], y=w[1], z=w[2]),
    )


def _pose(x=0.0, y=0.0, z=1.5, q=(0.0, 0.0, 0.0, 1.0)):
    T = TYPES
    return T.new(
        'geometry_msgs/Pose',
        position=T.new('geometry_msgs/Point', x=x, y=y, z=z),
        orientation=T.new('geometry_msgs/Quaternion', x=q[0], y=q[1], z=q[2], w=q[3]),
    )


CASES = {
    'imu-quat-zero': ('imu', lambda: _imu((0.0, 0.0, 0.0, 0.0)), 'orientation norm 0 is not 1'),
    'imu-quat-1e300': ('imu', lambda: _imu((0.0, 0.0, 0.0, 1e300)), 'orientation norm 1e+300 is not 1'),
    'dvl-1e96': (
        'dvl',
        lambda: TYPES.new('sonia_common/BodyVelocityDVL', xVelBtm=1e96, yVelBtm=0.0, zVelBtm=0.0),
        'xVelBtm = 1e+96 m/s beyond ±10 m/s',
    ),
    'depth-1e300': ('depth', lambda: TYPES.new('std_msgs/Float32', data=1e300), 'depth = 1e+300 m outside'),
    'initial-condition-nan': ('initial_condition', lambda: _pose(x=math.nan), 'position.x = nan is not finite'),
    'start-simulation-nan': (
        'start_simulation',
        lambda: _pose(q=(0.0, math.nan, 0.0, 1.0)),
        'orientation (0.0, nan, 0.0, 1.0) is not finite',
    ),
}


@pytest.mark.parametrize('case', list(CASES))
def test_absurd_input_is_dropped_counted_and_logged_station_holds(case: str, caplog) -> None:
    key, make, reason = CASES[case]
    st = Station()
    st.run_until(HOLD_T)
    st.mark()
    with caplog.at_level(logging.WARNING, logger='proc_control.node'):
        for _ in range(5):  # five in a row, 10 ms apart, among the genuine samples
            st.send(key, make())
            st.run_until(st.t + 0.01, dt=0.01)
    h = st.node.health()
    assert h['rejected'] == {key: 5}
    assert reason in h['last_rejection']['reason']
    lines = [r.getMessage() for r in caplog.records if 'dropped (implausible' in r.getMessage()]
    assert len(lines) == 1 and key in lines[0] and reason in lines[0]  # one line, not one per sample
    # a sensor is degraded for limits.fault_hold s after its last rejection, a command for limits.command_hold s
    assert h['healthy'] is False and h['degraded'] == [key]
    hold = CFG.limits.fault_hold if key in ('imu', 'dvl', 'depth') else CFG.limits.command_hold
    st.run_until(st.t + hold - 0.1)
    assert st.node.health()['degraded'] == [key]
    st.run_until(max(HOLD_T + 4.0, st.t + 0.5))
    assert st.excursion < 0.03
    assert st.health[-1]['healthy'] is True
    assert np.all(np.isfinite(st.node.estimator.state())) and st.node.mpc_status in (1, 2)


def _gains_msg(value: float):
    n = CFG.n_thrusters
    return TYPES.new(
        'sonia_common/MpcGains',
        OV=np.full(13, value),
        MV=np.full(n, 0.2),
        MVR=np.full(n, 0.1),
        max_thrust=30.0,
        min_thrust=-25.0,
    )


def test_gains_of_1e300_in_mode_31_are_dropped_and_the_controller_keeps_solving(caplog) -> None:
    st = Station()
    st.run_until(HOLD_T)
    st.send('set_mode', TYPES.new('std_msgs/UInt8', data=31))
    st.run_until(HOLD_T + 1.0)
    st.mark()
    with caplog.at_level(logging.WARNING, logger='proc_control.node'):
        st.send('set_mpc_gains', _gains_msg(1e300))
        st.run_until(st.t + 1.0)
    h = st.node.health()
    assert st.node.mode == 31 and st.node.runtime_gains is None
    assert h['rejected'] == {'set_mpc_gains': 1} and 'OV[0] = 1e+300 outside [0, 1000]' in h['last_rejection']['reason']
    assert any('set_mpc_gains dropped' in r.getMessage() for r in caplog.records)
    st.send('set_mpc_gains', _gains_msg(50.0))  # plausible gains are still taken
    st.run_until(st.t + 3.0)
    assert st.node.runtime_gains is not None and st.node.mpc_status in (1, 2)
    assert st.excursion < 0.05 and np.all(np.isfinite(st.node.estimator.state()))


def test_planner_point_at_1e300_is_dropped_and_the_hold_goes_on() -> None:
    st = Station()
    st.run_until(HOLD_T)
    st.send('set_mode', TYPES.new('std_msgs/UInt8', data=10))
    st.run_until(HOLD_T + 1.0)
    st.mark()
    T = TYPES
    tf = T.new(
        'geometry_msgs/Transform',
        translation=T.new('geometry_msgs/Vector3', x=1e300, y=0.0, z=1.5),
        rotation=T.new('geometry_msgs/Quaternion', x=0.0, y=0.0, z=0.0, w=1.0),
    )
    st.send('send_trajectory_list', T.new('trajectory_msgs/MultiDOFJointTrajectoryPoint', transforms=[tf]))
    st.run_until(st.t + 3.0)
    h = st.node.health()
    assert h['rejected'] == {'send_trajectory_list': 1}
    assert 'position.x = 1e+300 m beyond ±1000 m' in h['last_rejection']['reason']
    assert st.node.trajectory.last_sample is None  # nothing appended
    assert st.excursion < 0.03 and st.node.mpc_status in (1, 2)


def test_a_non_finite_estimate_recovers_from_the_next_good_data() -> None:
    """Defence in depth: should the estimate turn NaN anyway (a bug), it does not latch: the next samples
    re-initialise it and the controller solves again."""
    st = Station()
    st.run_until(HOLD_T)
    st.node.estimator.x[:] = math.nan  # what a NaN initial condition used to leave behind
    st.executor.run_until(st.t + 0.5)
    x = st.node.estimator.state()
    assert np.all(np.isfinite(x)) and st.node.estimator.counters.recovered >= 1
    assert st.node.mpc_status in (1, 2)
    assert abs(x[2] - st.loop.plant.state[2]) < 0.05  # depth from the depth sensor


def test_drivers_stream_bounds_what_it_publishes_by_the_vehicle_limits(tmp_path) -> None:
    """`drivers stream depth --port PTY --vehicle FILE`: a depth beyond the file's limits/depth_max is not printed
    nor published, and the final counters say so."""
    import contextlib
    import os
    import subprocess
    import sys
    import tty

    from drivers.framing import xor8

    vehicle = tmp_path / 'shallow.yaml'
    vehicle.write_text('base: auv8\nlimits: {depth_max: 2.0}\n')
    master, slave = os.openpty()
    tty.setraw(slave)
    proc = subprocess.Popen(
        [sys.executable, '-m', 'drivers', 'stream', 'depth', '--port', os.ttyname(slave), '--vehicle', str(vehicle),
         '--count', '1', '--duration', '20'],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:

        def sentence(depth: str) -> bytes:
            body = f'ISDPT,{depth},M,1.0,B,20.0'.encode()
            return b'$' + body + b'*' + f'{xor8(body):02X}'.encode() + b'\r\n'

        # what reaches the pty before the driver opened it is flushed (a start-up can take seconds under load):
        # the pair is written again (one write, all or nothing) until the driver has published its one message
        deadline = time.monotonic() + 20
        while proc.poll() is None and time.monotonic() < deadline:
            os.write(master, sentence('2.5') + sentence('1.5'))
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(0.5)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert [m['msg']['data'] for m in lines] == [1.5]
    stats = json.loads(err.strip().splitlines()[-1])['stats']
    assert stats['implausible'] == 1 and stats['published'] == 1
    assert 'depth = 2.5 m outside [-1, 2] m' in err
    bad = subprocess.run(
        [sys.executable, '-m', 'drivers', 'stream', 'depth', '--port', '/nonexistent', '--vehicle', 'nosuch'],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert bad.returncode == 2 and '--vehicle: nosuch: unknown vehicle' in bad.stderr and 'Traceback' not in bad.stderr
