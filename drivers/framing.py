"""Stream framing shared by every protocol: resynchronisation after garbage, rejected frames, counters.

A protocol module subclasses :class:`StreamDecoder` and implements ``_find_sync`` (where the next candidate frame
may start) and ``_decode_at`` (decode the candidate there: a frame, a rejection, or "need more bytes"). The base
class keeps the buffer, skips garbage, and after a rejected candidate moves on by one byte so that a valid frame
hidden inside a corrupted one is still found. Decoders never raise on input bytes; they are pure (no I/O).

The checksum algorithms live here as plain functions; which one a protocol uses, over which bytes, and every
protocol constant stay in the protocol's own module.
"""

from __future__ import annotations

import binascii
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any


class DriverError(Exception):
    """Base class of the drivers' errors."""


class FrameError(DriverError):
    """A frame could not be decoded or encoded; ``kind`` is 'checksum', 'malformed', 'truncated' or 'garbage'."""

    def __init__(self, message: str, kind: str = 'malformed') -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Rejected:
    """Bytes that did not make a valid frame: why (``kind``, ``reason``), where (``offset`` in the stream)."""

    kind: str  # 'checksum' | 'malformed' | 'truncated' | 'garbage'
    reason: str
    offset: int
    raw: bytes

    def to_dict(self) -> dict[str, Any]:
        return {'error': self.reason, 'kind': self.kind, 'offset': self.offset, 'length': len(self.raw)}


@dataclass
class DecoderStats:
    """Counters of one decoder (mutable on purpose: the reader thread updates them, others read them)."""

    bytes: int = 0
    frames: int = 0
    bad_checksums: int = 0
    malformed: int = 0  # every rejected candidate that is not a checksum failure...
    truncated: int = 0  # ...of which: cut short (end of input, silence on the line)
    resyncs: int = 0
    garbage_bytes: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            'bytes': self.bytes,
            'frames': self.frames,
            'bad_checksums': self.bad_checksums,
            'malformed': self.malformed,
            'truncated': self.truncated,
            'resyncs': self.resyncs,
            'garbage_bytes': self.garbage_bytes,
            'by_type': dict(self.by_type),
        }


class Need:
    """Marker returned by ``_decode_at`` when the candidate frame is not complete yet."""


NEED = Need()


class StreamDecoder:
    """Incremental decoder: ``feed(bytes)`` returns the frames and rejections completed by those bytes, in order."""

    #: a candidate longer than this without completing is rejected (protects the buffer from garbage)
    max_frame: int = 4096

    def __init__(self) -> None:
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._quiet_skip = False  # the bytes after a rejected candidate are not reported again as garbage
        self.stats = DecoderStats()
        #: set to a list to record the (start, end) stream offsets of every accepted frame (tests, tools)
        self.spans: list[tuple[int, int]] | None = None

    # -- protocol hooks ---------------------------------------------------------------------------------------
    def _find_sync(self, buf: bytearray, pos: int) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def _decode_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:  # pragma: no cover
        """At a sync position: ``(frame, end)`` or ``(Rejected, end)`` or ``NEED``; ``final`` = no more bytes."""
        raise NotImplementedError

    # -- driving ----------------------------------------------------------------------------------------------
    def feed(self, data: bytes | bytearray | memoryview) -> list[Any]:
        self.stats.bytes += len(data)
        self._buf += data
        return self._drain(final=False)

    def flush(self) -> list[Any]:
        """End of input (or a quiet line): resolve pending candidates; a partial frame is reported as truncated."""
        return self._drain(final=True)

    def iter_decode(self, chunks: Iterable[bytes]) -> Iterator[Any]:
        for chunk in chunks:
            yield from self.feed(chunk)
        yield from self.flush()

    def _drain(self, final: bool) -> list[Any]:
        buf = self._buf
        out: list[Any] = []
        pos = 0
        n = len(buf)
        stats = self.stats
        while pos < n:
            start = self._find_sync(buf, pos)
            if start < 0:
                # Keep a possible partial sync at the tail unless this is the end.
                keep = 0 if final else self._tail_keep(buf, pos)
                if n - keep > pos:
                    self._skip(out, buf, pos, n - keep)
                    pos = n - keep
                break
            if start > pos:
                self._skip(out, buf, pos, start)
            res = self._decode_at(buf, start, final)
            if res is NEED:
                if n - start > self.max_frame:
                    res = (self._reject('malformed', 'no complete frame within the maximum length', buf, start, n), n)
                else:
                    pos = start
                    break
            item, end = res  # type: ignore[misc]
            if isinstance(item, Rejected):
                if item.kind == 'checksum':
                    stats.bad_checksums += 1
                else:
                    stats.malformed += 1
                    stats.truncated += item.kind == 'truncated'
                out.append(item)
                self._quiet_skip = True
                pos = start + 1  # resynchronise just after the false sync
            else:
                stats.frames += 1
                kind = item.kind
                stats.by_type[kind] = stats.by_type.get(kind, 0) + 1
                if self.spans is not None:
                    self.spans.append((self._offset + start, self._offset + end))
                out.append(item)
                self._quiet_skip = False
                pos = end
        if pos:
            del buf[:pos]
            self._offset += pos
        return out

    def _tail_keep(self, buf: bytearray, pos: int) -> int:
        """How many trailing bytes might start a frame once more bytes arrive (protocols with 2-byte syncs)."""
        return 0

    def _skip(self, out: list[Any], buf: bytearray, a: int, b: int) -> None:
        self.stats.garbage_bytes += b - a
        self.stats.resyncs += 1
        if not self._quiet_skip:
            out.append(Rejected('garbage', f'{b - a} byte(s) outside any frame', self._offset + a, bytes(buf[a:b])))
        self._quiet_skip = False

    def _reject(self, kind: str, reason: str, buf: bytearray, a: int, b: int) -> Rejected:
        return Rejected(kind, reason, self._offset + a, bytes(buf[a:b]))


def decode_all(decoder: StreamDecoder, data: bytes) -> list[Any]:
    """Every frame and rejection in ``data`` (one call: feed + flush)."""
    return decoder.feed(data) + decoder.flush()


# -- checksum algorithms (which bytes they cover is each protocol's business) ---------------------------------


def xor8(data: bytes | bytearray | memoryview) -> int:
    """XOR of all bytes (NMEA-style 8-bit checksum), folded on one big integer (fast in CPython)."""
    n = len(data)
    if n == 0:
        return 0
    x = int.from_bytes(data, 'little')
    width = n
    while width > 1:
        half = (width + 1) // 2
        x = (x & ((1 << (8 * half)) - 1)) ^ (x >> (8 * half))
        width = half
    return x


def crc16_xmodem(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, no reflection, no final XOR): ``binascii.crc_hqx``."""
    return binascii.crc_hqx(data, crc)


def sum16(data: bytes | bytearray | memoryview) -> int:
    """Sum of the bytes modulo 65536."""
    return sum(data) & 0xFFFF


_HEX = frozenset(b'0123456789ABCDEF')


def hex_checksum(digits: bytes) -> int:
    """A checksum written as uppercase hex digits; int() alone would also take spaces, signs and lowercase
    (a one-bit change turns 'A' into 'a'), so such digits are refused."""
    if not digits or not all(c in _HEX for c in digits):
        raise FrameError(f'bad checksum digits {digits!r}')
    return int(digits, 16)
