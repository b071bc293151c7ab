"""One pass over a recording: per-topic statistics, type checks, and what is unusual about it (``info``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bag_tools.analysis import TopicAnalyser, TopicStats
from bag_tools.decoding import Decoder
from bag_tools.reader import open_reader
from proc_control.messages import MessageError, MessageTypes, TopicMap

SENSOR_KEYS = ('imu', 'dvl', 'depth')
ROS_TOPICS = ('/rosout', '/rosout_agg', '/clock')  # ROS's own: expected in any `rosbag record -a`, not unknown
COMMAND_KEYS = ('thruster_pwm', 'thruster_newton', 'thrust_command')


@dataclass
class Inspection:
    """The report of ``bag_tools info``: format, per-topic statistics, checks, damage and anomalies."""

    path: Path
    kind: str
    compression: str
    topics: dict[str, TopicStats]
    checks: dict[str, dict[str, Any]]
    damage: str | None
    notes: list[str]
    anomalies: list[str] = field(default_factory=list)
    legacy: dict[str, Any] = field(default_factory=dict)

    @property
    def count(self) -> int:
        return sum(s.count for s in self.topics.values())

    @property
    def start(self) -> float | None:
        firsts = [s.first for s in self.topics.values() if s.first is not None]
        return min(firsts) if firsts else None

    @property
    def end(self) -> float | None:
        lasts = [s.last for s in self.topics.values() if s.last is not None]
        return max(lasts) if lasts else None

    def to_dict(self) -> dict[str, Any]:
        start, end = self.start, self.end
        return {
            'path': str(self.path),
            'format': self.kind,
            'compression': self.compression,
            'messages': self.count,
            'start': start,
            'end': end,
            'duration': (end - start) if start is not None and end is not None else 0.0,
            'topics': {name: s.to_dict() for name, s in sorted(self.topics.items())},
            'types': self.checks,
            'damage': self.damage,
            'notes': self.notes,
            'anomalies': self.anomalies,
            'legacy': self.legacy,
            'valid': not self.anomalies and self.damage is None,
        }


def inspect(
    path: str | Path, types: MessageTypes, topic_map: TopicMap, progress: Callable[[int], None] | None = None
) -> Inspection:
    with open_reader(path) as reader:
        decoder = Decoder(types, reader.connections)
        analyser = TopicAnalyser(decoder.types)
        per_conn: dict[int, TopicStats] = {}
        topics: dict[str, TopicStats] = {}
        for cid, conn in reader.connections.items():
            st = topics.get(conn.topic)
            if st is None:
                st = topics[conn.topic] = TopicStats(conn.topic, conn.typename)
            per_conn[cid] = st
        for n, (t_ns, cid, data) in enumerate(reader.messages(), 1):
            st = per_conn.get(cid)
            if st is None:  # a connection first seen inside a chunk (unindexed file)
                conn = reader.connections[cid]
                st = per_conn[cid] = topics.setdefault(conn.topic, TopicStats(conn.topic, conn.typename))
                decoder = Decoder(types, reader.connections)
            t = t_ns * 1e-9
            st.add_time(t)
            if decoder.can_decode(cid):
                try:
                    msg = decoder.decode(cid, data)
                except MessageError as exc:
                    st.undecodable += 1
                    st.decode_error = st.decode_error or str(exc)
                else:
                    analyser.add(st, t, msg, cid, reader.connections[cid].latching)
            else:
                st.undecodable += 1
            if progress is not None and n % 1000 == 0:
                progress(1000)
        checks = {
            reader.connections[cid].topic: {
                'type': c.typename,
                'md5': c.md5_file,
                'md5_current': c.md5_current,
                'status': c.status,
                'detail': c.detail,
            }
            for cid, c in decoder.checks.items()
        }
        out = Inspection(Path(path), reader.kind, reader.compression, topics, checks, reader.damage, reader.notes)
        if reader.unsorted:
            out.notes.append(f'{reader.unsorted} messages came out of time order (overlapping chunks)')
    for st in topics.values():
        st.finish()
        if st.latched_replays:
            out.notes.append(
                f'{st.topic}: {st.latched_replays} latched messages delivered at subscription (stamped when first'
                ' published): not checked against their record time'
            )
    out.anomalies, out.legacy = anomalies(out, topic_map)
    return out


def anomalies(ins: Inspection, topic_map: TopicMap) -> tuple[list[str], dict[str, Any]]:
    """Human-readable findings, and what replay needs to know about a legacy (pre-AUV8) encoding."""
    found: list[str] = []
    legacy_reasons: list[str] = []
    if ins.damage:
        found.append(f'damaged: {ins.damage}')
    for topic, chk in sorted(ins.checks.items()):
        if chk['status'] in ('different', 'undecodable'):
            found.append(f'{topic}: {chk["detail"]}; passed through undecoded')
        elif chk['status'] == 'legacy':
            found.append(f'{topic}: {chk["detail"]}')
        elif chk['status'] == 'file-definition':
            found.append(f'{topic}: {chk["type"]} is not a type this project knows; decoded with the stored definition')
    names = {s.name for s in topic_map}
    unknown_topics = sorted(t for t in ins.topics if t not in names and t not in ROS_TOPICS)
    if unknown_topics:
        found.append('topics not in the topic map (not fed to the node unless remapped): ' + ', '.join(unknown_topics))
    for topic, st in sorted(ins.topics.items()):
        for label, issue in (
            ('non-finite values', st.non_finite),
            ('non-unit quaternions', st.non_unit_quat),
            ('header stamps going backwards', st.stamp_backwards),
            (f'header stamps more than 1 s from record time (max {st.max_stamp_offset:.3g} s)', st.stamp_far),
        ):
            if issue.count and not (label == 'non-unit quaternions' and st.euler_degrees.count == issue.count):
                found.append(
                    f'{topic}: {issue.count}/{st.count} messages with {label}, first at t={issue.first_t:.3f}'
                    f' ({issue.example})'
                )
        if st.euler_degrees.count:
            roll = st.mean_roll_deg or 0.0
            msg = (
                f'{topic}: pose.pose.orientation holds Euler angles in degrees (x=roll, y=pitch, z=yaw, w=0), not a'
                f' quaternion, in {st.euler_degrees.count}/{st.count} messages (AUV7 proc_navigation encoding;'
                f' e.g. {st.euler_degrees.example})'
            )
            if abs(roll) > 150.0:
                msg += f'; mean roll {roll:.1f}°: the measurement frame is rolled over (z up)'
            found.append(msg)
            legacy_reasons.append(msg)
        if st.odometry is not None and st.odometry.verdict() == 'world':
            msg = (
                f'{topic}: twist.twist.linear follows d(position)/dt in the world (NED) frame, not body-frame'
                ' velocities as /proc_nav/auv_states and the node expect'
            )
            found.append(msg)
            legacy_reasons.append(msg)
    present = set(ins.topics)
    sensors = [topic_map[k].name for k in SENSOR_KEYS if topic_map[k].name in present]
    odom = topic_map['odometry_in'].name
    if not sensors and odom in present:
        msg = f'no IMU/DVL/depth topics: the state is only recorded as odometry on {odom}'
        found.append(msg)
        legacy_reasons.append(msg)
    legacy: dict[str, Any] = {'detected': bool(legacy_reasons), 'reasons': legacy_reasons}
    if ins.topics.get(odom) is not None and ins.topics[odom].euler_degrees.count:
        legacy['adapter'] = 'auv7-odometry'
        legacy['roll_flipped'] = abs(ins.topics[odom].mean_roll_deg or 0.0) > 150.0
    if not any(topic_map[k].name in present for k in COMMAND_KEYS):
        ins.notes.append('no recorded thruster commands: replay cannot compare commands')
    return found, legacy
