"""The trajectory buffer the controller reads (seed §9.1 "TrajectoryManager").

Holds sampled reference rows [x y z qw qx qy qz u v w p q r] at the controller period, hands out the next p of them
(padded with the last), appends trajectories that arrive while one runs, and keeps the seed's pending-waypoint list
(add_pose accumulates, compute_trajectory generates, clear_waypoints empties).

Bounded (issue 19): a request of more than trajectory/max_waypoints waypoints or max_duration s is refused by the
generator, and whatever would make the buffer hold more than max_total_duration s of reference from the current
sample on is refused here (status -1), so memory stays bounded however often trajectories are appended.
``plan`` (generation, pure) and ``append`` are apart so that the control process can generate off its control path.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from proc_control.limits import DEFAULT_LIMITS, check_reference_rows
from proc_control.messages.convert import wxyz_from_ros
from proc_control.model.quaternion import continuous_batch
from proc_control.model.state import POSITION, QUATERNION, VELOCITY
from proc_control.trajectory.generator import generate
from proc_control.trajectory.status import Status, TrajectoryError
from proc_control.trajectory.waypoint import Waypoint, as_waypoint, validate_waypoint

N_REF = 13


def feasible_limits(cfg: Any) -> Any:
    """cfg.trajectory with each profile's speeds capped at the MPC's soft velocity limits.

    SONIA's normal profile allows 0.5 rad/s while the controller holds |p, q, r| ≤ 0.2 rad/s: a reference the
    controller is told not to follow only makes the vehicle lag behind it (22° during simulation1's turn)."""
    mpc = getattr(cfg, 'mpc', None)
    if mpc is None:
        return cfg.trajectory
    profiles = tuple(
        replace(
            p,
            linear_speed=min(p.linear_speed, mpc.max_linear_velocity),
            angular_speed=min(p.angular_speed, mpc.max_angular_velocity),
        )
        for p in cfg.trajectory.speed_profiles
    )
    return replace(cfg.trajectory, speed_profiles=profiles)


class TrajectoryManager:
    """``cfg``: the VehicleConfig (uses cfg.trajectory and, by default, cfg.mpc.ts)."""

    def __init__(self, cfg: Any, ts: float | None = None) -> None:
        self._cfg = cfg
        self.ts = float(cfg.mpc.ts if ts is None else ts)
        self._limits = feasible_limits(cfg)
        self.max_rows = int(cfg.trajectory.max_total_duration / self.ts) + 1
        self.max_waypoints = self._limits.max_waypoints
        self._buffer: np.ndarray | None = None
        self._index = 0
        self._pending: list[Waypoint] = []

    # ---- input -------------------------------------------------------------------------------------------------
    def add_poses(
        self,
        start_position: Sequence[float] | np.ndarray,
        start_quaternion: Sequence[float] | np.ndarray,
        poses: Iterable[Any],
        interpolation: int = 0,
    ) -> tuple[int, str]:
        """Generate from waypoints (AddPose messages or Waypoint) and append; returns (status, message).

        Relative frames start from the given pose, or from the end of the running trajectory when one runs.
        Invalid input -> SONIA's non-zero code, a message naming the waypoint, and nothing applied."""
        end = self.end_pose()
        if end is not None:
            start_position, start_quaternion = end
        status, message, ref = self.plan(start_position, start_quaternion, poses, interpolation)
        if ref is None:
            return status, message
        return self.append(ref, message)

    def end_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, quaternion) a new trajectory starts from while one runs (its last sample), else None."""
        if not self.running:
            return None
        last = self._buffer[-1]  # type: ignore[index]
        return last[POSITION], last[QUATERNION]

    def plan(
        self,
        start_position: Sequence[float] | np.ndarray,
        start_quaternion: Sequence[float] | np.ndarray,
        poses: Iterable[Any],
        interpolation: int = 0,
    ) -> tuple[int, str, np.ndarray | None]:
        """Generate from ``start`` without touching the buffer (safe in another thread): (status, message,
        reference rows or None when refused)."""
        try:
            poses = poses if isinstance(poses, Sequence) else list(poses)
            if len(poses) > self._limits.max_waypoints:  # before converting them one by one
                n, most = len(poses), self._limits.max_waypoints
                return int(Status.INTERPOLATION), f'{n} waypoints: at most {most} per trajectory', None
            wps = [as_waypoint(p) for p in poses]
        except (AttributeError, TypeError, ValueError) as exc:
            return int(Status.INTERPOLATION), f'malformed waypoint: {exc}', None
        try:
            traj = generate(start_position, start_quaternion, wps, interpolation, self._limits, self.ts)
        except TrajectoryError as exc:
            return int(exc.status), str(exc), None
        return (
            int(Status.VALID),
            f'{len(wps)} waypoint(s), {traj.duration:.1f} s, {len(traj.t)} samples',
            traj.reference(),
        )

    def append(self, ref: np.ndarray, message: str = '', skip_first: bool = True) -> tuple[int, str]:
        """Append planned rows (see ``plan``); refused (status -1, nothing applied) beyond max_total_duration."""
        rows = self.remaining + 1 + len(ref) - (1 if skip_first else 0) if self.running else len(ref)
        if rows > self.max_rows:
            most = self._cfg.trajectory.max_total_duration
            return (
                int(Status.INTERPOLATION),
                f'{rows * self.ts:.1f} s of reference with the running trajectory: '
                f'longer than trajectory/max_total_duration = {most:g} s',
            )
        self._append(ref, skip_first)
        return int(Status.VALID), message

    def add_multi(
        self, start_position: Sequence[float], start_quaternion: Sequence[float], msg: Any
    ) -> tuple[int, str]:
        """sonia_common/MultiAddPose: its waypoint list with its interpolation_method."""
        return self.add_poses(start_position, start_quaternion, list(msg.pose), int(msg.interpolation_method))

    def add_points(self, points: Any) -> tuple[int, str]:
        """Append planner samples: trajectory_msgs/MultiDOFJointTrajectoryPoint (one or a list), one sample per
        transform at the controller period; velocities[j] (if present) is taken as body twist (u v w, p q r)."""
        if not isinstance(points, (list, tuple)):
            points = [points]
        rows = []
        try:
            count = sum(len(point.transforms) for point in points)
            if count > self.max_rows:  # before building rows out of them one by one
                most = self._cfg.trajectory.max_total_duration
                return int(Status.INTERPOLATION), f'{count} planner samples: more than {most:g} s of reference'
            for point in points:
                velocities = list(point.velocities)
                for j, tf in enumerate(point.transforms):
                    tr, rq = tf.translation, tf.rotation
                    row = [tr.x, tr.y, tr.z, *wxyz_from_ros(rq), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                    if j < len(velocities):
                        lin, ang = velocities[j].linear, velocities[j].angular
                        row[VELOCITY] = [lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]
                    rows.append(row)
        except (AttributeError, TypeError) as exc:
            return int(Status.INTERPOLATION), f'malformed trajectory point: {exc}'
        if not rows:
            return int(Status.INTERPOLATION), 'no sample in the trajectory points'
        ref = np.array(rows, dtype=float)
        bad = ~np.all(np.isfinite(ref), axis=1)
        if np.any(bad):
            return int(Status.INTERPOLATION), f'sample {int(np.argmax(bad))}: non-finite value'
        implausible = check_reference_rows(getattr(self._cfg, 'limits', DEFAULT_LIMITS), ref)
        if implausible:
            return int(Status.INTERPOLATION), f'implausible planner sample: {implausible}'
        norm = np.linalg.norm(ref[:, QUATERNION], axis=1)
        if np.any(norm < 0.5):
            return int(Status.INTERPOLATION), f'sample {int(np.argmax(norm < 0.5))}: quaternion norm {norm.min():.3g}'
        ref[:, QUATERNION] /= norm[:, None]
        z = ref[:, 2]
        max_depth = self._cfg.trajectory.max_depth
        if np.any(z > max_depth):
            return int(Status.MAX_DEPTH), f'sample {int(np.argmax(z))}: depth {z.max():.3f} m beyond {max_depth:g} m'
        if np.any(z < 0):
            return int(Status.MAY_SURFACE), f'sample {int(np.argmin(z))}: depth {z.min():.3f} m above the surface'
        # No hemisphere flips: each quaternion takes the sign closest to its predecessor's.
        prev = self._buffer[-1, QUATERNION] if self.running else None  # type: ignore[index]
        ref[:, QUATERNION] = continuous_batch(ref[:, QUATERNION], prev)
        return self.append(ref, f'{len(ref)} planner samples', skip_first=False)

    def add_pending(self, pose: Any) -> tuple[int, str]:
        """Seed's add_pose: queue one waypoint for the next compute()."""
        if len(self._pending) >= self._limits.max_waypoints:
            return int(
                Status.INTERPOLATION
            ), f'{len(self._pending)} waypoints pending: at most {self._limits.max_waypoints}'
        try:
            wp = as_waypoint(pose)
            validate_waypoint(wp, len(self._pending))
        except TrajectoryError as exc:
            return int(exc.status), str(exc)
        except (AttributeError, TypeError, ValueError) as exc:
            return int(Status.INTERPOLATION), f'malformed waypoint: {exc}'
        self._pending.append(wp)
        return int(Status.VALID), f'{len(self._pending)} waypoint(s) pending'

    def compute(
        self,
        start_position: Sequence[float] | np.ndarray,
        start_quaternion: Sequence[float] | np.ndarray,
        interpolation: int = 0,
    ) -> tuple[int, str]:
        """Seed's compute_trajectory: generate from the pending waypoints, which are then dropped (as the seed does)."""
        pending, self._pending = self._pending, []
        return self.add_poses(start_position, start_quaternion, pending, interpolation)

    def clear_waypoints(self) -> None:
        self._pending = []

    @property
    def pending(self) -> tuple[Waypoint, ...]:
        return tuple(self._pending)

    # ---- output ------------------------------------------------------------------------------------------------
    def horizon(self, p: int) -> np.ndarray | None:
        """(p, 13) next samples from the current one, padded with the last; None when empty."""
        if self._buffer is None:
            return None
        rows = self._buffer[self._index : self._index + p]
        if len(rows) < p:
            rows = np.vstack((rows, np.repeat(self._buffer[-1:], p - len(rows), axis=0)))
        return rows.copy()

    def advance(self) -> None:
        if self._buffer is not None:
            self._index = min(self._index + 1, len(self._buffer) - 1)

    def clear(self) -> None:
        """Drop the trajectory and the pending waypoints (reset_trajectory, a new mode, a kill)."""
        self._buffer = None
        self._index = 0
        self._pending = []

    def reset(self) -> None:
        self.clear()

    @property
    def is_done(self) -> bool:
        return self._buffer is None or self._index >= len(self._buffer) - 1

    @property
    def running(self) -> bool:
        return not self.is_done

    @property
    def remaining(self) -> int:
        """Samples left after the current one."""
        return 0 if self._buffer is None else len(self._buffer) - 1 - self._index

    @property
    def current(self) -> np.ndarray | None:
        return None if self._buffer is None else self._buffer[self._index].copy()

    @property
    def last_sample(self) -> np.ndarray | None:
        return None if self._buffer is None else self._buffer[-1].copy()

    def _append(self, ref: np.ndarray, skip_first: bool = True) -> None:
        if self.running:
            # The new trajectory starts at the running one's last sample: drop that duplicate and the consumed rows.
            tail = ref[1:] if skip_first else ref
            self._buffer = np.vstack((self._buffer[self._index :], tail))  # type: ignore[index]
        else:
            self._buffer = np.array(ref, dtype=float)
        self._index = 0
        self._buffer.setflags(write=False)
