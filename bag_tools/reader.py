"""Streaming readers for ROS 1 bags (v2.0: none, bz2, lz4 chunks) and ROS1-profile MCAP files.

Both read the file front to back with bounded memory (one or two chunks at a time), yield raw ROS 1 bytes with a
``ConnectionInfo`` (type, md5sum, definition exactly as stored in the file), and survive damage: a truncated or
corrupted file is read up to the damage, then iteration stops and ``reader.damage`` says where (byte offset,
chunk number, how many messages were read before it, last good record time). An MCAP with an intact summary is
read chunk by chunk from its chunk index, each chunk verified (a chunk record where the index points, its length,
times and size, its CRC, its message count against the message indexes, the total against the statistics): a
damaged chunk is skipped and ``damage`` lists what it held (count, topics, time span). An indexed ROS 1 bag's
chunks are counted against their chunk info records (a mismatch is damage, the read goes on). Damage before the
first message makes the file unusable (BagReadError). The input is opened read-only and never modified.

Order: messages come in record-time order. Inside a ROS 1 chunk records are in arrival order, so each chunk is
sorted; chunks are merged with a one-chunk look-ahead (rosbag writes chunks in time order, so that is exact for
bags written by rosbag record, rosbags and this project; a bag whose chunks overlap by more than one chunk would
come out locally unsorted and ``reader.unsorted`` counts such messages).
"""

from __future__ import annotations

import bz2
import io
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

import lz4.frame

from bag_tools.writer import (
    BAG_MAGIC,
    OP_BAG_HEADER,
    OP_CHUNK,
    OP_CHUNK_INFO,
    OP_CONNECTION,
    OP_INDEX,
    OP_MSG,
    ConnectionInfo,
)

MCAP_MAGIC = b'\x89MCAP0\r\n'
_MCAP_CHUNK, _MCAP_MESSAGE_INDEX = 0x06, 0x07  # MCAP record opcodes
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_TIME = struct.Struct('<II')
_FAST_MSG = struct.Struct('<I8s9sI9sIII')  # hlen, op field, conn field name, conn, time field name, sec, nsec, dlen
_FAST_OP = b'\x04\x00\x00\x00op=\x02'
_FAST_CONN = b'\x09\x00\x00\x00conn='
_FAST_TIME = b'\x0d\x00\x00\x00time='
_MAX_RECORD = 1 << 31  # a length beyond this is garbage, not a record

# (t_ns, conn_id, data)
RawMessage = tuple[int, int, bytes]


class BagReadError(Exception):
    """The file cannot be read at all (missing, not a bag or MCAP, damaged before the first message)."""


class _DamageError(Exception):
    """Internal: the bytes at ``pos`` are not a valid record."""

    def __init__(self, pos: int, reason: str) -> None:
        super().__init__(reason)
        self.pos = pos
        self.reason = reason


@dataclass
class ReadStats:
    """Progress of a bag reader: messages and chunks read, time (ns) of the last message."""

    messages: int = 0
    chunks: int = 0
    last_t_ns: int | None = None
    seen: int = 0  # message records met in the file, kept or filtered out (damage before the first one: unusable)
    lost: int = 0  # messages the file's index lists in damaged chunks (MCAP)


@dataclass
class BagReader:
    """Common interface of the two readers (use ``open_reader``)."""

    path: Path
    kind: str = ''
    compression: str = 'none'
    connections: dict[int, ConnectionInfo] = field(default_factory=dict)
    damage: str | None = None
    notes: list[str] = field(default_factory=list)
    unsorted: int = 0
    stats: ReadStats = field(default_factory=ReadStats)
    _damage_at: tuple[str, str] | None = field(default=None, repr=False)

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def _count(self, t: int, cid: int, data: bytes) -> RawMessage:
        self.stats.messages += 1
        self.stats.last_t_ns = t
        return t, cid, data

    def _time_ordered(self, batches: Iterable[list[RawMessage]]) -> Iterator[RawMessage]:
        """The messages of time-sorted chunks in record-time order. Chunks may overlap in time: what is pending
        may interleave with the next chunk; what overlaps messages already yielded is counted in ``unsorted``."""
        pending: list[RawMessage] = []  # sorted; what may still interleave with the next chunk
        last: int | None = None
        for msgs in batches:
            if not msgs:
                continue
            head = msgs[0][0]
            if last is not None and head < last:  # overlaps what was already yielded
                self.unsorted += sum(1 for m in msgs if m[0] < last)
            split = _bisect_time(pending, head)
            for t, cid, data in pending[:split]:
                yield self._count(t, cid, data)
            if split:
                last = pending[split - 1][0]
            # two sorted runs: timsort merges them in linear time
            pending = sorted(pending[split:] + msgs, key=_time_key) if split < len(pending) else msgs
        for t, cid, data in pending:
            yield self._count(t, cid, data)

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _note_damage(self, where: str, reason: str) -> None:
        """The read stops at damage (``where``, ``reason``); :meth:`_finish` writes ``damage`` once the messages
        read before it have all been delivered (the look-ahead of the chunk merge holds some back)."""
        if not self.stats.seen:
            raise BagReadError(f'{self.path}: damaged before its first message: {where}: {reason}')
        self._damage_at = (where, reason)

    def _finish(self) -> None:
        """After the last message: the damage message, counting what was read before it."""
        if self._damage_at is None:
            return
        where, reason = self._damage_at
        last = self.stats.last_t_ns
        after = f'; {self.stats.messages} messages read before it' + (
            f', last at t={last / 1e9:.6f} s' if last is not None else ''
        )
        self.damage = f'{self.path.name}: {where}: {reason}{after}'


def _fields(buf: bytes | memoryview, pos: int, end: int) -> dict[str, bytes]:
    """Parse a record header (``len name=value`` fields) occupying ``buf[pos:end]``."""
    out: dict[str, bytes] = {}
    while pos < end:
        if pos + 4 > end:
            raise _DamageError(pos, 'record header field cut short')
        (n,) = _U32.unpack_from(buf, pos)
        pos += 4
        if n > end - pos:
            raise _DamageError(pos, f'record header field of {n} bytes overruns its header')
        item = bytes(buf[pos : pos + n])
        name, sep, value = item.partition(b'=')
        if not sep:
            raise _DamageError(pos, 'record header field without "="')
        out[name.decode('ascii', 'replace')] = value
        pos += n
    return out


def _conn_info(fields: dict[str, bytes], hdr: dict[str, bytes]) -> tuple[int, ConnectionInfo]:
    try:
        (cid,) = _U32.unpack(hdr['conn'])
        topic = hdr.get('topic', fields.get('topic', b'')).decode()
        info = ConnectionInfo(
            topic=topic,
            typename=fields['type'].decode(),
            md5sum=fields['md5sum'].decode(),
            msgdef=fields.get('message_definition', b'').decode('utf-8', 'replace'),
            latching=fields.get('latching', b'0') == b'1',
            callerid=fields['callerid'].decode() if 'callerid' in fields else None,
        )
    except (KeyError, struct.error, UnicodeDecodeError) as exc:
        raise _DamageError(0, f'malformed connection record ({exc})') from None
    return cid, info


def _decompress(kind: str, data: bytes) -> bytes:
    if kind == 'none':
        return data
    if kind == 'bz2':
        return bz2.decompress(data)
    if kind == 'lz4':
        return lz4.frame.decompress(data)
    raise ValueError(f'unknown chunk compression {kind!r}')


class Ros1Reader(BagReader):
    """ROS 1 bag v2.0, read sequentially; the index (when present) only gives connections up front."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, kind='bag')
        try:
            self._f: IO[bytes] = path.open('rb')
        except OSError as exc:
            raise BagReadError(f'{path}: cannot open: {exc}') from exc
        self.size = path.stat().st_size
        try:
            if self._f.read(len(BAG_MAGIC)) != BAG_MAGIC:
                raise BagReadError(f'{path}: not a ROS 1 bag (no "#ROSBAG V2.0" line)')
            hdr, data_pos, data_len = self._record_at(len(BAG_MAGIC))
        except _DamageError as exc:
            self._f.close()
            raise BagReadError(f'{path}: damaged bag header at byte {exc.pos}: {exc.reason}') from None
        if hdr.get('op') != bytes([OP_BAG_HEADER]):
            self._f.close()
            raise BagReadError(f'{path}: first record is not a bag header')
        self._first = data_pos + data_len
        self._chunk_counts: dict[int, int] = {}  # chunk position -> messages its chunk info lists
        self._miscounted: list[str] = []
        self.index_pos = _U64.unpack(hdr['index_pos'])[0] if len(hdr.get('index_pos', b'')) == 8 else 0
        self.chunk_count = _U32.unpack(hdr['chunk_count'])[0] if len(hdr.get('chunk_count', b'')) == 4 else 0
        self.indexed = self._first <= self.index_pos < self.size
        if self.indexed:
            try:
                self._read_index()
            except _DamageError as exc:
                self.indexed = False
                self.connections.clear()
                self._chunk_counts.clear()
                self.notes.append(f'index damaged at byte {exc.pos} ({exc.reason}); scanned the data instead')
        else:
            reason = 'no index (recording not closed?)' if self.index_pos == 0 else 'index beyond end of file'
            self.notes.append(f'{reason}; connections and counts found by scanning the data')
        if not self.indexed:
            self._prescan()

    # -- low level ----------------------------------------------------------------------------------------
    def _record_at(self, pos: int) -> tuple[dict[str, bytes], int, int]:
        """Header fields of the record at ``pos``, its data position and length (data not read)."""
        f = self._f
        f.seek(pos)
        raw = f.read(4)
        if len(raw) < 4:
            raise _DamageError(pos, 'file ends inside a record length' if raw else 'unexpected end of file')
        (hlen,) = _U32.unpack(raw)
        if hlen > min(_MAX_RECORD, self.size - pos - 4):
            raise _DamageError(pos, f'record header length {hlen} runs past the end of the file')
        head = f.read(hlen)
        hdr = _fields(head, 0, hlen)
        raw = f.read(4)
        if len(raw) < 4:
            raise _DamageError(pos + 4 + hlen, 'file ends inside a record')
        (dlen,) = _U32.unpack(raw)
        data_pos = pos + 8 + hlen
        if dlen > self.size - data_pos:
            raise _DamageError(data_pos, f'record data of {dlen} bytes runs past the end of the file (truncated)')
        return hdr, data_pos, dlen

    def _read_index(self) -> None:
        pos = self.index_pos
        while pos < self.size:
            hdr, data_pos, dlen = self._record_at(pos)
            op = hdr.get('op', b'\0')[0]
            if op == OP_CONNECTION:
                self._f.seek(data_pos)
                cid, info = _conn_info(_fields(self._f.read(dlen), 0, dlen), hdr)
                self.connections.setdefault(cid, info)
            elif op == OP_CHUNK_INFO:
                self._f.seek(data_pos)
                self._chunk_counts[_chunk_pos(hdr, pos)] = _chunk_info_total(self._f.read(dlen), pos)
            else:
                raise _DamageError(pos, f'unexpected record op {op} in the index section')
            pos = data_pos + dlen

    def _prescan(self) -> None:
        """Connections of an unindexed bag: walk every chunk once (stops quietly at damage; messages() reports)."""
        for _ in self._chunks(None, None, None, connections_only=True):
            pass
        self.stats = ReadStats()

    # -- iteration ----------------------------------------------------------------------------------------
    def _chunks(
        self, wanted: set[int] | None, start_ns: int | None, end_ns: int | None, connections_only: bool = False
    ) -> Iterator[list[RawMessage]]:
        """Decoded chunks in file order: each a list of (t, conn, data) sorted by t. Sets ``damage`` and stops."""
        pos = self._first
        end_pos = self.index_pos if self.indexed else self.size
        chunk_no = 0
        while pos < end_pos:
            try:
                hdr, data_pos, dlen = self._record_at(pos)
                op = hdr.get('op', b'\0')[0]
                if op == OP_CHUNK:
                    chunk_no += 1
                    comp = hdr.get('compression', b'none').decode('ascii', 'replace')
                    self.compression = comp
                    self._f.seek(data_pos)
                    try:
                        data = _decompress(comp, self._f.read(dlen))
                    except Exception as exc:  # bz2/lz4 raise several kinds on corrupt data
                        raise _DamageError(data_pos, f'chunk does not decompress ({comp}: {exc})') from None
                    seen = self.stats.seen
                    msgs = self._chunk_records(data, data_pos, wanted, start_ns, end_ns, connections_only)
                    expected = self._chunk_counts.get(pos)
                    if not connections_only and expected is not None and self.stats.seen - seen != expected:
                        # the records parse but are not those the index counted: report, keep reading
                        self._miscounted.append(
                            f'chunk {chunk_no} at byte {pos} holds {self.stats.seen - seen} messages, '
                            f'its index entry lists {expected}'
                        )
                    msgs.sort(key=_time_key)
                    self.stats.chunks = chunk_no
                    yield msgs
                elif op == OP_CONNECTION:
                    self._f.seek(data_pos)
                    cid, info = _conn_info(_fields(self._f.read(dlen), 0, dlen), hdr)
                    self.connections.setdefault(cid, info)
                elif op == OP_MSG and not connections_only:
                    self._f.seek(data_pos)
                    (cid,) = _U32.unpack(hdr['conn'])
                    t = _stamp(hdr)
                    self.stats.seen += 1
                    if _keep(cid, t, wanted, start_ns, end_ns):
                        yield [(t, cid, self._f.read(dlen))]
                elif op in (OP_INDEX, OP_CHUNK_INFO, OP_BAG_HEADER):
                    pass
                else:
                    raise _DamageError(pos, f'unknown record op {op}')
                pos = data_pos + dlen
            except _DamageError as exc:
                if connections_only:
                    return  # the prescan stops quietly: messages() reports the damage
                where = f'byte {exc.pos if exc.pos else pos}' + (f' (chunk {chunk_no})' if chunk_no else '')
                self._note_damage(f'damaged at {where}', exc.reason)
                return
        if not self.indexed and not connections_only and self.damage is None:
            self.notes.append('read without an index: order is file order, sorted inside each chunk')

    def _chunk_records(
        self,
        data: bytes,
        base: int,
        wanted: set[int] | None,
        start_ns: int | None,
        end_ns: int | None,
        connections_only: bool,
    ) -> list[RawMessage]:
        out: list[RawMessage] = []
        pos, n = 0, len(data)
        seen = 0  # counted only when the whole chunk parses: a damaged chunk delivers nothing
        unpack = _U32.unpack_from
        fast = _FAST_MSG.unpack_from
        fast_size = _FAST_MSG.size
        while pos < n:
            if pos + fast_size <= n:
                # the common case: a message record laid out as rosbag and rosbags write it
                hlen, op, cname, cid, tname, sec, nsec, dlen = fast(data, pos)
                if hlen == 38 and op == _FAST_OP and cname == _FAST_CONN and tname == _FAST_TIME:
                    dpos = pos + fast_size
                    if dpos + dlen > n:
                        raise _DamageError(base, f'message inside the chunk at offset {pos} overruns the chunk')
                    seen += 1
                    if not connections_only:
                        t = sec * 1_000_000_000 + nsec
                        if _keep(cid, t, wanted, start_ns, end_ns):
                            out.append((t, cid, data[dpos : dpos + dlen]))
                    pos = dpos + dlen
                    continue
            if pos + 4 > n:
                raise _DamageError(base, f'chunk content cut short at offset {pos}')
            (hlen,) = unpack(data, pos)
            hend = pos + 4 + hlen
            if hend + 4 > n:
                raise _DamageError(base, f'record inside the chunk at offset {pos} overruns the chunk')
            hdr = _fields(data, pos + 4, hend)
            (dlen,) = unpack(data, hend)
            dpos = hend + 4
            if dpos + dlen > n:
                raise _DamageError(base, f'message inside the chunk at offset {pos} overruns the chunk')
            op = hdr.get('op', b'\0')[0]
            if op == OP_MSG:
                seen += 1
                if not connections_only:
                    try:
                        (cid,) = _U32.unpack(hdr['conn'])
                        t = _stamp(hdr)
                    except (KeyError, struct.error):
                        raise _DamageError(base, f'message record at chunk offset {pos} lacks conn/time') from None
                    if _keep(cid, t, wanted, start_ns, end_ns):
                        out.append((t, cid, data[dpos : dpos + dlen]))
            elif op == OP_CONNECTION:
                cid, info = _conn_info(_fields(data, dpos, dpos + dlen), hdr)
                self.connections.setdefault(cid, info)
            else:
                raise _DamageError(base, f'unexpected record op {op} inside a chunk at offset {pos}')
            pos = dpos + dlen
        self.stats.seen += seen
        return out

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """(t_ns, conn_id, bytes) in record-time order; ``end_ns`` exclusive."""
        self.damage = None
        self._damage_at = None
        self._miscounted = []
        self.stats = ReadStats()
        wanted = None
        if topics is not None:
            names = set(topics)
            wanted = {cid for cid, c in self.connections.items() if c.topic in names}
        yield from self._time_ordered(self._chunks(wanted, start_ns, end_ns))
        self._finish()
        if self._miscounted:
            counted = f'{self.path.name}: ' + '; '.join(self._miscounted)
            self.damage = counted if self.damage is None else f'{self.damage}; {"; ".join(self._miscounted)}'

    def close(self) -> None:
        self._f.close()


def _time_key(m: RawMessage) -> int:
    return m[0]


def _bisect_time(msgs: list[RawMessage], t: int) -> int:
    """How many of the sorted ``msgs`` have a time <= t."""
    lo, hi = 0, len(msgs)
    while lo < hi:
        mid = (lo + hi) // 2
        if msgs[mid][0] <= t:
            lo = mid + 1
        else:
            hi = mid
    return lo


def _chunk_pos(hdr: dict[str, bytes], pos: int) -> int:
    try:
        return _U64.unpack(hdr['chunk_pos'])[0]
    except (KeyError, struct.error):
        raise _DamageError(pos, 'chunk info record without a chunk position') from None


def _chunk_info_total(data: bytes, pos: int) -> int:
    """Messages a chunk info record lists (pairs of u32 connection, u32 count)."""
    if len(data) % 8:
        raise _DamageError(pos, f'chunk info data of {len(data)} bytes (pairs of 8 expected)')
    return sum(struct.unpack_from('<I', data, i + 4)[0] for i in range(0, len(data), 8))


def _stamp(hdr: dict[str, bytes]) -> int:
    sec, nsec = _TIME.unpack(hdr['time'])
    return sec * 1_000_000_000 + nsec


def _keep(cid: int, t: int, wanted: set[int] | None, start_ns: int | None, end_ns: int | None) -> bool:
    if wanted is not None and cid not in wanted:
        return False
    if start_ns is not None and t < start_ns:
        return False
    return end_ns is None or t < end_ns


class McapReader(BagReader):
    """ROS1-profile MCAP via the mcap library: indexed (time order) when the summary is intact, else file order."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, kind='mcap')
        from mcap.reader import SeekingReader

        try:
            self._f: IO[bytes] = path.open('rb')
        except OSError as exc:
            raise BagReadError(f'{path}: cannot open: {exc}') from exc
        if self._f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            self._f.close()
            raise BagReadError(f'{path}: not an MCAP file (bad magic)')
        self._summary = None
        try:
            self._f.seek(0)
            reader = SeekingReader(self._f)
            self.profile = reader.get_header().profile
            self._summary = reader.get_summary()
        except Exception as exc:  # mcap raises several kinds for a missing/bad footer
            self.profile = ''
            self.notes.append(f'no usable summary ({exc}); read in file order')
        if self._summary is not None:
            for ch in self._summary.channels.values():
                self.connections[ch.id] = self._info(ch, self._summary.schemas.get(ch.schema_id))
            comps = {c.compression or 'none' for c in self._summary.chunk_indexes}
            self.compression = ','.join(sorted(comps)) or 'none'
        else:
            self._prescan()
        if self.profile and self.profile != 'ros1':
            self.notes.append(f'MCAP profile is {self.profile!r}, not ros1')

    @staticmethod
    def _info(channel: object, schema: object | None) -> ConnectionInfo:
        meta = getattr(channel, 'metadata', {}) or {}
        name = getattr(schema, 'name', '') if schema is not None else ''
        msgdef = bytes(getattr(schema, 'data', b'')).decode('utf-8', 'replace') if schema is not None else ''
        return ConnectionInfo(
            topic=channel.topic,  # type: ignore[attr-defined]
            typename=name,
            md5sum=meta.get('md5sum', ''),
            msgdef=msgdef,
            latching=meta.get('latching', '0') in ('1', 'true'),
            callerid=meta.get('callerid'),
        )

    def _stream_records(self, prescan: bool = False) -> Iterator[object]:
        from mcap.records import Channel, Chunk, Message, Schema
        from mcap.stream_reader import StreamReader, breakup_chunk

        self._f.seek(0)
        counting = _CountingIO(self._f)
        reader = StreamReader(counting, skip_magic=False, emit_chunks=True)
        schemas: dict[int, object] = {}
        chunk_no = 0
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    chunk_no += 1
                    self.compression = record.compression or 'none'
                    sub = breakup_chunk(record, validate_crc=True)
                else:
                    sub = [record]
                for rec in sub:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        self.connections.setdefault(rec.id, self._info(rec, schemas.get(rec.schema_id)))
                    elif isinstance(rec, Message):
                        self.stats.seen += 1
                    yield rec
        except Exception as exc:  # truncated or corrupt stream: stop at the damage
            if prescan:
                return  # messages() reports it
            where = f'damaged near byte {counting.pos}' + (f' (chunk {chunk_no})' if chunk_no else '')
            self._note_damage(where, f'{type(exc).__name__}: {exc}')

    def _prescan(self) -> None:
        for _ in self._stream_records(prescan=True):
            pass
        self.damage = None
        self.stats = ReadStats()

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[RawMessage]:
        from mcap.records import Message

        self.damage = None
        self._damage_at = None
        self._lost: list[str] = []
        self.stats = ReadStats()
        names = None if topics is None else set(topics)
        wanted = None if names is None else {cid for cid, c in self.connections.items() if c.topic in names}
        if self._summary is not None and self._summary.chunk_indexes:
            yield from self._indexed(wanted, start_ns, end_ns)
            self._finish_indexed(unfiltered=wanted is None and start_ns is None and end_ns is None)
            return
        for rec in self._stream_records():
            if isinstance(rec, Message) and _keep(rec.channel_id, rec.log_time, wanted, start_ns, end_ns):
                yield self._count(rec.log_time, rec.channel_id, rec.data)
        self._finish()

    # -- indexed read: every chunk checked against the summary -------------------------------------------------
    def _indexed(self, wanted: set[int] | None, start_ns: int | None, end_ns: int | None) -> Iterator[RawMessage]:
        """Chunks in time order, each verified (record, length, times, CRC, message counts against the chunk
        index and its message indexes); a damaged chunk is skipped and what it held is counted as lost."""
        yield from self._time_ordered(self._verified_chunks(wanted, start_ns, end_ns))

    def _verified_chunks(
        self, wanted: set[int] | None, start_ns: int | None, end_ns: int | None
    ) -> Iterator[list[RawMessage]]:
        assert self._summary is not None
        chunks = sorted(self._summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset))
        for no, ci in enumerate(chunks, 1):
            if start_ns is not None and ci.message_end_time < start_ns:
                continue
            if end_ns is not None and ci.message_start_time >= end_ns:
                continue
            expected = self._expected_counts(ci)
            if wanted is not None and expected is not None and not wanted & set(expected):
                continue
            try:
                msgs = self._read_chunk(ci, expected, wanted, start_ns, end_ns)
            except _DamageError as exc:
                self._chunk_lost(no, ci, exc.reason, expected, wanted)
                continue
            self.stats.chunks += 1
            yield msgs

    def _record(self, offset: int, opcode: int, what: str) -> bytes:
        """The body of the record at ``offset``, which must be ``opcode``."""
        self._f.seek(offset)
        head = self._f.read(9)
        if len(head) < 9:
            raise _DamageError(offset, f'the file ends before the {what} the index points to')
        if head[0] != opcode:
            raise _DamageError(offset, f'no {what} record where the index points (opcode 0x{head[0]:02x})')
        (length,) = _U64.unpack_from(head, 1)
        body = self._f.read(length) if length <= _MAX_RECORD else b''
        if len(body) != length:
            raise _DamageError(offset, f'{what} record of {length} bytes cut short')
        return body

    def _expected_counts(self, ci: object) -> dict[int, int] | None:
        """Messages per channel the chunk's message indexes list (None when the file has none or they are bad)."""
        from mcap.data_stream import ReadDataStream
        from mcap.records import MessageIndex

        offsets = getattr(ci, 'message_index_offsets', None) or {}
        if not offsets:
            return None
        counts: dict[int, int] = {}
        try:
            for cid, off in offsets.items():
                body = self._record(off, _MCAP_MESSAGE_INDEX, 'message index')
                counts[cid] = len(MessageIndex.read(ReadDataStream(io.BytesIO(body))).records)
        except Exception:  # a damaged message index: the counts are unknown, the chunk itself may be fine
            return None
        return counts

    def _read_chunk(
        self,
        ci: object,
        expected: dict[int, int] | None,
        wanted: set[int] | None,
        start_ns: int | None,
        end_ns: int | None,
    ) -> list[RawMessage]:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Chunk, Message
        from mcap.stream_reader import breakup_chunk

        off, length = ci.chunk_start_offset, ci.chunk_length  # type: ignore[attr-defined]
        body = self._record(off, _MCAP_CHUNK, 'chunk')
        if 9 + len(body) != length:
            raise _DamageError(off, f'chunk record of {9 + len(body)} bytes, the index says {length}')
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except Exception as exc:
            raise _DamageError(off, f'chunk record unreadable ({type(exc).__name__}: {exc})') from None
        ends = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size)
        if ends != (ci.message_start_time, ci.message_end_time, ci.uncompressed_size):  # type: ignore[attr-defined]
            raise _DamageError(off, 'chunk times or size differ from the chunk index')
        note = f'chunk at byte {off} carries no CRC: its content is not verified'
        if chunk.uncompressed_crc == 0 and chunk.uncompressed_size and note not in self.notes:
            self.notes.append(note)
        try:
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:  # CRC mismatch, bad compression, records cut short
            raise _DamageError(off, f'{type(exc).__name__}: {exc}') from None
        counts: dict[int, int] = {}
        out: list[RawMessage] = []
        for rec in records:
            if isinstance(rec, Message):
                counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                if _keep(rec.channel_id, rec.log_time, wanted, start_ns, end_ns):
                    out.append((rec.log_time, rec.channel_id, rec.data))
        if expected is not None and counts != expected:
            raise _DamageError(
                off, f'{sum(counts.values())} messages in the chunk, its message index lists {sum(expected.values())}'
            )
        self.stats.seen += sum(counts.values())
        out.sort(key=_time_key)
        return out

    def _chunk_lost(
        self, no: int, ci: object, reason: str, expected: dict[int, int] | None, wanted: set[int] | None
    ) -> None:
        t0, t1 = ci.message_start_time / 1e9, ci.message_end_time / 1e9  # type: ignore[attr-defined]
        if expected is None:
            what = 'its messages lost (the file has no message index to count them)'
        else:
            n = sum(v for cid, v in expected.items() if wanted is None or cid in wanted)
            self.stats.lost += n
            topics = sorted({self.connections[c].topic for c in expected if c in self.connections})
            what = f'{n} messages lost ({", ".join(topics)})'
        off = ci.chunk_start_offset  # type: ignore[attr-defined]
        self._lost.append(f'damaged chunk {no} at byte {off} ({reason}): {what}, t={t0:.6f}..{t1:.6f} s')

    def _finish_indexed(self, unfiltered: bool) -> None:
        stats = self._summary.statistics if self._summary is not None else None
        missing = ''
        if unfiltered and stats is not None and stats.message_count:
            short = stats.message_count - self.stats.messages
            if short > 0:
                missing = f'{self.stats.messages} of the {stats.message_count} messages the summary counts were read'
            if short > self.stats.lost and not self._lost:
                self._lost.append(f'{short} messages missing')
        if not self._lost:
            return
        if not self.stats.seen:
            raise BagReadError(f'{self.path}: damaged before its first message: {"; ".join(self._lost)}')
        self.damage = f'{self.path.name}: ' + '; '.join(self._lost) + (f'; {missing}' if missing else '')

    def close(self) -> None:
        self._f.close()


class _CountingIO(io.RawIOBase):
    """Wraps a file to know how far a stream reader got (for the damage message)."""

    def __init__(self, f: IO[bytes]) -> None:
        self._inner = f
        self.pos = f.tell()

    def readable(self) -> bool:
        return True

    def read(self, n: int = -1) -> bytes:
        data = self._inner.read(n)
        self.pos += len(data)
        return data

    def readinto(self, b: bytearray | memoryview) -> int:  # type: ignore[override]
        data = self.read(len(b))
        b[: len(data)] = data
        return len(data)


def open_reader(path: str | Path) -> BagReader:
    """A reader for ``path`` chosen by its magic bytes (.bag or .mcap)."""
    p = Path(path)
    if not p.is_file():
        raise BagReadError(f'{p}: no such file')
    with p.open('rb') as f:
        magic = f.read(13)
    if magic.startswith(BAG_MAGIC[:9]):
        if magic != BAG_MAGIC:
            raise BagReadError(f'{p}: unsupported bag version {magic[9:12].decode("ascii", "replace")!r} (need 2.0)')
        return Ros1Reader(p)
    if magic.startswith(MCAP_MAGIC):
        return McapReader(p)
    raise BagReadError(f'{p}: neither a ROS 1 bag nor an MCAP file')
