"""Recording to ROS 1 bags (.bag, format 2.0) and ROS1-profile MCAP (.mcap), chosen by the file's extension.

One writer for the whole project: the simulator records bus traffic with ``BagRecorder`` (a bus tap), and
bag_tools writes converted and replayed files with ``BagWriter`` (raw bytes, so types it does not know keep the
md5sum and definition stored in the source file).

Output is written to a temporary file in the destination's folder and renamed onto ``path`` only by ``close()``:
a crash or an exception never leaves a half-written file under the final name.

LZ4 in .bag: rosbags' writer emits LZ4 frames with linked blocks and a content-size field, which ROS 1's roslz4
(C++ rosbag and the Python ``rosbag`` module) rejects as "malformed data". roslz4 accepts exactly the frames it
writes itself: independent blocks, no block checksum, no content size, a content checksum, 1 MB block size.
"""

from __future__ import annotations

import os
import secrets
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import lz4.frame
from rosbags.rosbag1 import Writer as _Rosbag1Writer

from proc_control.messages.bus import Envelope
from proc_control.messages.types import MessageTypes, ros1_name, store_name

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


# A message data record: header (op=0x02, conn, time) then the data length, in the field order rosbags writes.
_MSG_RECORD = struct.Struct('<II4sI5sII5sIII')
_MSG_HEADER_LEN = (4 + 4) + (4 + 9) + (4 + 13)


class _Ros1Writer(_Rosbag1Writer):
    """rosbags' ROS 1 writer with roslz4-compatible LZ4 chunks and a faster message record writer."""

    def set_compression(self, fmt: _Rosbag1Writer.CompressionFormat) -> None:
        super().set_compression(fmt)
        if fmt == self.CompressionFormat.LZ4:
            self.compressor = roslz4_compress

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        """As rosbags' write (same bytes), packed in one call: this is the per-message cost of every recording."""
        chunk = self.chunks[-1]
        buf = chunk.data
        chunk.connections[connection.id].append((timestamp, buf.tell()))
        if timestamp < chunk.start:
            chunk.start = timestamp
        if timestamp > chunk.end:
            chunk.end = timestamp
        sec, nsec = divmod(timestamp, 1_000_000_000)
        buf.write(
            _MSG_RECORD.pack(
                _MSG_HEADER_LEN, 4, b'op=\x02', 9, b'conn=', connection.id, 13, b'time=', sec, nsec, len(data)
            )
        )
        buf.write(data)
        if buf.tell() > self.chunk_threshold:
            self.write_chunk(chunk)

    def write_chunk(self, chunk: Any) -> None:
        """As rosbags', then keep only the per-connection counts the closing chunk-info records need: the
        per-message index is on disk already, so memory does not grow with the length of a recording."""
        super().write_chunk(chunk)
        if chunk.pos != -1:
            chunk.connections = {cid: range(len(items)) for cid, items in chunk.connections.items()}


def _temp_path(path: Path) -> Path:
    return path.with_name(f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.part')


class BagWriter:
    """Write raw ROS 1 serialised messages to ``path`` (.bag or .mcap); renamed into place on ``close()``."""

    def __init__(self, path: str | Path, compression: str = 'none', chunk_size: int | None = None) -> None:
        """``chunk_size``: uncompressed bytes per chunk (default: 1 MB, as rosbags and mcap)."""
        self.path = Path(path)
        self.kind = check_compression(self.path, compression)
        self.compression = compression
        if not self.path.parent.is_dir():
            raise RecordingError(f'{self.path}: folder {self.path.parent} does not exist')
        self.tmp = _temp_path(self.path)
        self.count = 0
        self._closed = False
        self._conns: list[Any] = []
        self._stream: IO[bytes] | None = None
        try:
            if self.kind == 'bag':
                self._bag = _Ros1Writer(self.tmp)
                if chunk_size:
                    self._bag.chunk_threshold = chunk_size
                if compression != 'none':
                    self._bag.set_compression(_Ros1Writer.CompressionFormat[compression.upper()])
                self._bag.open()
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
            conn: Any = self._bag.add_connection(
                info.topic,
                store_name(typename),
                msgdef=info.msgdef,
                md5sum=info.md5sum,
                callerid=info.callerid,
                latching=1 if info.latching else None,
            )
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

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class BagRecorder:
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

    @property
    def path(self) -> Path:
        return self.writer.path

    @property
    def count(self) -> int:
        return self.writer.count

    def record(self, env: Envelope) -> None:
        if self.topics is not None and env.topic not in self.topics:
            return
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
        self.writer.write(conn, round(env.t * 1e9), self.types.serialize(env.msg, env.typename), env.seq)

    def close(self) -> Path:
        return self.writer.close()

    def abort(self) -> None:
        self.writer.abort()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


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
