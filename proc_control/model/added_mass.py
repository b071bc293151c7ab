"""Strip-theory added mass: the prior the seed planned (§5.3) and never computed, from the hull's envelope.

The hull is taken as a slender body of length L along x whose cross-section is an ellipse of width B (along y) and
height H (along z, the vehicle file's ``sub_height``, the seed's H of Tableau 2), constant along the length and
centred on the body origin. Strip theory (Fossen, *Guidance and Control of Ocean Vehicles*, 1994, §2.4.1; Fossen,
*Handbook of Marine Craft Hydrodynamics and Motion Control*, 2011, §6.3.2) sums the two-dimensional added mass of
each strip dx:

    A22 = ∫ A22_2D dx,  A33 = ∫ A33_2D dx,  A44 = ∫ A44_2D dx,  A55 = ∫ x² A33_2D dx,  A66 = ∫ x² A22_2D dx

with the 2-D values of an ellipse of semi-axes a = B/2 (y) and b = H/2 (z) (Newman, *Marine Hydrodynamics*, 1977,
table 4.2; DNV-RP-H103 table A-1):

    A22_2D = ρ π b²,   A33_2D = ρ π a²,   A44_2D = ρ π (a² − b²)² / 8

so, over −L/2 ≤ x ≤ L/2: A22 = ρπb²L, A33 = ρπa²L, A44 = ρπ(a² − b²)²L/8, A55 = ρπa²L³/12, A66 = ρπb²L³/12.
Strip theory says nothing of surge (the body is slender along x): A11 is the prolate spheroid's of the same length
and section area (semi-axes L/2 and r = √(ab)), Lamb's k-factor (Fossen 1994 eq. 2.110–2.111; Imlay 1961):

    e = √(1 − (r/(L/2))²),  α₀ = 2(1 − e²)/e³ · (½ ln((1 + e)/(1 − e)) − e),  A11 = α₀/(2 − α₀) · ρ (4/3) π (L/2) r²

The SNAME derivatives are the negatives: X_u̇ = −A11, Y_v̇ = −A22, Z_ẇ = −A33, K_ṗ = −A44, M_q̇ = −A55, N_ṙ = −A66
(the sign of ``physics.added_mass``). A prior: an open-frame vehicle is not an elliptic cylinder, and the envelope
is an assumption until measured (auv8.yaml says which); ``bag_tools identify`` can start from it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class AddedMassError(ValueError):
    """The vehicle file has no hull envelope (``physics/hull``) or an impossible one."""


def spheroid_surge_factor(length: float, radius: float) -> float:
    """Lamb's k₁ = α₀/(2 − α₀) of a prolate spheroid of semi-axes length/2 and ``radius`` (m) (Fossen 1994 eq. 2.111);
    a sphere (radius = length/2) gives 0.5."""
    a = 0.5 * length
    if radius >= a:  # not prolate: the sphere's value, the limit as e -> 0
        return 0.5
    e = math.sqrt(1.0 - (radius / a) ** 2)
    alpha0 = 2.0 * (1.0 - e * e) / e**3 * (0.5 * math.log((1.0 + e) / (1.0 - e)) - e)
    return alpha0 / (2.0 - alpha0)


def strip_theory_added_mass(rho: float, length: float, width: float, height: float) -> np.ndarray:
    """The 6 SNAME added-mass derivatives [X_u̇, Y_v̇, Z_ẇ, K_ṗ, M_q̇, N_ṙ] (kg, kg·m², all ≤ 0) of a hull of
    ``length`` × ``width`` × ``height`` (m) with elliptic sections in water of density ``rho`` (kg/m³), by strip
    theory (module docstring). The diagonal of M_A = −diag(these) (seed §4.9; Fossen 1994 eq. 2.96)."""
    for name, v in (('rho', rho), ('length', length), ('width', width), ('height', height)):
        if not (math.isfinite(v) and v > 0):
            raise AddedMassError(f'{name} must be a positive number, got {v!r}')
    a, b, L = 0.5 * width, 0.5 * height, length
    a22, a33 = rho * math.pi * b * b, rho * math.pi * a * a  # per metre of hull
    a44 = rho * math.pi * (a * a - b * b) ** 2 / 8.0
    r = math.sqrt(a * b)
    a11 = spheroid_surge_factor(L, r) * rho * 4.0 / 3.0 * math.pi * (0.5 * L) * r * r
    diag = np.array([a11, a22 * L, a33 * L, a44 * L, a33 * L**3 / 12.0, a22 * L**3 / 12.0])
    return -diag


def added_mass_prior(physics: Any) -> np.ndarray:
    """The strip-theory prior of a vehicle's ``physics`` (proc_control.config.Physics): its ``physics/hull`` length and
    width, ``sub_height`` as the height, ``rho``. Raises AddedMassError when the file gives no hull."""
    if physics.hull_length is None or physics.hull_width is None:
        raise AddedMassError('the vehicle file gives no physics/hull {length, width}: no strip-theory prior')
    return strip_theory_added_mass(physics.rho, physics.hull_length, physics.hull_width, physics.sub_height)
