"""Older definitions of the shipped message types, still accepted on input (TCPROS and bags).

A ROS 1 type is identified by its md5sum, which changes when a field is added: the seed's 2021 ``AddPose`` (seed
Tableau 9: position, orientation, frame, speed, fine) has no ``rotation``, so a 2021 publisher or bag does not match
SONIA's later AddPose. Each older definition here is decoded with its own text and upgraded to the current type, a
field it lacks taking the value that reproduces the old behaviour. Only input is concerned: the project always
publishes and records the current definitions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from proc_control.messages.errors import MessageError
from proc_control.messages.types import MessageTypes, ros1_name, store_name


@dataclass(frozen=True)
class LegacyDefinition:
    """One older definition of ``typename``: its .msg text and the values of the fields it lacks."""

    typename: str  # the type's ROS 1 name, as on the wire and in bags (pkg/Name)
    version: str  # a label for messages and logs
    text: str  # .msg text of that version
    missing: Mapping[str, Any] = field(default_factory=dict)  # current field -> value giving the old behaviour
    why: str = ''  # what the missing values mean, for the log

    @property
    def store_name(self) -> str:
        """The name it is registered under beside the current type (the md5sum does not depend on the name)."""
        pkg, name = self.typename.split('/')
        return f'{pkg}_{self.version}/{name}'


LEGACY_DEFINITIONS = (
    LegacyDefinition(
        'sonia_common/AddPose',
        '2021',
        'geometry_msgs/Point position\ngeometry_msgs/Vector3 orientation\nuint8 frame\nuint8 speed\nfloat64 fine\n',
        MappingProxyType({'rotation': True}),
        # the seed interpolated the waypoints' quaternions with MATLAB's waypointTrajectory (slerp): the short way
        'rotation = true (the seed turned the short way: slerp of its waypointTrajectory)',
    ),
)

LEGACY_TYPENAMES = frozenset(d.typename for d in LEGACY_DEFINITIONS)  # types with an older definition accepted


class LegacyTypes:
    """The legacy definitions known for ``types``' message types: md5sum -> upgrade (old bytes -> current message)."""

    def __init__(self, types: MessageTypes, definitions: tuple[LegacyDefinition, ...] = LEGACY_DEFINITIONS) -> None:
        self.types = types
        wanted = [d for d in definitions if types.has(d.typename)]
        self._types = types.with_definitions({d.store_name: d.text for d in wanted}) if wanted else types
        self._by_type: dict[str, dict[str, LegacyDefinition]] = {}
        for d in wanted:
            md5 = self._types.md5sum(d.store_name)
            if md5 != types.md5sum(d.typename):
                self._by_type.setdefault(d.typename, {})[md5] = d

    def md5sums(self, typename: str) -> dict[str, LegacyDefinition]:
        """Older md5sum -> definition, for one type (empty when it has none)."""
        return dict(self._by_type.get(ros1_name(typename), {}))

    def definition(self, typename: str, md5: str) -> LegacyDefinition | None:
        return self._by_type.get(ros1_name(typename), {}).get(md5)

    def decode(self, typename: str, md5: str, data: bytes | memoryview) -> Any:
        """Bytes of the older definition ``md5`` of ``typename`` -> a message of the current definition."""
        legacy = self.definition(typename, md5)
        if legacy is None:
            raise MessageError(f'{ros1_name(typename)}: no older definition with md5 {md5}')
        old = self._types.deserialize(data, legacy.store_name)
        current = {name for name, _ in self.types.store.fielddefs[store_name(legacy.typename)][1]}
        fields = {name: getattr(old, name) for name in current if hasattr(old, name)}
        fields.update({k: v for k, v in legacy.missing.items() if k not in fields})
        return self.types.new(legacy.typename, **fields)

    def upgrader(self, typename: str, md5: str) -> Upgrade:
        """Old bytes -> current bytes of ``typename`` (for raw paths: the TCPROS bridge)."""
        name = ros1_name(typename)
        legacy = self.definition(name, md5)
        if legacy is None:
            raise MessageError(f'{name}: no older definition with md5 {md5}')
        return Upgrade(self, name, md5, f'the {legacy.version} definition, read with {legacy.why}')

    def upgraders(self, typename: str) -> dict[str, Upgrade]:
        """Every older md5sum of ``typename`` -> its `Upgrade` (what a TCPROS subscription accepts besides)."""
        return {md5: self.upgrader(typename, md5) for md5 in self.md5sums(typename)}


@dataclass(frozen=True, eq=False)
class Upgrade:
    """Callable: bytes of one older definition -> bytes of the current one; str() says what it fills in."""

    legacy: LegacyTypes
    typename: str
    md5: str
    note: str

    def __call__(self, data: bytes) -> bytes:
        return self.legacy.types.serialize(self.legacy.decode(self.typename, self.md5, data), self.typename)

    def __str__(self) -> str:
        return self.note
