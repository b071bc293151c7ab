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

from proc_control.model.quaternion import quat_mul_floats, rotvec_quat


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


#: Standard normals drawn from the generator at a time. The generator's stream is the same whatever the block size
#: (numpy fills arrays one sample after the other), so a seed gives the same noise as one draw per call.
_BLOCK = 1024


@dataclass(eq=False)
class SensorNoiseModel:
    """Implements sim.sensors.SensorNoise. `imu_dt` (s) is the IMU sample period for the gyro bias walk.

    The σ, `imu_dt` and the fixed biases are read once, at construction (the per-sample paths keep them as plain
    floats); `gyro_bias` is the walking bias, a new array after each IMU sample. The normals come from `rng` in
    blocks (`_BLOCK`): the model is the generator's only user after construction, one thread at a time.
    """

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
    _normals: list[float] = field(default_factory=list, init=False, repr=False)
    _next: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        # plain floats for the per-sample paths: numpy's per-call cost is larger than the arithmetic of a 3-vector
        self._sigmas = (self.attitude_std.tolist(), self.gyro_std.tolist(), self.accel_std.tolist())
        self._walk_std = self.gyro_bias_walk.tolist()
        self._walk_scale = math.sqrt(self.imu_dt)
        self._accel_bias = self.accel_bias.tolist()
        self._dvl = (self.dvl_bias.tolist(), self.dvl_std.tolist())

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

    def _draw(self, n: int) -> list[float]:
        """The next ``n`` standard normals of the generator's stream."""
        i, j = self._next, self._next + n
        if j > len(self._normals):
            self._normals = self._normals[i:] + self.rng.normal(0.0, 1.0, _BLOCK).tolist()
            i, j = 0, n
        self._next = j
        return self._normals[i:j]

    def imu(
        self, q: Sequence[float] | np.ndarray, omega: Sequence[float] | np.ndarray, accel: Sequence[float] | np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noisy (q [w x y z], ω rad/s, specific force m/s²) of one IMU sample."""
        # list(): an array's items as they are (numpy floats), the same values imu_floats unpacks from the array
        q_noisy, w, a = self.imu_floats(list(q), list(omega), list(accel))
        return np.array(q_noisy), np.array(w), np.array(a)

    def imu_floats(
        self, q: Sequence[float], omega: Sequence[float], accel: Sequence[float]
    ) -> tuple[list[float], list[float], list[float]]:
        """`imu` on plain floats (4, 3 and 3 values in, the same out), for the per-sample path."""
        # 12 normals: the 9 of the sample then the 3 of the bias walk (the order of the draws before they were blocks)
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self._draw(12)
        sq, sw, sa = self._sigmas
        # a small rotation in the body frame: η of the perturbation ≈ 1, so q keeps its sign
        qw, qx, qy, qz = quat_mul_floats(q, rotvec_quat(n0 * sq[0], n1 * sq[1], n2 * sq[2]))
        walk, k = self._walk_std, self._walk_scale
        b0, b1, b2 = self.gyro_bias.tolist()
        bias = [b0 + n9 * walk[0] * k, b1 + n10 * walk[1] * k, b2 + n11 * walk[2] * k]
        self.gyro_bias = np.array(bias)
        (w0, w1, w2), (f0, f1, f2), (a0, a1, a2) = omega, accel, self._accel_bias
        w = [w0 + bias[0] + n3 * sw[0], w1 + bias[1] + n4 * sw[1], w2 + bias[2] + n5 * sw[2]]
        a = [f0 + a0 + n6 * sa[0], f1 + a1 + n7 * sa[1], f2 + a2 + n8 * sa[2]]
        # ‖q‖ summed left to right, as numpy's dot of four values (np.linalg.norm)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        return [qw / norm, qx / norm, qy / norm, qz / norm], w, a

    def dvl(self, v: Sequence[float] | np.ndarray) -> np.ndarray:
        """Noisy DVL velocity (m/s)."""
        return np.array(self.dvl_floats(np.asarray(v, dtype=float).tolist()))

    def dvl_floats(self, v: Sequence[float]) -> list[float]:
        """`dvl` on plain floats (3 values)."""
        bias, std = self._dvl
        return [x + b + n * s for x, b, n, s in zip(v, bias, self._draw(3), std, strict=True)]

    def depth(self, d: float) -> float:
        """Noisy depth (m)."""
        return float(d) + self.depth_bias + self._draw(1)[0] * self.depth_std


def noise_from_settings(
    settings: Mapping[str, Any], rates: Any, seed: np.random.SeedSequence | int | None
) -> SensorNoiseModel | None:
    """The scenario's `noise:` mapping (optional `enabled`, then DEFAULTS keys) -> SensorNoiseModel or None.
    `rates.imu` (Hz) sets the gyro bias walk step."""
    if not settings.get('enabled', True):
        return None
    params = {k: v for k, v in settings.items() if k != 'enabled'}
    return SensorNoiseModel.random(np.random.default_rng(seed), imu_rate=float(rates.imu), **params)
