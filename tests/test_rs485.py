"""SONIA's RS-485 frames: checksum computed here, the PWM command, and the bus bridge."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from drivers import rs485
from drivers.adapters import ThrusterBridge
from drivers.bus_messages import pwm_message, rs485_bytes, rs485_message
from drivers.framing import FrameError, Rejected, decode_all
from proc_control.messages import Bus, SimClock, TopicMap, default_types


def hand_frame(slave: int, cmd: int, data: bytes) -> bytes:
    ck = (0x3A + slave + cmd + len(data) + 0x0D + sum(data)) % 65536
    return bytes([0x3A, slave, cmd, len(data)]) + data + bytes([ck >> 8, ck & 0xFF, 0x0D])


PWM = (1100, 1234, 1500, 1500, 1678, 1900, 1499, 1501)


def test_ids_come_from_send_rs485_msg():
    ids = rs485.Rs485Ids.from_types(default_types())
    assert (ids.slave_power, ids.slave_esc, ids.cmd_pwm, ids.cmd_keep_alive) == (8, 5, 17, 30)


def test_pwm_frame_is_byte_exact():
    ids = rs485.Rs485Ids.from_types()
    data = struct.pack('>8H', *PWM)
    expected = hand_frame(8, 17, data)
    assert rs485.encode_pwm(PWM, ids) == expected
    assert len(expected) == 4 + 16 + 3
    f = rs485.parse_frame(expected)
    assert (f.slave, f.cmd, f.pwm()) == (8, 17, PWM)
    assert rs485.encode_pwm(PWM, ids, slave=ids.slave_esc)[1] == 5  # AUV7's ESC board


def test_bus_message_chain():
    types = default_types()
    ids = rs485.Rs485Ids.from_types(types)
    send = rs485_message(types, pwm_message(types, PWM), ids)
    assert (send.slave, send.cmd) == (8, 17) and bytes(send.data) == struct.pack('>8H', *PWM)
    assert rs485_bytes(send) == hand_frame(8, 17, struct.pack('>8H', *PWM))
    assert types.deserialize(types.serialize(send), 'sonia_common/SendRS485Msg').slave == 8


def test_every_single_bit_flip_is_rejected():
    good = hand_frame(8, 17, struct.pack('>8H', *PWM))
    for i in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            assert all(isinstance(x, Rejected) for x in decode_all(rs485.Rs485Decoder(), bytes(bad))), (i, bit)


def test_stream_garbage_then_frames():
    a = hand_frame(8, 17, struct.pack('>8H', *PWM))
    b = hand_frame(8, 30, b'')
    items = decode_all(rs485.Rs485Decoder(), b'\x3a\x3a\x01' + a + b'\x00' + b + a[:5])
    frames = [x for x in items if not isinstance(x, Rejected)]
    assert [(f.cmd, f.pwm()) for f in frames] == [(17, PWM), (30, None)]
    assert items[-1].kind == 'truncated'


def test_encoder_refuses_bad_values():
    ids = rs485.Rs485Ids.from_types()
    with pytest.raises(FrameError):
        rs485.encode_pwm(PWM[:7], ids)
    with pytest.raises(FrameError):
        rs485.encode_pwm((70000,) * 8, ids)
    with pytest.raises(FrameError):
        rs485.encode_frame(300, 1, b'')


def test_thruster_bridge_publishes_and_writes_and_clips():
    types = default_types()
    bus = Bus(types, SimClock(0.0))
    topics = TopicMap.default()
    written: list[bytes] = []
    bridge = ThrusterBridge(
        bus, topics['thruster_pwm'].name, topics['rs485_tx'].name, rs485.Rs485Ids.from_types(types),
        write=lambda b: written.append(b) or True,
    )  # fmt: skip
    out = bus.subscribe(topics['rs485_tx'].name, topics['rs485_tx'].typename)
    bus.publish(topics['thruster_pwm'].name, pwm_message(types, PWM))
    bus.publish(topics['thruster_pwm'].name, pwm_message(types, (0, 2500, 1500, 1500, 1500, 1500, 1500, 1500)))
    bus.publish(topics['thruster_pwm'].name, types.new('std_msgs/UInt16MultiArray', data=np.array([1500], np.uint16)))
    bus.spin_once()
    assert [rs485.parse_frame(w).pwm() for w in written] == [PWM, (1100, 1900, 1500, 1500, 1500, 1500, 1500, 1500)]
    assert bridge.sent == 2 and bridge.clipped == 1 and bridge.refused == 1
    assert [bytes(e.msg.data) for e in out.take()] == [
        struct.pack('>8H', *PWM),
        rs485.pwm_data((1100, 1900, 1500, 1500, 1500, 1500, 1500, 1500)),
    ]
