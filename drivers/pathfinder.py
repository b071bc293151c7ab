"""Teledyne RD Instruments PathFinder DVL: PD0, PD4, PD5 binary ensembles, PD6/PD13 ASCII lines, commands.

Facts (protocols.md, sonia-interface.md; PathFinder guide 95B-6116-00):

- PD0: ``7F 7F``, u16 byte count (without the checksum), spare, number of data types, their u16 offsets; each data
  type starts with its u16 ID (0x0000 fixed leader, 0x0080 variable leader, 0x0600 bottom track, ...). Checksum =
  sum of the bytes modulo 65536, u16 LE, right after the counted bytes. PD0 bottom-track velocity is the BOTTOM
  moving relative to the instrument: the opposite of the vessel's motion.
- PD4 (47 bytes) / PD5 (88 bytes): ``7D``, structure id 0/1, u16 byte count (without checksum), system config
  (bits 7-6: 00 beam, 01 instrument, 10 ship, 11 earth), velocities in mm/s of the VESSEL, ranges in cm, ...
- PD6 / PD13: ASCII lines ``:SA``, ``:TS``, ``:BI``, ``:BS``, ``:BE``, ``:BD`` (and the water-mass ``:W?``
  twins, and PD13's ``:RA``), velocities in mm/s, status A (good) or V (bad); no checksum.
- −32768 marks an invalid velocity; a range of 0 means no bottom detection on that beam.

Pure parsers and encoders; the UDP/TCP/serial links are in :mod:`drivers.links`.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import astuple, dataclass, fields
from operator import attrgetter
from typing import Any, ClassVar

from drivers.framing import (
    NEED,
    NO_RUN,
    FrameError,
    LineRules,
    Need,
    Run,
    Source,
    StreamDecoder,
    frozen_builder,
    frozen_row,
    frozen_rows,
    pick_source,
    sum16,
    sum16_run,
)

INVALID = -32768
PD0_SYNC = b'\x7f\x7f'
PD45_SYNC = 0x7D
PD6_SYNC = 0x3A  # ':'
PD4_ID, PD5_ID = 0, 1
PD4_NBYTES, PD5_NBYTES = 45, 86  # counted bytes, checksum excluded
PD0_MAX = 4096
ID_FIXED, ID_VARIABLE, ID_VELOCITY, ID_BOTTOM = 0x0000, 0x0080, 0x0100, 0x0600
COORDINATES = ('beam', 'instrument', 'ship', 'earth')  # system config bits 7-6 / EX bits 4-3
#: frame_id SONIA's provider_dvl writes for each coordinate system
SONIA_FRAME_IDS = ('/NoTF', '/Instrument', '/Vessel', '/ENU')

#: The configuration script of SONIA's provider (sonia-interface.md); the last-but-two line picks PD4 or PD5.
CONFIG_SCRIPT = (
    'CR1', 'CF11100', 'BP001', 'BX03100', 'EA+04500', 'ED100', 'ES35', 'EX10111', 'EZ10000010', 'TE00000000',
    'TP00:00.00', 'CT 0', '#EV00000', '#PD5', 'CK', 'CS',
)  # fmt: skip
BREAK = '==='  # what SONIA's provider sends to stop pinging


def config_script(pd: int = 5) -> list[bytes]:
    """The commands of SONIA's script, each terminated by CR, with ``#PD4`` or ``#PD5`` as chosen."""
    if pd not in (4, 5):
        raise FrameError(f'SONIA configures the DVL for PD4 or PD5, not PD{pd}')
    return [(f'#PD{pd}' if c == '#PD5' else c).encode('ascii') + b'\r' for c in CONFIG_SCRIPT]


def _valid(v: int) -> float | None:
    return None if v == INVALID else float(v)


# -- PD4 / PD5 ------------------------------------------------------------------------------------------------
#: the 45 counted bytes of a PD4 ensemble (sync, id and byte count included), little-endian
PD4_STRUCT = struct.Struct('<BBHB4h4HB4h2HB4BHHh')
#: the 41 more of a PD5, right after them
PD5_EXTRA_STRUCT = struct.Struct('<BHhhH4i4i')
assert PD4_STRUCT.size == PD4_NBYTES and PD4_STRUCT.size + PD5_EXTRA_STRUCT.size == PD5_NBYTES


@dataclass(frozen=True, slots=True)
class Pd45:
    """A PD4 (``pd5`` None) or PD5 ensemble, fields as sent (mm/s, cm, dm, 0.01 deg, 0.01 °C)."""

    system_config: int
    velocity: tuple[int, int, int, int]  # X, Y, Z, error (or E, N, U, error in earth coordinates), mm/s
    ranges: tuple[int, int, int, int]  # vertical range per beam, cm (0 = no detection)
    bottom_status: int
    ref_velocity: tuple[int, int, int, int]  # reference layer (water mass), mm/s
    ref_start: int  # dm
    ref_end: int  # dm
    ref_status: int
    first_ping: tuple[int, int, int, int]  # hour, minute, second, hundredths
    bit: int
    speed_of_sound: int  # m/s
    temperature: int  # 0.01 °C
    pd5: Pd5Extra | None = None

    @property
    def kind(self) -> str:
        return 'PD5' if self.pd5 else 'PD4'

    @property
    def coordinates(self) -> str:
        return COORDINATES[self.system_config >> 6 & 3]

    @property
    def velocity_m_s(self) -> tuple[float | None, ...]:
        return tuple(None if v == INVALID else v / 1000.0 for v in self.velocity)

    @property
    def ranges_m(self) -> tuple[float | None, ...]:
        return _ranges_m(self.ranges)

    @property
    def altitude_m(self) -> float | None:
        """Mean of the beams' vertical ranges that detected the bottom (not corrected for pitch and roll)."""
        return _altitude(self.ranges_m)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'type': self.kind}
        for f in fields(self):
            if f.name != 'pd5':
                v = getattr(self, f.name)
                out[f.name] = list(v) if isinstance(v, tuple) else v
        if self.pd5:
            for f in fields(self.pd5):
                v = getattr(self.pd5, f.name)
                out[f.name] = list(v) if isinstance(v, tuple) else v
        out['si'] = {
            'coordinates': self.coordinates,
            'velocity_m_s': list(self.velocity_m_s),
            'ranges_m': list(self.ranges_m),
            'altitude_m': self.altitude_m,
            'temperature_c': self.temperature / 100.0,
        }
        return out


@dataclass(frozen=True, slots=True)
class Pd5Extra:
    """The fields PD5 adds to PD4, in the ensemble's raw units (see the comments)."""

    salinity: int  # ppt
    depth: int  # dm
    pitch: int  # 0.01 deg
    roll: int  # 0.01 deg
    heading: int  # 0.01 deg
    bottom_dmg: tuple[int, int, int, int]  # distance made good E, N, U, error, dm
    ref_dmg: tuple[int, int, int, int]


def _ranges_m(ranges_cm: Sequence[int]) -> tuple[float | None, ...]:
    """cm -> m per beam; None for 0 (no bottom detection)."""
    return tuple(None if r == 0 else r / 100.0 for r in ranges_cm)


def _altitude(ranges_m: Sequence[float | None]) -> float | None:
    good = [r for r in ranges_m if r is not None]
    return sum(good) / len(good) if good else None


def parse_pd45(frame: bytes | bytearray | memoryview) -> Pd45:
    """One PD4 or PD5 ensemble (checksum included); FrameError says what is wrong."""
    if len(frame) < 4 or frame[0] != PD45_SYNC:
        raise FrameError('PD4/PD5 frame does not start with 7D')
    sid = frame[1]
    nbytes = frame[2] | frame[3] << 8
    want = {PD4_ID: PD4_NBYTES, PD5_ID: PD5_NBYTES}.get(sid)
    if want is None:
        raise FrameError(f'PD4/PD5 structure id {sid} (0 or 1 expected)')
    if nbytes != want:
        raise FrameError(f'PD{4 + sid} byte count {nbytes} ({want} expected)')
    if len(frame) != nbytes + 2:
        raise FrameError(f'PD{4 + sid} frame of {len(frame)} bytes ({nbytes + 2} expected)', 'truncated')
    sent = frame[nbytes] | frame[nbytes + 1] << 8
    if sum16(memoryview(frame)[:nbytes]) != sent:
        raise FrameError(f'PD{4 + sid} checksum mismatch', 'checksum')
    return unpack_pd45(frame, 0, sid)


#: the headers of the two ensembles (sync, structure id, byte count) -> (structure id, byte count)
PD45_HEADERS: Mapping[bytes, tuple[int, int]] = {
    bytes([PD45_SYNC, sid]) + nbytes.to_bytes(2, 'little'): (sid, nbytes)
    for sid, nbytes in ((PD4_ID, PD4_NBYTES), (PD5_ID, PD5_NBYTES))
}
# whole ensembles (checksum as padding), for unpacking a run of them at once
_WHOLE = {
    PD4_ID: struct.Struct(PD4_STRUCT.format + '2x'),
    PD5_ID: struct.Struct(PD4_STRUCT.format + PD5_EXTRA_STRUCT.format[1:] + '2x'),
}
# struct values -> the dataclasses' fields (a scalar or a tuple each)
_PD4_FIELDS = (3, slice(4, 8), slice(8, 12), 12, slice(13, 17), 17, 18, 19, slice(20, 24), 24, 25, 26)
_PD5_FIELDS = (0, 1, 2, 3, 4, slice(5, 9), slice(9, 13))  # of the values after the PD4 part's
_PD4_VALUES = len(PD4_STRUCT.unpack(bytes(PD4_STRUCT.size)))  # values of the PD4 part (a PD5's extra follow)


def _field_sources(cls: type, picks: tuple[int | slice, ...], shift: int = 0) -> dict[str, Source]:
    """``frozen_rows`` values of ``cls``'s first fields: the struct values ``picks`` (shifted by ``shift``)."""
    moved = [p + shift if isinstance(p, int) else slice(p.start + shift, p.stop + shift) for p in picks]
    return {f.name: pick_source(p) for f, p in zip(fields(cls), moved, strict=False)}


#: whole ensembles' struct values -> their Pd45 (a PD5's with its Pd5Extra), per structure id
_PD45_ROWS = {
    PD4_ID: frozen_rows(Pd45, _field_sources(Pd45, _PD4_FIELDS)),
    PD5_ID: frozen_rows(
        Pd45,
        {**_field_sources(Pd45, _PD4_FIELDS), 'pd5': (Pd5Extra, _field_sources(Pd5Extra, _PD5_FIELDS, _PD4_VALUES))},
    ),
}


def _pd45_run(buf: bytearray, start: int, count: int, sid: int, length: int) -> list[Pd45]:
    """``count`` back-to-back ensembles from ``start``, all checked: ``unpack_pd45`` of each, one unpacking pass."""
    with memoryview(buf) as view:  # released before the decoder's buffer is resized
        return _PD45_ROWS[sid](_WHOLE[sid].iter_unpack(view[start : start + count * length]))


def unpack_pd45(buf: bytes | bytearray | memoryview, start: int, sid: int) -> Pd45:
    """The PD4 (``sid`` PD4_ID) or PD5 ensemble at ``start`` in ``buf``, its header and checksum already checked."""
    return _PD45_ROWS[sid]((_WHOLE[sid].unpack_from(buf, start),))[0]  # the run's construction, for one


def encode_pd45(frame: Pd45) -> bytes:
    """The bytes of a PD4 (or PD5 when ``frame.pd5``) ensemble, checksum included."""
    sid = PD5_ID if frame.pd5 else PD4_ID
    nbytes = PD5_NBYTES if frame.pd5 else PD4_NBYTES
    try:
        body = PD4_STRUCT.pack(
            PD45_SYNC, sid, nbytes, frame.system_config, *frame.velocity, *frame.ranges, frame.bottom_status,
            *frame.ref_velocity, frame.ref_start, frame.ref_end, frame.ref_status, *frame.first_ping, frame.bit,
            frame.speed_of_sound, frame.temperature,
        )  # fmt: skip
        if frame.pd5:
            p = frame.pd5
            body += PD5_EXTRA_STRUCT.pack(p.salinity, p.depth, p.pitch, p.roll, p.heading, *p.bottom_dmg, *p.ref_dmg)
    except struct.error as exc:
        raise FrameError(f'PD{4 + sid} field out of range: {exc}') from None
    return body + sum16(body).to_bytes(2, 'little')


def _range_cm(r: float | None, most: int) -> int:
    """A beam range (m) as the frame's cm, saturated at ``most``; None, NaN or ±inf is 0, the DVL's "no detection"."""
    return 0 if r is None or not math.isfinite(r) else max(0, min(most, round(r * 100.0)))


def pd4_from_velocity(
    velocity_m_s: Sequence[float | None],
    ranges_m: Sequence[float | None] = (None, None, None, None),
    coordinates: str = 'ship',
    temperature_c: float = 20.0,
    speed_of_sound: int = 1500,
    pd5: Pd5Extra | None = None,
) -> Pd45:
    """A PD4 (or PD5) ensemble from the vessel's velocity (m/s, X Y Z [error]; None = invalid) and ranges (m)."""
    vel = list(velocity_m_s) + [0.0] * (4 - len(velocity_m_s))
    mm = _beams(INVALID if v is None or not math.isfinite(v) else _i16(round(v * 1000.0)) for v in vel[:4])
    cm = _beams(_range_cm(r, 0xFFFF) for r in ranges_m)
    if coordinates not in COORDINATES:
        raise FrameError(f'coordinates must be one of {COORDINATES}')
    config = COORDINATES.index(coordinates) << 6
    return Pd45(
        config, mm, cm, 0, (INVALID,) * 4, 0, 0, 0, (0, 0, 0, 0), 0, speed_of_sound, round(temperature_c * 100), pd5
    )


def _beams(values: Iterable[int]) -> tuple[int, int, int, int]:
    """One value per beam: exactly four (a frame of another count would only fail later, at its encoding)."""
    four = tuple(values)
    if len(four) != 4:
        raise FrameError(f'4 values (one per beam) expected, got {len(four)}')
    return four[0], four[1], four[2], four[3]


def _i16(v: int) -> int:
    # Saturate inside the valid range: -32768 is reserved for "invalid".
    return max(-32767, min(32767, v))


# -- PD0 ------------------------------------------------------------------------------------------------------
_FIXED = struct.Struct('<HBBHBBBBHHHBBBBHBBBBhhBBHHHBBH8sHBBI')  # 58 bytes
_VARIABLE_HEAD = struct.Struct('<HH7BBHHHHhhHh')  # first 28 bytes
_BOTTOM = struct.Struct('<HHHBBBBH4s4H4h4B4B4BHHH4h4B4B4BH4BB4B')  # 81 bytes
assert _FIXED.size == 58 and _VARIABLE_HEAD.size == 28 and _BOTTOM.size == 81

_FIXED_NAMES = (
    'firmware_version', 'firmware_revision', 'system_config', 'real_sim', 'lag_length', 'n_beams', 'n_cells',
    'pings_per_ensemble', 'cell_length', 'blank_after_transmit', 'profiling_mode', 'low_corr_threshold',
    'code_repetitions', 'percent_good_min', 'error_velocity_max', 'tpp_minutes', 'tpp_seconds', 'tpp_hundredths',
    'coord_transform', 'heading_alignment', 'heading_bias', 'sensor_source', 'sensors_available', 'bin1_distance',
    'transmit_pulse_length', 'ref_layer', 'false_target_threshold', 'spare', 'transmit_lag', 'cpu_serial',
    'bandwidth', 'system_power', 'spare2', 'serial_number',
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class Pd0Fixed:
    """Fixed leader (0x0000), 58 bytes, every field as sent."""

    values: tuple[Any, ...]  # in _FIXED_NAMES order

    @property
    def fields(self) -> dict[str, Any]:
        return dict(zip(_FIXED_NAMES, self.values, strict=True))

    @property
    def coordinates(self) -> str:
        return COORDINATES[self.fields['coord_transform'] >> 3 & 3]


@dataclass(frozen=True, slots=True)
class Pd0Variable:
    """Variable leader (0x0080): the documented first 28 bytes decoded, the rest kept as sent."""

    ensemble: int
    rtc: tuple[int, int, int, int, int, int, int]  # year (2 digits), month, day, hour, minute, second, hundredths
    ensemble_msb: int
    bit: int
    speed_of_sound: int  # m/s
    depth: int  # dm
    heading: int  # 0.01 deg
    pitch: int  # 0.01 deg
    roll: int  # 0.01 deg
    salinity: int  # ppt
    temperature: int  # 0.01 °C
    tail: bytes = b''

    @property
    def ensemble_number(self) -> int:
        return self.ensemble_msb << 16 | self.ensemble


@dataclass(frozen=True, slots=True)
class Pd0Bottom:
    """Bottom track (0x0600), 81 bytes. ``velocity`` is the bottom relative to the instrument, as PD0 sends it."""

    pings: int
    delay_reacquire: int
    corr_min: int
    amp_min: int
    percent_good_min: int
    mode: int
    error_velocity_max: int
    reserved: bytes
    range_lsb: tuple[int, int, int, int]  # cm
    velocity: tuple[int, int, int, int]  # mm/s, bottom relative to the instrument
    correlation: tuple[int, int, int, int]
    amplitude: tuple[int, int, int, int]
    percent_good: tuple[int, int, int, int]
    ref_min: int
    ref_near: int
    ref_far: int
    ref_velocity: tuple[int, int, int, int]
    ref_correlation: tuple[int, int, int, int]
    ref_intensity: tuple[int, int, int, int]
    ref_percent_good: tuple[int, int, int, int]
    max_depth: int
    rssi: tuple[int, int, int, int]
    gain: int
    range_msb: tuple[int, int, int, int]

    @property
    def ranges(self) -> tuple[int, ...]:
        """Vertical range per beam, cm (0 = no detection)."""
        return tuple(m << 16 | lsb for m, lsb in zip(self.range_msb, self.range_lsb, strict=True))

    @property
    def vessel_velocity(self) -> tuple[int, int, int, int]:
        """The vessel's motion (mm/s): PD0's bottom velocity with the sign flipped (error velocity kept)."""
        x, y, z, e = self.velocity
        return (_flip(x), _flip(y), _flip(z), e)

    @property
    def ranges_m(self) -> tuple[float | None, ...]:
        return _ranges_m(self.ranges)

    @property
    def altitude_m(self) -> float | None:
        """Mean of the beams' vertical ranges that detected the bottom (not corrected for pitch and roll)."""
        return _altitude(self.ranges_m)


def _flip(v: int) -> int:
    return INVALID if v == INVALID else -v


@dataclass(frozen=True, slots=True)
class Pd0:
    """A PD0 ensemble: the data types decoded here, the others listed as (id, offset, length)."""

    fixed: Pd0Fixed | None
    variable: Pd0Variable | None
    bottom: Pd0Bottom | None
    others: tuple[tuple[int, int, int], ...] = ()
    kind: ClassVar[str] = 'PD0'

    @property
    def coordinates(self) -> str | None:
        return self.fixed.coordinates if self.fixed else None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'type': 'PD0'}
        if self.fixed:
            out['fixed_leader'] = {k: (v.hex() if isinstance(v, bytes) else v) for k, v in self.fixed.fields.items()}
        if self.variable:
            d = {f.name: getattr(self.variable, f.name) for f in fields(self.variable) if f.name != 'tail'}
            d['rtc'] = list(d['rtc'])
            out['variable_leader'] = d
        if self.bottom:
            b = {}
            for f in fields(self.bottom):
                v = getattr(self.bottom, f.name)
                b[f.name] = v.hex() if isinstance(v, bytes) else (list(v) if isinstance(v, tuple) else v)
            out['bottom_track'] = b
            out['si'] = {
                'coordinates': self.coordinates,
                'vessel_velocity_m_s': [None if v == INVALID else v / 1000.0 for v in self.bottom.vessel_velocity],
                'ranges_m': list(self.bottom.ranges_m),
                'altitude_m': self.bottom.altitude_m,
            }
        out['others'] = [{'id': i, 'offset': o, 'length': n} for i, o, n in self.others]
        return out


def parse_pd0(frame: bytes | bytearray | memoryview) -> Pd0:
    """One PD0 ensemble (checksum included); FrameError says what is wrong."""
    frame = bytes(frame)
    if len(frame) < 8 or frame[:2] != PD0_SYNC:
        raise FrameError('PD0 frame does not start with 7F 7F')
    nbytes = frame[2] | frame[3] << 8
    if len(frame) != nbytes + 2:
        raise FrameError(f'PD0 frame of {len(frame)} bytes ({nbytes + 2} expected)', 'truncated')
    _pd0_header_check(frame, 0, nbytes)
    if sum16(frame[:nbytes]) != (frame[nbytes] | frame[nbytes + 1] << 8):
        raise FrameError('PD0 checksum mismatch', 'checksum')
    return _unpack_pd0(frame, 0, nbytes)


def _pd0_header_check(buf: Any, start: int, nbytes: int) -> list[int]:
    if not 8 <= nbytes <= PD0_MAX:
        raise FrameError(f'PD0 byte count {nbytes} out of range')
    ntypes = buf[start + 5]
    if ntypes == 0 or 6 + 2 * ntypes > nbytes:
        raise FrameError(f'PD0 with {ntypes} data types in {nbytes} bytes')
    offsets = list(struct.unpack_from(f'<{ntypes}H', buf, start + 6))
    if offsets[0] != 6 + 2 * ntypes:
        raise FrameError(
            f'PD0 first data type at offset {offsets[0]}, right after the header ({6 + 2 * ntypes}) expected'
        )
    prev = 6 + 2 * ntypes - 1
    for off in offsets:
        if not prev < off <= nbytes - 2:
            raise FrameError(f'PD0 data type offset {off} out of order or outside the ensemble')
        prev = off
    return offsets


def _unpack_pd0(buf: bytes, start: int, nbytes: int, offsets: list[int] | None = None) -> Pd0:
    """``offsets``: the header's, already checked (``_pd0_header_check``)."""
    if offsets is None:
        offsets = _pd0_header_check(buf, start, nbytes)
    bounds = [*offsets, nbytes]
    fixed = variable = bottom = None
    others = []
    for i, off in enumerate(offsets):
        length = bounds[i + 1] - off
        a = start + off
        tid = buf[a] | buf[a + 1] << 8
        if tid == ID_FIXED and length >= _FIXED.size:
            fixed = _pd0_fixed(_FIXED.unpack_from(buf, a)[1:])
        elif tid == ID_VARIABLE and length >= _VARIABLE_HEAD.size:
            variable = _pd0_variable(
                _VARIABLE_HEAD.unpack_from(buf, a), bytes(buf[a + _VARIABLE_HEAD.size : a + length])
            )
        elif tid == ID_BOTTOM and length >= _BOTTOM.size:
            bottom = _pd0_bottom(_BOTTOM.unpack_from(buf, a))
        elif tid in (ID_FIXED, ID_VARIABLE, ID_BOTTOM):
            raise FrameError(f'PD0 data type 0x{tid:04X} too short ({length} bytes)')
        else:
            others.append((tid, off, length))
    return _pd0(fixed, variable, bottom, tuple(others))


# struct values -> the dataclasses' fields (the data type's ID, value 0, left out)
_VARIABLE_FIELDS = (1, slice(2, 9), 9, 10, 11, 12, 13, 14, 15, 16, 17)
_BOTTOM_FIELDS = (
    1, 2, 3, 4, 5, 6, 7, 8, slice(9, 13), slice(13, 17), slice(17, 21), slice(21, 25), slice(25, 29),
    29, 30, 31, slice(32, 36), slice(36, 40), slice(40, 44), slice(44, 48), 48, slice(49, 53), 53, slice(54, 58),
)  # fmt: skip
_pd0 = frozen_builder(Pd0)
_pd0_fixed = frozen_builder(Pd0Fixed)
_pd0_variable = frozen_row(Pd0Variable, {**_field_sources(Pd0Variable, _VARIABLE_FIELDS), 'tail': 'tail'}, 'v, tail')
_pd0_bottom = frozen_row(Pd0Bottom, _field_sources(Pd0Bottom, _BOTTOM_FIELDS))


def encode_pd0(
    fixed: Pd0Fixed | None = None,
    variable: Pd0Variable | None = None,
    bottom: Pd0Bottom | None = None,
    others: Sequence[bytes] = (),
) -> bytes:
    """A PD0 ensemble with the given data types, in that order (``others``: raw data types, ID included)."""
    sections: list[bytes] = []
    if fixed:
        sections.append(_FIXED.pack(ID_FIXED, *fixed.values))
    if variable:
        v = variable
        sections.append(
            _VARIABLE_HEAD.pack(
                ID_VARIABLE, v.ensemble, *v.rtc, v.ensemble_msb, v.bit, v.speed_of_sound, v.depth, v.heading,
                v.pitch, v.roll, v.salinity, v.temperature,
            ) + v.tail
        )  # fmt: skip
    if bottom:
        b = astuple(bottom)
        flat: list[Any] = []
        for x in b:
            flat.extend(x) if isinstance(x, tuple) else flat.append(x)
        sections.append(_BOTTOM.pack(ID_BOTTOM, *flat))
    sections.extend(bytes(s) for s in others)
    if not sections:
        raise FrameError('a PD0 ensemble needs at least one data type')
    head_len = 6 + 2 * len(sections)
    offsets = []
    pos = head_len
    for s in sections:
        offsets.append(pos)
        pos += len(s)
    nbytes = pos
    body = PD0_SYNC + struct.pack('<HBB', nbytes, 0, len(sections)) + struct.pack(f'<{len(sections)}H', *offsets)
    body += b''.join(sections)
    return body + sum16(body).to_bytes(2, 'little')


def bottom_from_velocity(
    vessel_velocity_m_s: Sequence[float | None], ranges_m: Sequence[float | None] = (None,) * 4
) -> Pd0Bottom:
    """A PD0 bottom-track record for a vessel moving at ``vessel_velocity_m_s`` (sign flipped as PD0 sends it)."""
    vel = list(vessel_velocity_m_s) + [0.0] * (4 - len(vessel_velocity_m_s))
    mm = [INVALID if v is None or not math.isfinite(v) else _i16(round(v * 1000.0)) for v in vel[:4]]
    bottom_mm = (_flip(mm[0]), _flip(mm[1]), _flip(mm[2]), mm[3])  # error velocity unflipped
    cm = _beams(_range_cm(r, 0xFFFFFF) for r in ranges_m)
    z4 = (0, 0, 0, 0)
    return Pd0Bottom(
        1, 0, 220, 30, 0, 5, 1000, b'\0\0\0\0', _beams(c & 0xFFFF for c in cm), bottom_mm, z4, z4, (100,) * 4,
        20, 80, 160, (INVALID,) * 4, z4, z4, z4, 0, z4, 0, _beams(c >> 16 for c in cm),
    )  # fmt: skip


# -- PD6 / PD13 ASCII -----------------------------------------------------------------------------------------
PD6_LINES: Mapping[str, tuple[str, ...]] = {
    'SA': ('pitch', 'roll', 'heading'),  # deg
    'TS': ('timestamp', 'salinity', 'temperature', 'depth', 'speed_of_sound', 'bit'),
    'RA': ('pressure', 'range1', 'range2', 'range3', 'range4'),  # PD13: kPa, m
    'WI': ('x', 'y', 'z', 'error', 'status'),  # mm/s instrument
    'BI': ('x', 'y', 'z', 'error', 'status'),
    'WS': ('transverse', 'longitudinal', 'normal', 'status'),  # mm/s ship
    'BS': ('transverse', 'longitudinal', 'normal', 'status'),
    'WE': ('east', 'north', 'up', 'status'),  # mm/s earth
    'BE': ('east', 'north', 'up', 'status'),
    'WD': ('east', 'north', 'up', 'range', 'time'),  # m, m, s
    'BD': ('east', 'north', 'up', 'range', 'time'),
}
_PD6_VELOCITY = ('WI', 'BI', 'WS', 'BS', 'WE', 'BE')
PD6_COORDINATES = {'BI': 'instrument', 'BS': 'ship', 'BE': 'earth', 'WI': 'instrument', 'WS': 'ship', 'WE': 'earth'}
MAX_PD6 = 128


def _pd6_kind(line: str) -> str:
    """The frame kind of a PD6/PD13 line by its two-letter id (`Pd6Line.kind`, decoder stats)."""
    return 'PD6:' + line


@dataclass(frozen=True, slots=True)
class Pd6Line:
    """One PD6/PD13 line (``:BI, +24, -6, -20, -4,A``): its two-letter id and the fields as sent."""

    line: str  # 'BI', 'SA', ...
    values: tuple[Any, ...]

    @property
    def kind(self) -> str:
        return _pd6_kind(self.line)

    @property
    def fields(self) -> dict[str, Any]:
        return dict(zip(PD6_LINES[self.line], self.values, strict=True))

    @property
    def valid(self) -> bool:
        """For velocity lines: status A and no −32768 component."""
        f = self.fields
        if 'status' not in f:
            return True
        return f['status'] == 'A' and all(v != INVALID for v in self.values[:-1])

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'type': self.kind, **self.fields}
        if self.line in _PD6_VELOCITY:
            out['si'] = {
                'coordinates': PD6_COORDINATES[self.line],
                'velocity_m_s': [None if v == INVALID else v / 1000.0 for v in self.values[:-1]],
                'valid': self.valid,
            }
        return out


def parse_pd6_line(line: bytes | bytearray) -> Pd6Line:
    """``:XX,f1,...\\r\\n`` (end of line optional); FrameError says what is wrong."""
    try:
        text = str(line, 'ascii')
    except UnicodeDecodeError:
        raise FrameError('non-ASCII byte in a PD6 line') from None
    return _parse_pd6_text(text)


def _parse_pd6_text(text: str) -> Pd6Line:
    """``parse_pd6_line`` of the line decoded as ASCII, with or without its end of line (stripped off first)."""
    text = text.strip('\r\n')
    args = text[1:].split(',')
    lid = args[0].strip()
    ints = _PD6_INTS.get(lid)
    if ints is not None and len(args) == ints + 2 and text[:1] == ':' and '_' not in text:
        # A velocity line: integers then the status. int() strips the whitespace str.strip() strips and takes what
        # _is_int takes but '_' (none here); what it refuses goes through the field by field check, which says why.
        status = args[-1].strip()
        if status in _STATUSES:
            try:
                return _pd6_line(lid, (*map(int, args[1:-1]), status))
            except ValueError:
                pass
    if not text.startswith(':') or len(text) < 3:
        raise FrameError('PD6 line does not start with :XX')
    del args[0]
    kinds = _PD6_KINDS.get(lid)
    if kinds is None:
        raise FrameError(f'unknown PD6/PD13 line :{lid}')
    if len(args) != len(kinds):
        raise FrameError(f':{lid} has {len(args)} fields, {len(kinds)} expected')
    values: list[Any] = []
    for (name, kind), a in zip(kinds, args, strict=True):
        a = a.strip()
        if kind is _INT:
            if not _is_int(a):
                raise FrameError(f':{lid} {name} {a!r} is not an integer')
            values.append(int(a))
        elif kind is _STATUS:
            if a not in _STATUSES:
                raise FrameError(f':{lid} status {a!r} (A or V expected)')
            values.append(a)
        elif kind is _TIMESTAMP:
            if len(a) != 14 or not a.isdigit():
                raise FrameError(f':{lid} timestamp {a!r} (YYMMDDHHmmsshh expected)')
            values.append(a)
        else:
            if not _is_number(a):
                raise FrameError(f':{lid} {name} {a!r} is not a number')
            values.append(float(a))
    return _pd6_line(lid, tuple(values))


_STATUSES = ('A', 'V')
#: velocity line id -> the number of integers before its status
_PD6_INTS = {lid: len(PD6_LINES[lid]) - 1 for lid in _PD6_VELOCITY}
_INT, _STATUS, _TIMESTAMP, _NUMBER = 'int', 'status', 'timestamp', 'number'
#: line id -> (field name, how it is written) per field: velocities and the BIT as integers, status A/V
_PD6_KINDS: Mapping[str, tuple[tuple[str, str], ...]] = {
    lid: tuple(
        (name, _STATUS if name == 'status' else _TIMESTAMP if name == 'timestamp'
         else _INT if lid in _PD6_VELOCITY or name == 'bit' else _NUMBER)
        for name in names
    )
    for lid, names in PD6_LINES.items()
}  # fmt: skip
_pd6_line = frozen_builder(Pd6Line)
_pd6_id = attrgetter('line')


def _is_int(a: str) -> bool:
    body = a[1:] if a[:1] in '+-' else a
    return body.isdigit()


def _is_number(a: str) -> bool:
    body = a[1:] if a[:1] in '+-' else a
    whole, _, frac = body.partition('.')
    return (whole.isdigit() or (whole == '' and frac != '')) and (frac == '' or frac.isdigit())


def encode_pd6_line(line: str, values: Sequence[Any]) -> bytes:
    """A PD6/PD13 line as the DVL writes it (velocities as signed integers, status A/V)."""
    names = PD6_LINES.get(line)
    if names is None:
        raise FrameError(f'unknown PD6/PD13 line :{line}')
    if len(values) != len(names):
        raise FrameError(f':{line} takes {len(names)} values, got {len(values)}')
    parts = []
    for name, v in zip(names, values, strict=True):
        if name in ('status', 'timestamp'):
            parts.append(str(v))
        elif line in _PD6_VELOCITY or name == 'bit':
            parts.append(f'{int(v):+d}' if name != 'bit' else f'{int(v):03d}')
        else:
            parts.append(f'{float(v):+.2f}')
    return (f':{line},' + ','.join(parts) + '\r\n').encode('ascii')


# -- stream ---------------------------------------------------------------------------------------------------
class PathfinderDecoder(StreamDecoder):
    """PD0, PD4/PD5 and PD6/PD13 mixed on one stream (serial port) or one datagram at a time (UDP)."""

    max_frame = PD0_MAX + 2
    syncs = (PD0_SYNC, bytes([PD45_SYNC]), bytes([PD6_SYNC]))
    line_rules = LineRules(
        MAX_PD6,
        (PD0_SYNC, bytes([PD45_SYNC])),  # no PD6 line contains a binary ensemble's sync
        'PD6 line broken by a binary ensemble',
        'PD6 line without end of line',
        'frame cut short',
    )

    def _run_at(self, buf: bytearray, start: int) -> Run:
        b0 = buf[start]
        if b0 == PD6_SYNC:
            return self._line_run(buf, start)
        if b0 == PD45_SYNC:
            head = bytes(buf[start : start + 4])
            got = PD45_HEADERS.get(head)
            if got is None:
                return NO_RUN
            sid, nbytes = got
            length = nbytes + 2
            count = sum16_run(buf, start, length, head)
            if not count:
                return NO_RUN
            ends = range(start + length, start + count * length + 1, length)
            return _pd45_run(buf, start, count, sid, length), ends, f'PD{4 + sid}'
        return self._pd0_run(buf, start)

    def _run_kinds(self, frames: Sequence[Any]) -> Iterable[tuple[str, int]]:
        # Only a run of PD6 lines has frames of several kinds (the binary runs say their one kind): counted by
        # their line id, a slot read in C (Pd6Line.kind is a property that builds its string per frame).
        return ((_pd6_kind(lid), count) for lid, count in Counter(map(_pd6_id, frames)).items())

    def _pd0_run(self, buf: bytearray, start: int) -> Run:
        """Ensembles with the same header as the one at ``start`` (so the same header checks) and good sums."""
        if len(buf) - start < 6:
            return NO_RUN
        nbytes = buf[start + 2] | buf[start + 3] << 8
        ntypes = buf[start + 5]
        head_len = 6 + 2 * ntypes
        if not 8 <= nbytes <= PD0_MAX or ntypes == 0 or head_len > nbytes or len(buf) - start < head_len:
            return NO_RUN
        try:
            offsets = _pd0_header_check(buf, start, nbytes)
        except FrameError:
            return NO_RUN
        length = nbytes + 2
        count = sum16_run(buf, start, length, bytes(buf[start : start + head_len]))
        frames = []
        s = start
        for _ in range(count):
            try:
                frames.append(_unpack_pd0(bytes(buf[s : s + length]), 0, nbytes, offsets))
            except FrameError:
                break  # _decode_at rejects it
            s += length
        return frames, range(start + length, s + 1, length), Pd0.kind

    def _decode_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        b0 = buf[start]
        n = len(buf) - start
        if b0 == PD45_SYNC:
            if n < 4:
                return self._trunc(buf, start) if final else NEED
            sid = buf[start + 1]
            nbytes = buf[start + 2] | buf[start + 3] << 8
            want = {PD4_ID: PD4_NBYTES, PD5_ID: PD5_NBYTES}.get(sid)
            if want is None or nbytes != want:
                return self._reject('malformed', 'not a PD4/PD5 header', buf, start, start + 4), start + 4
            end = start + nbytes + 2
            if len(buf) < end:
                return self._trunc(buf, start) if final else NEED
            if sum16(memoryview(buf)[start : start + nbytes]) != (buf[end - 2] | buf[end - 1] << 8):
                return self._reject('checksum', f'PD{4 + sid} checksum mismatch', buf, start, end), end
            return unpack_pd45(buf, start, sid), end
        if b0 == PD6_SYNC:
            return self._line_at(buf, start, final)
        # PD0
        if n < 6:
            return self._trunc(buf, start) if final else NEED
        nbytes = buf[start + 2] | buf[start + 3] << 8
        ntypes = buf[start + 5]
        if not 8 <= nbytes <= PD0_MAX or ntypes == 0 or 6 + 2 * ntypes > nbytes:
            return self._reject('malformed', 'not a PD0 header', buf, start, start + 6), start + 6
        # Check the offset table before waiting for up to 4 KiB that a false 7F 7F announces.
        if n < 6 + 2 * ntypes:
            return self._trunc(buf, start) if final else NEED
        try:
            offsets = _pd0_header_check(buf, start, nbytes)
        except FrameError as exc:
            return self._reject('malformed', str(exc), buf, start, start + 6), start + 6
        end = start + nbytes + 2
        if len(buf) < end:
            return self._trunc(buf, start) if final else NEED
        if sum16(memoryview(buf)[start : start + nbytes]) != (buf[end - 2] | buf[end - 1] << 8):
            return self._reject('checksum', 'PD0 checksum mismatch', buf, start, end), end
        try:
            return _unpack_pd0(bytes(buf[start:end]), 0, nbytes, offsets), end
        except FrameError as exc:
            return self._reject('malformed', str(exc), buf, start, end), end

    def _trunc(self, buf: bytearray, start: int) -> tuple[Any, int]:
        return self._reject('truncated', 'frame cut short', buf, start, len(buf)), len(buf)

    _parse_line = staticmethod(parse_pd6_line)
    _parse_text = staticmethod(_parse_pd6_text)
