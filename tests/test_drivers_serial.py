"""Links through real pseudo-terminals (os.openpty + pyserial at 115200 baud) and real sockets on 127.0.0.1:
fake VN-100 and DVL streams, unplug and replug, back-pressure, no frame lost, DVL over UDP and TCP, the
thruster bridge writing RS-485 bytes, and the stream CLI."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import pytest

from conftest import wait_for
from drivers import pathfinder, rs485, vn100
from drivers.adapters import SensorDriver, ThrusterBridge
from drivers.bus_messages import dvl_message, imu_message, pwm_message
from drivers.devices import DEVICES
from drivers.framing import decode_all
from drivers.links import SerialReader, TcpCommander, UdpReader
from proc_control.messages import Bus, TopicMap, WallClock, default_types

ROOT = Path(__file__).resolve().parents[1]
WAIT = 10.0  # generous upper bound for a loaded CI machine; the tests wait on events, not on time


class FakeDevice:
    """A pseudo-terminal playing the sensor, reached through a stable symlink (like udev's /dev/IMU).

    ``unplug()`` closes the master side (the reader sees EIO, as with a pulled USB adapter) and removes the link;
    ``plug()`` creates a new pty behind the same path.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.master: int | None = None
        self._slave: int | None = None
        self.plug()

    def plug(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        if self.path.is_symlink():
            self.path.unlink()
        self.path.symlink_to(os.ttyname(self._slave))

    def unplug(self) -> None:
        self.path.unlink()  # first, so that the reader cannot reopen the dying pty through the link
        for fd in (self.master, self._slave):
            if fd is not None:
                os.close(fd)
        self.master = self._slave = None

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]

    def read_available(self, timeout: float = WAIT, want: int = 1) -> bytes:
        out = b''
        deadline = time.monotonic() + timeout
        os.set_blocking(self.master, False)
        try:
            while len(out) < want and time.monotonic() < deadline:
                try:
                    out += os.read(self.master, 4096)
                except BlockingIOError:
                    time.sleep(0.002)
        finally:
            os.set_blocking(self.master, True)
        return out

    def close(self) -> None:
        if self.master is not None:
            self.unplug()


@pytest.fixture
def device(tmp_path):
    dev = FakeDevice(tmp_path / 'IMU')
    yield dev
    dev.close()


def qmr(i: int) -> bytes:
    return vn100.encode_ascii('VNQMR', [0, 0, 0, 1, 0.1, 0.2, 0.3, 0, 0, -9.81, 0.01, 0.02, 0.03], count=i)


class Collector:
    def __init__(self) -> None:
        self.items: list = []
        self.event = threading.Event()

    def __call__(self, item) -> None:
        self.items.append(item)

    def frames(self, kind: str | None = None) -> list:
        return [x for x in self.items if getattr(x, 'kind', None) == kind or (kind is None and hasattr(x, 'kind'))]


def test_vn100_stream_no_frame_lost_while_the_reader_keeps_up(device):
    got = Collector()
    with SerialReader(str(device.path), vn100.Vn100Decoder(), got, baud=115200) as reader:
        assert reader.connected.wait(WAIT)
        n = 3000
        writer = threading.Thread(target=device.write, args=(b''.join(qmr(i) for i in range(n)),))
        writer.start()
        writer.join(WAIT)
        assert wait_for(lambda: len(got.items) >= n)
        stats = reader.stats()
    assert [x.count for x in got.items] == list(range(n))
    assert stats['frames'] == n and stats['bad_checksums'] == 0 and stats['resyncs'] == 0
    assert stats['bytes'] == sum(len(qmr(i)) for i in range(n)) and stats['opens'] == 1


def test_garbage_on_the_line_then_frames_resume(device):
    got = Collector()
    with SerialReader(str(device.path), vn100.Vn100Decoder(), got) as reader:
        assert reader.connected.wait(WAIT)
        bad = bytearray(qmr(1))
        bad[10] ^= 0x04
        device.write(qmr(0) + b'\x00\xff\xfe noise $VN' + bytes(bad) + qmr(2))
        assert wait_for(lambda: len(got.frames('VNQMR')) == 2)
        stats = reader.stats()
    assert [x.count for x in got.frames('VNQMR')] == [0, 2]
    assert stats['bad_checksums'] >= 1 and stats['resyncs'] >= 1


def test_unplug_and_replug(device):
    got = Collector()
    with SerialReader(str(device.path), vn100.Vn100Decoder(), got, reconnect_interval=0.02) as reader:
        assert reader.connected.wait(WAIT)
        device.write(qmr(0) + qmr(1))
        assert wait_for(lambda: len(got.items) == 2)
        device.unplug()
        assert wait_for(lambda: not reader.connected.is_set())
        assert reader.write(b'x') is False  # writing to a missing port fails, without raising
        time.sleep(0.1)  # the reader keeps trying while the device is away
        assert reader.link.disconnects == 1 and reader.running
        device.plug()
        assert reader.connected.wait(WAIT)
        device.write(qmr(2))
        assert wait_for(lambda: len(got.items) == 3)
        stats = reader.stats()
    assert [x.count for x in got.items] == [0, 1, 2]
    assert stats['opens'] == 2 and stats['disconnects'] == 1 and stats['read_errors'] >= 1


def test_back_pressure_reaches_the_writer_and_nothing_is_lost(device):
    gate = threading.Event()
    got = Collector()

    def slow(item) -> None:
        gate.wait(WAIT)  # the consumer is stuck: the reader stops reading
        got(item)

    stream = b''.join(qmr(i) for i in range(20_000))
    with SerialReader(str(device.path), vn100.Vn100Decoder(), slow) as reader:
        assert reader.connected.wait(WAIT)
        os.set_blocking(device.master, False)
        sent = 0
        blocked = False
        while sent < len(stream):
            try:
                sent += os.write(device.master, stream[sent : sent + 4096])
            except BlockingIOError:
                blocked = True  # the kernel buffers are full: back-pressure has reached the sensor side
                break
        os.set_blocking(device.master, True)
        assert blocked and sent < len(stream)
        gate.set()
        device.write(stream[sent:])
        assert wait_for(lambda: len(got.items) == 20_000)
        stats = reader.stats()
    assert [x.count for x in got.items] == list(range(20_000))
    assert stats['bad_checksums'] == 0 and stats['handler_errors'] == 0


def test_bus_never_blocks_the_reader_and_a_handler_error_is_counted(device):
    types = default_types()
    bus = Bus(types, WallClock())
    spec = TopicMap.default()['imu']
    driver = SensorDriver(bus, spec.name, spec.typename, imu_message)
    sub = bus.subscribe(spec.name, spec.typename, callback=lambda m: None, queue_size=5)  # never spun here

    calls = {'n': 0}

    def handle(item) -> None:
        calls['n'] += 1
        if calls['n'] == 3:
            raise RuntimeError('a consumer bug')
        driver.handle(item)

    with SerialReader(str(device.path), vn100.Vn100Decoder(), handle) as reader:
        assert reader.connected.wait(WAIT)
        device.write(b''.join(qmr(i) for i in range(500)) + vn100.encode_error(4))
        assert wait_for(lambda: calls['n'] == 501)
        stats = reader.stats()
    assert driver.published == 499 and driver.skipped == 1  # VNERR is not an Imu
    assert stats['handler_errors'] == 1
    assert sub.received == 499 and sub.dropped == 494 and len(sub.queue) == 5
    assert sub.queue[-1].msg.orientation.w == 1.0


def test_timeout_is_counted_and_flushes_a_cut_frame(device):
    got = Collector()
    with SerialReader(str(device.path), vn100.Vn100Decoder(), got, timeout=0.1) as reader:
        assert reader.connected.wait(WAIT)
        device.write(qmr(0) + qmr(1)[:30])
        assert wait_for(lambda: reader.link.timeouts == 1)
        assert wait_for(lambda: len(got.items) == 2)
    assert got.items[0].count == 0 and got.items[1].kind == 'truncated'


def test_dvl_serial_stream_to_body_velocity(tmp_path):
    dev = FakeDevice(tmp_path / 'DVL')
    try:
        bus = Bus(default_types(), WallClock())
        spec = TopicMap.default()['dvl']
        driver = SensorDriver(bus, spec.name, spec.typename, dvl_message)
        sub = bus.subscribe(spec.name, spec.typename, queue_size=None)
        frames = [
            pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * i, -0.002 * i, 0.0))) for i in range(200)
        ]
        with SerialReader(str(dev.path), pathfinder.PathfinderDecoder(), driver.handle) as reader:
            assert reader.connected.wait(WAIT)
            dev.write(b'\x7d\x00garbage'.join(frames))
            assert wait_for(lambda: driver.published == 200)
        msgs = [e.msg for e in sub.take()]
        assert [round(m.xVelBtm * 1000) for m in msgs] == list(range(200))
        assert msgs[7].yVelBtm == -0.014 and msgs[0].header.frame_id == '/Vessel'
    finally:
        dev.close()


def test_dvl_over_udp_on_loopback():
    bus = Bus(default_types(), WallClock())
    spec = TopicMap.default()['dvl']
    driver = SensorDriver(bus, spec.name, spec.typename, dvl_message)
    sub = bus.subscribe(spec.name, spec.typename, queue_size=None)
    good = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.25, 0.5, -0.125, 0.0), (2, 2, 2, 2)))
    bad = bytearray(good)
    bad[7] ^= 1
    with UdpReader(('127.0.0.1', 0), pathfinder.PathfinderDecoder(), driver.handle, sender='127.0.0.1') as reader:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for datagram in (
                good,
                bytes(bad),
                good[:30],
                good,
                pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((1.0, 0, 0))),
            ):
                tx.sendto(datagram, reader.address)
            assert wait_for(lambda: driver.published == 3 and reader.decoder.stats.bad_checksums == 1)
        finally:
            tx.close()
        stats = reader.stats()
    msgs = [e.msg for e in sub.take()]
    assert [(m.xVelBtm, m.yVelBtm, m.zVelBtm) for m in msgs] == [(0.25, 0.5, -0.125)] * 2 + [(1.0, 0.0, 0.0)]
    assert stats['frames'] == 3 and stats['bad_checksums'] == 1 and stats['malformed'] + stats['resyncs'] >= 1


def _udp_from(host: str) -> socket.socket:
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind((host, 0))  # 127.0.0.0/8 is all loopback on Linux: two distinct senders on one machine
    return tx


def test_dvl_udp_decodes_only_its_device_datagrams():
    # Issue 19 item 3: the UDP socket took datagrams from any sender (a 64 KB datagram of ':' cost 5 s of CPU).
    bus = Bus(default_types(), WallClock())
    spec = TopicMap.default()['dvl']
    driver = SensorDriver(bus, spec.name, spec.typename, dvl_message)
    sub = bus.subscribe(spec.name, spec.typename, queue_size=None)
    real = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.25, 0.5, -0.125, 0.0), (2, 2, 2, 2)))
    spoof = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((9.0, -9.0, 9.0, 0.0), (2, 2, 2, 2)))
    device, attacker = _udp_from('127.0.0.2'), _udp_from('127.0.0.1')
    try:
        with UdpReader(('127.0.0.1', 0), pathfinder.PathfinderDecoder(), driver.handle, sender='127.0.0.2') as reader:
            # one big datagram at a time: the socket's receive buffer (~200 KB) must not drop them
            for i in range(5):
                attacker.sendto(spoof, reader.address)
                attacker.sendto(b':' * 65_507, reader.address)
                assert wait_for(lambda i=i: reader.foreign_datagrams == 2 * i + 2)
            for i in range(3):
                device.sendto(b':' * 65_507, reader.address)  # the device's own garbage: decoded, linear work
                assert wait_for(lambda i=i: reader.decoder.stats.bytes == (i + 1) * 65_507)
            device.sendto(real, reader.address)
            assert wait_for(lambda: driver.published == 1 and reader.foreign_datagrams == 10)
            stats = reader.stats()
    finally:
        device.close()
        attacker.close()
    assert [(m.xVelBtm, m.yVelBtm, m.zVelBtm) for m in (e.msg for e in sub.take())] == [(0.25, 0.5, -0.125)]
    assert stats['foreign_datagrams'] == 10 and stats['frames'] == 1
    assert stats['bytes'] == 3 * 65_507 + len(real)  # the foreign bytes never reached the decoder
    assert stats['scanned'] <= 4 * stats['bytes']


def test_dvl_udp_default_sender_is_sonias_dvl_and_none_accepts_any():
    real = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.25, 0.5, -0.125, 0.0), (2, 2, 2, 2)))
    tx = _udp_from('127.0.0.1')
    frames: list = []
    try:
        with UdpReader(('127.0.0.1', 0), pathfinder.PathfinderDecoder(), frames.append) as strict:
            assert strict.sender == '192.168.0.32'
            tx.sendto(real, strict.address)
            assert wait_for(lambda: strict.foreign_datagrams == 1)
        assert frames == []
        with UdpReader(('127.0.0.1', 0), pathfinder.PathfinderDecoder(), frames.append, sender=None) as anyone:
            tx.sendto(real, anyone.address)
            assert wait_for(lambda: len(frames) == 1)
            assert anyone.foreign_datagrams == 0
    finally:
        tx.close()


def test_stream_cli_udp_sender_option(tmp_path):
    # drivers stream --udp: the sender option is validated at start (an unresolvable host: exit 2, one line)
    cmd = ['stream', 'pathfinder', '--udp', '127.0.0.1:0', '--udp-sender', 'no.such.host.invalid', '--duration', '0.1']
    proc = subprocess.run(
        [sys.executable, '-m', 'drivers', *cmd],
        cwd=ROOT, capture_output=True, text=True, timeout=WAIT, env={**os.environ, 'PYTHONPATH': str(ROOT)},
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "cannot resolve the UDP sender 'no.such.host.invalid'" in proc.stderr
    assert 'Traceback' not in proc.stderr


def test_dvl_configuration_script_over_tcp_with_reconnect():
    server = socket.socket()
    server.bind(('127.0.0.1', 0))
    server.listen(2)
    server.settimeout(WAIT)  # accept() must not outlive the test
    received: list[bytes] = []

    def serve(conns: int) -> None:
        for _ in range(conns):
            try:
                conn, _ = server.accept()
            except OSError:
                return
            with conn:
                conn.settimeout(WAIT)
                data = b''
                while not data.endswith(b'CS\r') and not data.endswith(b'===\r'):
                    chunk = conn.recv(4096)
                    if not chunk:
                        break
                    data += chunk
                conn.sendall(b'>')
            received.append(data)  # after the close: the client must find the connection gone

    t = threading.Thread(target=serve, args=(2,), daemon=True)
    t.start()
    try:
        cmd = TcpCommander(server.getsockname())
        script = pathfinder.config_script(4)
        assert cmd.send_script(script) == len(script)
        assert cmd.read_replies(WAIT) == b'>'
        # The DVL dropped the connection: the next command notices and reconnects.
        assert wait_for(lambda: len(received) == 1)
        assert cmd.send(b'===\r') is True
        t.join(WAIT)
        cmd.close()
    finally:
        server.close()
    assert received[0] == b''.join(script)
    assert received[1] == b'===\r'
    assert cmd.link.opens == 2 and cmd.link.disconnects == 1


def test_thruster_bridge_writes_rs485_on_a_pty(tmp_path):
    dev = FakeDevice(tmp_path / 'RS485')
    try:
        types = default_types()
        bus = Bus(types, WallClock())
        topics = TopicMap.default()
        with SerialReader(str(dev.path), rs485.Rs485Decoder()) as port:
            assert port.connected.wait(WAIT)
            ThrusterBridge(bus, topics['thruster_pwm'].name, None, rs485.Rs485Ids.from_types(types), write=port.write)
            pwm = (1500, 1532, 1468, 1900, 1100, 1500, 1600, 1400)
            bus.publish(topics['thruster_pwm'].name, pwm_message(types, pwm))
            bus.spin_once()
            data = dev.read_available(want=23)
        frames = decode_all(rs485.Rs485Decoder(), data)
        assert len(frames) == 1 and (frames[0].slave, frames[0].cmd, frames[0].pwm()) == (8, 17, pwm)
    finally:
        dev.close()


def test_write_fails_cleanly_when_the_port_was_never_there(tmp_path):
    reader = SerialReader(str(tmp_path / 'missing'), rs485.Rs485Decoder(), reconnect_interval=0.01)
    with reader:
        time.sleep(0.05)
        assert reader.write(b'abc') is False and not reader.connected.is_set() and reader.running
    assert reader.link.opens == 0 and reader.link.write_failures == 1


def test_stream_cli_publishes_imu_messages(device):
    proc = subprocess.Popen(
        [sys.executable, '-m', 'drivers', 'stream', 'vn100', '--port', str(device.path), '--count', '3'],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 30
        i = 0
        while proc.poll() is None and time.monotonic() < deadline:
            device.write(qmr(i))  # until the command has opened the port and seen 3 messages
            i += 1
            time.sleep(0.02)
        out, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    lines = [json.loads(x) for x in out.decode().splitlines()]
    assert len(lines) == 3
    assert {x['topic'] for x in lines} == {TopicMap.default()['imu'].name}
    assert lines[0]['type'] == 'sensor_msgs/Imu' and lines[0]['msg']['orientation']['w'] == 1.0
    assert b'"published"' in err or b"'published'" in err


def test_devices_registry_matches_topic_types():
    topics = TopicMap.default()
    for name, dev in DEVICES.items():
        if dev.topic_key:
            assert topics[dev.topic_key].typename in (
                'sensor_msgs/Imu',
                'sonia_common/BodyVelocityDVL',
                'std_msgs/Float32',
            )
        assert dev.decoder().stats.frames == 0, name


def test_pty_raw_mode_keeps_control_bytes(device):
    # Bytes that a cooked tty would translate (CR, XON/XOFF, ^C) reach the decoder unchanged: RS-485 checksums
    # and binary frames contain them.
    got = Collector()
    payload = bytes([0x0D, 0x11, 0x13, 0x03, 0x0A, 0x7F])
    frame = rs485.encode_frame(8, 99, payload)
    with SerialReader(str(device.path), rs485.Rs485Decoder(), got) as reader:
        assert reader.connected.wait(WAIT)
        device.write(frame)
        assert wait_for(lambda: len(got.items) == 1)
    assert got.items[0].data == payload


def test_stream_cli_dvl_over_udp_configured_over_tcp():
    server = socket.socket()
    server.bind(('127.0.0.1', 0))
    server.listen(1)
    server.settimeout(WAIT)
    received = bytearray()

    def serve() -> None:
        try:
            conn, _ = server.accept()
        except OSError:
            return
        with conn:
            conn.settimeout(WAIT)
            while not received.endswith(b'CS\r'):
                chunk = conn.recv(4096)
                if not chunk:
                    return
                received.extend(chunk)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(('127.0.0.1', 0))
    udp_port = probe.getsockname()[1]
    probe.close()
    tcp = f'127.0.0.1:{server.getsockname()[1]}'
    args = [
        'stream',
        'pathfinder',
        '--udp',
        f'127.0.0.1:{udp_port}',
        '--tcp',
        tcp,
        '--configure',
        'pd5',
        '--count',
        '2',
    ]
    proc = subprocess.Popen(
        [sys.executable, '-m', 'drivers', *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (0, 0, 0, 0), (0, 0, 0, 0))
    frame = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.2, 0.0, -0.05), pd5=ext))
    try:
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            tx.sendto(frame, ('127.0.0.1', udp_port))
            time.sleep(0.02)
        out, err = proc.communicate(timeout=WAIT)
    finally:
        tx.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        t.join(WAIT)
        server.close()
    assert proc.returncode == 0, err
    msgs = [json.loads(x) for x in out.decode().splitlines()]
    assert len(msgs) == 2 and msgs[0]['topic'] == TopicMap.default()['dvl'].name
    assert (msgs[0]['msg']['xVelBtm'], msgs[0]['msg']['zVelBtm']) == (0.2, -0.05)
    assert bytes(received) == b''.join(pathfinder.config_script(5))


def test_write_to_a_stuck_device_fails_instead_of_blocking(device):
    with SerialReader(str(device.path), rs485.Rs485Decoder(), write_timeout=0.01) as port:
        assert port.connected.wait(WAIT)
        chunk = bytes(8192)
        results = []
        while len(results) < 200 and (not results or results[-1]):
            results.append(port.write(chunk))  # nobody reads the other side: the OS buffer fills
        assert results[0] is True and results[-1] is False
        assert port.link.write_failures >= 1 and port.running
        drained = device.read_available(timeout=1.0, want=len(chunk) * results.count(True))
        assert len(drained) >= len(chunk)
        assert port.write(b'again') is True


def test_stream_cli_says_once_that_the_port_is_missing_then_that_it_opened(tmp_path):
    """`drivers stream vn100 --port /dev/IMU` with no device: one warning with the reason and the retry period (the
    retries every 0.2 s stay at DEBUG), then one line when the device appears, and its messages flow."""
    path = tmp_path / 'IMU'
    proc = subprocess.Popen(
        [sys.executable, '-m', 'drivers', 'stream', 'vn100', '--port', str(path), '--count', '2', '--duration', '30'],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stderr is not None and proc.stdout is not None
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(line.decode() for line in proc.stderr), daemon=True)
    reader.start()
    dev = None
    try:
        # the device appears only after the driver has said it is missing (its start-up is slow on a loaded machine)
        assert wait_for(lambda: any('unavailable' in line for line in lines), 30), lines
        time.sleep(0.6)  # several retry periods without a device
        dev = FakeDevice(path)
        deadline = time.monotonic() + 30
        i = 0
        while proc.poll() is None and time.monotonic() < deadline:
            dev.write(qmr(i))
            i += 1
            time.sleep(0.02)
        out = proc.stdout.read()
        proc.wait(WAIT)
        reader.join(WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if dev is not None:
            dev.close()
    err = ''.join(lines)
    assert proc.returncode == 0, err
    log = [line for line in err.splitlines() if 'serial port' in line]
    assert len(log) == 2, err
    assert 'WARNING' in log[0] and f'serial port {path} unavailable (No such file or directory)' in log[0]
    assert 'retrying every 0.2 s' in log[0]
    assert 'INFO' in log[1] and log[1].endswith(f'serial port {path} open')
    assert len(out.decode().splitlines()) == 2


def test_serial_reader_reports_a_lost_port_once(device, caplog):
    reader = SerialReader(str(device.path), vn100.Vn100Decoder(), reconnect_interval=0.01)
    with caplog.at_level('DEBUG', logger='drivers.links'), reader:
        assert reader.connected.wait(WAIT)
        device.unplug()
        assert wait_for(lambda: reader.link.disconnects == 1)
        time.sleep(0.2)  # about 20 failed reopens
        device.plug()
        assert wait_for(lambda: reader.link.opens == 2)
    records = [(r.levelname, r.getMessage()) for r in caplog.records]
    loud = [r for r in records if r[0] != 'DEBUG']
    assert loud == [
        ('WARNING', f'serial port {device.path} lost; reopening every 0.01 s'),
        ('INFO', f'serial port {device.path} open'),
    ]
    assert sum('still unavailable' in m for _, m in records) >= 5
