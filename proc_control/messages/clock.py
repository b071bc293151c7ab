"""One clock abstraction for the four worlds (live, simulation, replay, hardware-in-the-loop).

The node asks the clock for ``now()`` and registers periodic timers; it never sleeps. Who advances time is the
executor's business: a WallClock follows the machine, a SimClock (simulation, bag replay) moves only when told to,
which makes a run deterministic: same inputs, same outputs.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar


class ClockError(Exception):
    """Time was asked to go backwards, or a timer is malformed."""


@dataclass(order=True)
class _Timer:
    due: float
    order: int  # registration order: timers due at the same time fire in the order they were added
    period: float = field(compare=False)
    callback: Callable[[float], object] = field(compare=False)
    start: float = field(default=0.0, compare=False)
    count: int = field(default=0, compare=False)
    cancelled: bool = field(default=False, compare=False)


class Timer:
    """Handle of a registered periodic timer."""

    def __init__(self, entry: _Timer) -> None:
        self._entry = entry

    def cancel(self) -> None:
        self._entry.cancelled = True

    @property
    def period(self) -> float:
        return self._entry.period


class Clock:
    """Base clock: time source plus a heap of periodic timers fired by ``fire_due``.

    ``simulated``: time moves only when the executor sets it (simulation, replay), so nothing that depends on it
    may also depend on wall time; the node's default for NodeOptions.simulated_time.
    """

    simulated: ClassVar[bool] = False

    def __init__(self) -> None:
        self._timers: list[_Timer] = []
        self._order = itertools.count()

    def now(self) -> float:
        raise NotImplementedError

    def add_timer(self, period: float, callback: Callable[[float], object], start: float | None = None) -> Timer:
        """Call ``callback(t)`` every ``period`` seconds, first at ``start`` (default: now + period); what it returns
        is ignored (e.g. the plant's tick returns the state)."""
        if not period > 0:
            raise ClockError(f'timer period must be positive, got {period!r}')
        due = self.now() + period if start is None else start
        entry = _Timer(due, next(self._order), period, callback, start=due)
        heapq.heappush(self._timers, entry)
        return Timer(entry)

    def next_due(self) -> float | None:
        while self._timers and self._timers[0].cancelled:
            heapq.heappop(self._timers)
        return self._timers[0].due if self._timers else None

    def pop_due(self, t: float) -> tuple[float, Callable[[float], object]] | None:
        """The earliest timer due at or before ``t`` (rescheduled), or None."""
        due = self.next_due()
        if due is None or due > t + 1e-12:
            return None
        entry = heapq.heappop(self._timers)
        # start + k·period rather than repeated addition: no drift, and 10 Hz and 4 Hz timers meet exactly at 0.5 s.
        entry.count += 1
        entry.due = entry.start + entry.count * entry.period
        heapq.heappush(self._timers, entry)
        return due, entry.callback


class WallClock(Clock):
    """Seconds since the epoch, as ROS stamps use."""

    def now(self) -> float:
        return time.time()


class SimClock(Clock):
    """Simulated (or bag) time: starts at ``start`` and moves forward only by ``set``."""

    simulated: ClassVar[bool] = True

    def __init__(self, start: float = 0.0) -> None:
        super().__init__()
        self._now = float(start)

    def now(self) -> float:
        return self._now

    def set(self, t: float) -> None:
        if t < self._now - 1e-12:
            raise ClockError(f'simulated time cannot go backwards ({t:.9f} < {self._now:.9f})')
        self._now = max(self._now, float(t))
