"""The ROS 1 transport against REAL ROS 1 (Debian rosmaster, rospy, rostopic, rosnode, rosparam, rosbag) on 127.0.0.1.

Every peer runs under /usr/bin/python3 (see conftest.RosMaster.peer) and is stopped by the test that started it.
"""

from __future__ import annotations

import dataclasses
import glob
import json
import logging
import os
import queue
import signal
import subprocess
import threading
import time
import xmlrpc.client
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from proc_control.config import load_vehicle
from proc_control.messages import Bus, TopicMap, WallClock, default_types
from proc_control.ros1 import (
    MasterClient,
    MasterError,
    MasterUnreachableError,
    Ros1Bridge,
    Ros1Node,
    RosoutHandler,
    control_topics,
    read_parameters,
)

pytestmark = pytest.mark.ros1

TYPES = default_types()
TOPICS = TopicMap.default()


# ------------------------------------------------------------------------------------------------ helpers
class Peer:
    """A process of the real ROS 1 with its stdout/stderr read by threads (lines queued, text kept)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        threading.Thread(target=self._pump, args=(proc.stdout, self.lines.put), daemon=True).start()
        threading.Thread(target=self._pump, args=(proc.stderr, self.err.append), daemon=True).start()

    @staticmethod
    def _pump(stream: Any, sink: Callable[[str], None]) -> None:
        for line in stream:
            sink(line.rstrip('\n'))

    def expect(self, prefix: str, timeout: float = 20.0) -> str:
        """The first stdout line starting with ``prefix`` (earlier lines are skipped)."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f'peer never printed {prefix!r}; stderr: {self.stderr[-2000:]}')
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if line.startswith(prefix):
                return line[len(prefix) :].strip()

    @property
    def stderr(self) -> str:
        return '\n'.join(self.err)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def peers(rosmaster: Any) -> Iterator[Callable[..., Peer]]:
    """``start(code, *args)`` -> Peer; every peer is stopped at the end of the test."""
    started: list[Peer] = []

    def start(code: str, *args: str) -> Peer:
        peer = Peer(rosmaster.peer(PRELUDE + code, *args))
        started.append(peer)
        return peer

    yield start
    for peer in started:
        peer.stop()


@pytest.fixture
def nodes(rosmaster: Any) -> Iterator[Callable[..., Ros1Node]]:
    """``make(name, **kw)`` -> a Ros1Node on the test's master; every node is closed at the end."""
    made: list[Ros1Node] = []

    def make(name: str, **kw: Any) -> Ros1Node:
        kw.setdefault('env', rosmaster.env)
        node = Ros1Node(name, kw.pop('types', TYPES), **kw)
        made.append(node)
        return node

    yield make
    for node in made:
        node.close()


def run_tool(rosmaster: Any, *cmd: str, timeout: float = 30.0) -> str:
    out = subprocess.run(cmd, env=rosmaster.env, capture_output=True, text=True, timeout=timeout, check=False)
    assert out.returncode == 0, f'{" ".join(cmd)} failed: {out.stderr[-2000:]}'
    return out.stdout


def wait_for(predicate: Callable[[], Any], timeout: float, what: str) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f'timed out after {timeout} s waiting for {what}')


def logged(caplog: pytest.LogCaptureFixture, text: str, level: int = logging.ERROR) -> bool:
    return any(text in r.getMessage() and r.levelno >= level for r in caplog.records)


PRELUDE = """
import json, sys, time
import rospy
"""

ROSPY_SUB = """
import importlib
topic, pkg, name, count = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
cls = getattr(importlib.import_module(pkg + '.msg'), name)
got = []
rospy.init_node('listener', disable_signals=True)
def cb(msg):
    got.append(msg)
rospy.Subscriber(topic, cls, cb, queue_size=100)
print('READY', flush=True)
while len(got) < count and not rospy.is_shutdown():
    time.sleep(0.01)
for msg in got[:count]:
    print('MSG', json.dumps(getattr(msg, sys.argv[5]) if len(sys.argv) > 5 else str(msg)), flush=True)
"""


# ------------------------------------------------------------------------------------------------ master and slave APIs
def test_master_api_against_rosmaster(rosmaster: Any, nodes: Callable[..., Ros1Node]) -> None:
    master = MasterClient(rosmaster.uri, '/tester')
    assert master.get_pid() == rosmaster.proc.pid
    assert master.get_uri().rstrip('/') == rosmaster.uri.rstrip('/')
    master.set_param('/proc_control/physics/mass', 35.42)
    master.set_param('/proc_control/mpc/gains/c10/ov', '1,2,3')
    assert master.has_param('/proc_control/physics')
    assert master.get_param('/proc_control/physics/mass') == 35.42
    assert master.get_param('/proc_control') == {'physics': {'mass': 35.42}, 'mpc': {'gains': {'c10': {'ov': '1,2,3'}}}}
    assert {'/proc_control/physics/mass', '/proc_control/mpc/gains/c10/ov'} <= set(master.get_param_names())
    master.delete_param('/proc_control/mpc')
    assert not master.has_param('/proc_control/mpc')
    with pytest.raises(MasterError, match='getParam'):
        master.get_param('/nope')

    node = nodes('api')
    node.advertise('/api/out', 'std_msgs/String')
    node.subscribe('/api/in', 'std_msgs/Bool', lambda m: None)
    assert node.start()
    assert master.lookup_node('/api') == node.uri
    assert ('/api/out', 'std_msgs/String') in master.get_published_topics()
    pubs, subs, _ = master.get_system_state()
    assert pubs['/api/out'] == ['/api'] and subs['/api/in'] == ['/api']
    node.close()  # orderly unregistration
    pubs, subs, _ = master.get_system_state()
    assert '/api/out' not in pubs and '/api/in' not in subs
    with pytest.raises(MasterError, match='lookupNode'):
        master.lookup_node('/api')


def test_slave_api_answers_rosnode_and_raw_calls(rosmaster: Any, nodes: Callable[..., Ros1Node]) -> None:
    params: list[tuple[str, Any]] = []
    shutdowns: list[str] = []
    node = nodes('slave', on_param=lambda k, v: params.append((k, v)), on_shutdown=shutdowns.append)
    pub = node.advertise('/slave/out', 'std_msgs/String', latched=True)
    node.subscribe('/slave/in', 'std_msgs/Bool', lambda m: None)
    node.start()
    pub.publish(TYPES.new('std_msgs/String', data='x'))
    api = xmlrpc.client.ServerProxy(node.uri)
    assert api.getPid('/t') == [1, '', os.getpid()]
    assert api.getMasterUri('/t')[2] == rosmaster.uri
    assert api.getPublications('/t')[2] == [['/slave/out', 'std_msgs/String']]
    assert api.getSubscriptions('/t')[2] == [['/slave/in', 'std_msgs/Bool']]
    code, _, proto = api.requestTopic('/t', '/slave/out', [['UDPROS'], ['TCPROS']])
    assert code == 1 and proto == ['TCPROS', *node.tcpros_address]
    assert api.requestTopic('/t', '/slave/out', [['UDPROS']])[0] == 0
    assert api.requestTopic('/t', '/not/ours', [['TCPROS']])[0] == -1
    assert run_tool(rosmaster, 'rostopic', 'echo', '-n', '1', '/slave/out').startswith('data: "x"')
    info = run_tool(rosmaster, 'rosnode', 'info', '/slave')
    assert '/slave/out [std_msgs/String]' in info and ' * /slave/in [' in info  # master knows no type for it
    assert f'Pid: {os.getpid()}' in info
    echo = subprocess.Popen(['rostopic', 'echo', '/slave/out'], env=rosmaster.env, stdout=subprocess.DEVNULL)
    try:
        wait_for(lambda: any(r[2] == 'o' for r in api.getBusInfo('/t')[2]), 15, 'a subscriber in getBusInfo')
        row = next(r for r in api.getBusInfo('/t')[2] if r[2] == 'o')
        assert row[3:6] == ['TCPROS', '/slave/out', True] and row[1].startswith('/rostopic')
    finally:
        echo.terminate()
        echo.wait(5)
    assert api.paramUpdate('/master', '/slave/p', 3) == [1, '', 0]
    assert params == [('/slave/p', 3)]
    assert api.shutdown('/t', 'test over')[0] == 1
    wait_for(lambda: shutdowns, 5, 'the on_shutdown callback')
    assert shutdowns == ['/t: test over']


# ------------------------------------------------------------------------------------------------ topics with rospy
def test_uint16_array_read_by_rostopic_and_rospy_and_latched_late(
    rosmaster: Any, nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    node = nodes('pwm_node')
    pub = node.advertise('/test/pwm', 'std_msgs/UInt16MultiArray')
    latched = node.advertise('/test/pwm_latched', 'std_msgs/UInt16MultiArray', latched=True)
    node.start()
    stop = threading.Event()

    def loop() -> None:
        i = 0
        while not stop.wait(0.02):
            pub.publish(TYPES.new('std_msgs/UInt16MultiArray', data=np.full(8, 1100 + i % 800, np.uint16)))
            i += 1

    threading.Thread(target=loop, daemon=True).start()
    try:
        listener = peers(ROSPY_SUB, '/test/pwm', 'std_msgs', 'UInt16MultiArray', '5', 'data')
        echo = run_tool(rosmaster, 'rostopic', 'echo', '-n', '5', '/test/pwm')
        got = [json.loads(listener.expect('MSG')) for _ in range(5)]
    finally:
        stop.set()
    blocks = [b for b in echo.split('---') if 'data:' in b]
    assert len(blocks) == 5
    for block in blocks:
        values = yaml.safe_load(block)['data']
        assert len(values) == 8 and len(set(values)) == 1 and 1100 <= values[0] < 1900
    assert all(len(set(v)) == 1 and len(v) == 8 for v in got)  # rospy decoded it as uint16[] (a list)
    info = run_tool(rosmaster, 'rostopic', 'info', '/test/pwm')
    assert 'Type: std_msgs/UInt16MultiArray' in info
    assert f'* /pwm_node ({node.uri})' in info

    latched.publish(TYPES.new('std_msgs/UInt16MultiArray', data=np.array([1500, 1501, 1502], np.uint16)))
    late = peers(ROSPY_SUB, '/test/pwm_latched', 'std_msgs', 'UInt16MultiArray', '1', 'data')
    assert json.loads(late.expect('MSG')) == [1500, 1501, 1502]


IMU_PUB = """
from sensor_msgs.msg import Imu
rate_hz, seconds = float(sys.argv[2]), float(sys.argv[3])
rospy.init_node('imu_publisher', disable_signals=True)
pub = rospy.Publisher(sys.argv[1], Imu, queue_size=1000)
while pub.get_num_connections() < 1:
    time.sleep(0.01)
rate = rospy.Rate(rate_hz)
n = int(rate_hz * seconds)
for i in range(n):
    msg = Imu()
    msg.header.stamp = rospy.Time.now()
    msg.header.frame_id = 'imu'
    msg.orientation.w = 1.0
    msg.linear_acceleration.x = float(i)
    msg.angular_velocity.z = 0.5
    pub.publish(msg)
    rate.sleep()
print('DONE', n, flush=True)
time.sleep(2.0)
"""


# Our side of the 200 Hz test, in a process of its own as the node runs: the bridge onto a bus, every message kept;
# prints one JSON line (what reached the bus, what the bridge and the transport dropped) after argv[1] messages.
IMU_BUS = r"""
import json, sys, time
from proc_control.messages import Bus, TopicMap, WallClock, default_types
from proc_control.ros1 import Ros1Bridge
spec = TopicMap.default()['imu']
bus = Bus(default_types(), WallClock())
sub = bus.subscribe(spec.name, spec.typename, queue_size=None)
bridge = Ros1Bridge(bus, 'proc_control', subscribe=[spec])
bridge.start(wait_master=5)
print('READY', flush=True)
deadline = time.monotonic() + float(sys.argv[2])
while len(sub.queue) < int(sys.argv[1]) and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(0.5)  # anything beyond the count would show
got = [e.msg for e in sub.take()]
ros = bridge.node.subscriptions()[0]
print(json.dumps({'x': [m.linear_acceleration.x for m in got], 'seq': [m.header.seq for m in got],
                  'ok': all(m.header.frame_id == 'imu' and m.angular_velocity.z == 0.5 for m in got),
                  'rate_dropped': bridge.rate_dropped, 'dropped': ros.dropped, 'foreign': ros.foreign}), flush=True)
bridge.close()
"""


def test_imu_200hz_for_10s_from_rospy_reaches_the_bus_without_loss(
    rosmaster: Any, peers: Callable[..., Peer], python: str
) -> None:
    """Acceptance: 200 Hz for 10 s (2000 messages), the full length, through the bridge onto the bus. Our side runs
    in a fresh process, as the node does: in the test process, late in a full run, the suite's threads and garbage
    paused the reader past the 1 s the sensor policy keeps (it failed there in 2 of 3 full runs, never alone)."""
    ours = subprocess.Popen(
        [python, '-c', IMU_BUS, '2000', '60'], env=rosmaster.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, cwd=Path(__file__).resolve().parents[1],
    )  # fmt: skip
    try:
        assert ours.stdout is not None and ours.stdout.readline().strip() == 'READY', ours.stderr
        imu = peers(IMU_PUB, TOPICS['imu'].name, '200', '10')
        assert int(imu.expect('DONE', timeout=40)) == 2000
        out, err = ours.communicate(timeout=60)
    finally:
        if ours.poll() is None:
            ours.kill()
            ours.wait()
    assert ours.returncode == 0, err[-2000:]
    got = json.loads(out.strip().splitlines()[-1])
    counts = {k: got[k] for k in ('rate_dropped', 'dropped', 'foreign')}
    assert got['x'] == [float(i) for i in range(2000)], (len(got['x']), counts)
    seqs = got['seq']
    assert seqs == list(range(seqs[0], seqs[0] + 2000))  # rospy numbers them: no gap, no duplicate
    assert got['ok'] and counts == {'rate_dropped': {}, 'dropped': 0, 'foreign': 0}


ECHO_PEER = """
import genpy.dynamic
spec = json.loads(sys.argv[1])
rospy.init_node('sonia_echo', disable_signals=True)
pubs = {}
subs = []
for typename, definition in spec.items():
    cls = genpy.dynamic.generate_dynamic(typename, definition)[typename]
    name = typename.split('/')[1]
    pubs[name] = rospy.Publisher('/rt/' + name + '_out', cls, queue_size=10)
    subs.append(rospy.Subscriber('/rt/' + name + '_in', cls, pubs[name].publish, queue_size=10))
    print('MD5', typename, cls._md5sum, flush=True)
print('READY', flush=True)
while not rospy.is_shutdown():
    time.sleep(0.1)
"""


def _filled(typename: str, salt: int) -> Any:
    """A message with every field set to something other than its default (sequences non-empty)."""
    from proc_control.messages.types import store_name

    _, fields = TYPES.store.fielddefs[store_name(typename)]
    values: dict[str, Any] = {}
    for k, (fname, (kind, detail)) in enumerate(fields):
        values[fname] = _value(int(kind), detail, salt + k)
    return TYPES.new(typename, **values)


def _value(kind: int, detail: Any, salt: int) -> Any:
    from proc_control.messages.types import _NUMPY_BASE

    if kind == 1:
        base = detail[0]
        if base == 'string':
            return f's{salt}'
        if base == 'bool':
            return salt % 2 == 0
        if base.startswith('float'):
            return salt + 0.25
        return salt % 100 + 1
    if kind == 2:
        return _filled(detail, salt)
    inner, count = detail
    n = count if kind == 3 else 3
    if int(inner[0]) == 1 and inner[1][0] in _NUMPY_BASE:
        return (np.arange(n) % 50 + salt % 50 + 1).astype(_NUMPY_BASE[inner[1][0]])
    return [_value(int(inner[0]), inner[1], salt + j) for j in range(n)]


def test_sonia_common_types_round_trip_with_genpy_peer(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    names = sorted(n for n in TYPES.store.types if n.startswith('sonia_common/'))
    typenames = [n.replace('/msg/', '/') for n in names]
    assert len(typenames) >= 7
    echo = peers(ECHO_PEER, json.dumps({t: TYPES.definition(t) for t in typenames}))
    md5s = {}
    for _ in typenames:
        typename, md5 = echo.expect('MD5').split()
        md5s[typename] = md5
    echo.expect('READY')
    assert md5s == {t: TYPES.md5sum(t) for t in typenames}  # genpy computes the same md5 from our definitions
    node = nodes('sonia_rt')
    received: dict[str, list[Any]] = {t: [] for t in typenames}
    pubs = {}
    for t in typenames:
        name = t.split('/')[1]
        pubs[t] = node.advertise(f'/rt/{name}_in', t)
        node.subscribe(f'/rt/{name}_out', t, received[t].append)
    node.start()
    sent = {t: _filled(t, i * 7) for i, t in enumerate(typenames)}
    for t in typenames:
        wait_for(lambda t=t: pubs[t].subscriber_count, 15, f'the echo peer subscribed to {t}')
    wait_for(
        lambda: (
            all(c.connected for s in node.subscriptions() for c in s.connections)
            and all(s.connections for s in node.subscriptions())
        ),
        15,
        'connections to the echo peer',
    )
    for t in typenames:
        pubs[t].publish(sent[t])
    wait_for(lambda: all(received.values()), 15, 'every type echoed back')
    for t in typenames:
        expected = sent[t]
        if hasattr(expected, 'header'):  # rospy numbers header.seq itself on publish, as ROS 1 does
            expected = dataclasses.replace(
                expected, header=dataclasses.replace(expected.header, seq=received[t][0].header.seq)
            )
        assert TYPES.serialize(received[t][0]) == TYPES.serialize(expected), t


def test_rosbag_record_of_our_topics(rosmaster: Any, nodes: Callable[..., Ros1Node], tmp_path: Path) -> None:
    node = nodes('recorded')
    pwm = node.advertise('/rec/pwm', 'std_msgs/UInt16MultiArray')
    info_pub = node.advertise('/rec/info', 'sonia_common/MpcInfo')
    node.start()
    bag = tmp_path / 'ours.bag'
    rec = subprocess.Popen(
        ['rosbag', 'record', '-O', str(bag), '/rec/pwm', '/rec/info'],
        env=rosmaster.env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # SIGINT to its group stops the recorder it spawns too
    )
    try:
        wait_for(lambda: pwm.subscriber_count and info_pub.subscriber_count, 20, 'rosbag record to subscribe')
        for i in range(20):
            pwm.publish(TYPES.new('std_msgs/UInt16MultiArray', data=np.full(8, 1500 + i, np.uint16)))
            info_pub.publish(_filled('sonia_common/MpcInfo', i))
        conns = pwm.publication.connections + info_pub.publication.connections
        wait_for(lambda: all(c.sent == 20 for c in conns), 10, 'all messages sent to rosbag')
        time.sleep(0.5)
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        try:
            rec.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(rec.pid, signal.SIGKILL)
            rec.wait()
    info = yaml.safe_load(run_tool(rosmaster, 'rosbag', 'info', '--yaml', str(bag)))
    assert info['messages'] == 40
    topics = {t['topic']: (t['type'], t['messages']) for t in info['topics']}
    assert topics == {'/rec/pwm': ('std_msgs/UInt16MultiArray', 20), '/rec/info': ('sonia_common/MpcInfo', 20)}
    types = {t['type']: t['md5'] for t in info['types']}
    assert types['sonia_common/MpcInfo'] == TYPES.md5sum('sonia_common/MpcInfo')


THING_PUB = """
import genpy.dynamic
cls = genpy.dynamic.generate_dynamic('ros1test/Thing', 'int32 a\\n')['ros1test/Thing']
rospy.init_node('thing_pub', disable_signals=True)
pub = rospy.Publisher(sys.argv[1], cls, queue_size=10)
print('READY', flush=True)
while not rospy.is_shutdown():
    pub.publish(cls(a=1))
    time.sleep(0.05)
"""

THING_SUB = """
import genpy.dynamic
cls = genpy.dynamic.generate_dynamic('ros1test/Thing', 'int32 a\\n')['ros1test/Thing']
rospy.init_node('thing_sub', disable_signals=True)
rospy.Subscriber(sys.argv[1], cls, lambda m: print('MSG', m.a, flush=True))
print('READY', flush=True)
while not rospy.is_shutdown():
    time.sleep(0.05)
"""


def test_md5_mismatch_is_refused_on_both_sides_with_logged_errors(
    rosmaster: Any, nodes: Callable[..., Ros1Node], peers: Callable[..., Peer], caplog: pytest.LogCaptureFixture
) -> None:
    """Same type name, different definitions (int32 in rospy, float64 here): md5sums differ."""
    caplog.set_level(logging.INFO, logger='proc_control.ros1')
    types = TYPES.with_definitions({'ros1test/Thing': 'float64 a\n'})
    node = nodes('thing_node', types=types)
    got: list[Any] = []
    node.subscribe('/mm/in', 'ros1test/Thing', got.append)
    ours = node.advertise('/mm/out', 'ros1test/Thing')
    node.start()
    rospy_pub = peers(THING_PUB, '/mm/in')
    rospy_sub = peers(THING_SUB, '/mm/out')
    rospy_pub.expect('READY')
    rospy_sub.expect('READY')
    # ours subscribing to rospy's publisher: rospy refuses with an error header, we log it and do not retry
    wait_for(lambda: logged(caplog, 'refused our subscription to /mm/in'), 20, 'our error about /mm/in')
    assert logged(caplog, types.md5sum('ros1test/Thing'))
    wait_for(lambda: 'Could not process inbound connection' in rospy_pub.stderr, 10, "rospy publisher's warning")
    assert 'wants topic [/mm/in] to have datatype/md5sum' in rospy_pub.stderr
    # rospy subscribing to our publisher: we refuse with an error header and log; rospy logs the remote error
    wait_for(lambda: logged(caplog, 'refused subscriber /thing_sub on /mm/out'), 20, 'our error about /mm/out')
    log_dir = rosmaster.env['ROS_LOG_DIR']

    def rospy_logged() -> bool:
        return any(
            'remote error reported' in Path(f).read_text(errors='replace')
            for f in glob.glob(f'{log_dir}/**/thing_sub*.log', recursive=True)
        )

    wait_for(rospy_logged, 10, "rospy subscriber's logged error")
    for _ in range(5):
        ours.publish(types.new('ros1test/Thing', a=2.5))
    time.sleep(0.3)
    assert got == [] and ours.subscriber_count == 0
    assert rospy_sub.lines.empty()


TALKER = """
from std_msgs.msg import String
rospy.init_node('talker', disable_signals=True)
pub = rospy.Publisher(sys.argv[1], String, queue_size=10)
print('READY', flush=True)
i = 0
while not rospy.is_shutdown():
    pub.publish(String(data='%s %d' % (sys.argv[2], i)))
    i += 1
    time.sleep(0.02)
"""


def test_killed_and_restarted_rospy_publisher_reconnects(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    node = nodes('reconnector')
    got: list[str] = []
    node.subscribe('/chatter', 'std_msgs/String', lambda m: got.append(m.data))
    node.start()
    first = peers(TALKER, '/chatter', 'run1')
    wait_for(lambda: any(g.startswith('run1') for g in got), 20, 'messages from the first talker')
    first.proc.kill()  # no unregistration: the master still lists the dead URI until the new talker registers
    first.proc.wait()
    peers(TALKER, '/chatter', 'run2')
    wait_for(lambda: any(g.startswith('run2') for g in got), 20, 'messages from the restarted talker')
    sub = node.subscriptions()[0]
    assert [c.connected for c in sub.connections] == [True]


NAMED_TALKER = """
from std_msgs.msg import String
rospy.init_node(sys.argv[2], disable_signals=True)
pub = rospy.Publisher(sys.argv[1], String, queue_size=10)
i = 0
while not rospy.is_shutdown():
    pub.publish(String(data='%s %d' % (sys.argv[3], i)))
    i += 1
    time.sleep(0.01)
"""


def test_sole_publisher_topic_refuses_a_second_one_and_takes_its_restarted_driver_back(
    nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]
) -> None:
    """The sensors' policy (TopicSpec.sole_release): the first publisher owns the topic; a second one is refused
    (counted, reported) while the owner is connected and while it restarts under its name; after sole_release s
    without it, the next publisher is taken."""
    node = nodes('sole')
    got: list[str] = []
    refused: list[tuple[str, str, int]] = []
    sub = node.subscribe('/sensor', 'std_msgs/String', lambda m: got.append(m.data), sole_release=20.0)
    sub.on_foreign = lambda peer, owner, n: refused.append((peer, owner, n))
    node.start()
    driver = peers(NAMED_TALKER, '/sensor', 'driver', 'run1')
    wait_for(lambda: any(g.startswith('run1') for g in got), 20, 'the driver taken')
    peers(NAMED_TALKER, '/sensor', 'intruder', 'intruder')
    wait_for(lambda: sum(n for *_, n in refused) >= 20, 20, 'the intruder refused')
    assert sub.owner == '/driver' and {r[:2] for r in refused} == {('/intruder', '/driver')}
    for run in ('run2', 'run3'):  # the driver dies, is restarted under its name and gets its topic back
        driver.proc.kill()
        driver.proc.wait()
        if run == 'run3':
            sub.sole_release = 0.5  # shortened: this time the driver stays away and the intruder is taken after
            wait_for(lambda: any(g.startswith('intruder') for g in got), 20, 'the intruder taken')
            assert sub.owner == '/intruder'
            break
        driver = peers(NAMED_TALKER, '/sensor', 'driver', run)
        wait_for(lambda: any(g.startswith('run2') for g in got), 20, 'the restarted driver taken')
        assert not any(g.startswith('intruder') for g in got) and sub.foreign == sum(n for *_, n in refused)
    first = next(i for i, g in enumerate(got) if g.startswith('intruder'))
    assert not any(g.startswith('run') for g in got[first:])


def test_restarted_rosmaster_gets_everything_registered_again(
    rosmaster: Any, nodes: Callable[..., Ros1Node], peers: Callable[..., Peer], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger='proc_control.ros1')
    node = nodes('survivor', master_poll=0.2)
    pub = node.advertise('/survivor/status', 'std_msgs/String', latched=True)
    got: list[str] = []
    node.subscribe('/survivor/cmd', 'std_msgs/String', lambda m: got.append(m.data))
    node.start()
    pub.publish(TYPES.new('std_msgs/String', data='alive'))
    old_pid = rosmaster.proc.pid
    rosmaster.restart()
    master = MasterClient(rosmaster.uri, '/tester')

    def registered() -> bool:
        pubs, subs, _ = master.get_system_state()
        return pubs.get('/survivor/status') == ['/survivor'] and subs.get('/survivor/cmd') == ['/survivor']

    wait_for(registered, 10, 'our topics on the new master')
    # the node logs right after re-registering: the master may answer before the log line is written
    wait_for(
        lambda: logged(caplog, 'restarted', logging.WARNING) or logged(caplog, 'is back', logging.WARNING),
        5,
        'the re-registration logged as a warning',
    )
    assert rosmaster.proc.pid != old_pid
    assert run_tool(rosmaster, 'rostopic', 'echo', '-n', '1', '/survivor/status').startswith('data: "alive"')
    peers(TALKER, '/survivor/cmd', 'after')
    wait_for(lambda: got, 20, 'a message from a publisher registered on the new master')


def test_unreachable_master_is_logged_and_retried_until_it_appears(
    rosmaster: Any, nodes: Callable[..., Ros1Node], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger='proc_control.ros1')
    rosmaster.stop()
    bridge = Ros1Bridge(Bus(TYPES, WallClock()), 'early', env=rosmaster.env)
    assert bridge.parameters() == {}  # the YAML stands, and the log says why
    assert logged(caplog, f'no parameters from the ROS master (hasParam at {rosmaster.uri}', logging.WARNING)
    impatient = nodes('impatient', master_poll=0.2)
    with pytest.raises(MasterUnreachableError, match=rosmaster.uri):
        impatient.start(wait_master=0.5)
    node = nodes('patient', master_poll=0.2)
    node.advertise('/patient/out', 'std_msgs/String')
    assert node.start() is False
    assert logged(caplog, f'ROS master {rosmaster.uri} unreachable')
    rosmaster.start()
    wait_for(lambda: node.registered, 10, 'registration once the master is up')
    assert logged(caplog, 'is back', logging.WARNING)
    assert f'* /patient ({node.uri})' in run_tool(rosmaster, 'rostopic', 'info', '/patient/out')


def test_node_name_namespace_and_remapping(rosmaster: Any, nodes: Callable[..., Ros1Node]) -> None:
    env = {**rosmaster.env, 'ROS_NAMESPACE': '/robot'}
    node = nodes('proc_control', env=env, argv=['__name:=pc', 'cmd:=/elsewhere/cmd', '--other'])
    node.advertise('status', 'std_msgs/String')
    node.advertise('~private', 'std_msgs/String')
    node.subscribe('cmd', 'std_msgs/String', lambda m: None)
    node.start()
    pubs, subs, _ = MasterClient(rosmaster.uri, '/t').get_system_state()
    assert pubs['/robot/status'] == ['/robot/pc']
    assert pubs['/robot/pc/private'] == ['/robot/pc']
    assert subs['/elsewhere/cmd'] == ['/robot/pc']
    assert node.uri.startswith('http://127.0.0.1:')  # ROS_IP
    env = {k: v for k, v in rosmaster.env.items() if k != 'ROS_IP'}
    by_name = nodes('by_hostname', env={**env, 'ROS_HOSTNAME': 'localhost'})
    pub = by_name.advertise('/by_hostname/out', 'std_msgs/String', latched=True)
    by_name.start()
    pub.publish(TYPES.new('std_msgs/String', data='via localhost'))
    assert by_name.uri.startswith('http://localhost:')
    assert run_tool(rosmaster, 'rostopic', 'echo', '-n', '1', '/by_hostname/out').startswith('data: "via localhost"')


def test_parameters_in_sonia_layout_feed_the_vehicle(rosmaster: Any, nodes: Callable[..., Ros1Node]) -> None:
    node = nodes('params')
    assert read_parameters(node.master) == {}
    run_tool(rosmaster, 'rosparam', 'set', '/proc_control/physics/mass', '40.5')
    run_tool(rosmaster, 'rosparam', 'set', '/proc_control/physics/rg', '0.001, 0.002, 0.03')
    run_tool(rosmaster, 'rosparam', 'set', '/proc_control/mpc/gains/c10/ov', '11,30,30,30,45,45,45,0,0,0,0,0,0')
    run_tool(rosmaster, 'rosparam', 'set', '/other/x', '1')
    params = read_parameters(node.master)
    assert params == {
        '/proc_control/physics/mass': 40.5,
        '/proc_control/physics/rg': '0.001, 0.002, 0.03',
        '/proc_control/mpc/gains/c10/ov': '11,30,30,30,45,45,45,0,0,0,0,0,0',
    }
    vehicle = load_vehicle('auv8', overrides=params)
    assert vehicle.physics.mass == 40.5
    assert list(vehicle.physics.rg) == [0.001, 0.002, 0.03]
    assert vehicle.mpc.gains['c10'].ov[0] == 11.0
    assert load_vehicle('auv8').physics.mass == 35.42  # YAML values when the server has none


ROSOUT_SUB = """
from rosgraph_msgs.msg import Log
rospy.init_node('rosout_reader', disable_signals=True)
def cb(m):
    if m.name == sys.argv[1]:
        print('LOG', json.dumps([m.level, m.name, m.msg, m.function, list(m.topics)]), flush=True)
rospy.Subscriber('/rosout', Log, cb)
while not rospy.is_shutdown():
    time.sleep(0.05)
"""


def test_logging_reaches_rosout(nodes: Callable[..., Ros1Node], peers: Callable[..., Peer]) -> None:
    node = nodes('talkative')
    node.advertise('/talkative/out', 'std_msgs/String')
    node.start()
    handler = RosoutHandler(node)
    logger = logging.getLogger('proc_control.test_rosout')
    logger.addHandler(handler)
    try:
        logger.warning('thrust saturated on %s', 'T3')  # before anyone listens: /rosout is latched
        level, name, text, function, topics = json.loads(peers(ROSOUT_SUB, '/talkative').expect('LOG'))
    finally:
        logger.removeHandler(handler)
    assert (level, name, text) == (4, '/talkative', 'thrust saturated on T3')
    assert function == 'test_logging_reaches_rosout'
    assert '/rosout' in topics and '/talkative/out' in topics


KILL_PUB = """
from std_msgs.msg import Bool
rospy.init_node('kill_mission', disable_signals=True)
pub = rospy.Publisher(sys.argv[1], Bool, queue_size=1, latch=True)
pub.publish(Bool(data=True))
print('READY', flush=True)
while not rospy.is_shutdown():
    time.sleep(0.05)
"""


def test_bridge_carries_control_inputs_and_outputs(rosmaster: Any, peers: Callable[..., Peer]) -> None:
    publish, subscribe = control_topics()
    assert TOPICS['thruster_pwm'] in publish and TOPICS['kill_switch'] in subscribe
    assert all(s.direction == 'out' for s in publish) and all(s.direction == 'in' for s in subscribe)
    bus = Bus(TYPES, WallClock())
    kill, pwm = TOPICS['kill_switch'], TOPICS['thruster_pwm']
    bridge = Ros1Bridge(bus, 'proc_control', publish, subscribe, master_uri=rosmaster.uri, env=rosmaster.env)
    bridge.start(wait_master=5)
    try:
        peers(KILL_PUB, kill.name).expect('READY')
        kills = bus.subscribe(kill.name, kill.typename, queue_size=None)
        wait_for(lambda: len(kills.queue), 15, 'the latched kill switch on the bus')
        assert kills.take()[0].msg.data is True
        pwm_pub = bus.advertise(pwm.name, pwm.typename)
        stop = threading.Event()

        def loop() -> None:
            while not stop.wait(0.05):
                pwm_pub.publish(TYPES.new(pwm.typename, data=np.full(8, 1500, np.uint16)))

        threading.Thread(target=loop, daemon=True).start()
        try:
            echo = run_tool(rosmaster, 'rostopic', 'echo', '-n', '3', pwm.name)
        finally:
            stop.set()
        blocks = [yaml.safe_load(b) for b in echo.split('---') if 'data:' in b]
        assert [b['data'] for b in blocks] == [[1500] * 8] * 3
        pubs, subs, _ = bridge.node.master.get_system_state()
        assert all(pubs.get(s.name) == ['/proc_control'] for s in publish)
        assert all('/proc_control' in subs.get(s.name, []) for s in subscribe)
    finally:
        bridge.close()
    pubs, subs, _ = MasterClient(rosmaster.uri, '/t').get_system_state()
    assert not any('/proc_control' in nodes_ for nodes_ in [*pubs.values(), *subs.values()])
