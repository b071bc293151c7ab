"""Conversions at the message edge: the one place where ROS quaternions and stamps meet the model's arrays.

ROS's geometry_msgs/Quaternion is (x, y, z, w), and so is VectorNav's quaternion (scalar last); the model uses
scalar first, q = [η, ε1, ε2, ε3] (seed §4.3). The component order flips here and nowhere else: `wxyz_from_xyzw`
and `xyzw_from_wxyz` for plain sequences, `quat_from_ros`/`wxyz_from_ros` for a message, `ros_quat_fields` and
`quat_to_ros` to build one. This package imports nothing else of the project, so the algebra is not here but in
`proc_control.model.quaternion`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from proc_control.messages.types import MessageTypes


def wxyz_from_xyzw(q_xyzw: Sequence[float]) -> tuple[float, float, float, float]:
    """Scalar last (x, y, z, w), as on ROS messages and VectorNav frames -> model order (w, x, y, z)."""
    x, y, z, w = q_xyzw
    return (w, x, y, z)


def xyzw_from_wxyz(q_wxyz: Sequence[float]) -> tuple[float, float, float, float]:
    """Model order (w, x, y, z) -> scalar last (x, y, z, w), as on ROS messages and VectorNav frames."""
    w, x, y, z = q_wxyz
    return (x, y, z, w)


def wxyz_from_ros(msg: Any) -> tuple[float, float, float, float]:
    """geometry_msgs/Quaternion -> (w, x, y, z) as plain floats (not normalised), for per-sample paths."""
    return (float(msg.w), float(msg.x), float(msg.y), float(msg.z))  # by field name: nothing to reorder


def quat_from_ros(msg: Any) -> np.ndarray:
    """geometry_msgs/Quaternion (x, y, z, w) -> model array [w, x, y, z] (not normalised)."""
    return np.array(wxyz_from_ros(msg), dtype=float)


def ros_quat_fields(q: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Model [w, x, y, z] -> the fields of a geometry_msgs/Quaternion, to build one from its class or type name."""
    x, y, z, w = xyzw_from_wxyz([float(v) for v in q])
    return {'x': x, 'y': y, 'z': z, 'w': w}


def quat_to_ros(types: MessageTypes, q: Sequence[float] | np.ndarray) -> Any:
    """Model array [w, x, y, z] -> geometry_msgs/Quaternion (x, y, z, w)."""
    return types.new('geometry_msgs/Quaternion', **ros_quat_fields(q))


def odometry_state(msg: Any) -> np.ndarray:
    """nav_msgs/Odometry (SONIA's auv_states convention: NED pose, body twist) -> the model's 13-state vector
    [position, quaternion (w, x, y, z), linear, angular] (the layout of `proc_control.model.state`)."""
    p, lin, ang = msg.pose.pose.position, msg.twist.twist.linear, msg.twist.twist.angular
    q = wxyz_from_ros(msg.pose.pose.orientation)
    return np.array([p.x, p.y, p.z, *q, lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=float)


def stamp_to_sec(stamp: Any) -> float:
    """builtin time (sec, nanosec) -> seconds as float."""
    t: float = stamp.sec + stamp.nanosec * 1e-9
    return t


def stamp_fields(t: float) -> dict[str, int]:
    """Seconds -> the fields of a builtin time (sec, nanosec); negative or non-finite times are refused."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f'a ROS 1 time must be finite and non-negative, got {t!r}')
    ns = round(t * 1e9)
    return {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}


def sec_to_stamp(types: MessageTypes, t: float) -> Any:
    """Seconds -> builtin time; negative or non-finite times are refused."""
    return types.new('builtin_interfaces/Time', **stamp_fields(t))


def sec_to_ns(t: float) -> int:
    return round(t * 1e9)


def header(types: MessageTypes, t: float, frame_id: str = '', seq: int = 0) -> Any:
    return types.new('std_msgs/Header', seq=seq, stamp=sec_to_stamp(types, t), frame_id=frame_id)
