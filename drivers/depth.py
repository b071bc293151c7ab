"""ISD4000 depth sensor as SONIA reads it: ``$ISDPT,<depth>,M,<pressure>,B,<temperature>`` (sonia-interface.md).

Depth in metres (positive down), pressure in bar, temperature in °C. The sentence may end with ``,C`` (the
temperature unit) and an NMEA ``*XX`` checksum (XOR of the bytes between ``$`` and ``*``); when a checksum is
present it is checked. A stream decoder refuses sentences without a checksum once it has seen one with it (a
single flipped bit can turn ``*`` into an end of line), or always with ``require_checksum=True``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from drivers.framing import (
    FrameError,
    LineRules,
    Need,
    Run,
    StreamDecoder,
    all_finite,
    frozen_builder,
    hex_checksum,
    xor8,
)

SYNC = b'$'
TALKER = 'ISDPT'
MAX_SENTENCE = 128
BAR = 1e5  # Pa


@dataclass(frozen=True, slots=True)
class IsdDepth:
    """One ``$ISDPT`` sentence, values as sent."""

    depth: float  # m, positive down
    pressure: float  # bar
    temperature: float  # °C
    checksum: str  # 'xor' or 'none' (sentence without *XX)
    kind: str = 'ISDPT'

    def to_dict(self) -> dict[str, Any]:
        return {
            'type': self.kind,
            'checksum': self.checksum,
            'depth': self.depth,
            'pressure': self.pressure,
            'temperature': self.temperature,
            'si': {'depth_m': self.depth, 'pressure_pa': self.pressure * BAR, 'temperature_c': self.temperature},
        }


def parse_isdpt(line: bytes | bytearray, require_checksum: bool = False) -> IsdDepth:
    """One sentence (end of line optional); FrameError says what is wrong."""
    # The sentence as the sensor sends it ('$ISDPT,...*XX\r\n', its only '*' there, checksum good, no '_'), checked
    # and converted on the bytes in one go; anything else (or any doubt) goes through the field by field parse
    # below, which says why. float() of bytes takes a subset of what float() of their str takes (no non-ASCII byte,
    # nor \x1c-\x1f as spaces), with the same values; the other fields are compared whole: same result.
    star = len(line) - 5
    if line.find(b'*') == star and line.startswith(_HEAD) and line.endswith(b'\r\n'):
        text = bytes(line)  # bytes: their comparisons and searches are cheaper than a bytearray's
        want = _HEX_PAIRS.get(text[star + 1 : star + 3])
        body = text[1:star]
        if want is not None and xor8(body) == want and body.find(b'_') < 0:
            parts = body.split(b',')
            if len(parts) == 7 and parts[6] == b'C':
                del parts[6]
            if len(parts) == 6 and parts[2] == b'M' and parts[4] == b'B':
                try:
                    depth, pressure, temperature = float(parts[1]), float(parts[3]), float(parts[5])
                except ValueError:
                    pass
                else:
                    if math.isfinite(depth + pressure + temperature):  # a finite sum: all three finite
                        return _isd_depth(depth, pressure, temperature, 'xor')
    return _parse_isdpt_fields(line, require_checksum)


_HEAD = b'$' + TALKER.encode('ascii') + b','
#: the checksums hex_checksum takes (2 uppercase hex digits) -> their value
_HEX_PAIRS = {f'{i:02X}'.encode('ascii'): i for i in range(256)}


def _parse_isdpt_fields(line: bytes | bytearray, require_checksum: bool) -> IsdDepth:
    """``parse_isdpt`` field by field: every check in turn, and the error of the first that fails."""
    text = bytes(line).rstrip(b'\r\n')
    if not text.startswith(SYNC):
        raise FrameError('depth sentence does not start with $')
    star = text.find(b'*')
    how = 'none'
    body = text[1:]
    if star >= 0:
        body, cs = text[1:star], text[star + 1 :]
        if len(cs) != 2:
            raise FrameError(f'checksum of {len(cs)} characters (2 expected)')
        want = hex_checksum(cs)
        if xor8(body) != want:
            raise FrameError(f'XOR checksum mismatch: sent {want:02X}, computed {xor8(body):02X}', 'checksum')
        how = 'xor'
    elif require_checksum:
        raise FrameError('depth sentence without checksum refused', 'checksum')
    try:
        parts = body.decode('ascii').split(',')
    except UnicodeDecodeError:
        raise FrameError('non-ASCII byte in depth sentence') from None
    if parts[0] != TALKER:
        raise FrameError(f'not an ${TALKER} sentence: {parts[0]!r}')
    if len(parts) == 7 and parts[6] == 'C':
        parts = parts[:6]
    if len(parts) != 6 or parts[2] != 'M' or parts[4] != 'B':
        raise FrameError(f'${TALKER} layout is <depth>,M,<pressure>,B,<temperature>: got {len(parts) - 1} fields')
    try:
        depth, pressure, temperature = float(parts[1]), float(parts[3]), float(parts[5])
    except ValueError:
        raise FrameError(f'${TALKER}: non-numeric field') from None
    if not all_finite((depth, pressure, temperature)) or b'_' in body:  # float() takes '1_0'
        raise FrameError(f'${TALKER}: non-finite or malformed number')
    return _isd_depth(depth, pressure, temperature, how)


_isd_depth = frozen_builder(IsdDepth)


def encode_isdpt(
    depth: float, pressure: float | None = None, temperature: float = 20.0, checksum: bool = True
) -> bytes:
    """A sentence for ``depth`` (m); ``pressure`` (bar) defaults to 1.01325 + ρ g depth with ρ = 1000 kg/m³."""
    if pressure is None:
        pressure = 1.01325 + 1000.0 * 9.80665 * depth / BAR
    if not all(math.isfinite(v) for v in (depth, pressure, temperature)):
        raise FrameError('depth sentence with a non-finite value')
    body = f'{TALKER},{depth:.3f},M,{pressure:.4f},B,{temperature:.2f}'.encode('ascii')
    tail = b'*' + f'{xor8(body):02X}'.encode('ascii') if checksum else b''
    return b'$' + body + tail + b'\r\n'


class DepthDecoder(StreamDecoder):
    """``$ISDPT`` sentences on a byte stream."""

    max_frame = MAX_SENTENCE
    syncs = (SYNC,)
    line_rules = LineRules(
        MAX_SENTENCE, (), '', 'depth sentence without end of line', 'depth sentence cut short'
    )  # nothing binary on this line: no sentence is broken by a sync of another kind

    def __init__(self, require_checksum: bool | None = None) -> None:
        """``require_checksum``: True / False, or None (default) = required once a checksummed sentence was seen."""
        super().__init__()
        self.require_checksum = require_checksum
        self._seen_checksum = False

    def _decode_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        return self._line_at(buf, start, final)

    def _run_at(self, buf: bytearray, start: int) -> Run:
        return self._line_run(buf, start)

    def _parse_line(self, line: bytearray) -> IsdDepth:
        require = self._seen_checksum if self.require_checksum is None else self.require_checksum
        item = parse_isdpt(line, require)
        self._seen_checksum = self._seen_checksum or item.checksum == 'xor'
        return item
