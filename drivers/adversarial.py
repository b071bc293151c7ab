"""Worst-case inputs for the stream decoders: what an attacker (or a babbling line) would send to make them slow.

Random bytes rarely hit the expensive paths; these patterns do: every byte a sync byte, a header repeated so
that every position claims the longest frame, a valid frame's prefix repeated (a candidate that never completes),
lines of sync bytes ending just within or beyond the longest line, a few good frames then a bad one (a run checked
from every good frame must not check all the buffer each time). Used by the tests (work counted), the fuzz soak
(tests/test_drivers_fuzz.py) and benchmarks/bench_drivers.py (time per byte, small vs large input).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping

from drivers import depth, pathfinder, rs485, vn100
from drivers.framing import StreamDecoder

#: the decoders by name, built as a live link builds them
DECODERS: Mapping[str, Callable[[], StreamDecoder]] = {
    'vn100': vn100.Vn100Decoder,
    'pathfinder': pathfinder.PathfinderDecoder,
    'depth': lambda: depth.DepthDecoder(require_checksum=True),
    'rs485': rs485.Rs485Decoder,
}


def _largest_vn_binary() -> bytes:
    """A VN-100 binary frame with every field of every group: the longest length a header can claim."""
    values = {}
    for name, (_, _, fmt) in vn100._FIELD_BY_NAME.items():
        n = len(struct.unpack('<' + fmt, bytes(struct.calcsize('<' + fmt))))
        values[name] = (0,) * n if n > 1 else 0
    return vn100.encode_binary(values)


def patterns() -> dict[str, dict[str, bytes]]:
    """Per decoder: label -> a unit repeated to make the input (see :func:`repeat`)."""
    vnb = _largest_vn_binary()
    vnb_header = vnb[: 2 + 2 * vnb[1].bit_count()]
    pd0 = pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((0.3, 0.1, 0.0), (3, 3, 3, 3)))
    pd4 = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, -0.2, 0.03, 0.0), (1.2, 1.3, 1.25, None)))
    pd0_max_claim = pathfinder.PD0_SYNC + struct.pack('<HBBH', pathfinder.PD0_MAX, 0, 1, 8)
    isdpt = depth.encode_isdpt(1.234)
    vnq = vn100.encode_binary({'common.time_startup': 1, 'common.quaternion': (0.0, 0.0, 0.0, 1.0)})
    pwm = rs485.encode_pwm((1500,) * 8, rs485.Rs485Ids.from_types())
    return {
        'vn100': {
            'all-dollar': b'$',
            'all-fa': b'\xfa',
            'max-claim-headers': vnb_header,
            'partial-binary': vnb[:-1],
            'partial-sentence': b'$VNYMR,',
            'dollars-line-511': b'$' * (vn100.MAX_ASCII - 1) + b'\n',
            'dollars-line-512': b'$' * vn100.MAX_ASCII + b'\n',
            'sentence-then-fa': vn100.encode_vnqmr((0, 0, 0, 1), (1, 0, 0), (0, 0, -9.8), (0, 0, 0))[:-2] + b'\xfa',
            'goods-bad-binary': vnq * 3 + _flipped(vnq, 10),
        },
        'pathfinder': {
            'all-colon': b':',
            'all-7d': b'\x7d',
            'all-7f': b'\x7f',
            'max-claim-pd0': pd0_max_claim,
            'pd5-headers': bytes([pathfinder.PD45_SYNC, pathfinder.PD5_ID, pathfinder.PD5_NBYTES, 0]),
            'partial-pd0': pd0[:-1],
            'partial-pd4': pd4[:-1],
            'partial-pd6': b':BI,+1,+2,+3,+4,A\r',
            'colons-line-127': b':' * (pathfinder.MAX_PD6 - 1) + b'\n',
            'colons-line-128': b':' * pathfinder.MAX_PD6 + b'\n',
            'colon-7d': b':\x7d',
            'goods-bad-pd4': pd4 * 3 + _flipped(pd4, 10),
        },
        'depth': {
            'all-dollar': b'$',
            'partial-sentence': isdpt[:7],
            'dollars-line-127': b'$' * (depth.MAX_SENTENCE - 1) + b'\n',
            'dollars-line-128': b'$' * depth.MAX_SENTENCE + b'\n',
            'partial-checksummed': isdpt[:-3],
        },
        'rs485': {
            'all-colon': bytes([rs485.START]),
            'max-claim-headers': bytes([rs485.START, 1, 2, 255]),
            'partial-pwm': pwm[:-1],
            'colon-end': bytes([rs485.START, rs485.END]),
        },
    }


def _flipped(frame: bytes, i: int) -> bytes:
    """``frame`` with one bit of byte ``i`` flipped (its checksum fails)."""
    return frame[:i] + bytes([frame[i] ^ 1]) + frame[i + 1 :]


def repeat(unit: bytes, size: int) -> bytes:
    """``unit`` repeated to exactly ``size`` bytes."""
    return (unit * (size // len(unit) + 1))[:size]
