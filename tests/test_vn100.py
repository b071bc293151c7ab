"""VN-100: byte-exact ASCII and binary frames built by hand here (checksums computed independently), commands,
and the sensor_msgs/Imu built from them."""

from __future__ import annotations

import functools
import math
import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drivers import vn100
from drivers.bus_messages import imu_message
from drivers.framing import FrameError, Rejected, decode_all
from proc_control.messages import default_types


def ref_xor(body: bytes) -> int:
    return functools.reduce(lambda a, b: a ^ b, body, 0)


def ref_crc16(data: bytes) -> int:
    """CRC-16/XMODEM bit by bit (poly 0x1021, init 0): independent of binascii."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def sentence(body: str, form: str = 'xor') -> bytes:
    raw = body.encode()
    tail = {'xor': f'{ref_xor(raw):02X}', 'crc': f'{ref_crc16(raw):04X}', 'none': 'XX'}[form]
    return b'$' + raw + b'*' + tail.encode() + b'\r\n'


def one(data: bytes, **kw):
    items = decode_all(vn100.Vn100Decoder(**kw), data)
    assert len(items) == 1, items
    return items[0]


def test_crc_reference_check_value():
    assert ref_crc16(b'123456789') == 0x31C3  # CRC-16/XMODEM catalogue check value


QMR = (
    'VNQMR,-0.017057,-0.000767,+0.056534,+0.998255,+1.0670,-0.2568,+3.0696,-00.019,+00.100,-09.693,'
    '-0.002135,+0.000163,-0.001007'
)


def test_vnqmr_xor_exact_values_and_scalar_last():
    frame = one(sentence(QMR))
    assert frame.kind == 'VNQMR' and frame.checksum == 'xor'
    f = frame.fields
    assert (f['qx'], f['qy'], f['qz'], f['qw']) == (-0.017057, -0.000767, 0.056534, 0.998255)
    assert (f['mag_x'], f['accel_z'], f['gyro_z']) == (1.0670, -9.693, -0.001007)
    # VectorNav sends the scalar LAST: the 4th quaternion field is w, and so it lands in orientation.w.
    msg = imu_message(default_types(), frame, 12.5)
    o = msg.orientation
    assert (o.x, o.y, o.z, o.w) == (-0.017057, -0.000767, 0.056534, 0.998255)
    assert (msg.angular_velocity.x, msg.angular_velocity.z) == (-0.002135, -0.001007)
    assert msg.linear_acceleration.z == -9.693
    assert msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 500_000_000
    assert msg.orientation_covariance[0] > 0 and msg.angular_velocity_covariance[4] > 0


@pytest.mark.parametrize(
    ('body', 'kind', 'n'),
    [
        ('VNYPR,+137.500,-001.234,+000.987', 'VNYPR', 3),
        ('VNQTN,+0.100000,-0.200000,+0.300000,+0.927362', 'VNQTN', 4),
        (QMR, 'VNQMR', 13),
        ('VNYMR,+010.000,+005.000,-002.000,+1.1,+0.2,+0.3,+0.01,-0.02,-9.81,+0.001,+0.002,+0.003', 'VNYMR', 12),
        ('VNYBA,+010.000,+005.000,-002.000,+0.01,-0.02,+0.03,+0.001,+0.002,+0.003', 'VNYBA', 9),
        ('VNYIA,+010.000,+005.000,-002.000,+0.01,-0.02,+0.03,+0.001,+0.002,+0.003', 'VNYIA', 9),
        ('VNIMU,+1.1,+0.2,+0.3,+0.01,-0.02,-9.81,+0.001,+0.002,+0.003,+025.5,+101.325', 'VNIMU', 11),
        ('VNDTV,+0.0200,+0.001,-0.002,+0.003,+0.01,+0.02,-0.19', 'VNDTV', 7),
    ],
)
@pytest.mark.parametrize('form', ['xor', 'crc', 'none'])
def test_every_ascii_type_and_checksum_form(body, kind, n, form):
    frame = one(sentence(body, form))
    assert frame.kind == kind and frame.checksum == form
    assert frame.values == tuple(float(x) for x in body.split(',')[1:])
    assert len(frame.values) == n


def test_counter_field_and_reencode_is_byte_exact():
    data = sentence(QMR + ',T1234')
    frame = one(data)
    assert frame.count == 1234
    again = vn100.encode_ascii('VNQMR', frame.values, count=1234, decimals=6)
    assert one(again) == frame
    # The encoder's own checksum agrees with the independent one.
    body = again[1 : again.index(b'*')]
    assert again.endswith(f'*{ref_xor(body):02X}\r\n'.encode())


def test_error_and_register_replies():
    err = one(sentence('VNERR,03'))
    assert (err.kind, err.code, err.message) == ('VNERR', 3, 'invalid checksum')
    assert one(vn100.encode_error(12)).message == 'insufficient baud rate'
    reply = one(sentence('VNRRG,05,115200'))
    assert (reply.kind, reply.register, reply.values) == ('VNRRG', 5, ('115200',))
    echo = one(sentence('VNWRG,75,1,16,15,0001,000C,0014'))
    assert echo.register == 75 and echo.values == ('1', '16', '15', '0001', '000C', '0014')
    assert one(sentence('VNASY,1')).kind == 'VNASY'
    assert imu_message(default_types(), err, 0.0) is None


def test_every_single_bit_flip_is_rejected_ascii():
    for form in ('xor', 'crc'):
        good = sentence(QMR, form)
        for i in range(len(good) - 2):  # the CR LF terminator is not covered by a checksum
            for bit in range(8):
                bad = bytearray(good)
                bad[i] ^= 1 << bit
                items = decode_all(vn100.Vn100Decoder(), bytes(bad))
                assert not [x for x in items if not isinstance(x, Rejected)], (form, i, bit, bytes(bad))


def test_unchecked_form_can_be_refused():
    data = sentence(QMR, 'none')
    assert isinstance(one(data, accept_unchecked=False), Rejected)


def test_malformed_ascii():
    for body, why in [
        ('VNQMR,1,2,3', 'fields'),
        ('VNXYZ,1,2,3', 'unknown'),
        ('VNYPR,1,2,nan', 'non-finite'),
        ('VNYPR,1,2,abc', 'non-numeric'),
        ('VNERR,x', 'VNERR'),
    ]:
        item = one(sentence(body))
        assert isinstance(item, Rejected) and item.kind == 'malformed' and why in item.reason, (body, item)
    with pytest.raises(FrameError, match='checksum'):
        vn100.parse_ascii(b'$VNYPR,1,2,3*00\r\n')


def test_garbage_then_next_valid_frame_decodes():
    good = sentence(QMR)
    items = decode_all(vn100.Vn100Decoder(), b'\x00\xff$VN garbage $$\r\n' + good[: len(good) // 2] + good)
    frames = [x for x in items if not isinstance(x, Rejected)]
    assert len(frames) == 1 and frames[0].kind == 'VNQMR'


# -- binary ----------------------------------------------------------------------------------------------------


def binary(groups: int, masks: list[int], payload: bytes) -> bytes:
    body = bytes([groups]) + b''.join(struct.pack('<H', m) for m in masks) + payload
    return b'\xfa' + body + ref_crc16(body).to_bytes(2, 'big')


def test_binary_common_quaternion_rates_accel_exact():
    q = (0.1, -0.2, 0.3, 0.927362)  # x, y, z, w
    payload = struct.pack('<Q', 123456789) + struct.pack('<4f', *q) + struct.pack('<3f', 0.01, -0.02, 0.03)
    payload += struct.pack('<3f', 0.1, 0.2, -9.8)
    mask = 1 << 0 | 1 << 4 | 1 << 5 | 1 << 8  # TimeStartup, Quaternion, AngularRate, Accel
    data = binary(0x01, [mask], payload)
    assert len(data) == 2 + 2 * 1 + len(payload) + 2  # protocols.md: 2 + 2*ngroups + payload + 2
    frame = one(data)
    assert frame.groups == 1 and frame.masks == (mask,)
    assert frame.fields['common.time_startup'] == 123456789
    assert frame.fields['common.quaternion'] == struct.unpack('<4f', struct.pack('<4f', *q))
    assert frame.fields['common.angular_rate'] == struct.unpack('<3f', struct.pack('<3f', 0.01, -0.02, 0.03))
    msg = imu_message(default_types(), frame, 0.0)
    assert msg.orientation.w == pytest.approx(0.927362) and msg.orientation.x == pytest.approx(0.1)
    assert msg.linear_acceleration.z == pytest.approx(-9.8)
    # The whole frame after 0xFA, CRC included, has a CRC of 0.
    assert ref_crc16(data[1:]) == 0
    assert vn100.encode_binary(frame.fields) == data


def test_binary_manual_logger_header_sizes():
    # A VN-100 logger configured IMU (UncompMag, UncompAccel, UncompGyro, Temp, Pres) + Attitude (YPR, DCM,
    # MagNed, AccelNed): header fa 14 3e 00 3a 00, payload 44 + 72 bytes.
    payload = struct.pack('<3f3f3fff', *range(11)) + struct.pack('<3f9f3f3f', *range(18))
    data = binary(0x14, [0x003E, 0x003A], payload)
    assert data[:6] == bytes.fromhex('fa143e003a00') and len(payload) == 116
    f = one(data).fields
    assert f['imu.temp'] == 9.0 and f['imu.pres'] == 10.0
    assert f['attitude.ypr'] == (0.0, 1.0, 2.0) and f['attitude.dcm'][0] == 3.0 and f['attitude.accel_ned'][2] == 17.0


SIZES = {  # protocols.md, written out here independently of the decoder's table
    0: [8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8],
    1: [8, 8, 8, 2, 8, 8, 8, 4, 4, 1],
    2: [2, 12, 12, 12, 4, 4, 16, 12, 12, 12, 12, 2],
    4: [2, 12, 16, 36, 12, 12, 12, 12, 12],
}


@pytest.mark.parametrize('seed', range(40))
def test_binary_any_group_and_field_combination(seed):
    rng = np.random.default_rng(seed)
    groups = 0
    masks = []
    size = 0
    for g in (0, 1, 2, 4):
        if rng.random() < 0.6 or (g == 4 and groups == 0):
            groups |= 1 << g
            bits = [b for b in range(len(SIZES[g])) if rng.random() < 0.4] or [int(rng.integers(len(SIZES[g])))]
            masks.append(sum(1 << b for b in bits))
            size += sum(SIZES[g][b] for b in bits)
    payload = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
    data = binary(groups, masks, payload)
    frame = one(data)
    assert not isinstance(frame, Rejected), frame
    assert frame.groups == groups and list(frame.masks) == masks
    assert vn100.encode_binary(frame.fields) == data or any(
        isinstance(v, float) and math.isnan(v) for vals in frame.fields.values() for v in np.atleast_1d(vals)
    )


def test_binary_every_single_bit_flip_is_rejected():
    payload = struct.pack('<4f3f', 0.1, 0.2, 0.3, 0.9, 1, 2, 3)
    good = binary(0x01, [1 << 4 | 1 << 5], payload)
    for i in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            items = decode_all(vn100.Vn100Decoder(), bytes(bad))
            assert all(isinstance(x, Rejected) for x in items), (i, bit)


def test_binary_unknown_fields_are_malformed_and_then_resync():
    good = binary(0x01, [1 << 5], struct.pack('<3f', 1, 2, 3))
    for header in (bytes([0xFA, 0x08, 0x01, 0x00]), bytes([0xFA, 0x01, 0x00, 0x80]), bytes([0xFA, 0x00])):
        items = decode_all(vn100.Vn100Decoder(), header + good)
        assert isinstance(items[0], Rejected) and items[0].kind == 'malformed'
        assert [x.kind for x in items if not isinstance(x, Rejected)] == ['binary']


def test_mixed_ascii_and_binary_stream_in_order():
    b = binary(0x01, [1 << 5], struct.pack('<3f', 1, 2, 3))
    a = sentence(QMR)
    dec = vn100.Vn100Decoder()
    data = a + b + b + a + b'junk' + b + a
    out = []
    for i in range(0, len(data), 7):  # fed in small chunks: frames split across reads
        out += dec.feed(data[i : i + 7])
    out += dec.flush()
    assert [x.kind for x in out] == ['VNQMR', 'binary', 'binary', 'VNQMR', 'garbage', 'binary', 'VNQMR']
    assert dec.stats.frames == 6 and dec.stats.resyncs == 1 and dec.stats.bad_checksums == 0


# -- attitude --------------------------------------------------------------------------------------------------


def test_ypr_sentence_gives_the_same_attitude_as_scipy_zyx():
    yaw, pitch, roll = 137.5, -12.25, 5.75
    frame = one(sentence(f'VNYMR,{yaw:+.3f},{pitch:+.3f},{roll:+.3f},+1,+0,+0,+0,+0,-9.81,+0.1,+0.2,+0.3'))
    msg = imu_message(default_types(), frame, 0.0)
    ref = Rotation.from_euler('ZYX', [yaw, pitch, roll], degrees=True).as_quat()  # x, y, z, w
    got = np.array([msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w])
    assert np.allclose(got * np.sign(got[3]), ref * np.sign(ref[3]), atol=1e-12)
    # Parts a frame does not carry are marked "no estimate" (ROS: covariance[0] = -1).
    qtn = imu_message(default_types(), one(sentence('VNQTN,+0,+0,+0,+1')), 0.0)
    assert qtn.angular_velocity_covariance[0] == -1 and qtn.linear_acceleration_covariance[0] == -1
    raw = imu_message(default_types(), one(sentence('VNIMU,+1,+0,+0,+0,+0,-9.81,+0.1,+0.2,+0.3,+20,+101')), 0.0)
    assert raw.orientation_covariance[0] == -1 and raw.angular_velocity.z == 0.3


# -- commands --------------------------------------------------------------------------------------------------


def test_binary_output_register_matches_the_manual_example():
    cmd = vn100.set_binary_output(1, 1, 16, {'common': 0x0001, 'imu': 0x000C, 'attitude': 0x0014}, checksum='none')
    assert cmd == b'$VNWRG,75,1,16,15,0001,000C,0014*XX\r\n'
    checked = vn100.set_binary_output(2, 3, 8, {'attitude': 0x0006})
    body = b'VNWRG,76,3,8,10,0006'
    assert checked == b'$' + body + f'*{ref_xor(body):02X}\r\n'.encode()
    with pytest.raises(FrameError, match='not a VN-100 field'):
        vn100.set_binary_output(1, 1, 16, {'attitude': 1 << 12})


def test_configuration_commands():
    def body(cmd: bytes) -> bytes:
        star = cmd.index(b'*')
        assert cmd.startswith(b'$') and cmd.endswith(b'\r\n')
        assert cmd[star + 1 : -2] == f'{ref_xor(cmd[1:star]):02X}'.encode()
        return cmd[1:star]

    assert body(vn100.set_async_type('VNQMR')) == b'VNWRG,06,8'
    assert body(vn100.set_async_type(0)) == b'VNWRG,06,0'
    assert body(vn100.set_async_rate(50)) == b'VNWRG,07,50'
    assert body(vn100.set_baud(921600)) == b'VNWRG,05,921600'
    assert body(vn100.async_pause()) == b'VNASY,0' and body(vn100.async_resume()) == b'VNASY,1'
    assert body(vn100.tare()) == b'VNTAR' and body(vn100.read_register(5)) == b'VNRRG,05'
    tare_crc = vn100.tare(checksum='crc')
    assert tare_crc == f'$VNTAR*{ref_crc16(b"VNTAR"):04X}\r\n'.encode()
    with pytest.raises(FrameError):
        vn100.set_async_rate(33)
    with pytest.raises(FrameError):
        vn100.set_baud(12345)
    with pytest.raises(FrameError):
        vn100.set_async_type('VNDMR')  # no such output on the VN-100


def test_non_finite_binary_values_give_no_message():
    data = vn100.encode_binary({'common.quaternion': (0, 0, 0, 1), 'common.angular_rate': (float('nan'), 0, 0)})
    frame = one(data)
    assert math.isnan(frame.fields['common.angular_rate'][0])
    assert imu_message(default_types(), frame, 0.0) is None


def test_hil_encoder_from_the_model_quaternion():
    q_wxyz = (0.9, 0.1, -0.3, 0.3)
    data = vn100.encode_vnqmr(vn100.quat_vn_from_wxyz(q_wxyz), (0, 0, 0), (0, 0, -9.81), (0.1, 0.2, 0.3))
    f = one(data).fields
    assert (f['qw'], f['qx'], f['qy'], f['qz']) == q_wxyz
    assert vn100.quat_wxyz_from_vn(vn100.quat_vn_from_wxyz(q_wxyz)) == q_wxyz
