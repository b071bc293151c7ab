"""Conversions at the message edge: the one place where ROS quaternions and stamps meet the model's arrays.

ROS's geometry_msgs/Quaternion is (x, y, z, w); the model uses scalar first, q = [η, ε1, ε2, ε3] (seed §4.3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from proc_control.messages.types import MessageTypes


def quat_from_ros(msg: Any) -> np.ndarray:
    """geometry_msgs/Quaternion (x, y, z, w) -> model array [w, x, y, z] (not normalised)."""
    return np.array([msg.w, msg.x, msg.y, msg.z], dtype=float)


def quat_to_ros(types: MessageTypes, q: np.ndarray) -> Any:
    """Model array [w, x, y, z] -> geometry_msgs/Quaternion (x, y, z, w)."""
    w, x, y, z = (float(v) for v in q)
    return types.new('geometry_msgs/Quaternion', x=x, y=y, z=z, w=w)


def stamp_to_sec(stamp: Any) -> float:
    """builtin time (sec, nanosec) -> seconds as float."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(types: MessageTypes, t: float) -> Any:
    """Seconds -> builtin time; negative or non-finite times are refused."""
    if not math.isfinite(t) or t < 0:
        raise ValueError(f'a ROS 1 time must be finite and non-negative, got {t!r}')
    ns = round(t * 1e9)
    return types.new('builtin_interfaces/Time', sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def sec_to_ns(t: float) -> int:
    return round(t * 1e9)


def header(types: MessageTypes, t: float, frame_id: str = '', seq: int = 0) -> Any:
    return types.new('std_msgs/Header', seq=seq, stamp=sec_to_stamp(types, t), frame_id=frame_id)
