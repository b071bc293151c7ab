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
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from operator import attrgetter
from typing import Any, ClassVar, TypeVar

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


@dataclass(frozen=True)
class LineRules:
    """How a text line of a protocol is delimited on a stream that may also carry binary frames.

    A line runs from its sync byte to the next ``\\n``, at most ``max_len`` bytes; no line contains a byte string of
    ``breakers`` (the syncs of the stream's binary frames), so a candidate with one inside is broken there. The
    reasons name the protocol's line in the rejections.
    """

    max_len: int
    breakers: tuple[bytes, ...]
    broken: str  # reason: a breaker inside the candidate
    no_eol: str  # reason: no end of line within max_len
    cut: str  # reason: the input ended inside the line


_T = TypeVar('_T')


#: a field's value in generated construction code: Python source, or a nested construction (class, its values)
Source = str | tuple[type, Mapping[str, Any]]


def _construction(cls: type, values: Mapping[str, Source], env: dict[str, Any], target: str, pad: str) -> list[str]:
    """Statements that leave in ``target`` the frozen, slotted dataclass ``cls`` with each field ``f`` set to
    ``values[f]`` (the others to their defaults), and put the names they use in ``env``.

    The object is made as an instance of a plain twin class with the same slots, whose attribute stores are the
    interpreter's fast slot stores (the dataclass ``__init__`` goes through ``object.__setattr__`` once per field),
    then given its class: ``__class__`` assignment, which CPython allows between classes of the same layout. Same
    object as ``cls(...)`` (no ``__post_init__`` exists to skip: refused if the class has one)."""
    slots = getattr(cls, '__slots__', None)
    if hasattr(cls, '__post_init__') or not slots:
        raise TypeError(f'{cls.__name__}: frozen_builder needs a slotted dataclass without __post_init__')
    fs = fields(cls)
    if any(f.default_factory is not MISSING for f in fs):
        raise TypeError(f'{cls.__name__}: frozen_builder does not support default factories')
    unknown = set(values) - {f.name for f in fs}
    if unknown:
        raise TypeError(f'{cls.__name__} has no field {sorted(unknown)}')
    if cls.__bases__ != (object,):
        raise TypeError(f'{cls.__name__}: frozen_builder needs a dataclass without base classes')
    k = len(env)  # a number for this construction's names (every construction adds names to env: unique)
    env[f'_twin{k}'] = type(f'_{cls.__name__}Twin', (), {'__slots__': slots})
    env[f'_cls{k}'] = cls
    lines: list[str] = []
    stores: list[str] = []
    for f in fs:
        src = values.get(f.name)
        if isinstance(src, tuple):
            sub = f'_obj{k}_{f.name}'  # this construction's number, then a field name: unique
            lines += _construction(src[0], src[1], env, sub, pad)
            src = sub
        elif src is None:
            if f.default is MISSING:
                raise TypeError(f'{cls.__name__}: no value for {f.name}')
            src = f'_default{k}_{f.name}'
            env[src] = f.default
        stores.append(f'{pad}{target}.{f.name} = {src}')
    return [*lines, f'{pad}{target} = _twin{k}()', *stores, f'{pad}{target}.__class__ = _cls{k}']


def frozen_builder(cls: type[_T]) -> Callable[..., _T]:
    """A constructor of the frozen, slotted dataclass ``cls`` (its fields in order, defaults kept), 2-3x faster than
    its ``__init__`` (see ``_construction``): the same object."""
    fs = fields(cls)  # type: ignore[arg-type]
    env: dict[str, Any] = {f'_arg_{f.name}': f.default for f in fs if f.default is not MISSING}
    args = ', '.join(f.name if f.default is MISSING else f'{f.name}=_arg_{f.name}' for f in fs)
    body = _construction(cls, {f.name: f.name for f in fs}, env, 'obj', '    ')
    exec(f'def build({args}):\n' + '\n'.join(body) + '\n    return obj\n', env)  # generated once per class
    build: Callable[..., _T] = env['build']
    build.__doc__ = f'A {cls.__name__} from every field, in order (the dataclass __init__ without its per-field cost).'
    return build


def frozen_rows(
    cls: type[_T], values: Mapping[str, Source], env: Mapping[str, Any] | None = None, target: str = 'v'
) -> Callable[[Iterable[Any]], list[_T]]:
    """A function from rows (e.g. ``struct`` value tuples) to a list of ``cls``: each field ``f`` is the Python
    expression ``values[f]`` of the row ``v`` (names it uses from ``env``), or a nested construction (class, values);
    the others their defaults. ``frozen_builder``'s construction written out in the loop: no call per object.
    ``target``: the loop target (source), e.g. ``a, b, c,`` to name a row's items (locals: cheaper to read than
    items of ``v``)."""
    names: dict[str, Any] = dict(env or {})
    body = _construction(cls, values, names, 'obj', '        ')
    src = f'def rows(values):\n    out = []\n    add = out.append\n    for {target} in values:\n'
    exec(src + '\n'.join(body) + '\n        add(obj)\n    return out\n', names)  # generated once per layout
    rows: Callable[[Iterable[Any]], list[_T]] = names['rows']
    return rows


def frozen_row(cls: type[_T], values: Mapping[str, Source], params: str = 'v') -> Callable[..., _T]:
    """``frozen_rows`` for one row: a function of ``params`` (its parameter list, source) to one ``cls``."""
    names: dict[str, Any] = {}
    body = _construction(cls, values, names, 'obj', '    ')
    exec(f'def row({params}):\n' + '\n'.join(body) + '\n    return obj\n', names)  # generated once per class
    row: Callable[..., _T] = names['row']
    return row


def pick_source(pick: int | slice, row: str = 'v') -> str:
    """The source of ``row[pick]`` (an index, or a slice with start and stop) for ``frozen_rows``: a slice as the
    tuple of its items (Python 3.11 builds a slice object for ``v[a:b]``; the tuple display is faster)."""
    if isinstance(pick, int):
        return f'{row}[{pick}]'
    return '(' + ''.join(f'{row}[{i}], ' for i in range(pick.start, pick.stop)) + ')'


#: frames decoded in one go, the buffer index each one ends at, their kind when they are all of one (else '')
Run = tuple[Sequence[Any], Sequence[int], str]


class StreamDecoder:
    """Incremental decoder: ``feed(bytes)`` returns the frames and rejections completed by those bytes, in order."""

    #: a candidate longer than this without completing is rejected (protects the buffer from garbage)
    max_frame: int = 4096
    #: the byte strings a frame may start with
    syncs: tuple[bytes, ...] = ()
    #: a protocol with text lines: how they are delimited (``_line_at``), and ``_parse_line`` parses one
    line_rules: LineRules | None = None

    #: first byte of a sync -> () if that byte is a sync, else the longer syncs starting with it (see _drain)
    _lead: ClassVar[dict[int, tuple[bytes, ...]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # A sync right at the drain position is the first one at or after it: the search can be skipped. Only for
        # the default _find_sync (which looks for exactly ``syncs``, a class attribute).
        lead: dict[int, tuple[bytes, ...]] = {}
        for sync in sorted(cls.syncs, key=len):
            if len(sync) == 1:
                lead[sync[0]] = ()
            elif lead.get(sync[0]) != ():
                lead[sync[0]] = (*lead.get(sync[0], ()), sync)
        cls._lead = lead if cls._find_sync is StreamDecoder._find_sync else {}

    def __init__(self) -> None:
        self._buf = bytearray()
        self._offset = 0  # stream offset of _buf[0]
        self._quiet_skip = False  # the bytes after a rejected candidate are not reported again as garbage
        #: the last candidate was a frame: a run may follow (after a rejection, trying one at every sync would
        #: decode the failing candidate twice: once in the run, once to reject it)
        self._after_frame = True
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
        lead = self._lead
        run_at = self._run_at
        while pos < n:
            at = lead.get(buf[pos])
            if at is not None and (not at or any(buf.startswith(sync, pos) for sync in at)):
                start = pos
                frames, ends, one_kind = run_at(buf, pos) if self._after_frame else NO_RUN
                if frames:  # what the loop below would do frame by frame
                    k = len(frames)
                    stats.candidates += k
                    stats.frames += k
                    by_type = stats.by_type
                    for kind, count in ((one_kind, k),) if one_kind else self._run_kinds(frames):
                        by_type[kind] = by_type.get(kind, 0) + count
                    if self.spans is not None:
                        off = self._offset
                        self.spans.extend((off + a, off + b) for a, b in zip((pos, *ends[:-1]), ends, strict=True))
                    out += frames
                    self._quiet_skip = False
                    pos = ends[-1]
                    continue
            else:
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
                self._after_frame = False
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
                self._after_frame = True
                pos = end
        if pos:
            del buf[:pos]
            self._offset += pos
        return out

    def _run_kinds(self, frames: Sequence[Any]) -> Iterable[tuple[str, int]]:
        """(kind, count) of the frames of a run that are not all of one kind (a protocol whose ``kind`` is a
        computed property may count something cheaper to read)."""
        return Counter(map(_kind, frames)).items()

    def _run_at(self, buf: bytearray, start: int) -> Run:
        """Back-to-back frames from ``start`` (a sync) that ``_decode_at`` would accept one after the other, each
        starting with a sync, decoded in one go: (frames, the buffer index each one ends at, their kind if they
        are all of one, else ''). A protocol overrides it for its common frames; stopping early is always right
        (the general path takes over there)."""
        return NO_RUN

    # -- text lines -------------------------------------------------------------------------------------------
    def _line_run(self, buf: bytearray, start: int) -> Run:
        """``_run_at`` for text lines: whole lines, each within ``max_len`` and before the next binary sync, that
        parse, starting with the byte at ``start``. The searches are ``_line_at``'s (memoised): none is wasted."""
        rules: LineRules = self.line_rules  # type: ignore[assignment]
        max_len = rules.max_len
        n = len(buf)
        limit = n
        for breaker in rules.breakers:  # the first binary sync: every line of the run ends before it
            i = self._next(buf, breaker, start)
            if 0 <= i < limit:
                limit = i
        sync = buf[start]
        parse = self._parse_line
        frames: list[Any] = []
        ends: list[int] = []
        nl = self._next(buf, b'\n', start)
        if not (0 <= nl < limit and nl - start < max_len):
            return NO_RUN
        add_frame = frames.append
        add_end = ends.append
        s = start
        top = -1  # the end of the bytes searched below (none yet)
        windows = self._parse_text is not None
        while True:
            try:
                add_frame(parse(buf[s : nl + 1]))
            except FrameError:
                break  # _line_at rejects it
            s = nl + 1
            add_end(s)
            if s >= limit or buf[s] != sync:
                break
            if windows and len(ends) >= _LINES_ONE_BY_ONE:
                top, s = self._line_windows(buf, s, limit, frames, ends)
                if top >= 0:
                    break
                windows = False  # a non-ASCII byte ahead: on line by line from s (its line's parse says why)
            # The next end of line within reach, searched directly: if there is none, _line_at's search from s
            # covers these bytes again (once per run).
            bound = s + max_len
            if bound > limit:
                bound = limit
            nl = buf.find(b'\n', s, bound)
            if nl < 0:
                top = bound
                break
            top = nl + 1
        if top >= 0:  # the searches ran contiguously from the end of the first line
            self.stats.scanned += top - ends[0]
        return frames, ends, ''

    def _line_windows(self, buf: bytearray, s: int, limit: int, frames: list[Any], ends: list[int]) -> tuple[int, int]:
        """``_line_run``'s loop from ``s`` (a line's sync, before ``limit``) for a protocol with ``_parse_text``: the
        lines come out of windows of the buffer decoded as ASCII and split at each end of line (in C: one decode
        and one split per window instead of a slice, a search and a decode per line), each checked and parsed as
        the loop would, with the same frames and ends appended. Returns (the end of the bytes the loop's
        searches would have covered, s) when the run ends, or (-1, the line start reached) at a window holding a
        non-ASCII byte. Windows start at the bytes the run consumed so far (at least one longest line) and
        double: what is read past the run's end stays within twice what it consumed."""
        max_len = self.line_rules.max_len  # type: ignore[union-attr]
        parse: Callable[[str], Any] = self._parse_text  # type: ignore[assignment]
        sync = buf[s]
        add_frame = frames.append
        add_end = ends.append
        width = max(s - ends[0], max_len)
        while True:
            stop = min(limit, s + width)
            try:
                lines = buf[s:stop].decode('ascii').split('\n')  # ASCII: one character per byte, same offsets
            except UnicodeDecodeError:
                return -1, s
            rest = lines.pop()  # after the window's last end of line (all of it if it has none)
            for line in lines:  # each one at s, a sync before limit (checked below, or by the caller)
                k = len(line)
                if k >= max_len:  # its end of line is not within max_len: the search up to there finds none
                    return min(s + max_len, limit), s
                try:
                    add_frame(parse(line))
                except FrameError:
                    return s + k + 1, s  # _line_at rejects it
                s += k + 1
                add_end(s)
                if s >= limit or buf[s] != sync:
                    return s, s
            if len(rest) >= max_len or stop >= limit:  # no end of line within max_len, or before limit
                return min(s + max_len, limit), s
            width *= 2

    #: the text line parser without its end of line, given the line decoded as ASCII (a protocol that has one
    #: gives what ``_parse_line`` gives for the bytes of that line with its end of line; ``_line_windows``)
    _parse_text: Callable[[str], Any] | None = None

    def _parse_line(self, line: bytearray) -> Any:  # pragma: no cover
        """One whole line (end of line included) -> a frame; FrameError says what is wrong."""
        raise NotImplementedError

    def _line_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        """The text line starting at ``start`` (``line_rules``), with the resynchronisation every text protocol
        shares: a line broken by a binary sync resumes at that sync; one without end of line within ``max_len``
        resumes at the first sync that may still end in time; cut by the end of input, the rest is one rejection."""
        rules: LineRules = self.line_rules  # type: ignore[assignment]
        max_len = rules.max_len
        n = len(buf)
        nl = self._next(buf, b'\n', start)
        far = nl < 0 or nl - start >= max_len  # no end of line within the longest line
        breakers = rules.breakers
        if not breakers:
            binary = -1
        elif len(breakers) == 1:
            binary = self._next(buf, breakers[0], start)
        else:
            binary = self._first(buf, breakers, start)
        if binary >= 0 and binary < (min(n, start + max_len) if far else nl):
            # Every line sync before the binary sync is broken by it too: resume there, one rejection for the run.
            self._resume = binary
            return self._reject('malformed', rules.broken, buf, start, start + 1), start + 1
        if far:
            if n - start >= max_len:
                # Only a sync less than max_len bytes before the next end of line (or the end of the buffer) may
                # still make a line; every one before cannot.
                limit = nl if nl >= 0 else n
                self._resume = max(start + 1, min(limit - max_len + 1, binary if binary >= 0 else limit))
                return self._reject('malformed', rules.no_eol, buf, start, start + 1), start + 1
            if not final:
                return NEED
            self._resume = n  # no end of line nor binary sync to come: the rest is one cut line
            return self._reject('truncated', rules.cut, buf, start, n), n
        end = nl + 1
        try:
            return self._parse_line(buf[start:end]), end
        except FrameError as exc:
            return self._reject(exc.kind, str(exc), buf, start, end), end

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


#: lines of a run parsed one by one before ``StreamDecoder._line_windows`` takes over (a run that ends sooner costs
#: no window: an alternation of good and bad lines reads nothing past them)
_LINES_ONE_BY_ONE = 16
#: what ``StreamDecoder._run_at`` returns when no run starts there
NO_RUN: Run = ((), (), '')
_kind = attrgetter('kind')


def decode_all(decoder: StreamDecoder, data: bytes) -> list[Any]:
    """Every frame and rejection in ``data`` (one call: feed + flush)."""
    return decoder.feed(data) + decoder.flush()


# -- checksum algorithms (which bytes they cover is each protocol's business) ---------------------------------


def xor8(data: bytes | bytearray | memoryview) -> int:
    """XOR of all bytes (NMEA-style 8-bit checksum), folded on one big integer (fast in CPython)."""
    n = len(data)
    x = int.from_bytes(data, 'little')
    # Fold by halves of a power-of-two width >= n: byte 0 ends up as the XOR of bytes 0..width-1 (the bytes above
    # it hold partial sums nobody reads; masking them off at each step cost more than it saved).
    shift = 8 << (n - 1).bit_length() - 1 if n > 1 else 0  # bits: half the width
    while shift >= 8:
        x ^= x >> shift
        shift >>= 1
    return x & 0xFF


def crc16_xmodem(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0, no reflection, no final XOR): ``binascii.crc_hqx``."""
    return binascii.crc_hqx(data, crc)


#: :func:`crc16_xmodem` itself, ``(data, crc)`` both required: for loops over frames (no Python call per frame)
crc16_xmodem_c = binascii.crc_hqx


def sum16(data: bytes | bytearray | memoryview) -> int:
    """Sum of the bytes modulo 65536 (numpy for long data: a 4 KiB PD0 claim costs 4 µs, not 40)."""
    if len(data) > _NUMPY_SUM:
        return int(np.frombuffer(data, np.uint8).sum(dtype=np.uint64)) & 0xFFFF
    return sum(data) & 0xFFFF


_NUMPY_SUM = 256  # below this, the builtin is faster than numpy's call overhead


def sum16_run(buf: bytearray, start: int, length: int, head: bytes) -> int:
    """How many back-to-back frames of ``length`` bytes from ``start`` begin with ``head`` and end with the u16 LE
    :func:`sum16` of their other bytes, up to the first that does not: the PD0/PD4/PD5 check of a run at once.

    The first frames one by one (a run that ends there costs no numpy call), the rest by numpy (4x faster over a
    long run) over windows that double, so the work stays within a first window plus twice what the run consumed
    whatever follows it (checking all the buffer at every run made good/bad alternations quadratic)."""
    nbytes = length - 2
    count = (len(buf) - start) // length
    done = 0
    first = min(count, _NUMPY_RUN if count < _NUMPY_RUN else _ONE_BY_ONE)
    while done < first:
        s = start + done * length
        if not (buf.startswith(head, s) and sum16(buf[s : s + nbytes]) == (buf[s + nbytes] | buf[s + nbytes + 1] << 8)):
            return done
        done += 1
    window = max(_NUMPY_RUN, _FIRST_WINDOW // length)
    want = np.frombuffer(head, np.uint8)
    while done < count:
        w = min(window, count - done)
        with memoryview(buf) as view:  # every array on it is gone before it is released (the buffer may then resize)
            rows = np.frombuffer(view, np.uint8, w * length, start + done * length).reshape(w, length)
            ok = (rows[:, : len(head)] == want).all(axis=1)
            ok &= rows[:, :nbytes].sum(axis=1, dtype=np.uint16) == rows[:, nbytes:].copy().view('<u2')[:, 0]
            del rows
        if not ok.all():
            return done + int(ok.argmin())
        done += w
        window *= 2
    return done


_NUMPY_RUN = 8  # frames: from here on numpy's per-call overhead is paid back
_ONE_BY_ONE = 2  # frames checked one by one before numpy: an alternation of one good and one bad costs no numpy
_FIRST_WINDOW = 8192  # bytes checked by numpy before the first frame of a run may fail


def all_finite(values: Sequence[float]) -> bool:
    """No inf nor NaN among ``values`` (a sequence of floats)."""
    # A finite sum has neither (either one makes the sum inf or NaN); an infinite sum may be an overflow.
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


_HEX = b'0123456789ABCDEF'


def hex_checksum(digits: bytes) -> int:
    """A checksum written as uppercase hex digits; int() alone would also take spaces, signs and lowercase
    (a one-bit change turns 'A' into 'a'), so such digits are refused."""
    if not digits or digits.translate(None, _HEX):  # what is left once the hex digits are deleted
        raise FrameError(f'bad checksum digits {digits!r}')
    return int(digits, 16)
