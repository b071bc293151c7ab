"""``python -m drivers stream vn100 --ros1``: frames from a pseudo-terminal reach a real rospy subscriber."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import tty
from pathlib import Path

from drivers import vn100

ROOT = Path(__file__).resolve().parents[1]

LISTENER = r"""
import json, sys, rospy
from sensor_msgs.msg import Imu
rospy.init_node('listener')
msg = rospy.wait_for_message('/provider_imu/imu_info', Imu, timeout=40)
print(json.dumps({'w': msg.orientation.w, 'z': msg.orientation.z, 'gz': msg.angular_velocity.z,
                  'cov': msg.angular_velocity_covariance[0]}), flush=True)
"""


def test_stream_publishes_imu_to_a_real_rospy_node(rosmaster, tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    port = tmp_path / 'IMU'
    port.symlink_to(os.ttyname(slave))
    listener = rosmaster.peer(LISTENER)
    stream = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'drivers',
            'stream',
            'vn100',
            '--port',
            str(port),
            '--ros1',
            '--quiet',
            '--duration',
            '60',
        ],
        cwd=ROOT,
        env=rosmaster.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    frame = vn100.encode_vnqmr((0.0, 0.0, 0.6, 0.8), (1, 0, 0), (0, 0, -9.81), (0.0, 0.0, 0.25))
    try:
        deadline = time.monotonic() + 45
        while listener.poll() is None and time.monotonic() < deadline:
            os.write(master, frame)
            time.sleep(0.02)
        out, err = listener.communicate(timeout=10)
    finally:
        for proc in (listener, stream):
            if proc.poll() is None:
                proc.terminate()  # the stream command stops cleanly on SIGTERM (unregisters from the master)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        os.close(master)
        os.close(slave)
    assert listener.returncode == 0, err
    assert stream.returncode == 0, stream.stderr.read()
    got = json.loads(out.strip().splitlines()[-1])
    # VectorNav's scalar-last (0, 0, 0.6, 0.8) arrives in ROS as z = 0.6, w = 0.8.
    assert (got['w'], got['z'], got['gz']) == (0.8, 0.6, 0.25) and got['cov'] > 0
