"""State estimate x = [x y z qw qx qy qz u v w p q r] from IMU + DVL + depth, or from an odometry topic.

A complementary filter, chosen over the seed's EKF because every state is measured directly but for x and y:
- attitude and body rates: the VN-100's own filtered quaternion (normalised) and gyro rates, taken as they come;
- body velocity ν1 = R_dvl · v_dvl (physics.dvl_rotation, ZYX); a sample with any |component| beyond
  limits.dvl_speed (SONIA's rule), a non-finite value or the PD4 invalid code is rejected and counted.
  ``estimation.dvl_gain`` weighs a sample against the current velocity (1 = take it as is);
- position by dead reckoning (seed §6.5): η̇1 = R(q)·ν1 integrated at every sensor sample;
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
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.config import VehicleConfig
from proc_control.limits import check_depth, check_dvl, check_imu, check_odometry
from proc_control.messages.convert import odometry_state, wxyz_from_ros
from proc_control.model.kinematics import rotation_from_euler
from proc_control.model.quaternion import quat_normalize, rotate
from proc_control.model.state import ANGULAR_VELOCITY, LINEAR_VELOCITY, POSITION, QUATERNION, VELOCITY, rest_state

INVALID_DVL_M_S = -32.768  # the PathFinder's −32768 mm/s "no bottom lock" code, once divided by 1000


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
        self.x = rest_state()
        self.t: float | None = None  # time the position was last integrated to
        self.last_imu: float | None = None
        self.last_dvl: float | None = None
        self.last_depth: float | None = None
        self.last_odometry: float | None = None
        self.last_depth_value: float | None = None
        self.last_reason: str | None = None  # why the last rejected sample was rejected
        self._counts = dict.fromkeys(SensorCounters.__dataclass_fields__, 0)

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
            if not all(math.isfinite(c) for c in x[0:10]):  # position, attitude, linear velocity
                self._recover()
            vn = rotate(x[QUATERNION].tolist(), x[LINEAR_VELOCITY].tolist())
            x[0] += vn[0] * dt
            x[1] += vn[1] * dt
            x[2] += vn[2] * dt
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
        if not (0.5 < norm < 1.5 and all(math.isfinite(c) for c in w)):  # declared absent (covariance[0] = -1)
            return self._reject('imu', f'no usable orientation (norm {norm:.3g}) or angular velocity {w}')
        self.propagate(t)
        x = self.x
        if not np.all(np.isfinite(x[QUATERNION])):
            self._recover()
        # keep the hemisphere continuous: q and −q are the same attitude
        sign = -1.0 if q[0] * x[3] + q[1] * x[4] + q[2] * x[5] + q[3] * x[6] < 0 else 1.0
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
        self.propagate(t)
        r, k, x = self._r_dvl_rows, self._k_dvl, self.x
        if not np.all(np.isfinite(x[LINEAR_VELOCITY])):
            self._recover()
            k = 1.0  # nothing to weigh the sample against
        for i in range(3):
            body = r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2]
            x[7 + i] += k * (body - x[7 + i])
        self.last_dvl = t
        self._counts['dvl'] += 1
        return True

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

    def set_pose(self, position: np.ndarray, quaternion: np.ndarray) -> None:
        """Initial condition from a simulator (geometry_msgs/Pose): pose set, velocities zeroed. The caller checks
        the pose first (proc_control.limits.check_pose); a non-finite one raises ValueError and changes nothing."""
        position, quaternion = np.asarray(position, dtype=float), np.asarray(quaternion, dtype=float)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion)) and np.linalg.norm(quaternion) > 0):
            raise ValueError(f'set_pose: non-finite pose {position.tolist()}, {quaternion.tolist()}')
        self.x[POSITION] = position
        self.x[QUATERNION] = quat_normalize(quaternion)
        self.x[VELOCITY] = 0.0
