"""The devices the CLI and the links know: decoder, message builders and topic keys of each."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from drivers import bus_messages
from drivers.depth import DepthDecoder
from drivers.framing import StreamDecoder
from drivers.pathfinder import PathfinderDecoder
from drivers.rs485 import Rs485Decoder
from drivers.vn100 import Vn100Decoder
from proc_control.messages import TopicMap, TopicSpec
from proc_control.output import jsonable as jsonable  # re-exported: the drivers' CLIs use it

Builder = Callable[[Any, Any, float], Any]  # (types, frame, t) -> message or None


@dataclass(frozen=True)
class Device:
    """A driver kind: its stream decoder and the builder of its bus message(s) from decoded frames."""

    name: str
    decoder: Callable[[], StreamDecoder]
    build: Builder | None
    topic_key: str | None  # key in proc_control.messages.TopicMap
    extras: tuple[tuple[str, Builder], ...] = ()  # further (topic key, builder) outputs of the same frames

    def outputs(self, topics: TopicMap) -> tuple[tuple[TopicSpec, Builder], ...]:
        """(topic spec, builder) of each output, the main one first; empty for a device without messages."""
        if self.build is None or self.topic_key is None:
            return ()
        return ((topics[self.topic_key], self.build), *((topics[k], b) for k, b in self.extras))


DEVICES: Mapping[str, Device] = MappingProxyType(
    {
        'vn100': Device('vn100', Vn100Decoder, bus_messages.imu_message, 'imu'),
        'pathfinder': Device(
            'pathfinder',
            PathfinderDecoder,
            bus_messages.dvl_message,
            'dvl',
            (('dvl_ranges', bus_messages.dvl_ranges_message), ('dvl_altitude', bus_messages.dvl_altitude_message)),
        ),
        'depth': Device('depth', DepthDecoder, bus_messages.depth_message, 'depth'),
        'rs485': Device('rs485', Rs485Decoder, None, None),
    }
)
