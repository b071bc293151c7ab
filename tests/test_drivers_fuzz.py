"""Random and mutated bytes for every decoder: never an exception, never a frame that fails its checksum (checked
here, independently, on the exact bytes the decoder accepted), and after garbage the next valid frame decodes.

CI runs 4 formats x 25 000 seeded mutation cases (10^5) plus a few hundred hypothesis examples per property;
``--run-slow`` runs ten times more of both.
"""

from __future__ import annotations

import functools
import math
import struct
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import adversarial, depth, pathfinder, rs485, vn100
from drivers.framing import Rejected, decode_all

# -- independent checksums -------------------------------------------------------------------------------------


def ref_xor(body: bytes) -> int:
    return functools.reduce(lambda a, b: a ^ b, body, 0)


def ref_crc16(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def ascii_ok(frame: bytes, allow_crc: bool) -> bool:
    text = frame.rstrip(b'\r\n')
    star = text.rfind(b'*')
    if star < 0:
        return None  # no checksum at all: only the depth sentence may (see test_depth)
    body, cs = text[1:star], text[star + 1 :].decode('latin-1')
    if cs == 'XX':
        return True  # the unchecked form, by definition
    if len(cs) == 2:
        return cs == f'{ref_xor(body):02X}'
    return allow_crc and len(cs) == 4 and cs == f'{ref_crc16(body):04X}'


def check_vn(frame: bytes) -> bool:
    if frame[0] == 0xFA:
        return ref_crc16(frame[1:]) == 0
    return ascii_ok(frame, allow_crc=True) is True


def check_pathfinder(frame: bytes) -> bool:
    if frame[0] in (0x7D, 0x7F):
        return sum(frame[:-2]) % 65536 == frame[-2] | frame[-1] << 8
    return frame.startswith(b':') and frame.endswith(b'\n')  # PD6 has no checksum: a whole line at least


def check_depth(frame: bytes) -> bool:
    ok = ascii_ok(frame, allow_crc=False)
    return ok is None or ok is True


def check_rs485(frame: bytes) -> bool:
    n = frame[3]
    ck = (0x3A + frame[1] + frame[2] + n + 0x0D + sum(frame[4 : 4 + n])) % 65536
    return len(frame) == n + 7 and frame[-1] == 0x0D and frame[4 + n] << 8 | frame[5 + n] == ck


# -- pools of valid frames --------------------------------------------------------------------------------------


def vn_pool() -> list[bytes]:
    q = (0.1, -0.2, 0.3, 0.927362)
    return [
        vn100.encode_vnqmr(q, (1, 0, 0), (0, 0, -9.81), (0.01, 0.02, 0.03)),
        vn100.encode_ascii('VNYMR', range(12), checksum='crc'),
        vn100.encode_ascii('VNYPR', (1.5, -2.5, 3.5), count=77),
        vn100.encode_binary({'common.quaternion': q, 'common.angular_rate': (1, 2, 3), 'common.accel': (0, 0, -9.8)}),
        vn100.encode_binary({'attitude.ypr': (1, 2, 3), 'imu.temp': 21.0, 'time.time_startup': 5}),
        vn100.encode_error(3),
    ]


def pd_pool() -> list[bytes]:
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (1, 2, 3, 4), (5, 6, 7, 8))
    return [
        pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, -0.2, 0.03, 0.0), (1.2, 1.3, 1.25, None))),
        pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.5, 0.0, -0.1), (2, 2, 2, 2), pd5=ext)),
        pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((0.3, 0.1, 0.0), (3, 3, 3, 3))),
    ]


def depth_pool() -> list[bytes]:
    return [depth.encode_isdpt(1.234), depth.encode_isdpt(0.05, temperature=18.5)]


def rs485_pool() -> list[bytes]:
    ids = rs485.Rs485Ids.from_types()
    return [rs485.encode_pwm((1500, 1600, 1400, 1500, 1100, 1900, 1500, 1501), ids), rs485.encode_frame(8, 30, b'')]


FORMATS = {
    'vn100': (vn100.Vn100Decoder, check_vn, vn_pool),
    'pathfinder': (pathfinder.PathfinderDecoder, check_pathfinder, pd_pool),
    'depth': (lambda: depth.DepthDecoder(require_checksum=True), check_depth, depth_pool),
    'rs485': (rs485.Rs485Decoder, check_rs485, rs485_pool),
}


def decode_checked(name: str, data: bytes) -> list:
    """Decode ``data``; assert that every accepted frame passes the independent check on its exact bytes."""
    make, check, _ = FORMATS[name]
    dec = make()
    dec.spans = []
    items = dec.feed(data) + dec.flush()
    frames = [x for x in items if not isinstance(x, Rejected)]
    assert len(frames) == len(dec.spans)
    for a, b in dec.spans:
        assert check(data[a:b]), (name, data[a:b])
    return frames


# -- seeded bulk: 10^5 cases in CI ------------------------------------------------------------------------------


def mutate(rng: np.random.Generator, frame: bytes) -> tuple[bytes, bool]:
    """1-3 random edits; returns (bytes, single_bit_flip)."""
    data = bytearray(frame)
    n_ops = int(rng.integers(1, 4))
    single_flip = False
    for _ in range(n_ops):
        op = int(rng.integers(0, 5))
        i = int(rng.integers(0, len(data))) if data else 0
        if op == 0 and data:
            data[i] ^= 1 << int(rng.integers(0, 8))
            single_flip = n_ops == 1
        elif op == 1 and data:
            data[i] = int(rng.integers(0, 256))
        elif op == 2:
            data.insert(i, int(rng.integers(0, 256)))
        elif op == 3 and data:
            del data[i]
        else:
            del data[int(rng.integers(0, len(data) + 1)) :]
    return bytes(data), single_flip


def bulk(name: str, cases: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pool = FORMATS[name][2]()
    for _ in range(cases):
        frame = pool[int(rng.integers(len(pool)))]
        bad, single_flip = mutate(rng, frame)
        frames = decode_checked(name, bad)
        terminator_only = single_flip and bad[:-2] == frame[:-2]  # CR/LF are outside the checksum
        if single_flip and not terminator_only and name != 'pathfinder':
            assert not frames, (name, frame, bad)
        elif single_flip and name == 'pathfinder':
            assert not frames  # PD0/PD4/PD5 in the pool all carry checksums


@pytest.mark.parametrize('name', sorted(FORMATS))
def test_bulk_mutations(name):
    bulk(name, 25_000, seed=sorted(FORMATS).index(name))


@pytest.mark.slow
@pytest.mark.parametrize('name', sorted(FORMATS))
def test_bulk_mutations_long(name):
    bulk(name, 250_000, seed=1000 + sorted(FORMATS).index(name))


# -- hypothesis ---------------------------------------------------------------------------------------------------

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
names = st.sampled_from(sorted(FORMATS))


@SETTINGS
@given(names, st.binary(max_size=400))
def test_random_bytes_never_raise(name, data):
    decode_checked(name, data)


@SETTINGS
@given(names, st.data())
def test_mutated_streams_never_raise_nor_pass_bad_frames(name, data):
    pool = FORMATS[name][2]()
    picks = data.draw(st.lists(st.integers(0, len(pool) - 1), min_size=1, max_size=6))
    stream = bytearray(b''.join(pool[i] for i in picks))
    edits = data.draw(st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255), st.integers(0, 3)), max_size=8))
    for pos, value, op in edits:
        pos %= len(stream) + 1
        if op == 0 and pos < len(stream):
            stream[pos] ^= 1 << (value % 8)
        elif op == 1 and pos < len(stream):
            stream[pos] = value
        elif op == 2:
            stream.insert(pos, value)
        elif pos < len(stream):
            del stream[pos]
    frames = decode_checked(name, bytes(stream))
    if not edits:
        assert len(frames) == len(picks)


@SETTINGS
@given(names, st.binary(max_size=200), st.data())
def test_after_garbage_the_next_valid_frame_decodes(name, garbage, data):
    pool = FORMATS[name][2]()
    frame = pool[data.draw(st.integers(0, len(pool) - 1))]
    clean = decode_checked(name, frame)
    assert len(clean) == 1
    frames = decode_checked(name, garbage + frame)
    assert frames and frames[-1] == clean[0]


@pytest.mark.slow
@settings(max_examples=5000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(names, st.binary(max_size=2000))
def test_random_bytes_never_raise_long(name, data):
    decode_checked(name, data)


def test_binary_frame_in_struct_terms():
    # Sanity of the pool itself: the VN-100 binary frames end with a big-endian CRC of everything after 0xFA.
    b = vn_pool()[3]
    assert struct.unpack('>H', b[-2:])[0] == ref_crc16(b[1:-2])


# -- encoders: what they build decodes back to the same values ----------------------------------------------------

i16 = st.integers(-32768, 32767)
u16 = st.integers(0, 65535)
u8 = st.integers(0, 255)


@SETTINGS
@given(
    st.tuples(u8, st.tuples(i16, i16, i16, i16), st.tuples(u16, u16, u16, u16), u8, st.tuples(i16, i16, i16, i16)),
    st.tuples(u16, u16, u8, st.tuples(u8, u8, u8, u8), u16, u16, i16),
    st.booleans(),
)
def test_pd45_encoder_round_trip(a, b, with_pd5):
    ext = pathfinder.Pd5Extra(7, 8, -9, 10, 11, (1, -2, 3, -4), (5, 6, 7, 8)) if with_pd5 else None
    frame = pathfinder.Pd45(*a, *b, ext)
    data = pathfinder.encode_pd45(frame)
    assert check_pathfinder(data) and decode_checked('pathfinder', data) == [frame]


@SETTINGS
@given(u8, u8, st.binary(max_size=255))
def test_rs485_encoder_round_trip(slave, cmd, payload):
    data = rs485.encode_frame(slave, cmd, payload)
    assert check_rs485(data)
    (frame,) = decode_checked('rs485', data)
    assert (frame.slave, frame.cmd, frame.data) == (slave, cmd, payload)


finite = st.floats(-1e5, 1e5, allow_nan=False)


@SETTINGS
@given(st.sampled_from(sorted(vn100.ASCII_FIELDS)), st.data(), st.sampled_from(['xor', 'crc', 'none']))
def test_vn100_ascii_encoder_round_trip(kind, data, checksum):
    values = data.draw(st.lists(finite, min_size=len(vn100.ASCII_FIELDS[kind]), max_size=len(vn100.ASCII_FIELDS[kind])))
    (frame,) = decode_checked('vn100', vn100.encode_ascii(kind, values, checksum))
    assert frame.kind == kind and frame.checksum == checksum
    assert frame.values == pytest.approx([round(v, 6) for v in values], abs=1e-6)


@SETTINGS
@given(st.data())
def test_vn100_binary_encoder_round_trip(data):
    names = data.draw(st.sets(st.sampled_from(sorted(vn100._FIELD_BY_NAME)), min_size=1, max_size=8))
    fields = {}
    for name in names:
        _, _, fmt = vn100._FIELD_BY_NAME[name]
        size = struct.calcsize('<' + fmt)
        raw = data.draw(st.binary(min_size=size, max_size=size))
        value = struct.unpack('<' + fmt, raw)
        if any(isinstance(v, float) and v != v for v in value):
            continue  # NaN payloads do not compare equal
        fields[name] = value if len(value) > 1 else value[0]
    if not fields:
        return
    (frame,) = decode_checked('vn100', vn100.encode_binary(fields))
    assert dict(frame.fields) == fields


# -- adversarial worst cases: work linear in the input (counted, not timed; time is in benchmarks/bench_drivers) --

ADVERSARIAL = [(name, label) for name, pats in adversarial.patterns().items() for label in pats]


@pytest.mark.parametrize(('name', 'label'), ADVERSARIAL)
def test_adversarial_input_costs_linear_work(name, label):
    unit = adversarial.patterns()[name][label]
    per_byte = []
    for size in (4_000, 64_000):
        data = adversarial.repeat(unit, size)
        dec = adversarial.DECODERS[name]()
        dec.spans = []
        items = decode_all(dec, data)
        for a, b in dec.spans:
            assert FORMATS[name][1](data[a:b])
        assert sum(not isinstance(x, Rejected) for x in items) == len(dec.spans)
        # Every byte searched a bounded number of times per sync string, at most one candidate per byte.
        assert dec.stats.scanned <= 8 * size, (name, label, dec.stats.scanned / size)
        assert dec.stats.candidates <= size + 16  # + the pending candidate tried again at the flush
        per_byte.append((dec.stats.scanned / size, dec.stats.candidates / size))
    (s_small, _), (s_large, _) = per_byte
    # 16 times the input, the same search work per byte (a quadratic search would make it ~16 times larger).
    assert s_large <= 1.25 * s_small + 0.5, per_byte


def test_max_length_datagram_of_colons_is_one_rejection():
    # Issue 19 item 3: one 65 507-byte datagram of ':' took 5.25 s (three buffer-wide searches per byte).
    dec = pathfinder.PathfinderDecoder()
    items = decode_all(dec, b':' * 65_507)
    assert [x.kind for x in items] == ['malformed', 'truncated']
    assert dec.stats.scanned <= 3 * 65_507 + 10 and dec.stats.candidates <= 3
    # and the next real ensemble decodes at once
    pd4 = pd_pool()[0]
    assert decode_all(dec, pd4)[0].kind == 'PD4'


@pytest.mark.parametrize('name', sorted(FORMATS))
def test_byte_at_a_time_feeding_costs_linear_work(name):
    # A serial line delivers one byte per read at low baud: a pending candidate must not be rescanned per byte.
    pats = adversarial.patterns()[name]
    data = b''.join(adversarial.repeat(unit, 1500) for unit in pats.values()) + b''.join(FORMATS[name][2]())
    dec = adversarial.DECODERS[name]()
    dec.spans = []
    items = []
    for i in range(len(data)):
        items += dec.feed(data[i : i + 1])
    items += dec.flush()
    whole = decode_all(adversarial.DECODERS[name](), data)
    assert [x for x in items if not isinstance(x, Rejected)] == [x for x in whole if not isinstance(x, Rejected)]
    assert dec.stats.scanned <= 8 * len(data) and dec.stats.candidates <= 2 * len(data)
    for a, b in dec.spans:
        assert FORMATS[name][1](data[a:b])


# -- the soak: >= 10^7 inputs per decoder with --run-slow --fuzz-inputs 10000000 (issue 19 acceptance) ---------


def _crc16_table() -> list[int]:
    # The table of the bit-by-bit reference above, for speed over millions of frames (still not binascii).
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return table


_CRC_TABLE = _crc16_table()


def fast_crc16(data: bytes) -> int:
    crc = 0
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[(crc >> 8) ^ byte]
    return crc


def absurd_pool(name: str) -> list[bytes]:
    """Frames whose checksums are right and whose values are absurd (issue 19 item 1): the driver edge must refuse
    them, whatever mutation makes of them (PD6 lines have no checksum at all)."""
    ascii_vn = [
        b'$VNYPR,inf,0,0*XX\r\n',
        b'$VNQMR,0,0,0,0,1,0,0,0,0,-9.8,0,0,0*XX\r\n',
        vn100.encode_ascii('VNYMR', (0, 0, 0, 1, 0, 0, 0, 0, -9.8, 100.0, 0, 0), checksum='crc'),
    ]
    return {
        'vn100': [
            vn100.encode_binary({'common.angular_rate': (100.0, 0, 0), 'common.quaternion': (0, 0, 0, 1)}),
            vn100.encode_binary({'common.quaternion': (0.0, 0.0, 0.0, 0.0), 'common.accel': (1e30, 0, 0)}),
            *ascii_vn,
        ],
        'pathfinder': [
            pathfinder.encode_pd45(pathfinder.pd4_from_velocity((30.0, -30.0, 0.5), (2, 2, 2, 2))),
            pathfinder.encode_pd6_line('BI', [9999, -6, -20, -4, 'A']),
            pathfinder.encode_pd6_line('BS', [24, 12, -3, 'A']),
            b':BE,+1' + b'0' * 96 + b',+0,+0,A\r\n',  # 1e96 mm/s, no checksum to stop it
        ],
        'depth': [depth.encode_isdpt(1e30, pressure=1.0), depth.encode_isdpt(-50.0, pressure=1.0)],
        'rs485': [],
    }[name]


class Fuzzer:
    """Seeded inputs for one decoder: mutated valid frames, random bytes, adversarial worst cases and mixtures."""

    def __init__(self, name: str, seed: int) -> None:
        import random

        self.rng = random.Random(seed)
        self.pool = FORMATS[name][2]() + absurd_pool(name)
        self.adversarial = list(adversarial.patterns()[name].values())
        self.syncs = adversarial.DECODERS[name]().syncs

    def mutate(self, data: bytearray) -> None:
        rng = self.rng
        for _ in range(rng.randint(1, 3)):
            op = rng.randrange(7)
            i = rng.randrange(len(data) + 1)
            if op == 0 and i < len(data):
                data[i] ^= 1 << rng.randrange(8)
            elif op == 1 and i < len(data):
                data[i] = rng.randrange(256)
            elif op == 2:
                data.insert(i, rng.randrange(256))
            elif op == 3 and i < len(data):
                del data[i]
            elif op == 4:
                del data[i:]
            elif op == 5:
                data[i:i] = rng.choice(self.syncs)  # a sync string where it does not belong
            else:
                j = rng.randrange(len(data) + 1)
                data[i:i] = data[min(i, j) : max(i, j)][:64]  # a repeated slice: partial headers twice

    def __call__(self) -> bytes:
        # Sizes kept small so that 10^7 inputs fit in an hour: linearity at large sizes is what the work-count
        # tests above and benchmarks/bench_drivers.py --adversarial check; one input in 500 is up to 4 KiB.
        rng = self.rng
        r = rng.random()
        if r < 0.6:
            data = bytearray(rng.choice(self.pool))
            self.mutate(data)
        elif r < 0.75:
            data = bytearray(rng.randbytes(rng.randrange(96)))
        elif r < 0.9:
            unit = rng.choice(self.adversarial)
            size = rng.randrange(1, 4096) if rng.random() < 0.002 else rng.randrange(1, 160)
            data = bytearray(adversarial.repeat(unit, size))
            if rng.random() < 0.5:
                data += rng.choice(self.pool)  # a valid frame after the attack must still decode
            if rng.random() < 0.5:
                self.mutate(data)
        else:
            data = bytearray()
            for _ in range(rng.randrange(2, 5)):
                data += rng.randbytes(rng.randrange(8)) + rng.choice(self.pool)
            self.mutate(data)
        return bytes(data)


def soak_checks(name: str) -> Any:
    """The independent acceptance check of an accepted frame's exact bytes (CRC by table for speed)."""
    if name == 'vn100':
        return lambda f: fast_crc16(f[1:]) == 0 if f[0] == 0xFA else ascii_ok(f, allow_crc=True) is True
    return FORMATS[name][1]


def _plausible(limits: Any, typename: str, msg: Any) -> bool:
    """Independent of the driver's own check: the published value within the sensor's limits (proc_control.limits)."""
    if typename == 'sensor_msgs/Imu':
        v3 = [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z]
        a3 = [msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z]
        q = [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w]
        ok = all(math.isfinite(v) and abs(v) <= limits.angular_rate for v in v3)
        ok &= all(math.isfinite(a) and abs(a) <= limits.acceleration for a in a3)
        if msg.orientation_covariance[0] != -1.0:
            ok &= all(math.isfinite(c) for c in q) and abs(math.hypot(*q) - 1.0) <= limits.quaternion_tolerance
        return ok
    if typename == 'sonia_common/BodyVelocityDVL':
        v3 = [msg.xVelBtm, msg.yVelBtm, msg.zVelBtm]
        return all(math.isfinite(v) and abs(v) <= limits.dvl_speed for v in v3)
    if typename == 'std_msgs/Float32':
        return math.isfinite(msg.data) and limits.depth_min <= msg.data <= limits.depth_max
    raise AssertionError(typename)


class Publishing:
    """The decoded items of one input handed to the driver edge as a live link does (SensorDriver on a bus); every
    message published on the sensor's topic checked for plausibility."""

    def __init__(self, name: str) -> None:
        from drivers.adapters import SensorDriver
        from drivers.devices import DEVICES
        from proc_control.limits import DEFAULT_LIMITS
        from proc_control.messages import Bus, TopicMap, WallClock, default_types

        (spec, build), *extras = DEVICES[name].outputs(TopicMap.default())
        self.bus = Bus(default_types(), WallClock())
        self.driver = SensorDriver(
            self.bus, spec.name, spec.typename, build, [(s.name, s.typename, b) for s, b in extras]
        )
        self.topic, self.typename, self.limits = spec.name, spec.typename, DEFAULT_LIMITS
        self.published = self.implausible = 0
        self.examples: list[str] = []
        self.bus.add_tap(self._tap)

    def _tap(self, env: Any) -> None:
        if env.topic != self.topic:
            return
        self.published += 1
        if not _plausible(self.limits, self.typename, env.msg):
            self.implausible += 1
            if len(self.examples) < 5:
                self.examples.append(repr(env.msg)[:300])


def soak(name: str, inputs: int, seed: int, publish: bool = False) -> dict[str, Any]:
    """Decode ``inputs`` fuzzed inputs; count crashes, accepted bad frames and the work per byte; with ``publish``,
    hand the frames to the driver edge and count implausible published values (not for rs485: no sensor)."""
    fuzz = Fuzzer(name, seed)
    check = soak_checks(name)
    make = adversarial.DECODERS[name]
    pub = Publishing(name) if publish else None
    out = {'inputs': 0, 'bytes': 0, 'frames': 0, 'crashes': 0, 'bad_accepted': 0, 'max_scanned_per_byte': 0.0,
           'max_candidates_per_byte': 0.0, 'examples': []}  # fmt: skip
    for k in range(inputs):
        if k and k % 100_000 == 0:  # long runs (-s): progress, so a stopped run still has figures
            extra = '' if pub is None else f', {pub.published} published, {pub.implausible} implausible'
            line = f'soak {name}: {k} inputs, {out["crashes"]} crashes, {out["bad_accepted"]} bad accepted{extra}'
            print(line, flush=True)
        data = fuzz()
        dec = make()
        dec.spans = []
        try:
            items = dec.feed(data) + dec.flush()
        except Exception as exc:  # the soak counts what a unit test would stop at
            out['crashes'] += 1
            if len(out['examples']) < 5:
                out['examples'].append(('crash', data.hex(), repr(exc)))
            continue
        out['inputs'] += 1
        out['bytes'] += len(data)
        out['frames'] += len(dec.spans)
        for a, b in dec.spans:
            if not check(data[a:b]):
                out['bad_accepted'] += 1
                if len(out['examples']) < 5:
                    out['examples'].append(('accepted', data[a:b].hex()))
        if sum(not isinstance(x, Rejected) for x in items) != len(dec.spans):
            out['bad_accepted'] += 1
        if pub is not None:
            try:
                for item in items:
                    pub.driver.handle(item)
            except Exception as exc:
                out['crashes'] += 1
                if len(out['examples']) < 5:
                    out['examples'].append(('publish crash', data.hex(), repr(exc)))
        n = max(len(data), 64)  # tiny inputs: the fixed cost of a few searches is not a rate
        out['max_scanned_per_byte'] = max(out['max_scanned_per_byte'], dec.stats.scanned / n)
        out['max_candidates_per_byte'] = max(out['max_candidates_per_byte'], (dec.stats.candidates - 16) / n)
    if pub is not None:
        out.update(
            published=pub.published, implausible=pub.implausible, refused=getattr(pub.driver, 'implausible', None)
        )
        out['examples'] += pub.examples
    return out


@pytest.mark.slow
@pytest.mark.parametrize('name', sorted(FORMATS))
def test_decoder_soak(name, request):
    # --fuzz-inputs N per decoder (default: conftest); the 10^7 run's figures are in the helper's report.
    inputs = request.config.getoption('--fuzz-inputs')
    res = soak(name, inputs, seed=19_000 + sorted(FORMATS).index(name), publish=name != 'rs485')
    print(f'\nsoak {name}: {res}')
    assert res['crashes'] == 0 and res['bad_accepted'] == 0, res['examples']
    assert res['inputs'] == inputs
    assert res['max_scanned_per_byte'] <= 8 and res['max_candidates_per_byte'] <= 1, res
    if name != 'rs485':  # the thruster frames go to the board, no sensor value is published from them
        assert res['implausible'] == 0, res['examples']
        assert res['published'] > 0
