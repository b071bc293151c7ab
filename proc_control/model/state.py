"""The 13-element state of the quaternion model (seed §4.15), named once.

    x = [x y z | η ε1 ε2 ε3 | u v w | p q r]
         η1      q             ν1      ν2

η1: NED position (m); q: unit quaternion body -> NED, scalar first (`proc_control.model.quaternion`); ν1: body
linear velocity (m/s); ν2: body angular velocity (rad/s); ν = [ν1; ν2]. Index arrays with these slices
(``x[QUATERNION]``, ``ref[:, VELOCITY]``): numpy takes a slice object as fast as a literal ``3:7``. The per-call
paths of the model unpack the 13 floats in this order instead (`dynamics.state_derivative`).
"""

from __future__ import annotations

import numpy as np

N_STATES = 13

POSITION = slice(0, 3)  # η1 = [x y z], NED (m)
QUATERNION = slice(3, 7)  # q = [η ε1 ε2 ε3], body -> NED
LINEAR_VELOCITY = slice(7, 10)  # ν1 = [u v w], body (m/s)
ANGULAR_VELOCITY = slice(10, 13)  # ν2 = [p q r], body (rad/s)
POSE = slice(0, 7)  # [η1; q]
VELOCITY = slice(7, 13)  # ν = [ν1; ν2]

DEPTH = 2  # index of z (m, positive down)
QW = 3  # index of the quaternion's scalar part η


def rest_state() -> np.ndarray:
    """At the origin, level and heading north, at rest: x = 0 but for η = 1."""
    x = np.zeros(N_STATES)
    x[QW] = 1.0
    return x
