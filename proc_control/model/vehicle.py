"""The vehicle's constant matrices: M = M_RB + M_A, the thruster matrix T, weight and buoyancy (seed §4.8–4.14).

`VehicleModel.from_physics(cfg.physics)` computes everything once; the model is frozen and shared read-only by
the controller, the estimator and the simulator. It only needs an object with the attributes of
`proc_control.config.Physics` (duck typing keeps `proc_control.model` free of project imports).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from proc_control.model.kinematics import skew
from proc_control.model.quaternion import quat_from_euler, rotation_matrix


class ModelError(ValueError):
    """Physical constants or a state/input given to the model are invalid (shape, sign, non-finite)."""


def _frozen(a: Any) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def M_RB(m: float, I_b: np.ndarray, rg: np.ndarray) -> np.ndarray:
    """Rigid-body inertia about the body origin, [[m·I3, −m·S(rg)], [m·S(rg), I_b]] (seed §4.8, Fossen 2011 eq. 3.44).

    m in kg, I_b (3 × 3, kg·m²) as given by SONIA (SolidWorks), rg in m.
    """
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:] = -m * skew(rg)
    out[3:, :3] = m * skew(rg)
    out[3:, 3:] = I_b
    return out


def M_A(added_mass: np.ndarray) -> np.ndarray:
    """Added mass, −diag(X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ) with SNAME (negative) derivatives, couplings neglected
    (seed §4.8, Fossen 2011 eq. 6.40)."""
    return -np.diag(np.asarray(added_mass, dtype=float))


def thruster_column(position: Sequence[float], angles_deg: Sequence[float], rg: Sequence[float]) -> np.ndarray:
    """One column of T: [F; (d − rg) × F] for a unit thrust (seed §4.14, SONIA's ThrusterVector.m).

    The thruster's attitude is eul2quat(deg2rad(angles), 'ZYX'): about z by angles[0], then y by angles[1], then
    x by angles[2]; the reaction on the hull is F = −R(q)·[0 0 1]ᵀ. The arm is taken from the centre of gravity,
    exactly as SONIA computes it.

    Sign of a positive thrust, body frame z down: with auv8.yaml's rows T5/T7 (0°) lift the hull (Fz = −1) and T6/T8
    (180°) push it down, as SONIA's ThrusterVector.m gives and AUV8 flies. The seed's B (§6.2) has T5–T8 the other
    way: it was built from its January-2021 symbolic thruster matrix; vehicle auv8_2021 (T5–T8 turned 180°) gives it.
    """
    yaw, pitch, roll = np.deg2rad(np.asarray(angles_deg, dtype=float)).tolist()
    force = -rotation_matrix(quat_from_euler(roll, pitch, yaw)) @ np.array([0.0, 0.0, 1.0])
    force[np.abs(force) < 1e-15] = 0.0  # cos(90°) round-off: keep horizontal thrusters exactly horizontal
    arm = np.asarray(position, dtype=float) - np.asarray(rg, dtype=float)
    return np.concatenate([force, np.cross(arm, force)])


def thruster_matrix(physics: Any) -> np.ndarray:
    """T (6 × n): τ = T·u with u in N commanded; rows Fx Fy Fz (N) Mx My Mz (N·m), columns T1..Tn (seed §4.14),
    each column times the thruster's ``physics.thrust_scale`` (force per newton commanded; none: 1)."""
    cols = [thruster_column(t.position, t.angles_deg, physics.rg) for t in physics.thrusters]
    if not cols:
        raise ModelError('physics.thrusters: no thruster')
    T = np.column_stack(cols)
    scale = getattr(physics, 'thrust_scale', None)
    if scale is None:
        return T
    s = np.asarray(scale, dtype=float)
    if s.shape != (T.shape[1],) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ModelError(f'physics.thrust_scale: expected {T.shape[1]} finite positive scales, got {s.tolist()}')
    scaled: np.ndarray = T * s
    return scaled


class HotConstants(NamedTuple):
    """Plain-float copies of the model's constants for the per-call paths (`dynamics.nu_dot`, the Jacobians), where
    numpy's call overhead dominates at this size. Matrices are flattened row-major; units as in `VehicleModel`.

    `nu_dot` unpacks the tuple by position (it is called four times per RK4 step; reading ten attributes costs
    ~0.1 µs more per call), so the field order is part of the contract: append new fields at the end.
    """

    m: float  # mass (kg)
    rg: tuple[float, float, float]  # centre of gravity in the body frame (m)
    I_b: tuple[float, ...]  # inertia about the body origin, 9 values row-major (kg·m²)
    added: tuple[float, ...]  # diag(M_A), 6 positive values (kg, kg·m²)
    cdl: tuple[float, ...]  # linear damping, 6 values (N·s/m, N·m·s/rad)
    cdq: tuple[float, ...]  # quadratic damping, 6 values (N·s²/m², N·m·s²/rad²)
    W: float  # weight m·g (N)
    W_rg: tuple[float, float, float]  # W·rg (N·m)
    rb: tuple[float, float, float]  # centre of buoyancy in the body frame (m)
    M_inv: tuple[float, ...]  # M⁻¹, 36 values row-major


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """Constants of the Fossen 6-DOF model M·ν̇ + C(ν)·ν + D(ν)·ν + g(q) = T·u + τ (seed §4.7, §4.15).

    Units: kg, m, N, s. `added` = diag(M_A) (positive); `cdl`, `cdq` linear (N·s/m, N·m·s/rad) and quadratic
    (N·s²/m², N·m·s²/rad²) damping coefficients, positive. `W` = m·g and `B` = ρ·g·V (N).
    """

    m: float
    rho: float
    gravity: float
    volume: float
    sub_height: float
    I_b: np.ndarray  # inertia about the body origin (kg·m²)
    rg: np.ndarray
    rb: np.ndarray
    added: np.ndarray
    cdl: np.ndarray
    cdq: np.ndarray
    W: float
    B: float
    M_RB: np.ndarray
    M_A: np.ndarray
    M: np.ndarray
    M_inv: np.ndarray
    T: np.ndarray
    M_inv_T: np.ndarray  # ∂ν̇/∂u, constant
    n_thrusters: int
    consts: HotConstants = field(repr=False)

    @classmethod
    def from_physics(cls, physics: Any) -> VehicleModel:
        """Build the model from `proc_control.config.Physics` (or any object with the same attributes)."""

        def arr(name: str, shape: tuple[int, ...]) -> np.ndarray:
            a = np.asarray(getattr(physics, name), dtype=float)
            if a.shape != shape or not np.all(np.isfinite(a)):
                raise ModelError(f'physics.{name}: expected finite array of shape {shape}, got {a.shape}')
            return a

        scalars = {}
        for name in ('mass', 'rho', 'g', 'volume', 'sub_height'):
            v = float(getattr(physics, name))
            if not np.isfinite(v) or v <= 0:
                raise ModelError(f'physics.{name}: expected a positive number, got {v}')
            scalars[name] = v
        m, rho, grav, vol = scalars['mass'], scalars['rho'], scalars['g'], scalars['volume']
        inertia, rg, rb = arr('inertia', (3, 3)), arr('rg', (3,)), arr('rb', (3,))
        added = -arr('added_mass', (6,))
        cdl, cdq = arr('cdl', (6,)), arr('cdq', (6,))
        if np.any(added < 0):
            raise ModelError(f'physics.added_mass: SNAME derivatives must be ≤ 0, got {(-added).tolist()}')
        if np.any(cdl < 0) or np.any(cdq < 0):
            raise ModelError('physics.cdl/cdq: damping coefficients must be ≥ 0')
        mrb = M_RB(m, inertia, rg)
        ma = M_A(-added)
        mass_matrix = mrb + ma
        if not np.allclose(mass_matrix, mass_matrix.T, atol=1e-9) or np.any(np.linalg.eigvalsh(mass_matrix) <= 0):
            raise ModelError('physics.inertia: M = M_RB + M_A is not symmetric positive definite')
        minv = np.linalg.inv(mass_matrix)
        T = thruster_matrix(physics)
        W, B = m * grav, rho * grav * vol
        wrg_x, wrg_y, wrg_z = (W * rg).tolist()
        consts = HotConstants(
            m=m,
            rg=(float(rg[0]), float(rg[1]), float(rg[2])),
            I_b=tuple(inertia.ravel().tolist()),
            added=tuple(added.tolist()),
            cdl=tuple(cdl.tolist()),
            cdq=tuple(cdq.tolist()),
            W=W,
            W_rg=(wrg_x, wrg_y, wrg_z),
            rb=(float(rb[0]), float(rb[1]), float(rb[2])),
            M_inv=tuple(minv.ravel().tolist()),
        )
        return cls(
            m=m,
            rho=rho,
            gravity=grav,
            volume=vol,
            sub_height=scalars['sub_height'],
            I_b=_frozen(inertia),
            rg=_frozen(rg),
            rb=_frozen(rb),
            added=_frozen(added),
            cdl=_frozen(cdl),
            cdq=_frozen(cdq),
            W=W,
            B=B,
            M_RB=_frozen(mrb),
            M_A=_frozen(ma),
            M=_frozen(mass_matrix),
            M_inv=_frozen(minv),
            T=_frozen(T),
            M_inv_T=_frozen(minv @ T),
            n_thrusters=T.shape[1],
            consts=consts,
        )
