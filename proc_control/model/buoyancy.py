"""Bounded buoyancy of the simulation plant (seed §4.11): never used inside the controller.

The controller's model keeps the submerged volume constant (the vehicle is always under water). The plant lets the
hull surface: ∇(z) = ∇/2·erf(4/H·(z − H/2)) + ∇/2, zero above the surface (z ≤ 0, depth positive down) and the full
volume once the hull (height H) is under, so that a positively buoyant vehicle floats instead of leaving the water.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from scipy.special import erfinv

from proc_control.model.vehicle import ModelError, VehicleModel


def submerged_volume(z: float, volume: float, height: float) -> float:
    """∇(z) (m³) at depth z (m) for a hull of volume ∇ (m³) and height H (m) (seed §4.11)."""
    return 0.5 * volume * math.erf(4.0 / height * (z - 0.5 * height)) + 0.5 * volume


def bounded_buoyancy(model: VehicleModel) -> Callable[[float], float]:
    """z (m) -> ρ·g·∇(z) (N), to pass as `buoyancy=` to `f` / `rk4_step`."""
    return hull_buoyancy(model.rho * model.gravity, model.volume, model.sub_height)


def hull_buoyancy(rho_g: float, volume: float, height: float) -> Callable[[float], float]:
    """z (m) -> ρ·g·∇(z) (N) for a hull of volume ∇ (m³) and height H (m), ρ·g in N/m³ (`submerged_volume`
    written out: it is evaluated at every RK4 stage of the plant)."""

    def buoyancy(z: float) -> float:
        return rho_g * (0.5 * volume * math.erf(4.0 / height * (z - 0.5 * height)) + 0.5 * volume)

    return buoyancy


def floating_depth(model: VehicleModel) -> float:
    """Depth z (m) where ρ·g·∇(z) = W: z = H/2 + H/4·erf⁻¹(2·m/(ρ·∇) − 1). Raises ModelError if the vehicle
    does not float (W ≥ ρ·g·∇)."""
    ratio = model.W / model.B
    if not 0.0 < ratio < 1.0:
        raise ModelError(f'vehicle does not float: W = {model.W:.2f} N ≥ B = {model.B:.2f} N')
    H = model.sub_height
    return 0.5 * H + 0.25 * H * float(erfinv(2.0 * ratio - 1.0))
