"""Plausibility limits: what a sensor can report and what a command can ask, from the sensors' and the vehicle's
specifications (issue 19). A finite value can still be absurd (a 100 rad/s rate in a CRC-valid VN-100 frame, a
1e96 m/s PD6 line, which has no checksum): such a value must never steer the vehicle.

The limits live here, with the source of each default; a vehicle file overrides them in its ``limits:`` section
(loaded and validated by proc_control.config). The same check functions serve the two places they are applied:

- the driver edge (drivers.links.SensorDriver): a driver never publishes an implausible value, it counts it;
- the node's inputs (proc_control.estimation / node): an implausible input is counted, logged and dropped, never
  integrated, and health reports it.

Each ``check_*`` returns None when the value is plausible, else a one-line reason naming the field and its value.
This module imports nothing else of the project, so drivers, the estimator and the loader can all use it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from proc_control.model.state import ANGULAR_VELOCITY, LINEAR_VELOCITY, POSITION

G0 = 9.80665  # m/s², standard gravity (the VN-100 datasheet's g)


class LimitsError(ValueError):
    """A ``limits:`` value is missing a sensible meaning (not finite, not positive, min above max)."""


@dataclass(frozen=True)
class Limits:
    """Plausibility limits, SI units. Defaults and where each one comes from:

    - ``angular_rate`` 34.9 rad/s: VN-100 gyro range ±2000 °/s (VN-100 datasheet); a larger rate is no reading.
    - ``acceleration`` 156.9 m/s²: VN-100 accelerometer range ±16 g (VN-100 datasheet).
    - ``quaternion_tolerance`` 0.05: the VN-100 outputs unit quaternions (float32, ‖q‖ − 1 ≈ 1e-7); beyond
      |‖q‖ − 1| > 0.05 the attitude is not a measurement (0 and 1e300 quaternions are refused).
    - ``dvl_speed`` 10 m/s per component: the PathFinder's velocity range ±10 m/s, also SONIA's rejection rule
      (``safety/dvl_max_speed`` of SONIA's parameter files, read as this limit).
    - ``depth_min`` −1 m: the ISD4000 reads about 0 at the surface; −1 m leaves its zero offset and waves.
    - ``depth_max`` 100 m: far beyond SONIA's waters (pools and TRANSDEC ≤ 12 m, trajectory.max_depth 5 m) while
      the ISD4000 itself reads to 4000 m; a deeper reading is a fault (and 1e300 is not a float32 at all).
    - ``position`` 1000 m: |x|, |y|, |z| of any pose given to the node (initial condition, start_simulation,
      planner point, odometry): ten times the largest pool or lake SONIA runs in (TRANSDEC ≈ 90 × 60 m).
    - ``weight`` 1000: largest MPC weight accepted on set_mpc_gains (SONIA's are ≤ 100; the cost squares them,
      and 1e300² is inf).
    - ``fault_hold`` 1 s: a sensor counts as faulty for this long after its last rejected sample (health degraded,
      the MPC's disturbance estimate frozen).
    - ``command_hold`` 5 s: health stays unhealthy this long after a refused command (implausible pose, gains or
      planner point, waypoints refused) or a second publisher's message on a sensor topic: five reports of the
      1 Hz /proc_control/status, so a mission or an operator polling it sees the refusal.
    - ``innovation_gate`` 0.25: a one-step velocity error whose force M·Δν/Ts exceeds this times the disturbance
      estimate's bound (twice what the thrusters can produce) is no disturbance but a bad measurement: the MPC
      plans from its predicted velocity instead (≤ fault_hold s) and the estimate ignores it. The shipped
      scenarios' largest innovation is 0.07 of the bound (station_keeping 0.056, simulation1 0.067,
      prequalification 0.070); a forged 5 rad/s rate is 0.5 to 1.
    - ``velocity_screen`` 0.3 s: the longest the MPC plans from its predicted velocity instead of a measured one
      that the innovation gate refused (a real change of velocity, a collision, is then taken): 3 control steps,
      the length of the issue's attack. Measured (benchmarks/bench_imu_attack.py): forged rates of 1 to 30 rad/s
      for 0.3 s move the station 1.2 cm instead of 0.3 to 3.8 m; rates of 0.4 to 0.7 rad/s, under the gate or
      just at it, still 0.20 to 0.38 m (0.20 m at 0.5 rad/s, as without the gate: a jump the estimate of
      fault_hold s before explains is the vehicle's real reaction, taken, and the estimate rolled back).
    - ``image_size`` 10000 px: the largest pixel coordinate or size of a vision target (sonia_common/
      FilterchainTargetAngle): SONIA's cameras are at most 4K wide (3840 px); a larger value is no detection.
    Hydrophone angles (sonia_common/PingAngles, radians as SONIA's proc_hydrophone publishes them) are checked
    against ±2π for the heading and ±π for the elevation (PING_BOUNDS): a ping in degrees is refused.
    """

    angular_rate: float = math.radians(2000.0)
    acceleration: float = 16.0 * G0
    quaternion_tolerance: float = 0.05
    dvl_speed: float = 10.0
    depth_min: float = -1.0
    depth_max: float = 100.0
    position: float = 1000.0
    weight: float = 1000.0
    fault_hold: float = 1.0
    command_hold: float = 5.0
    innovation_gate: float = 0.25
    velocity_screen: float = 0.3
    image_size: float = 10000.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'depth_min':
                if not math.isfinite(value):
                    raise LimitsError(f'limits/{f.name}: must be finite, got {value!r}')
            elif not (math.isfinite(value) and value > 0):
                raise LimitsError(f'limits/{f.name}: must be a positive finite number, got {value!r}')
        if not self.depth_min < self.depth_max:
            raise LimitsError(f'limits/depth_min ({self.depth_min:g}) must be below depth_max ({self.depth_max:g})')

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


DEFAULT_LIMITS = Limits()


# ---- scalar helpers ---------------------------------------------------------------------------------------------
def _vec(name: str, values: Sequence[float], bound: float, unit: str) -> str | None:
    if all(map(math.isfinite, values)) and max(map(abs, values), default=0.0) <= bound:  # the usual case, per sample
        return None
    for axis, v in zip('xyzw', values, strict=False):
        if not math.isfinite(v):
            return f'{name}.{axis} = {v!r} is not finite'
        if abs(v) > bound:
            return f'{name}.{axis} = {v:.6g} {unit} beyond ±{bound:g} {unit}'
    return None


def _quat(name: str, q: Sequence[float], tol: float) -> str | None:
    if not all(math.isfinite(c) for c in q):
        return f'{name} {tuple(q)!r} is not finite'
    norm = math.hypot(*q)  # no overflow: 1e300 has norm 1e300, not inf
    if abs(norm - 1.0) > tol:
        return f'{name} norm {norm:.6g} is not 1 (±{tol:g})'
    return None


def _ros_quat(o: Any) -> tuple[float, float, float, float]:
    return (float(o.x), float(o.y), float(o.z), float(o.w))


def _xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


# ---- sensors --------------------------------------------------------------------------------------------------
def check_imu(limits: Limits, msg: Any) -> str | None:
    """sensor_msgs/Imu: a declared orientation (covariance[0] ≠ −1, ROS's "no estimate") must be a unit quaternion;
    rates within the gyro range, accelerations within the accelerometer range (a part declared absent is skipped)."""
    if float(msg.orientation_covariance[0]) != -1.0:
        reason = _quat('orientation', _ros_quat(msg.orientation), limits.quaternion_tolerance)
        if reason:
            return reason
    if float(msg.angular_velocity_covariance[0]) != -1.0:
        reason = _vec('angular_velocity', _xyz(msg.angular_velocity), limits.angular_rate, 'rad/s')
        if reason:
            return reason
    if float(msg.linear_acceleration_covariance[0]) != -1.0:
        return _vec('linear_acceleration', _xyz(msg.linear_acceleration), limits.acceleration, 'm/s²')
    return None


_DVL_BOTTOM = ('xVelBtm', 'yVelBtm', 'zVelBtm')
_DVL_OTHER = ('eVelBtm', 'velocity1', 'velocity2', 'velocity3', 'velocity4')


def check_dvl(limits: Limits, msg: Any) -> str | None:
    """sonia_common/BodyVelocityDVL: the bottom velocity finite and within the DVL's range; the error and
    reference-layer velocities NaN (invalid, as the driver marks them) or within the range."""
    bound = limits.dvl_speed
    for name in _DVL_BOTTOM:
        v = float(getattr(msg, name))
        if not math.isfinite(v):
            return f'{name} = {v!r} is not finite'
        if abs(v) > bound:
            return f'{name} = {v:.6g} m/s beyond ±{bound:g} m/s'
    for name in _DVL_OTHER:
        v = float(getattr(msg, name))
        if math.isinf(v) or (math.isfinite(v) and abs(v) > bound):
            return f'{name} = {v:.6g} m/s beyond ±{bound:g} m/s'
    return None


def check_depth_value(limits: Limits, depth: float) -> str | None:
    if not math.isfinite(depth):
        return f'depth = {depth!r} m is not finite'
    if not limits.depth_min <= depth <= limits.depth_max:
        return f'depth = {depth:.6g} m outside [{limits.depth_min:g}, {limits.depth_max:g}] m'
    return None


def check_depth(limits: Limits, msg: Any) -> str | None:
    """std_msgs/Float32 depth (m, positive down) within [depth_min, depth_max]."""
    return check_depth_value(limits, float(msg.data))


# ---- poses and commands ----------------------------------------------------------------------------------------
def check_position(limits: Limits, position: Sequence[float], name: str = 'position') -> str | None:
    return _vec(name, [float(c) for c in position], limits.position, 'm')


def check_pose(limits: Limits, msg: Any) -> str | None:
    """geometry_msgs/Pose (initial_condition, start_simulation): position within ±position, a unit quaternion."""
    return check_position(limits, _xyz(msg.position)) or _quat(
        'orientation', _ros_quat(msg.orientation), limits.quaternion_tolerance
    )


def check_odometry(limits: Limits, msg: Any) -> str | None:
    """nav_msgs/Odometry as the whole state: a plausible pose, body velocities within the DVL's and the gyro's range."""
    pose, twist = msg.pose.pose, msg.twist.twist
    return (
        check_pose(limits, pose)
        or _vec('twist.linear', _xyz(twist.linear), limits.dvl_speed, 'm/s')
        or _vec('twist.angular', _xyz(twist.angular), limits.angular_rate, 'rad/s')
    )


def check_gains(limits: Limits, named: Mapping[str, Iterable[float]]) -> str | None:
    """MPC weights ({'OV': ..., 'MV': ..., 'MVR': ...}): finite, ≥ 0 and ≤ ``weight``."""
    for name, values in named.items():
        for i, v in enumerate(float(a) for a in values):
            if not (math.isfinite(v) and 0.0 <= v <= limits.weight):
                return f'{name}[{i}] = {v!r} outside [0, {limits.weight:g}]'
    return None


def check_reference_rows(limits: Limits, rows: Any) -> str | None:
    """Reference rows [x y z qw qx qy qz u v w p q r] (planner points): positions within ±position, velocities
    within the DVL's and the gyro's range (the quaternion is normalised by the caller)."""
    for k, row in enumerate(rows):
        r = [float(c) for c in row]
        reason = (
            check_position(limits, r[POSITION])
            or _vec('velocity.linear', r[LINEAR_VELOCITY], limits.dvl_speed, 'm/s')
            or _vec('velocity.angular', r[ANGULAR_VELOCITY], limits.angular_rate, 'rad/s')
        )
        if reason:
            return f'sample {k}: {reason}'
    return None


PING_BOUNDS = (2 * math.pi, math.pi)  # rad: |heading|, |elevation| of a plausible PingAngles


def check_ping(limits: Limits, msg: Any) -> str | None:
    """sonia_common/PingAngles: heading and elevation finite radians within PING_BOUNDS."""
    for name, bound in zip(('heading', 'elevation'), PING_BOUNDS, strict=True):
        v = float(getattr(msg, name))
        if not math.isfinite(v) or abs(v) > bound:
            return f'{name} = {v!r} outside ±{bound:.4g} rad'
    return None


def check_vision_target(limits: Limits, msg: Any) -> str | None:
    """sonia_common/FilterchainTargetAngle: the centre (px) within [0, image_size], the size (px) within
    (0, image_size] or 0 (no size measured)."""
    c = msg.obj_ctr
    for name, v in (('obj_ctr.x', float(c.x)), ('obj_ctr.y', float(c.y)), ('obj_size', float(msg.obj_size))):
        if not math.isfinite(v) or not 0.0 <= v <= limits.image_size:
            return f'{name} = {v!r} outside [0, {limits.image_size:g}] px'
    return None


# ---- dispatch by message type (the driver edge) -----------------------------------------------------------------
SENSOR_CHECKS: Mapping[str, Callable[[Limits, Any], str | None]] = {
    'sensor_msgs/Imu': check_imu,
    'sonia_common/BodyVelocityDVL': check_dvl,
    'std_msgs/Float32': check_depth,
    'nav_msgs/Odometry': check_odometry,
    'sonia_common/PingAngles': check_ping,
    'sonia_common/FilterchainTargetAngle': check_vision_target,
}


def sensor_check(typename: str, limits: Limits = DEFAULT_LIMITS) -> Callable[[Any], str | None] | None:
    """The check of a sensor topic's message type bound to ``limits`` (None for a type without one)."""
    fn = SENSOR_CHECKS.get(typename)
    return None if fn is None else (lambda msg: fn(limits, msg))


class RejectionLog:
    """Counts rejections per input and logs them without flooding: the first of each input at once, then at most
    one line per ``every_s`` seconds (wall clock) with the count in between. ``last`` is (input, reason, time)."""

    def __init__(self, logger: Any, who: str, every_s: float = 1.0) -> None:
        self._log = logger
        self._who = who
        self._every = every_s
        self.counts: dict[str, int] = {}
        self._logged: dict[str, tuple[float, int]] = {}
        self.last: tuple[str, str, float] | None = None

    def reject(
        self, what: str, reason: str, t: float, count: int = 1, kind: str = 'implausible', quiet: bool = False
    ) -> None:
        """``count`` inputs ``what`` dropped for ``reason`` at ``t``; ``quiet``: already logged by the caller."""
        n = self.counts.get(what, 0) + count
        self.counts[what] = n
        self.last = (what, reason, t)
        now = time.monotonic()
        logged_at, logged_n = self._logged.get(what, (-math.inf, 0))
        if quiet:
            self._logged[what] = (logged_at, logged_n + count)
        elif now - logged_at >= self._every:
            since = n - logged_n - count
            more = f' ({since} more since the last report)' if since > 0 else ''
            self._log.warning('%s: %s dropped (%s, %d so far): %s%s', self._who, what, kind, n, reason, more)
            self._logged[what] = (now, n)
