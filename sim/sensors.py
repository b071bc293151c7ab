"""Sensor emulation: the plant's true state as the messages of SONIA's real sensors, on their topics.

- IMU (VN-100, sensor_msgs/Imu): orientation = the body's attitude in NED, (x, y, z, w) on the message;
  angular_velocity = body rates p, q, r (rad/s); linear_acceleration = specific force in the body frame,
  f = ν̇1 + ω × ν1 − R(q)ᵀ·[0, 0, g] (m/s², so −g on z at rest, z down), with ν̇1 from consecutive plant states.
- DVL (PathFinder, sonia_common/BodyVelocityDVL): bottom-track velocity (over ground) in the DVL's own frame,
  v_dvl = R_dvlᵀ·ν1, the inverse of the control node's R_dvl·v_dvl (physics.dvl_rotation: SONIA's ZYX angles,
  z angle first). The DVL is taken at the body origin (the configuration has no DVL lever arm). The beam
  velocities velocity1..4 and eVelBtm are left at 0.
- Depth (ISD4000, std_msgs/Float32): the depth of the sensor itself, z + (R(q)·r_depth)_z with r_depth =
  physics.depth_pose, so the node must remove the lever arm.

Noise (sim.noise) is applied to the true values before the messages are built; without a noise model the
messages carry the exact values. Emission times are plant ticks (``Rates.divider``), so a run is deterministic.
"""

from __future__ import annotations

import heapq
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from proc_control.config import VehicleConfig
from proc_control.estimation import dvl_rotation
from proc_control.messages.bus import Bus
from proc_control.messages.convert import ros_quat_fields
from proc_control.messages.topics import TopicMap
from proc_control.model.state import LINEAR_VELOCITY, POSE
from sim.plant_effects import SensorEffects

IMU_FRAME = 'imu'
DVL_FRAME = 'dvl'


class SensorNoise(Protocol):
    """What the emulation needs of a noise model (sim.noise): each returns new noisy values."""

    def imu(self, q: np.ndarray, omega: np.ndarray, accel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...

    def dvl(self, v: np.ndarray) -> np.ndarray: ...

    def depth(self, d: float) -> float: ...


@runtime_checkable
class FloatSensorNoise(Protocol):
    """A noise model's plain-float forms of ``imu`` and ``dvl`` (sim.noise.SensorNoiseModel has them), used by the
    per-sample path; a SensorNoise without them is adapted (:class:`_ArrayNoise`)."""

    def imu_floats(
        self, q: Sequence[float], omega: Sequence[float], accel: Sequence[float]
    ) -> tuple[Sequence[float], Sequence[float], Sequence[float]]: ...

    def dvl_floats(self, v: Sequence[float]) -> Sequence[float]: ...

    def depth(self, d: float) -> float: ...


class _ArrayNoise:
    """A SensorNoise of array methods seen through FloatSensorNoise."""

    def __init__(self, noise: SensorNoise) -> None:
        self.noise = noise

    def imu_floats(
        self, q: Sequence[float], omega: Sequence[float], accel: Sequence[float]
    ) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        qn, w, a = self.noise.imu(np.array(q), np.array(omega), np.array(accel))
        return np.asarray(qn, dtype=float).tolist(), np.asarray(w, dtype=float).tolist(), np.asarray(a).tolist()

    def dvl_floats(self, v: Sequence[float]) -> Sequence[float]:
        return np.asarray(self.noise.dvl(np.array(v)), dtype=float).tolist()

    def depth(self, d: float) -> float:
        return self.noise.depth(d)


def imu_values(x: np.ndarray, x_prev: np.ndarray | None, dt: float, g: float) -> tuple[np.ndarray, ...]:
    """(q [w x y z], ω (rad/s), specific force (m/s²)) of the true state ``x``; ``x_prev`` one tick before."""
    prev = None if x_prev is None else np.asarray(x_prev, dtype=float).tolist()
    q, omega, accel = imu_floats(np.asarray(x, dtype=float).tolist(), prev, dt, g)
    return np.array(q), np.array(omega), np.array(accel)


def imu_floats(
    xs: Sequence[float], prev: Sequence[float] | None, dt: float, g: float
) -> tuple[list[float], list[float], list[float]]:
    """`imu_values` of the state's 13 plain floats ``xs`` (``prev``: one tick before, or None), as plain floats."""
    _, _, _, qw, qx, qy, qz, u, v, w, p, q, r = xs
    if prev is None or dt <= 0:
        du = dv = dw = 0.0
    else:
        du, dv, dw = (u - prev[7]) / dt, (v - prev[8]) / dt, (w - prev[9]) / dt
    # R(q)ᵀ·[0, 0, g] is g times the third row of R(q) (plain floats: this runs at the IMU rate)
    gx, gy, gz = g * 2.0 * (qx * qz - qw * qy), g * 2.0 * (qy * qz + qw * qx), g * (1.0 - 2.0 * (qx * qx + qy * qy))
    accel = [du + q * w - r * v - gx, dv + r * u - p * w - gy, dw + p * v - q * u - gz]
    return [qw, qx, qy, qz], [p, q, r], accel


def dvl_values(x: np.ndarray, r_dvl: np.ndarray) -> np.ndarray:
    """Body velocity ν1 of ``x`` expressed in the DVL frame: R_dvlᵀ·ν1 (m/s)."""
    return r_dvl.T @ np.asarray(x[LINEAR_VELOCITY], dtype=float)


def depth_value(x: np.ndarray, depth_pose: np.ndarray) -> float:
    """Depth (m, positive down) of the sensor at ``depth_pose`` (body frame) on the vehicle in state ``x``."""
    _, _, z, qw, qx, qy, qz = np.asarray(x[POSE], dtype=float).tolist()
    rx, ry, rz = np.asarray(depth_pose, dtype=float).tolist()
    # z + (R(q)·r)_z with the third row of R(q)
    return z + 2.0 * (qx * qz - qw * qy) * rx + 2.0 * (qy * qz + qw * qx) * ry + (1.0 - 2.0 * (qx * qx + qy * qy)) * rz


class SensorImperfections:
    """A scenario's ``plant.sensors`` applied to the values a sensor is about to send (the one implementation for
    ``sim run`` / ``run --sim``, through EmulatedSensors, and for ``sim hil``, whose emulators encode the values
    into bytes): gyro bias random walk, DVL outliers and dropouts, depth offset; ``latency(sensor)`` in s.
    ``rng`` is the effects' own generator (the seed's third child), drawn in the order the calls are made."""

    def __init__(self, effects: SensorEffects, rng: np.random.Generator) -> None:
        self.effects = effects
        self.rng = rng
        self.gyro_bias = np.zeros(3)
        self.dropped = 0  # DVL messages dropped by plant.sensors.dvl.dropout
        self.outliers = 0

    def latency(self, sensor: str) -> float:
        """plant.sensors.<sensor>.latency (s) for 'imu', 'dvl' or 'depth'."""
        fx = self.effects
        return {'imu': fx.imu_latency, 'dvl': fx.dvl_latency, 'depth': fx.depth_latency}[sensor]

    def gyro(self, omega: Sequence[float] | np.ndarray, dt: float) -> Sequence[float] | np.ndarray:
        """``omega`` plus the bias, which first walks for ``dt`` s (``omega`` as it is without a walk)."""
        walk = self.effects.gyro_bias_walk
        if not walk:
            return omega
        self.gyro_bias = self.gyro_bias + self.rng.normal(0.0, walk * np.sqrt(dt), 3)
        return omega + self.gyro_bias

    def dvl(self, v: np.ndarray) -> np.ndarray:
        """``v`` (m/s, DVL frame), an outlier of ± ``dvl.outlier`` on each axis at ``dvl.outlier_rate``."""
        fx = self.effects
        if fx.dvl_outlier_rate and self.rng.random() < fx.dvl_outlier_rate:
            v = v + self.rng.choice([-1.0, 1.0], 3) * fx.dvl_outlier
            self.outliers += 1
        return v

    def dvl_dropped(self) -> bool:
        """Whether this DVL ensemble is not sent (``dvl.dropout``), counted."""
        p = self.effects.dvl_dropout
        if p and self.rng.random() < p:
            self.dropped += 1
            return True
        return False

    def depth(self, d: float) -> float:
        return d + self.effects.depth_offset


@dataclass(frozen=True)
class SensorCounts:
    """Messages published per emulated sensor."""

    imu: int
    dvl: int
    depth: int


class EmulatedSensors:
    """Publishes the three sensors' messages on the bus at their rates; call ``tick`` after every plant step."""

    def __init__(
        self,
        cfg: VehicleConfig,
        bus: Bus,
        topics: TopicMap,
        dividers: tuple[int, int, int],
        plant_dt: float,
        noise: SensorNoise | None = None,
        effects: SensorEffects | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        """``effects`` (sim.plant_effects, a scenario's plant.sensors) with their own generator ``rng``: latency,
        DVL dropouts and outliers, depth offset, gyro bias random walk; None: the sensors answer at once."""
        if any(d < 1 for d in dividers):
            raise ValueError(f'sensor dividers must be >= 1 plant tick, got {dividers}')
        self.types = bus.types
        self._g = cfg.physics.g
        self._r_dvl = dvl_rotation(cfg)
        self._depth_pose = np.array(cfg.physics.depth_pose, dtype=float)
        self._div_imu, self._div_dvl, self._div_depth = dividers
        self._dt = float(plant_dt)
        self._noise: FloatSensorNoise | None = (
            None if noise is None else noise if isinstance(noise, FloatSensorNoise) else _ArrayNoise(noise)
        )
        self._imu = bus.advertise(topics.name('imu'), topics['imu'].typename)
        self._dvl = bus.advertise(topics.name('dvl'), topics['dvl'].typename)
        self._depth = bus.advertise(topics.name('depth'), topics['depth'].typename)
        self._counts = [0, 0, 0]
        self._seq = 0
        self._fx = (
            SensorImperfections(effects, rng if rng is not None else np.random.default_rng(0))
            if effects is not None and effects.active
            else None
        )
        fx = self._fx
        self._delay = (
            (0, 0, 0) if fx is None else tuple(round(fx.latency(name) / plant_dt) for name in ('imu', 'dvl', 'depth'))
        )
        self._pending: list[tuple[int, int, Any, Any]] = []  # (due tick, order, publisher, message), a heap
        self._order = 0
        # Message classes looked up once: building messages at 140 Hz is a large share of a run's time.
        T = bus.types
        self._Imu, self._Dvl = T.cls(topics['imu'].typename), T.cls(topics['dvl'].typename)
        self._Float32 = T.cls(topics['depth'].typename)
        self._Header, self._Time = T.cls('std_msgs/Header'), T.cls('builtin_interfaces/Time')
        self._Quaternion, self._Vector3 = T.cls('geometry_msgs/Quaternion'), T.cls('geometry_msgs/Vector3')

    @property
    def counts(self) -> SensorCounts:
        return SensorCounts(*self._counts)

    @property
    def dropped(self) -> int:
        """DVL messages dropped by plant.sensors.dvl.dropout."""
        return 0 if self._fx is None else self._fx.dropped

    @property
    def outliers(self) -> int:
        return 0 if self._fx is None else self._fx.outliers

    def tick(self, k: int, t: float, x: np.ndarray, x_prev: np.ndarray | None) -> None:
        """Plant tick number ``k`` at time ``t`` (s) with true state ``x``: emit the sensors due at this tick."""
        while self._pending and self._pending[0][0] <= k:  # measured earlier, arriving now (latency)
            _, _, publisher, msg = heapq.heappop(self._pending)
            publisher.publish(msg)
        if k % self._div_imu == 0:
            self._send(k, 0, self._imu, self.imu_message(t, x, x_prev))
            self._counts[0] += 1
        if k % self._div_dvl == 0:
            msg = self.dvl_message(t, x)
            self._counts[1] += 1
            if not (self._fx is not None and self._fx.dvl_dropped()):
                self._send(k, 1, self._dvl, msg)
        if k % self._div_depth == 0:
            self._send(k, 2, self._depth, self.depth_message(x))
            self._counts[2] += 1

    def _send(self, k: int, sensor: int, publisher: Any, msg: Any) -> None:
        delay = self._delay[sensor]
        if delay == 0:
            publisher.publish(msg)
            return
        self._order += 1
        heapq.heappush(self._pending, (k + delay, self._order, publisher, msg))

    def _header(self, t: float, frame: str, seq: int = 0) -> Any:
        ns = round(t * 1e9)
        return self._Header(
            seq=seq, stamp=self._Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame
        )

    def imu_message(self, t: float, x: np.ndarray, x_prev: np.ndarray | None) -> Any:
        q: Sequence[float]
        omega: Sequence[float] | np.ndarray  # plain floats, or an array once the gyro bias walks
        accel: Sequence[float]
        q, omega, accel = imu_floats(x.tolist(), None if x_prev is None else x_prev.tolist(), self._dt, self._g)
        if self._noise is not None:
            q, omega, accel = self._noise.imu_floats(q, omega, accel)
        if self._fx is not None:
            omega = self._fx.gyro(omega, self._dt * self._div_imu)
        self._seq += 1
        V, z9 = self._Vector3, np.zeros(9)
        return self._Imu(
            header=self._header(t, IMU_FRAME, self._seq),
            orientation=self._Quaternion(**ros_quat_fields(q)),
            orientation_covariance=z9,
            angular_velocity=V(x=float(omega[0]), y=float(omega[1]), z=float(omega[2])),
            angular_velocity_covariance=z9.copy(),
            linear_acceleration=V(x=float(accel[0]), y=float(accel[1]), z=float(accel[2])),
            linear_acceleration_covariance=z9.copy(),
        )

    def dvl_message(self, t: float, x: np.ndarray) -> Any:
        v: Any = dvl_values(x, self._r_dvl)
        if self._noise is not None:
            v = self._noise.dvl_floats(v.tolist())
        if self._fx is not None:
            v = self._fx.dvl(v)
        return self._Dvl(
            header=self._header(t, DVL_FRAME),
            xVelBtm=float(v[0]),
            yVelBtm=float(v[1]),
            zVelBtm=float(v[2]),
            eVelBtm=0.0,
            velocity1=0.0,
            velocity2=0.0,
            velocity3=0.0,
            velocity4=0.0,
        )

    def depth_message(self, x: np.ndarray) -> Any:
        d = depth_value(x, self._depth_pose)
        if self._noise is not None:
            d = self._noise.depth(d)
        if self._fx is not None:
            d = self._fx.depth(d)
        # rounded to float32 as on the wire: the node sees in simulation exactly what it sees replaying the bag
        return self._Float32(data=float(np.float32(d)))
