"""The data of ``bag_tools identify``: the sensors and the applied thrust of recordings, cut into usable segments.

From each recording: the IMU (attitude, body rates), the DVL (body velocity, rotated by ``physics.dvl_rotation``),
the depth (lever arm removed, as the estimator does) and the thrust actually applied, from the first of
``/proc_control/thrust_command`` (exact N), ``/telemetry/thruster_newton`` (whole N) or
``/provider_thruster/thruster_pwm`` (µs through the inverse T-200 table at the given battery voltage,
``proc_control.actuation.T200``). Every sample passes the plausibility checks of ``proc_control.limits`` (a
rejected one is a hole). What cannot be used is cut out and said: a sensor gap, a kill (the thrusters have no
power whatever was commanded), thrust at a bound (saturated: the applied force is not known), the surface when
asked. A recording without the topics is refused (``IdentifyError``), naming what is missing and what to record.

Everything is then put on one uniform grid per segment (``rate``, default the DVL's 20 Hz): linear velocities,
rates and depth interpolated, the attitude interpolated (normalised, hemisphere kept), the thrust held
(zero-order, as the thrusters hold a command).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.decoding import Decoder
from bag_tools.reader import BagReadError, open_reader
from proc_control.actuation import T200
from proc_control.config import VehicleConfig
from proc_control.estimation.estimator import INVALID_DVL_M_S, dvl_rotation
from proc_control.limits import check_depth, check_dvl, check_imu
from proc_control.messages import MessageError, TopicMap, default_types, wxyz_from_ros
from proc_control.messages.convert import stamp_to_sec

SENSOR_KEYS = ('imu', 'dvl', 'depth')
THRUST_KEYS = ('thrust_command', 'thruster_newton', 'thruster_pwm')  # in order of preference
#: what a pool session for identification must record (topic keys; ``record_topics`` gives the names)
RECORD_KEYS = (*SENSOR_KEYS, *THRUST_KEYS, 'kill_switch', 'controller_info')
GAP_FACTOR = 5.0  # an interval above this many median intervals (and above GAP_MIN_S) is a gap
GAP_MIN_S = 0.2
SATURATION = 0.99  # |thrust| at this fraction of a bound counts as saturated
CUT_MARGIN_S = 0.5  # s cut on each side of a gap or a saturation (the filters' reach)
KILL_MARGIN_S = 1.0  # s after a kill's release (thrusters spinning up)


class IdentifyError(ValueError):
    """A recording (or a request) identify cannot use: one message saying what and what to do (exit 2)."""


def record_topics(topics: TopicMap) -> list[str]:
    """The topic names to ``rosbag record`` for an identification session."""
    return [topics.name(k) for k in RECORD_KEYS]


@dataclass(frozen=True)
class Dropped:
    """A time interval not used, and why."""

    source: str
    start: float
    end: float
    reason: str

    def to_dict(self) -> dict[str, Any]:
        return {'source': self.source, 'start': round(self.start, 3), 'end': round(self.end, 3), 'reason': self.reason}


@dataclass
class Recording:
    """Raw samples of one recording (times in s, bag clock or header stamps)."""

    source: str
    imu_t: np.ndarray
    q: np.ndarray  # (n, 4) body -> NED, scalar first
    w: np.ndarray  # (n, 3) rad/s
    dvl_t: np.ndarray
    v: np.ndarray  # (n, 3) m/s, body frame
    depth_t: np.ndarray
    depth: np.ndarray  # (n,) m, sensor reading
    thrust_t: np.ndarray
    thrust: np.ndarray  # (n, 8) N
    thrust_source: str
    kills: list[tuple[float, bool]] = field(default_factory=list)  # (t, killed)
    rejected: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Segment:
    """One usable stretch on the uniform grid: t (n,), nu (n, 6), q (n, 4), z (n,) body-origin depth, u (n, 8)."""

    source: str
    t: np.ndarray
    nu: np.ndarray
    q: np.ndarray
    z: np.ndarray
    u: np.ndarray
    u_step: np.ndarray  # (n, 8) N, thrust averaged over [t_k, t_k+1] (what a simulation step sees); last: held

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    def cut(self, t_split: float) -> tuple[Segment | None, Segment | None]:
        """(before, from) ``t_split``; None for an empty side."""
        k = int(np.searchsorted(self.t, t_split))
        parts = []
        for sl in (slice(0, k), slice(k, None)):
            parts.append(
                Segment(self.source, self.t[sl], self.nu[sl], self.q[sl], self.z[sl], self.u[sl], self.u_step[sl])
                if self.t[sl].size
                else None
            )
        return parts[0], parts[1]


def _stamp(msg: Any, t_rec: float) -> float:
    """The header stamp (measurement time) when the message has a non-zero one, else the record time."""
    h = getattr(msg, 'header', None)
    if h is not None:
        s = stamp_to_sec(h.stamp)
        if s > 0:
            return s
    return t_rec


def _missing_refusal(path: str, present: dict[str, str], topics: TopicMap) -> IdentifyError:
    names = {k: topics.name(k) for k in (*SENSOR_KEYS, *THRUST_KEYS)}
    missing = [f'{k} ({names[k]}, {topics[k].typename})' for k in SENSOR_KEYS if names[k] not in present]
    if not any(names[k] in present for k in THRUST_KEYS):
        missing.append('the applied thrust (one of ' + ', '.join(names[k] for k in THRUST_KEYS) + ')')
    held = ', '.join(f'{n} ({t})' for n, t in sorted(present.items())) or 'no topic'
    why = ''
    if any(t == 'nav_msgs/Odometry' for t in present.values()):
        why = ' Odometry alone gives the motion but not the force that caused it: nothing to identify from.'
    return IdentifyError(
        f'{path}: cannot identify: missing {"; ".join(missing)}. It holds only {held}.{why} Record next time: '
        f'rosbag record {" ".join(record_topics(topics))}'
    )


def read_recording(path: str | Path, cfg: VehicleConfig, voltage: float | None = None) -> Recording:
    """The samples of ``path`` needed for identification; IdentifyError when it cannot serve."""
    topics = TopicMap.default().remapped(cfg.topics) if cfg.topics else TopicMap.default()
    types = default_types()
    src = str(path)
    names = {k: topics.name(k) for k in (*SENSOR_KEYS, *THRUST_KEYS, 'kill_switch')}
    try:
        reader = open_reader(path)
    except BagReadError as exc:
        raise IdentifyError(str(exc)) from None
    with reader:
        present = {c.topic: c.typename for c in reader.connections.values()}
        thrust_key = next((k for k in THRUST_KEYS if names[k] in present), None)
        if any(names[k] not in present for k in SENSOR_KEYS) or thrust_key is None:
            raise _missing_refusal(src, present, topics)
        decoder = Decoder(types, reader.connections)
        for needed in (*SENSOR_KEYS, thrust_key):
            cids = [c for c, conn in reader.connections.items() if conn.topic == names[needed]]
            if not any(decoder.can_decode(c) for c in cids):
                detail = '; '.join(decoder.checks[c].detail for c in cids)
                raise IdentifyError(f'{src}: {names[needed]}: cannot decode ({detail})')
        topic_of = {cid: conn.topic for cid, conn in reader.connections.items()}
        key_of = {v: k for k, v in names.items()}
        imu: list[tuple[float, tuple[float, ...], tuple[float, float, float]]] = []
        dvl: list[tuple[float, tuple[float, float, float]]] = []
        depth: list[tuple[float, float]] = []
        thrust: list[tuple[float, list[float]]] = []
        kills: list[tuple[float, bool]] = []
        rejected = dict.fromkeys((*SENSOR_KEYS, thrust_key), 0)
        wanted = {names[k] for k in (*SENSOR_KEYS, thrust_key, 'kill_switch')}
        limits = cfg.limits
        for t_ns, cid, data in reader.messages(topics=wanted):
            key = key_of.get(topic_of.get(cid, ''))
            if key is None or not decoder.can_decode(cid):
                continue
            try:
                msg = decoder.decode(cid, data)
            except MessageError:
                if key in rejected:
                    rejected[key] += 1
                continue
            t = t_ns * 1e-9
            if key == 'imu':
                if check_imu(limits, msg):
                    rejected[key] += 1
                    continue
                av = msg.angular_velocity
                imu.append((_stamp(msg, t), wxyz_from_ros(msg.orientation), (av.x, av.y, av.z)))
            elif key == 'dvl':
                vel = (float(msg.xVelBtm), float(msg.yVelBtm), float(msg.zVelBtm))
                if check_dvl(limits, msg) or any(abs(c - INVALID_DVL_M_S) < 1e-6 for c in vel):
                    rejected[key] += 1
                    continue
                dvl.append((_stamp(msg, t), vel))
            elif key == 'depth':
                if check_depth(limits, msg):
                    rejected[key] += 1
                    continue
                depth.append((t, float(msg.data)))
            elif key == 'kill_switch':
                kills.append((t, not bool(msg.data)))  # SONIA: data true means NOT killed
            else:
                values = [float(x) for x in msg.data]
                if len(values) != cfg.n_thrusters or not all(math.isfinite(x) for x in values):
                    rejected[key] += 1
                    continue
                thrust.append((t, values))
        if reader.damage:
            rejected['damage'] = 1
    for key, rows in (('imu', imu), ('dvl', dvl), ('depth', depth), (thrust_key, thrust)):
        if len(rows) < 10:
            raise IdentifyError(f'{src}: {names[key]}: only {len(rows)} usable messages: nothing to identify from')
    q = np.array([r[1] for r in imu], dtype=float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    u = np.array([r[1] for r in thrust], dtype=float)
    if thrust_key == 'thruster_pwm':
        t200 = T200.from_power(cfg.power, voltage)
        u = t200.pwm_to_thrust(u)
    v = np.array([r[1] for r in dvl], dtype=float) @ dvl_rotation(cfg).T
    return Recording(
        source=src,
        imu_t=np.array([r[0] for r in imu]),
        q=q,
        w=np.array([r[2] for r in imu], dtype=float),
        dvl_t=np.array([r[0] for r in dvl]),
        v=v,
        depth_t=np.array([r[0] for r in depth]),
        depth=np.array([r[1] for r in depth]),
        thrust_t=np.array([r[0] for r in thrust]),
        thrust=u,
        thrust_source=names[thrust_key],
        kills=kills,
        rejected=rejected,
    )


def _gaps(t: np.ndarray) -> list[tuple[float, float]]:
    if t.size < 2:
        return []
    dt = np.diff(t)
    limit = max(GAP_FACTOR * float(np.median(dt)), GAP_MIN_S)
    return [(float(t[i]), float(t[i + 1])) for i in np.flatnonzero(dt > limit)]


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def usable_intervals(
    rec: Recording, cfg: VehicleConfig, min_duration: float, min_depth: float | None = None
) -> tuple[list[tuple[float, float]], list[Dropped]]:
    """(intervals to use, what was dropped and why)."""
    start = max(rec.imu_t[0], rec.dvl_t[0], rec.depth_t[0], rec.thrust_t[0])
    end = min(rec.imu_t[-1], rec.dvl_t[-1], rec.depth_t[-1], rec.thrust_t[-1])
    cuts: list[tuple[float, float, str]] = []
    for name, times in (('IMU', rec.imu_t), ('DVL', rec.dvl_t), ('depth', rec.depth_t), ('thrust', rec.thrust_t)):
        for a, b in _gaps(times):
            cuts.append((a - CUT_MARGIN_S, b + CUT_MARGIN_S, f'{name} gap of {b - a:.2f} s'))
    killed_since: float | None = None
    for t, killed in rec.kills:
        if killed and killed_since is None:
            killed_since = t
        elif not killed and killed_since is not None:
            cuts.append((killed_since - CUT_MARGIN_S, t + KILL_MARGIN_S, 'killed (thrusters without power)'))
            killed_since = None
    if killed_since is not None:
        cuts.append((killed_since - CUT_MARGIN_S, math.inf, 'killed (thrusters without power) to the end'))
    hi, lo = SATURATION * cfg.mpc.tmax, SATURATION * cfg.mpc.tmin
    sat = np.any((rec.thrust >= hi) | (rec.thrust <= lo), axis=1)
    for i in np.flatnonzero(sat):
        t = float(rec.thrust_t[i])
        nxt = float(rec.thrust_t[i + 1]) if i + 1 < rec.thrust_t.size else t
        cuts.append((t - CUT_MARGIN_S, nxt + CUT_MARGIN_S, f'thrust saturated (a thruster at [{lo:g}, {hi:g}] N)'))
    if min_depth is not None:
        shallow = rec.depth < min_depth
        edges = np.flatnonzero(np.diff(np.concatenate([[0], shallow.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            t0, t1 = float(rec.depth_t[a]), float(rec.depth_t[min(b, rec.depth_t.size - 1)])
            cuts.append((t0 - CUT_MARGIN_S, t1 + CUT_MARGIN_S, f'shallower than {min_depth:g} m (surface)'))
    dropped = [Dropped(rec.source, max(a, start), min(b, end), why) for a, b, why in cuts if b > start and a < end]
    blocked = _merge([(d.start, d.end) for d in dropped])
    keep: list[tuple[float, float]] = []
    cursor = start
    for a, b in [*blocked, (end, end)]:
        if a > cursor:
            keep.append((cursor, a))
        cursor = max(cursor, b)
    out = []
    for a, b in keep:
        if b - a >= min_duration:
            out.append((a, b))
        else:
            dropped.append(Dropped(rec.source, a, b, f'usable stretch shorter than {min_duration:g} s'))
    # identical reasons side by side (one saturation episode over many commands) are reported once
    merged: list[Dropped] = []
    for d in sorted(dropped, key=lambda d: (d.reason, d.start)):
        if merged and merged[-1].reason == d.reason and d.start <= merged[-1].end:
            merged[-1] = Dropped(d.source, merged[-1].start, max(merged[-1].end, d.end), d.reason)
        else:
            merged.append(d)
    return out, sorted(merged, key=lambda d: d.start)


def down_in_body(q: np.ndarray) -> np.ndarray:
    """k = R(q)ᵀ·[0 0 1]ᵀ per row of q (n, 4): the third row of R(q), the down direction in the body (seed §4.11)."""
    w, x, y, z = q.T
    return np.column_stack([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])


def _interp_quat(t_out: np.ndarray, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    q = q.copy()
    flip = np.concatenate([[False], np.einsum('ij,ij->i', q[1:], q[:-1]) < 0])
    sign = np.where(np.logical_xor.accumulate(flip), -1.0, 1.0)  # hemisphere continuity
    q *= sign[:, None]
    out = np.column_stack([np.interp(t_out, t, q[:, i]) for i in range(4)])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def resample(rec: Recording, cfg: VehicleConfig, a: float, b: float, rate: float, thrust_delay: float = 0.0) -> Segment:
    """The interval [a, b] of ``rec`` on a uniform grid at ``rate`` Hz; the thrust as applied ``thrust_delay`` s
    after its recorded time (the thrusters' response; negative: applied before it was recorded)."""
    t = a + np.arange(math.floor((b - a) * rate) + 1) / rate
    q = _interp_quat(t, rec.imu_t, rec.q)
    w = np.column_stack([np.interp(t, rec.imu_t, rec.w[:, i]) for i in range(3)])
    v = np.column_stack([np.interp(t, rec.dvl_t, rec.v[:, i]) for i in range(3)])
    d = np.interp(t, rec.depth_t, rec.depth)
    # lever arm of the depth sensor removed, as the estimator does: z = d - (R(q)·depth_pose)_z
    lever = down_in_body(q) @ np.asarray(cfg.physics.depth_pose, dtype=float)
    t_cmd = rec.thrust_t + thrust_delay
    h = 1.0 / rate
    return Segment(
        rec.source, t, np.column_stack([v, w]), q, d - lever, held_average(t_cmd, rec.thrust, t),
        held_average(t_cmd, rec.thrust, t + 0.5 * h),
    )  # fmt: skip


def held_average(t_cmd: np.ndarray, u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The mean over [t − h/2, t + h/2] (h the grid step of t) of the commands held from their times (zero-order hold),
    exactly, from the piecewise-linear integral: sampling the held value at the grid instead mixes in a delay of
    up to one grid step wherever the grid and the commands meet (it biased the added mass)."""
    h = float(t[1] - t[0]) if t.size > 1 else 1.0
    dt = np.diff(t_cmd)
    integral = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(u[:-1] * dt[:, None], axis=0)])

    def F(x: np.ndarray) -> np.ndarray:  # ∫ u from t_cmd[0] to x (the last command held beyond the end)
        k = np.clip(np.searchsorted(t_cmd, x, side='right') - 1, 0, t_cmd.size - 1)
        return integral[k] + u[k] * np.maximum(x - t_cmd[k], 0.0)[:, None]

    lo, hi = np.maximum(t - 0.5 * h, t_cmd[0]), t + 0.5 * h
    return (F(hi) - F(lo)) / np.maximum(hi - lo, 1e-12)[:, None]


def read_usable(
    paths: Sequence[str | Path],
    cfg: VehicleConfig,
    *,
    min_duration: float = 3.0,
    voltage: float | None = None,
    min_depth: float | None = None,
) -> tuple[list[tuple[Recording, list[tuple[float, float]]]], list[Dropped]]:
    """Each recording with its usable intervals, and what was dropped; IdentifyError when nothing is usable."""
    out = []
    dropped: list[Dropped] = []
    for path in paths:
        rec = read_recording(path, cfg, voltage)
        keep, drop = usable_intervals(rec, cfg, min_duration, min_depth)
        dropped += drop
        out.append((rec, keep))
    if not any(keep for _, keep in out):
        why = '; '.join(f'{d.start:.1f}-{d.end:.1f} s {d.reason}' for d in dropped[:5]) or 'nothing recorded'
        raise IdentifyError(f'no usable segment of {min_duration:g} s or more in {", ".join(map(str, paths))} ({why})')
    return out, dropped


def segments_of(
    usable: Sequence[tuple[Recording, list[tuple[float, float]]]],
    cfg: VehicleConfig,
    rate: float = 20.0,
    thrust_delay: float = 0.0,
) -> list[Segment]:
    """The usable intervals on the grid, with the thrust applied ``thrust_delay`` s after its recorded time."""
    return [resample(rec, cfg, a, b, rate, thrust_delay) for rec, keep in usable for a, b in keep]
