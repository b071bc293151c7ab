"""Waypoints (sonia_common/AddPose) and their resolution into absolute poses (frames 0–4).

AddPose.orientation is ZYX Euler in degrees (roll, pitch, yaw), converted here on entry. "Relative" is relative to the
previous waypoint (the first: to the start pose); a relative position is expressed in the previous waypoint's body frame
(x forward, y starboard, z down), a relative angle is composed on the body side: q = q_prev ⊗ q_rel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.model.quaternion import (
    euler_from_quat,
    quat_conj,
    quat_from_euler,
    quat_log,
    quat_mul,
    rotation_matrix,
)
from proc_control.trajectory.status import Status, TrajectoryError

FRAMES = {
    0: 'absolute position and angle',
    1: 'relative position and angle',
    2: 'relative position, absolute angle',
    3: 'absolute position, relative angle',
    4: 'absolute z, the rest relative',
}
N_SPEEDS = 3  # 0 normal, 1 fast, 2 slow (index into cfg.trajectory.speed_profiles)


@dataclass(frozen=True)
class Waypoint:
    """One AddPose: position (m), orientation ZYX Euler (deg: roll, pitch, yaw), frame, speed, fine (m), rotation."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frame: int = 0
    speed: int = 0
    fine: float = 0.0
    rotation: bool = True

    @classmethod
    def from_msg(cls, msg: Any) -> Waypoint:
        """sonia_common/AddPose (any object with those fields) -> Waypoint."""
        p, o = msg.position, msg.orientation
        return cls(
            (float(p.x), float(p.y), float(p.z)),
            (float(o.x), float(o.y), float(o.z)),
            int(msg.frame),
            int(msg.speed),
            float(msg.fine),
            bool(msg.rotation),
        )

    @classmethod
    def from_mapping(cls, data: Any, where: str = 'waypoint') -> Waypoint:
        """A YAML mapping {position, orientation, frame, speed, fine, rotation} -> Waypoint."""
        if not isinstance(data, dict):
            raise TrajectoryError(Status.INTERPOLATION, f'{where}: expected a mapping, got {type(data).__name__}')
        unknown = set(data) - {'position', 'orientation', 'frame', 'speed', 'fine', 'rotation'}
        if unknown:
            raise TrajectoryError(Status.INTERPOLATION, f'{where}: unknown keys {sorted(unknown)}')
        try:
            pos = tuple(float(v) for v in data['position'])
            ori = tuple(float(v) for v in data.get('orientation', (0.0, 0.0, 0.0)))
            frame, speed = data.get('frame', 0), data.get('speed', 0)
            if isinstance(frame, bool) or isinstance(speed, bool) or int(frame) != frame or int(speed) != speed:
                raise TypeError
            fine = float(data.get('fine', 0.0))
            rotation = data.get('rotation', True)
            if not isinstance(rotation, bool):
                raise TypeError
        except KeyError:
            raise TrajectoryError(Status.INTERPOLATION, f'{where}: position is missing') from None
        except (TypeError, ValueError):
            raise TrajectoryError(Status.INTERPOLATION, f'{where}: malformed field in {data!r}') from None
        if len(pos) != 3 or len(ori) != 3:
            raise TrajectoryError(Status.INTERPOLATION, f'{where}: position and orientation need 3 values each')
        return cls(pos, ori, int(frame), int(speed), fine, rotation)


def as_waypoint(pose: Any) -> Waypoint:
    return pose if isinstance(pose, Waypoint) else Waypoint.from_msg(pose)


@dataclass(frozen=True)
class ResolvedPose:
    """A waypoint made absolute. ``quaternion`` keeps the sign reached by the rotation (no hemisphere flips);
    ``rotation_vector`` is the body-frame rotation from the previous pose (angle may exceed π when written so)."""

    position: np.ndarray
    quaternion: np.ndarray
    rotation_vector: np.ndarray
    euler: np.ndarray  # rad, the angles as written (unwrapped), to honour rotation = false on absolute angles
    speed: int
    fine: float


def validate_waypoint(wp: Waypoint, index: int) -> None:
    """Field checks that need no geometry; raises TrajectoryError naming waypoint ``index`` (0-based)."""
    name = f'waypoint {index}'
    values = (*wp.position, *wp.orientation)
    if not all(math.isfinite(v) for v in values):
        raise TrajectoryError(Status.INTERPOLATION, f'{name}: non-finite position or orientation {values}')
    if wp.frame not in FRAMES:
        raise TrajectoryError(Status.FRAME, f'{name}: unknown frame {wp.frame} (0–4)')
    if not 0 <= wp.speed < N_SPEEDS:
        raise TrajectoryError(Status.SPEED, f'{name}: unknown speed profile {wp.speed} (0 normal, 1 fast, 2 slow)')
    if not math.isfinite(wp.fine) or wp.fine < 0:
        raise TrajectoryError(Status.RADIUS, f'{name}: corner radius fine must be finite and >= 0, got {wp.fine!r}')


def validate_start(
    position: Sequence[float] | np.ndarray, quaternion: Sequence[float] | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(position, dtype=float).reshape(-1)
    q = np.asarray(quaternion, dtype=float).reshape(-1)
    if p.size != 3 or q.size != 4 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise TrajectoryError(Status.INITIAL_CONDITION, f'start pose must be 3 + 4 finite numbers, got {p}, {q}')
    n = float(np.linalg.norm(q))
    if n < 1e-6:
        raise TrajectoryError(Status.INITIAL_CONDITION, 'start quaternion has zero norm')
    return p, q / n


def _pick_turn(delta: np.ndarray, rotation: bool, written: float) -> np.ndarray:
    """Choose δ or −δ (same attitude, turns of θ and θ − 2π): the shortest, or the one closest to the written angle."""
    short = delta if delta[0] >= 0 else -delta
    if rotation:
        return short
    theta = 2.0 * math.atan2(float(np.linalg.norm(short[1:])), float(short[0]))  # in [0, π]
    return short if abs(theta - written) <= abs(2 * math.pi - theta - written) else -short


def resolve(
    start_position: np.ndarray, start_quaternion: np.ndarray, waypoints: Sequence[Waypoint]
) -> list[ResolvedPose]:
    """Frames 0–4 -> absolute poses, each relative one against the previous waypoint (the first: the start)."""
    p_prev, q_prev = start_position, start_quaternion
    e_prev = euler_from_quat(start_quaternion)
    out: list[ResolvedPose] = []
    for wp in waypoints:
        pos = np.array(wp.position, dtype=float)
        euler = np.radians(np.array(wp.orientation, dtype=float))
        q_written = quat_from_euler(*euler)
        relative_angle = wp.frame in (1, 3, 4)
        if wp.frame in (1, 2):
            position = p_prev + rotation_matrix(q_prev) @ pos
        elif wp.frame == 4:
            position = np.array([*(p_prev + rotation_matrix(q_prev) @ np.array([pos[0], pos[1], 0.0]))[:2], pos[2]])
        else:
            position = pos
        if relative_angle:
            # As written: q_rel keeps its sign, so a relative 350° yaw is a 350° turn unless rotation asks shortest.
            delta = q_written if not wp.rotation else (q_written if q_written[0] >= 0 else -q_written)
            e_new = e_prev + euler
        else:
            delta = quat_mul(quat_conj(q_prev), q_written)
            delta = _pick_turn(delta, wp.rotation, float(np.linalg.norm(euler - e_prev)))
            e_new = euler
        q_new = quat_mul(q_prev, delta)
        q_new = q_new / np.linalg.norm(q_new)
        out.append(ResolvedPose(position, q_new, quat_log(delta), e_new, wp.speed, wp.fine))
        p_prev, q_prev, e_prev = position, q_new, e_new
    return out
