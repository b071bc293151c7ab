"""Issue 19 item 1 through a real ROS 1 graph: the node (``proc_control run --transport ros1 --sim station_keeping``)
holds its station while a rospy peer publishes 0.3 s of a 100 rad/s IMU rate on /provider_imu/imu_info.

The peer is a Debian rospy node and the vehicle's IMU: it turns the simulator's true state (/proc_simulation/true_state,
published by the node's process over ROS 1, 50 Hz) into sensor_msgs/Imu (the simulator's own IMU is slowed to 1 Hz).
Once the node has held its station for 4 s it forges 0.3 s of 100 rad/s rates (the attitude stays true), then
reports the true position's largest distance from where it was when the attack began, over the next 4 s.
"""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

from conftest import ROOT, RosMaster, free_port

ATTACKER = r"""
import json, math, os, sys, threading, time, rospy
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu
rospy.init_node('imu_provider')
pub = rospy.Publisher('/provider_imu/imu_info', Imu, queue_size=100)
state = {'attack': False, 'sent': 0}
lock = threading.Lock()
def on_truth(m):  # the IMU of the true state (50 Hz), with an absurd rate while attacking
    imu = Imu()
    imu.header.stamp = m.header.stamp
    imu.orientation = m.pose.pose.orientation
    imu.angular_velocity = m.twist.twist.angular
    with lock:
        state['p'] = (m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
        if state['attack']:
            imu.angular_velocity.x = imu.angular_velocity.y = imu.angular_velocity.z = 100.0
            state['sent'] += 1
    pub.publish(imu)
rospy.Subscriber('/proc_simulation/true_state', Odometry, on_truth)
trigger = sys.argv[1]
deadline = time.time() + 90
while not os.path.exists(trigger) and time.time() < deadline:
    time.sleep(0.01)
with lock:
    p0, state['attack'] = state['p'], True
time.sleep(0.3)
with lock:
    state['attack'] = False
worst = 0.0
end = time.time() + 4.0
while time.time() < end:
    with lock:
        worst = max(worst, math.dist(state['p'], p0))
    time.sleep(0.02)
print(json.dumps({'sent': state['sent'], 'excursion_m': worst}), flush=True)
while not os.path.exists(trigger + '.done') and time.time() < deadline + 30:  # go on providing the IMU
    time.sleep(0.01)
"""


def _health(port: int) -> dict:
    with socket.create_connection(('127.0.0.1', port), timeout=5) as s:
        data = b''
        while not data.endswith(b'\n'):
            chunk = s.recv(65536)
            if not chunk:
                break
            data += chunk
    return json.loads(data)


def test_imu_rate_attack_from_a_rospy_peer_does_not_move_the_station(
    rosmaster: RosMaster, python: str, tmp_path: Path
) -> None:
    # the shipped station keeping with the simulator's own IMU at 1 Hz: the rospy peer is the IMU
    shipped = (ROOT / 'sim' / 'scenarios' / 'station_keeping.yaml').read_text()
    scenario = tmp_path / 'station_keeping_ros_imu.yaml'
    scenario.write_text(shipped.replace('imu: 100.0', 'imu: 1.0').replace('name: station_keeping', 'name: sk_ros_imu'))
    trigger = tmp_path / 'attack'
    port = free_port()
    node = subprocess.Popen(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--sim', str(scenario),
         '--duration', '60', '--health-port', str(port)],
        env={**rosmaster.env, 'PROC_CONTROL_HEALTH_PORT': str(port)},
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )  # fmt: skip
    imu = rosmaster.peer(ATTACKER, str(trigger))
    try:
        reports: list[dict] = []
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # the waypoint is sent at 1 s: hold it for 4 s before the attack
            try:
                reports.append(_health(port))
            except OSError:
                time.sleep(0.2)  # not serving yet
                continue
            held = [r for r in reports if r.get('mode') == 11 and r['status'] in ('SOLVED', 'SOLVED_INACCURATE')]
            if held and held[-1]['t'] - held[0]['t'] > 4.0:
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f'the node never held its station: {reports[-1:]}')
        trigger.touch()
        reader = threading.Thread(target=lambda: lines.append(imu.stdout.readline()), daemon=True)
        lines: list[str] = []
        reader.start()
        deadline = time.monotonic() + 30
        while reader.is_alive() and time.monotonic() < deadline:
            reports.append(_health(port))
            time.sleep(0.05)
        assert lines and lines[0].strip(), 'the IMU peer reported nothing'
        result = json.loads(lines[0])
        print('attack result:', result)  # the figure of the report (pytest -s)
        final = _health(port)  # while the peer still provides the IMU
        Path(f'{trigger}.done').touch()
    finally:
        for proc in (imu, node):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    log = node.stdout.read() if node.stdout else ''
    assert result['sent'] >= 10, result  # 0.3 s of the 50 Hz truth
    # every forged sample was dropped and counted
    assert final['rejected'].get('imu', 0) == result['sent'], (final, result)
    assert 'angular_velocity.x = 100 rad/s beyond' in final['last_rejection']['reason']
    assert any(r.get('degraded') == ['imu'] and r['healthy'] is False for r in reports), reports[-5:]
    # (healthy may still be false from a control period missed on a loaded machine: the watchdog's, not ours)
    assert final['degraded'] == [] and final['mode'] == 11, final
    assert final['status'] in ('SOLVED', 'SOLVED_INACCURATE'), final
    assert result['excursion_m'] < 0.05, result  # before: 1.4 m (see the note)
    assert 'imu dropped (implausible, 1 so far)' in log
