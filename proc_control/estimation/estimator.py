"""State estimate x = [x y z qw qx qy qz u v w p q r] from IMU + DVL + depth, or from an odometry topic.

A complementary filter, chosen over the seed's EKF because every state is measured directly but for x and y:
- attitude and body rates: the VN-100's own filtered quaternion (normalised) and gyro rates, taken as they come;
- body velocity ν1 = R_dvl · v_dvl (physics.dvl_rotation, ZYX); a sample with any |component| ≥ safety.dvl_max_speed
  (SONIA's rule), a non-finite value or the PD4 invalid code is rejected and counted. ``estimation.dvl_gain`` weighs a
  sample against the current velocity (1 = take it as is);
- position by dead reckoning (seed §6.5): η̇1 = R(q)·ν1 integrated at every sensor sample;
- depth: z ← z + k·(z_meas − z) with k = ``estimation.depth_gain``, z_meas = depth − (R(q)·depth_pose)_z so the
  sensor's lever arm is removed.
When the DVL is silent the node may feed a model-predicted velocity with ``predict_velocity`` (seed §9: hold on
the model for a while, then neutral thrust).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.config import VehicleConfig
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


class StateEstimator:
    """Complementary filter over the three sensors; times are the bus clock's seconds."""

    def __init__(self, cfg: VehicleConfig) -> None:
        ph = cfg.physics
        self._r_dvl_rows = dvl_rotation(cfg).tolist()  # lists: a per-sample 3 × 3 product in floats
        self._depth_pose = tuple(float(c) for c in ph.depth_pose)
        self._dvl_max = cfg.safety.dvl_max_speed
        self._k_depth = cfg.estimation.depth_gain
        self._k_dvl = cfg.estimation.dvl_gain
        self.x = rest_state()
        self.t: float | None = None  # time the position was last integrated to
        self.last_imu: float | None = None
        self.last_dvl: float | None = None
        self.last_depth: float | None = None
        self.last_odometry: float | None = None
        self.last_depth_value: float | None = None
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
            vn = rotate(x[QUATERNION].tolist(), x[LINEAR_VELOCITY].tolist())
            x[0] += vn[0] * dt
            x[1] += vn[1] * dt
            x[2] += vn[2] * dt
        if self.t is None or t > self.t:
            self.t = t

    # -- sensors ---------------------------------------------------------------------------------------------
    def on_imu(self, msg: Any, t: float) -> bool:
        av = msg.angular_velocity
        q = wxyz_from_ros(msg.orientation)
        w = (float(av.x), float(av.y), float(av.z))
        norm = math.sqrt(sum(c * c for c in q))
        if not all(math.isfinite(c) for c in (*q, *w)) or not 0.5 < norm < 1.5:
            self._counts['rejected_imu'] += 1
            return False
        self.propagate(t)
        x = self.x
        # keep the hemisphere continuous: q and −q are the same attitude
        sign = -1.0 if q[0] * x[3] + q[1] * x[4] + q[2] * x[5] + q[3] * x[6] < 0 else 1.0
        x[QUATERNION] = [sign * c / norm for c in q]
        x[ANGULAR_VELOCITY] = w
        self.last_imu = t
        self._counts['imu'] += 1
        return True

    def on_dvl(self, msg: Any, t: float) -> bool:
        v = (float(msg.xVelBtm), float(msg.yVelBtm), float(msg.zVelBtm))
        if not all(math.isfinite(c) and abs(c) < self._dvl_max and abs(c - INVALID_DVL_M_S) > 1e-6 for c in v):
            self._counts['rejected_dvl'] += 1
            return False
        self.propagate(t)
        r, k, x = self._r_dvl_rows, self._k_dvl, self.x
        for i in range(3):
            body = r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2]
            x[7 + i] += k * (body - x[7 + i])
        self.last_dvl = t
        self._counts['dvl'] += 1
        return True

    def on_depth(self, msg: Any, t: float) -> bool:
        d = float(msg.data)
        if not math.isfinite(d) or d < -1.0 or d > 1000.0:
            self._counts['rejected_depth'] += 1
            return False
        self.propagate(t)
        z_meas = d - rotate(self.x[QUATERNION].tolist(), self._depth_pose)[2]
        first = self.last_depth is None
        self.x[2] = z_meas if first else self.x[2] + self._k_depth * (z_meas - self.x[2])
        self.last_depth = t
        self.last_depth_value = z_meas
        self._counts['depth'] += 1
        return True

    def on_odometry(self, msg: Any, t: float) -> bool:
        """nav_msgs/Odometry as the whole state: pose in NED, twist in the body frame (as /proc_nav/auv_states)."""
        x = odometry_state(msg)
        norm = float(np.linalg.norm(x[QUATERNION]))
        if not np.all(np.isfinite(x)) or not 0.5 < norm < 1.5:
            self._counts['rejected_imu'] += 1
            return False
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
        """Initial condition from a simulator (geometry_msgs/Pose): pose set, velocities zeroed."""
        self.x[POSITION] = position
        self.x[QUATERNION] = quat_normalize(quaternion)
        self.x[VELOCITY] = 0.0
