"""Streaming statistics and validity checks per topic (what ``bag_tools info`` reports).

Per topic: count, first/last record time, rate, the largest gaps (intervals above ``GAP_FACTOR`` × the median
interval), and validity: non-finite values, non-unit quaternions (|q| off by more than ``QUAT_TOL``), header stamps
going backwards, header stamps far (> ``STAMP_TOL`` s) from record times. Two encodings of old SONIA recordings
are recognised from the numbers themselves:
- a geometry_msgs/Quaternion holding ZYX Euler angles in degrees (x = roll, y = pitch, z = yaw, w = 0), as AUV7's
  proc_navigation published, with the mean roll (about ±180° means the measurement frame is rolled over);
- nav_msgs/Odometry whose twist.linear is d(position)/dt in the world frame rather than body velocities.
Memory is bounded: fixed-size samples and heaps, whatever the length of the file.
"""

from __future__ import annotations

import heapq
import math
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from proc_control.messages import MessageTypes, quat_from_ros, store_name
from proc_control.model.kinematics import rotation_from_euler
from proc_control.model.quaternion import rotation_matrix

GAP_FACTOR = 5.0
QUAT_TOL = 1e-2
STAMP_TOL = 1.0
EULER_MIN = 1.5  # a |component| above this cannot be a unit quaternion's: read as degrees
_SAMPLE = 2000
_TOP_GAPS = 5
_QUAT = 'geometry_msgs/msg/Quaternion'
_HEADER = 'std_msgs/msg/Header'
_ODOMETRY = 'nav_msgs/msg/Odometry'
_FLOATS = ('float32', 'float64')


@dataclass
class FieldIssue:
    """A kind of bad field value on one topic: how many, when first seen and one example."""

    count: int = 0
    first_t: float | None = None
    example: str = ''

    def add(self, t: float, example: str) -> None:
        if self.count == 0:
            self.first_t, self.example = t, example
        self.count += 1


@dataclass
class OdometryFrames:
    """Accumulated residuals of twist.linear against d(position)/dt under the two frame hypotheses."""

    n: int = 0
    world: float = 0.0
    body: float = 0.0
    speed: float = 0.0
    prev: tuple[float, np.ndarray] | None = None

    def add(self, t: float, position: np.ndarray, linear: np.ndarray, rotation: np.ndarray | None) -> None:
        if self.prev is not None and rotation is not None:
            dt = t - self.prev[0]
            if dt > 1e-4:
                rate = (position - self.prev[1]) / dt
                # horizontal only: the z channel of old recordings is unreliable (reported separately)
                self.world += float(np.sum((rate[:2] - linear[:2]) ** 2))
                self.body += float(np.sum((rate[:2] - (rotation @ linear)[:2]) ** 2))
                self.speed += float(np.sum(rate[:2] ** 2))
                self.n += 1
        self.prev = (t, position)

    def verdict(self) -> str | None:
        """'world' or 'body' when the data decide it clearly, else None."""
        if self.n < 10 or self.speed / self.n < 1e-8:
            return None
        if self.world < 0.25 * self.body:
            return 'world'
        if self.body < 0.25 * self.world:
            return 'body'
        return None


@dataclass
class TopicStats:
    """Per-topic statistics of a bag: counts, time span, rate, gaps, decode failures and bad values."""

    topic: str
    typename: str
    count: int = 0
    first: float | None = None
    last: float | None = None
    decoded: int = 0
    undecodable: int = 0
    decode_error: str = ''
    _intervals: list[float] = field(default_factory=list)
    _gap_threshold: float | None = None
    gaps: list[tuple[float, float]] = field(default_factory=list)  # min-heap of (length, start)
    gap_count: int = 0
    non_finite: FieldIssue = field(default_factory=FieldIssue)
    non_unit_quat: FieldIssue = field(default_factory=FieldIssue)
    euler_degrees: FieldIssue = field(default_factory=FieldIssue)
    roll_sin: float = 0.0
    roll_cos: float = 0.0
    stamp_backwards: FieldIssue = field(default_factory=FieldIssue)
    stamp_far: FieldIssue = field(default_factory=FieldIssue)
    stamp_zero: int = 0
    max_stamp_offset: float = 0.0
    _last_stamp: dict[int | None, float] = field(default_factory=dict)  # per connection (publisher)
    latched_replays: int = 0  # first messages of latched connections: stamped when published, not when recorded
    odometry: OdometryFrames | None = None
    frame_ids: set[str] = field(default_factory=set)

    # -- timing -------------------------------------------------------------------------------------------
    def add_time(self, t: float) -> None:
        if self.last is not None:
            dt = t - self.last
            if self._gap_threshold is None:
                self._intervals.append(dt)
                if len(self._intervals) >= _SAMPLE:
                    self._decide_threshold()
            else:
                self._gap(dt, self.last)
        else:
            self.first = t
        self.last = t
        self.count += 1

    def _decide_threshold(self) -> None:
        med = statistics.median(self._intervals) if self._intervals else 0.0
        mean = statistics.fmean(self._intervals) if self._intervals else 0.0
        # a recorder writes in bursts (rosbag: many records microseconds apart), so the median alone is too small
        self._gap_threshold = max(GAP_FACTOR * max(med, mean), 1e-3)
        start = self.first if self.first is not None else 0.0
        for dt in self._intervals:
            self._gap(dt, start)
            start += dt
        self.median_interval = med
        self._intervals = []

    def _gap(self, dt: float, start: float) -> None:
        assert self._gap_threshold is not None
        if dt > self._gap_threshold:
            self.gap_count += 1
            item = (dt, start)
            if len(self.gaps) < _TOP_GAPS:
                heapq.heappush(self.gaps, item)
            else:
                heapq.heappushpop(self.gaps, item)

    def finish(self) -> None:
        if self._gap_threshold is None:
            self._decide_threshold()

    @property
    def duration(self) -> float:
        return 0.0 if self.first is None or self.last is None else self.last - self.first

    @property
    def rate(self) -> float | None:
        return (self.count - 1) / self.duration if self.count > 1 and self.duration > 0 else None

    @property
    def mean_roll_deg(self) -> float | None:
        if not self.euler_degrees.count:
            return None
        return math.degrees(math.atan2(self.roll_sin, self.roll_cos))

    def to_dict(self) -> dict[str, Any]:
        self.finish()
        issues = {
            'non_finite': _issue_json(self.non_finite),
            'non_unit_quaternion': _issue_json(self.non_unit_quat),
            'euler_degrees_in_quaternion': _issue_json(self.euler_degrees),
            'stamp_backwards': _issue_json(self.stamp_backwards),
            'stamp_far_from_record_time': _issue_json(self.stamp_far),
        }
        out: dict[str, Any] = {
            'type': self.typename,
            'count': self.count,
            'first': self.first,
            'last': self.last,
            'duration': self.duration,
            'rate_hz': self.rate,
            'median_interval': getattr(self, 'median_interval', None),
            'gaps': {
                'count': self.gap_count,
                'threshold': self._gap_threshold,
                'largest': [{'start': s, 'length': d} for d, s in sorted(self.gaps, reverse=True)],
            },
            'decoded': self.decoded,
            'undecodable': self.undecodable,
            'validity': issues,
            'stamp_zero': self.stamp_zero,
            'latched_replays': self.latched_replays,
            'max_stamp_offset': self.max_stamp_offset,
            'frame_ids': sorted(self.frame_ids),
            'valid': not any(v['count'] for v in issues.values()) and not self.undecodable,
        }
        if self.decode_error:
            out['decode_error'] = self.decode_error
        if self.euler_degrees.count:
            out['mean_roll_deg'] = self.mean_roll_deg
        if self.odometry is not None:
            out['odometry_linear_frame'] = self.odometry.verdict()
        return out


def _issue_json(issue: FieldIssue) -> dict[str, Any]:
    return {'count': issue.count, 'first_t': issue.first_t, 'example': issue.example}


# -- message walking ------------------------------------------------------------------------------------------
Plan = list[tuple[str, str, Any]]  # (field name, kind, detail)


class Walker:
    """Visits every float and quaternion of a message; plans are built once per type from the typestore."""

    def __init__(self, types: MessageTypes) -> None:
        self.types = types
        self._plans: dict[str, Plan] = {}

    def plan(self, name: str) -> Plan:
        plan = self._plans.get(name)
        if plan is None:
            plan = self._plans[name] = []
            for fname, (nodetype, detail) in self.types.store.fielddefs[name][1]:
                kind = int(nodetype)
                if kind == 1:
                    if detail[0] in _FLOATS:
                        plan.append((fname, 'f', None))
                elif kind == 2:
                    plan.append((fname, 'q' if detail == _QUAT else 'm', detail))
                else:
                    inner_kind, inner = int(detail[0][0]), detail[0][1]
                    if inner_kind == 1 and inner[0] in _FLOATS:
                        plan.append((fname, 'fa', None))
                    elif inner_kind == 2:
                        plan.append((fname, 'ma', inner))
        return plan

    def walk(self, msg: Any, name: str, prefix: str, on_bad: Callable[[str, str], None]) -> None:
        """``on_bad(kind, where)`` for each non-finite float ('nan') or non-unit quaternion ('quat:<detail>')."""
        for fname, kind, detail in self.plan(name):
            value = getattr(msg, fname)
            if kind == 'f':
                if not math.isfinite(value):
                    on_bad('nan', f'{prefix}{fname}={value}')
            elif kind == 'fa':
                if len(value) and not np.isfinite(value).all():
                    on_bad('nan', f'{prefix}{fname}[]')
            elif kind == 'q':
                x, y, z, w = value.x, value.y, value.z, value.w
                if not all(math.isfinite(v) for v in (x, y, z, w)):
                    on_bad('nan', f'{prefix}{fname}')
                    continue
                norm = math.sqrt(x * x + y * y + z * z + w * w)
                if abs(norm - 1.0) > QUAT_TOL:
                    on_bad('quat', f'{prefix}{fname}=(x={x:.4g}, y={y:.4g}, z={z:.4g}, w={w:.4g}) |q|={norm:.4g}')
            elif kind == 'm':
                self.walk(value, detail, f'{prefix}{fname}.', on_bad)
            else:
                for i, item in enumerate(value):
                    self.walk(item, detail, f'{prefix}{fname}[{i}].', on_bad)


def looks_like_euler_degrees(q: Any) -> bool:
    """w == 0 and a component beyond what a unit quaternion can hold: (roll, pitch, yaw) in degrees."""
    return q.w == 0.0 and max(abs(q.x), abs(q.y), abs(q.z)) > EULER_MIN and max(abs(q.x), abs(q.y), abs(q.z)) <= 360.0


def odometry_rotation(orientation: Any, roll_flipped: bool = False) -> np.ndarray | None:
    """Body-to-world rotation of an Odometry orientation (a unit quaternion, or Euler degrees), None if neither."""
    if looks_like_euler_degrees(orientation):
        roll = math.radians(orientation.x) + (math.pi if roll_flipped else 0.0)
        return rotation_from_euler(roll, math.radians(orientation.y), math.radians(orientation.z))
    q = quat_from_ros(orientation)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or abs(n - 1.0) > QUAT_TOL:
        return None
    return rotation_matrix(q / n)


class TopicAnalyser:
    """Feeds one decoded message into a TopicStats."""

    def __init__(self, types: MessageTypes) -> None:
        self.walker = Walker(types)

    def add(self, stats: TopicStats, t: float, msg: Any, conn: int | None = None, latched: bool = False) -> None:
        """``conn``: the connection (one per publisher) the message came on; ``latched``: its connection is latched,
        so its first message is the publisher's last one, replayed at subscription time with its old stamp."""
        name = store_name(stats.typename)
        stats.decoded += 1

        def on_bad(kind: str, where: str) -> None:
            (stats.non_finite if kind == 'nan' else stats.non_unit_quat).add(t, where)

        self.walker.walk(msg, name, '', on_bad)
        header = getattr(msg, 'header', None)
        if header is not None and getattr(header, '__msgtype__', '') == _HEADER:
            stamp = header.stamp.sec + header.stamp.nanosec * 1e-9
            stats.frame_ids.add(header.frame_id)
            last = stats._last_stamp.get(conn)
            if stamp == 0.0:
                stats.stamp_zero += 1
            elif latched and last is None:
                stats.latched_replays += 1
                stats._last_stamp[conn] = stamp
            else:
                offset = abs(stamp - t)
                stats.max_stamp_offset = max(stats.max_stamp_offset, offset)
                if offset > STAMP_TOL:
                    stats.stamp_far.add(t, f'stamp {stamp:.6f} vs record time {t:.6f}')
                if last is not None and stamp < last:
                    stats.stamp_backwards.add(t, f'stamp {stamp:.6f} after {last:.6f}')
                stats._last_stamp[conn] = stamp
        if name == _ODOMETRY:
            self._odometry(stats, t, msg)

    def _odometry(self, stats: TopicStats, t: float, msg: Any) -> None:
        o = msg.pose.pose.orientation
        if looks_like_euler_degrees(o):
            stats.euler_degrees.add(t, f'pose.pose.orientation=(x={o.x:.4g}, y={o.y:.4g}, z={o.z:.4g}, w={o.w:.4g})')
            stats.roll_sin += math.sin(math.radians(o.x))
            stats.roll_cos += math.cos(math.radians(o.x))
        if stats.odometry is None:
            stats.odometry = OdometryFrames()
        p, v = msg.pose.pose.position, msg.twist.twist.linear
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        flipped = stats.mean_roll_deg is not None and abs(stats.mean_roll_deg) > 150.0
        stats.odometry.add(
            stamp or t,  # the stamp: record times come in bursts
            np.array([p.x, p.y, p.z]),
            np.array([v.x, v.y, v.z]),
            odometry_rotation(o, roll_flipped=flipped),
        )
