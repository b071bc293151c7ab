"""When one incoming TCPROS connection may keep the interpreter busy, and how much (issue 19, issue 17).

Every connection's reader (framing, decoding, the callbacks) holds the GIL while it works, so a flood on one topic
could starve the process's other threads, the control step first. A reader works at full speed while

- its traffic is within its topic's budget (``ReadBudget.rate`` frames a second, ``burst`` s of them at once: for
  the control process's inputs the sensor's expected rate with margin, ``TopicSpec.max_rate`` of the topic map),
- and the process's control loop is on time (``ReadGuard``: its current step began less than 1.5 periods ago,
  and, since it last was, no held reader was over its share within the last ``hold`` s).

Otherwise it is held to ``max_duty`` of wall time: past that it pauses and TCP holds the sender back. So a
legitimate fast stream (a recorder, a 200 Hz IMU catching up) is never slowed down, and a flood is cut to 10 % of
one core as soon as it is above its topic's rate or the control step is late. A subscription with neither a budget
nor a guard (a tool's, the benchmark's bare node) is never held.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger(__name__)

MAX_DUTY = 0.1  # share of wall time one incoming connection's reader may spend working when held
HOLD = 2.0  # s the readers stay held after the control loop was late, and after a held reader was last over its share
FRAME_BYTES = 4096  # bytes one frame may have within a budget (the sensors' messages are 0.1 to 1 KiB); longer: more
LATE_FRACTION = 0.5  # a control step more than this fraction of its period late threatens the next deadline


@dataclass(frozen=True)
class ReadBudget:
    """The traffic one connection of a topic may bring at full speed: ``rate`` frames a second (0: none, every
    connection is held to ``max_duty`` — the commands, which have no expected rate and never need 10 %), of which
    ``burst`` s at once (a sender catching up after a hiccup). A frame longer than ``frame_bytes`` counts as that
    many frames' worth, so huge messages at the rate are a flood too."""

    rate: float
    burst: float = 1.0
    max_duty: float = MAX_DUTY
    frame_bytes: int = FRAME_BYTES

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise ValueError(f'read budget rate must be finite and >= 0 frames/s, got {self.rate!r}')
        if not (math.isfinite(self.burst) and self.burst >= 0):
            raise ValueError(f'read budget burst must be finite and >= 0 s, got {self.burst!r}')
        _check_duty(self.max_duty)
        if self.frame_bytes < 1:
            raise ValueError(f'read budget frame_bytes must be >= 1, got {self.frame_bytes!r}')


class ReadGuard:
    """Shared by the TCPROS readers of one process and its control loop (pass one to ``Ros1Node(guard=)``): while the
    loop is late, every reader is held to ``max_duty``.

    ``follow(since_last, period)`` tells it how to see the loop: ``since_last()`` is the time since the current
    step began (None before the first); late is (1 + LATE_FRACTION) periods after that. Once late, readers stay held
    ``hold`` s, and ``hold`` s more from each time a held reader was still over its share (the flood goes on), so a
    sustained flood does not make the loop late once every ``hold`` s. Unfollowed, it never holds anyone.
    """

    def __init__(self, max_duty: float = MAX_DUTY, hold: float = HOLD) -> None:
        _check_duty(max_duty)
        if not (math.isfinite(hold) and hold >= 0):
            raise ValueError(f'read guard hold must be finite and >= 0 s, got {hold!r}')
        self.max_duty = max_duty
        self.hold = hold
        self._since_last: Callable[[], float | None] | None = None
        self._late_after = math.inf
        self._until = -math.inf  # monotonic time the readers are held until
        self._lock = threading.Lock()
        self.late_seen = 0  # times a reader found the loop late (and started a hold)

    def follow(self, since_last: Callable[[], float | None], period: float) -> None:
        """Watch a loop of ``period`` s: late once its current step began more than (1 + LATE_FRACTION) periods
        ago."""
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f'read guard period must be a positive number of s, got {period!r}')
        self._since_last, self._late_after = since_last, (1.0 + LATE_FRACTION) * period

    def pressed(self, now: float) -> bool:
        """True while readers must hold to ``max_duty`` (``now``: time.monotonic())."""
        if now < self._until:
            return True
        since_last = self._since_last
        if since_last is None:
            return False
        behind = since_last()
        if behind is None or behind <= self._late_after:
            return False
        with self._lock:
            self._until = now + self.hold
            self.late_seen += 1
        # at most one line per hold (>= HOLD s apart): says why the inputs slow down
        log.warning('control step %.3f s late: every ROS input held to %g %% of the time for %g s', behind,
                    100 * self.max_duty, self.hold)  # fmt: skip
        return True

    def over(self, now: float) -> None:
        """A held reader was over its share at ``now``: the flood goes on, keep holding."""
        self._until = max(self._until, now + self.hold)


def _check_duty(max_duty: float) -> None:
    if not (math.isfinite(max_duty) and 0 < max_duty <= 1):
        raise ValueError(f'max_duty must be in (0, 1], got {max_duty!r}')


class ReadMeter:
    """One connection's state against its budget and the guard: ``pause(frames, size, start, end, rested)`` is how
    long its reader must rest after working from ``start`` to ``end`` (monotonic s) on ``frames`` frames of ``size``
    bytes in all, having waited ``rested`` s in recv before (0 when it may go on)."""

    __slots__ = ('_budget', '_cap', '_guard', '_rate', '_stamp', '_tokens')

    def __init__(self, budget: ReadBudget | None, guard: ReadGuard | None) -> None:
        self._budget = budget
        self._guard = guard
        self._rate = budget.rate if budget is not None else 0.0
        self._cap = max(1.0, self._rate * budget.burst) if budget is not None and budget.rate > 0 else 0.0
        self._tokens = self._cap
        self._stamp = time.monotonic()

    def pause(self, frames: int, size: int, start: float, end: float, rested: float) -> float:
        budget, guard = self._budget, self._guard
        held = False
        duty = 1.0
        if budget is not None:
            if self._rate > 0:
                tokens = min(self._cap, self._tokens + (end - self._stamp) * self._rate)
                self._stamp = end
                cost = max(frames, size / budget.frame_bytes)
                held = tokens < cost
                self._tokens = max(0.0, tokens - cost)
            else:
                held = True
            duty = budget.max_duty
        pressed = guard if guard is not None and guard.pressed(end) else None
        if pressed is not None:
            held = True
            duty = min(duty, pressed.max_duty)
        if not held:
            return 0.0
        # work / (work + rest) <= duty, the time spent waiting in recv counting as rest
        pause = (end - start) * (1.0 / duty - 1.0) - rested
        if pressed is not None and pause > 0.001:
            pressed.over(end)
        return pause
