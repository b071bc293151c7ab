"""SONIA's RS-485 framing to the power-management board / ESC (sonia-interface.md).

Frame: ``0x3A, slave, cmd, n, data[n], ckH, ckL, 0x0D`` with ``ck = uint16(0x3A + slave + cmd + n + 0x0D + Σdata)``.
The thruster command is slave 8 (power management, AUV8; 5 = ESC on AUV7), cmd 17, 16 data bytes = eight
big-endian u16 PWM values T1..T8 in µs. Slave and command numbers are the constants of sonia_common/SendRS485Msg.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from drivers.framing import NEED, FrameError, Need, Run, StreamDecoder, frozen_builder
from proc_control.messages import MessageTypes, default_types

START = 0x3A
END = 0x0D
N_THRUSTERS = 8
MSG_TYPE = 'sonia_common/SendRS485Msg'


@dataclass(frozen=True)
class Rs485Ids:
    """Slave and command numbers from sonia_common/SendRS485Msg."""

    slave_esc: int
    slave_power: int
    cmd_pwm: int
    cmd_keep_alive: int
    cmd_kill: int
    cmd_mission: int

    @classmethod
    def from_types(cls, types: MessageTypes | None = None) -> Rs485Ids:
        c = (types or default_types()).constants(MSG_TYPE)
        return cls(
            c['SLAVE_ESC'],
            c['SLAVE_PWR_MANAGEMENT'],
            c['CMD_PWM'],
            c['CMD_KEEP_ALIVE'],
            c['CMD_KILL'],
            c['CMD_MISSION'],
        )


@dataclass(frozen=True, slots=True)
class Rs485Frame:
    """One RS-485 frame of SONIA's boards: slave address, command and data bytes."""

    slave: int
    cmd: int
    data: bytes
    kind: str = 'RS485'

    def pwm(self) -> tuple[int, ...] | None:
        """The eight PWM values when the frame carries 16 data bytes (a thruster command)."""
        if len(self.data) != 2 * N_THRUSTERS:
            return None
        return struct.unpack('>8H', self.data)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {'type': self.kind, 'slave': self.slave, 'cmd': self.cmd, 'data': list(self.data)}
        pwm = self.pwm()
        if pwm is not None:
            out['pwm'] = list(pwm)
        return out


_rs485_frame = frozen_builder(Rs485Frame)


def checksum(slave: int, cmd: int, data: bytes | bytearray | memoryview) -> int:
    return (START + slave + cmd + len(data) + END + sum(data)) & 0xFFFF


def encode_frame(slave: int, cmd: int, data: bytes | bytearray | Sequence[int]) -> bytes:
    data = bytes(data)
    if not (0 <= slave <= 255 and 0 <= cmd <= 255):
        raise FrameError(f'slave and cmd are bytes, got {slave}, {cmd}')
    if len(data) > 255:
        raise FrameError(f'at most 255 data bytes, got {len(data)}')
    ck = checksum(slave, cmd, data)
    return bytes([START, slave, cmd, len(data)]) + data + bytes([ck >> 8, ck & 0xFF, END])


def pwm_data(pwm: Sequence[int]) -> bytes:
    """Eight PWM values (µs) as 16 big-endian bytes."""
    if len(pwm) != N_THRUSTERS:
        raise FrameError(f'{N_THRUSTERS} PWM values expected, got {len(pwm)}')
    try:
        return struct.pack('>8H', *(int(p) for p in pwm))
    except struct.error as exc:
        raise FrameError(f'PWM value out of u16 range: {exc}') from None


def encode_pwm(pwm: Sequence[int], ids: Rs485Ids, slave: int | None = None) -> bytes:
    """The thruster frame: slave (default: power-management board), CMD_PWM, eight big-endian u16."""
    return encode_frame(ids.slave_power if slave is None else slave, ids.cmd_pwm, pwm_data(pwm))


def parse_frame(frame: bytes | bytearray) -> Rs485Frame:
    """Exactly one frame; FrameError says what is wrong."""
    size = len(frame)
    if size < 7 or frame[0] != START:
        raise FrameError('RS-485 frame does not start with 0x3A or is shorter than 7 bytes')
    n = frame[3]
    if size != 7 + n:
        raise FrameError(f'RS-485 frame of {size} bytes, {7 + n} expected', 'truncated')
    if frame[-1] != END:
        raise FrameError('RS-485 frame does not end with 0x0D')
    data = bytes(frame[4 : 4 + n])
    slave = frame[1]
    cmd = frame[2]
    if checksum(slave, cmd, data) != (frame[4 + n] << 8 | frame[5 + n]):
        raise FrameError('RS-485 checksum mismatch', 'checksum')
    return _rs485_frame(slave, cmd, data)


class Rs485Decoder(StreamDecoder):
    """Stream decoder of RS-485 frames (start byte, slave, command, length, data, checksum, end byte)."""

    max_frame = 7 + 255
    syncs = (bytes([START]),)

    def _decode_at(self, buf: bytearray, start: int, final: bool) -> tuple[Any, int] | Need:
        if len(buf) - start < 4:
            return self._trunc(buf, start) if final else NEED
        end = start + 7 + buf[start + 3]
        if len(buf) < end:
            return self._trunc(buf, start) if final else NEED
        try:
            return parse_frame(buf[start:end]), end
        except FrameError as exc:
            return self._reject(exc.kind, str(exc), buf, start, end), end

    def _run_at(self, buf: bytearray, start: int) -> Run:
        """Back-to-back complete frames that ``parse_frame`` accepts (each starting with the start byte)."""
        frames: list[Rs485Frame] = []
        ends: list[int] = []
        size = len(buf)
        s = start
        while s + 4 <= size and buf[s] == START:
            end = s + 7 + buf[s + 3]
            if end > size:
                break
            try:
                frames.append(parse_frame(buf[s:end]))
            except FrameError:
                break  # _decode_at rejects it
            ends.append(end)
            s = end
        return frames, ends, 'RS485'

    def _trunc(self, buf: bytearray, start: int) -> tuple[Any, int]:
        return self._reject('truncated', 'RS-485 frame cut short', buf, start, len(buf)), len(buf)
