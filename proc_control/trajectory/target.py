"""Target reached (seed §9.1): at the end of the trajectory, inside a sphere and a cone, long enough."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from proc_control.model.quaternion import attitude_error_angle


class TargetReachedDetector:
    """``cfg``: cfg.target_reached (linear_tolerance m, angular_tolerance rad, time_in_tolerance s).

    Reached once the trajectory is at its last sample and |p − p_ref| < linear_tolerance and the attitude error angle
    2·atan2(|ε|, |η|) of q_ref* ⊗ q < angular_tolerance have held continuously for time_in_tolerance. Leaving either
    zone, a trajectory that is not at its end, a non-finite input or time going backwards restart the count.
    """

    def __init__(self, cfg: Any) -> None:
        self._cfg = cfg
        self._since: float | None = None
        self._reached = False

    def update(
        self,
        t: float,
        position: Sequence[float] | np.ndarray,
        quaternion: Sequence[float] | np.ndarray,
        target_position: Sequence[float] | np.ndarray,
        target_quaternion: Sequence[float] | np.ndarray,
        at_end: bool,
    ) -> bool:
        inside = bool(at_end) and self.inside(position, quaternion, target_position, target_quaternion)
        if not inside or not math.isfinite(t) or (self._since is not None and t < self._since):
            self._since = None
            self._reached = False
            return False
        if self._since is None:
            self._since = float(t)
        self._reached = t - self._since >= self._cfg.time_in_tolerance - 1e-9
        return self._reached

    def inside(
        self,
        position: Sequence[float] | np.ndarray,
        quaternion: Sequence[float] | np.ndarray,
        target_position: Sequence[float] | np.ndarray,
        target_quaternion: Sequence[float] | np.ndarray,
    ) -> bool:
        """Inside the sphere and the cone (no timing)."""
        p, pr = np.asarray(position, dtype=float), np.asarray(target_position, dtype=float)
        q, qr = np.asarray(quaternion, dtype=float), np.asarray(target_quaternion, dtype=float)
        if not all(np.isfinite(v).all() for v in (p, pr, q, qr)):
            return False
        nq, nr = float(np.linalg.norm(q)), float(np.linalg.norm(qr))
        if nq < 1e-9 or nr < 1e-9:
            return False
        return bool(
            np.linalg.norm(p - pr) < self._cfg.linear_tolerance
            and attitude_error_angle(q / nq, qr / nr) < self._cfg.angular_tolerance
        )

    @property
    def reached(self) -> bool:
        return self._reached

    def reset(self) -> None:
        self._since = None
        self._reached = False
