"""Waypoints -> sampled reference, the trajectory buffer and target-reached detection (seed §9.1).

Conventions (also in the module docstrings):
- AddPose.orientation is ZYX Euler in degrees, converted on entry; quaternions are scalar first [w, x, y, z].
- Frames: 0 absolute; 1 relative position and angle; 2 relative position, absolute angle; 3 absolute position,
  relative angle; 4 absolute z, the rest relative. Relative = to the previous waypoint (the first: the start pose, or
  the end of the running trajectory when appending); a relative position is in that pose's body frame.
- rotation true: the shortest turn; false: the turn as written (a relative 350° yaw turns 350°).
- speed 0 normal, 1 fast, 2 slow: cfg.trajectory.speed_profiles, applied per NED axis (linear) and per body axis
  (angular) on every sample; fine: corner radius (m).
- Refusals carry SONIA's planner status codes (Status) and name the waypoint; nothing is half-applied.
"""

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
