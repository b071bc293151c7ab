"""The PathFinder's three outputs on their topics: bottom velocity (BodyVelocityDVL), beam ranges
(Float32MultiArray, NaN for a beam without detection) and altitude (Float32), through a real pseudo-terminal with
pyserial, through UDP on 127.0.0.1 into ``python -m drivers stream``, and from that command to a real rospy node."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np

from conftest import wait_for
from drivers import pathfinder as pf
from drivers.adapters import SensorDriver
from drivers.devices import DEVICES
from drivers.links import SerialReader
from proc_control.messages import Bus, TopicMap, WallClock, default_types

ROOT = Path(__file__).resolve().parents[1]
WAIT = 10.0  # generous upper bound on a loaded machine; the tests wait on events, not on time
TOPICS = TopicMap.default()
DVL, RANGES, ALTITUDE = TOPICS['dvl'], TOPICS['dvl_ranges'], TOPICS['dvl_altitude']
STREAM = (sys.executable, '-m', 'drivers', 'stream', 'pathfinder')


def test_topic_map_entries_are_driver_outputs_not_control_ones() -> None:
    from proc_control.ros1 import control_topics

    assert (RANGES.name, RANGES.typename) == ('/provider_dvl/dvl_ranges', 'std_msgs/Float32MultiArray')
    assert (ALTITUDE.name, ALTITUDE.typename) == ('/provider_dvl/dvl_altitude', 'std_msgs/Float32')
    publish, subscribe = control_topics()
    assert RANGES not in publish + subscribe and ALTITUDE not in publish + subscribe
    keys = [s.key for s, _ in DEVICES['pathfinder'].outputs(TOPICS)]
    assert keys == ['dvl', 'dvl_ranges', 'dvl_altitude']
    assert [s.key for s, _ in DEVICES['vn100'].outputs(TOPICS)] == ['imu'] and DEVICES['rs485'].outputs(TOPICS) == ()


def _ranges_m(i: int) -> tuple[float | None, ...]:
    """Every third ensemble sees no bottom; the others miss beam 2."""
    return (None,) * 4 if i % 3 == 0 else ((200 + i) / 100, None, (210 + i) / 100, (220 + i) / 100)


def test_three_messages_on_their_topics_through_a_pseudo_terminal(tmp_path: Path) -> None:
    n = 60
    bus = Bus(default_types(), WallClock())
    (spec, build), *extras = DEVICES['pathfinder'].outputs(TOPICS)
    driver = SensorDriver(bus, spec.name, spec.typename, build, [(s.name, s.typename, b) for s, b in extras])
    seen: list[str] = []
    bus.add_tap(lambda env: seen.append(env.topic))
    subs = {s.key: bus.subscribe(s.name, s.typename, queue_size=None) for s in (DVL, RANGES, ALTITUDE)}
    master, slave = os.openpty()
    tty.setraw(slave)
    port = tmp_path / 'DVL'
    port.symlink_to(os.ttyname(slave))
    frames = [pf.encode_pd45(pf.pd4_from_velocity((0.001 * i, 0.0, 0.0), _ranges_m(i))) for i in range(n)]
    try:
        with SerialReader(str(port), pf.PathfinderDecoder(), driver.handle, baud=115200) as reader:
            assert reader.connected.wait(WAIT)
            os.write(master, b''.join(frames))
            assert wait_for(lambda: driver.published == n and driver.extra_published[ALTITUDE.name] == 40)
    finally:
        os.close(master)
        os.close(slave)
    detected = [i for i in range(n) if i % 3]
    assert driver.extra_published == {RANGES.name: 40, ALTITUDE.name: 40} and driver.skipped == 0
    vel = [e.msg for e in subs['dvl'].take()]
    assert [round(m.xVelBtm * 1000) for m in vel] == list(range(n))
    ranges = [e.msg.data for e in subs['dvl_ranges'].take()]
    want = np.array([[(200 + i) / 100, math.nan, (210 + i) / 100, (220 + i) / 100] for i in detected], np.float32)
    np.testing.assert_array_equal(np.array(ranges), want)
    altitude = [e.msg.data for e in subs['dvl_altitude'].take()]
    np.testing.assert_allclose(altitude, [(630 + 3 * i) / 300 for i in detected], rtol=1e-12)
    # Per ensemble: the velocity first, then its ranges and altitude when the bottom was seen.
    assert seen[:7] == [DVL.name, DVL.name, RANGES.name, ALTITUDE.name, DVL.name, RANGES.name, ALTITUDE.name]


def _udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def _send_until_done(proc: subprocess.Popen, port: int, frames: list[bytes], done=None, limit: float = 45.0) -> None:
    """Send the ensembles round-robin every 20 ms until the process (or ``done()``) says stop."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        deadline = time.monotonic() + limit
        i = 0
        while proc.poll() is None and time.monotonic() < deadline and not (done and done()):
            tx.sendto(frames[i % len(frames)], ('127.0.0.1', port))
            i += 1
            time.sleep(0.02)


def test_stream_cli_over_udp_prints_the_three_topics() -> None:
    port = _udp_port()
    proc = subprocess.Popen(
        [*STREAM, '--udp', f'127.0.0.1:{port}', '--udp-sender', '127.0.0.1', '--count', '9'],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    seen = pf.encode_pd45(pf.pd4_from_velocity((0.25, -0.5, 0.0), (2.0, None, 2.5, 3.0)))
    try:
        _send_until_done(proc, port, [seen])
        out, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    msgs = [json.loads(x) for x in out.decode().splitlines()]
    assert len(msgs) == 9
    # Datagrams sent before the socket was bound are lost; each later one gives its three messages in order.
    assert [m['topic'] for m in msgs] == [DVL.name, RANGES.name, ALTITUDE.name] * 3
    assert [m['type'] for m in msgs[:3]] == [DVL.typename, RANGES.typename, ALTITUDE.typename]
    assert (msgs[0]['msg']['xVelBtm'], msgs[0]['msg']['yVelBtm']) == (0.25, -0.5)
    assert msgs[1]['msg']['data'] == [2.0, None, 2.5, 3.0]  # NaN (no detection) is null in JSON
    assert msgs[2]['msg']['data'] == 2.5
    stats = json.loads(err.decode().strip().splitlines()[-1])['stats']
    assert stats['published'] >= 3 and stats['extra_published'][ALTITUDE.name] >= 3


LISTENER = r"""
import json, math, sys, threading, rospy
from std_msgs.msg import Float32, Float32MultiArray
rospy.init_node('listener')
got, done = {}, threading.Event()
def keep(name):
    def cb(msg):
        got.setdefault(name, msg)
        if len(got) == 3:
            done.set()
    return cb
rospy.Subscriber(sys.argv[1], rospy.AnyMsg, keep('dvl'))  # sonia_common is not installed here
rospy.Subscriber(sys.argv[2], Float32MultiArray, keep('ranges'))
rospy.Subscriber(sys.argv[3], Float32, keep('altitude'))
print('READY', flush=True)
if not done.wait(40):
    sys.exit('timed out; got ' + ', '.join(sorted(got)))
print(json.dumps({'dvl_type': got['dvl']._connection_header['type'], 'dvl_bytes': len(got['dvl']._buff),
                  'ranges': [None if math.isnan(r) else r for r in got['ranges'].data],
                  'altitude': got['altitude'].data}), flush=True)
"""


def test_stream_cli_ros1_publishes_ranges_and_altitude_to_rospy(rosmaster) -> None:
    port = _udp_port()
    listener = rosmaster.peer(LISTENER, DVL.name, RANGES.name, ALTITUDE.name)
    stream = subprocess.Popen(
        [*STREAM, '--udp', f'127.0.0.1:{port}', '--udp-sender', '127.0.0.1', '--ros1', '--quiet', '--duration', '60'],
        cwd=ROOT,
        env=rosmaster.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    frame = pf.encode_pd45(pf.pd4_from_velocity((0.125, 0.0, 0.0), (1.5, 1.75, None, 2.0)))
    want_dvl = DEVICES['pathfinder'].build(default_types(), pf.parse_pd45(frame), 0.0)
    out_lines: list[str] = []
    reader = threading.Thread(target=lambda: out_lines.extend(listener.stdout), daemon=True)
    reader.start()
    try:
        _send_until_done(stream, port, [frame], done=lambda: listener.poll() is not None)
        reader.join(WAIT)
        listener.wait(WAIT)
    finally:
        for proc in (listener, stream):
            if proc.poll() is None:
                proc.terminate()  # the stream command unregisters from the master on SIGTERM
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    assert listener.returncode == 0, listener.stderr.read()
    assert stream.returncode == 0, stream.stderr.read().decode()
    got = json.loads(out_lines[-1])
    assert (got['dvl_type'], got['dvl_bytes']) == (DVL.typename, len(default_types().serialize(want_dvl)))
    assert got['ranges'] == [1.5, 1.75, None, 2.0] and got['altitude'] == 1.75
