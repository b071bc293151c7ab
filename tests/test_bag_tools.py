"""bag_tools info/convert on bags written by the real Debian rosbag (SONIA topics, genpy dynamic sonia_common),
damaged bags, and the real 2017 SONIA recording."""

from __future__ import annotations

import hashlib
import json
import re
import signal
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import pytest
from test_recording import rosbag_check_missing

from bag_tools.convert import convert
from bag_tools.inspect import inspect
from bag_tools.reader import open_reader
from conftest import LEGACY_BAG, _ros1_missing, wait_for
from proc_control.messages import TopicMap, default_types

TOPICS = TopicMap.default()
MSG_DIR = Path(__file__).resolve().parents[1] / 'proc_control' / 'messages' / 'msg' / 'sonia_common'

# Writes a SONIA-like bag with the real rosbag: IMU 100 Hz, DVL and depth 20 Hz (genpy dynamic sonia_common),
# thruster PWM 10 Hz, a type unknown to the project, and planted defects (NaN, a non-unit quaternion, a stamp
# going backwards, a stamp 5 s off).
WRITER = r"""
import sys, math, rosbag, rospy, genpy.dynamic
from std_msgs.msg import Header, Float32, UInt16MultiArray, UInt8, Bool
from sensor_msgs.msg import Imu
path, compression, msg_dir = sys.argv[1], sys.argv[2], sys.argv[3]
sep = '\n' + '=' * 80 + '\n'
dvl_text = open(msg_dir + '/BodyVelocityDVL.msg').read() + sep + 'MSG: std_msgs/Header\n' + Header._full_text
DVL = genpy.dynamic.generate_dynamic('sonia_common/BodyVelocityDVL', dvl_text)['sonia_common/BodyVelocityDVL']
Weird = genpy.dynamic.generate_dynamic('sonia_test/Weird', 'float64 value\nstring note\n')['sonia_test/Weird']
t0 = 1600000000.0
with rosbag.Bag(path, 'w', compression=compression, chunk_threshold=16 * 1024) as bag:
    bag.write('/provider_kill_mission/kill_switch_msg', Bool(True), rospy.Time.from_sec(t0))
    for i in range(300):
        t = t0 + 0.01 * i
        stamp = rospy.Time.from_sec(t)
        imu = Imu()
        imu.header.stamp = stamp
        imu.header.frame_id = 'imu'
        yaw = 0.001 * i
        imu.orientation.w, imu.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
        imu.angular_velocity.z = 0.1
        if i == 50:
            imu.angular_velocity.x = float('nan')
        if i == 60:
            imu.orientation.w = 2.0
        if i == 70:
            imu.header.stamp = rospy.Time.from_sec(t - 0.5)
        if i == 80:
            imu.header.stamp = rospy.Time.from_sec(t + 5.0)
        bag.write('/provider_imu/imu_info', imu, stamp)
        if i % 5 == 0:
            dvl = DVL()
            dvl.header.stamp = stamp
            dvl.xVelBtm = 0.2
            bag.write('/provider_dvl/dvl_velocity', dvl, stamp)
            bag.write('/provider_depth/depth', Float32(1.0 + 0.001 * i), stamp)
        if i % 10 == 0:
            bag.write('/provider_thruster/thruster_pwm', UInt16MultiArray(data=[1500 + i] * 8), stamp)
            bag.write('/sonia_test/weird', Weird(value=i, note='n%d' % i), stamp)
print(DVL._md5sum, Weird._md5sum)
"""

READ_BACK = r"""
import sys, json, rosbag
out = {}
with rosbag.Bag(sys.argv[1]) as bag:
    info = bag.get_type_and_topic_info()
    for topic, tt in info.topics.items():
        out[topic] = [tt.msg_type, info.msg_types[tt.msg_type], tt.message_count]
    weird = [m.value for _, m, _ in bag.read_messages(topics=['/sonia_test/weird'])]
    dvl = [m.xVelBtm for _, m, _ in bag.read_messages(topics=['/provider_dvl/dvl_velocity'])]
print(json.dumps({'topics': out, 'weird': weird, 'dvl': dvl}))
"""


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope='module')
def ros_bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    missing = _ros1_missing()
    if missing:
        pytest.skip(f'real ROS 1 not available: {missing}')
    root = tmp_path_factory.mktemp('rosbags')
    out: dict[str, Path] = {}
    for comp in ('none', 'bz2', 'lz4'):
        path = root / f'sonia_{comp}.bag'
        proc = subprocess.run(
            ['/usr/bin/python3', '-c', WRITER, str(path), comp, str(MSG_DIR)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        out[comp] = path
    out['md5'] = proc.stdout.split()  # type: ignore[assignment]
    return out


def _read_back(path: Path) -> dict:
    proc = subprocess.run(['/usr/bin/python3', '-c', READ_BACK, str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'bag_tools', *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('comp', ['none', 'bz2', 'lz4'])
def test_info_on_real_rosbag_output(ros_bags: dict, comp: str) -> None:
    path = ros_bags[comp]
    before = _sha(path)
    proc = _cli('info', str(path), '--json')
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert _sha(path) == before  # input never modified
    assert info['compression'] == comp
    assert info['messages'] == 1 + 300 + 60 + 60 + 30 + 30
    topics = info['topics']
    imu = topics[TOPICS['imu'].name]
    assert imu['count'] == 300 and imu['rate_hz'] == pytest.approx(100.0, rel=1e-3)
    assert topics[TOPICS['dvl'].name]['rate_hz'] == pytest.approx(20.0, rel=1e-3)
    v = imu['validity']
    assert v['non_finite']['count'] == 1 and v['non_finite']['first_t'] == pytest.approx(1600000000.5)
    assert 'angular_velocity.x' in v['non_finite']['example']
    assert v['non_unit_quaternion']['count'] == 1 and '|q|=2' in v['non_unit_quaternion']['example']
    # stamp 70 goes back 0.5 s (backwards at 70), stamp 80 is 5 s ahead (far, and 81 then goes backwards)
    assert v['stamp_backwards']['count'] == 2
    assert v['stamp_far_from_record_time']['count'] == 1 and imu['max_stamp_offset'] == pytest.approx(5.0, abs=1e-3)
    assert not imu['valid'] and topics[TOPICS['depth'].name]['valid']
    dvl_md5, weird_md5 = ros_bags['md5']
    types = info['types']
    assert types[TOPICS['dvl'].name]['status'] == 'current'
    assert types[TOPICS['dvl'].name]['md5'] == dvl_md5 == default_types().md5sum('sonia_common/BodyVelocityDVL')
    assert types['/sonia_test/weird'] == {
        'type': 'sonia_test/Weird',
        'md5': weird_md5,
        'md5_current': None,
        'status': 'file-definition',
        'detail': 'sonia_test/Weird: unknown type, definition from file',
    }
    assert topics['/sonia_test/weird']['decoded'] == 30
    assert any('sonia_test/Weird is not a type this project knows' in a for a in info['anomalies'])
    assert info['damage'] is None


@pytest.mark.parametrize(('comp', 'mid'), [('none', 'zstd'), ('bz2', 'lz4'), ('lz4', 'none')])
def test_convert_round_trip_is_accepted_by_real_rosbag(ros_bags: dict, tmp_path: Path, comp: str, mid: str) -> None:
    src = ros_bags[comp]
    before = _sha(src)
    mcap = tmp_path / 'mid.mcap'
    proc = _cli('convert', str(src), str(mcap), '--compression', mid)
    assert proc.returncode == 0, proc.stderr
    back = tmp_path / 'back.bag'
    final_comp = {'none': 'bz2', 'bz2': 'lz4', 'lz4': 'none'}[comp]
    proc = _cli('convert', str(mcap), str(back), '--compression', final_comp)
    assert proc.returncode == 0, proc.stderr
    assert _sha(src) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ['back.bag', 'mid.mcap']
    info = subprocess.run(['rosbag', 'info', str(back)], capture_output=True, text=True)
    assert info.returncode == 0 and f'compression: {final_comp}' in ' '.join(info.stdout.split())
    assert rosbag_check_missing(back) <= {'sonia_common/BodyVelocityDVL', 'sonia_test/Weird'}
    orig, got = _read_back(src), _read_back(back)
    assert got == orig  # topics, types, md5sums, counts and values, the unknown type included
    assert got['weird'] == [float(i) for i in range(0, 300, 10)]
    # the definitions stored by rosbag (with comments) were kept byte for byte
    with open_reader(src) as a, open_reader(back) as b:
        defs_a = {c.topic: c.msgdef for c in a.connections.values()}
        defs_b = {c.topic: c.msgdef for c in b.connections.values()}
    assert defs_a == defs_b


def test_convert_filters_topics_and_window(ros_bags: dict, tmp_path: Path) -> None:
    out = tmp_path / 'part.mcap'
    res = convert(ros_bags['none'], out, default_types(), topics=[TOPICS['imu'].name], start=1.0, end=2.0)
    assert res.per_topic == {TOPICS['imu'].name: 100}
    with open_reader(out) as r:
        times = [t for t, _, _ in r.messages()]
    assert (times[0] - 1600000000_000000000) == 1_000_000_000 and len(times) == 100
    bad = _cli('convert', str(ros_bags['none']), str(tmp_path / 'x.bag'), '--compression', 'zstd')
    assert bad.returncode == 2 and "compression 'zstd' is not supported by the bag format" in bad.stderr
    bad = _cli('convert', str(ros_bags['none']), str(tmp_path / 'x.mcap'), '--compression', 'bz2')
    assert bad.returncode == 2 and 'not supported by the mcap format' in bad.stderr
    bad = _cli('convert', str(ros_bags['none']), str(tmp_path / 'x.bag'), '--topics', '/nope')
    assert bad.returncode == 2 and 'no such topic(s): /nope' in bad.stderr
    assert not (tmp_path / 'x.bag').exists() and not (tmp_path / 'x.mcap').exists()


def test_truncated_bag_is_read_up_to_the_damage(ros_bags: dict, tmp_path: Path) -> None:
    src = ros_bags['lz4']
    data = src.read_bytes()
    cut = tmp_path / 'cut.bag'
    cut.write_bytes(data[: len(data) * 2 // 3])  # index and the end of the chunk data gone
    proc = _cli('info', str(cut), '--json')
    assert proc.returncode == 1, proc.stderr
    info = json.loads(proc.stdout)
    assert info['damage'] and 'damaged at byte' in info['damage'] and 'truncated' in info['damage']
    assert any('no index' in n or 'index beyond' in n for n in info['notes'])
    assert 0 < info['messages'] < 481
    out = tmp_path / 'salvaged.bag'
    proc = _cli('convert', str(cut), str(out))
    assert proc.returncode == 1 and 'copied all that could be read' in proc.stderr
    check = subprocess.run(['rosbag', 'info', str(out)], capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    assert re.search(rf'^messages:\s+{info["messages"]}$', check.stdout, re.M), check.stdout


def test_corrupted_chunk_names_where(ros_bags: dict, tmp_path: Path) -> None:
    src = ros_bags['bz2']
    data = bytearray(src.read_bytes())
    with open_reader(src) as r:
        total = sum(1 for _ in r.messages())
    pos = len(data) // 2
    data[pos : pos + 64] = b'\xff' * 64
    bad = tmp_path / 'bad.bag'
    bad.write_bytes(bytes(data))
    ins = inspect(bad, default_types(), TOPICS)
    assert ins.damage is not None and 'damaged at byte' in ins.damage
    assert 0 < ins.count < total
    assert any(a.startswith('damaged:') for a in ins.anomalies)


def test_not_a_bag_is_a_clear_error(tmp_path: Path) -> None:
    junk = tmp_path / 'junk.bag'
    junk.write_bytes(b'hello world, not a bag')
    proc = _cli('info', str(junk))
    assert proc.returncode == 2 and 'neither a ROS 1 bag nor an MCAP file' in proc.stderr
    assert 'Traceback' not in proc.stderr
    proc = _cli('info', str(tmp_path / 'missing.bag'))
    assert proc.returncode == 2 and 'no such file' in proc.stderr


@pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
def test_info_flags_the_legacy_recording() -> None:
    before = _sha(LEGACY_BAG)
    proc = _cli('info', str(LEGACY_BAG), '--json')
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert _sha(LEGACY_BAG) == before
    odom = info['topics']['/proc_navigation/odom']
    assert odom['count'] == 4977 and odom['rate_hz'] == pytest.approx(100.0, rel=1e-2)
    assert odom['validity']['euler_degrees_in_quaternion']['count'] == 4977
    assert odom['mean_roll_deg'] == pytest.approx(-178.3, abs=1.0)
    assert odom['odometry_linear_frame'] == 'world'
    assert not odom['valid'] and not info['valid']
    text = ' '.join(info['anomalies'])
    assert 'holds Euler angles in degrees' in text and 'rolled over' in text
    assert 'world (NED) frame' in text and 'no IMU/DVL/depth topics' in text
    assert info['legacy'] == {
        'detected': True,
        'reasons': info['legacy']['reasons'],
        'adapter': 'auv7-odometry',
        'roll_flipped': True,
    }
    human = _cli('info', str(LEGACY_BAG))
    assert 'legacy recording: replay with --adapter auv7-odometry' in human.stdout


def _recorded_mcap(path: Path, seconds: float = 20.0) -> int:
    """An MCAP (zstd, several chunks) of IMU + depth recorded from the bus by bag_tools.writer."""
    from proc_control.messages import Bus, Executor, SimClock, header

    types = default_types()
    clock = SimClock(100.0)
    bus = Bus(types, clock)
    imu = bus.advertise(TOPICS['imu'].name, TOPICS['imu'].typename)
    depth = bus.advertise(TOPICS['depth'].name, TOPICS['depth'].typename)
    from bag_tools.writer import BagRecorder

    with BagRecorder(path, types, 'zstd', chunk_size=64 * 1024) as rec:  # several chunks in a small file
        bus.add_tap(rec.record)
        ex = Executor(bus)
        for i in range(round(seconds * 100)):
            t = 100.0 + 0.01 * i
            ex.run_until(t)
            imu.publish(types.new('sensor_msgs/Imu', header=header(types, t, 'imu'),
                                  orientation=types.new('geometry_msgs/Quaternion', w=1.0)))  # fmt: skip
            if i % 5 == 0:
                depth.publish(types.new('std_msgs/Float32', data=1.0))
        return rec.count


def test_mcap_info_and_damage(tmp_path: Path) -> None:
    path = tmp_path / 'rec.mcap'
    n = _recorded_mcap(path)
    ins = inspect(path, default_types(), TOPICS)
    assert ins.kind == 'mcap' and ins.compression == 'zstd' and ins.damage is None
    assert ins.count == n == 2400 and ins.topics[TOPICS['imu'].name].rate == pytest.approx(100.0)
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[: len(data) // 2])
    ins = inspect(cut, default_types(), TOPICS)
    assert ins.damage is not None and 'damaged near byte' in ins.damage and 'chunk' in ins.damage
    assert 0 < ins.count < n and any('no usable summary' in note for note in ins.notes)
    from mcap.reader import make_reader

    with path.open('rb') as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    mid = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2  # inside the second chunk's data
    bad = bytearray(data)
    bad[mid : mid + 16] = bytes(16)
    (tmp_path / 'bad.mcap').write_bytes(bytes(bad))
    ins = inspect(tmp_path / 'bad.mcap', default_types(), TOPICS)
    assert ins.damage is not None and 'damaged chunk' in ins.damage and 'at byte' in ins.damage
    assert 0 < ins.count < n
    proc = _cli('convert', str(tmp_path / 'bad.mcap'), str(tmp_path / 'salvaged.bag'))
    assert proc.returncode == 1 and 'copied all that could be read' in proc.stderr
    with open_reader(tmp_path / 'salvaged.bag') as r:
        assert sum(1 for _ in r.messages()) == ins.count and r.damage is None


JITTERED = r"""
import sys, json, random, rosbag, rospy
from std_msgs.msg import Float64
random.seed(4)
times = [1000.0 + 0.01 * i + random.uniform(-0.03, 0.03) for i in range(3000)]  # written out of time order
with rosbag.Bag(sys.argv[1], 'w', chunk_threshold=4096) as bag:
    for i, t in enumerate(times):
        bag.write('/a' if i % 3 else '/b', Float64(i), rospy.Time.from_sec(t))
with rosbag.Bag(sys.argv[1]) as bag:
    print(json.dumps([[m.data, t.to_nsec()] for _, m, t in bag.read_messages()]))
"""


def test_reader_yields_time_order_like_rosbag(ros1: str, tmp_path: Path) -> None:
    path = tmp_path / 'jitter.bag'
    proc = subprocess.run([ros1, '-c', JITTERED, str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    expected = [(int(v), t) for v, t in json.loads(proc.stdout)]
    types = default_types()
    with open_reader(path) as r:
        assert r.indexed and len({c.topic for c in r.connections.values()}) == 2
        got = [(int(types.deserialize(d, 'std_msgs/Float64').data), t) for t, _, d in r.messages()]
        unsorted = r.unsorted
    assert len(got) == len(expected) == 3000
    # strictly time ordered (the real rosbag's read_messages is not, across chunk boundaries), same messages
    assert got == sorted(expected, key=lambda m: m[1]) and expected != got
    assert unsorted == 0  # the chunks overlap in time, but by less than the one-chunk look-ahead


ROSOUT_LOGGER = r"""
import os, sys, time, rospy
rospy.init_node(sys.argv[1])
rospy.loginfo('early from %s', sys.argv[1])  # published before the recorder subscribes: latched, old stamp
go = sys.argv[2]  # the test creates this file once the recorder is subscribed (no race with its start-up)
deadline = time.time() + 60
while not os.path.exists(go) and time.time() < deadline:
    time.sleep(0.05)
time.sleep(1.0)  # the recorder connects to this node
for i in range(5):
    rospy.logwarn('late %d', i)
    time.sleep(0.05)
time.sleep(1.0)
"""


def test_info_accepts_a_latched_rosout_recorded_by_real_rosbag(rosmaster, tmp_path: Path, python: str) -> None:
    """rospy's /rosout is latched: `rosbag record` started late gets each node's last message with its old stamp
    (more than 1 s before the record time, behind the recorder's own newer log): not a defect of the recording."""
    go = tmp_path / 'go'
    loggers = [rosmaster.peer(ROSOUT_LOGGER, name, str(go)) for name in ('logger_a', 'logger_b')]
    master = xmlrpc.client.ServerProxy(rosmaster.uri)

    def on_rosout(kind: int) -> set[str]:  # 0: publishers, 1: subscribers
        _, _, state = master.getSystemState('/test')
        return set(next((nodes for name, nodes in state[kind] if name == '/rosout'), []))

    assert wait_for(lambda: {'/logger_a', '/logger_b'} <= on_rosout(0), 30)
    time.sleep(0.5)  # their first log is published (latched) before the recorder exists
    bag = tmp_path / 'rosout.bag'
    record = subprocess.Popen(
        ['rosbag', 'record', '/rosout', '-O', str(bag)],
        env=rosmaster.env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        assert wait_for(lambda: any(n.startswith('/record') for n in on_rosout(1)), 60)
        go.touch()
        for peer in loggers:
            peer.communicate(timeout=30)
    finally:
        record.send_signal(signal.SIGINT)
        record.wait(30)
    # the wrapper forwards SIGINT and returns; its recorder renames rosout.bag.active when it has closed the bag
    assert wait_for(bag.exists, 30)
    with open_reader(bag) as r:
        latched = {c.callerid for c in r.connections.values() if c.latching}
    assert latched == {'/logger_a', '/logger_b'}
    proc = subprocess.run([python, '-m', 'bag_tools', 'info', str(bag), '--json'], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    rosout = info['topics']['/rosout']
    assert rosout['valid'] and rosout['latched_replays'] == 2 and rosout['count'] >= 12
    assert info['anomalies'] == [] and info['valid']
    assert any('/rosout: 2 latched messages' in n for n in info['notes'])
    text = subprocess.run([python, '-m', 'bag_tools', 'info', str(bag)], capture_output=True, text=True).stdout
    assert 'INVALID' not in text
