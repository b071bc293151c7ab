"""Hardware-in-the-loop (issue #10): the device emulators against the drivers' own decoders, fault injection, and
the control process with its drivers on real pseudo-terminals and UDP sockets, in wall time.

The closed-loop runs are shortened (12 s and 4.5 s of wall time); the full simulation1 is benchmarks/bench_hil.py.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from conftest import free_port
from drivers import bus_messages, rs485, vn100
from drivers import pathfinder as pf
from drivers.depth import DepthDecoder, encode_isdpt
from drivers.links import SerialReader
from drivers.pathfinder import PathfinderDecoder
from drivers.rs485 import Rs485Ids
from drivers.vn100 import Vn100Decoder, VnAscii, VnBinary, VnError, VnReply
from proc_control.actuation import T200
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap, default_types, quat_from_ros
from proc_control.model import VehicleModel
from proc_control.model.buoyancy import floating_depth
from sim.emulators import (
    EmulatorError,
    FaultInjector,
    Faults,
    PathfinderEmulator,
    PluggedDevice,
    PtyDevice,
    ThrusterBoardEmulator,
    Vn100Emulator,
)
from sim.hil import HilError, HilOptions, HilResult, run_hil, vn100_setup
from sim.runner import run_scenario
from sim.scenario import load_scenario

CFG = load_vehicle('auv8')
TYPES = default_types()
TOPICS = TopicMap.default()
IDS = Rs485Ids.from_types(TYPES)
T200_AUV8 = T200.from_power(CFG.power)
Q = np.array([0.9, 0.1, -0.2, 0.3826]) / np.linalg.norm([0.9, 0.1, -0.2, 0.3826])  # [w x y z]
GYRO = (0.01, -0.02, 0.3)
ACCEL = (0.1, 0.2, -9.7)


def decode(data: bytes, decoder=None) -> list:
    d = decoder or Vn100Decoder(accept_unchecked=False)
    return d.feed(data) + d.flush()


# -- VN-100 ---------------------------------------------------------------------------------------------------
def test_vn100_answers_the_drivers_setup_and_switches_to_binary():
    vn = Vn100Emulator()
    assert vn.outputs() == [('ascii', 40.0)]  # factory settings: VNYMR at 40 Hz
    replies = [decode(vn.receive(cmd)) for cmd in vn100_setup('binary', 200)]
    assert [type(r[0]) for r in replies] == [VnReply] * 4
    assert [r[0].kind for r in replies] == ['VNASY', 'VNWRG', 'VNWRG', 'VNASY']
    assert replies[2][0].register == 75 and replies[2][0].values == ('1', '4', '01', '0130')
    assert vn.outputs() == [('binary1', 200.0)]
    # read back: the register holds what was written
    (back,) = decode(vn.receive(vn100.read_register(75)))
    assert back.kind == 'VNRRG' and back.values == ('1', '4', '01', '0130')
    (ador,) = decode(vn.receive(vn100.read_register(6)))
    assert ador.values == ('0',)
    # the frame decodes, through the driver's own message builder, to the attitude and rates sent
    (frame,) = decode(vn.frame('binary1', Q, GYRO, ACCEL))
    assert isinstance(frame, VnBinary)
    msg = bus_messages.imu_message(TYPES, frame, 1.0)
    assert np.allclose(quat_from_ros(msg.orientation), Q, atol=1e-6)
    av, la = msg.angular_velocity, msg.linear_acceleration
    assert np.allclose([av.x, av.y, av.z], GYRO, atol=1e-6) and np.allclose([la.x, la.y, la.z], ACCEL, atol=1e-5)


def test_vn100_ascii_vnqmr_with_the_magnetometer_rotated_into_the_body():
    vn = Vn100Emulator()
    for cmd in vn100_setup('ascii', 100):
        assert isinstance(decode(vn.receive(cmd))[0], VnReply)
    assert vn.outputs() == [('ascii', 100.0)] and vn.link_load() < 1.0
    (frame,) = decode(vn.frame('ascii', Q, GYRO, ACCEL))
    assert isinstance(frame, VnAscii) and frame.kind == 'VNQMR' and frame.checksum == 'xor'
    f = frame.fields
    assert np.allclose([f['qw'], f['qx'], f['qy'], f['qz']], Q, atol=1e-4)
    mag = np.array([f['mag_x'], f['mag_y'], f['mag_z']])
    from proc_control.model.quaternion import rotation_matrix

    assert np.allclose(rotation_matrix(Q) @ mag, vn.mag_ned, atol=5e-4)  # body -> NED gives the field back


@pytest.mark.parametrize(
    ('command', 'code'),
    [
        (b'$VNRRG,06*00\r\n', 3),  # wrong checksum
        (vn100.command('VNXYZ,1'), 4),  # unknown command
        (vn100.write_register(7, [33]), 7),  # 33 Hz is not an ADOF rate
        (vn100.write_register(6, []), 5),  # value missing
        (vn100.read_register(99), 8),  # no such register
        (vn100.write_register(1, ['X']), 9),  # model number is read-only
        (vn100.set_async_rate(200), 12),  # VNYMR at 200 Hz does not fit 115200 baud
        (vn100.set_binary_output(1, 1, 2, {'common': 0x0130}), 12),  # + 400 Hz binary on top of it
        (vn100.set_binary_output(1, 1, 8, {'common': 1 << 6}), 7),  # position: not a VN-100 emulated field
    ],
)
def test_vn100_refuses_with_its_error_codes(command: bytes, code: int):
    vn = Vn100Emulator()
    (reply,) = decode(vn.receive(command))
    assert isinstance(reply, VnError) and reply.code == code
    assert vn.outputs() == [('ascii', 40.0)]  # nothing changed


def test_vn100_baud_rate_decides_what_fits():
    slow, fast = Vn100Emulator(), Vn100Emulator(baud=230400)
    setup = vn100_setup('binary', 400)
    assert isinstance(decode(b''.join(slow.receive(c) for c in setup))[2], VnError)  # 400 Hz > 115200 baud
    assert all(isinstance(r, VnReply) for r in decode(b''.join(fast.receive(c) for c in setup)))
    assert fast.outputs() == [('binary1', 400.0)] and 0.5 < fast.link_load() < 1.0
    # commands split across reads and mixed with line noise are still answered once each
    vn = Vn100Emulator()
    cmd = vn100.read_register(5)
    out = vn.receive(b'\x00\xff' + cmd[:5]) + vn.receive(cmd[5:])
    (reply,) = decode(out)
    assert reply.kind == 'VNRRG' and reply.values == ('115200',)


# -- PathFinder -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize('pd', [4, 5])
def test_pathfinder_runs_sonias_script_and_sends_the_chosen_format(pd: int):
    dvl = PathfinderEmulator(pd=5 if pd == 4 else 4)
    replies = b''.join(dvl.receive(c) for c in pf.config_script(pd))
    assert dvl.pd == pd and dvl.pinging and dvl.coordinates == 'ship'  # EX10111: ship coordinates
    assert replies.count(b'>') == len(pf.config_script(pd)) - 1  # no prompt after CS: it is pinging
    v = (0.123, -0.456, 0.0789)
    (frame,) = decode(dvl.frame(v, 1.0, (90.0, 1.0, -2.0)), PathfinderDecoder())
    assert frame.kind == f'PD{pd}' and frame.ranges_m == (4.0, 4.0, 4.0, 4.0)  # 5 m bottom, 1 m deep
    msg = bus_messages.dvl_message(TYPES, frame, 0.0)
    assert np.allclose([msg.xVelBtm, msg.yVelBtm, msg.zVelBtm], v, atol=0.5e-3)  # mm/s resolution
    assert msg.header.frame_id == pf.SONIA_FRAME_IDS[2]
    if pd == 5:
        assert (frame.pd5.heading, frame.pd5.pitch, frame.pd5.roll, frame.pd5.depth) == (9000, 100, -200, 10)
    dvl.receive(pf.BREAK.encode())
    assert not dvl.pinging


# -- thruster board -------------------------------------------------------------------------------------------
def test_board_turns_rs485_frames_into_t200_thrust_and_ignores_bad_frames():
    board = ThrusterBoardEmulator(T200_AUV8, IDS)
    pwm = [1100, 1300, 1480, 1500, 1520, 1700, 1850, 1900]
    good = rs485.encode_pwm(pwm, IDS)
    board.feed(0.1, good[:7])  # a frame cut between two reads
    board.feed(0.1, good[7:])
    assert board.pwm == tuple(pwm)
    assert np.allclose(board.thrust, T200_AUV8.pwm_to_thrust(pwm))
    assert board.thrust[0] < -30 and board.thrust[-1] > 40 and board.thrust[3] == 0.0
    bad = bytearray(rs485.encode_pwm([1900] * 8, IDS))
    bad[6] ^= 0x04
    board.feed(0.2, bytes(bad))  # checksum: rejected, the last command holds
    board.feed(0.3, rs485.encode_pwm([1600] * 8, IDS, slave=IDS.slave_esc))  # another slave: ignored
    assert board.pwm == tuple(pwm)
    s = board.stats()
    assert s['pwm_frames'] == 1 and s['other_frames'] == 1 and s['decoder']['bad_checksums'] == 1
    assert board.history == [(0.1, tuple(pwm))]


# -- faults ---------------------------------------------------------------------------------------------------
def test_fault_injector_rates_windows_and_latency():
    rng = np.random.default_rng(3)
    corrupt = FaultInjector(Faults(corrupt_rate=0.01), rng)
    frames = [bytes(100)] * 1000
    for i, f in enumerate(frames):
        corrupt.push(i * 0.01, f)
    out = corrupt.ready(100.0)
    flipped = sum(bin(b).count('1') for frame in out for b in frame)  # each flip sets one bit of a zero byte
    assert flipped == corrupt.counts.flipped_bits
    assert abs(flipped - 1000) < 5 * np.sqrt(1000)  # binomial(100 000, 0.01)
    drop = FaultInjector(Faults(drop_rate=0.25), rng)
    for i in range(2000):
        drop.push(i * 0.01, b'x')
    assert abs(drop.counts.dropped - 500) < 5 * np.sqrt(2000 * 0.25 * 0.75)
    unplug = FaultInjector(Faults(unplug=((1.0, 0.5),), latency=0.2), rng)
    for i in range(30):
        unplug.push(i * 0.1, bytes([i]))
    assert unplug.counts.unplugged == 5  # t = 1.0 .. 1.4
    assert unplug.ready(0.25) == [bytes([0])]  # 0.2 s late
    assert [f[0] for f in unplug.ready(3.0)] == [i for i in range(1, 29) if not 10 <= i < 15]  # 2.8 s + 0.2


@pytest.mark.parametrize(
    'kwargs', [{'corrupt_rate': 1.5}, {'drop_rate': -0.1}, {'latency': -1.0}, {'unplug': ((1.0, 0.0),)},
               {'drift': 0.7}, {'corrupt_rate': float('nan')}]
)  # fmt: skip
def test_faults_refuse_impossible_values(kwargs):
    with pytest.raises(EmulatorError):
        Faults(**kwargs)


def test_hil_options_name_what_is_wrong():
    with pytest.raises(HilError, match='must divide 800'):
        HilOptions(imu_rate=300)
    with pytest.raises(HilError, match='unknown devices'):
        HilOptions(faults={'sonar': Faults()})
    with pytest.raises(HilError, match='drift applies to the sensors'):
        HilOptions(faults={'thrusters': Faults(drift=0.01)})


def test_pty_device_reaches_the_driver_through_pyserial():
    """A real pseudo-terminal: bytes from the emulator side reach the driver's SerialReader, commands come back."""
    pty = PtyDevice()
    items: list = []
    try:
        with SerialReader(pty.path, Vn100Decoder(), items.append) as reader:
            assert reader.connected.wait(2.0)
            frames = [vn100.encode_vnqmr((0, 0, 0, 1), (0, 0, 0), (0, 0, -9.8), (0, 0, 0)) for _ in range(20)]
            for f in frames:
                assert pty.write(f) == len(f)
            assert reader.write(vn100.read_register(5))
            deadline = time.monotonic() + 3.0
            got = b''
            while time.monotonic() < deadline and (len(items) < 20 or not got):
                got += pty.read()
                time.sleep(0.01)
        assert len(items) == 20 and all(isinstance(i, VnAscii) for i in items)
        assert got == vn100.read_register(5)
        with serial.Serial(pty.path, 115200, timeout=0.2) as ser:  # no echo, no CR/LF translation
            ser.write(b'$\r\n')
            time.sleep(0.05)
            assert pty.read() == b'$\r\n'
    finally:
        pty.close()


def test_plugged_device_disappears_and_comes_back_under_its_name(tmp_path: Path):
    """A udev-style name over a pseudo-terminal: unplugging it breaks the driver's port, which reopens the same
    name once it is plugged back."""
    dev = PluggedDevice(tmp_path / 'DEPTH')
    items: list = []
    try:
        with SerialReader(dev.path, DepthDecoder(), items.append, reconnect_interval=0.05) as reader:
            assert reader.connected.wait(2.0)
            dev.write(encode_isdpt(1.25))
            _wait(lambda: len(items) == 1)
            dev.unplug()
            assert not os.path.exists(dev.path) and dev.write(encode_isdpt(2.0)) == 0
            _wait(lambda: reader.link.disconnects == 1)
            time.sleep(0.2)  # reopen attempts fail while it is away
            assert not reader.connected.is_set() and reader.link.opens == 1
            dev.plug()
            _wait(lambda: reader.connected.is_set())
            dev.write(encode_isdpt(3.5))
            _wait(lambda: len(items) == 2)
        assert [i.depth for i in items] == [1.25, 3.5] and reader.link.opens == 2 and dev.plugs == 2
        assert dev.unplugged_bytes == len(encode_isdpt(2.0))
    finally:
        dev.close()
    assert not os.path.exists(dev.path)


def _wait(condition, timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, 'timed out'
        time.sleep(0.01)


# -- the bench: closed loop in wall time ----------------------------------------------------------------------
SHORT_S = 12.0
UNPLUG = (5.0, 1.0)  # the DVL is silent from 5 s to 6 s


@pytest.fixture(scope='module')
def faulty(tmp_path_factory: pytest.TempPathFactory) -> HilResult:
    """simulation1 for 12 s through the drivers, with 1e-4 bit flips on every link and a 1 s DVL unplug."""
    out = tmp_path_factory.mktemp('hil')
    faults = {
        'imu': Faults(corrupt_rate=1e-4),
        'dvl': Faults(corrupt_rate=1e-4, unplug=(UNPLUG,)),
        'depth': Faults(corrupt_rate=1e-4),
        'thrusters': Faults(corrupt_rate=1e-4),
    }
    return run_hil(CFG, load_scenario('simulation1'), HilOptions(faults=faults, seed=7), out / 'sim1.bag', SHORT_S)


def test_hil_meets_the_mpc_thresholds_with_corruption_and_a_dvl_unplug(faulty: HilResult):
    m = faulty.metrics
    assert m['final_position_error_m'] <= 0.05
    assert m['rms_position_error_m'] <= 0.10
    assert m['max_thrust_violation_n'] == 0.0
    # The shortened run ends in the middle of the 90° turn: the attitude error there is the controller's lag, as
    # in `sim run` over the same 12 s (the full run's final attitude error is in benchmarks/bench_hil.py).
    ref = run_scenario(CFG, load_scenario('simulation1').with_options(duration=SHORT_S)).metrics
    assert abs(m['rms_attitude_error_deg'] - ref['rms_attitude_error_deg']) < 1.5
    assert abs(m['final_attitude_error_deg'] - ref['final_attitude_error_deg']) < 3.0
    assert m['rms_position_error_m'] < ref['rms_position_error_m'] + 0.02
    # It really moved: down from the surface to about 1 m, following the reference.
    x = faulty.log.x_truth
    assert x[0, 2] == pytest.approx(floating_depth(VehicleModel.from_physics(CFG.physics)), abs=0.02)
    assert x[-1, 2] == pytest.approx(1.0, abs=0.05)
    assert m['samples'] > 0.8 * SHORT_S / CFG.mpc.ts


def test_hil_report_counts_what_the_drivers_rejected(faulty: HilResult):
    hil = faulty.metrics['hil']
    drivers, emulators = hil['drivers'], hil['emulators']
    # every register written is read back ($VNRRG) by the driver
    assert hil['setup']['imu_replies'] == ['VNASY', 'VNWRG', 'VNRRG', 'VNWRG', 'VNRRG', 'VNASY']
    assert hil['setup']['imu_outputs'] == [['binary1', 200.0]] and hil['setup']['dvl_format'] == 'PD5'
    corrupted = sum(emulators[d]['faults']['corrupted'] for d in ('imu', 'dvl', 'depth'))
    rejected = sum(drivers[d]['bad_checksums'] + drivers[d]['malformed'] for d in ('imu', 'dvl', 'depth'))
    assert corrupted >= 3  # ~14 expected at 1e-4 over ~140 kB
    # A flipped bit is caught by the frame's checksum (or, on a sync byte, the frame is skipped as garbage).
    assert rejected >= 1 and drivers['imu']['rejected'] >= 1
    for d in ('imu', 'dvl', 'depth'):
        sent, bad = emulators[d]['faults']['sent'], emulators[d]['faults']['corrupted']
        assert drivers[d]['published'] <= sent - bad  # a corrupted frame is never published
        assert drivers[d]['published'] >= 0.95 * (sent - bad)  # and the good ones are
    # The unplug: 1 s of DVL silence at 20 Hz, seen by the driver as a timeout and by the controller as DVL_HOLD.
    assert emulators['dvl']['faults']['unplugged'] == pytest.approx(20, abs=2)
    assert drivers['dvl']['timeouts'] >= 1
    changes = hil['controller']['status_changes']
    hold = [t for t, s in changes if s == 'DVL_HOLD']
    assert len(hold) == 1 and UNPLUG[0] + 0.2 <= hold[0] <= UNPLUG[0] + 0.6  # dvl_timeout 0.3 s
    back = [t for t, s in changes if t > hold[0]]
    assert back and back[0] <= UNPLUG[0] + UNPLUG[1] + 0.4 and changes[-1][1].startswith('mpc_')
    assert hil['controller']['errors'] == 0 and hil['controller']['mode'] == 10
    # The thruster board applied the node's PWM frames: its thrust is the T-200 value of the last command.
    assert emulators['thrusters']['pwm_frames'] >= 0.8 * SHORT_S / CFG.mpc.ts
    # the two counters are read one after the other while frames still flow: one frame may fall in between.
    # pyserial checks its write timeout (10 ms) after os.write has taken the whole frame, so a writer thread
    # descheduled that long on a loaded machine counts a frame that went out as failed: count both.
    t = drivers['thrusters']
    assert t['sent'] + t['failed'] >= emulators['thrusters']['pwm_frames'] - 1
    # (the node's last frame may still be on the line when the simulator stops)
    board_pwm = np.array(hil['board_last_pwm'], dtype=float)
    matches = [i for i in (-1, -2, -3) if np.array_equal(faulty.log.pwm[i], board_pwm)]
    assert matches
    i = matches[0]
    commanded = faulty.log.thrust[np.searchsorted(faulty.log.t_thrust, faulty.log.t_pwm[i], side='right') - 1]
    assert np.allclose(T200_AUV8.pwm_to_thrust(board_pwm), commanded, atol=0.5)  # 1 µs steps, dead band


def test_hil_runs_the_real_thruster_provider_and_its_neutral_frame_on_close(faulty: HilResult):
    hil = faulty.metrics['hil']
    neutral = [CFG.power.pwm_neutral] * CFG.n_thrusters
    assert hil['board_last_pwm'] != neutral  # the controller was driving the thrusters when the run ended
    # drivers.thrusters.ThrusterProvider closed with the control process: the board was left at neutral.
    assert hil['thruster_provider'] == {'neutral_sent': True, 'board_pwm_after_close': neutral}


def test_hil_bag_has_the_sim_run_topics(faulty: HilResult):
    from rosbags.rosbag1 import Reader

    assert faulty.bag is not None and faulty.bag.exists()
    with Reader(faulty.bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    for key in ('imu', 'dvl', 'depth', 'auv_states', 'reference', 'thrust_command', 'thruster_pwm', 'sim_truth',
                'rs485_tx', 'set_mode', 'kill_switch', 'multi_addpose'):  # fmt: skip
        assert counts.get(TOPICS.name(key), 0) > 0, key
    assert types[TOPICS.name('rs485_tx')] == 'sonia_common/msg/SendRS485Msg'
    # The sensor messages are those the drivers built from the bytes (≈ 200 Hz IMU, 20 Hz DVL and depth).
    assert counts[TOPICS.name('imu')] > 100 * SHORT_S
    assert counts[TOPICS.name('dvl')] < 20 * SHORT_S


# -- kill switch through the RS-485 path, with a mixed set-up -------------------------------------------------
@pytest.fixture(scope='module')
def killed(tmp_path_factory: pytest.TempPathFactory) -> HilResult:
    """4.5 s: ASCII VNQMR at 100 Hz, PD4 at 10 Hz on a serial line, a 'real' depth sensor (this test writes its
    bytes on a pseudo-terminal of its own), and the kill switch pressed at 3 s."""
    device = PtyDevice()
    stop = threading.Event()
    depth = floating_depth(VehicleModel.from_physics(CFG.physics)) + CFG.physics.depth_pose[2]

    def real_depth_sensor() -> None:
        while not stop.wait(0.05):
            device.write(encode_isdpt(depth))

    thread = threading.Thread(target=real_depth_sensor, daemon=True)
    thread.start()
    try:
        options = HilOptions(
            imu_format='ascii',
            imu_rate=100,
            dvl_link='serial',
            dvl_format=4,
            dvl_rate=10.0,
            depth_port=device.path,
            kill_at=3.0,
        )
        # the scenario's plant.sensors act in sim hil too: 30 % of the DVL ensembles are never sent
        scenario = load_scenario('simulation1', {'plant.sensors.dvl.dropout': 0.3})
        return run_hil(CFG, scenario, options, None, 4.5)
    finally:
        stop.set()
        thread.join(2.0)
        device.close()


def test_kill_switch_neutralises_the_thrusters_through_rs485(killed: HilResult):
    hil = killed.metrics['hil']
    neutral = (CFG.power.pwm_neutral,) * 8
    latency = hil['kill']['board_neutral_after_s']
    # the node outputs neutral on the kill message itself; on a loaded machine the bytes take a little longer
    assert latency is not None and latency < 0.5
    before = [p for t, p in killed.board_history if 1.5 <= t < 3.0]
    after = [p for t, p in killed.board_history if t >= 3.0 + latency]
    assert before and all(p != neutral for p in before)  # the controller was driving the thrusters
    assert after and all(p == neutral for p in after)  # the board saw 1500 on all eight, every frame after
    assert hil['board_last_pwm'] == list(neutral)
    assert hil['controller']['status_changes'][-1][1] == 'KILLED' and hil['controller']['mode'] == 0


def test_mixed_setup_uses_the_real_device_and_emulates_the_rest(killed: HilResult):
    hil = killed.metrics['hil']
    assert 'depth' not in hil['emulators']  # nothing emulated for the real one
    assert hil['drivers']['depth']['published'] >= 60  # 20 Hz from the test's device
    assert hil['setup']['imu_outputs'] == [['ascii', 100.0]] and hil['setup']['dvl_format'] == 'PD4'
    assert hil['drivers']['imu']['by_type'].get('VNQMR', 0) > 200
    # 10 Hz over 4.5 s and the set-up, not 20, less the scenario's 30 % dropouts (plant.sensors.dvl.dropout)
    dropped = hil['plant_sensors']['dvl_dropped']
    pd4 = hil['drivers']['dvl']['by_type'].get('PD4', 0)
    assert 0.15 <= dropped / (pd4 + dropped) <= 0.45
    assert 35 <= pd4 + dropped <= 60
    assert hil['drivers']['dvl']['bad_checksums'] == 0


def test_real_thruster_board_and_real_dvl_on_udp():
    """The test plays a real thruster board (it decodes the RS-485 bytes on its own pseudo-terminal) and a real
    PathFinder on Ethernet (PD4 datagrams to the driver's port, already configured: no command port)."""
    fds_before = set(os.listdir('/proc/self/fd'))
    board_line = PtyDevice()
    dvl_port = free_port()
    stop = threading.Event()
    frames: list[tuple[int, ...]] = []
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def real_devices() -> None:
        decoder = rs485.Rs485Decoder()
        ensemble = pf.encode_pd45(pf.pd4_from_velocity([0.0, 0.0, 0.0, 0.0], (3.0,) * 4))
        while not stop.wait(0.05):
            frames.extend(f.pwm() for f in decoder.feed(board_line.read()) if isinstance(f, rs485.Rs485Frame))
            sock.sendto(ensemble, ('127.0.0.1', dvl_port))

    thread = threading.Thread(target=real_devices, daemon=True)
    thread.start()
    try:
        options = HilOptions(thruster_port=board_line.path, dvl_udp=('127.0.0.1', dvl_port), dvl_sender='127.0.0.1')
        result = run_hil(CFG, load_scenario('simulation1'), options, None, 3.0)
    finally:
        stop.set()
        thread.join(2.0)
        sock.close()
        board_line.close()
    # Every thread, port and socket of the bench is closed at the end.
    assert not [t.name for t in threading.enumerate() if t.name.startswith(('hil-', 'serial-', 'udp-', 'emulated-'))]
    assert set(os.listdir('/proc/self/fd')) <= fds_before
    hil = result.metrics['hil']
    assert 'dvl' not in hil['emulators'] and hil['setup']['dvl_format'] is None
    assert hil['drivers']['dvl']['by_type'].get('PD4', 0) >= 40 and hil['controller']['mode'] == 10
    # Every frame on the real line is one of the node's PWM commands, and the plant was driven by them.
    pwm_rows = {tuple(int(v) for v in row) for row in result.log.pwm}
    assert len(frames) >= 20 and all(f in pwm_rows for f in frames)
    assert hil['emulators']['thrusters']['source'] == 'thruster_pwm messages'
    assert hil['emulators']['thrusters']['pwm_frames'] >= 20
    assert result.log.x_truth[-1, 2] > result.log.x_truth[0, 2] + 0.05  # diving


def test_real_dvl_options_are_checked():
    with pytest.raises(HilError, match='not both'):
        HilOptions(dvl_port='/dev/DVL', dvl_udp=('127.0.0.1', 1035))
    with pytest.raises(HilError, match='goes with dvl_udp'):
        HilOptions(dvl_tcp=('127.0.0.1', 1033))


# -- command line ---------------------------------------------------------------------------------------------
def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'sim', 'hil', *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env={**os.environ, 'PYTHONWARNINGS': 'ignore'},
    )


def test_cli_writes_the_same_outputs_as_sim_run(tmp_path: Path):
    out = tmp_path / 'hil'
    proc = _cli('simulation1', '--out', str(out), '--duration', '2.5', '--json', '--corrupt', '1e-3',
                '--drop', 'depth=0.1', '--latency', 'imu=0.01', '--drift', 'dvl=0.05',
                '--unplug', 'depth=1:0.5', '--plots', 'position,quaternion,thrust,errors')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(proc.stdout)
    assert metrics == json.loads((out / 'metrics.json').read_text())
    assert (out / 'simulation1.bag').exists() and metrics['bag'] == str(out / 'simulation1.bag')
    assert {'position.png', 'quaternion.png', 'thrust.png', 'errors.png'} <= set(metrics['plots'])
    assert all((out / p).stat().st_size > 10_000 for p in metrics['plots'])
    hil = metrics['hil']
    assert hil['faults']['depth']['drop_rate'] == 0.1 and hil['faults']['thrusters']['corrupt_rate'] == 1e-3
    assert hil['emulators']['depth']['faults']['dropped'] >= 1
    assert hil['faults']['dvl']['drift'] == 0.05 and hil['faults']['imu']['latency'] == 0.01
    # the unplugged depth sensor's port disappeared: the driver saw it go and reopened it
    depth = hil['drivers']['depth']
    assert depth['disconnects'] == 1 and depth['opens'] == 2
    assert hil['emulators']['depth']['faults']['unplugged'] == pytest.approx(10, abs=2)


@pytest.mark.parametrize(
    ('args', 'message'),
    [
        (['--unplug', 'dvl=2'], 'expected DEVICE=START:DURATION'),
        (['--drop', 'sonar=0.1'], "unknown device 'sonar'"),
        (['--corrupt', '2'], 'probability in [0, 1]'),
        (['--imu-rate', '300'], 'must divide 800'),
        (['--imu-format', 'ascii', '--imu-rate', '200', '--duration', '2'], 'insufficient baud rate'),
    ],
)
def test_cli_errors_are_one_line(tmp_path: Path, args: list[str], message: str):
    proc = _cli('simulation1', '--out', str(tmp_path / 'x'), *args)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1 and 'Traceback' not in proc.stderr
