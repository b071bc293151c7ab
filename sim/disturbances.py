"""Environmental disturbances τ_E of the simulation plant (seed §4.15), body-frame generalized force.

As the seed's Simulink model: a sine with a random amplitude, frequency and phase on each of the 6 DOF (waves),
plus on x and y a random drift force: normally distributed samples held for `drift_period` seconds and saturated
between limits that are themselves drawn at random. Everything is drawn from one seeded numpy Generator, so a
seed gives the same τ_E(t) whatever the order or spacing of the calls. The controller never sees these.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class DisturbanceError(ValueError):
    """Bad disturbance settings (unknown key, negative amplitude, empty frequency band)."""


# Defaults: a calm indoor pool (seed §3.1: low disturbance level). Forces in N, moments in N·m, frequencies in Hz.
DEFAULTS: Mapping[str, float] = {
    'force_amplitude': 1.0,  # max sine amplitude on X, Y, Z
    'moment_amplitude': 0.1,  # max sine amplitude on K, M, N
    'frequency_min': 0.05,
    'frequency_max': 0.5,
    'drift_std': 1.0,  # std of the drift samples on X and Y
    'drift_limit': 1.0,  # the saturation limits are drawn in [−limit, 0] and [0, limit]
    'drift_period': 1.0,  # s between drift samples
}

_CHUNK = 256  # drift samples drawn at a time


@dataclass(eq=False)
class Disturbances:
    """τ_E(t) = a ⊙ sin(2π·f·t + φ) + [sat(d_k, lo, hi), 0, 0, 0, 0] with k = floor(t / drift_period)."""

    amplitude: np.ndarray  # 6, N and N·m
    frequency: np.ndarray  # 6, Hz
    phase: np.ndarray  # 6, rad
    drift_low: np.ndarray  # 2, N (≤ 0)
    drift_high: np.ndarray  # 2, N (≥ 0)
    drift_std: float
    drift_period: float
    rng: np.random.Generator = field(repr=False)
    _drift: list[tuple[float, float]] = field(default_factory=list, repr=False)
    _waves: tuple[tuple[float, float, float], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # (a, 2π·f, φ) per DOF as plain floats for `tau_values`, called every plant tick: the arrays are frozen
        # since the values are read once here
        for a in (self.amplitude, self.frequency, self.phase, self.drift_low, self.drift_high):
            a.flags.writeable = False
        omega = (2 * math.pi * self.frequency).tolist()
        self._waves = tuple(zip(self.amplitude.tolist(), omega, self.phase.tolist(), strict=True))

    @classmethod
    def random(cls, rng: np.random.Generator, **settings: float) -> Disturbances:
        """Draw the random parameters from `rng`; `settings` override DEFAULTS."""
        unknown = sorted(set(settings) - set(DEFAULTS))
        if unknown:
            raise DisturbanceError(f'disturbances: unknown setting(s) {unknown}; known: {sorted(DEFAULTS)}')
        s = {**DEFAULTS, **{k: float(v) for k, v in settings.items()}}
        for key, value in s.items():
            if not math.isfinite(value) or value < 0:
                raise DisturbanceError(f'disturbances.{key}: expected a finite number ≥ 0, got {value}')
        if not 0 < s['frequency_min'] <= s['frequency_max']:
            raise DisturbanceError(f'disturbances: need 0 < frequency_min ≤ frequency_max, got {s}')
        if s['drift_period'] <= 0:
            raise DisturbanceError('disturbances.drift_period: must be > 0')
        amax = np.array([s['force_amplitude']] * 3 + [s['moment_amplitude']] * 3)
        return cls(
            amplitude=rng.uniform(0.0, 1.0, 6) * amax,
            frequency=rng.uniform(s['frequency_min'], s['frequency_max'], 6),
            phase=rng.uniform(0.0, 2 * math.pi, 6),
            drift_low=-rng.uniform(0.0, 1.0, 2) * s['drift_limit'],
            drift_high=rng.uniform(0.0, 1.0, 2) * s['drift_limit'],
            drift_std=s['drift_std'],
            drift_period=s['drift_period'],
            rng=rng,
        )

    def _drift_sample(self, k: int) -> tuple[float, float]:
        # Drawn in order, in chunks, so sample k is always the k-th draw of the generator.
        while len(self._drift) <= k:
            d = self.rng.normal(0.0, 1.0, (_CHUNK, 2)) * self.drift_std
            d = np.clip(d, self.drift_low, self.drift_high)
            self._drift.extend((float(a), float(b)) for a, b in d)
        return self._drift[k]

    def tau(self, t: float) -> np.ndarray:
        """τ_E at time t ≥ 0 (s): a new (6,) array, N and N·m in the body frame."""
        return np.array(self.tau_values(t))

    def tau_values(self, t: float) -> list[float]:
        """τ_E at time t ≥ 0 (s) as 6 plain floats (N, N·m): a·sin((2π·f)·t + φ) per DOF, the drift added on X, Y."""
        out = [a * math.sin(w * t + phi) for a, w, phi in self._waves]
        dx, dy = self._drift_sample(max(0, int(t // self.drift_period)))
        out[0] += dx
        out[1] += dy
        return out


def disturbances_from_settings(
    settings: Mapping[str, Any], physics: Any, seed: np.random.SeedSequence | int | None
) -> Disturbances | None:
    """The scenario's `disturbances:` mapping (optional `enabled`, then DEFAULTS keys) -> Disturbances or None.

    `physics` is accepted for the runner's call; the amplitudes are absolute (N, N·m), not scaled by the vehicle.
    """
    del physics
    params = {k: v for k, v in settings.items() if k != 'enabled'}
    if not settings.get('enabled', True):
        return None
    try:
        values = {k: float(v) for k, v in params.items()}
    except (TypeError, ValueError) as exc:
        raise DisturbanceError(f'disturbances: every setting must be a number ({exc})') from None
    return Disturbances.random(np.random.default_rng(seed), **values)
