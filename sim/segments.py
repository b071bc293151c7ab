"""Scripted segments of a scenario: a timed sequence of modes, open-loop twists and hold waypoints.

A scenario with ``segments:`` (instead of one ``mode`` and its ``waypoints``) is a test plan: each segment runs one
mode for its duration, starting at ``events.set_mode`` for the first and back to back after it. A segment gives

- ``mode``: a mode number of the vehicle's table (0 idle = zero thrust, 11 single waypoint, 20/21 open loop, ...);
- ``waypoint`` (optional): an AddPose mapping sent ``WAYPOINT_DELAY`` s after the mode (a hold or a move for the MPC);
- ``twist`` (optional, open-loop and SpaceNav modes): what /spacenav/twist carries (SONIA's normalised joystick,
  each value in [-1, 1]; in modes 20/21 the node applies twist × manual.max_force / max_torque, see
  proc_control.node). Either 6 constant values, or one axis excited by a signal:
  ``{axis: surge, levels: [0.3, -0.3], hold: 4}`` (each level held ``hold`` s, then zero) or
  ``{axis: yaw, prbs: {amplitude: 0.3, bit: 1.0, order: 5}}`` (a maximal-length binary sequence of 2^order − 1 bits
  of ±amplitude, Ljung, System Identification, 2nd ed., §13.3);
- ``trim`` (optional): 6 values added to every twist of the segment, or ``buoyancy``: the heave value that
  cancels the controller's vehicle file's net buoyancy (B − W)/manual.max_force, so an open-loop excitation of a
  positively buoyant vehicle does not surface at once.

``sim.runner.schedule_events`` sends the modes and waypoints at their times and the twists as the scenario-level
scripted twist is sent (sim.runner.schedule_twist, at rates.twist), in all three worlds (``sim run``,
``proc_control run --sim``, ``sim hil``); ``sim plan`` prints them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: twist axes in geometry_msgs/Twist order (linear x, y, z, angular x, y, z): SNAME's surge ... yaw
AXES = ('surge', 'sway', 'heave', 'roll', 'pitch', 'yaw')
WAYPOINT_DELAY = 0.2  # s after the set_mode of a segment: the node clears its trajectory on a mode change
BUOYANCY_TRIM = 'buoyancy'


class SegmentError(ValueError):
    """A ``segments`` entry is malformed (the message names the segment and the key)."""


@dataclass(frozen=True)
class Signal:
    """One axis's piecewise-constant excitation: ``levels[i]`` from ``i * hold`` s after the segment start."""

    axis: int  # 0..5, index in AXES
    levels: tuple[float, ...]
    hold: float  # s per level
    kind: str  # 'levels' or 'prbs' (how the file gave it; the levels are what runs)

    @property
    def duration(self) -> float:
        return len(self.levels) * self.hold


@dataclass(frozen=True)
class Segment:
    """One segment of a scripted scenario; ``start`` (s) is its time in the run."""

    name: str
    start: float
    duration: float
    mode: int
    waypoint: Any = None  # proc_control.trajectory.Waypoint or None
    twist: tuple[float, ...] | None = None  # constant twist (6), or None
    signal: Signal | None = None
    trim: tuple[float, ...] | str | None = None  # 6 values, BUOYANCY_TRIM or None
    note: str = ''

    @property
    def end(self) -> float:
        return self.start + self.duration

    def trim_values(self, net_buoyancy_twist: float) -> np.ndarray:
        """The segment's trim (6); ``net_buoyancy_twist`` = (B − W)/manual.max_force of the controller's file."""
        if self.trim is None:
            return np.zeros(6)
        if self.trim == BUOYANCY_TRIM:
            return np.array([0.0, 0.0, net_buoyancy_twist, 0.0, 0.0, 0.0])
        return np.array(self.trim, dtype=float)

    def twists(self, net_buoyancy_twist: float) -> list[tuple[float, np.ndarray]]:
        """(time in the run, twist 6) at each change of the segment's twist (trim included); [] without a twist."""
        if self.twist is None and self.signal is None and self.trim is None:
            return []
        trim = self.trim_values(net_buoyancy_twist)
        if self.signal is None:
            base = np.array(self.twist if self.twist is not None else [0.0] * 6, dtype=float)
            return [(self.start, base + trim)]
        out: list[tuple[float, np.ndarray]] = []
        s = self.signal
        for i, level in enumerate(s.levels):
            tw = trim.copy()
            tw[s.axis] += level
            if not out or not np.array_equal(out[-1][1], tw):
                out.append((self.start + i * s.hold, tw))
        if s.duration < self.duration - 1e-9 and not np.array_equal(out[-1][1], trim):
            out.append((self.start + s.duration, trim.copy()))
        return out


# Galois LFSR toggle masks of primitive polynomials (maximal length), by register length
_LFSR_MASKS = {3: 0x6, 4: 0xC, 5: 0x14, 6: 0x30, 7: 0x60, 8: 0xB8, 9: 0x110, 10: 0x240}


def prbs_levels(order: int, amplitude: float) -> tuple[float, ...]:
    """±amplitude of a maximal-length sequence (Galois LFSR of ``order`` bits, 2^order − 1 levels, all ones first)."""
    mask = _LFSR_MASKS[order]
    state = (1 << order) - 1
    out = []
    for _ in range((1 << order) - 1):
        bit = state & 1
        out.append(amplitude if bit else -amplitude)
        state >>= 1
        if bit:
            state ^= mask
    return tuple(out)


def _fail(i: int, name: str, key: str, problem: str) -> SegmentError:
    return SegmentError(f'segments[{i}] ({name}): {key}: {problem}')


def _num(value: Any, fail: Any, key: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(key, f'expected a finite number, got {value!r}')
    if positive and value <= 0:
        raise fail(key, f'must be > 0, got {value!r}')
    return float(value)


def _six(value: Any, fail: Any, key: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != 6:
        raise fail(key, f'expected 6 numbers (surge, sway, heave, roll, pitch, yaw), got {value!r}')
    return tuple(_num(v, fail, key) for v in value)


def _signal(value: Mapping[str, Any], fail: Any) -> Signal:
    extra = sorted(set(value) - {'axis', 'levels', 'hold', 'prbs'})
    if extra:
        raise fail(f'twist.{extra[0]}', 'unknown key (known: axis, levels, hold, prbs)')
    axis = value.get('axis')
    if axis not in AXES:
        raise fail('twist.axis', f'expected one of {", ".join(AXES)}, got {axis!r}')
    if ('levels' in value) == ('prbs' in value):
        raise fail('twist', 'give either levels (with hold) or prbs')
    if 'levels' in value:
        levels = value['levels']
        if not isinstance(levels, list) or not levels:
            raise fail('twist.levels', f'expected a non-empty list of numbers, got {levels!r}')
        return Signal(AXES.index(axis), tuple(_num(v, fail, 'twist.levels') for v in levels),
                      _num(value.get('hold'), fail, 'twist.hold', positive=True), 'levels')  # fmt: skip
    p = value['prbs']
    if not isinstance(p, Mapping) or sorted(set(p) - {'amplitude', 'bit', 'order'}):
        raise fail('twist.prbs', f'expected {{amplitude, bit, order}}, got {p!r}')
    order = p.get('order', 5)
    if order not in range(3, 11):
        raise fail('twist.prbs.order', f'expected an integer 3..10, got {order!r}')
    amplitude = _num(p.get('amplitude'), fail, 'twist.prbs.amplitude', positive=True)
    return Signal(AXES.index(axis), prbs_levels(int(order), amplitude),
                  _num(p.get('bit'), fail, 'twist.prbs.bit', positive=True), 'prbs')  # fmt: skip


def parse_segments(value: Any, t0: float, parse_waypoint: Any) -> tuple[Segment, ...]:
    """The ``segments`` list -> Segments back to back from ``t0`` (s). ``parse_waypoint(mapping, where)`` -> Waypoint
    (the scenario's own waypoint check). Raises SegmentError naming the segment and the key."""
    if not isinstance(value, list) or not value:
        raise SegmentError('segments: expected a non-empty list of {name, duration, mode, ...}')
    out = []
    t = t0
    known = {'name', 'duration', 'mode', 'waypoint', 'twist', 'trim', 'note'}
    for i, item in enumerate(value):
        if not isinstance(item, Mapping):
            raise SegmentError(f'segments[{i}]: expected a mapping, got {item!r}')
        name = item.get('name', f'segment {i}')
        if not isinstance(name, str) or not name:
            raise SegmentError(f'segments[{i}]: name: expected a non-empty string, got {name!r}')

        def fail(key: str, problem: str, _i: int = i, _n: str = name) -> SegmentError:
            return _fail(_i, _n, key, problem)

        extra = sorted(str(k) for k in item if k not in known)
        if extra:
            raise fail(extra[0], f'unknown key (known: {", ".join(sorted(known))})')
        mode = item.get('mode')
        if isinstance(mode, bool) or not isinstance(mode, int) or not 0 <= mode <= 255:
            raise fail('mode', f'expected a mode number 0..255, got {mode!r}')
        twist = signal = None
        raw = item.get('twist')
        if isinstance(raw, Mapping):
            signal = _signal(raw, fail)
        elif raw is not None:
            twist = _six(raw, fail, 'twist')
        trim = item.get('trim')
        if trim is not None and trim != BUOYANCY_TRIM:
            trim = _six(trim, fail, 'trim')
        duration = item.get('duration', signal.duration if signal is not None else None)
        duration = _num(duration, fail, 'duration', positive=True)
        if signal is not None and signal.duration > duration + 1e-9:
            raise fail('duration', f'{duration:g} s is shorter than its twist signal ({signal.duration:g} s)')
        waypoint = None
        if item.get('waypoint') is not None:
            if duration <= WAYPOINT_DELAY:
                raise fail('duration', f'must exceed {WAYPOINT_DELAY:g} s to send its waypoint')
            waypoint = parse_waypoint(item['waypoint'], f'segments[{i}].waypoint')
        note = item.get('note', '')
        if not isinstance(note, str):
            raise fail('note', 'expected a string')
        out.append(Segment(name, t, duration, mode, waypoint, twist, signal, trim, note.strip()))
        t += duration
    return tuple(out)


def check_twist_range(segments: tuple[Segment, ...], net_buoyancy_twist: float) -> str | None:
    """A problem when a twist (trim included) leaves [-1, 1] (the node would clip it: the plan would lie)."""
    for seg in segments:
        for t, tw in seg.twists(net_buoyancy_twist):
            if np.any(np.abs(tw) > 1.0 + 1e-12):
                return f'segment {seg.name!r}: twist {np.round(tw, 3).tolist()} at t={t:g} s leaves [-1, 1]'
    return None


def segment_report(segments: tuple[Segment, ...], safety: Any, t: np.ndarray, x: np.ndarray) -> dict[str, Any]:
    """Per segment, the true extremes of a run (depth, speed, angular rate, tilt) and the safety limits they break.

    ``t`` (s) and ``x`` (N, 13: x y z qw qx qy qz u v w p q r) are the true state; ``safety`` a sim.scenario.Safety.
    Depth below ``min_depth`` counts only in the open-loop segments (the others start or end at the surface)."""
    from proc_control.model.quaternion import euler_from_quat_batch

    rows = []
    breaches: list[str] = []
    for seg in segments:
        sel = (t >= seg.start) & (t < seg.end)
        if not np.any(sel):
            continue
        xs = x[sel]
        euler = np.degrees(euler_from_quat_batch(xs[:, 3:7]))
        row: dict[str, Any] = {
            'name': seg.name,
            'start_s': round(seg.start, 3),
            'mode': seg.mode,
            'depth_m': [round(float(xs[:, 2].min()), 3), round(float(xs[:, 2].max()), 3)],
            'max_speed_m_s': round(float(np.linalg.norm(xs[:, 7:10], axis=1).max()), 3),
            'max_rate_rad_s': round(float(np.linalg.norm(xs[:, 10:13], axis=1).max()), 3),
            'max_tilt_deg': round(float(np.abs(euler[:, :2]).max()), 2),
        }
        rows.append(row)
        open_loop = seg.twist is not None or seg.signal is not None
        lo, hi = row['depth_m']
        checks = [
            (hi > safety.max_depth, f'depth {hi} m > {safety.max_depth:g}'),
            (open_loop and lo < safety.min_depth, f'depth {lo} m < {safety.min_depth:g} in open loop'),
            (row['max_speed_m_s'] > safety.max_speed, f'speed {row["max_speed_m_s"]} m/s > {safety.max_speed:g}'),
            (row['max_rate_rad_s'] > safety.max_rate, f'rate {row["max_rate_rad_s"]} rad/s > {safety.max_rate:g}'),
            (row['max_tilt_deg'] > safety.max_tilt_deg, f'tilt {row["max_tilt_deg"]}° > {safety.max_tilt_deg:g}'),
        ]
        breaches += [f'{seg.name} (t={seg.start:g} s): {what}' for broken, what in checks if broken]
    return {'segments': rows, 'safety_breaches': breaches}
