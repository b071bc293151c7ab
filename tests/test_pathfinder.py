"""PathFinder DVL: PD4, PD5, PD0 and PD6 built byte by byte at the offsets of the guide (checksums computed here),
the sign convention, invalid values, the BodyVelocityDVL message, the configuration script."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from drivers import pathfinder as pf
from drivers.bus_messages import dvl_altitude_message, dvl_message, dvl_ranges_message
from drivers.framing import FrameError, Rejected, decode_all
from proc_control.messages import default_types


def put(buf: bytearray, offset: int, fmt: str, *values) -> None:
    struct.pack_into('<' + fmt, buf, offset, *values)


def pd4_bytes(vel=(120, -45, 7, 3), ranges=(230, 231, 229, 0), config=0b10 << 6, pd5=False) -> bytes:
    """PD4 (47 B) / PD5 (88 B) at the byte offsets of protocols.md; checksum = byte sum mod 65536, LE."""
    n = 86 if pd5 else 45
    b = bytearray(n + 2)
    b[0], b[1] = 0x7D, 1 if pd5 else 0
    put(b, 2, 'H', n)
    b[4] = config
    for i, v in enumerate(vel):
        put(b, 5 + 2 * i, 'h', v)
    for i, r in enumerate(ranges):
        put(b, 13 + 2 * i, 'H', r)
    b[21] = 0x00  # bottom status
    for i, v in enumerate((11, -12, 13, -32768)):
        put(b, 22 + 2 * i, 'h', v)  # reference layer velocities
    put(b, 30, 'HH', 10, 40)
    b[34] = 0
    b[35:39] = bytes([12, 34, 56, 78])
    put(b, 39, 'H', 0)
    put(b, 41, 'H', 1497)
    put(b, 43, 'h', 1825)  # 18.25 °C
    if pd5:
        b[45] = 35
        put(b, 46, 'H', 123)  # depth dm
        put(b, 48, 'hhH', -150, 275, 27000)
        put(b, 54, '4i', 100, -200, 300, 4)
        put(b, 70, '4i', 1, 2, 3, 4)
    put(b, n, 'H', sum(b[:n]) % 65536)
    return bytes(b)


def one(data: bytes):
    items = decode_all(pf.PathfinderDecoder(), data)
    assert len(items) == 1, items
    return items[0]


def test_pd4_exact_fields_and_message():
    data = pd4_bytes()
    assert len(data) == 47
    f = one(data)
    assert f.kind == 'PD4' and f.coordinates == 'ship'
    assert f.velocity == (120, -45, 7, 3) and f.ranges == (230, 231, 229, 0)
    assert f.ref_velocity == (11, -12, 13, -32768) and (f.ref_start, f.ref_end) == (10, 40)
    assert f.first_ping == (12, 34, 56, 78) and f.speed_of_sound == 1497 and f.temperature == 1825
    assert f.ranges_m == (2.30, 2.31, 2.29, None) and f.altitude_m == pytest.approx(2.30)
    assert pf.encode_pd45(f) == data
    msg = dvl_message(default_types(), f, 3.0)
    # As SONIA's provider_dvl: mm/s / 1000, reference layer in velocity1..4, frame id from the coordinate bits.
    assert (msg.xVelBtm, msg.yVelBtm, msg.zVelBtm, msg.eVelBtm) == (0.120, -0.045, 0.007, 0.003)
    assert (msg.velocity1, msg.velocity2, msg.velocity3) == (0.011, -0.012, 0.013) and math.isnan(msg.velocity4)
    assert msg.header.frame_id == '/Vessel'


def test_pd5_exact_fields():
    data = pd4_bytes(pd5=True, config=0b11 << 6)
    assert len(data) == 88
    f = one(data)
    assert f.kind == 'PD5' and f.coordinates == 'earth'
    p = f.pd5
    assert (p.salinity, p.depth, p.pitch, p.roll, p.heading) == (35, 123, -150, 275, 27000)
    assert p.bottom_dmg == (100, -200, 300, 4) and p.ref_dmg == (1, 2, 3, 4)
    assert pf.encode_pd45(f) == data
    assert dvl_message(default_types(), f, 0.0).header.frame_id == '/ENU'


def test_invalid_bottom_velocity_gives_no_message():
    f = one(pd4_bytes(vel=(-32768, 10, 10, 0)))
    assert f.velocity_m_s[0] is None
    assert dvl_message(default_types(), f, 0.0) is None
    g = one(pd4_bytes(vel=(10, 10, 10, -32768)))
    assert math.isnan(dvl_message(default_types(), g, 0.0).eVelBtm)


@pytest.mark.parametrize('pd5', [False, True])
def test_pd45_every_single_bit_flip_is_rejected(pd5):
    good = pd4_bytes(pd5=pd5)
    for i in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            items = decode_all(pf.PathfinderDecoder(), bytes(bad))
            assert all(isinstance(x, Rejected) for x in items), (i, bit)


def pd0_bytes(bt_vel=(-250, 40, -10, 5), coord_ex=0b10 << 3, bt_ranges=((1 << 16) | 0x1234, 500, 501, 0)) -> bytes:
    """PD0 with fixed leader (58 B), variable leader (77 B) and bottom track (81 B), offsets from the guide."""
    fixed = bytearray(58)
    put(fixed, 0, 'H', 0x0000)
    fixed[2], fixed[3] = 51, 22
    fixed[8] = 4  # beams
    fixed[25] = coord_ex | 0b111  # EX: coordinates in bits 4-3, tilts, 3-beam, bin mapping
    put(fixed, 54, 'I', 4242)
    var = bytearray(77)
    put(var, 0, 'H', 0x0080)
    put(var, 2, 'H', 513)
    var[4:11] = bytes([24, 6, 15, 13, 45, 30, 50])
    var[11] = 1  # ensemble MSB
    put(var, 14, 'H', 1500)
    put(var, 16, 'H', 42)
    put(var, 18, 'Hhh', 9000, -120, 35)
    put(var, 24, 'H', 35)
    put(var, 26, 'h', 1650)
    var[60] = 0xAB  # beyond the decoded part: kept as sent
    bt = bytearray(81)
    put(bt, 0, 'H', 0x0600)
    for i, r in enumerate(bt_ranges):
        put(bt, 16 + 2 * i, 'H', r & 0xFFFF)  # range LSB (cm)
        bt[77 + i] = r >> 16  # range MSB
    for i, v in enumerate(bt_vel):
        put(bt, 24 + 2 * i, 'h', v)
    for i, v in enumerate((1, -2, 3, 4)):
        put(bt, 50 + 2 * i, 'h', v)
    other = bytes([0x00, 0x01]) + bytes(10)  # a velocity-profile data type, not decoded
    sections = [bytes(fixed), bytes(var), bytes(bt), other]
    head = 6 + 2 * len(sections)
    offsets = []
    pos = head
    for s in sections:
        offsets.append(pos)
        pos += len(s)
    b = bytearray(b'\x7f\x7f' + struct.pack('<H', pos) + bytes([0, len(sections)]))
    b += struct.pack(f'<{len(offsets)}H', *offsets) + b''.join(sections)
    b += struct.pack('<H', sum(b) % 65536)
    return bytes(b)


def test_pd0_leaders_bottom_track_and_sign_convention():
    data = pd0_bytes()
    f = one(data)
    assert f.kind == 'PD0' and f.coordinates == 'ship'
    assert f.fixed.fields['firmware_version'] == 51 and f.fixed.fields['serial_number'] == 4242
    v = f.variable
    assert v.ensemble_number == (1 << 16) + 513 and v.rtc == (24, 6, 15, 13, 45, 30, 50)
    assert (v.speed_of_sound, v.depth, v.heading, v.pitch, v.roll, v.temperature) == (1500, 42, 9000, -120, 35, 1650)
    assert v.tail[60 - 28] == 0xAB
    b = f.bottom
    assert b.ranges == ((1 << 16) | 0x1234, 500, 501, 0)
    assert b.velocity == (-250, 40, -10, 5)
    # PD0 gives the bottom moving past the instrument: the vessel moves the other way.
    assert b.vessel_velocity == (250, -40, 10, 5)
    assert f.others == ((0x0100, 6 + 8 + 58 + 77 + 81, 12),)
    msg = dvl_message(default_types(), f, 0.0)
    assert (msg.xVelBtm, msg.yVelBtm, msg.zVelBtm, msg.eVelBtm) == (0.25, -0.04, 0.01, 0.005)
    assert (msg.velocity1, msg.velocity2) == (-0.001, 0.002) and msg.header.frame_id == '/Vessel'
    # The encoder rebuilds the same ensemble.
    assert pf.encode_pd0(f.fixed, f.variable, f.bottom, [bytes([0x00, 0x01]) + bytes(10)]) == data


def ranges_and_altitude(frame):
    types = default_types()
    ranges, altitude = dvl_ranges_message(types, frame, 0.0), dvl_altitude_message(types, frame, 0.0)
    # Both survive the ROS 1 wire (float32 data, NaN kept).
    back = types.deserialize(types.serialize(ranges), 'std_msgs/Float32MultiArray') if ranges is not None else None
    alt = types.deserialize(types.serialize(altitude), 'std_msgs/Float32').data if altitude is not None else None
    return back, alt


@pytest.mark.parametrize('pd5', [False, True])
def test_pd45_beam_ranges_and_altitude_messages(pd5):
    ranges, altitude = ranges_and_altitude(one(pd4_bytes(ranges=(230, 231, 229, 0), pd5=pd5)))
    # cm -> m per beam, NaN for the beam without bottom detection; altitude = mean of the three that detected it.
    np.testing.assert_array_equal(ranges.data, np.array([2.30, 2.31, 2.29, math.nan], dtype=np.float32))
    assert ranges.data.dtype == np.float32 and [(d.label, d.size, d.stride) for d in ranges.layout.dim] == [
        ('beam', 4, 4)
    ]
    assert altitude == np.float32(2.30)
    _, alt1 = ranges_and_altitude(one(pd4_bytes(ranges=(0, 0, 0, 1234))))
    assert alt1 == np.float32(12.34)  # one beam is enough
    # No beam detected the bottom: altitude unknown, neither message (the velocity message does not depend on it).
    f = one(pd4_bytes(ranges=(0, 0, 0, 0), pd5=pd5))
    assert ranges_and_altitude(f) == (None, None) and dvl_message(default_types(), f, 0.0) is not None


def test_pd45_ranges_without_a_valid_velocity_still_give_the_altitude():
    f = one(pd4_bytes(vel=(-32768, -32768, -32768, -32768), ranges=(400, 410, 0, 420)))
    assert dvl_message(default_types(), f, 0.0) is None
    ranges, altitude = ranges_and_altitude(f)
    np.testing.assert_array_equal(ranges.data, np.array([4.0, 4.1, math.nan, 4.2], dtype=np.float32))
    assert altitude == np.float32(4.1)


def test_pd0_bottom_track_ranges_and_altitude_messages():
    # 24-bit ranges: the MSB byte of beam 1 counts 65536 cm.
    ranges, altitude = ranges_and_altitude(one(pd0_bytes(bt_ranges=((1 << 16) | 0x1234, 500, 0, 501))))
    r1 = ((1 << 16) | 0x1234) / 100.0
    np.testing.assert_array_equal(ranges.data, np.array([r1, 5.00, math.nan, 5.01], dtype=np.float32))
    assert altitude == np.float32((r1 + 5.00 + 5.01) / 3)
    _, altitude = ranges_and_altitude(one(pd0_bytes(bt_ranges=(300, 310, 320, 330))))
    assert altitude == np.float32(3.15)
    assert ranges_and_altitude(one(pd0_bytes(bt_ranges=(0, 0, 0, 0)))) == (None, None)


def test_frames_without_ranges_give_no_ranges_or_altitude():
    types = default_types()
    no_bottom = one(pf.encode_pd0(variable=one(pd0_bytes()).variable))
    assert no_bottom.bottom is None
    line = one(pf.encode_pd6_line('BI', (24, -6, -20, -4, 'A')))
    for frame in (no_bottom, line):
        assert dvl_ranges_message(types, frame, 0.0) is None and dvl_altitude_message(types, frame, 0.0) is None


def test_pd0_and_pd4_agree_on_the_vessel_velocity():
    """The same motion encoded both ways gives the same BodyVelocityDVL."""
    types = default_types()
    vel = (0.31, -0.07, 0.02, 0.0)
    a = dvl_message(types, one(pf.encode_pd45(pf.pd4_from_velocity(vel, coordinates='ship'))), 0.0)
    pd0 = pf.encode_pd0(bottom=pf.bottom_from_velocity(vel))
    assert struct.unpack_from('<h', pd0, len(pd0) - 2 - 81 + 24)[0] == -310  # sent as the bottom's motion
    b = dvl_message(types, one(pd0), 0.0)
    assert (a.xVelBtm, a.yVelBtm, a.zVelBtm) == (b.xVelBtm, b.yVelBtm, b.zVelBtm) == (0.31, -0.07, 0.02)


def test_builders_take_one_range_per_beam():
    """Four beams, four ranges: another count is refused when the frame is built (it used to make a frame whose
    encoding failed later, for PD0 with a bare struct.error); four ranges land on their beams, in cm."""
    vel = (0.1, 0.0, 0.0)
    for build in (pf.pd4_from_velocity, pf.bottom_from_velocity):
        with pytest.raises(FrameError, match='4 values'):
            build(vel, (1.0, 2.0))
    assert pf.pd4_from_velocity(vel, (1.0, 2.0, None, 700.0)).ranges == (100, 200, 0, 0xFFFF)
    assert pf.bottom_from_velocity(vel, (1.0, 2.0, None, 700.0)).ranges == (100, 200, 0, 70000)  # 24-bit ranges


def test_builders_take_a_non_finite_range_as_no_detection():
    # PD4 took NaN and inf as 0 (no bottom); PD0 raised ValueError / OverflowError from round()
    vel = (0.1, 0.0, 0.0)
    ranges = (math.nan, math.inf, -math.inf, 3.0)
    assert pf.pd4_from_velocity(vel, ranges).ranges == (0, 0, 0, 300)
    assert pf.bottom_from_velocity(vel, ranges).ranges == (0, 0, 0, 300)


def test_pd0_every_single_bit_flip_is_rejected():
    good = pd0_bytes()
    for i in range(0, len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            frames = [x for x in decode_all(pf.PathfinderDecoder(), bytes(bad)) if not isinstance(x, Rejected)]
            assert not frames, (i, bit)


def test_pd0_bad_offsets_are_malformed():
    data = bytearray(pd0_bytes())
    struct.pack_into('<H', data, 8, 4)  # second offset before the first
    n = len(data) - 2
    struct.pack_into('<H', data, n, sum(data[:n]) % 65536)
    with pytest.raises(FrameError, match='offset'):
        pf.parse_pd0(bytes(data))


def test_pd6_lines_as_in_the_guide():
    items = decode_all(
        pf.PathfinderDecoder(),
        b':SA, -2.31, +1.05,123.45\r\n:TS,24061513453050,35.0,+18.2,  12.5,1497.3,000\r\n'
        b':BI, +24, -6, -20, -4,A\r\n:BS, +30, +1, -20,A\r\n:BE,-32768,+5,+6,V\r\n'
        b':BD,+12.34,-5.67,+0.10,2.30,0.25\r\n:RA,+101.32,2.30,2.31,2.29,2.28\r\n',
    )
    kinds = [x.kind for x in items]
    assert kinds == ['PD6:SA', 'PD6:TS', 'PD6:BI', 'PD6:BS', 'PD6:BE', 'PD6:BD', 'PD6:RA']
    sa, ts, bi, bs, be, bd, ra = items
    assert sa.fields == {'pitch': -2.31, 'roll': 1.05, 'heading': 123.45}
    assert ts.fields['timestamp'] == '24061513453050' and ts.fields['speed_of_sound'] == 1497.3
    assert bi.fields == {'x': 24, 'y': -6, 'z': -20, 'error': -4, 'status': 'A'}
    assert bd.fields['range'] == 2.30 and ra.fields['pressure'] == 101.32
    types = default_types()
    m = dvl_message(types, bi, 0.0)
    assert (m.xVelBtm, m.yVelBtm, m.zVelBtm, m.eVelBtm) == (0.024, -0.006, -0.020, -0.004)
    assert m.header.frame_id == '/Instrument'
    assert dvl_message(types, bs, 0.0).header.frame_id == '/Vessel'
    assert math.isnan(dvl_message(types, bs, 0.0).eVelBtm)
    assert not be.valid and dvl_message(types, be, 0.0) is None  # status V and −32768
    assert dvl_message(types, sa, 0.0) is None
    assert pf.encode_pd6_line('BI', [24, -6, -20, -4, 'A']) == b':BI,+24,-6,-20,-4,A\r\n'


def test_pd6_malformed_lines():
    for line in (b':BI,+24,-6,-20,A\r\n', b':BI,+24,-6,-20,-4,X\r\n', b':ZZ,1\r\n', b':SA,1,2,x\r\n'):
        item = one(line)
        assert isinstance(item, Rejected) and item.kind == 'malformed', line


def test_garbage_between_ensembles_and_split_reads():
    a, b = pd4_bytes(), pd0_bytes()
    data = b'\x7f\x00\x7d\x07zz' + a + b'\x7f' + b + b':BI, +1, +2, +3, +4,A\r\n' + a[:20] + a
    dec = pf.PathfinderDecoder()
    out = []
    for i in range(0, len(data), 5):
        out += dec.feed(data[i : i + 5])
    out += dec.flush()
    assert [x.kind for x in out if not isinstance(x, Rejected)] == ['PD4', 'PD0', 'PD6:BI', 'PD4']
    assert dec.stats.frames == 4 and dec.stats.bad_checksums == 1


def test_config_script_of_sonia_interface():
    script = pf.config_script(5)
    assert [c.decode() for c in script] == [
        'CR1\r', 'CF11100\r', 'BP001\r', 'BX03100\r', 'EA+04500\r', 'ED100\r', 'ES35\r', 'EX10111\r',
        'EZ10000010\r', 'TE00000000\r', 'TP00:00.00\r', 'CT 0\r', '#EV00000\r', '#PD5\r', 'CK\r', 'CS\r',
    ]  # fmt: skip
    assert b'#PD4\r' in pf.config_script(4) and b'#PD5\r' not in pf.config_script(4)
    with pytest.raises(FrameError):
        pf.config_script(0)
