"""ISD4000 depth sentences: exact values, checksum handling, the Float32 message."""

from __future__ import annotations

import functools

import pytest

from drivers import depth
from drivers.bus_messages import depth_message
from drivers.framing import FrameError, Rejected, decode_all
from proc_control.messages import default_types


def ref_xor(body: bytes) -> int:
    return functools.reduce(lambda a, b: a ^ b, body, 0)


def sentence(body: str, checksum: bool = True) -> bytes:
    raw = body.encode()
    return b'$' + raw + (f'*{ref_xor(raw):02X}'.encode() if checksum else b'') + b'\r\n'


def one(data: bytes, **kw):
    items = decode_all(depth.DepthDecoder(**kw), data)
    assert len(items) == 1, items
    return items[0]


def test_sonia_sentence_exact():
    f = one(sentence('ISDPT,0001.234,M,1.1343,B,18.75', checksum=False))
    assert (f.depth, f.pressure, f.temperature, f.checksum) == (1.234, 1.1343, 18.75, 'none')
    msg = depth_message(default_types(), f)
    assert msg.__msgtype__.endswith('Float32') and msg.data == pytest.approx(1.234)


def test_checksum_and_unit_suffix():
    f = one(sentence('ISDPT,2.500,M,1.2645,B,20.00,C'))
    assert f.checksum == 'xor' and f.depth == 2.5
    assert isinstance(one(sentence('ISDPT,2.500,M,1.2645,B,20.00', checksum=False), require_checksum=True), Rejected)


def test_encoder_round_trip_and_pressure_default():
    data = depth.encode_isdpt(3.0)
    f = one(data)
    assert f.depth == 3.0 and f.pressure == pytest.approx(1.01325 + 1000 * 9.80665 * 3.0 / 1e5, abs=1e-4)
    body = data[1 : data.index(b'*')]
    assert data[data.index(b'*') + 1 : -2] == f'{ref_xor(body):02X}'.encode()
    with pytest.raises(FrameError):
        depth.encode_isdpt(float('nan'))


def test_every_single_bit_flip_is_rejected():
    good = sentence('ISDPT,0001.234,M,1.1343,B,18.75')
    for i in range(len(good) - 2):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            # On a stream that has shown checksums (the default decoder learns it from the first sentence).
            dec = depth.DepthDecoder()
            assert dec.feed(good)[0].checksum == 'xor'
            items = decode_all(dec, bytes(bad))
            assert all(isinstance(x, Rejected) for x in items), (i, bit, bytes(bad))
            assert all(isinstance(x, Rejected) for x in decode_all(depth.DepthDecoder(True), bytes(bad)))


def test_the_one_flip_an_unchecked_stream_cannot_see():
    # '*' -> LF turns a checked sentence into an unchecked one: only refusing unchecked sentences catches it.
    bad = sentence('ISDPT,0001.234,M,1.1343,B,18.75').replace(b'*', b'\n')
    assert not isinstance(decode_all(depth.DepthDecoder(False), bad)[0], Rejected)
    assert isinstance(decode_all(depth.DepthDecoder(True), bad)[0], Rejected)


def test_malformed_and_garbage_then_valid():
    for body in ('ISDPT,1.0,M,1.1,X,20', 'ISDPT,1.0,M,1.1,B', 'ISDXX,1.0,M,1.1,B,20', 'ISDPT,abc,M,1.1,B,20'):
        item = one(sentence(body))
        assert isinstance(item, Rejected) and item.kind == 'malformed', body
    items = decode_all(depth.DepthDecoder(), b'\x00$IS\r\n$$' + sentence('ISDPT,4.000,M,1.4,B,19.0'))
    assert [x.depth for x in items if not isinstance(x, Rejected)] == [4.0]
