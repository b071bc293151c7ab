"""`python -m proc_control run --transport ros1` as node proc_control in a real ROS 1 graph (Debian rosmaster,
rospy sensor publishers, rostopic), and `python -m proc_control status` against it."""

from __future__ import annotations

import json
import subprocess
import time
import xmlrpc.client
from pathlib import Path

import pytest

from conftest import RosMaster, free_port
from proc_control.messages import default_types

TYPES = default_types()

# A rospy peer playing the sensors: IMU 100 Hz, DVL 20 Hz (sonia_common via genpy dynamic classes), depth 20 Hz,
# and the kill switch latched at "killed" (data false).
SENSORS = r"""
import sys, json, rospy, genpy.dynamic
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool, Float32
defs = json.loads(sys.argv[1])
Dvl = genpy.dynamic.generate_dynamic('sonia_common/BodyVelocityDVL', defs)['sonia_common/BodyVelocityDVL']
rospy.init_node('fake_sensors')
imu = rospy.Publisher('/provider_imu/imu_info', Imu, queue_size=10)
dvl = rospy.Publisher('/provider_dvl/dvl_velocity', Dvl, queue_size=10)
depth = rospy.Publisher('/provider_depth/depth', Float32, queue_size=10)
kill = rospy.Publisher('/provider_kill_mission/kill_switch_msg', Bool, queue_size=1, latch=True)
kill.publish(Bool(data=False))
rate = rospy.Rate(100)
k = 0
while not rospy.is_shutdown():
    m = Imu(); m.header.stamp = rospy.Time.now(); m.orientation.w = 1.0
    imu.publish(m)
    if k % 5 == 0:
        d = Dvl(); d.header.stamp = m.header.stamp; dvl.publish(d); depth.publish(Float32(data=1.0))
    k += 1
    rate.sleep()
"""


def _start_node(python: str, master: RosMaster, port: int, *extra: str) -> subprocess.Popen[str]:
    env = {**master.env, 'PROC_CONTROL_HEALTH_PORT': str(port)}
    return subprocess.Popen(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', *extra],
        env=env,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def _status(python: str, port: int) -> tuple[int, dict]:
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'status', '--json', '--port', str(port)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    return proc.returncode, json.loads(proc.stdout)


def _wait_status(python: str, port: int, pred, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    report: dict = {}
    while time.monotonic() < deadline:
        _, report = _status(python, port)
        if pred(report):
            return report
        time.sleep(0.3)
    raise AssertionError(f'status never satisfied the condition: {report}')


def test_run_ros1_publishes_neutral_pwm_while_killed(rosmaster: RosMaster, python: str, tmp_path: Path) -> None:
    port = free_port()
    node = _start_node(python, rosmaster, port)
    sensors = rosmaster.peer(SENSORS, json.dumps(TYPES.definition('sonia_common/BodyVelocityDVL')))
    try:
        report = _wait_status(python, port, lambda r: r.get('sensor_on') and r.get('killed'))
        assert report['node'] == 'proc_control' and report['mode'] == 0
        echo = subprocess.run(
            ['rostopic', 'echo', '-n', '3', '/provider_thruster/thruster_pwm'],
            env=rosmaster.env,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert echo.returncode == 0, echo.stderr
        datas = [line for line in echo.stdout.splitlines() if line.startswith('data:')]
        assert len(datas) == 3 and all(d.replace(' ', '') == 'data:[' + ','.join(['1500'] * 8) + ']' for d in datas)
        info = subprocess.run(
            ['rostopic', 'info', '/provider_thruster/thruster_pwm'],
            env=rosmaster.env,
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        assert '/proc_control' in info.stdout.split('Subscribers:')[0]
        code, report = _status(python, port)
        assert code == 0 and report['healthy'] is True
        # what `rosnode kill /proc_control` does: the slave API's shutdown; the process must stop, not run off-graph
        code, _, uri = xmlrpc.client.ServerProxy(rosmaster.uri).lookupNode('/test', '/proc_control')
        assert code == 1
        xmlrpc.client.ServerProxy(uri).shutdown('/test', 'rosnode kill')
        assert node.wait(20) == 0
    finally:
        for proc in (sensors, node):
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    assert node.returncode == 0, node.stdout.read() if node.stdout else ''


def test_status_without_a_running_node_is_unhealthy(python: str) -> None:
    code, report = _status(python, free_port())
    assert code == 1 and report['healthy'] is False and 'no control process answers' in report['error']


@pytest.mark.parametrize('transport', ['inproc'])
def test_run_inproc_serves_health_and_stops_cleanly(python: str, transport: str) -> None:
    port = free_port()
    proc = subprocess.Popen(
        [python, '-m', 'proc_control', 'run', '--transport', transport, '--health-port', str(port), '--duration', '20'],
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        report = _wait_status(python, port, lambda r: 'mode' in r)
        # no sensors on an in-process bus of its own: waiting, not healthy-by-default, and says so
        assert report['sensor_on'] is False and report['mode'] == 0
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0


def test_run_ros1_sim_publishes_the_emulated_sensors_and_the_truth_for_rosbag_record(
    rosmaster: RosMaster, python: str, tmp_path: Path
) -> None:
    """`run --transport ros1 --sim`: the plant's IMU, DVL, depth and true state go out on their SONIA topics, so the
    real `rosbag record -a` of the live run holds them, and that bag drives a replay through the control process."""
    import signal

    from bag_tools.reader import open_reader
    from conftest import wait_for

    bag = tmp_path / 'live.bag'
    record = subprocess.Popen(
        ['rosbag', 'record', '-a', '-O', str(bag)],
        env=rosmaster.env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    port = free_port()
    node = _start_node(python, rosmaster, port, '--sim', 'station_keeping', '--duration', '60')
    try:
        _wait_status(python, port, lambda r: r.get('sensor_on') and r.get('mode') == 11, timeout=60)  # the scenario's
        time.sleep(4.0)
    finally:
        record.send_signal(signal.SIGINT)
        record.wait(30)
        node.send_signal(signal.SIGINT)
        node.wait(30)
    assert node.returncode == 0, node.stdout.read() if node.stdout else ''
    assert wait_for(bag.exists, 10)
    with open_reader(bag) as reader:
        conns = reader.connections
        times: dict[str, list[int]] = {}
        for t, cid, _ in reader.messages():
            times.setdefault(conns[cid].topic, []).append(t)
        types = {c.topic: c.typename for c in conns.values()}
    expected = {
        '/provider_imu/imu_info': ('sensor_msgs/Imu', 100.0),
        '/provider_dvl/dvl_velocity': ('sonia_common/BodyVelocityDVL', 20.0),
        '/provider_depth/depth': ('std_msgs/Float32', 20.0),
        '/proc_simulation/true_state': ('nav_msgs/Odometry', 50.0),
    }
    for topic, (typename, hz) in expected.items():
        assert types.get(topic) == typename, (topic, types)
        stamps = times[topic]
        span = (stamps[-1] - stamps[0]) / 1e9
        assert span > 3.0 and len(stamps) / span == pytest.approx(hz, rel=0.25), (topic, len(stamps), span)
    # The recording drives the control process in a replay (its sensors, not the recorded commands).
    out = tmp_path / 'replayed.bag'
    replay = subprocess.run(
        [python, '-m', 'bag_tools', 'replay', str(bag), '--out', str(out), '--json'],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert replay.returncode == 0, replay.stderr
    with open_reader(out) as reader:
        topics = [reader.connections[cid].topic for _, cid, _ in reader.messages()]
    assert topics.count('/proc_control/thrust_command') > 20
