"""Waypoints -> sampled reference, the trajectory buffer and target-reached detection (seed §9.1)."""

from proc_control.trajectory.generator import INTERPOLATIONS, Trajectory, generate
from proc_control.trajectory.manager import TrajectoryManager
from proc_control.trajectory.status import Status, TrajectoryError
from proc_control.trajectory.target import TargetReachedDetector
from proc_control.trajectory.waypoint import FRAMES, ResolvedPose, Waypoint, resolve

__all__ = [
    'FRAMES',
    'INTERPOLATIONS',
    'ResolvedPose',
    'Status',
    'TargetReachedDetector',
    'Trajectory',
    'TrajectoryError',
    'TrajectoryManager',
    'Waypoint',
    'generate',
    'resolve',
]
