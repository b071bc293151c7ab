"""Which message types of a file this project can decode, and how.

Per connection, compared with the project's typestore by md5sum:
- ``current``: same type and md5sum as the project's: decoded with the project's classes (what the node expects);
- ``file-definition``: a type the project does not know: decoded with the definition stored in the file
  (``MessageTypes.with_definitions``) and passed through unchanged on output;
- ``legacy``: a known name with an older md5sum this project still accepts (`proc_control.messages.legacy`: the
  seed's 2021 AddPose): decoded with that definition and upgraded to the current one, the fields it lacks taking
  the old behaviour;
- ``different``: a known name with another md5sum (an older or newer definition): not decoded, passed through
  raw, reported;
- ``undecodable``: no usable definition stored (or it does not reproduce the stored md5sum): passed through raw.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from bag_tools.writer import ConnectionInfo
from proc_control.messages import (
    LEGACY_TYPENAMES,
    LegacyTypes,
    MessageError,
    MessageTypes,
    UnknownTypeError,
    ros1_name,
    store_name,
)

_SEPARATOR = '=' * 80


@dataclass(frozen=True)
class TypeCheck:
    """A recorded message type against the current definition: both md5sums and the verdict."""

    typename: str
    md5_file: str
    md5_current: str | None
    status: str  # current | file-definition | legacy | different | undecodable
    detail: str = ''


def split_definition(typename: str, msgdef: str) -> dict[str, str]:
    """A full ROS 1 definition (main text + ``MSG: pkg/Name`` sections) -> {pkg/Name: text}."""
    out: dict[str, str] = {}
    name = typename
    lines: list[str] = []
    for line in msgdef.splitlines():
        if line.strip() == _SEPARATOR:
            out[name] = '\n'.join(lines) + '\n'
            name, lines = '', []
            continue
        if not name and line.startswith('MSG: '):
            name = line[5:].strip()
            continue
        lines.append(line)
    if name:
        out[name] = '\n'.join(lines) + '\n'
    return out


class Decoder:
    """Deserialises the messages of one file's connections (see the module docstring for the statuses)."""

    def __init__(self, types: MessageTypes, connections: Mapping[int, ConnectionInfo]) -> None:
        self.base = types
        self.checks: dict[int, TypeCheck] = {}
        unknown: dict[str, str] = {}
        for conn in connections.values():
            if conn.typename and not types.has(conn.typename) and conn.msgdef:
                for name, text in split_definition(conn.typename, conn.msgdef).items():
                    if not types.has(name):
                        unknown.setdefault(name, text)
        self.types = types
        older = any(c.typename and ros1_name(c.typename) in LEGACY_TYPENAMES for c in connections.values())
        self._legacy = LegacyTypes(types) if older else None
        if unknown:
            try:
                self.types = types.with_definitions(unknown)
            except MessageError as exc:
                self._definition_error = str(exc)
        for cid, conn in connections.items():
            self.checks[cid] = self._check(conn)
        self._ok = {cid for cid, c in self.checks.items() if c.status in ('current', 'file-definition', 'legacy')}
        self._names = {cid: store_name(connections[cid].typename) for cid in self._ok}
        self._older = {cid: (connections[cid].typename, connections[cid].md5sum) for cid in self._ok
                       if self.checks[cid].status == 'legacy'}  # fmt: skip
        self._decoder = self.types.decoder  # per type: generated (proc_control.messages.fastcodec) or rosbags'

    def _check(self, conn: ConnectionInfo) -> TypeCheck:
        name = conn.typename
        if not name:
            return TypeCheck(name, conn.md5sum, None, 'undecodable', 'no schema stored')
        if self.base.has(name):
            current = self.base.md5sum(name)
            if not conn.md5sum or conn.md5sum == current:
                return TypeCheck(name, conn.md5sum or current, current, 'current')
            legacy = self._legacy.definition(name, conn.md5sum) if self._legacy is not None else None
            if legacy is not None:
                return TypeCheck(
                    name, conn.md5sum, current, 'legacy', f'{ros1_name(name)}: the {legacy.version} definition, read '
                    f'with {legacy.why}'
                )  # fmt: skip
            return TypeCheck(
                name,
                conn.md5sum,
                current,
                'different',
                f'{name} in the file has md5 {conn.md5sum}, the current definition {current}: another definition',
            )
        try:
            md5 = self.types.md5sum(name)
        except (UnknownTypeError, MessageError):
            reason = getattr(self, '_definition_error', 'no definition stored')
            return TypeCheck(name, conn.md5sum, None, 'undecodable', f'{name}: unknown type ({reason})')
        if conn.md5sum and md5 != conn.md5sum:
            return TypeCheck(
                name, conn.md5sum, None, 'undecodable', f'{name}: stored definition gives md5 {md5}, not {conn.md5sum}'
            )
        return TypeCheck(
            name, conn.md5sum or md5, None, 'file-definition', f'{name}: unknown type, definition from file'
        )

    def can_decode(self, cid: int) -> bool:
        return cid in self._ok

    def fast(self, cid: int) -> Callable[[bytes], Any] | None:
        """``bytes -> message`` of a connection decoded as it is (current or file-definition type), for a loop
        that decodes every message of it; None otherwise. It raises whatever the generated decoder raises on bad
        bytes: call :meth:`decode` again then, for the MessageError that says why."""
        name = self._names.get(cid)
        if name is None or cid in self._older:
            return None
        return self._decoder(name)[1]

    def decode(self, cid: int, data: bytes | memoryview) -> Any:
        """The message, or raise MessageError (undecodable type or bytes that do not match the definition)."""
        name = self._names.get(cid)
        if name is None:
            check = self.checks.get(cid)
            raise MessageError(check.detail if check else f'unknown connection {cid}')
        older = self._older.get(cid)
        if older is not None and self._legacy is not None:
            return self._legacy.decode(older[0], older[1], data)
        try:  # the per-message cost of info and replay
            return self._decoder(name)[1](data if type(data) is bytes else bytes(data))
        except Exception as exc:  # rosbags raises several kinds on truncated or garbage bytes
            raise MessageError(f'cannot deserialise {len(data)} bytes as {ros1_name(name)}: {exc}') from exc
