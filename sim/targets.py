"""Emulated targets of the alignment mode (proc_control.align, docs/alignment.md): a pinger heard by the hydrophones
and a target seen by the front camera, computed from the plant's TRUE pose, with noise, dropouts and outliers.

- :class:`PingerEmulator`: every ``period`` s a sonia_common/PingAngles as SONIA's proc_hydrophone publishes it:
  heading = atan2(y_b, x_b) and elevation = angle below the body's x–y plane (rad) of the pinger in the body
  frame, each plus N(0, noise_deg); with probability ``dropout`` no ping, with probability ``outlier`` a ping
  from a uniformly random direction (reflections).
- :class:`VisionEmulator`: at ``rate`` Hz, when the target is in front of the camera, inside its field of view and
  closer than ``max_range``, a sonia_common/FilterchainTargetAngle: centre (px, origin top-left) and apparent
  width (px) by the pinhole model of the vehicle's ``align`` camera, plus N(0, noise_px); dropouts as above.

Settings come from a scenario's ``pinger:`` and ``vision_target:`` sections (sim.scenario); each emulator draws
from its own seeded generator, so the rest of the run is unchanged by adding one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.config.loader import Align
from proc_control.messages import Bus, TopicMap, header
from proc_control.model.quaternion import rotation_matrix
from proc_control.model.state import POSITION, QUATERNION


class TargetSettingsError(ValueError):
    """A ``pinger:`` or ``vision_target:`` section is malformed (named key)."""


@dataclass(frozen=True)
class PingerSettings:
    """``pinger:``: where it is (NED, m) and how the hydrophones hear it."""

    position: tuple[float, float, float]
    period: float = 2.0  # s between pings
    start: float = 1.0  # s, first ping
    noise_deg: float = 2.0  # std of the heading and elevation noise
    dropout: float = 0.1  # probability a ping is not heard
    outlier: float = 0.1  # probability a ping comes from a random direction
    frequency: int = 30000  # PingAngles.frequency (as the pinger's, Hz)
    snr: int = 30  # PingAngles.snr


@dataclass(frozen=True)
class VisionSettings:
    """``vision_target:``: where it is (NED, m), how wide (m) and how the camera sees it."""

    position: tuple[float, float, float]
    width: float = 0.6  # m (the vehicle's align.target_width turns the apparent width into a range)
    rate: float = 10.0  # Hz of the detections (divides the plant rate)
    noise_px: float = 2.0  # std of the centre's and width's noise
    dropout: float = 0.1  # probability a frame gives no detection
    max_range: float = 10.0  # m: farther, the water hides it


_FIELDS = {
    'pinger': {'position', 'period', 'start', 'noise_deg', 'dropout', 'outlier', 'frequency', 'snr'},
    'vision_target': {'position', 'width', 'rate', 'noise_px', 'dropout', 'max_range'},
}


def parse_pinger(value: Any) -> PingerSettings | None:
    """A ``pinger:`` mapping -> its settings (None when absent); TargetSettingsError names the key."""
    fields = _parse('pinger', value)
    return None if fields is None else PingerSettings(**fields)


def parse_vision(value: Any) -> VisionSettings | None:
    """A ``vision_target:`` mapping -> its settings (None when absent); TargetSettingsError names the key."""
    fields = _parse('vision_target', value)
    return None if fields is None else VisionSettings(**fields)


def _parse(kind: str, value: Any) -> dict[str, Any] | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise TargetSettingsError(f'{kind}: expected a mapping with a position, got {value!r}')
    unknown = sorted(set(map(str, value)) - _FIELDS[kind])
    if unknown:
        raise TargetSettingsError(f'{kind}.{unknown[0]}: unknown key (known: {", ".join(sorted(_FIELDS[kind]))})')
    pos = value.get('position')
    if not isinstance(pos, (list, tuple)) or len(pos) != 3 or not all(_finite(v) for v in pos):
        raise TargetSettingsError(f'{kind}.position: expected 3 finite numbers (NED, m), got {pos!r}')
    out: dict[str, Any] = {'position': tuple(float(v) for v in pos)}
    for key in _FIELDS[kind] - {'position'}:
        if key not in value:
            continue
        v = value[key]
        if not _finite(v) or v < 0:
            raise TargetSettingsError(f'{kind}.{key}: expected a finite number >= 0, got {v!r}')
        if key in ('dropout', 'outlier') and v > 1:
            raise TargetSettingsError(f'{kind}.{key}: a probability in [0, 1], got {v!r}')
        if key in ('period', 'rate', 'width', 'max_range') and v == 0:
            raise TargetSettingsError(f'{kind}.{key}: must be > 0')
        out[key] = int(v) if key in ('frequency', 'snr') else float(v)
    return out


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def body_direction(x: np.ndarray, target: tuple[float, float, float]) -> np.ndarray:
    """The vector from the vehicle to ``target`` in the body frame (m), from the true state x."""
    d = np.asarray(target, dtype=float) - x[POSITION]
    return rotation_matrix(x[QUATERNION]).T @ d


class PingerEmulator:
    """Publishes PingAngles on the topic map's ``ping`` (see module docstring); ``tick`` at every plant tick."""

    def __init__(self, s: PingerSettings, bus: Bus, topics: TopicMap, rng: np.random.Generator) -> None:
        self.s, self.bus, self.rng = s, bus, rng
        spec = topics['ping']
        self._pub = bus.advertise(spec.name, spec.typename)
        self._next = s.start
        self.sent = self.dropped = self.outliers = 0

    def tick(self, t: float, x: np.ndarray) -> None:
        if t + 1e-9 < self._next:
            return
        self._next += self.s.period
        rng, s = self.rng, self.s
        if rng.random() < s.dropout:
            self.dropped += 1
            return
        if rng.random() < s.outlier:
            self.outliers += 1
            heading, elevation = rng.uniform(-math.pi, math.pi), rng.uniform(-0.5 * math.pi, 0.5 * math.pi)
        else:
            d = body_direction(x, s.position)
            noise = np.radians(s.noise_deg) * rng.standard_normal(2)
            heading = math.remainder(math.atan2(d[1], d[0]) + noise[0], 2 * math.pi)
            elevation = math.atan2(d[2], math.hypot(d[0], d[1])) + noise[1]
        T = self.bus.types
        self._pub.publish(
            T.new(
                'sonia_common/PingAngles',
                header=header(T, t, 'hydrophones'),
                heading=float(heading),
                elevation=float(elevation),
                frequency=s.frequency,
                snr=s.snr,
            )
        )
        self.sent += 1


class VisionEmulator:
    """Publishes FilterchainTargetAngle on the topic map's ``vision_target`` (module docstring)."""

    def __init__(self, s: VisionSettings, camera: Align, bus: Bus, topics: TopicMap, rng: np.random.Generator) -> None:
        self.s, self.cam, self.bus, self.rng = s, camera, bus, rng
        spec = topics['vision_target']
        self._pub = bus.advertise(spec.name, spec.typename)
        self._period = 1.0 / s.rate
        self._next = 0.0
        self.sent = self.dropped = self.unseen = 0

    def visible(self, d_cam: np.ndarray) -> bool:
        """Whether a target at camera-frame vector d_cam (x along the axis, y right, z down) is in the image."""
        fwd = float(d_cam[0])
        if fwd <= 0.05 or float(np.linalg.norm(d_cam)) > self.s.max_range:
            return False
        f = self.cam.focal_px
        u, v = f * d_cam[1] / fwd, f * d_cam[2] / fwd
        return abs(u) <= 0.5 * self.cam.image_width and abs(v) <= 0.5 * self.cam.image_height

    def tick(self, t: float, x: np.ndarray) -> None:
        if t + 1e-9 < self._next:
            return
        self._next += self._period
        d = body_direction(x, self.s.position)
        c, s_ = math.cos(self.cam.camera_yaw), math.sin(self.cam.camera_yaw)
        d_cam = np.array([c * d[0] + s_ * d[1], -s_ * d[0] + c * d[1], d[2]])  # camera turned by camera_yaw
        if not self.visible(d_cam):
            self.unseen += 1
            return
        if self.rng.random() < self.s.dropout:
            self.dropped += 1
            return
        f, cam = self.cam.focal_px, self.cam
        noise = self.s.noise_px * self.rng.standard_normal(3)
        px = 0.5 * cam.image_width + f * d_cam[1] / d_cam[0] + noise[0]
        py = 0.5 * cam.image_height + f * d_cam[2] / d_cam[0] + noise[1]
        size = max(f * self.s.width / d_cam[0] + noise[2], 1.0)
        T = self.bus.types
        self._pub.publish(
            T.new(
                'sonia_common/FilterchainTargetAngle',
                obj_ctr=T.new(
                    'geometry_msgs/Pose2D',
                    x=float(np.clip(px, 0, cam.image_width)),
                    y=float(np.clip(py, 0, cam.image_height)),
                    theta=0.0,
                ),
                obj_size=float(size),
                obj_angle=0.0,
            )
        )
        self.sent += 1
