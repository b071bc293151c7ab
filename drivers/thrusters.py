"""The thruster provider: thruster_pwm on the bus -> SONIA's RS-485 PWM frames on the board's serial port, and
one neutral frame when it stops (the board and the ESCs keep the last PWM they were given).

Run by ``python -m drivers thrusters`` (drivers.cmd_thrusters: signals, ROS 1) and embedded as is by the HIL bench
(sim.hil), so that both exercise the same conversion, link and neutral frame on close.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from drivers.adapters import ThrusterBridge
from drivers.bus_messages import pwm_message
from drivers.links import SerialReader
from drivers.rs485 import Rs485Decoder, Rs485Ids
from proc_control.config import VehicleConfig
from proc_control.messages import Bus, TopicMap

NODE_NAME = 'provider_thruster'  # SONIA's provider


class ThrusterProvider:
    """thruster_pwm on ``bus`` -> RS-485 frames on ``port`` for the vehicle ``cfg``; neutral frame on close.

    ``serve(stop)`` delivers the bus's messages (the conversion runs in that thread) until ``stop`` is set.
    """

    def __init__(
        self, bus: Bus, cfg: VehicleConfig, topics: TopicMap, port: str, baud: int = 115200, **link: Any
    ) -> None:
        self.bus = bus
        self.cfg = cfg
        self.topics = topics
        # The board's replies (if any) are decoded and dropped: only the counters say they came.
        self.reader = SerialReader(port, Rs485Decoder(), None, baud=baud, **link)
        power = cfg.power
        self.bridge = ThrusterBridge(
            bus,
            topics.name('thruster_pwm'),
            topics.name('rs485_tx'),
            Rs485Ids.from_types(bus.types),
            write=self.reader.write,
            slave=power.rs485_slave,
            pwm_range=(power.pwm_min, power.pwm_max),
        )
        self.neutral_sent: bool | None = None  # None until close()

    def start(self, connect_wait: float = 0.0) -> bool:
        """Start the port's thread; True when the port is open within ``connect_wait`` s (else it keeps trying)."""
        self.reader.start()
        return self.reader.connected.wait(connect_wait) if connect_wait else self.reader.connected.is_set()

    def serve(self, stop: threading.Event, duration: float | None = None) -> None:
        end = None if duration is None else time.monotonic() + duration
        while not stop.is_set() and (end is None or time.monotonic() < end):
            if self.bus.wait(0.05):
                self.bus.spin_once()

    def send_neutral(self, connect_wait: float = 0.5) -> bool:
        """One frame with every thruster at pwm_neutral; waits up to ``connect_wait`` s for a lost port to return."""
        self.reader.connected.wait(connect_wait)
        sent = self.bridge.sent
        self.bridge.on_pwm(pwm_message(self.bus.types, [self.cfg.power.pwm_neutral] * self.cfg.n_thrusters))
        return self.bridge.sent > sent

    def close(self) -> None:
        """Stop taking commands, send the neutral frame, close the port."""
        self.bridge.subscription.close()
        self.neutral_sent = self.send_neutral()
        self.reader.close()

    def stats(self) -> dict[str, Any]:
        b = self.bridge
        return {
            'sent': b.sent,
            'failed': b.failed,
            'clipped': b.clipped,
            'refused': b.refused,
            'neutral_sent': self.neutral_sent,
            'slave': self.cfg.power.rs485_slave,
            'link': self.reader.stats(),
        }
