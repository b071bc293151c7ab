"""Batch decoding of a whole capture: numpy over the buffer for fixed-length frames, the stream decoder elsewhere.

``python -m drivers decode DEVICE FILE`` uses this path: it yields exactly what the stream decoder yields on the
same bytes read in the CLI's 64 KiB chunks (frames, rejections, their offsets, the counters except the work
counter ``scanned``), much faster on a capture made mostly of one fixed-length frame layout (VN-100 binary, PD4,
PD5).

How. Every position holding the format's fixed header is a candidate (np.flatnonzero + byte compares); the
checksum of every candidate is computed at once (CRC-16/XMODEM with a per-byte table loop over the frame length;
the PD4/PD5 byte sum as a column sum). The valid starts chain when one ends where the next begins. In a chain the
stream decoder accepts every frame, so those are decoded as a structured array (one field per ``struct`` value).
Every other byte range (garbage, other frame types, rejected candidates) is handed to a fresh stream decoder, fed
at the same chunk boundaries as the CLI's reads (its decisions depend on them: garbage runs are split at chunk
ends, and an ASCII line's resynchronisation on how much is buffered). That decoder is handed back to the batch
path at a frame boundary E of a chain where it accepted the chain's frames over the last MAX_ASCII / MAX_PD6 bytes
before E: a binary candidate's decision depends on its own bytes only (it waits for them otherwise), a text line's
on the next end of line or binary sync within that distance, and every text candidate before then had its next
binary sync inside; after an accepted frame the decoder's state is a fresh one's. A speculative hand-over that does not
meet this is undone (the decoder is copied before) and the decoder is fed to the chunk boundary instead.

The protocol facts (sync bytes, header fields, struct layouts, checksum algorithms) are imported from the driver
modules that own them; only the way of checking many candidates at once is here.
"""

from __future__ import annotations

import copy
import re
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from drivers import pathfinder, vn100
from drivers.framing import DecoderStats, FrameError, Rejected, StreamDecoder, crc16_xmodem

CHUNK = 65536  # the CLI's read size (drivers/cmd_decode.py reads the stream decoder's input in these chunks)
_BLOCK = 1 << 18  # candidates checked per numpy pass (bounds the temporary arrays)
_NP = {'b': 'i1', 'B': 'u1', 'h': '<i2', 'H': '<u2', 'i': '<i4', 'I': '<u4', 'q': '<i8', 'Q': '<u8',
       'f': '<f4', 'd': '<f8'}  # fmt: skip
# CRC-16/XMODEM table from the framing module's own function: T[i] = crc(bytes([i])), crc' = crc<<8 ^ T[crc>>8 ^ b]
_CRC_TABLE = np.array([crc16_xmodem(bytes([i])) for i in range(256)], dtype=np.uint16)
_HI = np.arange(65536) >> 8
_CRC_WORD_TABLE = ((_CRC_TABLE[_HI].astype(np.uint32) << 8) & 0xFFFF).astype(np.uint16) ^ _CRC_TABLE[
    (_CRC_TABLE[_HI] >> 8) ^ (np.arange(65536) & 0xFF)
]  # the CRC of the two bytes of each u16 (big-endian), init 0


class BatchError(FrameError):
    """A fixed layout the batch path cannot express (e.g. a struct format numpy has no type for)."""


def struct_dtype(fmt: str, offset: int = 0) -> np.dtype:
    """A structured dtype with one field ``v<i>`` per value ``struct.unpack(fmt)`` returns, in order."""
    if fmt[:1] not in '<':
        raise BatchError(f'struct format {fmt!r} is not little-endian standard-size')
    names: list[str] = []
    formats: list[str] = []
    offsets: list[int] = []
    pos = offset
    for count, char in re.findall(r'(\d*)([a-zA-Z?])', fmt[1:]):
        if char not in _NP:
            raise BatchError(f'struct code {char!r} has no numpy type here')
        for _ in range(int(count or 1)):
            names.append(f'v{len(names)}')
            formats.append(_NP[char])
            offsets.append(pos)
            pos += np.dtype(_NP[char]).itemsize
    if pos - offset != struct.calcsize(fmt):
        raise BatchError(f'struct format {fmt!r}: size mismatch')
    return np.dtype({'names': names, 'formats': formats, 'offsets': offsets, 'itemsize': pos})


@dataclass(frozen=True)
class FixedFormat:
    """One fixed-length frame layout: every frame starts with ``header`` and is ``length`` bytes long."""

    kind: str  # the stream decoder's frame kind (DecoderStats.by_type key)
    header: bytes
    length: int
    dtype: np.dtype  # the values ``build`` unpacks, offsets from the frame start
    valid: Callable[[np.ndarray, np.ndarray], np.ndarray]  # (buffer as uint8, candidate starts) -> checksum ok
    build: Callable[[bytes, int], Any]  # the stream decoder's frame object at a start (its own unpacking)

    def candidates(self, arr: np.ndarray) -> np.ndarray:
        """Starts of every complete frame with the header and a good checksum, ascending."""
        last = len(arr) - self.length
        if last < 0:
            return np.zeros(0, np.int64)
        starts = np.flatnonzero(arr[: last + 1] == self.header[0])
        for j, byte in enumerate(self.header[1:], 1):
            starts = starts[arr[starts + j] == byte]
        if not len(starts):
            return starts.astype(np.int64)
        keep = [starts[i : i + _BLOCK][self.valid(arr, starts[i : i + _BLOCK])] for i in range(0, len(starts), _BLOCK)]
        return np.concatenate(keep).astype(np.int64)

    def arrays(self, data: bytes, starts: np.ndarray) -> np.ndarray:
        """The values of the frames at ``starts`` as one structured array (field ``v<i>`` = i-th struct value)."""
        if not len(starts):
            return np.empty(0, self.dtype)
        first = int(starts[0])
        if np.all(np.diff(starts) == self.length):  # one run of back-to-back frames: a view, no copy
            return np.ndarray((len(starts),), self.dtype, data, first, (self.length,))
        # a view with a record at every byte from the first start, then a gather
        view = np.ndarray((len(data) - self.length - first + 1,), self.dtype, data, first, (1,))
        return view[starts - first]


# -- checksums over many candidates -----------------------------------------------------------------------------


def _rows(arr: np.ndarray, starts: np.ndarray, first: int, count: int) -> np.ndarray:
    """Bytes [start+first, start+first+count) of every start: a (len(starts), count) uint8 array (one gather)."""
    view = np.lib.stride_tricks.as_strided(arr, (len(arr) - first - count + 1, count), (1, 1), writeable=False)
    return view[starts]


def _crc_zero(first: int, length: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """CRC-16/XMODEM over bytes [start+first, start+length) (CRC included) == 0, for every start at once.

    Table-driven, one 16-bit word per step (the register is 16 bits wide, so two bytes shift it out entirely:
    crc' = T16[crc ^ word]); an odd leading byte goes through the byte table.
    """

    def valid(arr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        rows = _rows(arr, starts + first, 0, length - first)
        crc = np.zeros(len(starts), np.uint16)
        j = (length - first) % 2
        if j:
            crc = _CRC_TABLE[rows[:, 0]]
        words = np.ascontiguousarray(rows[:, j:]).view('>u2').astype(np.uint16).T.copy()
        for w in words:
            np.bitwise_xor(crc, w, out=crc)
            np.take(_CRC_WORD_TABLE, crc, out=crc)
        return crc == 0

    return valid


def _sum16_le(nbytes: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """Sum of bytes [start, start+nbytes) mod 65536 == the u16 LE that follows, for every start at once."""

    def valid(arr: np.ndarray, starts: np.ndarray) -> np.ndarray:
        rows = _rows(arr, starts, 0, nbytes + 2)
        total = rows[:, :nbytes].sum(axis=1, dtype=np.uint32) & 0xFFFF
        return total == (rows[:, nbytes].astype(np.uint32) | rows[:, nbytes + 1].astype(np.uint32) << 8)

    return valid


# -- the formats --------------------------------------------------------------------------------------------------


def vn100_binary_format(data: bytes, probe: int = 256) -> FixedFormat | None:
    """The layout of the first complete VN-100 binary frame with a good CRC among the first ``probe`` 0xFA bytes."""
    p = -1
    for _ in range(probe):
        p = data.find(vn100.BINARY_SYNC, p + 1)
        if p < 0:
            break
        if p + 2 > len(data):
            break
        groups = data[p + 1]
        header = 2 + 2 * groups.bit_count()
        if p + header > len(data):
            continue
        try:
            layout = vn100.binary_layout(groups, struct.unpack_from(f'<{groups.bit_count()}H', data, p + 2))
        except FrameError:
            continue
        end = p + layout.length
        if end > len(data) or crc16_xmodem(memoryview(data)[p + 1 : end]) != 0:
            continue
        try:
            dtype = struct_dtype(layout.payload.format, layout.header)
        except BatchError:
            return None
        dtype = _with_itemsize(dtype, layout.length)
        key = data[p : p + header]
        # the frame the stream decoder returns for this layout: the layout's own
        return FixedFormat('binary', key, layout.length, dtype, _crc_zero(1, layout.length), layout.frame)
    return None


def _with_itemsize(dtype: np.dtype, itemsize: int) -> np.dtype:
    names = list(dtype.names or ())
    fields: Mapping[str, tuple[Any, ...]] = dtype.fields or {}
    return np.dtype({'names': names, 'formats': [fields[n][0] for n in names],
                     'offsets': [fields[n][1] for n in names], 'itemsize': itemsize})  # fmt: skip


def pd45_format(data: bytes) -> FixedFormat | None:
    """PD4 or PD5, whichever has more frames with the right header in the capture (a PathFinder sends one)."""
    arr = np.frombuffer(data, np.uint8)
    best: FixedFormat | None = None
    count = -1
    pd4 = pathfinder.PD4_STRUCT.format
    for sid, nbytes, fmt in (
        (pathfinder.PD4_ID, pathfinder.PD4_NBYTES, pd4),
        (pathfinder.PD5_ID, pathfinder.PD5_NBYTES, pd4 + pathfinder.PD5_EXTRA_STRUCT.format[1:]),
    ):
        header = bytes([pathfinder.PD45_SYNC, sid]) + nbytes.to_bytes(2, 'little')
        starts = np.flatnonzero(arr[: max(0, len(arr) - 3)] == header[0])
        for j, byte in enumerate(header[1:], 1):
            starts = starts[arr[starts + j] == byte]
        if len(starts) > count:
            count = len(starts)

            def build(buf: bytes, start: int, _sid: int = sid) -> pathfinder.Pd45:
                return pathfinder.unpack_pd45(buf, start, _sid)  # the stream decoder's own unpacking

            dtype = _with_itemsize(struct_dtype(fmt), nbytes + 2)
            best = FixedFormat(f'PD{4 + sid}', header, nbytes + 2, dtype, _sum16_le(nbytes), build)
    return best if count > 0 else None


#: device name (drivers.devices.DEVICES) -> the stream decoder, how to find the capture's fixed format, and the
#: longest text line the decoder waits for (its resynchronisation after a line looks that far ahead)
BATCH_DEVICES: dict[str, tuple[Callable[[], StreamDecoder], Callable[[bytes], FixedFormat | None], int]] = {
    'vn100': (vn100.Vn100Decoder, vn100_binary_format, vn100.MAX_ASCII),
    'pathfinder': (pathfinder.PathfinderDecoder, pd45_format, pathfinder.MAX_PD6),
}


# -- the result ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Block:
    """Consecutive frames of one fixed format, all accepted: their starts in the capture."""

    fmt: FixedFormat
    starts: np.ndarray


@dataclass
class BatchResult:
    """What the stream decoder would have returned, in order: lists of its items and blocks of fixed frames."""

    data: bytes
    segments: list[list[Any] | Block]
    stats: DecoderStats

    def items(self, frames: bool = True) -> Iterator[Any]:
        """Every frame (built by the driver's own unpacking) and rejection in stream order; ``frames=False``:
        the rejections only (no frame is built)."""
        for seg in self.segments:
            if isinstance(seg, Block):
                if frames:
                    build, data = seg.fmt.build, self.data
                    for s in seg.starts.tolist():
                        yield build(data, s)
            elif frames:
                yield from seg
            else:
                yield from (x for x in seg if isinstance(x, Rejected))

    def blocks(self) -> list[Block]:
        return [s for s in self.segments if isinstance(s, Block)]


def _merge(into: DecoderStats, add: DecoderStats) -> None:
    for name in ('frames', 'bad_checksums', 'malformed', 'truncated', 'resyncs', 'garbage_bytes', 'scanned',
                 'candidates'):  # fmt: skip
        setattr(into, name, getattr(into, name) + getattr(add, name))
    for k, v in add.by_type.items():
        into.by_type[k] = into.by_type.get(k, 0) + v


def decode(device: str, data: bytes, chunk: int = CHUNK) -> BatchResult:
    """The whole capture ``data`` of ``device`` ('vn100' or 'pathfinder'), as the stream decoder fed ``chunk``
    bytes at a time then flushed would decode it."""
    make, find_format, margin = BATCH_DEVICES[device]
    data = bytes(data)
    return decode_with(data, make, find_format(data), margin, chunk)


def decode_with(
    data: bytes, make: Callable[[], StreamDecoder], fmt: FixedFormat | None, margin: int, chunk: int = CHUNK
) -> BatchResult:
    """``decode`` with the parts given: ``margin`` = how far before a hand-over point the stream decoder must have
    accepted back-to-back frames (at least the longest text line it waits for)."""
    n = len(data)
    arr = np.frombuffer(data, np.uint8)
    starts = fmt.candidates(arr) if fmt is not None else np.zeros(0, np.int64)
    length = fmt.length if fmt is not None else 1
    # Runs of sorted starts where each frame ends where the next begins; run_first[i]: start of i's run.
    brk = np.ones(len(starts), bool)
    brk[1:] = starts[1:] != starts[:-1] + length
    run_id = np.cumsum(brk) - 1
    run_first = starts[brk][run_id] if len(starts) else starts
    run_last_idx = np.append(np.flatnonzero(brk)[1:] - 1, len(starts) - 1) if len(starts) else starts
    ends = starts + length
    eligible_ends = ends[ends - run_first >= margin]  # hand-over points: a chain covers margin bytes before

    stats = DecoderStats(bytes=n)
    segments: list[list[Any] | Block] = []
    q = 0
    while q < n:
        i = int(np.searchsorted(starts, q))
        if i < len(starts) and starts[i] == q:
            j = int(run_last_idx[run_id[i]])
            block = starts[i : j + 1]
            segments.append(Block(fmt, block))  # type: ignore[arg-type]
            k = len(block)
            stats.frames += k
            stats.by_type[fmt.kind] = stats.by_type.get(fmt.kind, 0) + k  # type: ignore[union-attr]
            # The stream decoder tries a frame twice when a chunk boundary cuts it (once, NEED; once complete).
            cut = (block + length - 1) // chunk - block // chunk
            stats.candidates += k + int(cut.sum())
            stats.scanned += k * length
            q = int(block[-1]) + length
            continue
        q = _stream_gap(data, q, make, chunk, eligible_ends, margin, segments, stats)
    return BatchResult(data, segments, stats)


def _stream_gap(
    data: bytes,
    q: int,
    make: Callable[[], StreamDecoder],
    chunk: int,
    eligible_ends: np.ndarray,
    margin: int,
    segments: list[list[Any] | Block],
    stats: DecoderStats,
) -> int:
    """Decode from ``q`` (a fresh decoder's state) with the stream decoder until a hand-over point; its end."""
    n = len(data)
    dec = make()
    dec.spans = []
    fed = q
    out: list[Any] = []
    while True:
        boundary = min(n, (fed // chunk + 1) * chunk)
        e = int(np.searchsorted(eligible_ends, fed, 'right'))
        if e < len(eligible_ends) and eligible_ends[e] <= boundary:
            target = int(eligible_ends[e])
            saved = copy.deepcopy(dec)
            got = dec.feed(data[fed:target])
            if _handed_over(dec.spans, q, target, margin):
                out += got
                fed = target
                break
            dec = saved
        out += dec.feed(data[fed:boundary])
        fed = boundary
        if fed >= n:
            out += dec.flush()
            break
    if q:
        out = [replace(x, offset=x.offset + q) if isinstance(x, Rejected) else x for x in out]
    segments.append(out)
    _merge(stats, dec.stats)
    return fed


def _handed_over(spans: list[tuple[int, int]], q: int, target: int, margin: int) -> bool:
    """The decoder's accepted frames end exactly at ``target`` and are contiguous over ``margin`` bytes before."""
    if not spans or spans[-1][1] + q != target:
        return False
    k = len(spans) - 1
    while k > 0 and spans[k - 1][1] == spans[k][0] and spans[k][0] + q > target - margin:
        k -= 1
    return spans[k][0] + q <= target - margin
