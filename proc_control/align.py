"""The alignment mode (behaviour ``align``, seed §9.2; docs/alignment.md): face a pinger or a vision target and,
when asked, approach it at a set depth.

Inputs (topic map): ``ping`` (sonia_common/PingAngles from proc_hydrophone: heading and elevation in radians in
the body frame: heading = atan2(y_b, x_b) of the direction to the pinger, positive to starboard; elevation = its
angle below the body's x–y plane, positive down), ``vision_target`` (sonia_common/FilterchainTargetAngle from
proc_image_processing: the target's centre and width in pixels of the front camera, turned into a bearing by the
pinhole model of ``align.camera_*``, and into a range when ``align.target_width`` is known), ``align_approach``
(std_msgs/Float32: approach at this depth; negative: face only).

Each bearing is turned into the world frame (NED) with the attitude estimated when it arrived, so that it stays
valid while the vehicle turns: the mode holds its last good bearing between pings (every ~2 s). Outliers: a
bearing is good only if another of the last ``align.window`` of its source lies within ``align.outlier_gate`` (the
angle between the two directions in 3-D: above the pinger the yaw of the direction turns fast, its direction not);
the good bearing is then the direction of the mean of those that agree (with the newest elevation and range).
The reference (MPC rows) turns towards the bearing at ``align.turn_rate`` and, when approaching and within
``align.heading_tolerance``, moves along it at ``align.approach_speed`` (reached and left at
``align.acceleration``), the depth going to the approach depth at the same speed. The approach ends (the vehicle
holds where it is, target_reached true) when the pinger is ``align.stop_elevation`` below the horizontal
(hydrophones: it is then within Δz / tan(stop_elevation) horizontally; the vehicle then keeps its heading, the
bearing being meaningless above the pinger), or at ``align.stop_range`` along the camera's axis (vision; the
vehicle keeps facing the target).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from proc_control.config.loader import Align
from proc_control.model.quaternion import quat_from_euler, rotation_matrix
from proc_control.model.state import N_STATES, POSITION, QUATERNION

SOURCES = ('hydrophone', 'vision')
# Near the end of an approach the speed falls linearly to MIN_SPEED_FRACTION of align.approach_speed over the last
# SLOW_BAND of elevation (hydrophones) or SLOW_RANGE (vision): between two pings 2 s apart the vehicle then moves
# a few centimetres, not past the pinger.
SLOW_BAND = math.radians(30.0)
SLOW_RANGE = 1.0  # m
MIN_SPEED_FRACTION = 0.25


def wrap(angle: float) -> float:
    """An angle (rad) in (−π, π]."""
    return math.remainder(angle, 2 * math.pi)


def yaw_of(q: np.ndarray) -> float:
    """ZYX yaw (rad) of a scalar-first quaternion."""
    w, x, y, z = (float(v) for v in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True)
class Bearing:
    """A direction to the target in the world frame: yaw ψ and elevation below the horizontal (rad), the range (m,
    None when unknown), its time (s) and source."""

    t: float
    psi: float
    elevation: float
    range_m: float | None
    source: str
    direction: np.ndarray  # the NED unit vector


def world_direction(q: np.ndarray, heading: float, elevation: float) -> np.ndarray:
    """The NED unit vector of a body-frame direction (heading, elevation) seen with attitude q."""
    d_b = np.array([math.cos(elevation) * math.cos(heading), math.cos(elevation) * math.sin(heading),
                    math.sin(elevation)])  # fmt: skip
    d: np.ndarray = rotation_matrix(q) @ d_b
    return d


def angles_of(d: np.ndarray) -> tuple[float, float]:
    """(ψ, elevation below the horizontal) of an NED vector (rad)."""
    return math.atan2(float(d[1]), float(d[0])), math.atan2(float(d[2]), math.hypot(float(d[0]), float(d[1])))


def vision_angles(cfg: Align, x_px: float, y_px: float, size_px: float) -> tuple[float, float, float | None]:
    """Body (heading, elevation, range or None) of a target seen at pixel (x_px, y_px) with width size_px: pinhole
    camera looking along the bow turned by camera_yaw, image origin at the top-left corner (OpenCV)."""
    f = cfg.focal_px
    heading = math.atan2(x_px - 0.5 * cfg.image_width, f) + cfg.camera_yaw
    elevation = math.atan2(y_px - 0.5 * cfg.image_height, f)
    range_m = cfg.target_width * f / size_px if cfg.target_width > 0 and size_px > 0 else None
    return heading, elevation, range_m


class AlignTracker:
    """The bearings of the alignment mode: windows per source, outlier consensus, the last good bearing, and the
    reference rows that face and approach it."""

    def __init__(self, cfg: Align) -> None:
        self.cfg = cfg
        self._window: dict[str, deque[Bearing]] = {s: deque(maxlen=cfg.window) for s in SOURCES}
        self.good: Bearing | None = None
        self.outliers = 0
        self.approach_depth: float | None = None
        self.arrived = False
        self._hold: np.ndarray | None = None  # (x, y, z, ψ) held when not moving
        self._speed = 0.0  # m/s forward of the last reference (ramped at align.acceleration)

    def reset(self, x: np.ndarray | None = None) -> None:
        """Forget the approach and the hold (a new mode); the bearings are kept: the target has not moved."""
        self.approach_depth = None
        self.arrived = False
        self._speed = 0.0
        self._hold = None if x is None else np.r_[x[POSITION], yaw_of(x[QUATERNION])]

    def set_approach(self, depth: float) -> None:
        """Approach at ``depth`` (m); a negative depth: face only (stop approaching)."""
        self.approach_depth = float(depth) if depth >= 0 else None
        self.arrived = False

    def add(self, source: str, t: float, q: np.ndarray, heading: float, elevation: float,
            range_m: float | None = None) -> bool:  # fmt: skip
        """A body-frame bearing of ``source`` seen at time t with attitude q; True when it is good (not an
        outlier), and then the new good bearing."""
        d = world_direction(q, heading, elevation)
        new = Bearing(t, *angles_of(d), range_m, source, d)
        window = self._window[source]
        cos_gate = math.cos(self.cfg.outlier_gate)
        agree = [b for b in window if float(b.direction @ d) >= cos_gate]
        window.append(new)
        if not agree:
            self.outliers += 1
            return False
        mean = np.sum([b.direction for b in (*agree, new)], axis=0)
        psi = angles_of(mean)[0]
        self.good = Bearing(t, psi, new.elevation, range_m, source, d)  # the newest elevation and range: no lag
        return True

    def report(self, t: float) -> dict[str, object]:
        """The mode's state for health (docs/status.md): the good bearing's source, age and angles (deg), the
        outliers refused, the approach depth (None: facing only) and whether the approach is over."""
        b = self.good
        return {
            'source': None if b is None else b.source,
            'bearing_age_s': None if b is None else round(t - b.t, 3),
            'bearing_deg': None if b is None else round(math.degrees(b.psi), 2),
            'elevation_deg': None if b is None else round(math.degrees(b.elevation), 2),
            'range_m': None if b is None or b.range_m is None else round(b.range_m, 3),
            'outliers': self.outliers,
            'approach_depth': self.approach_depth,
            'arrived': self.arrived,
        }

    def current(self, t: float) -> Bearing | None:
        """The good bearing to follow at time t (None: none yet, or older than bearing_timeout)."""
        if self.good is None or t - self.good.t > self.cfg.bearing_timeout:
            return None
        return self.good

    def _arrival(self, b: Bearing) -> bool:
        if b.source == 'vision':
            return b.range_m is not None and b.range_m <= self.cfg.stop_range
        return b.elevation >= self.cfg.stop_elevation

    def speed(self, b: Bearing) -> float:
        """The approach speed (m/s) for bearing b: slower close to the end (SLOW_BAND, SLOW_RANGE)."""
        if b.source == 'vision':
            if b.range_m is None:
                return self.cfg.approach_speed
            left = (b.range_m - self.cfg.stop_range) / SLOW_RANGE
        else:
            left = (self.cfg.stop_elevation - b.elevation) / SLOW_BAND
        return self.cfg.approach_speed * min(1.0, max(MIN_SPEED_FRACTION, left))

    def reference(self, x: np.ndarray, t: float, p: int, ts: float) -> tuple[np.ndarray, bool]:
        """(p, 13) reference rows from state x at time t, and whether the approach is over (or, facing only,
        whether there is a bearing to face)."""
        cfg = self.cfg
        pos, yaw = x[POSITION], yaw_of(x[QUATERNION])
        if self._hold is None:
            self._hold = np.r_[pos, yaw]
        b = self.current(t)
        target_yaw = self._hold[3] if b is None else b.psi
        moving = b is not None and self.approach_depth is not None and not self.arrived
        if moving and b is not None and self._arrival(b):
            self.arrived = True
            moving = False
            self._hold = np.r_[pos[:2], self.approach_depth, b.psi if b.source == 'vision' else yaw]
        if self.arrived:
            target_yaw = float(self._hold[3])
        k = np.arange(1, p + 1) * ts
        turn = wrap(target_yaw - yaw)
        yaw_k = yaw + np.clip(turn, -cfg.turn_rate * k, cfg.turn_rate * k)
        rows = np.zeros((p, N_STATES))
        if moving:
            assert self.approach_depth is not None
            dz = self.approach_depth - pos[2]
            z_k = pos[2] + np.clip(dz, -cfg.approach_speed * k, cfg.approach_speed * k)
            ahead = abs(turn) <= cfg.heading_tolerance
            assert b is not None
            # forward speed over the horizon, from the last one towards the wanted one at align.acceleration
            speed = np.clip(self.speed(b) if ahead else 0.0, self._speed - cfg.acceleration * k,
                            self._speed + cfg.acceleration * k)  # fmt: skip
            self._speed = float(speed[0])
            step = np.cumsum(speed) * ts
            rows[:, 0] = pos[0] + step * math.cos(target_yaw)
            rows[:, 1] = pos[1] + step * math.sin(target_yaw)
            rows[:, 2] = z_k
            rows[:, 7] = speed
            rows[:, 9] = np.diff(np.r_[pos[2], z_k]) / ts  # w: level attitude, body z is down
            self._hold = np.r_[pos[:2], self.approach_depth, target_yaw]  # stop here if the bearing is lost
        else:
            self._speed = 0.0
            rows[:, POSITION] = self._hold[:3]
            self._hold[3] = target_yaw
        rows[:, 12] = np.diff(np.r_[yaw, yaw_k]) / ts  # r
        rows[:, QUATERNION] = np.array([quat_from_euler(0.0, 0.0, float(y)) for y in yaw_k])
        done = self.arrived if self.approach_depth is not None else b is not None
        return rows, done
