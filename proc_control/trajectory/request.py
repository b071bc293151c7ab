"""A waypoints file (YAML) -> the start pose, interpolation and waypoints of one trajectory request.

Format (used by ``python -m proc_control trajectory`` and ``bag_tools replay --reference``):

    start: {position: [x, y, z], orientation: [roll, pitch, yaw]}     # m, degrees
    interpolation: 0                                                  # 0 pchip, 1 cubic spline, 2 fifth order
    waypoints:
      - {position: [x, y, z], orientation: [roll, pitch, yaw], frame: 0, speed: 0, fine: 0.0, rotation: true}
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import yaml

from proc_control.model.quaternion import quat_from_euler
from proc_control.trajectory.status import TrajectoryError
from proc_control.trajectory.waypoint import Waypoint


class WaypointFileError(ValueError):
    """The waypoints file cannot be used (missing, not YAML, wrong shape); the message names the file and field."""


class WaypointRequest(NamedTuple):
    """What a waypoints file asks for: start position (m, NED), start quaternion [w, x, y, z], interpolation, poses."""

    position: np.ndarray
    quaternion: np.ndarray
    interpolation: int
    waypoints: list[Waypoint]


def _vector(data: Any, key: str, where: str) -> list[float]:
    value = data.get(key, [0.0, 0.0, 0.0])
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise WaypointFileError(f'{where}: {key} must be 3 numbers, got {value!r}') from None
    if len(out) != 3:
        raise WaypointFileError(f'{where}: {key} must be 3 numbers, got {value!r}')
    return out


def load_request(path: Path) -> WaypointRequest:
    """WAYPOINTS.yaml -> WaypointRequest; WaypointFileError if unusable."""
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise WaypointFileError(f'{path}: no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise WaypointFileError(f'{path}: cannot read ({exc})') from None
    except yaml.YAMLError as exc:
        raise WaypointFileError(f'{path}: not valid YAML ({getattr(exc, "problem", exc)})') from None
    if not isinstance(data, dict):
        raise WaypointFileError(f'{path}: top level must be a mapping with start, interpolation and waypoints')
    start = data.get('start') or {}
    if not isinstance(start, dict):
        raise WaypointFileError(f'{path}: start must be a mapping {{position, orientation}}')
    position = _vector(start, 'position', f'{path}: start')
    roll, pitch, yaw = (math.radians(v) for v in _vector(start, 'orientation', f'{path}: start'))
    interpolation = data.get('interpolation', 0)
    if isinstance(interpolation, bool) or not isinstance(interpolation, int):
        raise WaypointFileError(f'{path}: interpolation must be an integer (0 pchip, 1 cubic spline, 2 fifth order)')
    raw = data.get('waypoints')
    if not isinstance(raw, list):
        raise WaypointFileError(f'{path}: waypoints must be a list')
    try:
        waypoints = [Waypoint.from_mapping(w, f'{path}: waypoint {i}') for i, w in enumerate(raw)]
    except TrajectoryError as exc:
        raise WaypointFileError(str(exc)) from None
    return WaypointRequest(np.array(position), quat_from_euler(roll, pitch, yaw), interpolation, waypoints)
