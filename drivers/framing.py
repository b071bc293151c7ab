"""Stream framing shared by every protocol: resynchronisation after garbage, rejected frames, counters.

A protocol module subclasses :class:`StreamDecoder`, lists the byte strings that may start a frame (``syncs``) and
implements ``_decode_at`` (decode the candidate there: a frame, a rejection, or "need more bytes"). The base
class keeps the buffer, skips garbage, and after a rejected candidate moves on by one byte so that a valid frame
hidden inside a corrupted one is still found. Decoders never raise on input bytes; they are pure (no I/O).

Work is linear in the input whatever it holds (all sync bytes, repeated partial headers, maximal length claims):
every search for a byte string goes through :meth:`StreamDecoder._next`, which remembers, per string, where the
next occurrence is (or how far the buffer holds none), so no byte is searched twice for the same string; and a
candidate's own work is bounded by ``max_frame``. ``stats.scanned`` counts the bytes searched, ``stats.candidates``
the candidates tried: tests assert linearity on these counts, benchmarks/bench_drivers.py on time.

The checksum algorithms live here as plain functions; which one a protocol uses, over which bytes, and every
protocol constant stay in the protocol's own module.
"""

from __future__ import annotations

import binascii
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
    scanned: int = 0  # bytes examined by sync and end-of-frame searches (linear-time evidence)
    candidates: int = 0  # frame candidates tried
    by_type: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            'bytes': self.bytes,
            'frames': self.frames,
            'bad_checksums': self.bad_checksums,
            'malformed': self.malformed,
            'truncated': self.truncated,
            'resyncs': self.resyncs,
            'garbage_bytes': self.garbage_bytes,
            'scanned': self.scanned,
            'candidates': self.candidates,
            'by_type': dict(self.by_type),
        }


class Need:
    """Marker returned by ``_decode_at`` when the candidate frame is not complete yet."""


NEED = Need()


class StreamDecoder:
    """Incremental decoder: ``feed(bytes)`` returns the frames and rejections completed by those bytes, in order."""

    #: a candidate longer than this without completing is rejected (protects the buffer from garbage)
    max_frame: int = 4096
    #: the byte strings a frame may start with
    syncs: tuple[bytes, ...] = ()

    def __init__(self) -> None:
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._quiet_skip = False  # the bytes after a rejected candidate are not reported again as garbage
        #: per searched string: (from, hit, to) in stream offsets: its first occurrence starting in [from, to) is
        #: at hit, or there is none there (hit = -1)
        self._seen: dict[bytes, tuple[int, int, int]] = {}
        #: set by ``_decode_at`` with a rejection: the buffer index to resume at when no frame can start before it
        self._resume = -1
        self.stats = DecoderStats()
        #: set to a list to record the (start, end) stream offsets of every accepted frame (tests, tools)
        self.spans: list[tuple[int, int]] | None = None

    # -- searching --------------------------------------------------------------------------------------------
    def _next(self, buf: bytearray, needle: bytes, pos: int) -> int:
        """Buffer index of the first ``needle`` starting at or after ``pos``, or -1: amortised O(1) per call.

        Callers ask at non-decreasing stream positions (the drain only moves forward), so each string's search
        resumes where the last one stopped instead of rescanning the buffer.
        """
        off = self._offset
        p = off + pos
        seen = self._seen.get(needle)
        if seen is not None:
            lo, hit, hi = seen
            if lo <= p:
                if hit >= p:
                    return hit - off
                if hit < 0 and p <= hi:
                    pos = hi - off  # nothing in [p, hi): search only the bytes that arrived since
        i = buf.find(needle, pos)
        end = len(buf)
        self.stats.scanned += (i + len(needle) if i >= 0 else end) - pos
        if i >= 0:
            self._seen[needle] = (p, off + i, off + i + 1)
            return i
        self._seen[needle] = (p, -1, off + max(pos, end - len(needle) + 1))
        return -1

    def _first(self, buf: bytearray, needles: Iterable[bytes], pos: int) -> int:
        """Buffer index of the first occurrence of any of ``needles`` at or after ``pos``, or -1."""
        best = -1
        for needle in needles:
            i = self._next(buf, needle, pos)
            if i >= 0 and (best < 0 or i < best):
                best = i
        return best

    # -- protocol hooks ---------------------------------------------------------------------------------------
    def _find_sync(self, buf: bytearray, pos: int) -> int:
        return self._first(buf, self.syncs, pos)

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
            stats.candidates += 1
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
                # Resynchronise just after the false sync, or further when the protocol knows no frame starts
                # before (a run of sync bytes none of which can complete: one rejection, not one per byte).
                pos = self._resume if self._resume > start else start + 1
                self._resume = -1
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
        keep = 0
        for sync in self.syncs:
            for k in range(min(len(sync) - 1, len(buf) - pos), keep, -1):
                if buf.endswith(sync[:k]):
                    keep = k
                    break
        return keep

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
    """Sum of the bytes modulo 65536 (numpy for long data: a 4 KiB PD0 claim costs 4 µs, not 40)."""
    if len(data) > _NUMPY_SUM:
        return int(np.frombuffer(data, np.uint8).sum(dtype=np.uint64)) & 0xFFFF
    return sum(data) & 0xFFFF


_NUMPY_SUM = 256  # below this, the builtin is faster than numpy's call overhead


_HEX = frozenset(b'0123456789ABCDEF')


def hex_checksum(digits: bytes) -> int:
    """A checksum written as uppercase hex digits; int() alone would also take spaces, signs and lowercase
    (a one-bit change turns 'A' into 'a'), so such digits are refused."""
    if not digits or not all(c in _HEX for c in digits):
        raise FrameError(f'bad checksum digits {digits!r}')
    return int(digits, 16)
