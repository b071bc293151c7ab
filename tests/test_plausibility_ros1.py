"""Issue 19 item 1 through a real ROS 1 graph: ``proc_control run --transport ros1`` holding a pose (mode 10) while
the rospy peer that is its IMU publishes 0.3 s of a 100 rad/s rate on /provider_imu/imu_info.

The peer is a Debian rospy node playing the vehicle's sensors at rest (IMU 100 Hz, DVL and depth 20 Hz, kill switch
released); it asks for mode 10 once the node has seen them (sensor_on) and, once the test says the pose is held,
replaces its IMU rates by 100 rad/s for 0.3 s, then reports what the node commanded on /proc_control/thrust_command
over the next 3 s. No plant here (the sensors stay at rest): the station held under the same attack is in
test_plausibility.py, in simulated time. Before the limits, the forged rates saturated the thrusters.
"""

from __future__ import annotations

import json
import socket
import subprocess
import threading
import time
from pathlib import Path

from conftest import RosMaster, free_port
from proc_control.messages import default_types

TYPES = default_types()

PEER = r"""
import json, os, sys, threading, time, rospy, genpy.dynamic
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool, Float32, Float64MultiArray, UInt8
defs, trigger = json.loads(sys.argv[1]), sys.argv[2]
Dvl = genpy.dynamic.generate_dynamic('sonia_common/BodyVelocityDVL', defs)['sonia_common/BodyVelocityDVL']
rospy.init_node('fake_sensors')
imu = rospy.Publisher('/provider_imu/imu_info', Imu, queue_size=10)
dvl = rospy.Publisher('/provider_dvl/dvl_velocity', Dvl, queue_size=10)
depth = rospy.Publisher('/provider_depth/depth', Float32, queue_size=10)
kill = rospy.Publisher('/provider_kill_mission/kill_switch_msg', Bool, queue_size=1, latch=True)
mode = rospy.Publisher('/proc_control/set_mode', UInt8, queue_size=1, latch=True)
thrust = []
lock = threading.Lock()
def on_thrust(m):
    with lock:
        thrust.append((time.time(), list(m.data)))
rospy.Subscriber('/proc_control/thrust_command', Float64MultiArray, on_thrust)
kill.publish(Bool(data=True))  # data true: not killed
state = {'forge': False, 'sent': 0, 'k': 0}
def sensors(_event):
    m = Imu(); m.header.stamp = rospy.Time.now(); m.orientation.w = 1.0
    if state['forge']:
        m.angular_velocity.x = m.angular_velocity.y = m.angular_velocity.z = 100.0
        state['sent'] += 1
    imu.publish(m)
    if state['k'] % 5 == 0:
        d = Dvl(); d.header.stamp = m.header.stamp; dvl.publish(d); depth.publish(Float32(data=1.0))
    state['k'] += 1
rospy.Timer(rospy.Duration(0.01), sensors)
deadline = time.time() + 60
while not os.path.exists(trigger + '.mode') and time.time() < deadline:  # the node has seen the sensors
    time.sleep(0.01)
mode.publish(UInt8(data=10))
while not os.path.exists(trigger) and time.time() < deadline:
    time.sleep(0.01)
t0 = time.time()
state['forge'] = True
time.sleep(0.3)
state['forge'] = False
time.sleep(3.0)
with lock:
    before = [u for t, u in thrust if t < t0]
    after = [(t, u) for t, u in thrust if t >= t0]
run = longest = 0
for _, u in after:
    run = run + 1 if any(v >= 29.999 or v <= -24.999 for v in u) else 0
    longest = max(longest, run)
hold = before[-1]
change = max(max(abs(a - b) for a, b in zip(u, hold)) for _, u in after)
print(json.dumps({'sent': state['sent'], 'commands': len(after), 'saturated_steps': longest,
                  'max_change_n': change, 'hold_max_n': max(abs(v) for v in hold)}), flush=True)
while not os.path.exists(trigger + '.done') and time.time() < deadline + 30:
    time.sleep(0.01)
"""


def _health(port: int) -> dict:
    with socket.create_connection(('127.0.0.1', port), timeout=5) as s:
        return json.loads(s.makefile().readline())


def test_imu_rate_attack_from_a_rospy_peer_is_dropped_and_never_saturates_the_thrust(
    rosmaster: RosMaster, python: str, tmp_path: Path
) -> None:
    trigger = tmp_path / 'attack'
    port = free_port()
    node = subprocess.Popen(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--duration', '90',
         '--health-port', str(port)],
        env={**rosmaster.env, 'PROC_CONTROL_HEALTH_PORT': str(port)},
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )  # fmt: skip
    peer = rosmaster.peer(PEER, json.dumps(TYPES.definition('sonia_common/BodyVelocityDVL')), str(trigger))
    try:
        reports: list[dict] = []
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:  # sensor_on, then mode 10: hold the pose for 2 s before the attack
            try:
                reports.append(_health(port))
            except (OSError, ValueError):
                time.sleep(0.2)  # not serving yet
                continue
            if reports[-1].get('sensor_on'):
                Path(f'{trigger}.mode').touch()
            held = [r for r in reports if r.get('mode') == 10 and r['status'] in ('SOLVED', 'SOLVED_INACCURATE')]
            if held and held[-1]['t'] - held[0]['t'] > 2.0:
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f'the node never held its pose: {reports[-1:]}')
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.append(peer.stdout.readline()), daemon=True)
        reader.start()
        trigger.touch()
        deadline = time.monotonic() + 30
        while reader.is_alive() and time.monotonic() < deadline:
            reports.append(_health(port))
            time.sleep(0.05)
        assert lines and lines[0].strip(), peer.stderr.read() if peer.poll() is not None else 'no report'
        result = json.loads(lines[0])
        print('attack result:', result)  # the figures of the note (pytest -s)
        final = _health(port)  # while the peer still plays the sensors
        Path(f'{trigger}.done').touch()
    finally:
        for proc in (peer, node):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    log = node.stdout.read() if node.stdout else ''
    assert result['sent'] >= 20 and result['commands'] >= 20, result
    # every forged sample was dropped and counted; the node said so while it happened
    assert final['rejected'].get('imu', 0) == result['sent'], (final, result)
    assert 'angular_velocity.x = 100 rad/s beyond' in final['last_rejection']['reason']
    assert any(r.get('degraded') == ['imu'] and r['healthy'] is False for r in reports), reports[-5:]
    assert final['degraded'] == [] and final['mode'] == 10, final
    # the command did not follow the forged rates: at most the IMU time-out's neutral thrust (0.3 s > 0.2 s)
    assert result['saturated_steps'] == 0 and result['max_change_n'] <= result['hold_max_n'] + 0.5, result
    assert 'imu dropped (implausible, 1 so far)' in log
