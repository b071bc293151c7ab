"""The seed's 2021 AddPose (no ``rotation`` field, another md5sum) is accepted from a real rospy publisher over
TCPROS and from a bag written by the real rosbag, decoded with its own definition, rotation taking the seed's
behaviour (true: the short way); a publisher of another type on the topic is still refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from bag_tools.decoding import Decoder
from bag_tools.reader import open_reader
from conftest import ROS_PYTHON, RosMaster, wait_for
from proc_control.messages import LegacyTypes, MessageError, TopicMap, default_types
from proc_control.ros1 import Ros1Node

TYPES = default_types()
TOPICS = TopicMap.default()
LEGACY = LegacyTypes(TYPES)
(MD5_2021,) = LEGACY.md5sums('sonia_common/AddPose')
FULL_2021 = LEGACY._types.definition(LEGACY.definition('sonia_common/AddPose', MD5_2021).store_name)

# genpy's own generator builds the 2021 class from the definition text (md5sum computed by genpy, not by us)
_CLASS = r"""
import sys, genpy.dynamic
AddPose = genpy.dynamic.generate_dynamic('sonia_common/AddPose', sys.argv[1])['sonia_common/AddPose']
def waypoint(z):
    m = AddPose()
    m.position.x, m.position.y, m.position.z = 1.5, -2.0, z
    m.orientation.z = 90.0
    m.frame, m.speed, m.fine = 1, 2, 0.5
    return m
"""
_PUBLISH = (
    _CLASS
    + r"""
import time, rospy
print(AddPose._md5sum, AddPose._type, sorted(AddPose.__slots__), flush=True)
rospy.init_node('mission_2021')
pubs = [rospy.Publisher(t, AddPose, queue_size=10) for t in sys.argv[2:4]]
while not rospy.is_shutdown():
    for p in pubs:
        p.publish(waypoint(3.0))
    time.sleep(0.1)
"""
)
_OTHER = r"""
import sys, time, rospy
from std_msgs.msg import String
rospy.init_node('not_a_mission')
pub = rospy.Publisher(sys.argv[1], String, queue_size=10)  # another type on the same topic: refused
while not rospy.is_shutdown():
    pub.publish(String('x'))
    time.sleep(0.1)
"""
_BAG = (
    _CLASS
    + r"""
import rosbag, rospy
from nav_msgs.msg import Odometry
from std_msgs.msg import Bool, UInt8
with rosbag.Bag(sys.argv[2], 'w') as bag:
    for k in range(1, 81):  # the state, at rest 0.5 m deep: 20 Hz for 4 s
        odom = Odometry()
        odom.header.stamp = rospy.Time(0, 50_000_000 * k)
        odom.pose.pose.position.z, odom.pose.pose.orientation.w = 0.5, 1.0
        bag.write(sys.argv[5], odom, odom.header.stamp)
    bag.write(sys.argv[6], UInt8(2), rospy.Time(0, 500_000_000))  # the seed's trajectory mode
    bag.write(sys.argv[3], waypoint(1.0), rospy.Time(1, 0))
    bag.write(sys.argv[3], waypoint(2.0), rospy.Time(1, 500_000_000))
    bag.write(sys.argv[4], Bool(True), rospy.Time(2, 0))
print(AddPose._md5sum)
"""
)


def _check(msg: Any, z: float) -> None:
    assert msg.__msgtype__ == 'sonia_common/msg/AddPose'
    assert (msg.position.x, msg.position.y, msg.position.z) == (1.5, -2.0, z)
    assert (msg.orientation.x, msg.orientation.y, msg.orientation.z) == (0.0, 0.0, 90.0)
    assert (msg.frame, msg.speed, msg.fine) == (1, 2, 0.5)
    assert msg.rotation is True  # absent in 2021: the seed turned the short way


def test_a_2021_rospy_publisher_connects_over_tcpros(rosmaster: RosMaster) -> None:
    assert TYPES.md5sum('sonia_common/AddPose') != MD5_2021
    got: list[Any] = []
    raw: list[bytes] = []
    seed, sonia = TOPICS.name('seed_add_pose'), TOPICS.name('add_pose')
    node = Ros1Node('proc_control', TYPES, env=rosmaster.env)
    peers: list[subprocess.Popen[str]] = []
    try:
        sub = node.subscribe(seed, 'sonia_common/AddPose', got.append)
        node.subscribe(sonia, 'sonia_common/AddPose', raw.append, raw=True)  # the bridge's path: bytes to the bus
        node.start()
        peers = [rosmaster.peer(_PUBLISH, FULL_2021, seed, sonia), rosmaster.peer(_OTHER, seed)]
        arrived = wait_for(lambda: (got and raw) or peers[0].poll() is not None, timeout=30)
        wait_for(lambda: any(c.refused for c in sub.connections), timeout=20)
        refused = [c.refused for c in sub.connections if c.refused]
    finally:
        node.close()
        for peer in peers:
            peer.terminate()
        out, err = peers[0].communicate(timeout=10) if peers else ('', '')
        for peer in peers[1:]:
            peer.communicate(timeout=10)
    assert arrived and got and raw, err
    md5, typename, slots = out.split()[0], out.split()[1], out.split('[', 1)[1]
    assert (md5, typename) == (MD5_2021, 'sonia_common/AddPose') and 'rotation' not in slots
    _check(got[0], 3.0)
    _check(TYPES.deserialize(raw[0], 'sonia_common/AddPose'), 3.0)
    assert len(raw[0]) == 59  # the current definition's bytes: 58 of 2021 + the bool
    # the String publisher on the same topic: asked for any md5sum, answered std_msgs/String, refused
    assert len(refused) == 1 and 'not_a_mission' in refused[0] and 'std_msgs/String' in refused[0], refused


def test_a_2021_bag_is_read_replayed_and_reported(ros1: str, tmp_path: Path) -> None:
    bag = tmp_path / 'mission_2021.bag'
    seed, compute = TOPICS.name('seed_add_pose'), TOPICS.name('compute_trajectory')
    odom, mode = TOPICS.name('odometry_in'), TOPICS.name('set_mode')
    res = subprocess.run(
        [ROS_PYTHON, '-c', _BAG, FULL_2021, str(bag), seed, compute, odom, mode],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [MD5_2021]
    with open_reader(bag) as reader:
        decoder = Decoder(TYPES, reader.connections)
        cid = next(c for c, i in reader.connections.items() if i.topic == seed)
        assert decoder.checks[cid].status == 'legacy' and 'rotation = true' in decoder.checks[cid].detail
        msgs = [decoder.decode(c, d) for _, c, d in reader.messages() if c == cid]
    assert len(msgs) == 2
    _check(msgs[0], 1.0)
    _check(msgs[1], 2.0)
    info = subprocess.run(
        [sys.executable, '-m', 'bag_tools', 'info', str(bag), '--json'], capture_output=True, text=True, timeout=60
    )
    assert info.returncode == 0, info.stderr
    report = json.loads(info.stdout)
    assert report['types'][seed]['status'] == 'legacy', report['types']
    assert report['topics'][seed]['decoded'] == 2 and report['topics'][seed]['undecodable'] == 0
    replay = subprocess.run(
        [sys.executable, '-m', 'bag_tools', 'replay', str(bag), '--out', str(tmp_path / 'out.bag'), '--json'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert replay.returncode == 0, replay.stderr
    summary = json.loads(replay.stdout)
    assert summary['inputs_fed']['seed_add_pose'] == 2 and summary['inputs_fed']['compute_trajectory'] == 1
    assert summary['node']['refusals'] == 0 and summary['node']['errors'] == 0, summary['node']
    # the trajectory generated from the two 2021 waypoints (frame 1: 1 m then 2 m further down) is followed
    with open_reader(tmp_path / 'out.bag') as reader:
        ref = TOPICS.name('reference')
        ids = {c for c, i in reader.connections.items() if i.topic == ref}
        depths = [
            TYPES.deserialize(d, 'nav_msgs/Odometry').pose.pose.position.z for _, c, d in reader.messages() if c in ids
        ]
    assert depths and depths[0] == pytest.approx(0.5) and depths[-1] > 0.52, depths[-3:]


def test_an_unknown_older_md5_is_not_decoded() -> None:
    md5 = '0' * 32
    assert LEGACY.definition('sonia_common/AddPose', md5) is None
    with pytest.raises(MessageError, match='no older definition'):
        LEGACY.decode('sonia_common/AddPose', md5, b'')
