"""The devices the CLI and the links know: decoder, message builders and topic keys of each."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from drivers import bus_messages
from drivers.depth import DepthDecoder
from drivers.framing import StreamDecoder
from drivers.pathfinder import PathfinderDecoder
from drivers.rs485 import Rs485Decoder
from drivers.vn100 import Vn100Decoder
from proc_control.messages import TopicMap, TopicSpec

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


def jsonable(obj: Any) -> Any:
    """Plain JSON values: NaN/inf -> None, bytes -> hex, numpy -> lists, messages -> dicts of their fields."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, (bool, int, str)) or obj is None:
        return obj
    if isinstance(obj, (bytes, bytearray)):
        return bytes(obj).hex()
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.generic):
        return jsonable(obj.item())
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    fields = getattr(obj, '__dataclass_fields__', None)
    if fields is not None:
        return {name: jsonable(getattr(obj, name)) for name in fields if not name.startswith('__')}
    return str(obj)
