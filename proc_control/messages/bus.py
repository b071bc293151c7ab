"""The in-process message bus: typed topics with ROS 1 names, latching, bounded queues.

Drop policy (as rospy's): each subscription has its own queue of ``queue_size`` messages; when it is full the
OLDEST message is dropped and the subscription's ``dropped`` counter grows. A publisher only appends to queues,
so a slow subscriber never blocks it. ``queue_size=None`` means unbounded (for recorders drained every step).

Delivery happens in ``spin_once()``, in global publish order across all subscriptions, in the thread that calls
it. A simulation or replay calls it after each event (deterministic); a live process runs ``Executor.spin``.
"""

from __future__ import annotations

import itertools
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from proc_control.messages.clock import Clock
from proc_control.messages.errors import MessageError
from proc_control.messages.types import MessageTypes, ros1_name

_READY_COMPACT = 100_000  # entries of dropped messages pile up when nobody spins: rebuilt from the queues past this


class BusError(MessageError):
    """A topic was used with a type other than its own."""


@dataclass(frozen=True, slots=True)  # slots: one is made per message
class Envelope:
    """A message as the bus carries it: topic, type, publish time (clock seconds) and sequence number."""

    topic: str
    typename: str
    msg: Any
    t: float
    seq: int


@dataclass
class _Topic:
    name: str
    typename: str
    latched: bool = False
    last: Envelope | None = None
    subscriptions: list[Subscription] = field(default_factory=list)


class Subscription:
    """One subscriber of a topic: its callback, or a bounded queue (the oldest dropped and counted)."""

    def __init__(self, bus: Bus, topic: str, callback: Callable[[Any], None] | None, queue_size: int | None) -> None:
        if queue_size is not None and queue_size < 1:
            raise BusError(f'queue_size must be >= 1 or None, got {queue_size}')
        self.topic = topic
        self.callback = callback
        self.queue: deque[Envelope] = deque(maxlen=queue_size)
        self.dropped = 0
        self.received = 0
        self.closed = False
        self._bus = bus

    def push(self, env: Envelope) -> None:
        if self.queue.maxlen is not None and len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(env)
        self.received += 1
        if self.callback is not None:
            ready = self._bus._ready
            ready.append((env.seq, self))
            if len(ready) > _READY_COMPACT:
                self._bus._compact_ready()

    def take(self) -> list[Envelope]:
        """Pull-style use: everything queued, oldest first (for subscriptions without a callback)."""
        with self._bus.lock:
            out = list(self.queue)
            self.queue.clear()
        return out

    def close(self) -> None:
        self._bus.unsubscribe(self)


class Publisher:
    """A handle to publish one topic with one message type on the bus."""

    def __init__(self, bus: Bus, topic: str, typename: str) -> None:
        self.topic = topic
        self.typename = typename
        self._bus = bus

    def publish(self, msg: Any) -> None:
        self._bus.publish(self.topic, msg, self.typename)


class Bus:
    """Publish/subscribe between the parts of one process."""

    def __init__(self, types: MessageTypes, clock: Clock) -> None:
        self.types = types
        self.clock = clock
        self.lock = threading.RLock()
        self._wake = threading.Condition(self.lock)
        self._topics: dict[str, _Topic] = {}
        self._seq = itertools.count()
        self._taps: tuple[Callable[[Envelope], None], ...] = ()  # replaced, never mutated: publish reads it unlocked
        self._waiters = 0  # threads in wait(): publish notifies only when there is one
        # (seq, subscription) in publish order, one per queued message of a callback subscription: spin_once
        # follows it instead of scanning every queue. An entry whose message was dropped (or taken) is skipped.
        self._ready: deque[tuple[int, Subscription]] = deque()

    # -- topics -------------------------------------------------------------------------------------------
    def _topic(self, name: str, typename: str, latched: bool = False) -> _Topic:
        typename = ros1_name(typename)
        with self.lock:
            top = self._topics.get(name)
            if top is None:
                self.types.cls(typename)
                top = self._topics[name] = _Topic(name, typename, latched)
            elif top.typename != typename:
                raise BusError(f'topic {name} carries {top.typename}, not {typename}')
            top.latched = top.latched or latched
            return top

    def topics(self) -> dict[str, str]:
        with self.lock:
            return {name: top.typename for name, top in self._topics.items()}

    def advertise(self, topic: str, typename: str, latched: bool = False) -> Publisher:
        top = self._topic(topic, typename, latched)
        return Publisher(self, topic, top.typename)

    def subscribe(
        self,
        topic: str,
        typename: str,
        callback: Callable[[Any], None] | None = None,
        queue_size: int | None = 100,
    ) -> Subscription:
        """Subscribe; a latched topic's last message is queued for the new subscriber at once."""
        with self.lock:
            top = self._topic(topic, typename)
            sub = Subscription(self, topic, callback, queue_size)
            top.subscriptions.append(sub)
            if top.latched and top.last is not None:
                sub.push(top.last)
                if self._waiters:
                    self._wake.notify_all()
            return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self.lock:
            sub.closed = True
            top = self._topics.get(sub.topic)
            if top and sub in top.subscriptions:
                top.subscriptions.remove(sub)

    def add_tap(self, tap: Callable[[Envelope], None]) -> None:
        """``tap(envelope)`` sees every published message synchronously (recorders, bridges). Keep it cheap."""
        with self.lock:
            self._taps = (*self._taps, tap)

    def remove_tap(self, tap: Callable[[Envelope], None]) -> None:
        with self.lock:
            if tap in self._taps:
                taps = list(self._taps)
                taps.remove(tap)
                self._taps = tuple(taps)

    # -- data ---------------------------------------------------------------------------------------------
    def publish(self, topic: str, msg: Any, typename: str | None = None) -> None:
        own = ros1_name(msg.__msgtype__)
        typename = ros1_name(typename) if typename else own
        if own != typename:
            raise BusError(f'message of type {own} published on {topic} as {typename}')
        with self.lock:
            top = self._topics.get(topic)
            if top is None or top.typename != typename:
                top = self._topic(topic, typename)  # creates it, or raises on a type mismatch
            env = Envelope(topic, top.typename, msg, self.clock.now(), next(self._seq))
            if top.latched:
                top.last = env
            for sub in top.subscriptions:
                sub.push(env)
            taps = self._taps
            if self._waiters:
                self._wake.notify_all()
        for tap in taps:
            tap(env)

    def _compact_ready(self) -> None:
        """Rebuild the delivery order from what the queues still hold (bounded by their sizes)."""
        with self.lock:
            entries = sorted(
                (
                    (env.seq, id(sub), sub)
                    for top in self._topics.values()
                    for sub in top.subscriptions
                    if sub.callback
                    for env in sub.queue
                ),
                key=lambda e: (e[0], e[1]),
            )
            self._ready = deque((seq, sub) for seq, _, sub in entries)

    def pending(self) -> int:
        with self.lock:
            return sum(len(s.queue) for t in self._topics.values() for s in t.subscriptions if s.callback)

    def spin_once(self, limit: int | None = None) -> int:
        """Deliver queued messages to callbacks in publish order; returns how many were delivered."""
        delivered = 0
        while limit is None or delivered < limit:
            with self.lock:
                ready = self._ready
                while ready:
                    seq, sub = ready.popleft()
                    queue = sub.queue
                    if queue and queue[0].seq == seq and not sub.closed:
                        break
                else:
                    return delivered
                env = queue.popleft()
                callback = sub.callback
            assert callback is not None
            callback(env.msg)
            delivered += 1
        return delivered

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until a callback has something queued; True when it has."""
        with self._wake:
            if self.pending():
                return True
            self._waiters += 1
            try:
                self._wake.wait(timeout)
            finally:
                self._waiters -= 1
            return self.pending() > 0

    def new(self, typename: str, /, **fields: Any) -> Any:
        return self.types.new(typename, **fields)
