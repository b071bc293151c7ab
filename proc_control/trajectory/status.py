"""SONIA's planner status codes (Int8) and the one exception that carries them."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """SONIA's planner status codes: 0 valid; any other code refuses the request (nothing is applied)."""

    VALID = 0
    MAY_SURFACE = 1  # a waypoint or the interpolated path goes above the surface (z < 0)
    # unknown interpolation method, no waypoint, a non-finite number to interpolate through, or a request beyond the
    # size bounds (trajectory/max_waypoints, max_duration, max_total_duration: SONIA has no code of its own for it)
    INTERPOLATION = -1
    FRAME = -2
    SPEED = -3
    RADIUS = -4
    INITIAL_CONDITION = -5
    MAX_DEPTH = -6
    OBSTACLE = -7  # SONIA's planner only; no obstacle map here, never produced


class TrajectoryError(ValueError):
    """A trajectory request was refused; ``status`` is SONIA's code, the message names the waypoint."""

    def __init__(self, status: Status, message: str) -> None:
        super().__init__(message)
        self.status = Status(status)
