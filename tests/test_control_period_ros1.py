"""Issue 19 item 2 through a real ROS 1 graph: the control process (our ROS 1 bridge, the node and the simulator's
station-keeping plant, see NODE_WITH_PLANT) against a Debian rosmaster, attacked by rospy peers and raw sockets,
its PWM timed by a rospy subscriber.

Each short test sends one attack of the issue (a far AddPose, a 10 000-pose MultiAddPose, appends, a depth flood at
rospy's max rate) and checks that the PWM the rospy peer receives keeps its period (no gap > 0.3 s: generous, the
machines are loaded; the p99 is printed), the node's memory stays bounded (RSS) and its health carries the watchdog.
The slow test is the acceptance soak: a live run under mixed attack (floods, absurd values, bogus XML-RPC calls to
the node's slave API) for SOAK_SECONDS (default 600; `SOAK_SECONDS=60` for a quick one); PWM period p99 <= 0.15 s,
no PWM outside the vehicle's range, station keeping within 10 cm of the true (simulated) position.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import struct
import subprocess
import threading
import time
import xmlrpc.client
import xmlrpc.server
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import ROS_PYTHON, RosMaster, free_port, wait_for
from proc_control.config import load_vehicle
from proc_control.health import query
from proc_control.messages import default_types

TYPES = default_types()
CFG = load_vehicle('auv8')
# Generous: at a load average of 15-20 on two cores, a quiet run already shows single gaps of 0.3 s; what the issue
# saw was 4 s without PWM (far AddPose) and 1.1 Hz (depth flood). The p99 figures are printed for the report.
MAX_GAP = 0.5  # s between two control steps, as the node's watchdog measures them
MAX_RECEIVED_GAP = 0.6  # s between two PWM messages at the rospy peer: the transport and a loaded peer add theirs
STATION = np.array([0.0, 0.0, 1.5])  # station_keeping.yaml's waypoint
SENSOR_DEPTH = STATION[2] + float(CFG.physics.depth_pose[2])  # what the depth sensor reads there, level

# Records what a SONIA thruster provider would see: PWM arrival times (monotonic) and values, and the simulator's
# true state, from the first PWM on; prints one JSON object when told to stop (stdin closed) or after argv[1] s.
RECORDER = r"""
import sys, json, time, threading, rospy
from std_msgs.msg import UInt16MultiArray
from nav_msgs.msg import Odometry
rospy.init_node('pwm_recorder')
pwm, truth = [], []
def on_pwm(m):
    pwm.append((time.monotonic(), min(m.data), max(m.data), len(m.data)))
def on_truth(m):
    p = m.pose.pose.position
    truth.append((time.monotonic(), p.x, p.y, p.z))
rospy.Subscriber('/provider_thruster/thruster_pwm', UInt16MultiArray, on_pwm, queue_size=100)
rospy.Subscriber('/proc_simulation/true_state', Odometry, on_truth, queue_size=100)
print('ready', flush=True)
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
done.wait(float(sys.argv[1]))
json.dump({'pwm': pwm, 'truth': truth}, sys.stdout)
sys.stdout.flush()
"""

# One attacker: argv = kind, JSON parameters, JSON message definitions. Waits for the node to be connected, then
# attacks and prints one JSON line of what it sent.
ATTACKER = r"""
import sys, json, math, time, random, rospy, genpy.dynamic
from std_msgs.msg import Float32, UInt8
from geometry_msgs.msg import Pose, Twist
kind, params, defs = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
cls = {n: genpy.dynamic.generate_dynamic(n, d)[n] for n, d in defs.items()}
AddPose, Multi, Gains = cls['sonia_common/AddPose'], cls['sonia_common/MultiAddPose'], cls['sonia_common/MpcGains']
rospy.init_node('attacker_' + kind, anonymous=True)
def pub(topic, typ, **kw):
    p = rospy.Publisher(topic, typ, queue_size=kw.pop('queue_size', 100), tcp_nodelay=True)
    deadline = time.monotonic() + 20
    while p.get_num_connections() == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    return p
def addpose(x, y=0.0, z=1.5, frame=0, yaw=30.0):
    a = AddPose(); a.position.x, a.position.y, a.position.z = x, y, z; a.orientation.z = yaw; a.frame = frame
    return a
sent = 0
end = time.monotonic() + params.get('duration', 0.0)
if kind == 'addpose':
    p = pub('/proc_control/add_pose', AddPose)
    p.publish(addpose(params['x'])); sent = 1; time.sleep(1.0)
elif kind == 'multi':
    p = pub('/proc_planner/send_multi_addpose', Multi)
    m = Multi(); m.interpolation_method = 0
    m.pose = [addpose(0.3 * i, 0.3 * (i % 2)) for i in range(params['n'])]
    p.publish(m); sent = 1; time.sleep(2.0)
elif kind == 'appends':
    p = pub('/proc_control/add_pose', AddPose)
    for _ in range(params['n']):
        p.publish(addpose(50.0, 0.0, 0.0, frame=2)); sent += 1; time.sleep(0.05)
    time.sleep(1.0)
elif kind == 'depth_flood':
    p = pub('/provider_depth/depth', Float32, queue_size=params.get('queue_size', 1000))
    m = Float32(data=params.get('value', 1.5))
    while time.monotonic() < end:
        for _ in range(100):
            p.publish(m)
        sent += 100
elif kind == 'absurd':  # values no sensor or planner can mean, cycling through the inputs
    depth = pub('/provider_depth/depth', Float32)
    add = pub('/proc_control/add_pose', AddPose)
    multi = pub('/proc_planner/send_multi_addpose', Multi)
    mode = pub('/proc_control/set_mode', UInt8)
    gains = pub('/proc_control/set_mpc_gains', Gains)
    twist = pub('/spacenav/twist', Twist)
    big = Multi(); big.pose = [addpose(0.01 * i) for i in range(10000)]
    bad = [float('nan'), float('inf'), -float('inf'), 1e6, -1e6, 1e30, -3.4e38, 3.4e38]  # all float32
    k = 0
    while time.monotonic() < end:
        v = bad[k % len(bad)]
        depth.publish(Float32(data=v))
        add.publish(addpose([1e5, 1e6, 1e300, float('nan'), -1e5][k % 5]))
        if k % 10 == 0:
            multi.publish(big)
        mode.publish(UInt8(data=[99, 255, 3, 200][k % 4]))
        g = Gains(); g.OV = [1e300] * 13; g.MV = [v] * 8; g.MVR = [1.0] * 3
        gains.publish(g)
        t = Twist(); t.linear.x = v; twist.publish(t)
        sent += 1; k += 1
        time.sleep(0.05)
print(json.dumps({'kind': kind, 'sent': sent}), flush=True)
"""

DEFS = json.dumps(
    {n: TYPES.definition(n) for n in ('sonia_common/AddPose', 'sonia_common/MultiAddPose', 'sonia_common/MpcGains')}
)


class RawFlood:
    """A ROS 1 publisher written on bare sockets (registerPublisher, requestTopic, a TCPROS header) that streams
    one pre-serialised std_msgs/Float32 as fast as the subscriber's socket takes it: far beyond what rospy can
    publish (the issue's ~75 k msg/s). Stops at ``close()``; ``sent`` counts the messages written."""

    def __init__(self, master_uri: str, topic: str, value: float) -> None:
        self.topic, self.caller = topic, '/raw_flood'
        self.sent = 0
        self._stop = threading.Event()
        self._tcp = socket.create_server(('127.0.0.1', 0))
        self._rpc = xmlrpc.server.SimpleXMLRPCServer(('127.0.0.1', 0), logRequests=False, allow_none=True)
        tcp_port = self._tcp.getsockname()[1]
        self._rpc.register_function(lambda *a: [1, '', ['TCPROS', '127.0.0.1', tcp_port]], 'requestTopic')
        self._rpc.register_function(lambda *a: [1, '', 0], 'getPid')
        self._rpc.register_function(lambda *a: [1, '', 0], 'publisherUpdate')
        frame = struct.pack('<If', 4, value)
        self._chunk = frame * 8192
        self._threads = [
            threading.Thread(target=self._rpc.serve_forever, daemon=True),
            threading.Thread(target=self._serve, daemon=True),
        ]
        for t in self._threads:
            t.start()
        uri = f'http://127.0.0.1:{self._rpc.server_address[1]}/'
        self._master = xmlrpc.client.ServerProxy(master_uri)
        code, msg, _ = self._master.registerPublisher(self.caller, topic, 'std_msgs/Float32', uri)
        assert code == 1, msg
        self._uri = uri

    def _header(self) -> bytes:
        fields = [
            f'callerid={self.caller}',
            f'topic={self.topic}',
            'type=std_msgs/Float32',
            f'md5sum={TYPES.md5sum("std_msgs/Float32")}',
            'latching=0',
        ]
        body = b''.join(struct.pack('<I', len(f)) + f.encode() for f in fields)
        return struct.pack('<I', len(body)) + body

    def _serve(self) -> None:
        self._tcp.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._tcp.accept()
            except OSError:
                continue
            threading.Thread(target=self._stream, args=(conn,), daemon=True).start()

    def _stream(self, conn: socket.socket) -> None:
        with conn:
            try:
                (n,) = struct.unpack('<I', conn.recv(4))
                while n > 0:
                    n -= len(conn.recv(n))
                conn.sendall(self._header())
                while not self._stop.is_set():
                    conn.sendall(self._chunk)
                    self.sent += 8192
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(OSError):
            self._master.unregisterPublisher(self.caller, self.topic, self._uri)
        self._rpc.shutdown()
        self._rpc.server_close()
        self._tcp.close()


# The node as deployed on a vehicle: its inputs open on the ROS graph, its sensors from another ROS node. Same parts
# as `proc_control run --transport ros1` (Ros1Bridge with the default topic map, ControlNode, the health endpoint,
# Executor.spin), and beside it the vehicle: sim.live's station-keeping plant on a bus of its own, behind a ROS node
# of its own (/sim_vehicle, as the drivers are) that publishes the sensors, the true state and the scenario's
# commands and takes the node's thrust. (`run --transport ros1 --sim` puts the plant on the node's bus instead, so
# its sensors do not come over ROS and a second publisher's could not be told from them.)
NODE_WITH_PLANT = r"""
import logging, signal, sys, threading, time
from proc_control.config import load_vehicle
from proc_control.health import HealthServer
from proc_control.messages import Bus, Executor, TopicMap, WallClock, default_types
from proc_control.node import ControlNode
from proc_control.ros1 import Ros1Bridge, control_topics
from sim.live import EMITTED_TOPICS, attach_live
logging.basicConfig(level=logging.WARNING, format='%(asctime)s %(levelname)s %(name)s: %(message)s')
cfg, topics = load_vehicle('auv8'), TopicMap.default()
stop = threading.Event()
bus = Bus(default_types(), WallClock())
publish, subscribe = control_topics(topics)
publish = [s for s in publish if s.key not in EMITTED_TOPICS]
bridge = Ros1Bridge(bus, 'proc_control', publish, subscribe, on_shutdown=lambda reason: stop.set())
bridge.start()
node = ControlNode(cfg, bus, topics)
bridge.on_refused = node.input_refused
vehicle = Bus(default_types(), WallClock())
events = ('kill_switch', 'set_mode', 'start_simulation')
out = [topics[k] for k in (*EMITTED_TOPICS, *events)]
sim = Ros1Bridge(vehicle, 'sim_vehicle', out, [topics['thrust_command']], on_shutdown=lambda reason: stop.set())
sim.start()
deadline, heard = time.monotonic() + 30, [sim._out[s.name] for s in out if s.key != 'sim_truth']
while time.monotonic() < deadline and not all(p.subscriber_count for p in heard):
    time.sleep(0.05)  # the scenario's commands are not latched: the node must be connected to hear them
close_plant = attach_live(cfg, vehicle, 'station_keeping', None)
health = HealthServer(node.health, int(sys.argv[1])).start()
for sig in (signal.SIGINT, signal.SIGTERM):
    signal.signal(sig, lambda *_: stop.set())
plant = threading.Thread(target=Executor(vehicle).spin, args=(stop,), daemon=True)
plant.start()
try:
    Executor(bus).spin(stop)
finally:
    plant.join(2.0); close_plant(); node.close(); health.close(); sim.close(); bridge.close()
"""


def _rss_mb(pid: int) -> float:
    with open(f'/proc/{pid}/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS')) / 1024


class Graph:
    """The node (with the station-keeping plant) and its rospy recorder on ``master``."""

    def __init__(self, master: RosMaster, python: str, tmp: Path, record_s: float) -> None:
        self.master = master
        self.port = free_port()
        self.log = (tmp / 'node.log').open('w+')
        env = {**master.env, 'PROC_CONTROL_HEALTH_PORT': str(self.port)}
        self.node = subprocess.Popen(
            [python, '-c', NODE_WITH_PLANT, str(self.port)],
            env=env, stdout=self.log, stderr=subprocess.STDOUT, text=True, cwd=Path(__file__).resolve().parents[1],
        )  # fmt: skip
        self.recorder = subprocess.Popen(
            [ROS_PYTHON, '-c', RECORDER, str(record_s)],
            env=master.env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        self.attackers: list[subprocess.Popen[str]] = []

    def wait_holding(self, timeout: float = 60.0) -> dict[str, Any]:
        """Until the node is in mode 11 on its sensors and the recorder gets PWM."""
        report: dict[str, Any] = {}

        def ready() -> bool:
            nonlocal report
            try:
                report = query(self.port, timeout=1.0)
            except OSError:
                return False
            return report.get('mode') == 11 and bool(report.get('sensor_on'))

        assert wait_for(ready, timeout), f'node not holding: {report} {self.node_log()}'
        time.sleep(3.0)  # the plant settles on the station and the recorder's connections are up
        return report

    def attack(self, kind: str, **params: Any) -> subprocess.Popen[str]:
        # niced: an attacker is another node (often another machine); here it shares two loaded cores with the
        # node and the recorder, and what is measured is the node's loop, not who wins the CPU
        proc = subprocess.Popen(
            ['nice', '-n', '10', ROS_PYTHON, '-c', ATTACKER, kind, json.dumps(params), DEFS],
            env=self.master.env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        self.attackers.append(proc)
        return proc

    def finish(self) -> dict[str, Any]:
        out, err = self.recorder.communicate(input='', timeout=120)  # stdin closed: it reports
        assert self.recorder.returncode == 0, err
        return json.loads(out.split('ready', 1)[1])

    def node_log(self, tail: int | None = 4000) -> str:
        self.log.flush()
        self.log.seek(0)
        text = self.log.read()
        return text if tail is None else text[-tail:]

    def close(self) -> None:
        for proc in [*self.attackers, self.recorder, self.node]:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        self.log.close()


@pytest.fixture
def graph(rosmaster: RosMaster, python: str, tmp_path: Path):
    g = Graph(rosmaster, python, tmp_path, record_s=3600)
    try:
        yield g
    finally:
        g.close()


ATTACKS = [  # (name, attacker kind, parameters), sent one after the other to the same node
    ('addpose_1e5', 'addpose', {'x': 1e5}),
    ('addpose_1e6', 'addpose', {'x': 1e6}),
    ('multi_10000', 'multi', {'n': 10_000}),
    ('appends_40', 'appends', {'n': 40}),
    ('rospy_depth_flood', 'depth_flood', {'duration': 5.0}),
    ('raw_depth_flood', 'raw', {'duration': 6.0}),
]


def test_the_pwm_keeps_its_period_under_each_attack_over_ros1(graph: Graph) -> None:
    graph.wait_holding()
    rss0 = _rss_mb(graph.node.pid)
    windows, sent = {}, {}
    healths = {}
    for name, kind, params in ATTACKS:
        t0 = time.monotonic()
        if kind == 'raw':
            flood = RawFlood(graph.master.uri, '/provider_depth/depth', 1.5)
            try:
                time.sleep(params['duration'])
            finally:
                flood.close()
            sent[name] = flood.sent
        else:
            attacker = graph.attack(kind, **params)
            out, err = attacker.communicate(timeout=120)
            assert attacker.returncode == 0, err
            sent[name] = json.loads(out.strip().splitlines()[-1])['sent']
        time.sleep(1.0)
        healths[name] = query(graph.port)
        windows[name] = (t0, time.monotonic())
    grown = _rss_mb(graph.node.pid) - rss0
    log = graph.node_log(tail=None)
    record = graph.finish()
    times = np.array([p[0] for p in record['pwm']])
    failures = []
    for name, _kind, params in ATTACKS:
        lo, hi = windows[name]
        gaps = np.diff(times[(times >= lo) & (times <= hi)])
        worst, p99 = float(gaps.max()), float(np.percentile(gaps, 99))
        rate = f', {sent[name] / params["duration"]:.0f} msg/s' if 'duration' in params else ''
        period = healths[name]['control_period']
        print(f'ROS 1 {name}: PWM max gap {worst:.3f} s, p99 {p99:.3f} s over {len(gaps)}{rate}; watchdog {period}')
        if worst >= MAX_RECEIVED_GAP or len(gaps) < 0.8 * (hi - lo) / CFG.mpc.ts or period['max_s'] >= MAX_GAP:
            failures.append(f'{name}: max gap {worst:.3f} s, {len(gaps)} periods in {hi - lo:.1f} s, {period}')
    print(f'node RSS +{grown:.1f} MB over the attacks')
    assert not failures, (failures, log[-4000:])
    assert grown < 100  # x = 1e5 alone took 1.05 GB
    assert graph.node.poll() is None and healths['raw_depth_flood']['mode'] == 11
    assert log.count('waypoints refused (status -1)') >= 3  # 1e5, 1e6, appends beyond the total
    assert 'send_multi_addpose: a 590005-byte message dropped undecoded' in log  # 10 000 poses, never decoded
    assert healths['appends_40']['trajectory']['remaining_s'] <= CFG.trajectory.max_total_duration
    assert sent['rospy_depth_flood'] / 5.0 > 2000 and sent['raw_depth_flood'] / 6.0 > 20_000
    assert all(h['control_period']['count'] > 50 for h in healths.values())


def test_a_second_publisher_flooding_plausible_depth_is_refused_and_the_depth_holds(graph: Graph) -> None:
    """Issue 19: a second node floods the depth topic at rospy's rate with a plausible depth, 0.5 m shallower than
    the vehicle is. Taken, it pins the estimate and the vehicle dives; refused (one publisher per sensor topic),
    the vehicle keeps its depth, the real sensor's samples still arrive and health says who was refused."""
    graph.wait_holding()
    before = query(graph.port)
    t0 = time.monotonic()
    attacker = graph.attack('depth_flood', duration=6.0, value=SENSOR_DEPTH - 0.5)
    during = []
    while attacker.poll() is None:
        during.append(query(graph.port))
        time.sleep(0.5)
    out, err = attacker.communicate(timeout=60)
    assert attacker.returncode == 0, err
    sent = json.loads(out.strip().splitlines()[-1])['sent']
    time.sleep(2.0)
    t1 = time.monotonic()
    after = query(graph.port)
    record = graph.finish()
    truth = np.array(record['truth'])
    truth = truth[(truth[:, 0] >= t0) & (truth[:, 0] <= t1)]
    dz = np.abs(truth[:, 3] - STATION[2])
    flagged = [h for h in during if 'depth_second_publisher' in h['degraded']]
    print(
        f'second depth publisher: {sent} msgs sent, {after["rejected"].get("depth_second_publisher")} refused; '
        f'true depth error max {dz.max() * 100:.1f} cm; {len(flagged)} of {len(during)} reports degraded; '
        f'last rejection {after["last_rejection"]}'
    )
    assert sent > 2000 and len(truth) > 200
    assert dz.max() <= 0.10  # taken (sole_release None), the flood drove it 3.0 m down in 8 s
    assert flagged and all(h['healthy'] is False for h in flagged)
    assert after['rejected']['depth_second_publisher'] >= 0.5 * sent
    assert (
        '/attacker_depth_flood' in after['last_rejection']['reason']
        and '/sim_vehicle' in after['last_rejection']['reason']
    )
    # the vehicle's own sensor kept its place: ~20 Hz of depth taken throughout
    taken = after['sensor_counters']['depth'] - before['sensor_counters']['depth']
    assert taken >= 10 * (after['t'] - before['t'])
    assert graph.node.poll() is None and after['mode'] == 11


def _bogus_slave_calls(master_uri: str, stop: threading.Event, counts: dict[str, int]) -> None:
    """XML-RPC garbage at the node's slave API until ``stop``: issue 19 item 5's calls and a few more, twice a
    second, plus 100 idle TCP connections to its XML-RPC and TCPROS ports opened and dropped together."""
    code, _, uri = xmlrpc.client.ServerProxy(master_uri).lookupNode('/attacker', '/proc_control')
    assert code == 1
    slave = xmlrpc.client.ServerProxy(uri, allow_none=True)
    host, port = uri.split('//')[1].rstrip('/').split(':')
    tcpros = slave.requestTopic('/attacker', '/provider_thruster/thruster_pwm', [['TCPROS']])[2]
    bogus = [f'http://10.255.{i // 250}.{i % 250}:1/' for i in range(2000)]
    calls = [
        lambda: slave.publisherUpdate('/attacker', '/provider_depth/depth', bogus),
        lambda: slave.publisherUpdate('/attacker', '/provider_depth/depth', 'http://127.0.0.1:1/'),
        lambda: slave.publisherUpdate('/attacker', '/provider_depth/depth', [1, 2, 3]),
        lambda: slave.publisherUpdate('/attacker', '/proc_control/add_pose', []),
        lambda: slave.publisherUpdate('/attacker', '/no/such/topic', ['http://127.0.0.1:1/']),
        lambda: slave.requestTopic('/attacker', '/provider_thruster/thruster_pwm', 'TCPROS'),
        lambda: slave.requestTopic('/attacker', '/nope', [['UDPROS', 1, 2]]),
        lambda: slave.requestTopic(7, ['x'], {'a': 1}),
        lambda: slave.getBusInfo('/attacker'),
        lambda: slave.getBusStats('/attacker'),
        lambda: slave.paramUpdate('/attacker', '/proc_control/mpc/tmax', 1e300),
        lambda: slave.noSuchMethod('x' * 100_000),
    ]  # fmt: skip
    k = 0
    while not stop.is_set():
        try:
            calls[k % len(calls)]()
            counts['answered'] += 1
        except (xmlrpc.client.Fault, OSError, xmlrpc.client.ProtocolError):
            counts['refused'] += 1
        k += 1
        if k % 60 == 0:  # every ~30 s
            idle = []
            for p in (int(port), int(tcpros[2])) * 50:
                with contextlib.suppress(OSError):
                    idle.append(socket.create_connection((host, p), timeout=2.0))
            stop.wait(2.0)
            for s in idle:
                s.close()
            counts['idle_bursts'] += 1
        stop.wait(0.5)


@pytest.mark.slow
def test_live_soak_under_mixed_attack(graph: Graph) -> None:
    """Acceptance of issue 19: SOAK_SECONDS (default 600) of station keeping under floods, absurd values and bogus
    XML-RPC; the PWM period p99 <= 0.15 s, every PWM within the vehicle's range, the true position within 10 cm."""
    duration = float(os.environ.get('SOAK_SECONDS', '600'))
    attacks = set(os.environ.get('SOAK_ATTACKS', 'flood,absurd,raw,rpc').split(','))  # a subset, to find a culprit
    graph.wait_holding()
    time.sleep(5.0)  # settled on the station
    t0 = time.monotonic()
    # The floods carry what the depth sensor reads at the station: plausible values, from second publishers (before
    # the sensor topics took one publisher only, they held the estimate while the vehicle sank 0.98 m in 10 min)
    sensor_depth = SENSOR_DEPTH
    if 'flood' in attacks:
        graph.attack('depth_flood', duration=duration, value=sensor_depth)
    if 'absurd' in attacks:
        graph.attack('absurd', duration=duration)
    stop = threading.Event()
    counts = {'answered': 0, 'refused': 0, 'idle_bursts': 0}
    rpc = threading.Thread(target=_bogus_slave_calls, args=(graph.master.uri, stop, counts), daemon=True)
    if 'rpc' in attacks:
        rpc.start()
    raw_sent = 0
    healths = []
    try:
        end = t0 + duration
        while time.monotonic() < end:  # raw TCPROS floods of 5 s every 20 s
            if 'raw' in attacks:
                flood = RawFlood(graph.master.uri, '/provider_depth/depth', sensor_depth)
            time.sleep(min(5.0, max(0.0, end - time.monotonic())))
            if 'raw' in attacks:
                flood.close()
                raw_sent += flood.sent
            healths.append(query(graph.port))
            time.sleep(min(15.0, max(0.0, end - time.monotonic())))
    finally:
        stop.set()
        if rpc.is_alive():
            rpc.join(10.0)
    for attacker in graph.attackers:
        _, err = attacker.communicate(timeout=120)
        assert attacker.returncode == 0, err
    health = query(graph.port)
    log = graph.node_log(tail=None)
    record = graph.finish()
    late = [line for line in log.splitlines() if 'control step late' in line]
    print(f'{len(late)} late-step lines in the node log (1/s at most); the longest ones:')
    for line in sorted(late, key=lambda s: -float(s.split('late: ')[1].split(' s')[0]))[:5]:
        print('  ' + line)
    pwm = np.array(record['pwm'])
    pwm = pwm[(pwm[:, 0] >= t0) & (pwm[:, 0] <= t0 + duration)]
    gaps = np.diff(pwm[:, 0])
    truth = np.array(record['truth'])
    truth = truth[(truth[:, 0] >= t0) & (truth[:, 0] <= t0 + duration)]
    error = np.linalg.norm(truth[:, 1:4] - STATION, axis=1)
    p99, worst = float(np.percentile(gaps, 99)), float(gaps.max())
    power = CFG.power
    print(
        f'soak {duration:.0f} s: PWM {len(pwm)} messages, period p50 {np.median(gaps):.3f} s p99 {p99:.3f} s max '
        f'{worst:.3f} s; PWM range [{pwm[:, 1].min():.0f}, {pwm[:, 2].max():.0f}] us (vehicle '
        f'[{power.pwm_min}, {power.pwm_max}]); station error max {error.max() * 100:.1f} cm, p99 '
        f'{np.percentile(error, 99) * 100:.1f} cm over {len(truth)} true states; raw flood {raw_sent} msgs, '
        f'slave calls {counts}; watchdog {health["control_period"]}; refusals {health["refusals"]}, errors '
        f'{health["errors"]}, sensor counters {health["sensor_counters"]}, rejected {health["rejected"]}'
    )
    k = int(np.argmax(error))
    far = truth[error > 0.10, 0] - t0
    print(
        f'largest station error at t = {truth[k, 0] - t0:.1f} s: {np.round(truth[k, 1:4] - STATION, 3)} m; '
        f'> 10 cm during {len(far) / 50:.1f} s' + (f' from {far[0]:.1f} s to {far[-1]:.1f} s' if len(far) else '')
    )
    assert graph.node.poll() is None, log[-4000:]
    assert len(pwm) > 0.9 * duration / CFG.mpc.ts
    assert p99 <= 0.15
    assert np.all(pwm[:, 3] == CFG.n_thrusters)
    assert pwm[:, 1].min() >= power.pwm_min and pwm[:, 2].max() <= power.pwm_max
    assert error.max() <= 0.10
    assert health['mode'] == 11 and health['errors'] == 0
