"""Sensor noise models of the simulator: gaussian white noise plus a bias per sensor, from a seeded Generator.

- IMU: attitude error as a small random rotation (per axis σ, rad) applied in the body frame, gyro
  ω + b_g + n (b_g drawn once, then a random walk), accelerometer f + b_a + n.
- DVL: ν1 + b + n (m/s, in the DVL frame). Depth: d + b + n (m).

The default σ are typical datasheet orders of magnitude for a VN-100, a PathFinder DVL and an ISD4000 — not
measurements of SONIA's units. Each method returns new values; the model's own state (generator, gyro bias)
advances with every call, so a seed and the same call sequence give the same noise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from proc_control.model.quaternion import quat_from_rotvec, quat_mul


class NoiseError(ValueError):
    """Bad noise settings (unknown key, negative σ, wrong length)."""


DEFAULTS: Mapping[str, float | tuple[float, float, float]] = {
    'attitude_std': (0.002, 0.002, 0.005),  # rad about body x, y, z (heading is the least accurate)
    'gyro_std': 0.002,  # rad/s per sample
    'gyro_bias_std': 0.0005,  # rad/s, initial bias
    'gyro_bias_walk': 1e-4,  # rad/s/√s, bias random walk
    'accel_std': 0.02,  # m/s² per sample
    'accel_bias_std': 0.01,  # m/s²
    'dvl_std': 0.005,  # m/s per sample
    'dvl_bias_std': 0.001,  # m/s
    'depth_std': 0.005,  # m per sample
    'depth_bias_std': 0.002,  # m
}


def _sigma(name: str, value: Any, length: int) -> np.ndarray:
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), (length,)).copy()
    except ValueError:
        raise NoiseError(f'noise.{name}: expected a number or {length} numbers, got {value!r}') from None
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise NoiseError(f'noise.{name}: expected finite values ≥ 0, got {a.tolist()}')
    return a


@dataclass(eq=False)
class SensorNoiseModel:
    """Implements sim.sensors.SensorNoise. `imu_dt` (s) is the IMU sample period for the gyro bias walk."""

    rng: np.random.Generator = field(repr=False)
    attitude_std: np.ndarray
    gyro_std: np.ndarray
    gyro_bias_walk: np.ndarray
    accel_std: np.ndarray
    dvl_std: np.ndarray
    depth_std: float
    imu_dt: float
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    dvl_bias: np.ndarray
    depth_bias: float

    @classmethod
    def random(cls, rng: np.random.Generator, imu_rate: float = 100.0, **settings: Any) -> SensorNoiseModel:
        """Draw the biases from `rng`; `settings` override DEFAULTS (a number, or 3 per-axis values)."""
        unknown = sorted(set(settings) - set(DEFAULTS))
        if unknown:
            raise NoiseError(f'noise: unknown setting(s) {unknown}; known: {sorted(DEFAULTS)}')
        if not (math.isfinite(imu_rate) and imu_rate > 0):
            raise NoiseError(f'noise: IMU rate must be > 0 Hz, got {imu_rate}')
        s = {**DEFAULTS, **settings}
        v = {k: _sigma(k, s[k], 1 if k.startswith('depth') else 3) for k in DEFAULTS}
        return cls(
            rng=rng,
            attitude_std=v['attitude_std'],
            gyro_std=v['gyro_std'],
            gyro_bias_walk=v['gyro_bias_walk'],
            accel_std=v['accel_std'],
            dvl_std=v['dvl_std'],
            depth_std=float(v['depth_std'][0]),
            imu_dt=1.0 / imu_rate,
            gyro_bias=rng.normal(0.0, 1.0, 3) * v['gyro_bias_std'],
            accel_bias=rng.normal(0.0, 1.0, 3) * v['accel_bias_std'],
            dvl_bias=rng.normal(0.0, 1.0, 3) * v['dvl_bias_std'],
            depth_bias=float(rng.normal(0.0, 1.0) * v['depth_bias_std'][0]),
        )

    def imu(
        self, q: Sequence[float] | np.ndarray, omega: Sequence[float] | np.ndarray, accel: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy (q [w x y z], ω rad/s, specific force m/s²) of one IMU sample."""
        # one draw of 12: the same numbers as the 9 of the sample then the 3 of the bias walk, drawn apart
        n = self.rng.normal(0.0, 1.0, 12)
        # a small rotation in the body frame: η of the perturbation ≈ 1, so q keeps its sign
        q_noisy = quat_mul(np.asarray(q, dtype=float), quat_from_rotvec(n[:3] * self.attitude_std))
        self.gyro_bias = self.gyro_bias + n[9:] * self.gyro_bias_walk * math.sqrt(self.imu_dt)
        w = np.asarray(omega, dtype=float) + self.gyro_bias + n[3:6] * self.gyro_std
        a = np.asarray(accel, dtype=float) + self.accel_bias + n[6:9] * self.accel_std
        return q_noisy / np.linalg.norm(q_noisy), w, a

    def dvl(self, v: Sequence[float] | np.ndarray) -> np.ndarray:
        """Noisy DVL velocity (m/s)."""
        return np.asarray(v, dtype=float) + self.dvl_bias + self.rng.normal(0.0, 1.0, 3) * self.dvl_std

    def depth(self, d: float) -> float:
        """Noisy depth (m)."""
        return float(d) + self.depth_bias + float(self.rng.normal(0.0, 1.0)) * self.depth_std


def noise_from_settings(
    settings: Mapping[str, Any], rates: Any, seed: np.random.SeedSequence | int | None
) -> SensorNoiseModel | None:
    """The scenario's `noise:` mapping (optional `enabled`, then DEFAULTS keys) -> SensorNoiseModel or None.
    `rates.imu` (Hz) sets the gyro bias walk step."""
    if not settings.get('enabled', True):
        return None
    params = {k: v for k, v in settings.items() if k != 'enabled'}
    return SensorNoiseModel.random(np.random.default_rng(seed), imu_rate=float(rates.imu), **params)
