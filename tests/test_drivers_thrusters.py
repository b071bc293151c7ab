"""``python -m drivers thrusters``: thruster PWM -> SONIA's RS-485 frames through a real pseudo-terminal, with the
vehicle's slave (8 on AUV8, 5 on AUV7), the neutral frame on exit, a lost port reopened, and PWM from a real rospy
publisher on a real rosmaster (--ros1)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from test_drivers_serial import WAIT, FakeDevice

from drivers import rs485
from drivers.bus_messages import pwm_message
from drivers.thrusters import ThrusterProvider
from proc_control.config import load_vehicle
from proc_control.config.loader import resolve_vehicle
from proc_control.messages import Bus, TopicMap, WallClock, default_types

ROOT = Path(__file__).resolve().parents[1]
TOPICS = TopicMap.default()
PWM = (1500, 1532, 1468, 1900, 1100, 1500, 1600, 1400)
NEUTRAL = (1500,) * 8


def sonia_frame(slave: int, pwm: tuple[int, ...]) -> bytes:
    """The frame as sonia-interface.md writes it, built here independently of drivers.rs485."""
    data = b''.join(v.to_bytes(2, 'big') for v in pwm)
    ck = (0x3A + slave + 17 + len(data) + 0x0D + sum(data)) & 0xFFFF
    return bytes([0x3A, slave, 17, len(data)]) + data + ck.to_bytes(2, 'big') + b'\x0d'


def read_frames(dev: FakeDevice, count: int, timeout: float = WAIT) -> tuple[bytes, list[rs485.Rs485Frame]]:
    """Bytes on the other end of the pty until ``count`` frames decoded (or the timeout)."""
    decoder, raw, frames = rs485.Rs485Decoder(), b'', []
    deadline = time.monotonic() + timeout
    while len(frames) < count and time.monotonic() < deadline:
        chunk = dev.read_available(timeout=0.05)
        raw += chunk
        frames += decoder.feed(chunk)
    return raw, frames


@pytest.fixture
def device(tmp_path):
    dev = FakeDevice(tmp_path / 'RS485')
    yield dev
    dev.close()


class Running:
    """A ThrusterProvider serving its bus in a thread, as the command runs it."""

    def __init__(self, vehicle: str, port: Path) -> None:
        self.types = default_types()
        self.bus = Bus(self.types, WallClock())
        self.provider = ThrusterProvider(self.bus, load_vehicle(vehicle), TOPICS, str(port), reconnect_interval=0.05)
        self.tx = self.bus.subscribe(TOPICS.name('rs485_tx'), 'sonia_common/SendRS485Msg')
        self.stop = threading.Event()
        assert self.provider.start(connect_wait=WAIT)
        self.thread = threading.Thread(target=self.provider.serve, args=(self.stop,), daemon=True)
        self.thread.start()

    def publish(self, pwm) -> None:
        self.bus.publish(TOPICS.name('thruster_pwm'), pwm_message(self.types, pwm))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT)
        self.provider.close()


@pytest.mark.parametrize(('vehicle', 'slave'), [('auv8', 8), ('auv7', 5)])
def test_bus_pwm_arrives_as_sonias_frame_for_the_vehicles_board_then_neutral_on_close(device, vehicle, slave):
    run = Running(vehicle, device.path)
    try:
        run.publish(PWM)
        raw, frames = read_frames(device, 1)
        assert raw == sonia_frame(slave, PWM)
        assert [(f.slave, f.cmd, f.pwm()) for f in frames] == [(slave, 17, PWM)]
    finally:
        run.close()
    raw, frames = read_frames(device, 1)
    assert raw == sonia_frame(slave, NEUTRAL)  # the neutral frame, once, after the last command
    sent = [env.msg for env in run.tx.take()]
    assert [(int(m.slave), int(m.cmd), bytes(m.data)) for m in sent] == [
        (slave, 17, sonia_frame(slave, p)[4:20]) for p in (PWM, NEUTRAL)
    ]
    stats = run.provider.stats()
    assert (stats['sent'], stats['failed'], stats['clipped'], stats['refused']) == (2, 0, 0, 0)
    assert stats['neutral_sent'] is True and stats['slave'] == slave


def test_out_of_range_pwm_is_clipped_and_a_wrong_count_refused(device):
    run = Running('auv8', device.path)
    try:
        run.publish((2000, 900, 1500, 1500, 1500, 1500, 1500, 1500))
        run.publish((1500,) * 7)
        run.publish(PWM)  # in order on the bus: its frame arriving means the two before were handled
        raw, _ = read_frames(device, 2)
    finally:
        run.close()
    assert raw == sonia_frame(8, (1900, 1100, 1500, 1500, 1500, 1500, 1500, 1500)) + sonia_frame(8, PWM)
    stats = run.provider.stats()
    assert (stats['sent'], stats['clipped'], stats['refused']) == (3, 1, 1)


def test_a_lost_port_is_reopened_and_commands_resume(device):
    run = Running('auv8', device.path)
    try:
        device.unplug()
        deadline = time.monotonic() + WAIT
        while run.provider.reader.connected.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)
        run.publish(PWM)  # the port is down: counted as failed, not raised
        deadline = time.monotonic() + WAIT
        while run.provider.bridge.failed == 0 and time.monotonic() < deadline:
            time.sleep(0.01)
        device.plug()
        assert run.provider.reader.connected.wait(WAIT)
        run.publish(NEUTRAL[:4] + PWM[4:])
        raw, _ = read_frames(device, 1)
    finally:
        run.close()
    assert raw == sonia_frame(8, NEUTRAL[:4] + PWM[4:])
    stats = run.provider.stats()
    assert (stats['sent'], stats['failed']) == (2, 1)
    assert (stats['link']['opens'], stats['link']['disconnects']) == (2, 1)


def _command(*args: str, env=None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, '-m', 'drivers', 'thrusters', *args],
        cwd=ROOT,
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def _stats(stderr: str) -> dict:
    return json.loads(stderr.strip().splitlines()[-1])['stats']


def test_command_sends_the_neutral_frame_at_the_end_and_a_file_without_the_slave_means_power_management(
    device, tmp_path
):
    data, _ = resolve_vehicle('auv7')
    del data['power']['rs485_slave']  # as SONIA's own parameter files: no such key
    vehicle = tmp_path / 'sonia.yaml'
    vehicle.write_text(yaml.safe_dump(data))
    proc = _command('--port', str(device.path), '--vehicle', str(vehicle), '--duration', '0.2', '--quiet')
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    raw, _ = read_frames(device, 1)
    assert raw == sonia_frame(8, NEUTRAL)
    assert _stats(err)['sent'] == 1 and out == ''


PWM_SOURCE = r"""
import sys, time, rospy
from std_msgs.msg import UInt16MultiArray
pwm_topic, tx_topic, values = sys.argv[1], sys.argv[2], [int(v) for v in sys.argv[3].split(',')]
rospy.init_node('pwm_source')
got = []
rospy.Subscriber(tx_topic, rospy.AnyMsg, lambda m: got.append(m._buff))  # SendRS485Msg as raw ROS 1 bytes
pub = rospy.Publisher(pwm_topic, UInt16MultiArray, queue_size=10)
deadline = time.time() + 40
while not got and not rospy.is_shutdown() and time.time() < deadline:
    pub.publish(UInt16MultiArray(data=values))
    time.sleep(0.05)
print(bytes(got[0]).hex() if got else '', flush=True)
"""


def test_ros1_pwm_from_a_real_rospy_publisher_reaches_the_port(rosmaster, device):
    proc = _command('--port', str(device.path), '--ros1', '--quiet', '--vehicle', 'auv7', env=rosmaster.env)
    source = rosmaster.peer(PWM_SOURCE, TOPICS.name('thruster_pwm'), TOPICS.name('rs485_tx'), ','.join(map(str, PWM)))
    try:
        out, err = source.communicate(timeout=60)
        assert source.returncode == 0, err
        proc.send_signal(signal.SIGTERM)  # docker stop
        _, cmd_err = proc.communicate(timeout=20)
    finally:
        for p in (source, proc):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert proc.returncode == 0, cmd_err
    stats = _stats(cmd_err)
    raw, frames = read_frames(device, stats['sent'])
    # Commands while the publisher ran (at least the one it saw echoed), then exactly one neutral frame, last.
    assert len(frames) == stats['sent'] >= 2 and stats['failed'] == 0 and stats['neutral_sent'] is True
    assert [f.pwm() for f in frames] == [PWM] * (len(frames) - 1) + [NEUTRAL]
    assert raw == sonia_frame(5, PWM) * (len(frames) - 1) + sonia_frame(5, NEUTRAL)
    # What the node published on ROS is the same command, as SONIA's SendRS485Msg.
    msg = default_types().deserialize(bytes.fromhex(out.strip()), 'sonia_common/SendRS485Msg')
    assert (int(msg.slave), int(msg.cmd), bytes(msg.data)) == (5, 17, sonia_frame(5, PWM)[4:20])


def _compose_services() -> dict:
    return yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())['services']


def test_compose_driver_services_are_valid_drivers_commands():
    import argparse

    from drivers import cmd_stream, cmd_thrusters

    modules = {'stream': cmd_stream, 'thrusters': cmd_thrusters}
    drivers = {name: s['entrypoint'] for name, s in _compose_services().items() if s.get('entrypoint')}
    assert set(drivers) == {'provider_imu', 'provider_depth', 'provider_dvl', 'provider_thruster'}
    for name, argv in drivers.items():
        assert argv[:3] == ['python', '-m', 'drivers'], name
        parser = argparse.ArgumentParser()
        modules[argv[3]].add_arguments(parser)
        args = parser.parse_args(argv[4:])
        assert args.ros1 and args.quiet, name
    assert 'devices' not in _compose_services()['provider_dvl']


def test_compose_thruster_service_takes_the_vehicle_from_auv(device):
    argv = _compose_services()['provider_thruster']['entrypoint']
    args = [device.path.as_posix() if a == '/dev/RS485' else a for a in argv[4:] if a != '--ros1']
    env = {k: v for k, v in os.environ.items() if k not in ('AUV', 'LOCAL_AUV')}
    proc = _command(*args, '--duration', '0.2', env={**env, 'AUV': 'LOCAL', 'LOCAL_AUV': 'AUV7'})
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    raw, _ = read_frames(device, 1)
    assert raw == sonia_frame(5, NEUTRAL) and _stats(err)['slave'] == 5


def test_vehicle_from_auv_as_the_entrypoint_selects_it():
    from proc_control.config import ConfigError, vehicle_from_environment

    assert vehicle_from_environment({}) == 'auv8'
    assert vehicle_from_environment({'AUV': 'AUV7'}) == 'auv7'
    assert vehicle_from_environment({'AUV': 'LOCAL', 'LOCAL_AUV': 'AUV7'}) == 'auv7'
    with pytest.raises(ConfigError, match="AUV must be AUV8, AUV7 or LOCAL .* got 'AUV9'"):
        vehicle_from_environment({'AUV': 'AUV9'})
