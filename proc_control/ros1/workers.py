"""A bounded set of threads with a bounded waiting line, for the servers that take inbound connections.

The XML-RPC slave API and the TCPROS handshakes each serve a connection on a thread of their own. A flood of idle
connections must not start a thread each (issue 19: 800 idle connections held 800 threads), but a real peer's burst
must not be refused either: `rosbag record -a` asks our node for every topic it publishes at once (requestTopic,
then a TCPROS connection each), about 20 in one burst, and roscpp does not ask again for a topic whose requestTopic
failed (the recording then had no IMU). So a connection beyond the running threads waits its turn, costing a file
descriptor and no thread, and only beyond the waiting line is it refused.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

log = logging.getLogger(__name__)

Job = Callable[[], None]


class BoundedWorkers:
    """At most ``workers`` threads run submitted jobs; up to ``waiting`` more jobs wait (first in, first out) and are
    run by those threads as they finish; `submit` refuses a job beyond that. No thread idles: one starts per job while
    fewer than ``workers`` run, and it ends when nothing waits. Each job comes with a ``drop`` that `close` calls for
    the jobs still waiting (closing their socket)."""

    def __init__(self, workers: int, waiting: int, name: str, what: str = 'job') -> None:
        if workers < 1 or waiting < 0:
            raise ValueError(f'BoundedWorkers: need workers ≥ 1 and waiting ≥ 0, got {workers} and {waiting}')
        self.workers, self.waiting, self.name, self.what = workers, waiting, name, what
        self.refused = 0  # jobs refused (dropped at once): workers running and the line full, or closed
        self._lock = threading.Lock()
        self._queue: deque[tuple[Job, Job]] = deque()
        self._running = 0
        self._closed = False

    @property
    def running(self) -> int:
        """Threads running a job now."""
        return self._running

    @property
    def queued(self) -> int:
        """Jobs waiting for a thread now."""
        return len(self._queue)

    def submit(self, job: Job, drop: Job, source: object = None) -> bool:
        """Run ``job`` on a thread now, or later when one is free. When ``workers`` run and ``waiting`` jobs wait
        already, or after `close`, call ``drop`` instead, count it in `refused`, log it (``source``: where the job
        came from; a warning the first time, then at debug level: a flood must not flood the log) and return False."""
        with self._lock:
            accepted = not self._closed and (self._running < self.workers or len(self._queue) < self.waiting)
            if not accepted:
                self.refused += 1
            elif self._running >= self.workers:
                self._queue.append((job, drop))
                return True
            else:
                self._running += 1
        if not accepted:
            log.log(
                logging.WARNING if self.refused == 1 else logging.DEBUG,
                '%s from %s refused: %d in progress and %d waiting (the limit)%s',
                self.what, source, self.workers, self.waiting, ' (closed)' if self._closed else '',
            )  # fmt: skip
            drop()
            return False
        try:
            threading.Thread(target=self._run, args=(job,), name=self.name, daemon=True).start()
        except BaseException:
            with self._lock:
                self._running -= 1
            raise
        return True

    def _run(self, job: Job) -> None:
        while True:
            try:
                job()
            except Exception:  # a job's own failure must not end the thread's turn with the waiting ones
                log.exception('%s: a job failed', self.name)
            with self._lock:
                if not self._queue:
                    self._running -= 1
                    return
                job = self._queue.popleft()[0]

    def close(self) -> None:
        """Refuse new jobs and drop the waiting ones (the running ones finish)."""
        with self._lock:
            self._closed = True
            dropped = list(self._queue)
            self._queue.clear()
        for _, drop in dropped:
            try:
                drop()
            except Exception:
                log.exception('%s: dropping a waiting job failed', self.name)
