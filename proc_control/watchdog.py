"""The control period watchdog: how regularly the control step really runs (issue 19, item 2).

The node calls ``tick()`` at the start of every control step; ``report()`` may be called from any thread (the health
endpoint's), so a stall in progress is seen while it lasts: the time since the last step counts as a period.
A period longer than ``limit`` is a miss; the node is unhealthy while a miss lies within the last ``window`` seconds
or the current period already exceeds the limit.
"""

from __future__ import annotations

import gc
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PeriodReport:
    """Figures over the last ``window`` seconds (s); ``missed`` counts every miss since start."""

    last: float | None  # the last completed period
    max: float | None
    p99: float | None
    count: int  # periods in the window
    missed: int
    missed_in_window: int
    since_last: float | None  # the period running now (s since the last step began)
    ok: bool

    def to_dict(self) -> dict[str, Any]:
        def r(v: float | None) -> float | None:
            return None if v is None else round(v, 4)

        return {
            'last_s': r(self.last),
            'max_s': r(self.max),
            'p99_s': r(self.p99),
            'count': self.count,
            'missed': self.missed,
            'missed_in_window': self.missed_in_window,
            'since_last_s': r(self.since_last),
            'ok': self.ok,
        }


class PeriodWatchdog:
    """``now``: a monotonic time source in seconds (time.monotonic live, the simulated clock in simulation)."""

    def __init__(self, limit: float, window: float, now: Callable[[], float]) -> None:
        if not (math.isfinite(limit) and limit > 0 and math.isfinite(window) and window > 0):
            raise ValueError(f'watchdog limit and window must be positive, got {limit!r}, {window!r}')
        self.limit = float(limit)
        self.window = float(window)
        self._now = now
        self._lock = threading.Lock()
        self._periods: deque[tuple[float, float]] = deque()  # (end time, period)
        self._last_tick: float | None = None
        self.missed = 0

    def tick(self) -> float | None:
        """A control step begins; returns the period it ends (s), None for the first."""
        t = self._now()
        period = None
        with self._lock:
            if self._last_tick is not None:
                period = t - self._last_tick
                self._periods.append((t, period))
                if period > self.limit:
                    self.missed += 1
            self._last_tick = t
            self._trim(t)
        return period

    def since_last(self) -> float | None:
        """s since the current step began (None before the first); cheap and lock-free, for other threads that
        must see a late step at once (the ROS readers' guard, proc_control.ros1.duty)."""
        last = self._last_tick
        return None if last is None else self._now() - last

    def _trim(self, t: float) -> None:
        periods = self._periods
        while periods and periods[0][0] < t - self.window:
            periods.popleft()

    def report(self) -> PeriodReport:
        t = self._now()
        with self._lock:
            self._trim(t)
            values = np.array([p for _, p in self._periods])
            last_tick = self._last_tick
            missed = self.missed
        since = None if last_tick is None else t - last_tick
        in_window = int(np.count_nonzero(values > self.limit))
        stalled = since is not None and since > self.limit
        last: float | None = None
        peak: float | None = None
        p99: float | None = None
        if values.size:
            last, peak, p99 = float(values[-1]), float(values.max()), float(np.percentile(values, 99))
        return PeriodReport(last, peak, p99, int(values.size), missed, in_window, since, not stalled and in_window == 0)


class GcMeter:
    """Time the interpreter spends in garbage collection (gc.callbacks), to tell a GC pause from other causes
    when a control period is missed. ``take()`` returns (seconds, collections, oldest generation) since the last
    take. ``close()`` unregisters it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._started: float | None = None
        self._pause = 0.0
        self._count = 0
        self._generation = -1
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, Any]) -> None:
        now = time.perf_counter()
        if phase == 'start':
            self._started = now
        elif self._started is not None:
            with self._lock:
                self._pause += now - self._started
                self._count += 1
                self._generation = max(self._generation, int(info.get('generation', 0)))
            self._started = None

    def take(self) -> tuple[float, int, int]:
        with self._lock:
            out = (self._pause, self._count, self._generation)
            self._pause, self._count, self._generation = 0.0, 0, -1
        return out

    def close(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
