"""Device emulators for hardware-in-the-loop: the plant's sensor values as the bytes of SONIA's devices, and the
thruster board that turns RS-485 PWM frames back into thrust.

Every byte format comes from the driver module that owns it (drivers.vn100, drivers.pathfinder, drivers.depth,
drivers.rs485); the sensor physics (true state -> values) is sim.sensors'. What is here is the devices' behaviour:

- :class:`Vn100Emulator`: ASCII asynchronous output (register 6 ADOR, register 7 ADOF) or binary output 1–3
  (registers 75–77, rate = 800 Hz / divisor); answers $VNRRG / $VNWRG / $VNASY / $VNTAR / $VNWNV / $VNRST as the
  sensor does (the reply echoes the register and its values) and $VNERR for what it refuses: 3 bad checksum,
  4 unknown command, 5/6 parameter count, 7 bad value, 8 unknown register, 12 an output the baud rate cannot carry
  (10 bits per byte, as UM001's "insufficient baud rate").
- :class:`PathfinderEmulator`: PD4 or PD5 ensembles (vessel velocity in mm/s, beam ranges to a flat bottom),
  pinging after ``CS``, stopped by a break (``===``), output format from ``#PD4`` / ``#PD5``, coordinate system
  from ``EX``; each command is echoed and answered with the ``>`` prompt.
- :class:`ThrusterBoardEmulator`: decodes SONIA's RS-485 frames; a CMD_PWM frame to its slave sets the eight PWM
  values, converted to thrust (N) by the T-200 tables at the vehicle's voltage (proc_control.actuation.T200).
- :class:`FaultInjector`: between a device and its link: flipped bits at a byte rate, dropped frames, unplugged
  windows (the device is silent), added latency. Clock drift is a device's rate error (``Faults.drift``): its
  output period is the nominal one times (1 + drift).
- :class:`PtyDevice`: the device end (master) of a pseudo-terminal pair; the driver opens ``path`` (the slave)
  with pyserial like a real /dev/IMU. :class:`PluggedDevice`: the same under a stable name (a symbolic link, as
  udev's), which can be unplugged (the name disappears) and plugged back (a new terminal under the same name).
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import socket
import threading
import tty
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivers import pathfinder as pf
from drivers import vn100
from drivers.framing import FrameError
from drivers.rs485 import Rs485Decoder, Rs485Frame, Rs485Ids
from proc_control.model.quaternion import ArrayLike, euler_from_quat, rotation_matrix

#: Earth's field in NED at Montréal, Gauss (order of magnitude: 0.54 G, inclination 70°, declination −14°). The
#: control node does not use the magnetometer; the VN-100 output carries it, so it is not left at zero.
MAG_NED_GAUSS = (0.179, -0.045, 0.507)
BOTTOM_DEPTH_M = 5.0  # flat bottom of the emulated pool, for the DVL's beam ranges (m, NED z): a choice, not a fact
ASCII_DECIMALS = 4  # digits after the point in the emulated VN-100's ASCII output
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop


class EmulatorError(ValueError):
    """An emulator or a fault was configured with values the device cannot take (named)."""


# -- faults -----------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Faults:
    """What goes wrong on one device's link (times in seconds since the run's start)."""

    corrupt_rate: float = 0.0  # probability that a byte has one bit flipped
    drop_rate: float = 0.0  # probability that a frame is lost
    unplug: tuple[tuple[float, float], ...] = ()  # (start, duration): the device is unplugged, sends nothing
    latency: float = 0.0  # s added before each frame reaches the link
    drift: float = 0.0  # relative rate error of the device's clock (0.01: its periods last 1 % longer)

    def __post_init__(self) -> None:
        for name in ('corrupt_rate', 'drop_rate'):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise EmulatorError(f'{name} must be a probability in [0, 1], got {v!r}')
        if not (math.isfinite(self.latency) and 0.0 <= self.latency <= 10.0):
            raise EmulatorError(f'latency must be in [0, 10] s, got {self.latency!r}')
        if not (math.isfinite(self.drift) and -0.5 < self.drift < 0.5):
            raise EmulatorError(f'drift must be in (-0.5, 0.5), got {self.drift!r}')
        for window in self.unplug:
            start, duration = window
            if not (math.isfinite(start) and start >= 0 and math.isfinite(duration) and duration > 0):
                raise EmulatorError(f'unplug window {window!r}: need start >= 0 s and duration > 0 s')

    @property
    def active(self) -> bool:
        return bool(self.corrupt_rate or self.drop_rate or self.unplug or self.latency or self.drift)


@dataclass
class FaultCounts:
    """What the fault injector did to one device's frames."""

    frames: int = 0  # frames handed to the injector
    sent: int = 0  # frames that reached the link
    dropped: int = 0
    unplugged: int = 0  # frames lost while unplugged
    corrupted: int = 0  # frames with at least one flipped bit
    flipped_bits: int = 0

    def to_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class FaultInjector:
    """Applies :class:`Faults` to the frames of one device: ``push(t, frame)``, then ``ready(t)`` gives the frames
    (possibly corrupted) whose latency has elapsed. ``t`` is seconds since the run's start."""

    def __init__(self, faults: Faults, rng: np.random.Generator) -> None:
        self.faults = faults
        self.rng = rng
        self.counts = FaultCounts()
        self._queue: deque[tuple[float, bytes]] = deque()

    def unplugged(self, t: float) -> bool:
        return any(start <= t < start + duration for start, duration in self.faults.unplug)

    def corrupt(self, frame: bytes) -> bytes:
        """``frame`` with each byte's one random bit flipped at the configured rate (a new bytes object)."""
        rate = self.faults.corrupt_rate
        if not rate or not frame:
            return frame
        n = int(self.rng.binomial(len(frame), rate))
        if n == 0:
            return frame
        out = bytearray(frame)
        for i in self.rng.choice(len(frame), size=n, replace=False):
            out[int(i)] ^= 1 << int(self.rng.integers(0, 8))
        self.counts.corrupted += 1
        self.counts.flipped_bits += n
        return bytes(out)

    def push(self, t: float, frame: bytes, delay: float = 0.0) -> None:
        """``frame`` sent at ``t``; it reaches the link ``latency`` + ``delay`` s later (``delay``: the scenario's
        plant.sensors latency, on top of the bench's)."""
        c = self.counts
        c.frames += 1
        if self.unplugged(t):
            c.unplugged += 1
            return
        if self.faults.drop_rate and self.rng.random() < self.faults.drop_rate:
            c.dropped += 1
            return
        self._queue.append((t + self.faults.latency + delay, self.corrupt(frame)))

    def ready(self, t: float) -> list[bytes]:
        out = []
        q = self._queue
        while q and q[0][0] <= t + 1e-9:
            out.append(q.popleft()[1])
        self.counts.sent += len(out)
        return out


# -- links (device side) ----------------------------------------------------------------------------------------
class PtyDevice:
    """A pseudo-terminal pair: the emulator holds the master, the driver opens ``path`` (the slave) with pyserial.

    The slave is put in raw mode (no echo, no CR/LF translation) and kept open here, so that the master never
    reads EIO while the driver reconnects. Writes never block: bytes the driver does not read fill the terminal's
    buffer, and what does not fit is counted in ``overflow_bytes`` (as a device's UART would lose them).
    """

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self._slave)
        self.written = 0
        self.overflow_bytes = 0
        self._closed = False

    def write(self, data: bytes) -> int:
        if self._closed or not data:
            return 0
        try:
            n = os.write(self.master, data)
        except OSError:  # BlockingIOError: the terminal's buffer is full; EIO: nobody on the other end
            n = 0
        self.written += n
        self.overflow_bytes += len(data) - n
        return n

    def read(self) -> bytes:
        """What the driver wrote (commands, RS-485 frames); b'' when nothing is there."""
        if self._closed:
            return b''
        chunks = []
        while True:
            try:
                chunk = os.read(self.master, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    break
                raise
            if not chunk:
                break
            chunks.append(chunk)
        return b''.join(chunks)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            for fd in (self.master, self._slave):
                with contextlib.suppress(OSError):
                    os.close(fd)


class PluggedDevice:
    """A serial device under a stable name, as udev's /dev/IMU: a symbolic link ``path`` to the slave of the
    current pseudo-terminal. ``unplug()`` closes the terminal and removes the link (the driver's open port reports
    an error and its reopen attempts fail, as when a USB adapter is pulled out); ``plug()`` creates a new terminal
    and the link again. Bytes written while unplugged are lost (counted in ``unplugged_bytes``)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        self.written = 0
        self.overflow_bytes = 0
        self.unplugged_bytes = 0
        self.plugs = 0
        self._pty: PtyDevice | None = None
        self.plug()

    @property
    def plugged(self) -> bool:
        return self._pty is not None

    def plug(self) -> None:
        if self._pty is not None:
            return
        pty = PtyDevice()
        tmp = f'{self.path}.{os.getpid()}.tmp'
        os.symlink(pty.path, tmp)
        os.replace(tmp, self.path)  # the name appears at once, complete
        self._pty = pty
        self.plugs += 1

    def unplug(self) -> None:
        pty, self._pty = self._pty, None
        if pty is None:
            return
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        pty.close()

    def write(self, data: bytes) -> int:
        if self._pty is None:
            self.unplugged_bytes += len(data)
            return 0
        n = self._pty.write(data)
        self.written += n
        self.overflow_bytes += len(data) - n
        return n

    def read(self) -> bytes:
        return self._pty.read() if self._pty is not None else b''

    def close(self) -> None:
        self.unplug()


class UdpSender:
    """Datagrams to the driver's UDP port on 127.0.0.1 (the PathFinder's PD4/PD5 output)."""

    def __init__(self, address: tuple[str, int]) -> None:
        if address[0] != '127.0.0.1':
            raise EmulatorError(f'the emulated DVL only sends to 127.0.0.1, not {address[0]}')
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.written = 0
        self.overflow_bytes = 0

    def write(self, data: bytes) -> int:
        try:
            n = self.sock.sendto(data, self.address)
        except OSError:
            n = 0
        self.written += n
        self.overflow_bytes += len(data) - n
        return n

    def close(self) -> None:
        self.sock.close()


# -- VN-100 -----------------------------------------------------------------------------------------------------
# Binary fields the emulator can fill from (q, ω, f, m); a configuration asking for others is refused (VNERR 7).
_BINARY_SOURCES = {
    'common.time_startup': 'time_ns',
    'common.ypr': 'ypr',
    'common.quaternion': 'quat',
    'common.angular_rate': 'gyro',
    'common.accel': 'accel',
    'common.imu': 'imu',
    'imu.mag': 'mag',
    'imu.accel': 'accel',
    'imu.angular_rate': 'gyro',
    'imu.uncomp_mag': 'mag',
    'imu.uncomp_accel': 'accel',
    'imu.uncomp_gyro': 'gyro',
    'attitude.ypr': 'ypr',
    'attitude.quaternion': 'quat',
}
_GROUP_BITS = {name: g for g, name in vn100.GROUP_NAMES.items()}
MODEL_NUMBER = 'VN-100T-CR'  # register 1 (what the emulator answers)
FIRMWARE = '2.1.0.0'  # register 4


@dataclass(frozen=True)
class BinaryOutput:
    """One binary output register (75–77): async mode (0 off, 1 port 1, 2 port 2, 3 both), divisor, fields."""

    async_mode: int
    divisor: int
    fields: tuple[str, ...]
    groups: int
    masks: tuple[int, ...]

    @property
    def rate_hz(self) -> float:
        return vn100.BINARY_RATE_HZ / self.divisor if self.async_mode else 0.0


class VnCommandError(Exception):
    """A command the emulated VN-100 refuses; ``code`` is the sensor's error code."""

    def __init__(self, code: int) -> None:
        super().__init__(vn100.ERROR_CODES.get(code, 'error'))
        self.code = code


class Vn100Emulator:
    """The sensor's configuration registers, its command replies, and its output frames.

    Initial state as a VN-100 with its factory settings: ASCII ``ascii_type`` at ``ascii_rate`` Hz (0 = off), binary
    outputs off, asynchronous output on, ``baud``.
    """

    def __init__(
        self,
        ascii_type: str = 'VNYMR',
        ascii_rate: int = 40,
        baud: int = 115200,
        mag_ned: Sequence[float] = MAG_NED_GAUSS,
    ) -> None:
        if ascii_type not in vn100.ADOR:
            raise EmulatorError(f'unknown VN-100 ASCII output {ascii_type!r}')
        if ascii_rate not in vn100.ADOF_RATES:
            raise EmulatorError(f'ASCII rate {ascii_rate} Hz is not one of {vn100.ADOF_RATES}')
        if baud not in vn100.BAUD_RATES:
            raise EmulatorError(f'baud {baud} is not one of {vn100.BAUD_RATES}')
        self.ador = vn100.ADOR[ascii_type]
        self.adof = ascii_rate
        self.baud = baud
        self.async_on = True
        self.binary: dict[int, BinaryOutput] = {}
        self.mag_ned = np.asarray(mag_ned, dtype=float)
        self.commands = 0
        self.errors: dict[int, int] = {}
        self._pending = bytearray()
        self._lock = threading.Lock()  # commands may come from the driver while frames go out

    # -- output -------------------------------------------------------------------------------------------------
    @property
    def ascii_kind(self) -> str | None:
        return next((k for k, v in vn100.ADOR.items() if v == self.ador), None) if self.ador else None

    def outputs(self) -> list[tuple[str, float]]:
        """The active outputs: ('ascii', Hz) and/or ('binary<n>', Hz)."""
        with self._lock:
            if not self.async_on:
                return []
            out: list[tuple[str, float]] = []
            if self.ador:
                out.append(('ascii', float(self.adof)))
            for n, b in sorted(self.binary.items()):
                if b.async_mode in (1, 3):  # the driver is on port 1
                    out.append((f'binary{n}', b.rate_hz))
            return out

    def frame(self, output: str, q_wxyz: ArrayLike, gyro: ArrayLike, accel: ArrayLike,
              time_ns: int = 0) -> bytes:  # fmt: skip
        """The bytes of ``output`` ('ascii' or 'binaryN') for attitude q (scalar first), ω (rad/s), f (m/s²)."""
        if output == 'ascii':
            if not self.ador:
                raise EmulatorError('the ASCII output is off')
            return self._ascii_frame(self.ador, q_wxyz, gyro, accel)
        b = self.binary.get(int(output[6:]))
        if b is None or not b.async_mode:
            raise EmulatorError(f'{output} is off')
        return self._binary_frame(b, q_wxyz, gyro, accel, time_ns)

    def _values(self, q_wxyz: ArrayLike, gyro: ArrayLike, accel: ArrayLike) -> dict[str, Any]:
        """Every value an output may carry, in the sensor's units and conventions (quaternion scalar last)."""
        q = [float(a) for a in q_wxyz]
        mag = tuple(float(v) for v in rotation_matrix(q).T @ self.mag_ned)  # the field seen from the body
        g3, a3 = tuple(float(v) for v in gyro), tuple(float(v) for v in accel)
        return {'quat': vn100.quat_vn_from_wxyz(q), 'ypr': ypr_deg(q), 'mag': mag, 'gyro': g3, 'accel': a3}

    def _ascii_frame(self, ador: int, q_wxyz: ArrayLike, gyro: ArrayLike, accel: ArrayLike) -> bytes:
        kind = next(k for k, v in vn100.ADOR.items() if v == ador)
        v = self._values(q_wxyz, gyro, accel)
        parts = {
            **dict(zip(('qx', 'qy', 'qz', 'qw'), v['quat'], strict=True)),
            **dict(zip(('yaw', 'pitch', 'roll'), v['ypr'], strict=True)),
            **{f'{name}_{a}': v[name][i] for name in ('mag', 'accel', 'gyro') for i, a in enumerate('xyz')},
        }
        names = vn100.ASCII_FIELDS[kind]
        missing = [n for n in names if n not in parts]
        if missing:  # VNIMU / VNDTV: values the emulation does not model
            raise EmulatorError(f'the emulated VN-100 does not produce {kind} (fields {missing})')
        return vn100.encode_ascii(kind, [parts[n] for n in names], decimals=ASCII_DECIMALS)

    def _binary_frame(self, b: BinaryOutput, q_wxyz: ArrayLike, gyro: ArrayLike,
                      accel: ArrayLike, time_ns: int = 0) -> bytes:  # fmt: skip
        v = self._values(q_wxyz, gyro, accel)
        v.update(time_ns=int(time_ns), imu=(*v['accel'], *v['gyro']))
        return vn100.encode_binary({name: v[_BINARY_SOURCES[name]] for name in b.fields})

    def _bytes_per_second(self, ador: int, adof: float, binary: Mapping[int, BinaryOutput]) -> float:
        """Output bytes per second of a configuration (frames at rest: field widths do not depend on values)."""
        rest = ((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -9.80665))
        total = adof * len(self._ascii_frame(ador, *rest)) if ador else 0.0
        for b in binary.values():
            if b.async_mode in (1, 3):
                total += b.rate_hz * len(self._binary_frame(b, *rest))
        return total

    # -- commands -----------------------------------------------------------------------------------------------
    def receive(self, data: bytes) -> bytes:
        """Bytes from the driver (possibly partial lines); returns the replies to every complete command."""
        self._pending += data
        out = bytearray()
        while True:
            nl = self._pending.find(b'\n')
            if nl < 0:
                if len(self._pending) > vn100.MAX_ASCII:  # garbage without end of line: drop it
                    self._pending.clear()
                break
            line = bytes(self._pending[: nl + 1])
            del self._pending[: nl + 1]
            start = line.find(b'$')
            if start >= 0:
                out += self.handle(line[start:])
        return bytes(out)

    def handle(self, line: bytes) -> bytes:
        """One command line ``$VN...*CS\\r\\n`` -> the sensor's reply (an echo, register values, or $VNERR)."""
        self.commands += 1
        try:
            with self._lock:
                return self._handle(line)
        except VnCommandError as exc:
            self.errors[exc.code] = self.errors.get(exc.code, 0) + 1
            return vn100.encode_error(exc.code)

    def _handle(self, line: bytes) -> bytes:
        try:
            cmd = vn100.parse_ascii(line, accept_unchecked=True)
        except FrameError as exc:
            raise VnCommandError(3 if exc.kind == 'checksum' else 4) from None
        if not isinstance(cmd, vn100.VnReply):
            raise VnCommandError(4)
        kind, reg, values = cmd.kind, cmd.register, cmd.values
        if kind == 'VNRRG':
            if values:
                raise VnCommandError(6)
            return vn100.command(','.join([f'VNRRG,{reg:02d}', *self._read(reg)]))
        if kind == 'VNWRG':
            self._write(reg, values)
            return vn100.command(','.join([f'VNWRG,{reg:02d}', *self._read(reg)]))
        if kind == 'VNASY':
            if len(values) != 1 or values[0] not in ('0', '1'):
                raise VnCommandError(7)
            self.async_on = values[0] == '1'
            return vn100.command(f'VNASY,{values[0]}')
        if kind in ('VNTAR', 'VNWNV', 'VNRFS', 'VNRST', 'VNKMD', 'VNKAD'):
            return vn100.command(kind)
        raise VnCommandError(4)

    def _read(self, reg: int | None) -> list[str]:
        if reg == 1:
            return [MODEL_NUMBER]
        if reg == 4:
            return [FIRMWARE]
        if reg == vn100.REG_BAUD:
            return [str(self.baud)]
        if reg == vn100.REG_ADOR:
            return [str(self.ador)]
        if reg == vn100.REG_ADOF:
            return [str(self.adof)]
        if reg in vn100.REG_BINARY_OUTPUT:
            n = vn100.REG_BINARY_OUTPUT.index(reg) + 1
            b = self.binary.get(n)
            if b is None:
                return ['0', '0', '00']
            return [str(b.async_mode), str(b.divisor), f'{b.groups:02X}', *(f'{m:04X}' for m in b.masks)]
        raise VnCommandError(8)

    def _write(self, reg: int | None, values: Sequence[str]) -> None:
        if reg in (1, 4):
            raise VnCommandError(9)  # read-only
        if reg in (vn100.REG_BAUD, vn100.REG_ADOR, vn100.REG_ADOF):
            if len(values) != 1:
                raise VnCommandError(5 if not values else 6)
            value = _int(values[0])
            if reg == vn100.REG_BAUD:
                if value not in vn100.BAUD_RATES:
                    raise VnCommandError(7)
                self._check_capacity(self.ador, self.adof, self.binary, value)
                self.baud = value
            elif reg == vn100.REG_ADOR:
                if value != 0 and value not in vn100.ADOR.values():
                    raise VnCommandError(7)
                self._check_capacity(value, self.adof, self.binary, self.baud)
                self.ador = value
            else:
                if value not in vn100.ADOF_RATES:
                    raise VnCommandError(7)
                self._check_capacity(self.ador, value, self.binary, self.baud)
                self.adof = value
            return
        if reg in vn100.REG_BINARY_OUTPUT:
            n = vn100.REG_BINARY_OUTPUT.index(reg) + 1
            b = _binary_output(values)
            trial = {**self.binary, n: b}
            self._check_capacity(self.ador, self.adof, trial, self.baud)
            self.binary = trial
            return
        raise VnCommandError(8)

    def _check_capacity(self, ador: int, adof: float, binary: Mapping[int, BinaryOutput], baud: int) -> None:
        try:
            load = self._bytes_per_second(ador, adof, binary) * BITS_PER_BYTE
        except EmulatorError:
            raise VnCommandError(7) from None
        if load > baud:
            raise VnCommandError(12)

    def link_load(self) -> float:
        """Fraction of the baud rate the active outputs use (1.0 = saturated)."""
        return self._bytes_per_second(self.ador, self.adof, self.binary) * BITS_PER_BYTE / self.baud


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise VnCommandError(7) from None


def _binary_output(values: Sequence[str]) -> BinaryOutput:
    """``<mode>,<divisor>,<groups hex>,<mask hex>...`` -> BinaryOutput, or VnCommandError."""
    if len(values) < 3:
        raise VnCommandError(5)
    mode, divisor = _int(values[0]), _int(values[1])
    try:
        groups = int(values[2], 16)
        masks = tuple(int(m, 16) for m in values[3:])
    except ValueError:
        raise VnCommandError(7) from None
    if mode not in (0, 1, 2, 3) or not 1 <= divisor <= 0xFFFF:
        raise VnCommandError(7)
    if mode == 0:
        return BinaryOutput(0, divisor, (), groups, masks)
    present = [g for g in range(8) if groups >> g & 1]
    if len(masks) != len(present):
        raise VnCommandError(5 if len(masks) < len(present) else 6)
    names: list[str] = []
    for g, mask in zip(present, masks, strict=True):
        if g not in vn100.BINARY_FIELDS or mask == 0:
            raise VnCommandError(7)
        known = {bit: name for bit, name, _ in vn100.BINARY_FIELDS[g]}
        for bit in range(16):
            if mask >> bit & 1:
                name = f'{vn100.GROUP_NAMES[g]}.{known.get(bit, "?")}'
                if name not in _BINARY_SOURCES:
                    raise VnCommandError(7)
                names.append(name)
    return BinaryOutput(mode, divisor, tuple(names), groups, masks)


def ypr_deg(q_wxyz: ArrayLike) -> tuple[float, float, float]:
    """Yaw, pitch, roll (ZYX, deg) of the attitude, in the VN-100's and PD5's order."""
    roll, pitch, yaw = np.degrees(euler_from_quat(q_wxyz))
    return float(yaw), float(pitch), float(roll)


# -- PathFinder -------------------------------------------------------------------------------------------------
class PathfinderEmulator:
    """The DVL's command interpreter and its PD4/PD5 ensembles. Not pinging until ``CS``, as after power-up."""

    def __init__(self, pd: int = 5, coordinates: str = 'ship', bottom_depth: float = BOTTOM_DEPTH_M) -> None:
        if pd not in (4, 5):
            raise EmulatorError(f'the emulated PathFinder sends PD4 or PD5, not PD{pd}')
        self.pd = pd
        self.coordinates = coordinates
        self.bottom_depth = bottom_depth
        self.pinging = False
        self.commands: list[str] = []
        self._pending = bytearray()
        self._lock = threading.Lock()

    def receive(self, data: bytes) -> bytes:
        """Bytes from the driver (CR-terminated commands, or the break ``===``); returns the replies."""
        out = bytearray()
        with self._lock:
            self._pending += data
            while True:
                if self._pending.startswith(pf.BREAK.encode('ascii')):
                    del self._pending[: len(pf.BREAK)]
                    self.pinging = False
                    self.commands.append(pf.BREAK)
                    out += b'\r\n[BREAK Wakeup A]\r\nPathfinder DVL\r\n>'  # banner text: the emulator's
                    continue
                cr = self._pending.find(b'\r')
                if cr < 0:
                    if len(self._pending) > 256:
                        self._pending.clear()
                    break
                text = bytes(self._pending[:cr]).decode('ascii', 'replace').strip()
                del self._pending[: cr + 1]
                if text:
                    out += self._command(text)
        return bytes(out)

    def _command(self, text: str) -> bytes:
        self.commands.append(text)
        reply = text.encode('ascii', 'replace') + b'\r\n'
        upper = text.upper()
        if upper in ('#PD4', '#PD5'):
            self.pd = int(upper[3])
        elif upper.startswith('EX') and len(upper) >= 4 and upper[2:4] in ('00', '01', '10', '11'):
            self.coordinates = pf.COORDINATES[int(upper[2:4], 2)]
        elif upper == 'CS':
            self.pinging = True
            return reply  # no prompt while pinging
        return reply + b'>'

    def frame(self, velocity_dvl: ArrayLike, depth_m: float, ypr_deg: ArrayLike) -> bytes:
        """One ensemble: vessel velocity (m/s, in the DVL's frame), beam ranges to the bottom; PD5 adds the
        attitude and the depth."""
        altitude = self.bottom_depth - float(depth_m)
        ranges = (altitude,) * 4 if altitude > 0 else (None,) * 4  # vertical range, the vehicle level
        extra = None
        if self.pd == 5:
            yaw, pitch, roll = ypr_deg
            extra = pf.Pd5Extra(
                0, max(0, min(0xFFFF, round(depth_m * 10))), _cdeg(pitch), _cdeg(roll), round(yaw % 360 * 100) % 36000,
                (0, 0, 0, 0), (0, 0, 0, 0),
            )  # fmt: skip
        v = [float(a) for a in velocity_dvl]
        return pf.encode_pd45(pf.pd4_from_velocity([*v, 0.0], ranges, self.coordinates, pd5=extra))


def _cdeg(a: float) -> int:
    return max(-32767, min(32767, round(a * 100)))


class PathfinderCommandServer:
    """The DVL's TCP command port on 127.0.0.1 (port 0: any free one): one client at a time, its own thread."""

    def __init__(self, emulator: PathfinderEmulator, host: str = '127.0.0.1') -> None:
        if host != '127.0.0.1':
            raise EmulatorError(f'the emulated DVL listens on 127.0.0.1 only, not {host}')
        self.emulator = emulator
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, 0))
        self.sock.listen(1)
        self.sock.settimeout(0.05)
        self.address: tuple[str, int] = self.sock.getsockname()
        self.connections = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='emulated-dvl-tcp', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    conn, _ = self.sock.accept()
                except TimeoutError:
                    continue
                except OSError:
                    break
                self.connections += 1
                with conn:
                    conn.settimeout(0.05)
                    while not self._stop.is_set():
                        try:
                            data = conn.recv(4096)
                        except TimeoutError:
                            continue
                        except OSError:
                            break
                        if not data:
                            break
                        reply = self.emulator.receive(data)
                        if reply:
                            with contextlib.suppress(OSError):
                                conn.sendall(reply)
        finally:
            self.sock.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


# -- thruster board ---------------------------------------------------------------------------------------------
@dataclass
class BoardCounts:
    """What the emulated thruster board received and applied."""

    frames: int = 0  # valid RS-485 frames
    pwm_frames: int = 0  # thruster commands applied
    other_frames: int = 0  # other slaves or commands (ignored)
    bad_values: int = 0  # PWM commands outside [pwm_min, pwm_max] (clipped by the T-200 conversion)
    decoder: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class ThrusterBoardEmulator:
    """SONIA's power board on the RS-485 bus: PWM frames in, thrust (N) of the eight T-200 out.

    Holds the last command until a new valid one arrives (a corrupted frame is rejected by its checksum and
    changes nothing). ``history`` keeps (t, pwm) of every applied command.
    """

    def __init__(self, t200: Any, ids: Rs485Ids, n_thrusters: int = 8, slave: int | None = None) -> None:
        self.t200 = t200
        self.ids = ids
        self.slave = ids.slave_power if slave is None else slave
        self.decoder = Rs485Decoder()
        self.counts = BoardCounts()
        self.pwm: tuple[int, ...] = (int(t200.pwm_neutral),) * n_thrusters
        self.thrust = np.zeros(n_thrusters)
        self.history: list[tuple[float, tuple[int, ...]]] = []

    def feed(self, t: float, data: bytes) -> None:
        for item in self.decoder.feed(data):
            if isinstance(item, Rs485Frame):
                self.counts.frames += 1
                pwm = item.pwm() if item.slave == self.slave and item.cmd == self.ids.cmd_pwm else None
                if pwm is None or len(pwm) != len(self.pwm):
                    self.counts.other_frames += 1
                    continue
                self.apply(t, pwm)

    def apply(self, t: float, pwm: Sequence[int]) -> None:
        pwm = tuple(int(p) for p in pwm)
        if any(not self.t200.pwm_min <= p <= self.t200.pwm_max for p in pwm):
            self.counts.bad_values += 1
        self.pwm = pwm
        self.thrust = np.asarray(self.t200.pwm_to_thrust(np.array(pwm, dtype=float)), dtype=float)
        self.counts.pwm_frames += 1
        self.history.append((t, pwm))

    def stats(self) -> dict[str, Any]:
        self.counts.decoder = self.decoder.stats.to_dict()
        return self.counts.to_dict()
