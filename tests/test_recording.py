"""bag_tools.writer: bus recordings read back by the real ROS 1 rosbag and by the mcap library."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bag_tools.writer import BagRecorder, BagWriter, ConnectionInfo, RecordingError, roslz4_compress
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types

TOPICS = TopicMap.default()

# Reads a bag with the Debian rosbag API (messages deserialised from the definitions stored in the bag).
ROSBAG_READ = r"""
import json, sys, rosbag
out = {'topics': {}, 'values': {}}
with rosbag.Bag(sys.argv[1]) as bag:
    info = bag.get_type_and_topic_info()
    out['compression'] = bag.get_compression_info().compression
    for topic, (typename, count, _, _) in info.topics.items():
        out['topics'][topic] = [typename, info.msg_types[typename], count]
    for topic, msg, t in bag.read_messages():
        v = out['values'].setdefault(topic, [])
        if msg._type == 'sensor_msgs/Imu':
            v.append([t.to_sec(), msg.header.stamp.to_sec(), msg.orientation.w, msg.angular_velocity.z])
        elif msg._type == 'std_msgs/Float32':
            v.append([t.to_sec(), msg.data])
        elif msg._type == 'sonia_common/BodyVelocityDVL':
            v.append([t.to_sec(), msg.xVelBtm, msg.velocity1])
        elif msg._type == 'std_msgs/UInt16MultiArray':
            v.append([t.to_sec(), list(msg.data)])
print(json.dumps(out))
"""


def _record(path: Path, compression: str, n: int = 50) -> BagRecorder:
    types = default_types()
    clock = SimClock(100.0)
    bus = Bus(types, clock)
    imu = bus.advertise(TOPICS['imu'].name, TOPICS['imu'].typename)
    depth = bus.advertise(TOPICS['depth'].name, TOPICS['depth'].typename)
    dvl = bus.advertise(TOPICS['dvl'].name, TOPICS['dvl'].typename)
    pwm = bus.advertise(TOPICS['thruster_pwm'].name, TOPICS['thruster_pwm'].typename)
    status = bus.advertise(TOPICS['status'].name, TOPICS['status'].typename, latched=True)
    rec = BagRecorder(path, types, compression, latched=[TOPICS['status'].name])
    bus.add_tap(rec.record)
    ex = Executor(bus)
    status.publish(types.new('std_msgs/String', data='ok'))
    for i in range(n):
        t = 100.0 + 0.01 * (i + 1)
        ex.run_until(t)
        stamp = types.new('builtin_interfaces/Time', sec=int(t), nanosec=round((t % 1) * 1e9))
        hdr = types.new('std_msgs/Header', stamp=stamp, frame_id='imu')
        imu.publish(
            types.new(
                'sensor_msgs/Imu',
                header=hdr,
                orientation=types.new('geometry_msgs/Quaternion', w=1.0),
                angular_velocity=types.new('geometry_msgs/Vector3', z=0.001 * i),
            )
        )
        if i % 5 == 0:
            depth.publish(types.new('std_msgs/Float32', data=0.5 + 0.01 * i))
            dvl.publish(types.new('sonia_common/BodyVelocityDVL', xVelBtm=0.1 * i, velocity1=float(i)))
            pwm.publish(types.new('std_msgs/UInt16MultiArray', data=np.full(8, 1500 + i, dtype=np.uint16)))
    rec.close()
    return rec


def rosbag_check_missing(path: Path) -> set[str]:
    """Run the real ``rosbag check``; the types it has no migration rule for (must be only those the peer lacks).

    Same md5sums but definitions without comments make rosbag check list a zero-rule "migration" for standard
    types (it compares full texts); those need no rule, so only types unknown to the peer's install remain.
    """
    check = subprocess.run(['rosbag', 'check', str(path)], capture_output=True, text=True, check=False)
    assert check.returncode == 0, check.stderr
    missing = set()
    lines = check.stdout.splitlines()
    for i, line in enumerate(lines):
        if line.strip().endswith('rules missing:'):
            missing.add(lines[i + 1].split('From:')[1].split('[')[0].strip())
    return missing


def _rosbag_read(ros1: str, path: Path) -> dict:
    proc = subprocess.run([ros1, '-c', ROSBAG_READ, str(path)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize('compression', ['none', 'bz2', 'lz4'])
def test_recorded_bag_is_read_by_real_rosbag(ros1: str, tmp_path: Path, compression: str) -> None:
    path = tmp_path / f'rec_{compression}.bag'
    rec = _record(path, compression)
    assert rec.count == 50 + 3 * 10 + 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # temp file renamed, nothing left over

    info = subprocess.run(['rosbag', 'info', str(path)], capture_output=True, text=True, check=False)
    assert info.returncode == 0, info.stderr
    assert re.search(rf'^compression:\s+{compression} ', info.stdout, re.M), info.stdout
    assert re.search(r'^messages:\s+81$', info.stdout, re.M)
    assert rosbag_check_missing(path) == {'sonia_common/BodyVelocityDVL'}

    got = _rosbag_read(ros1, path)
    types = default_types()
    assert got['compression'] == compression
    for key, count in (('imu', 50), ('depth', 10), ('dvl', 10), ('thruster_pwm', 10), ('status', 1)):
        spec = TOPICS[key]
        assert got['topics'][spec.name] == [spec.typename, types.md5sum(spec.typename), count]
    imu = got['values'][TOPICS['imu'].name]
    assert imu[0][0] == pytest.approx(100.01, abs=1e-9)  # record time = bus clock
    assert imu[7][1] == pytest.approx(100.08, abs=1e-6)  # header stamp survived
    assert imu[7][3] == pytest.approx(0.007)
    dvl = got['values'][TOPICS['dvl'].name]
    assert dvl[3][1:] == [pytest.approx(1.5), 15.0]
    assert got['values'][TOPICS['thruster_pwm'].name][2][1] == [1510] * 8


def test_roslz4_frame_layout() -> None:
    frame = roslz4_compress(b'x' * 100_000)
    flg, bd = frame[4], frame[5]
    assert frame[:4] == b'\x04\x22\x4d\x18'
    assert flg >> 6 == 1 and (flg >> 5) & 1 == 1  # version 01, independent blocks
    assert (flg >> 3) & 1 == 0 and (flg >> 2) & 1 == 1  # no content size, content checksum
    assert 4 <= (bd >> 4) & 7 <= 7  # block size ids roslz4 reads (64 KB..4 MB)


@pytest.mark.parametrize('compression', ['none', 'lz4', 'zstd'])
def test_recorded_mcap_is_read_by_mcap_library(tmp_path: Path, compression: str) -> None:
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    path = tmp_path / 'rec.mcap'
    _record(path, compression)
    types = default_types()
    with path.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == 'ros1'
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 81
        msgs = list(reader.iter_decoded_messages(topics=[TOPICS['dvl'].name]))
    assert len(msgs) == 10
    schema, channel, message, decoded = msgs[4]
    assert schema.name == 'sonia_common/BodyVelocityDVL' and schema.encoding == 'ros1msg'
    assert channel.metadata['md5sum'] == types.md5sum('sonia_common/BodyVelocityDVL')
    assert decoded.xVelBtm == pytest.approx(2.0)
    assert message.log_time == round(100.21 * 1e9)


def test_bad_format_and_compression_are_refused(tmp_path: Path) -> None:
    types = default_types()
    with pytest.raises(RecordingError, match='zstd.*not supported by the bag format'):
        BagRecorder(tmp_path / 'x.bag', types, 'zstd')
    with pytest.raises(RecordingError, match='bz2.*not supported by the mcap format'):
        BagRecorder(tmp_path / 'x.mcap', types, 'bz2')
    with pytest.raises(RecordingError, match='unknown output format'):
        BagRecorder(tmp_path / 'x.db3', types)
    with pytest.raises(RecordingError, match='does not exist'):
        BagRecorder(tmp_path / 'missing' / 'x.bag', types)
    assert list(tmp_path.iterdir()) == []


def test_exception_leaves_no_output_and_keeps_existing_file(tmp_path: Path) -> None:
    path = tmp_path / 'out.bag'
    path.write_bytes(b'previous run')
    info = ConnectionInfo('/x', 'std_msgs/Float32', default_types().md5sum('std_msgs/Float32'), 'float32 data\n')
    with pytest.raises(ZeroDivisionError), BagWriter(path) as w:
        conn = w.add_connection(info)
        w.write(conn, 1, b'\0\0\0\0')
        raise ZeroDivisionError
    assert path.read_bytes() == b'previous run'
    assert [p.name for p in tmp_path.iterdir()] == ['out.bag']
    with BagWriter(path) as w:  # a finished write replaces it
        w.write(w.add_connection(info), 1, b'\0\0\0\0')
    assert path.read_bytes().startswith(b'#ROSBAG V2.0\n')
