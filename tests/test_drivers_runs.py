"""The stream decoders' fast paths give what the frame-by-frame path gives: runs of back-to-back frames decoded in
one go (StreamDecoder._run_at), the sync at the drain position taken without a search, the frame dataclasses built
by framing.frozen_builder; and the CLI's JSON lines are print_json's text."""

from __future__ import annotations

import dataclasses
import functools
import io
import json
import math
import random
from contextlib import redirect_stdout

import numpy as np
import pytest

from drivers import adversarial, cmd_decode, depth, framing, pathfinder, rs485, vn100
from drivers.framing import (
    FrameError,
    Rejected,
    StreamDecoder,
    decode_all,
    frozen_builder,
    frozen_row,
    frozen_rows,
    pick_source,
    sum16_run,
    xor8,
)
from proc_control.cli_support import print_json
from proc_control.output import jsonable


def frame_by_frame(cls: type[StreamDecoder]) -> type[StreamDecoder]:
    """``cls`` without its fast paths: no runs, and every sync found by the search (an overridden _find_sync)."""

    class Plain(cls):  # type: ignore[valid-type, misc]
        def _run_at(self, buf, start):
            return StreamDecoder._run_at(self, buf, start)

        def _find_sync(self, buf, pos):
            return super()._find_sync(buf, pos)

    assert not Plain._lead and cls._lead
    return Plain


def pools() -> dict[str, tuple[type[StreamDecoder], list[bytes]]]:
    q = (0.1, -0.2, 0.3, 0.927362)
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (1, 2, 3, 4), (5, 6, 7, 8))
    ids = rs485.Rs485Ids.from_types()
    return {
        'vn100': (
            vn100.Vn100Decoder,
            [
                *(vn100.encode_binary({'common.time_startup': i, 'common.quaternion': q}) for i in range(0, 600, 37)),
                vn100.encode_binary({'attitude.ypr': (1, 2, 3), 'imu.temp': 21.0, 'time.time_startup': 0xFAFA}),
                # two layouts of one length: only the header tells them apart (the CRC covers it, and passes)
                vn100.encode_binary({'common.ypr': (1.0, 2.0, 3.0)}),
                vn100.encode_binary({'common.angular_rate': (1.0, 2.0, 3.0)}),
                *(vn100.encode_vnqmr(q, (1, 0, 0), (0, 0, -9.81), (0.01 * i, 0, 0)) for i in range(5)),
                vn100.encode_ascii('VNYMR', range(12), checksum='crc'),
                vn100.encode_error(3),
            ],
        ),
        'pathfinder': (
            pathfinder.PathfinderDecoder,
            [
                *(pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * i, 0.125, -0.01))) for i in range(9)),
                pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.5, 0.0, -0.1), (2, 2, 2, 2), pd5=ext)),
                pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((0.3, 0.1, 0.0), (3, 3, 3, 3))),
                *(pathfinder.encode_pd6_line('BI', [i, -6, -20, -4, 'A']) for i in range(3)),
                pathfinder.encode_pd6_line('SA', [1.5, -2.25, 359.0]),
            ],
        ),
        'depth': (depth.DepthDecoder, [depth.encode_isdpt(0.01 * i) for i in range(5)] + [b'$ISDPT,1,M,1,B,20\r\n']),
        'rs485': (rs485.Rs485Decoder, [rs485.encode_pwm([1500 + i] * 8, ids) for i in range(4)]),
    }


def damaged(rng: random.Random, frame: bytes, syncs: tuple[bytes, ...]) -> bytes:
    data = bytearray(frame)
    i = rng.randrange(len(data))
    op = rng.randrange(4)
    if op == 0:
        data[i] ^= 1 << rng.randrange(8)
    elif op == 1:
        del data[i:]
    elif op == 2:
        data[i:i] = rng.choice(syncs)
    else:
        data[i:i] = rng.randbytes(rng.randrange(1, 9))
    return bytes(data)


def decode(make, data: bytes, step: int, scanned: bool = False) -> tuple[list[str], dict, list]:
    """Frames (repr), counters and spans of ``data`` fed ``step`` bytes at a time; the work counter ``scanned`` only
    when asked (the fast paths search less)."""
    dec = make()
    dec.spans = []
    out = []
    for i in range(0, len(data), step):
        out += dec.feed(data[i : i + step])
    out += dec.flush()
    stats = dec.stats.to_dict()
    if not scanned:
        del stats['scanned']
    return [repr(x) for x in out], stats, dec.spans


@pytest.mark.parametrize('name', ['vn100', 'pathfinder', 'depth', 'rs485'])
def test_runs_give_the_frame_by_frame_decoding(name):
    cls, pool = pools()[name]
    plain = frame_by_frame(cls)
    rng = random.Random(17)
    for case in range(60):
        # Long stretches of one frame kind (runs of >= 8 frames take the vectorised check), mixed stretches, damage.
        parts: list[bytes] = []
        for _ in range(rng.randrange(1, 6)):
            frame = rng.choice(pool)
            for _ in range(rng.randrange(1, 120)):
                parts.append(frame if rng.random() < 0.7 else rng.choice(pool))
            if rng.random() < 0.6:
                parts.append(damaged(rng, rng.choice(pool), cls.syncs))
        data = b''.join(parts)
        step = (1, 5, 64, 999, 4096, 65536)[case % 6]
        got, want = decode(cls, data, step), decode(plain, data, step)
        assert got == want, (name, case, step)
        assert got[1]['frames'] > 0


def test_frozen_builder_builds_the_same_frozen_objects():
    build = frozen_builder(pathfinder.Pd45)
    args = (64, (1, 2, 3, 4), (5, 6, 7, 8), 9, (10, 11, 12, 13), 14, 15, 16, (17, 18, 19, 20), 21, 22, 23)
    a, b = build(*args), pathfinder.Pd45(*args)
    assert a == b and hash(a) == hash(b) and repr(a) == repr(b) and a.pd5 is None  # the default kept
    assert type(a) is pathfinder.Pd45 and dataclasses.astuple(a) == dataclasses.astuple(b)
    assert dataclasses.replace(a, bit=2) == dataclasses.replace(b, bit=2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.bit = 1  # type: ignore[misc]
    assert frozen_builder(vn100.VnBinary)(1, (2,), {'x': 1}).kind == 'binary'

    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        x: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        x: int

        def __post_init__(self) -> None:
            assert self.x > 0

    for cls in (NoSlots, Checked):
        with pytest.raises(TypeError, match='slotted dataclass without __post_init__'):
            frozen_builder(cls)


@dataclasses.dataclass(frozen=True, slots=True)
class _Inner:
    a: int
    b: tuple[int, ...] = (0,)


@dataclasses.dataclass(frozen=True, slots=True)
class _Outer:
    x: int
    inner: _Inner | None = None
    tag: str = 'outer'


def test_frozen_rows_and_row_build_what_the_classes_build():
    rows = frozen_rows(
        _Outer,
        {'x': pick_source(0), 'inner': (_Inner, {'a': 'v[1] + _off', 'b': pick_source(slice(2, 4))})},
        {'_off': 10},
    )
    got = rows([(1, 2, 3, 4), (5, 6, 7, 8)])
    assert got == [_Outer(1, _Inner(12, (3, 4))), _Outer(5, _Inner(16, (7, 8)))]
    assert [repr(x) for x in got] == [repr(_Outer(1, _Inner(12, (3, 4)))), repr(_Outer(5, _Inner(16, (7, 8))))]
    assert (
        type(got[0]) is _Outer and type(got[0].inner) is _Inner and hash(got[0]) == hash(_Outer(1, _Inner(12, (3, 4))))
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        got[0].x = 2  # type: ignore[misc]
    assert frozen_rows(_Outer, {'x': 'v'})([7]) == [_Outer(7)]  # defaults: None and 'outer'
    assert frozen_rows(_Outer, {'x': 'a * 10 + b'}, target='a, b')([(1, 2), (3, 4)]) == [_Outer(12), _Outer(34)]
    one = frozen_row(_Inner, {'a': 'a', 'b': 'b'}, 'a, b')
    assert one(3, (4, 5)) == _Inner(3, (4, 5)) and type(one(3, ())) is _Inner
    with pytest.raises(TypeError, match='has no field'):
        frozen_rows(_Inner, {'a': 'v', 'c': 'v'})
    with pytest.raises(TypeError, match='no value for a'):
        frozen_rows(_Inner, {'b': 'v'})

    @dataclasses.dataclass(frozen=True, slots=True)
    class Derived(_Inner):
        c: int = 0

    with pytest.raises(TypeError, match='without base classes'):
        frozen_rows(Derived, {'a': 'v'})


def test_public_protocol_api_is_what_the_decoders_use():
    fields = {'common.time_startup': 7, 'common.quaternion': (0.0, 0.0, 0.0, 1.0), 'imu.temp': 20.5}
    raw = vn100.encode_binary(fields)
    layout = vn100.binary_layout(raw[1], [raw[2] | raw[3] << 8, raw[4] | raw[5] << 8])
    assert layout.length == len(raw) and layout.whole.size == len(raw)
    frame = vn100.Vn100Decoder().feed(raw)[0]
    assert layout.frame(raw, 0) == frame and dict(frame.fields) == fields
    assert layout.frames(bytearray(raw * 3), 0, 3) == [frame] * 3
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (1, 2, 3, 4), (5, 6, 7, 8))
    for pd5 in (None, ext):
        raw = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, 0.2, 0.3), pd5=pd5))
        sid, nbytes = pathfinder.PD45_HEADERS[raw[:4]]
        assert nbytes == len(raw) - 2 and pathfinder.unpack_pd45(raw, 0, sid) == pathfinder.parse_pd45(raw)
    assert pathfinder.PD4_STRUCT.size + pathfinder.PD5_EXTRA_STRUCT.size == pathfinder.PD5_NBYTES


def test_sum16_run_numpy_and_loop_agree():
    frames = [pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * i, 0, 0))) for i in range(40)]
    length, head = len(frames[0]), frames[0][:4]
    for bad in (None, 0, 3, 7, 8, 25, 39):
        data = bytearray(b''.join(frames))
        if bad is not None:
            data[bad * length + 10] ^= 0x40  # that ensemble's checksum fails
        for first in (0, 30, 35):  # 40, 10 and 5 frames to check: numpy, numpy, the loop
            want = 40 - first if bad is None or bad < first else bad - first
            assert sum16_run(data, first * length, length, head) == want, (bad, first)
            assert sum16_run(data + b'\x7d\x00', first * length, length, head) == want  # a cut frame is no frame
        data += b'\x00'  # the buffer is still resizable: no export of it left behind
    other = bytearray(frames[0] + frames[1][:3] + b'\x01' + frames[1][4:])  # the 2nd header differs
    assert sum16_run(other, 0, length, head) == 1


def test_sum16_run_over_windows_that_double():
    # 1000 ensembles: the first two one by one, then numpy windows of 174, 348 and 696 frames (clipped at the end of
    # the buffer); a failure at each window's edges.
    frames = [pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * (i % 300), 0, 0))) for i in range(1000)]
    length, head = len(frames[0]), frames[0][:4]
    window = framing._FIRST_WINDOW // length
    edges = [0, 1, 2, 3, 2 + window - 1, 2 + window, 2 + 3 * window - 1, 2 + 3 * window, 999]
    assert 2 + 3 * window < 1000 < 2 + 7 * window
    for bad in (None, *edges):
        data = bytearray(b''.join(frames))
        if bad is not None:
            data[bad * length + 4] ^= 0x01  # that ensemble's checksum fails
        for first in (0, 1, 2 + window):
            want = 1000 - first if bad is None or bad < first else bad - first
            assert sum16_run(data, first * length, length, head) == want, (bad, first)
        data += b'\x00'  # the buffer is still resizable: no export of it left behind


def test_xor8_is_the_xor_of_the_bytes():
    rng = random.Random(3)
    for n in (*range(0, 300), 511, 512, 513, 4096):
        data = rng.randbytes(n)
        assert xor8(data) == functools.reduce(lambda a, b: a ^ b, data, 0), n


def test_cli_lines_are_print_json_text():
    dumps = cmd_decode.line_encoder()
    cases = [
        item.to_dict()
        for cls, pool in pools().values()
        for item in cls().feed(b''.join(pool) + b'\x00junk\xfa\x7f\x7f')
    ]
    cases += [
        Rejected('malformed', "unknown VN-100 sentence type 'VN\u00e9\u2603'", 3, b'x').to_dict(),
        {'a': math.nan, 'b': [1.5, math.inf, -math.inf], 'c': (1, (2, 3)), 'd': b'\x01\xff', 'e': None, 'f': True},
        {'x': 0.1, 'y': -0.0, 'z': 1e300, 'w': 2**70, 'v': 'tab\there "quoted" \\'},
    ]
    assert len(cases) > 30
    for d in cases:
        out = io.StringIO()
        with redirect_stdout(out):
            print_json(jsonable(d))  # what the CLI printed per line
        assert dumps(d) + '\n' == out.getvalue(), d
        json.loads(dumps(d))


def test_pd6_velocity_fast_path_gives_the_field_by_field_parse(monkeypatch):
    """parse_pd6_line's velocity lines through map(int) give what the field by field check gives, error included."""
    rng = random.Random(5)
    pieces = ['+24', '-6', '0', '007', ' 12 ', '\x1c3', '1_0', '+-1', '', ' ', '1.5', '\u00e9', 'A', 'V', ' A', 'a']
    lines = [pathfinder.encode_pd6_line(lid, [i, -6, -20, -4, 'A'][5 - len(pathfinder.PD6_LINES[lid]) :])
             for lid in ('BI', 'WI', 'BS', 'WS', 'BE', 'WE') for i in (0, 1, -32768)]  # fmt: skip
    for _ in range(3000):
        parts = rng.choice(lines).decode('utf-8').rstrip('\r\n').split(',')
        for _ in range(rng.randrange(3)):
            parts[rng.randrange(len(parts))] = rng.choice(pieces)
        if rng.random() < 0.1:
            parts.insert(rng.randrange(len(parts) + 1), rng.choice(pieces))
        lines.append((','.join(parts) + rng.choice(['\r\n', '\n', ''])).encode('utf-8'))

    def outcomes() -> list[object]:
        out: list[object] = []
        for line in lines:
            try:
                out.append(repr(pathfinder.parse_pd6_line(bytearray(line))))
            except FrameError as exc:
                out.append((exc.kind, str(exc)))
        return out

    fast = outcomes()
    monkeypatch.setattr(pathfinder, '_PD6_INTS', {})
    assert fast == outcomes()
    assert sum(isinstance(x, str) for x in fast) > 150 and sum(isinstance(x, tuple) for x in fast) > 1000


def test_isdpt_fast_path_gives_the_field_by_field_parse():
    """parse_isdpt's checks on the bytes of a whole sentence give what the field by field parse gives, error
    included: mutated sentences (digits, separators, '_', non-ASCII, checksums, ends of line) through both."""
    rng = random.Random(11)
    pieces = [b'1.5', b'-0', b'1_0', b'inf', b'nan', b'1e3', b'\x1c2', b' 3 ', b'', b'M', b'B', b'C', b'*', b'\xe9',
              b'$ISDPT', b'ISDPT', b'00', b'ff', b'FF', b'\r', b'\n', b',']  # fmt: skip
    good = [depth.encode_isdpt(0.01 * i, temperature=t) for i in (0, 7, -3) for t in (20.0, -1.5)]
    good.append(b'$ISDPT,1.000,M,1.1,B,20.00,C*' + f'{xor8(b"ISDPT,1.000,M,1.1,B,20.00,C"):02X}'.encode() + b'\r\n')
    lines = list(good)
    for _ in range(4000):
        line = bytearray(rng.choice(good))
        if rng.random() < 0.5:  # a field (or the talker) replaced: the sentence keeps its layout, mostly
            parts = line.split(b',')
            parts[rng.randrange(len(parts))] = rng.choice(pieces)
            line = bytearray(b','.join(parts))
        else:
            for _ in range(rng.randrange(1, 3)):
                i = rng.randrange(len(line) + 1)
                line[i : i + rng.randrange(3)] = rng.choice(pieces)
        if rng.random() < 0.7:  # most with a checksum that matches what they hold, to reach the conversions
            star = line.find(b'*')
            body = line[1:star] if star >= 0 else line[1:].rstrip(b'\r\n')
            line = bytearray(b'$' + body + b'*' + f'{xor8(body):02X}'.encode() + rng.choice([b'\r\n', b'\n', b'']))
        lines.append(bytes(line))

    def outcome(parse, line: bytes) -> object:
        try:
            return repr(parse(bytearray(line)))
        except FrameError as exc:
            return (exc.kind, str(exc))

    fast = [outcome(depth.parse_isdpt, x) for x in lines]
    fields = [outcome(lambda b: depth._parse_isdpt_fields(b, False), x) for x in lines]
    assert fast == fields
    assert sum(isinstance(x, str) for x in fast) > 300 and sum(isinstance(x, tuple) for x in fast) > 1000


def test_pd6_line_windows_give_the_line_by_line_run():
    """PathfinderDecoder's PD6 runs through _line_windows (ASCII windows split in C) give what _line_run's line by
    line loop gives: frames, rejections, spans and every counter, the search count included; long runs broken at
    every place a window may end or meet something (non-ASCII, a line too long, a bad line, a missing ':', a
    binary ensemble, the end of the buffer)."""

    class LineByLine(pathfinder.PathfinderDecoder):
        _parse_text = None

    calls = []

    class Windows(pathfinder.PathfinderDecoder):
        def _line_windows(self, *args):
            calls.append(1)
            return super()._line_windows(*args)

    rng = random.Random(23)
    lines = [pathfinder.encode_pd6_line('BI', [i, -6, -20, -4, 'A']) for i in range(50)]
    lines += [pathfinder.encode_pd6_line('SA', [1.5, -2.25, 359.0]), pathfinder.encode_pd6_line('BS', [1, 2, 3, 'V'])]
    pd4 = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, 0.2, 0.0)))
    breaks = [
        b'\xe9',
        b':BI,1,2,3,4,A' + b' ' * 130 + b'\r\n',
        b':BI,1,2,3,x,A\r\n',
        b'BI,1,2,3,4,A\r\n',
        pd4,
        b'::',
        b'',
    ]
    for case in range(120):
        parts = [rng.choice(lines) for _ in range(rng.randrange(1, 400))]
        for _ in range(rng.randrange(4)):
            parts.insert(rng.randrange(len(parts) + 1), rng.choice(breaks))
        data = b''.join(parts)
        if rng.random() < 0.3:
            data = data[: rng.randrange(len(data) + 1)]  # cut anywhere: the last line may be partial
        step = (len(data) or 1, 4096, 997, 64)[case % 4]
        got, want = decode(Windows, data, step, scanned=True), decode(LineByLine, data, step, scanned=True)
        assert got == want, (case, step)
    assert len(calls) > 200  # the windows did run


# -- the run check's work: linear in the input whatever follows a run -----------------------------------------


class _ViewCounter:
    """``numpy`` for drivers.framing, counting the bytes of the decoder's buffer that ``frombuffer`` views (what the
    vectorised run checks read); everything else is numpy's."""

    def __init__(self) -> None:
        self.viewed = 0

    def frombuffer(self, data, *args, **kwargs):
        out = np.frombuffer(data, *args, **kwargs)
        if isinstance(data, memoryview):  # the buffer, not a header's bytes
            self.viewed += out.nbytes
        return out

    def __getattr__(self, name):
        return getattr(np, name)


def _pd4_goods_bad(goods: int) -> bytes:
    pd4 = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, -0.2, 0.03, 0.0), (1.2, 1.3, 1.25, None)))
    bad = bytearray(pd4)
    bad[10] ^= 1  # its checksum fails
    return pd4 * goods + bytes(bad)


@pytest.mark.parametrize('goods', [3, 9])
def test_run_check_work_is_linear_for_good_frames_then_a_bad_one(goods, monkeypatch):
    # Issue 17: sum16_run checked all the rest of the buffer at every run, so (9 good + 1 bad) * n in one feed was
    # quadratic (0.15 s at n = 400, 1.84 s at n = 1600). Now each run reads at most a first window plus twice
    # what it consumed.
    unit = _pd4_goods_bad(goods)
    per_byte = []
    for n in (400, 3200):
        counter = _ViewCounter()
        monkeypatch.setattr(framing, 'np', counter)
        items = decode_all(pathfinder.PathfinderDecoder(), unit * n)
        monkeypatch.undo()
        assert sum(x.kind == 'PD4' for x in items) == goods * n  # every good frame, all decoded in runs
        per_byte.append(counter.viewed / (len(unit) * n))
    # one run per unit: its first window, the frames it consumed twice over, a window clipped at the end
    assert max(per_byte) <= framing._FIRST_WINDOW / len(unit) + 2, per_byte
    small, large = per_byte
    assert large <= 1.25 * small + 0.5, per_byte  # 8 times the input: a quadratic check reads ~8 times more per byte


def _plain_maker(name: str):
    """adversarial.DECODERS[name] without its fast paths (same constructor arguments)."""
    if name == 'depth':
        return functools.partial(frame_by_frame(depth.DepthDecoder), require_checksum=True)
    return frame_by_frame(type(adversarial.DECODERS[name]()))


ADVERSARIAL = [(name, label) for name, pats in adversarial.patterns().items() for label in pats]


@pytest.mark.parametrize(('name', 'label'), ADVERSARIAL)
def test_runs_give_the_frame_by_frame_decoding_on_adversarial_input(name, label):
    unit = adversarial.patterns()[name][label]
    data = adversarial.repeat(unit, 12_000) + b''.join(pools()[name][1])  # then valid frames of every kind
    for step in (len(data), 4096, 7):
        assert decode(adversarial.DECODERS[name], data, step) == decode(_plain_maker(name), data, step), step
