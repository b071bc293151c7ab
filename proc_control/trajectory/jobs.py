"""Trajectory generation off the control path (issue 19, item 2).

Live, the control process hands waypoint requests to one worker thread and applies the finished references at its
next control step: the step never waits for a generation (a 10 000-waypoint MultiAddPose cost 1.78 s of it), and the
vehicle keeps following what it had (the running trajectory, or its hold pose) meanwhile. Requests are generated in
arrival order; one arriving while others are still being generated starts from the end of the last of them, as it
would have from the end of the running trajectory. At most ``max_queued`` requests wait: more are refused (status
-1, nothing applied). A clear (new mode, reset_trajectory, clear_waypoints, kill, initial condition) cancels the
requests in progress: their results are dropped when they arrive.

With a simulated clock (simulation, replay) a request is generated and applied at once, inline: simulated time does
not move meanwhile, and the run stays deterministic.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.model.state import POSITION, QUATERNION
from proc_control.trajectory.manager import TrajectoryManager
from proc_control.trajectory.status import Status

LOG = logging.getLogger('proc_control.trajectory')
MAX_QUEUED = 4


@dataclass(frozen=True)
class Outcome:
    """What became of a request: SONIA's status code (0 applied), the message, and which input asked (for the log)."""

    status: int
    message: str
    what: str


@dataclass(frozen=True)
class _Job:
    epoch: int
    poses: tuple[Any, ...]
    interpolation: int
    start: tuple[np.ndarray, np.ndarray]
    chained: bool  # submitted while others were in progress: starts from the end of the last of them
    what: str


class TrajectoryJobs:
    """Generation for ``manager``: in a worker thread when ``threaded``, else inline. ``submit`` and ``poll`` are
    called from the control process's executor thread only; the worker only plans (never touches the buffer)."""

    def __init__(self, manager: TrajectoryManager, threaded: bool, max_queued: int = MAX_QUEUED) -> None:
        self._manager = manager
        self.threaded = threaded
        self.max_queued = max_queued
        self._jobs: queue.Queue[_Job | None] = queue.Queue()
        self._done: deque[tuple[_Job, int, str, np.ndarray | None]] = deque()
        self._epoch = 0
        self._outstanding = 0
        self._chain_end: tuple[int, tuple[np.ndarray, np.ndarray]] | None = None  # worker thread's
        self._thread: threading.Thread | None = None

    @property
    def busy(self) -> bool:
        """Requests submitted and not yet applied (or dropped)."""
        return self._outstanding > 0

    def submit(
        self, poses: Sequence[Any], interpolation: int, start: tuple[np.ndarray, np.ndarray], what: str
    ) -> Outcome | None:
        """Generate from ``start`` (or the running trajectory's end). Inline: the outcome, applied; threaded: None
        when queued (``poll`` gives the outcome later), an Outcome when refused at once."""
        end = self._manager.end_pose()
        job = _Job(self._epoch, tuple(poses), int(interpolation), end or start, self.threaded and self.busy, what)
        if not self.threaded:
            return self._apply(job, *self._manager.plan(*job.start, job.poses, job.interpolation))
        if len(job.poses) > self._manager.max_waypoints:  # refused at once: no need to queue it
            return self._apply(job, *self._manager.plan(*job.start, job.poses, job.interpolation))
        if self._outstanding >= self.max_queued:
            return Outcome(int(Status.INTERPOLATION), f'{self._outstanding} trajectories still being generated', what)
        self._outstanding += 1
        if self._thread is None:
            self._thread = threading.Thread(target=self._work, name='trajectory', daemon=True)
            self._thread.start()
        self._jobs.put(job)
        return None

    def poll(self) -> list[Outcome]:
        """Apply the generations finished since the last call, in order (executor thread)."""
        out = []
        while self._done:
            job, status, message, ref = self._done.popleft()
            self._outstanding -= 1
            if job.epoch != self._epoch:
                LOG.info('%s: dropped, the trajectory was cleared while it was generated', job.what)
                continue
            out.append(self._apply(job, status, message, ref))
        return out

    def cancel(self) -> None:
        """Results of the requests in progress will be dropped."""
        self._epoch += 1

    def close(self) -> None:
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(5.0)
            self._thread = None

    def _apply(self, job: _Job, status: int, message: str, ref: np.ndarray | None) -> Outcome:
        if ref is not None:
            status, message = self._manager.append(ref, message)
        return Outcome(status, message, job.what)

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            start = job.start
            if job.chained and self._chain_end is not None and self._chain_end[0] == job.epoch:
                start = self._chain_end[1]
            if job.epoch != self._epoch:
                result: tuple[int, str, np.ndarray | None] = (int(Status.INTERPOLATION), 'cancelled', None)
            else:
                try:
                    result = self._manager.plan(*start, job.poses, job.interpolation)
                except Exception as exc:  # a bug must not kill the worker: the request is refused and logged
                    LOG.exception('%s: trajectory generation failed', job.what)
                    result = (int(Status.INTERPOLATION), f'generation failed: {exc}', None)
            ref = result[2]
            if ref is not None:
                self._chain_end = (job.epoch, (ref[-1, POSITION].copy(), ref[-1, QUATERNION].copy()))
            self._done.append((job, *result))
