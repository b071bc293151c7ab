"""The simulation plant: the quaternion Fossen model with bounded buoyancy, τ_E disturbances and a current.

    M·ν̇_r + C(ν_r)·ν_r + D(ν_r)·ν_r + g_b(q, z) = T·u + τ_E(t)      (seed §4.7, §4.15)

integrated with `proc_control.model.rk4_step` (its plain-float form `rk4_floats`). Never used by the controller:
the controller's model keeps the volume constant and knows nothing of τ_E or the current.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from proc_control.model import VehicleModel
from proc_control.model.buoyancy import hull_buoyancy
from proc_control.model.dynamics import rk4_floats
from proc_control.model.state import N_STATES, QUATERNION
from sim.disturbances import Disturbances


class PlantError(ValueError):
    """A bad thrust vector, time step or initial state given to the plant."""


class Plant:
    """Keeps the true state x (13, NED, quaternion scalar first) and time t (s); `step(u, dt)` advances both.

    `physics` (proc_control.config.Physics) gives the hull's ρ, g, ∇ and height H for the bounded buoyancy
    ρ·g·∇(z) (seed §4.11); with `bounded_buoyancy=False` the buoyancy is the model's constant B. τ_E(t) is held
    over each step at its mid-point value; `current_ned` (m/s) is a constant current.
    """

    def __init__(
        self,
        model: VehicleModel,
        physics: Any,
        x0: Sequence[float] | np.ndarray,
        disturbances: Disturbances | None = None,
        current_ned: Sequence[float] | np.ndarray | None = None,
        bounded_buoyancy: bool = True,
        t0: float = 0.0,
    ) -> None:
        x = np.array(x0, dtype=float)
        if x.shape != (N_STATES,) or not np.all(np.isfinite(x)):
            raise PlantError(f'x0: expected 13 finite values, got {np.shape(x0)}')
        n = float(np.linalg.norm(x[QUATERNION]))
        if n < 1e-9:
            raise PlantError('x0: zero quaternion')
        x[QUATERNION] /= n
        self.model = model
        self.disturbances = disturbances
        self.current_ned = None
        if current_ned is not None:
            c = np.array(current_ned, dtype=float)
            if c.shape != (3,) or not np.all(np.isfinite(c)):
                raise PlantError(f'current_ned: expected 3 finite values (m/s), got {np.shape(current_ned)}')
            self.current_ned = c if np.any(c) else None
        self._current = None if self.current_ned is None else self.current_ned.tolist()
        self._buoyancy: Any = None
        if bounded_buoyancy:
            self._buoyancy = hull_buoyancy(
                float(physics.rho) * float(physics.g), float(physics.volume), float(physics.sub_height)
            )
        self._xs: list[float] = x.tolist()  # the state as plain floats: what rk4_floats reads and returns
        self._t = float(t0)
        self._tau_e: list[float] | None = None
        # T·u of the last thrust vector, keyed by its shape and bytes: the node's command changes at the control
        # rate, the plant steps at its own (10 ticks per command at 100 Hz), so most steps reuse it
        self._u_key: tuple[tuple[int, ...], bytes] | None = None
        self._tau_u: list[float] = []

    @property
    def last_disturbance(self) -> np.ndarray:
        """τ_E applied over the last step (N, N·m): a new (6,) array, zeros before the first step."""
        return np.zeros(6) if self._tau_e is None else np.array(self._tau_e)

    @property
    def state(self) -> np.ndarray:
        """A copy of the true state."""
        return np.array(self._xs)

    def values(self) -> list[float]:
        """A copy of the true state as 13 plain floats."""
        return self._xs.copy()

    @property
    def t(self) -> float:
        return self._t

    def buoyancy(self, z: float | None = None) -> float:
        """Buoyant force (N) at depth z (default: the current depth)."""
        if self._buoyancy is None:
            return self.model.B
        return self._buoyancy(self._xs[2] if z is None else z)

    def step(self, u: Sequence[float] | np.ndarray, dt: float) -> np.ndarray:
        """Advance by dt (s) with thrusts u (N, held); returns a copy of the new state."""
        self.advance(u, dt)
        return self.state

    def advance(self, u: Sequence[float] | np.ndarray, dt: float) -> None:
        """`step` without building the returned copy (the plant loop reads the state once, after its checks)."""
        ua = np.asarray(u, dtype=float)
        key = (ua.shape, ua.tobytes())
        if key != self._u_key:
            if ua.shape != (self.model.n_thrusters,) or not np.isfinite(ua).all():
                raise PlantError(
                    f'u: expected {self.model.n_thrusters} finite thrusts (N), got {np.asarray(u).tolist()}'
                )
            self._u_key, self._tau_u = key, (self.model.T @ ua).tolist()  # generalized_force: τ = T·u + τ_E
        if not (math.isfinite(dt) and dt > 0):
            raise PlantError(f'dt: expected a positive time step (s), got {dt}')
        # rk4_step's arithmetic on plain floats, without converting and checking the plant's own values again
        tau = self._tau_u
        if self.disturbances is not None:
            tau_e = self._tau_e = self.disturbances.tau_values(self._t + 0.5 * dt)
            tau = [a + b for a, b in zip(tau, tau_e, strict=True)]
        self._xs = rk4_floats(self.model, self._xs, tau, dt, self._buoyancy, self._current)
        self._t += dt
