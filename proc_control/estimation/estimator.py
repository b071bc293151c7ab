"""State estimate x = [x y z qw qx qy qz u v w p q r] from IMU + DVL + depth, or from an odometry topic.

A complementary filter, chosen over the seed's EKF because every state is measured directly but for x and y:
- attitude and body rates: the VN-100's own filtered quaternion (normalised) and gyro rates, taken as they come;
- body velocity ν1 = R_dvl · v_dvl (physics.dvl_rotation, ZYX); a sample with any |component| beyond
  limits.dvl_speed (SONIA's rule), a non-finite value or the PD4 invalid code is rejected and counted.
  ``estimation.dvl_gain`` weighs a sample against the current velocity (1 = take it as is);
- a DVL sample that differs from the last accepted one (m/s, on any axis) by more than
  ``estimation.dvl_max_acceleration`` × the time between them + DVL_GATE_FLOOR is an outlier: rejected and counted,
  never integrated (a velocity cannot jump; one outlier of 0.5 m/s is 2.5 cm of dead reckoning). Two such samples in
  a row that agree with each other are a real change (a collision, a wrong estimate): the second is taken;
- position by dead reckoning (seed §6.5): η̇1 = R(q)·ν1 integrated at every sensor sample;
- a DVL sample that arrives late (its header stamp older than the bus time by more than LATE_S, at most
  HISTORY_S) is a velocity of the past: the dead reckoning is replayed from the stamp on, each past interval
  with the new velocity under that interval's own attitude, so a late DVL shifts no position (a turn made while
  the sample travelled is not integrated with the wrong heading). Stamps older than HISTORY_S, in the future or
  absent: the sample is taken at its arrival time, as before;
- depth: z ← z + k·(z_meas − z) with k = ``estimation.depth_gain``, z_meas = depth − (R(q)·depth_pose)_z so the
  sensor's lever arm is removed.
When the DVL is silent the node may feed a model-predicted velocity with ``predict_velocity`` (seed §9: hold on
the model for a while, then neutral thrust).

Every sample is checked against the vehicle's plausibility limits (proc_control.limits, the same checks as the
drivers'): an implausible one is counted in ``counters``, its reason kept in ``last_reason``, and it is never
integrated. Should the state still turn non-finite, the next good sample of each sensor re-initialises its part
(``counters.recovered``) instead of the NaN latching.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.config import VehicleConfig
from proc_control.limits import check_depth, check_dvl, check_imu, check_odometry
from proc_control.messages.convert import odometry_state, stamp_to_sec, wxyz_from_ros
from proc_control.model.kinematics import rotation_from_euler
from proc_control.model.quaternion import quat_normalize, rotate
from proc_control.model.state import ANGULAR_VELOCITY, LINEAR_VELOCITY, POSITION, QUATERNION, VELOCITY, rest_state

INVALID_DVL_M_S = -32.768  # the PathFinder's −32768 mm/s "no bottom lock" code, once divided by 1000
LATE_S = 1e-4  # s: a stamp older than the arrival by less is the arrival (a simulator's ns rounding, transport)
DVL_GATE_FLOOR = 0.05  # m/s: ten PathFinder noise σ (5 mm/s, sim.noise) on top of the acceleration bound
HISTORY_S = 0.5  # s of dead reckoning kept to replay a late DVL sample (the DVL latency: 0-0.1 s)


def _stamp(msg: Any) -> float | None:
    """The message's header stamp (s), or None without one."""
    header = getattr(msg, 'header', None)
    stamp = getattr(header, 'stamp', None)
    if stamp is None:
        return None
    try:
        return float(stamp_to_sec(stamp))
    except (AttributeError, TypeError, ValueError):
        return None


def dvl_rotation(cfg: VehicleConfig) -> np.ndarray:
    """R_dvl (DVL frame -> body) from physics.dvl_rotation, SONIA's ZYX triplet written z angle first (rad)."""
    yaw, pitch, roll = (float(a) for a in cfg.physics.dvl_rotation)
    return rotation_from_euler(roll, pitch, yaw)


@dataclass(frozen=True)
class SensorCounters:
    """Samples taken and rejected per sensor since the start (``StateEstimator.counters``)."""

    imu: int = 0
    dvl: int = 0
    depth: int = 0
    odometry: int = 0
    rejected_imu: int = 0
    rejected_dvl: int = 0
    rejected_depth: int = 0
    rejected_odometry: int = 0
    recovered: int = 0  # times a non-finite part of the state was re-initialised from a good sample


class StateEstimator:
    """Complementary filter over the three sensors; times are the bus clock's seconds."""

    def __init__(self, cfg: VehicleConfig) -> None:
        ph = cfg.physics
        self._r_dvl_rows = dvl_rotation(cfg).tolist()  # lists: a per-sample 3 × 3 product in floats
        self._depth_pose = tuple(float(c) for c in ph.depth_pose)
        self._limits = cfg.limits
        self._k_depth = cfg.estimation.depth_gain
        self._k_dvl = cfg.estimation.dvl_gain
        self._dvl_accel = cfg.estimation.dvl_max_acceleration
        self._dvl_last: tuple[float, tuple[float, ...]] | None = None  # (measured at, body ν1) of the last taken
        self._dvl_suspect: tuple[float, tuple[float, ...]] | None = None  # ... of the last outlier
        self.x = rest_state()
        self.t: float | None = None  # time the position was last integrated to
        self.last_imu: float | None = None
        self.last_dvl: float | None = None
        self.last_depth: float | None = None
        self.last_odometry: float | None = None
        self.last_depth_value: float | None = None
        self.last_reason: str | None = None  # why the last rejected sample was rejected
        self._counts = dict.fromkeys(SensorCounters.__dataclass_fields__, 0)
        # dead reckoning of the last HISTORY_S: [t0, t1, q, ν1] per interval, oldest first (late DVL replay)
        self._history: deque[list[Any]] = deque()

    # -- queries --------------------------------------------------------------------------------------------
    @property
    def counters(self) -> SensorCounters:
        return SensorCounters(**self._counts)

    def state(self) -> np.ndarray:
        return self.x.copy()

    def age(self, last: float | None, now: float) -> float:
        return math.inf if last is None else now - last

    # -- propagation ---------------------------------------------------------------------------------------
    def propagate(self, t: float) -> None:
        """Dead reckoning of the position to time ``t`` with the current attitude and body velocity."""
        if self.t is not None and t > self.t:
            dt = t - self.t
            x = self.x
            xl = x.tolist()  # plain floats: this runs at every sensor sample
            if not all(map(math.isfinite, xl[0:10])):  # position, attitude, linear velocity
                self._recover()
                xl = x.tolist()
            q, v = xl[QUATERNION], xl[LINEAR_VELOCITY]
            vn = rotate(q, v)
            x[0] = xl[0] + vn[0] * dt
            x[1] = xl[1] + vn[1] * dt
            x[2] = xl[2] + vn[2] * dt
            hist = self._history
            hist.append([self.t, t, q, v])
            while hist[0][1] < t - HISTORY_S:
                hist.popleft()
        if self.t is None or t > self.t:
            self.t = t

    # -- sensors ---------------------------------------------------------------------------------------------
    def _reject(self, sensor: str, reason: str) -> bool:
        self._counts[f'rejected_{sensor}'] += 1
        self.last_reason = reason
        return False

    def _recover(self) -> None:
        """Re-initialise the non-finite parts of the state: position (x, y) at 0 and z at the last depth,
        attitude level, velocities at rest; the next samples fill them in."""
        x = self.x
        if not np.all(np.isfinite(x[POSITION])):
            x[POSITION] = [0.0, 0.0, self.last_depth_value if self.last_depth_value is not None else 0.0]
            self._history.clear()  # a replay would move the new position by displacements made before it
        if not np.all(np.isfinite(x[QUATERNION])) or not float(np.linalg.norm(x[QUATERNION])) > 0.5:
            x[QUATERNION] = [1.0, 0.0, 0.0, 0.0]
        if not np.all(np.isfinite(x[VELOCITY])):
            x[VELOCITY] = 0.0
        self._counts['recovered'] += 1

    def on_imu(self, msg: Any, t: float) -> bool:
        reason = check_imu(self._limits, msg)
        if reason:
            return self._reject('imu', reason)
        av = msg.angular_velocity
        q = wxyz_from_ros(msg.orientation)
        w = (float(av.x), float(av.y), float(av.z))
        norm = math.sqrt(sum(c * c for c in q))
        if not (0.5 < norm < 1.5 and all(map(math.isfinite, w))):  # declared absent (covariance[0] = -1)
            return self._reject('imu', f'no usable orientation (norm {norm:.3g}) or angular velocity {w}')
        self.propagate(t)
        x = self.x
        q0 = x[QUATERNION].tolist()
        if not all(map(math.isfinite, q0)):
            self._recover()
            q0 = x[QUATERNION].tolist()
        # keep the hemisphere continuous: q and −q are the same attitude
        sign = -1.0 if q[0] * q0[0] + q[1] * q0[1] + q[2] * q0[2] + q[3] * q0[3] < 0 else 1.0
        x[QUATERNION] = [sign * c / norm for c in q]
        x[ANGULAR_VELOCITY] = w
        self.last_imu = t
        self._counts['imu'] += 1
        return True

    def on_dvl(self, msg: Any, t: float) -> bool:
        reason = check_dvl(self._limits, msg)
        if reason:
            return self._reject('dvl', reason)
        v = (float(msg.xVelBtm), float(msg.yVelBtm), float(msg.zVelBtm))
        if any(abs(c - INVALID_DVL_M_S) < 1e-6 for c in v):
            return self._reject('dvl', f'bottom velocity {v} holds the PathFinder invalid code (-32768 mm/s)')
        r = self._r_dvl_rows
        body = tuple(r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2] for i in range(3))
        stamp = _stamp(msg)
        late = stamp is not None and t - HISTORY_S <= stamp < t - LATE_S
        measured = stamp if late and stamp is not None else t
        jump = self._dvl_jump(measured, body)
        if jump:
            return self._reject('dvl', jump)
        self.propagate(t)
        k, x = self._k_dvl, self.x
        nu1 = x[LINEAR_VELOCITY].tolist()
        if not all(map(math.isfinite, nu1)):
            self._recover()
            nu1 = x[LINEAR_VELOCITY].tolist()
            k = 1.0  # nothing to weigh the sample against
        x[LINEAR_VELOCITY] = [nu1[i] + k * (body[i] - nu1[i]) for i in range(3)]
        if late:
            self._replay_from(measured, x[LINEAR_VELOCITY].tolist())
        self._dvl_last, self._dvl_suspect = (measured, body), None
        self.last_dvl = t
        self._counts['dvl'] += 1
        return True

    def _dvl_jump(self, measured: float, body: tuple[float, ...]) -> str | None:
        """Why ``body`` (measured at ``measured``) is an outlier against the last taken sample, or None."""
        last = self._dvl_last
        if last is None:
            return None
        gate = self._dvl_accel * max(measured - last[0], 0.0) + DVL_GATE_FLOOR
        jump = max(abs(a - b) for a, b in zip(body, last[1], strict=True))
        if jump <= gate:
            return None
        suspect = self._dvl_suspect
        if suspect is not None:  # two outliers in a row that agree: the velocity did change
            between = self._dvl_accel * max(measured - suspect[0], 0.0) + DVL_GATE_FLOOR
            if max(abs(a - b) for a, b in zip(body, suspect[1], strict=True)) <= between:
                return None
        self._dvl_suspect = (measured, body)
        return (
            f'DVL velocity {[round(c, 3) for c in body]} m/s jumps {jump:.3f} m/s from the last sample '
            f'(more than {gate:.3f} m/s: estimation.dvl_max_acceleration {self._dvl_accel:g} m/s²)'
        )

    def _replay_from(self, ts: float, v_new: list[float]) -> None:
        """The body velocity was ``v_new`` from ``ts`` on: redo the dead reckoning of the intervals after ``ts``
        with it, each under its own attitude, and remember it for those intervals (a later sample replays on top)."""
        x, hist = self.x, self._history
        for i in range(len(hist) - 1, -1, -1):
            seg = hist[i]
            t0, t1, q, v_old = seg
            if t1 <= ts:
                break
            start = max(t0, ts)
            dn = rotate(q, [v_new[0] - v_old[0], v_new[1] - v_old[1], v_new[2] - v_old[2]])
            span = t1 - start
            x[0] += dn[0] * span
            x[1] += dn[1] * span
            x[2] += dn[2] * span
            if t0 < ts:  # split: before ts the interval keeps the velocity it was integrated with
                seg[1] = ts
                hist.insert(i + 1, [ts, t1, q, v_new])
            else:
                seg[3] = v_new
        if not all(math.isfinite(c) for c in x[0:3]):
            self._recover()

    def on_depth(self, msg: Any, t: float) -> bool:
        reason = check_depth(self._limits, msg)
        if reason:
            return self._reject('depth', reason)
        d = float(msg.data)
        self.propagate(t)
        z_meas = d - rotate(self.x[QUATERNION].tolist(), self._depth_pose)[2]
        first = self.last_depth is None or not math.isfinite(self.x[2])
        self.x[2] = z_meas if first else self.x[2] + self._k_depth * (z_meas - self.x[2])
        self.last_depth = t
        self.last_depth_value = z_meas
        self._counts['depth'] += 1
        return True

    def on_odometry(self, msg: Any, t: float) -> bool:
        """nav_msgs/Odometry as the whole state: pose in NED, twist in the body frame (as /proc_nav/auv_states)."""
        reason = check_odometry(self._limits, msg)
        if reason:
            return self._reject('odometry', reason)
        x = odometry_state(msg)
        x[QUATERNION] = quat_normalize(x[QUATERNION])
        self.x = x
        self.t = t
        self._history.clear()
        self.last_odometry = self.last_imu = self.last_dvl = t
        self._counts['odometry'] += 1
        return True

    def predict_velocity(self, derivative: Callable[[np.ndarray], np.ndarray], t: float, dt: float) -> None:
        """Advance ν by ``dt`` with the model (``derivative(x) -> ẋ``) while the DVL is silent."""
        self.propagate(t)
        xdot = derivative(self.x)
        if np.all(np.isfinite(xdot)):
            self.x[LINEAR_VELOCITY] = self.x[LINEAR_VELOCITY] + xdot[LINEAR_VELOCITY] * dt

    # -- resets ------------------------------------------------------------------------------------------------
    def reset_position(self) -> None:
        """reset_pos: x = y = 0, z from the last depth sample (or 0)."""
        self.x[0] = self.x[1] = 0.0
        self.x[2] = self.last_depth_value if self.last_depth_value is not None else 0.0
        self._history.clear()  # a late DVL sample replays no displacement made before the reset

    def set_pose(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Initial condition from a simulator (geometry_msgs/Pose): pose set, velocities zeroed. The caller checks
        the pose first (proc_control.limits.check_pose); a non-finite one raises ValueError and changes nothing."""
        position, quaternion = np.asarray(position, dtype=float), np.asarray(quaternion, dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion)) and np.linalg.norm(quaternion) > 0):
            raise ValueError(f'set_pose: non-finite pose {position.tolist()}, {quaternion.tolist()}')
        self.x[POSITION] = position
        self.x[QUATERNION] = quat_normalize(quaternion)
        self.x[VELOCITY] = 0.0
        self._history.clear()
