"""ROS 1 message types: rosbags' Noetic store plus the shipped sonia_common and gazebo_msgs definitions.

Type names are accepted in either ROS 1 form (``sensor_msgs/Imu``) or rosbags form (``sensor_msgs/msg/Imu``);
methods answer in ROS 1 form where a name leaves this module (connection headers, bag records).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from proc_control.messages.errors import MessageError, UnknownTypeError
from proc_control.messages.fastdecode import compile_decoder

_NUMPY_BASE = {
    'bool': np.bool_,
    'int8': np.int8,
    'uint8': np.uint8,
    'byte': np.uint8,
    'char': np.uint8,
    'int16': np.int16,
    'uint16': np.uint16,
    'int32': np.int32,
    'uint32': np.uint32,
    'int64': np.int64,
    'uint64': np.uint64,
    'float32': np.float32,
    'float64': np.float64,
}
_SHIPPED_PACKAGES = ('sonia_common', 'gazebo_msgs')


@functools.lru_cache(maxsize=4096)  # pure, and on every publish: the same few names over and over
def store_name(typename: str) -> str:
    """``pkg/Name`` or ``pkg/msg/Name`` -> rosbags' ``pkg/msg/Name``."""
    parts = typename.strip('/').split('/')
    if len(parts) == 2:
        return f'{parts[0]}/msg/{parts[1]}'
    if len(parts) == 3 and parts[1] == 'msg':
        return typename.strip('/')
    raise UnknownTypeError(f'malformed message type name {typename!r} (expected package/Name)')


@functools.lru_cache(maxsize=4096)
def ros1_name(typename: str) -> str:
    """``pkg/msg/Name`` or ``pkg/Name`` -> ROS 1's ``pkg/Name``."""
    pkg, _, name = store_name(typename).split('/')
    return f'{pkg}/{name}'


def shipped_definitions() -> dict[str, str]:
    """The .msg files shipped inside this package, keyed by ``pkg/msg/Name``."""
    root = resources.files('proc_control.messages') / 'msg'
    defs: dict[str, str] = {}
    for pkg in _SHIPPED_PACKAGES:
        for entry in sorted((root / pkg).iterdir(), key=lambda e: e.name):
            if entry.name.endswith('.msg'):
                defs[f'{pkg}/msg/{entry.name[:-4]}'] = entry.read_text(encoding='utf-8')
    return defs


@dataclass(frozen=True)
class MessageTypes:
    """One typestore with ROS 1 serialisation, md5sums, full definitions and default constructors."""

    store: Typestore
    # typename -> (class, field names, field descriptions), filled on first use: new() is on every hot path
    _plans: dict[str, tuple[type, frozenset[str], tuple[Any, ...]]] = field(
        default_factory=dict, repr=False, compare=False
    )
    # typename -> (store name, decoder), filled on first use: on every received or replayed message
    _decoders: dict[str, tuple[str, Callable[[bytes], Any]]] = field(default_factory=dict, repr=False, compare=False)

    # -- lookup -------------------------------------------------------------------------------------------
    def has(self, typename: str) -> bool:
        try:
            return store_name(typename) in self.store.types
        except UnknownTypeError:
            return False

    def cls(self, typename: str) -> type:
        name = store_name(typename)
        try:
            return self.store.types[name]
        except KeyError:
            raise UnknownTypeError(f'unknown message type {ros1_name(name)!r}') from None

    def md5sum(self, typename: str) -> str:
        return self._msgdef(typename)[1]

    def definition(self, typename: str) -> str:
        """The full ROS 1 message definition (with dependencies), as genpy puts in bag and TCPROS headers."""
        return self._msgdef(typename)[0]

    def _msgdef(self, typename: str) -> tuple[str, str]:
        name = store_name(typename)
        if name not in self.store.types:
            raise UnknownTypeError(f'unknown message type {ros1_name(name)!r}')
        return self.store.generate_msgdef(name, ros_version=1)

    # -- wire ---------------------------------------------------------------------------------------------
    def serialize(self, msg: Any, typename: str | None = None) -> bytes:
        name = store_name(typename) if typename else msg.__msgtype__
        try:
            return bytes(self.store.serialize_ros1(msg, name))
        except (AttributeError, TypeError, ValueError, KeyError) as exc:
            raise MessageError(f'cannot serialise {ros1_name(name)}: {exc}') from exc

    def deserialize(self, data: bytes | memoryview, typename: str) -> Any:
        name, decode = self.decoder(typename)
        try:
            return decode(data if type(data) is bytes else bytes(data))
        except Exception as exc:  # rosbags raises several kinds on truncated or garbage bytes
            raise MessageError(f'cannot deserialise {len(data)} bytes as {ros1_name(name)}: {exc}') from exc

    def decoder(self, typename: str) -> tuple[str, Callable[[bytes], Any]]:
        """(store name, ``bytes -> message``) of ``typename``, made once per type: the decoder generated by
        `fastdecode` (the same objects as rosbags', faster), else rosbags' own. The function raises on bytes
        that do not match the definition; `deserialize` turns that into a MessageError."""
        decoder = self._decoders.get(typename)
        if decoder is None:
            name = store_name(typename)
            self.cls(name)
            decode = compile_decoder(self.store, name)
            if decode is None:
                decode = functools.partial(self.store.deserialize_ros1, typename=name)
            decoder = self._decoders[typename] = (name, decode)
        return decoder

    # -- construction -------------------------------------------------------------------------------------
    def new(self, typename: str, **fields: Any) -> Any:
        """A message with every field defaulted (zeros, empty strings and sequences) and ``fields`` applied."""
        name = store_name(typename)
        cls = self.cls(name)
        _, fielddefs = self.store.fielddefs[name]
        names = {fname for fname, _ in fielddefs}
        unknown = set(fields) - names
        if unknown:
            raise MessageError(f'{ros1_name(name)} has no field(s) {", ".join(sorted(unknown))}')
        values = {fname: fields[fname] if fname in fields else self._default(desc) for fname, desc in fielddefs}
        return cls(**values)

    def constants(self, typename: str) -> dict[str, Any]:
        consts, _ = self.store.fielddefs[store_name(typename)]
        return {cname: value for cname, _, value in consts}

    def _default(self, desc: tuple[Any, Any]) -> Any:
        kind, detail = desc
        kind = int(kind)
        if kind == 1:  # BASE
            base = detail[0]
            if base == 'string':
                return ''
            if base == 'bool':
                return False
            if base.startswith('float'):
                return 0.0
            return 0
        if kind == 2:  # NAME (nested message, also time/duration)
            return self.new(detail)
        inner, count = detail
        if int(inner[0]) == 1 and inner[1][0] in _NUMPY_BASE:
            return np.zeros(count if kind == 3 else 0, dtype=_NUMPY_BASE[inner[1][0]])
        if kind == 3:  # fixed array of strings or messages
            return [self._default(inner) for _ in range(count)]
        return []

    # -- extension ----------------------------------------------------------------------------------------
    def with_definitions(self, definitions: dict[str, str]) -> MessageTypes:
        """A new MessageTypes that also knows ``definitions`` (``pkg/Name`` -> .msg text); this one is unchanged."""
        missing = {store_name(k): v for k, v in definitions.items() if not self.has(k)}
        if not missing:
            return self
        return MessageTypes(_build_store(self._extra | missing))

    @property
    def _extra(self) -> dict[str, str]:
        return dict(getattr(self.store, '_sonia_extra', {}))


def _build_store(extra: dict[str, str]) -> Typestore:
    store = get_typestore(Stores.ROS1_NOETIC)
    types: dict[str, Any] = {}
    for name, text in extra.items():
        types.update(get_types_from_msg(text, name))
    try:
        store.register(types)
    except Exception as exc:
        raise MessageError(f'cannot register message definitions: {exc}') from exc
    store._sonia_extra = dict(extra)  # type: ignore[attr-defined]  # remembered for with_definitions()
    return store


@functools.cache
def default_types() -> MessageTypes:
    """The project's typestore (Noetic + shipped .msg files); built once, never mutated."""
    return MessageTypes(_build_store(shipped_definitions()))
