"""Writers for ROS 1 bags (.bag, format 2.0) and ROS1-profile MCAP (.mcap), chosen by the file's extension.

One writer for the whole project (the reader is :mod:`bag_tools.reader`): the simulator records bus traffic with
``BagRecorder`` (a bus tap), and bag_tools writes converted and replayed files with ``BagWriter`` (raw bytes, so
types it does not know keep the md5sum and definition stored in the source file).

The ROS 1 bag layout is written here (``_Ros1Writer``), not borrowed from a library's internals: records, chunks,
per-chunk index data and the closing connection and chunk-info records, in the field order rosbag and rosbags use
(so files are byte-identical to what rosbags' writer produced before). MCAP goes through the ``mcap`` library's
public writer.

Output is written to a temporary file in the destination's folder and renamed onto ``path`` only by ``close()``:
a crash or an exception never leaves a half-written file under the final name.

LZ4 in .bag: roslz4 (C++ rosbag and the Python ``rosbag`` module) rejects LZ4 frames with linked blocks or a
content-size field as "malformed data"; it accepts exactly the frames it writes itself: independent blocks, no
block checksum, no content size, a content checksum, 1 MB block size.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, TypeVar

import lz4.frame

from proc_control.messages.bus import Envelope
from proc_control.messages.types import MessageTypes, ros1_name
from proc_control.output import temp_path

BAG_COMPRESSIONS = ('none', 'bz2', 'lz4')
MCAP_COMPRESSIONS = ('none', 'lz4', 'zstd')
MCAP_PROFILE = 'ros1'
LIBRARY = 'sonia-control'


class RecordingError(Exception):
    """A recording could not be written (bad path, extension or compression, writer misuse)."""


@dataclass(frozen=True)
class ConnectionInfo:
    """What a bag stores about one topic: ROS 1 type name, md5sum and full definition (as genpy writes them)."""

    topic: str
    typename: str
    md5sum: str
    msgdef: str
    latching: bool = False
    callerid: str | None = None


def container_of(path: str | Path) -> str:
    """``'bag'`` or ``'mcap'`` from the file extension, else RecordingError."""
    suffix = Path(path).suffix.lower()
    if suffix == '.bag':
        return 'bag'
    if suffix == '.mcap':
        return 'mcap'
    raise RecordingError(f'{path}: unknown output format {suffix or "(no extension)"!r}; use .bag or .mcap')


def check_compression(path: str | Path, compression: str) -> str:
    """Validate ``compression`` for the container chosen by ``path``; returns the container."""
    kind = container_of(path)
    allowed = BAG_COMPRESSIONS if kind == 'bag' else MCAP_COMPRESSIONS
    if compression not in allowed:
        raise RecordingError(
            f'{path}: compression {compression!r} is not supported by the {kind} format (choose {", ".join(allowed)})'
        )
    return kind


def roslz4_compress(data: bytes) -> bytes:
    """An LZ4 frame in the exact layout roslz4 decodes (see the module docstring)."""
    return lz4.frame.compress(
        data,
        compression_level=0,
        block_size=lz4.frame.BLOCKSIZE_MAX1MB,
        block_linked=False,
        content_checksum=True,
        block_checksum=False,
        store_size=False,
    )


BAG_MAGIC = b'#ROSBAG V2.0\n'
OP_MSG, OP_BAG_HEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
_BAG_HEADER_SIZE = 4096  # the bag header record is padded to this size so it can be rewritten in place on close
_U32 = struct.Struct('<I')
_NO_START = 2**63 - 1
# A message data record: header (op=0x02, conn, time) then the data length, in the field order rosbag writes.
_MSG_RECORD = struct.Struct('<II4sI5sII5sIII')
_MSG_HEADER_LEN = (4 + 4) + (4 + 9) + (4 + 13)
# An index data entry: the message's time (sec, nsec) and its offset in the uncompressed chunk.
_INDEX_ENTRY = struct.Struct('<III')


def _header(fields: list[tuple[str, bytes]], op: int | None = None) -> bytes:
    """A record header: u32 total length, then ``u32 len + name=value`` per field (``op`` first when given)."""
    items = ([('op', bytes([op]))] if op is not None else []) + fields
    body = b''.join(_U32.pack(len(k) + 1 + len(v)) + k.encode() + b'=' + v for k, v in items)
    return _U32.pack(len(body)) + body


def _time(t_ns: int) -> bytes:
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return struct.pack('<II', sec, nsec)


@dataclass
class _Connection:
    id: int
    topic: str
    typename: str  # ROS 1 spelling, pkg/Name
    md5sum: str
    msgdef: str
    callerid: str | None
    latching: bool


class _Chunk:
    """The chunk being filled: its records (as a list of byte strings, joined once when written), its size, time
    span and, per connection (in first-message order), its index data: (sec, nsec, offset) of each message packed
    as the index record stores it. Once written, only the per-connection counts are kept."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.pos = -1  # file offset once written
        self.start = _NO_START
        self.end = 0
        self.index: dict[int, bytearray] = {}
        self.counts: dict[int, int] = {}

    def write(self, data: bytes) -> None:
        self.parts.append(data)
        self.size += len(data)


class _Ros1Writer:
    """ROS 1 bag v2.0 writer (chunked, optionally bz2 or roslz4-compatible LZ4)."""

    def __init__(self, path: Path, compression: str = 'none', chunk_threshold: int = 1 << 20) -> None:
        self.compression = compression
        self.compress: Callable[[bytes], bytes] = {
            'none': lambda x: x,
            'bz2': lambda x: bz2.compress(x, 9),
            'lz4': roslz4_compress,
        }[compression]
        self.chunk_threshold = chunk_threshold
        self.connections: list[_Connection] = []
        self.chunks: list[_Chunk] = []
        self.chunk = _Chunk()
        self.bio: IO[bytes] = path.open('xb')
        self.bio.write(BAG_MAGIC)
        self._bag_header(0, 0, 0)

    def _bag_header(self, index_pos: int, conn_count: int, chunk_count: int) -> None:
        rec = _header(
            [
                ('index_pos', struct.pack('<Q', index_pos)),
                ('conn_count', _U32.pack(conn_count)),
                ('chunk_count', _U32.pack(chunk_count)),
            ],
            OP_BAG_HEADER,
        )
        pad = _BAG_HEADER_SIZE - 4 - len(rec)
        self.bio.write(rec + _U32.pack(pad) + b' ' * pad)

    def add_connection(self, info: ConnectionInfo, typename: str) -> _Connection:
        conn = _Connection(
            len(self.connections), info.topic, typename, info.md5sum, info.msgdef, info.callerid, info.latching
        )
        if any(
            (c.topic, c.typename, c.md5sum, c.msgdef, c.callerid, c.latching)
            == (conn.topic, conn.typename, conn.md5sum, conn.msgdef, conn.callerid, conn.latching)
            for c in self.connections
        ):
            raise RecordingError(f'connection {info.topic} ({typename}) added twice')
        self._write_connection(conn, self.chunk)
        self.connections.append(conn)
        return conn

    @staticmethod
    def _write_connection(conn: _Connection, out: _Chunk | IO[bytes]) -> None:
        out.write(_header([('conn', _U32.pack(conn.id)), ('topic', conn.topic.encode())], OP_CONNECTION))
        fields = [
            ('topic', conn.topic.encode()),
            ('type', conn.typename.encode()),
            ('md5sum', conn.md5sum.encode()),
            ('message_definition', conn.msgdef.encode()),
        ]
        if conn.callerid is not None:
            fields.append(('callerid', conn.callerid.encode()))
        if conn.latching:
            fields.append(('latching', b'1'))
        out.write(_header(fields))

    def write(self, conn: _Connection, t_ns: int, data: bytes | memoryview) -> None:
        """One message data record, packed in one call: this is the per-message cost of every recording."""
        chunk = self.chunk
        sec, nsec = divmod(t_ns, 1_000_000_000)
        index = chunk.index.get(conn.id)
        if index is None:
            index = chunk.index[conn.id] = bytearray()
        index += _INDEX_ENTRY.pack(sec, nsec, chunk.size)
        if t_ns < chunk.start:
            chunk.start = t_ns
        if t_ns > chunk.end:
            chunk.end = t_ns
        if type(data) is not bytes:  # a view: copy now, its buffer may change before the chunk is written
            data = bytes(data)
        size = len(data)
        parts = chunk.parts
        parts.append(
            _MSG_RECORD.pack(_MSG_HEADER_LEN, 4, b'op=\x02', 9, b'conn=', conn.id, 13, b'time=', sec, nsec, size)
        )
        parts.append(data)
        chunk.size += _MSG_RECORD.size + size
        if chunk.size > self.chunk_threshold:
            self._write_chunk()

    def _write_chunk(self) -> None:
        chunk = self.chunk
        size = chunk.size
        if size == 0:
            return
        bio = self.bio
        chunk.pos = bio.tell()
        bio.write(_header([('compression', self.compression.encode()), ('size', _U32.pack(size))], OP_CHUNK))
        data = self.compress(b''.join(chunk.parts))
        bio.write(_U32.pack(len(data)) + data)
        for cid, index in chunk.index.items():
            count = len(index) // _INDEX_ENTRY.size
            bio.write(_header([('ver', _U32.pack(1)), ('conn', _U32.pack(cid)), ('count', _U32.pack(count))], OP_INDEX))
            bio.write(_U32.pack(len(index)) + index)
        # The per-message index is on disk now: keep only the counts the chunk-info records need, so memory does
        # not grow with the length of a recording.
        chunk.counts = {cid: len(index) // _INDEX_ENTRY.size for cid, index in chunk.index.items()}
        chunk.index = {}
        chunk.parts = []
        self.chunks.append(chunk)
        self.chunk = _Chunk()

    def close(self) -> None:
        """Write the last chunk, the connection and chunk-info records, then the final bag header."""
        self._write_chunk()
        bio = self.bio
        index_pos = bio.tell()
        for conn in self.connections:
            self._write_connection(conn, bio)
        for chunk in self.chunks:
            bio.write(
                _header(
                    [
                        ('ver', _U32.pack(1)),
                        ('chunk_pos', struct.pack('<Q', chunk.pos)),
                        ('start_time', _time(0 if chunk.start == _NO_START else chunk.start)),
                        ('end_time', _time(chunk.end)),
                        ('count', _U32.pack(len(chunk.counts))),
                    ],
                    OP_CHUNK_INFO,
                )
            )
            bio.write(
                _U32.pack(len(chunk.counts) * 8)
                + b''.join(_U32.pack(c) + _U32.pack(n) for c, n in chunk.counts.items())
            )
        bio.seek(len(BAG_MAGIC))
        self._bag_header(index_pos, len(self.connections), len(self.chunks))
        bio.close()

    def abort(self) -> None:
        if not self.bio.closed:
            self.bio.close()


_O = TypeVar('_O', bound='_Output')


class _Output:
    """A file being written: ``with`` finishes it (``close``) on success and drops it (``abort``) on an error."""

    def close(self) -> Path:
        raise NotImplementedError

    def abort(self) -> None:
        raise NotImplementedError

    def __enter__(self: _O) -> _O:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class BagWriter(_Output):
    """Write raw ROS 1 serialised messages to ``path`` (.bag or .mcap); renamed into place on ``close()``."""

    def __init__(self, path: str | Path, compression: str = 'none', chunk_size: int | None = None) -> None:
        """``chunk_size``: uncompressed bytes per chunk (default: 1 MB, as rosbags and mcap)."""
        self.path = Path(path)
        self.kind = check_compression(self.path, compression)
        self.compression = compression
        if not self.path.parent.is_dir():
            raise RecordingError(f'{self.path}: folder {self.path.parent} does not exist')
        self.tmp = temp_path(self.path)
        self.count = 0
        self._closed = False
        self._conns: list[Any] = []
        self._stream: IO[bytes] | None = None
        try:
            if self.kind == 'bag':
                self._bag = _Ros1Writer(self.tmp, compression, chunk_size or 1 << 20)
            else:
                from mcap.writer import CompressionType
                from mcap.writer import Writer as McapWriter

                self._stream = open(self.tmp, 'xb')  # noqa: SIM115  # closed by close()/abort()
                self._mcap = McapWriter(
                    self._stream, chunk_size=chunk_size or 1 << 20, compression=CompressionType[compression.upper()]
                )
                self._mcap.start(profile=MCAP_PROFILE, library=LIBRARY)
                self._schemas: dict[tuple[str, str], int] = {}
        except OSError as exc:
            self.abort()
            raise RecordingError(f'{self.path}: cannot create {self.tmp.name}: {exc}') from exc

    def add_connection(self, info: ConnectionInfo) -> int:
        """Register a topic; returns the id to pass to ``write``."""
        self._check_open()
        typename = ros1_name(info.typename)
        if self.kind == 'bag':
            conn: Any = self._bag.add_connection(info, typename)
        else:
            key = (typename, info.msgdef)
            schema = self._schemas.get(key)
            if schema is None:
                schema = self._schemas[key] = self._mcap.register_schema(
                    name=typename, encoding='ros1msg', data=info.msgdef.encode()
                )
            metadata = {'md5sum': info.md5sum}
            if info.latching:
                metadata['latching'] = 'true'  # MCAP ros1 profile: 'true' / 'false'
            if info.callerid:
                metadata['callerid'] = info.callerid
            conn = self._mcap.register_channel(
                topic=info.topic, message_encoding='ros1', schema_id=schema, metadata=metadata
            )
        self._conns.append(conn)
        return len(self._conns) - 1

    def write(self, conn_id: int, t_ns: int, data: bytes | memoryview, sequence: int = 0) -> None:
        """One message: ``t_ns`` is the record (log) time in nanoseconds, ``data`` its ROS 1 bytes."""
        if self._closed:
            raise RecordingError(f'{self.path}: write after close')
        if t_ns < 0:
            raise RecordingError(f'{self.path}: negative record time {t_ns} ns')
        conn = self._conns[conn_id]
        if self.kind == 'bag':
            self._bag.write(conn, t_ns, data)
        else:
            self._mcap.add_message(
                channel_id=conn, log_time=t_ns, publish_time=t_ns, sequence=sequence & 0xFFFFFFFF, data=bytes(data)
            )
        self.count += 1

    def close(self) -> Path:
        """Finish the file (index/summary) and rename it to ``path``; returns ``path``."""
        self._check_open()
        try:
            if self.kind == 'bag':
                self._bag.close()
            else:
                self._mcap.finish()
                assert self._stream is not None
                self._stream.close()
            os.replace(self.tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop the partial output (the final ``path`` is left as it was)."""
        if self._closed:
            return
        self._closed = True
        bag = getattr(self, '_bag', None)
        if bag is not None:
            bag.abort()
        if self._stream is not None and not self._stream.closed:
            self._stream.close()
        self.tmp.unlink(missing_ok=True)

    def _check_open(self) -> None:
        if self._closed:
            raise RecordingError(f'{self.path}: writer already closed')


_UNSEEN = ('', -1)  # BagRecorder's route of a topic not met yet: no message type is named ''


class BagRecorder(_Output):
    """Records bus Envelopes: ``bus.add_tap(recorder.record)``; ``env.t`` (clock seconds) is the record time.

    ``topics``: record only these topic names (default: every topic). ``latched``: topic names recorded with
    ``latching=1`` in the connection header, as rosbag does for latched publishers.
    """

    def __init__(
        self,
        path: str | Path,
        types: MessageTypes,
        compression: str = 'none',
        topics: Iterable[str] | None = None,
        latched: Iterable[str] = (),
        chunk_size: int | None = None,
    ) -> None:
        self.types = types
        self.topics = None if topics is None else frozenset(topics)
        self.latched = frozenset(latched)
        self.writer = BagWriter(path, compression, chunk_size)
        self._conn: dict[tuple[str, str], int] = {}
        # topic -> (type, connection id) of its last message, or None when the topic is not recorded: one lookup
        # per message instead of the filter, the key tuple and the connection lookup
        self._routes: dict[str, tuple[str, int] | None] = {}

    @property
    def path(self) -> Path:
        return self.writer.path

    @property
    def count(self) -> int:
        return self.writer.count

    def record(self, env: Envelope) -> None:
        route = self._routes.get(env.topic, _UNSEEN)
        if route is None:
            return
        if route[0] != env.typename:  # a topic not met yet (_UNSEEN), or another type on it
            route = self._route(env)
            if route is None:
                return
        self.writer.write(route[1], round(env.t * 1e9), self.types.serialize(env.msg, env.typename), env.seq)

    def _route(self, env: Envelope) -> tuple[str, int] | None:
        """The route of ``env``'s topic (a connection added on its first message of a type), None when filtered."""
        if self.topics is not None and env.topic not in self.topics:
            self._routes[env.topic] = None
            return None
        key = (env.topic, env.typename)
        conn = self._conn.get(key)
        if conn is None:
            conn = self._conn[key] = self.writer.add_connection(
                ConnectionInfo(
                    env.topic,
                    env.typename,
                    self.types.md5sum(env.typename),
                    self.types.definition(env.typename),
                    latching=env.topic in self.latched,
                )
            )
        route = self._routes[env.topic] = (env.typename, conn)
        return route

    def close(self) -> Path:
        return self.writer.close()

    def abort(self) -> None:
        self.writer.abort()


__all__ = [
    'BAG_COMPRESSIONS',
    'MCAP_COMPRESSIONS',
    'BagRecorder',
    'BagWriter',
    'ConnectionInfo',
    'RecordingError',
    'check_compression',
    'container_of',
    'roslz4_compress',
]
