"""Bus adapters: decoded driver items -> bus messages (:class:`SensorDriver`), thruster_pwm on the bus -> RS-485
(:class:`ThrusterBridge`).

They know the bus and the message builders, not the ports: the port threads that feed them (or that they write to)
are in :mod:`drivers.links`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

from drivers import bus_messages
from drivers.framing import DriverError, Rejected
from proc_control.limits import DEFAULT_LIMITS, Limits, RejectionLog, sensor_check

LOG = logging.getLogger(__name__)


class SensorDriver:
    """Turns decoded items into bus messages and publishes them on one topic (and extra ones); counts what it skipped.

    ``build(types, item, t)`` returns a message or None (an error reply, an invalid ensemble); rejected frames are
    only counted (the decoder's stats say why). ``extras`` are further ``(topic, typename, build)`` outputs of the
    same items (the DVL's beam ranges and altitude), each built independently of the main message; ``published``
    and ``skipped`` count the main topic, ``extra_published`` counts per extra topic.

    Before publishing, the main message is checked against the plausibility limits (proc_control.limits, the same
    check the node applies to its inputs; ``limits`` defaults to the sensors' specifications): an implausible one
    (a 100 rad/s rate in a CRC-valid frame, a 1e96 m/s PD6 line, a depth no float32 holds) is not published,
    counted in ``implausible`` and logged, so a driver never publishes an implausible value.
    """

    def __init__(
        self,
        bus: Any,
        topic: str,
        typename: str,
        build: Callable[[Any, Any, float], Any],
        extras: Sequence[tuple[str, str, Callable[[Any, Any, float], Any]]] = (),
        limits: Limits = DEFAULT_LIMITS,
    ) -> None:
        self.bus = bus
        self.build = build
        self.check = sensor_check(typename, limits)
        self.implausible = 0
        self.rejections = RejectionLog(LOG, f'driver {topic}')
        self.publisher = bus.advertise(topic, typename)
        self.extras = tuple((bus.advertise(t, typename_), b) for t, typename_, b in extras)
        self.published = 0
        self.skipped = 0
        self.rejected = 0
        self.extra_published = {t: 0 for t, _, _ in extras}

    def handle(self, item: Any) -> None:
        if isinstance(item, Rejected):
            self.rejected += 1
            return
        t = self.bus.clock.now()
        msg = self.build(self.bus.types, item, t)
        reason = None if msg is None or self.check is None else self.check(msg)
        if reason:
            self.implausible += 1
            self.rejections.reject(getattr(item, 'kind', type(item).__name__), reason, t)
            return  # nothing of an implausible frame is published, its extras neither
        if msg is None:
            self.skipped += 1
        else:
            self.publisher.publish(msg)
            self.published += 1
        for publisher, build in self.extras:
            extra = build(self.bus.types, item, t)
            if extra is not None:
                publisher.publish(extra)
                self.extra_published[publisher.topic] += 1


class ThrusterBridge:
    """thruster_pwm (UInt16MultiArray) on the bus -> SendRS485Msg on the bus and/or bytes on an RS-485 port.

    Values outside ``pwm_range`` (the vehicle's power.pwm_min/max) are clipped and counted.

    Runs in the subscriber's callback (bus.spin_once thread); the port write has a short timeout and a failure
    is counted, never raised, so the control loop is not blocked by a missing board.
    """

    def __init__(
        self,
        bus: Any,
        pwm_topic: str,
        rs485_topic: str | None,
        ids: Any,
        write: Callable[[bytes], bool] | None = None,
        slave: int | None = None,
        pwm_range: tuple[int, int] = (1100, 1900),
    ) -> None:
        self.bus = bus
        self.pwm_range = pwm_range
        self.clipped = 0
        self.ids = ids
        self.slave = slave
        self.write = write
        self.sent = 0
        self.failed = 0
        self.refused = 0
        self.publisher = bus.advertise(rs485_topic, 'sonia_common/SendRS485Msg') if rs485_topic else None
        self.subscription = bus.subscribe(pwm_topic, 'std_msgs/UInt16MultiArray', self.on_pwm)

    def on_pwm(self, msg: Any) -> None:
        lo, hi = self.pwm_range
        values = [int(v) for v in msg.data]
        if any(not lo <= v <= hi for v in values):
            # Never pass an out-of-range command to the ESCs: clip, and count it (the node should not send one).
            self.clipped += 1
            msg = bus_messages.pwm_message(self.bus.types, [min(hi, max(lo, v)) for v in values])
        try:
            send = bus_messages.rs485_message(self.bus.types, msg, self.ids, self.slave)
        except DriverError:
            self.refused += 1  # not 8 values, or out of u16 range
            return
        if self.publisher is not None:
            self.publisher.publish(send)
        if self.write is not None:
            if self.write(bus_messages.rs485_bytes(send)):
                self.sent += 1
            else:
                self.failed += 1
