"""VectorNav VN-100: ASCII asynchronous outputs, error and register replies, the binary (0xFA) protocol, commands.

Facts (protocols.md; VN-100 user manual UM001; VectorNav programming library):

- ASCII: ``$VN<TYP>,f1,...*XX\\r\\n``; XX = XOR of the bytes strictly between ``$`` and ``*`` (two uppercase hex
  digits); or ``*XXXX`` = CRC-16 (the binary protocol's CRC) over the same bytes; a literal ``*XX`` means "not
  checked". An optional ``,T<count>`` may precede ``*``. Fields are split on commas (widths vary by firmware).
- Quaternions are the body attitude with respect to local NED, **scalar last** (x, y, z, w).
- Binary: 0xFA, groups byte, one u16 LE field mask per group present, payload (LE, packed group by group, bit
  ascending, no padding), CRC-16/XMODEM big-endian over everything after 0xFA: running it over the CRC too gives 0.

Everything here is pure (bytes in, frames out; values in, bytes out); the serial port is :mod:`drivers.links`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from drivers.framing import (
    NEED,
    NO_RUN,
    FrameError,
    LineRules,
    Need,
    Rejected,
    Run,
    StreamDecoder,
    all_finite,
    crc16_xmodem,
    crc16_xmodem_c,
    frozen_builder,
    frozen_rows,
    hex_checksum,
    xor8,
)
from proc_control.messages.convert import wxyz_from_xyzw, xyzw_from_wxyz
from proc_control.model.quaternion import quat_from_euler

# -- ASCII ----------------------------------------------------------------------------------------------------
ASCII_SYNC = 0x24  # '$'
BINARY_SYNC = 0xFA
_BINARY = bytes([BINARY_SYNC])
MAX_ASCII = 512  # longest sentence accepted (VN-100 sentences are < 200 bytes)

_V3 = ('x', 'y', 'z')
ASCII_FIELDS: Mapping[str, tuple[str, ...]] = {
    'VNYPR': ('yaw', 'pitch', 'roll'),
    'VNQTN': ('qx', 'qy', 'qz', 'qw'),
    'VNQMR': ('qx', 'qy', 'qz', 'qw', *(f'mag_{a}' for a in _V3), *(f'accel_{a}' for a in _V3),
              *(f'gyro_{a}' for a in _V3)),
    'VNYMR': ('yaw', 'pitch', 'roll', *(f'mag_{a}' for a in _V3), *(f'accel_{a}' for a in _V3),
              *(f'gyro_{a}' for a in _V3)),
    'VNYBA': ('yaw', 'pitch', 'roll', *(f'accel_{a}' for a in _V3), *(f'gyro_{a}' for a in _V3)),
    'VNYIA': ('yaw', 'pitch', 'roll', *(f'accel_{a}' for a in _V3), *(f'gyro_{a}' for a in _V3)),
    'VNIMU': (*(f'mag_{a}' for a in _V3), *(f'accel_{a}' for a in _V3), *(f'gyro_{a}' for a in _V3),
              'temperature', 'pressure'),
    'VNDTV': ('dt', 'dtheta_x', 'dtheta_y', 'dtheta_z', 'dvel_x', 'dvel_y', 'dvel_z'),
}  # fmt: skip
#: Units of the ASCII fields as sent: deg (YPR), Gauss (mag), m/s² (accel), rad/s (gyro), °C, kPa, s, deg, m/s.
ADOR: Mapping[str, int] = {
    'VNYPR': 1, 'VNQTN': 2, 'VNQMR': 8, 'VNYMR': 14, 'VNYBA': 16, 'VNYIA': 17, 'VNIMU': 19, 'VNDTV': 30,
}  # fmt: skip
ADOF_RATES = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200)  # Hz, register 7
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 460800, 921600)
REPLY_TYPES = ('VNRRG', 'VNWRG', 'VNASY', 'VNTAR', 'VNRST', 'VNRFS', 'VNWNV', 'VNKMD', 'VNKAD')
ERROR_CODES: Mapping[int, str] = {
    1: 'hard fault', 2: 'serial buffer overflow', 3: 'invalid checksum', 4: 'invalid command',
    5: 'not enough parameters', 6: 'too many parameters', 7: 'invalid parameter', 8: 'invalid register',
    9: 'unauthorized access', 10: 'watchdog reset', 11: 'output buffer overflow', 12: 'insufficient baud rate',
    255: 'error buffer overflow',
}  # fmt: skip
REG_BAUD, REG_ADOR, REG_ADOF, REG_PROTOCOL = 5, 6, 7, 30
REG_BINARY_OUTPUT = (75, 76, 77)
BINARY_RATE_HZ = 800  # binary output rate divisors divide this IMU rate


@dataclass(frozen=True, slots=True)
class VnAscii:
    """An asynchronous ASCII output: its type (e.g. 'VNQMR'), the values as sent, how it was checked."""

    kind: str
    values: tuple[float, ...]
    checksum: str  # 'xor' | 'crc' | 'none' (the literal *XX)
    count: int | None = None

    @property
    def fields(self) -> dict[str, float]:
        return dict(zip(ASCII_FIELDS[self.kind], self.values, strict=True))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'type': self.kind, 'checksum': self.checksum, **self.fields}
        if self.count is not None:
            out['count'] = self.count
        return out


_vn_ascii = frozen_builder(VnAscii)


@dataclass(frozen=True, slots=True)
class VnError:
    """``$VNERR,<code>``: the sensor refused a command."""

    code: int
    checksum: str
    kind: str = 'VNERR'

    @property
    def message(self) -> str:
        return ERROR_CODES.get(self.code, 'unknown error')

    def to_dict(self) -> dict[str, Any]:
        return {'type': self.kind, 'checksum': self.checksum, 'code': self.code, 'message': self.message}


@dataclass(frozen=True, slots=True)
class VnReply:
    """The sensor's answer to a command (``$VNRRG,<reg>,...``, ``$VNWRG,...`` echo, ``$VNASY``, ``$VNTAR``...)."""

    kind: str
    register: int | None
    values: tuple[str, ...]
    checksum: str

    def to_dict(self) -> dict[str, Any]:
        return {'type': self.kind, 'checksum': self.checksum, 'register': self.register, 'values': list(self.values)}


# -- binary ---------------------------------------------------------------------------------------------------
# (bit, name, struct format) per group; sizes per the VN-100 manual / programming library.
GROUP_COMMON, GROUP_TIME, GROUP_IMU, GROUP_ATTITUDE = 0, 1, 2, 4
GROUP_NAMES: Mapping[int, str] = {
    GROUP_COMMON: 'common',
    GROUP_TIME: 'time',
    GROUP_IMU: 'imu',
    GROUP_ATTITUDE: 'attitude',
}
VN100_GROUPS = (GROUP_COMMON, GROUP_TIME, GROUP_IMU, GROUP_ATTITUDE)
BINARY_FIELDS: Mapping[int, tuple[tuple[int, str, str], ...]] = {
    GROUP_COMMON: (
        (0, 'time_startup', 'Q'), (1, 'time_gps', 'Q'), (2, 'time_syncin', 'Q'), (3, 'ypr', '3f'),
        (4, 'quaternion', '4f'), (5, 'angular_rate', '3f'), (6, 'position', '3d'), (7, 'velocity', '3f'),
        (8, 'accel', '3f'), (9, 'imu', '6f'), (10, 'mag_pres', '5f'), (11, 'delta_theta', '7f'),
        (12, 'ins_status', 'H'), (13, 'syncin_cnt', 'I'), (14, 'time_gps_pps', 'Q'),
    ),
    GROUP_TIME: (
        (0, 'time_startup', 'Q'), (1, 'time_gps', 'Q'), (2, 'gps_tow', 'Q'), (3, 'gps_week', 'H'),
        (4, 'time_syncin', 'Q'), (5, 'time_gps_pps', 'Q'), (6, 'time_utc', 'b5BH'), (7, 'syncin_cnt', 'I'),
        (8, 'syncout_cnt', 'I'), (9, 'time_status', 'B'),
    ),
    GROUP_IMU: (
        (0, 'imu_status', 'H'), (1, 'uncomp_mag', '3f'), (2, 'uncomp_accel', '3f'), (3, 'uncomp_gyro', '3f'),
        (4, 'temp', 'f'), (5, 'pres', 'f'), (6, 'delta_theta', '4f'), (7, 'delta_vel', '3f'), (8, 'mag', '3f'),
        (9, 'accel', '3f'), (10, 'angular_rate', '3f'), (11, 'sens_sat', 'H'),
    ),
    GROUP_ATTITUDE: (
        (0, 'vpe_status', 'H'), (1, 'ypr', '3f'), (2, 'quaternion', '4f'), (3, 'dcm', '9f'), (4, 'mag_ned', '3f'),
        (5, 'accel_ned', '3f'), (6, 'linear_accel_body', '3f'), (7, 'linear_accel_ned', '3f'), (8, 'ypr_u', '3f'),
    ),
}  # fmt: skip
_FIELD_BY_NAME: Mapping[str, tuple[int, int, str]] = {
    f'{GROUP_NAMES[g]}.{name}': (g, bit, fmt) for g, fields in BINARY_FIELDS.items() for bit, name, fmt in fields
}


@dataclass(frozen=True, slots=True)
class VnBinary:
    """A binary output: groups byte, one field mask per group present, and the decoded fields ('group.field')."""

    groups: int
    masks: tuple[int, ...]
    fields: Mapping[str, Any]
    kind: str = 'binary'

    def to_dict(self) -> dict[str, Any]:
        return {
            'type': self.kind,
            'groups': self.groups,
            'masks': list(self.masks),
            **{k: list(v) if isinstance(v, tuple) else v for k, v in self.fields.items()},
        }


@dataclass(frozen=True, slots=True)
class BinaryLayout:
    """The structure of a binary frame for one groups byte and its masks (what the header announces)."""

    groups: int
    length: int  # whole frame, sync to CRC
    header: int  # bytes before the payload (sync, groups, masks)
    masks: tuple[int, ...]
    payload: struct.Struct  # the payload's values, little-endian, in protocol order
    whole: struct.Struct  # the whole frame: the same values, the header and the CRC as padding
    slices: tuple[tuple[str, int, int], ...]  # field name, first value index, value count (1 = scalar)
    #: payload values tuples -> their frames
    build: Callable[[Iterable[tuple[Any, ...]]], list[VnBinary]] = field(repr=False, compare=False)
    #: the frame's first bytes: sync, groups, masks
    head: bytes = field(repr=False, compare=False)
    #: the CRC-16 of ``head`` after the sync (where the CRC of the rest of a frame with this header starts)
    head_crc: int = field(repr=False, compare=False)
    #: a frame as (header, rest): what ``checked`` checks
    split: struct.Struct = field(repr=False, compare=False)

    def __deepcopy__(self, memo: dict[int, Any]) -> BinaryLayout:
        return self  # immutable (a decoder copied with its layout cache shares them)

    def frame(self, buf: bytes | bytearray | memoryview, start: int) -> VnBinary:
        """The frame whose sync is at ``start`` in ``buf`` (its CRC already checked)."""
        return self.build((self.payload.unpack_from(buf, start + self.header),))[0]

    def frames(self, buf: bytes | bytearray, start: int, count: int) -> list[VnBinary]:
        """``count`` back-to-back frames from ``start`` (their CRCs already checked): one unpacking pass."""
        with memoryview(buf) as view:  # released before the decoder's buffer is resized
            return self.build(self.whole.iter_unpack(view[start : start + count * self.length]))

    def checked(self, buf: bytearray, start: int) -> int:
        """How many back-to-back frames from ``start`` have this layout's header and a good CRC, up to the first
        that has not (``_binary_at``'s checks, one frame after the other).

        The first frames one by one (a run that ends there, as on a corrupted stream, costs no iterator set-up),
        the rest out of one C iterator as (header, rest): the header compared whole, the CRC of the rest chained
        from the CRC of the header's bytes after the sync (crc_hqx's own chaining: the frame's CRC when the header
        is this one). No slice nor method call per frame; the iterator is lazy: the frames after the first that
        fails are not read."""
        length = self.length
        count = (len(buf) - start) // length
        head = self.head
        crc = crc16_xmodem_c
        first = min(count, _ONE_BY_ONE)
        done = 0
        s = start
        while done < first:
            if not buf.startswith(head, s) or crc(buf[s + 1 : s + length], 0):
                return done
            done += 1
            s += length
        if done == count:
            return done
        init = self.head_crc
        # Both views are released before the decoder's buffer may be resized (the iterator is gone by then).
        with memoryview(buf) as view, view[s : start + count * length] as part:
            for header, rest in self.split.iter_unpack(part):
                if header != head or crc(rest, init):
                    break
                done += 1
        return done


#: frames of a run checked one by one before ``BinaryLayout.checked``'s iterator (its set-up costs about as much)
_ONE_BY_ONE = 4


def _frames_builder(
    groups: int, masks: tuple[int, ...], slices: Sequence[tuple[str, int, int]]
) -> Callable[[Iterable[tuple[Any, ...]]], list[VnBinary]]:
    """The frames of one layout from their payload values: the fields dict written out as a display (generated
    once per layout: 2.5x faster than a comprehension over the slices, which was most of a frame's decoding),
    each value a loop variable (reading a local is cheaper than an item of the row)."""
    target = ''.join(f'_v{i}, ' for i in range(sum(n for _, _, n in slices)))
    items = ', '.join(
        f'{name!r}: ' + (f'_v{i}' if n == 1 else '(' + ''.join(f'_v{j}, ' for j in range(i, i + n)) + ')')
        for name, i, n in slices
    )
    values = {'groups': '_groups', 'masks': '_masks', 'fields': f'{{{items}}}'}
    return frozen_rows(VnBinary, values, {'_groups': groups, '_masks': masks}, target)


def binary_layout(groups: int, masks: Sequence[int]) -> BinaryLayout:
    """Payload structure for a groups byte and its masks; FrameError for what a VN-100 cannot send."""
    present = [g for g in range(8) if groups >> g & 1]
    if not present:
        raise FrameError('binary header with no output group')
    fmt = '<'
    slices: list[tuple[str, int, int]] = []
    index = 0
    for g, mask in zip(present, masks, strict=True):
        if g not in BINARY_FIELDS:
            raise FrameError(f'binary output group bit {g} is not a VN-100 group')
        known = {bit: (name, f) for bit, name, f in BINARY_FIELDS[g]}
        if mask == 0:
            raise FrameError(f'binary group {GROUP_NAMES[g]} present with an empty field mask')
        for bit in range(16):
            if mask >> bit & 1:
                if bit not in known:
                    raise FrameError(f'binary field bit {bit} of group {GROUP_NAMES[g]} is not a VN-100 field')
                name, f = known[bit]
                count = len(struct.unpack('<' + f, bytes(struct.calcsize('<' + f))))
                fmt += f
                slices.append((f'{GROUP_NAMES[g]}.{name}', index, count))
                index += count
    header = 2 + 2 * len(present)
    s = struct.Struct(fmt)
    whole = struct.Struct(f'<{header}x{fmt[1:]}2x')
    masks = tuple(masks)
    build = _frames_builder(groups, masks, slices)
    head = struct.pack(f'<BB{len(masks)}H', BINARY_SYNC, groups, *masks)
    split = struct.Struct(f'<{header}s{s.size + 2}s')
    length = header + s.size + 2
    return BinaryLayout(
        groups, length, header, masks, s, whole, tuple(slices), build, head, crc16_xmodem(head[1:]), split
    )


class Vn100Decoder(StreamDecoder):
    """ASCII sentences and binary frames, mixed on one stream as the sensor may send them.

    ``accept_unchecked``: accept the literal ``*XX`` form (no checksum). The sensor never sends it itself; it is
    there for logs and hand-typed commands, so a live link may turn it off.
    """

    max_frame = 1024
    syncs = (bytes([ASCII_SYNC]), bytes([BINARY_SYNC]))
    line_rules = LineRules(
        MAX_ASCII,
        (_BINARY,),  # no sentence contains 0xFA: a binary frame inside a candidate gets its chance at once
        'ASCII sentence broken by a binary frame',
        'ASCII sentence without end of line',
        'ASCII sentence cut short',
    )

    def __init__(self, accept_unchecked: bool = True) -> None:
        super().__init__()
        self.accept_unchecked = accept_unchecked
        self._layouts: dict[bytes, BinaryLayout | FrameError] = {}
        self._last: tuple[bytes, BinaryLayout] | None = None  # the last good header (after the sync), its layout

    def _decode_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        if buf[start] == BINARY_SYNC:
            return self._binary_at(buf, start, final)
        return self._line_at(buf, start, final)

    def _run_at(self, buf: bytearray, start: int) -> Run:
        if buf[start] != BINARY_SYNC:
            return self._line_run(buf, start)
        if self._last is None:
            return NO_RUN
        # Frames with the last good header and a good CRC, as _binary_at accepts them.
        layout = self._last[1]
        count = layout.checked(buf, start)
        if not count:
            return NO_RUN
        length = layout.length
        return layout.frames(buf, start, count), range(start + length, start + count * length + 1, length), 'binary'

    def _parse_line(self, line: bytearray) -> VnAscii | VnError | VnReply:
        return parse_ascii(bytes(line), self.accept_unchecked)

    # -- binary -----------------------------------------------------------------------------------------------
    def _binary_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        last = self._last
        if last is not None and buf.startswith(last[0], start + 1):  # the header of the last good one: its layout
            layout = last[1]
        else:
            got = self._header_at(buf, start, final)
            if not isinstance(got, BinaryLayout):
                return got
            layout = got
        end = start + layout.length
        if len(buf) < end:
            return self._truncated(buf, start) if final else NEED
        if crc16_xmodem(buf[start + 1 : end]) != 0:
            return self._reject('checksum', 'binary frame CRC-16 mismatch', buf, start, end), end
        return layout.frame(buf, start), end

    def _header_at(self, buf: bytearray, start: int, final: bool) -> BinaryLayout | tuple[Any, int] | Need:
        n = len(buf)
        if n - start < 2:
            return self._truncated(buf, start) if final else NEED
        groups = buf[start + 1]
        header = 2 + 2 * groups.bit_count()
        if n - start < header:
            return self._truncated(buf, start) if final else NEED
        key = bytes(buf[start + 1 : start + header])
        layout = self._layouts.get(key)
        if layout is None:
            try:
                masks = struct.unpack_from(f'<{groups.bit_count()}H', key, 1)
                layout = binary_layout(groups, masks)
            except FrameError as exc:
                layout = exc
            if len(self._layouts) < 256:  # a bounded cache: garbage headers must not grow it forever
                self._layouts[key] = layout
        if isinstance(layout, FrameError):
            return self._reject('malformed', str(layout), buf, start, start + header), start + header
        self._last = (key, layout)
        return layout

    def _truncated(self, buf: bytearray, start: int) -> tuple[Rejected, int]:
        return self._reject('truncated', 'binary frame cut short', buf, start, len(buf)), len(buf)


def parse_ascii(line: bytes, accept_unchecked: bool = True) -> VnAscii | VnError | VnReply:
    """One sentence ``$VN...*CS\\r\\n`` (the end of line is optional); FrameError says what is wrong."""
    text = line.rstrip(b'\r\n')
    if not text.startswith(b'$'):
        raise FrameError('ASCII sentence does not start with $')
    star = text.rfind(b'*')
    if star < 0:
        raise FrameError('ASCII sentence without *checksum')
    body = text[1:star]
    cs = text[star + 1 :]
    if cs == b'XX':
        if not accept_unchecked:
            raise FrameError('unchecked *XX sentence refused', 'checksum')
        how = 'none'
    elif len(cs) == 2:
        want = hex_checksum(cs)
        if xor8(body) != want:
            raise FrameError(f'XOR checksum mismatch: sent {want:02X}, computed {xor8(body):02X}', 'checksum')
        how = 'xor'
    elif len(cs) == 4:
        want = hex_checksum(cs)
        got = crc16_xmodem(body)
        if got != want:
            raise FrameError(f'CRC-16 mismatch: sent {want:04X}, computed {got:04X}', 'checksum')
        how = 'crc'
    else:
        raise FrameError(f'checksum of {len(cs)} characters (2 or 4 expected)')
    try:
        fields = body.decode('ascii').split(',')
    except UnicodeDecodeError:
        raise FrameError('non-ASCII byte in sentence') from None
    kind = fields[0]
    args = fields[1:]
    names = ASCII_FIELDS.get(kind)  # the outputs first: the common case (no output type is VNERR or a reply)
    if names is None:
        return _reply(kind, args, how)
    count = None
    if args and args[-1][:1] == 'T':
        tail = args[-1][1:]
        if not tail.isdigit():
            raise FrameError(f'{kind}: bad counter field {args[-1]!r}')
        count = int(tail)
        args = args[:-1]
    if len(args) != len(names):
        raise FrameError(f'{kind}: {len(args)} fields, {len(names)} expected')
    try:
        values = tuple(map(float, args))
    except ValueError:
        raise FrameError(f'{kind}: non-numeric field') from None
    # float() takes '1_000': refused. Here kind is a known type and the counter all digits, so a '_' is in args.
    if not all_finite(values) or b'_' in body:
        raise FrameError(f'{kind}: non-finite or malformed number')
    return _vn_ascii(kind, values, how, count)


def _reply(kind: str, args: list[str], how: str) -> VnError | VnReply:
    """``$VNERR`` or the answer to a command (parse_ascii's sentences that are not outputs)."""
    if kind == 'VNERR':
        if len(args) != 1 or not args[0].isdigit():
            raise FrameError('VNERR without a numeric error code')
        return VnError(int(args[0]), how)
    if kind in REPLY_TYPES:
        register = None
        if kind in ('VNRRG', 'VNWRG'):
            if not args or not args[0].isdigit():
                raise FrameError(f'{kind} without a register number')
            register = int(args[0])
            args = args[1:]
        return VnReply(kind, register, tuple(args), how)
    raise FrameError(f'unknown VN-100 sentence type {kind!r}')


# -- encoders -------------------------------------------------------------------------------------------------


def _checksummed(body: str, checksum: str) -> bytes:
    raw = body.encode('ascii')
    if checksum == 'xor':
        tail = f'{xor8(raw):02X}'
    elif checksum == 'crc':
        tail = f'{crc16_xmodem(raw):04X}'
    elif checksum == 'none':
        tail = 'XX'
    else:
        raise FrameError(f"checksum must be 'xor', 'crc' or 'none', got {checksum!r}")
    return b'$' + raw + b'*' + tail.encode('ascii') + b'\r\n'


def encode_ascii(
    kind: str, values: Sequence[float], checksum: str = 'xor', count: int | None = None, decimals: int = 6
) -> bytes:
    """An asynchronous ASCII output sentence of ``kind`` (e.g. 'VNQMR') with ``values`` in the sensor's order."""
    names = ASCII_FIELDS.get(kind)
    if names is None:
        raise FrameError(f'unknown VN-100 sentence type {kind!r}')
    if len(values) != len(names):
        raise FrameError(f'{kind} takes {len(names)} values, got {len(values)}')
    if not all(math.isfinite(float(v)) for v in values):
        raise FrameError(f'{kind}: non-finite value')
    parts = [kind, *(f'{float(v):+.{decimals}f}' for v in values)]
    if count is not None:
        parts.append(f'T{int(count)}')
    return _checksummed(','.join(parts), checksum)


def encode_vnqmr(
    quat_xyzw: Sequence[float],
    mag: Sequence[float],
    accel: Sequence[float],
    gyro: Sequence[float],
    checksum: str = 'xor',
) -> bytes:
    """``$VNQMR``: quaternion as VectorNav sends it (x, y, z, w: scalar LAST), Gauss, m/s², rad/s."""
    return encode_ascii('VNQMR', [*quat_xyzw, *mag, *accel, *gyro], checksum)


def encode_error(code: int, checksum: str = 'xor') -> bytes:
    return _checksummed(f'VNERR,{int(code):02d}', checksum)


def encode_binary(fields: Mapping[str, Any]) -> bytes:
    """A binary output frame carrying ``fields`` ({'common.quaternion': (x, y, z, w), ...}), in protocol order."""
    by_group: dict[int, list[tuple[int, str, str]]] = {}
    for name in fields:
        if name not in _FIELD_BY_NAME:
            raise FrameError(f'unknown binary field {name!r}')
        g, bit, f = _FIELD_BY_NAME[name]
        by_group.setdefault(g, []).append((bit, name, f))
    if not by_group:
        raise FrameError('a binary frame needs at least one field')
    groups = 0
    masks: list[int] = []
    payload = b''
    for g in sorted(by_group):
        groups |= 1 << g
        mask = 0
        for bit, name, f in sorted(by_group[g]):
            mask |= 1 << bit
            value = fields[name]
            vals = tuple(value) if isinstance(value, (tuple, list)) else (value,)
            try:
                payload += struct.pack('<' + f, *vals)
            except struct.error as exc:
                raise FrameError(f'{name}: {exc}') from None
        masks.append(mask)
    body = bytes([groups]) + struct.pack(f'<{len(masks)}H', *masks) + payload
    return b'\xfa' + body + crc16_xmodem(body).to_bytes(2, 'big')


# -- configuration commands -----------------------------------------------------------------------------------


def command(body: str, checksum: str = 'xor') -> bytes:
    """Any command, e.g. ``command('VNRRG,05')`` -> ``$VNRRG,05*XX\\r\\n`` with its checksum."""
    return _checksummed(body, checksum)


def read_register(register: int, checksum: str = 'xor') -> bytes:
    return command(f'VNRRG,{int(register):02d}', checksum)


def write_register(register: int, values: Sequence[Any], checksum: str = 'xor') -> bytes:
    return command(','.join([f'VNWRG,{int(register):02d}', *(str(v) for v in values)]), checksum)


def set_async_type(kind: str | int, checksum: str = 'xor') -> bytes:
    """Register 6 (ADOR): which ASCII output the sensor streams ('VNQMR' or its number; 0 = off)."""
    ador = ADOR.get(kind) if isinstance(kind, str) else int(kind)
    if ador is None or (ador not in ADOR.values() and ador != 0):
        raise FrameError(f'unknown asynchronous output type {kind!r}')
    return write_register(REG_ADOR, [ador], checksum)


def set_async_rate(hz: int, checksum: str = 'xor') -> bytes:
    """Register 7 (ADOF): asynchronous output rate, one of 1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200 Hz."""
    if hz not in ADOF_RATES:
        raise FrameError(f'asynchronous rate {hz} Hz not one of {ADOF_RATES}')
    return write_register(REG_ADOF, [hz], checksum)


def set_baud(baud: int, checksum: str = 'xor') -> bytes:
    """Register 5: serial baud rate."""
    if baud not in BAUD_RATES:
        raise FrameError(f'baud rate {baud} not one of {BAUD_RATES}')
    return write_register(REG_BAUD, [baud], checksum)


def set_binary_output(
    output: int,
    async_mode: int,
    rate_divisor: int,
    masks: Mapping[str, int],
    checksum: str = 'xor',
) -> bytes:
    """Registers 75-77 (binary output 1-3): ``$VNWRG,75,<mode>,<divisor of 800 Hz>,<groups hex>,<masks hex>...``.

    ``masks``: group name ('common', 'time', 'imu', 'attitude') -> field mask; ``async_mode`` 0 none, 1 port 1,
    2 port 2, 3 both.
    """
    if output not in (1, 2, 3):
        raise FrameError(f'binary output must be 1, 2 or 3, got {output}')
    if async_mode not in (0, 1, 2, 3):
        raise FrameError(f'async mode must be 0..3, got {async_mode}')
    if not 1 <= rate_divisor <= 0xFFFF:
        raise FrameError(f'rate divisor must be 1..65535, got {rate_divisor}')
    bits = {name: g for g, name in GROUP_NAMES.items()}
    groups = 0
    for name, mask in masks.items():
        if name not in bits:
            raise FrameError(f'unknown binary group {name!r}')
        binary_layout(1 << bits[name], [mask])  # validates the mask against the VN-100's fields
        groups |= 1 << bits[name]
    ordered = [masks[GROUP_NAMES[g]] for g in sorted(bits.values()) if groups >> g & 1]
    values = [async_mode, rate_divisor, f'{groups:02X}', *(f'{m:04X}' for m in ordered)]
    return write_register(REG_BINARY_OUTPUT[output - 1], values, checksum)


def async_pause(checksum: str = 'xor') -> bytes:
    return command('VNASY,0', checksum)


def async_resume(checksum: str = 'xor') -> bytes:
    return command('VNASY,1', checksum)


def tare(checksum: str = 'xor') -> bytes:
    return command('VNTAR', checksum)


def write_settings(checksum: str = 'xor') -> bytes:
    return command('VNWNV', checksum)


def reset(checksum: str = 'xor') -> bytes:
    return command('VNRST', checksum)


# -- attitude conventions (VectorNav side of the edge) ---------------------------------------------------------


# VectorNav's quaternion is scalar last like ROS's: the order flips in proc_control.messages.convert only.
quat_wxyz_from_vn = wxyz_from_xyzw
quat_vn_from_wxyz = xyzw_from_wxyz


def quat_wxyz_from_ypr(yaw_deg: float, pitch_deg: float, roll_deg: float) -> tuple[float, float, float, float]:
    """VectorNav yaw, pitch, roll (ZYX, degrees, body w.r.t. NED) -> unit quaternion [w, x, y, z] (Fossen 2.4)."""
    w, x, y, z = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg)).tolist()
    return (w, x, y, z)
