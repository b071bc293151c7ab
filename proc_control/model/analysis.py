"""Open-loop linear study of seed §6: equilibria, linearisation, poles, controllability, observability.

Two operating points of the controller's Euler model (constant volume):
- the trim point: at rest at a given depth (1 m by default), level, with the trim thrust that cancels the net
  buoyancy and its moments, the least-squares (minimum-norm) solution of T·u = g(η);
- the seed's own point (§6.1, ``floating_study``): the plant's floating equilibrium with bounded buoyancy ∇(z) and
  zero thrust. The seed linearised the constant-volume model there (its A has a zero z column), although that model
  is not at rest there (it feels B − W); the same is done here and the residual ẋ = f(x_ss, 0) is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.model.buoyancy import bounded_buoyancy, floating_depth
from proc_control.model.dynamics import g
from proc_control.model.euler import f_euler, jacobians_euler
from proc_control.model.quaternion import quat_from_euler
from proc_control.model.vehicle import ModelError, VehicleModel

ZERO_POLE_TOLERANCE = 1e-9  # |λ| below this (1/s) counts as a pure integrator


@dataclass(frozen=True, eq=False)
class LinearStudy:
    """Result of `linear_study` (arrays in SI units; poles in 1/s)."""

    thruster_matrix: np.ndarray  # 6 × n
    trim_thrust: np.ndarray  # n, N
    equilibrium: np.ndarray  # 12-state Euler
    A: np.ndarray  # 12 × 12
    B: np.ndarray  # 12 × n
    poles: np.ndarray  # complex, sorted by real part
    controllability_rank: int
    observability_rank: int
    floating_equilibrium: np.ndarray | None  # 12-state Euler, or None if the vehicle sinks

    @property
    def zero_poles(self) -> int:
        return int(np.sum(np.abs(self.poles) < ZERO_POLE_TOLERANCE))

    def to_dict(self) -> dict[str, Any]:
        """The `analyze --json` object (keys fixed by the CLI contract)."""
        return {
            'thruster_matrix': self.thruster_matrix.tolist(),
            'trim_thrust': self.trim_thrust.tolist(),
            'equilibrium': self.equilibrium.tolist(),
            'A': self.A.tolist(),
            'B': self.B.tolist(),
            'poles': [[float(p.real), float(p.imag)] for p in self.poles],
            'controllability_rank': self.controllability_rank,
            'observability_rank': self.observability_rank,
            'floating_equilibrium': None if self.floating_equilibrium is None else self.floating_equilibrium.tolist(),
        }


def trim(model: VehicleModel, depth: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(x_eq (12-state Euler, at rest, level, at `depth` m), u_trim (N)) with T·u_trim = g(η) in least squares."""
    x_eq = np.zeros(12)
    x_eq[2] = depth
    g_eq = g(model, quat_from_euler(0.0, 0.0, 0.0))
    u_trim = np.linalg.lstsq(model.T, g_eq, rcond=None)[0]
    return x_eq, u_trim


@dataclass(frozen=True, eq=False)
class LinearPoint:
    """The Euler model linearised at one operating point: x̃̇ = A·x̃ + B·ũ (seed §6.2); SI units, poles in 1/s."""

    name: str  # 'trim' or 'floating'
    equilibrium: np.ndarray  # 12-state Euler x_ss
    thrust: np.ndarray  # n, N: u_ss
    residual: np.ndarray  # 12, f(x_ss, u_ss) of the controller's model (0 at a true equilibrium of that model)
    A: np.ndarray  # 12 × 12
    B: np.ndarray  # 12 × n
    poles: np.ndarray  # complex, sorted by real part
    controllability_rank: int
    observability_rank: int  # with C = I (seed §6.5)

    @property
    def zero_poles(self) -> int:
        return int(np.sum(np.abs(self.poles) < ZERO_POLE_TOLERANCE))

    def to_dict(self) -> dict[str, Any]:
        return {
            'equilibrium': self.equilibrium.tolist(),
            'thrust': self.thrust.tolist(),
            'residual': self.residual.tolist(),
            'A': self.A.tolist(),
            'B': self.B.tolist(),
            'poles': [[float(p.real), float(p.imag)] for p in self.poles],
            'controllability_rank': self.controllability_rank,
            'observability_rank': self.observability_rank,
        }


def linearise(model: VehicleModel, name: str, x_eq: np.ndarray, u_eq: np.ndarray) -> LinearPoint:
    """A, B = ∂f/∂x, ∂f/∂u of the Euler model at (x_eq, u_eq), its poles and its ranks (seed §6.2–6.5)."""
    A, B = jacobians_euler(model, x_eq, u_eq)
    poles = np.linalg.eigvals(A)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    n = A.shape[0]
    ctrb = int(np.linalg.matrix_rank(controllability_matrix(A, B)))
    obsv = int(np.linalg.matrix_rank(observability_matrix(A, np.eye(n))))
    residual = np.asarray(f_euler(model, x_eq, u_eq), dtype=float)
    x, u = np.array(x_eq, dtype=float), np.array(u_eq, dtype=float)
    return LinearPoint(name, x, u, residual, A, B, poles, ctrb, obsv)


def floating_study(model: VehicleModel) -> LinearPoint | None:
    """The seed's point (§6.1): the floating equilibrium with zero thrust, linearised; None if the vehicle sinks."""
    try:
        x_ss = floating_equilibrium(model)
    except ModelError:
        return None
    return linearise(model, 'floating', x_ss, np.zeros(model.n_thrusters))


def controllability_matrix(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """[B, A·B, …, Aⁿ⁻¹·B] (seed §6.4)."""
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def observability_matrix(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """[C; C·A; …; C·Aⁿ⁻¹] (seed §6.5)."""
    blocks = [C]
    for _ in range(A.shape[0] - 1):
        blocks.append(blocks[-1] @ A)
    return np.vstack(blocks)


def floating_equilibrium(model: VehicleModel) -> np.ndarray:
    """Plant at rest with zero thrust and bounded buoyancy (seed §6.1): W = ρ·g·∇(z) and the centre of buoyancy
    straight above the centre of gravity, i.e. the body down direction k ∥ rg − rb. Returns the 12-state Euler
    equilibrium (x = y = ψ = 0). Raises ModelError if the vehicle sinks or rg = rb."""
    z = floating_depth(model)
    arm = np.asarray(model.rg) - np.asarray(model.rb)
    n = float(np.linalg.norm(arm))
    if n < 1e-12:
        raise ModelError('rg = rb: every attitude is an equilibrium')
    k = arm / n  # CG below CB: the stable one of the two solutions
    pitch = -math.asin(max(-1.0, min(1.0, float(k[0]))))
    roll = math.atan2(float(k[1]), float(k[2]))
    x = np.zeros(12)
    x[2:5] = [z, roll, pitch]
    residual = f_euler(model, x, np.zeros(model.n_thrusters), buoyancy=bounded_buoyancy(model))
    if np.max(np.abs(residual)) > 1e-9:
        raise ModelError(f'floating equilibrium not found (residual {np.max(np.abs(residual)):.3g})')
    return x


def linear_study(model: VehicleModel, depth: float = 1.0) -> LinearStudy:
    """Seed §6: trim, linearisation of the Euler model, poles, ranks with C = I, and the plant's floating point."""
    x_eq, u_trim = trim(model, depth)
    residual = f_euler(model, x_eq, u_trim)
    if np.max(np.abs(residual)) > 1e-9:
        raise ModelError(f'trim does not cancel the restoring forces (residual {np.max(np.abs(residual)):.3g})')
    point = linearise(model, 'trim', x_eq, u_trim)
    try:
        floating = floating_equilibrium(model)
    except ModelError:
        floating = None
    return LinearStudy(
        model.T.copy(),
        u_trim,
        x_eq,
        point.A,
        point.B,
        point.poles,
        point.controllability_rank,
        point.observability_rank,
        floating,
    )
