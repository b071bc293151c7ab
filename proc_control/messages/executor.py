"""Runs a bus and its clock's timers in one thread, so callbacks and timers never race.

``run_until`` drives a SimClock (simulation, replay: deterministic); ``spin`` follows a WallClock (live).
"""

from __future__ import annotations

import threading

from proc_control.messages.bus import Bus
from proc_control.messages.clock import ClockError, SimClock

# Messages delivered between two looks at the timers in ``spin``: ~200 cheap sensor callbacks take a few ms.
DELIVERY_BATCH = 200


class Executor:
    """Runs the bus: delivers queued messages and fires the clock's timers, in simulated time (``run_until``)
    or on the wall clock (``spin``)."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.clock = bus.clock

    def run_until(self, t_end: float) -> None:
        """Simulated time: deliver messages and fire every timer due up to ``t_end``, in time order."""
        clock = self.clock
        if not isinstance(clock, SimClock):
            raise ClockError('run_until needs a SimClock; use spin() with a WallClock')
        self.bus.spin_once()
        while True:
            due = clock.next_due()
            if due is None or due > t_end + 1e-12:
                break
            clock.set(due)
            popped = clock.pop_due(due)
            if popped is not None:
                popped[1](popped[0])
            self.bus.spin_once()
        clock.set(t_end)
        self.bus.spin_once()

    def spin(self, stop: threading.Event, max_wait: float = 0.05, batch: int = DELIVERY_BATCH) -> None:
        """Wall time: until ``stop`` is set, deliver messages as they come and fire timers when due.

        At most ``batch`` messages are delivered between two looks at the timers, so a flood on any input delays
        a due timer (the control step) by at most ``batch`` callbacks; what the flood loses is decided by each
        subscription's queue (oldest dropped, see proc_control.messages.bus)."""
        if batch < 1:
            raise ValueError(f'batch must be >= 1, got {batch}')
        clock = self.clock
        while not stop.is_set():
            self.bus.spin_once(batch)
            now = clock.now()
            popped = clock.pop_due(now)
            while popped is not None:
                due, callback = popped
                callback(now if now - due > 1.0 else due)
                self.bus.spin_once(batch)
                now = clock.now()
                popped = clock.pop_due(now)
            nxt = clock.next_due()
            timeout = max_wait if nxt is None else min(max_wait, max(0.0, nxt - clock.now()))
            if timeout > 0:
                self.bus.wait(timeout)
