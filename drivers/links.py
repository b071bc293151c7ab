"""Links: serial ports (pyserial), UDP data and TCP commands (the DVL on Ethernet), each with its reader thread.

A reader thread owns its port: it reads what is there, feeds the protocol decoder, and hands every decoded item
to ``on_item`` (normally :meth:`drivers.adapters.SensorDriver.handle`, which publishes on the bus: the bus only
queues, so the control loop, spinning in its own thread, is never blocked by a device). When the port disappears
(unplugged USB adapter, closed pseudo-terminal) the thread closes it, counts a disconnect and tries to reopen it
every ``reconnect_interval`` seconds until it returns. No bytes for ``timeout`` seconds counts one timeout (and the
decoder is flushed, so a frame cut by the silence is reported, not kept). Counters: :meth:`stats`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import serial

from drivers.framing import DriverError, StreamDecoder

log = logging.getLogger(__name__)

DVL_HOST = '192.168.0.32'  # SONIA's PathFinder (sonia-interface.md)
DVL_DATA_PORT = 1035  # UDP, PD4/PD5 ensembles
DVL_COMMAND_PORT = 1033  # TCP, commands


class LinkError(DriverError):
    """A link could not be set up (bad address, port in use...)."""


@dataclass
class LinkStats:
    """Counters of one serial or UDP link (opens, drops, timeouts, errors, writes) and the last receive time."""

    opens: int = 0
    disconnects: int = 0
    timeouts: int = 0
    read_errors: int = 0
    writes: int = 0
    write_failures: int = 0
    handler_errors: int = 0
    last_rx: float | None = None  # time.monotonic() of the last byte

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class _Reader:
    """Common thread handling: start/stop, item delivery, counters."""

    def __init__(
        self, decoder: StreamDecoder, on_item: Callable[[Any], None] | None, timeout: float, name: str
    ) -> None:
        self.decoder = decoder
        self.on_item = on_item or (lambda item: None)
        self.timeout = timeout
        self.link = LinkStats()
        self.connected = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._timed_out = False

    def start(self) -> _Reader:
        self._thread.start()
        return self

    def close(self, join_timeout: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(join_timeout)

    def __enter__(self) -> _Reader:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def stats(self) -> dict[str, Any]:
        return {**self.decoder.stats.to_dict(), **self.link.to_dict(), 'connected': self.connected.is_set()}

    def _deliver(self, items: Sequence[Any]) -> None:
        for item in items:
            try:
                self.on_item(item)
            except Exception:  # a consumer's bug must not kill the reader; it is counted
                self.link.handler_errors += 1

    def _got(self, data: bytes) -> None:
        self.link.last_rx = time.monotonic()
        self._timed_out = False
        self._deliver(self.decoder.feed(data))

    def _idle(self) -> None:
        last = self.link.last_rx
        if last is not None and not self._timed_out and time.monotonic() - last > self.timeout:
            self._timed_out = True
            self.link.timeouts += 1
            self._deliver(self.decoder.flush())

    def _run(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


class SerialReader(_Reader):
    """A serial device (``port`` may be a udev symlink such as /dev/IMU) read by one thread, reopened on loss."""

    def __init__(
        self,
        port: str,
        decoder: StreamDecoder,
        on_item: Callable[[Any], None] | None = None,
        baud: int = 115200,
        timeout: float = 0.5,
        reconnect_interval: float = 0.2,
        poll: float = 0.05,
        write_timeout: float = 0.01,
    ) -> None:
        super().__init__(decoder, on_item, timeout, f'serial-{port}')
        self.port = port
        self.baud = baud
        self.reconnect_interval = reconnect_interval
        self.poll = poll
        self.write_timeout = write_timeout
        self._serial: serial.Serial | None = None
        self._write_lock = threading.Lock()
        self._down_said = False  # the port's absence was logged once; later retries go to DEBUG

    def write(self, data: bytes) -> bool:
        """Send bytes (commands, RS-485 frames); False when the port is down or the write timed out.

        The bytes are handed to the OS without waiting for their transmission (no tcdrain), so a caller in the
        control loop waits at most ``write_timeout`` and only when the OS buffer is full (a stuck device).
        """
        with self._write_lock:
            ser = self._serial
            if ser is None:
                self.link.write_failures += 1
                return False
            try:
                n = ser.write(data)
            except (serial.SerialException, serial.SerialTimeoutException, OSError, TypeError, AttributeError):
                self.link.write_failures += 1
                return False
            if n != len(data):
                self.link.write_failures += 1
                return False
            self.link.writes += 1
            return True

    def _open(self) -> serial.Serial | None:
        try:
            ser = serial.Serial(self.port, self.baud, timeout=self.poll, write_timeout=self.write_timeout)
        except (serial.SerialException, OSError, ValueError) as exc:
            code = getattr(exc, 'errno', None)  # a ValueError (bad settings) has none
            reason = os.strerror(code) if code else str(exc)
            if self._down_said:
                log.debug('serial port %s still unavailable (%s)', self.port, reason)
            else:
                self._down_said = True
                log.warning(
                    'serial port %s unavailable (%s); retrying every %g s', self.port, reason, self.reconnect_interval
                )
            return None
        if self._down_said:
            log.info('serial port %s open', self.port)
            self._down_said = False
        self.link.opens += 1
        return ser

    def _drop(self) -> None:
        ser, self._serial = self._serial, None
        self.connected.clear()
        self.link.disconnects += 1
        log.warning('serial port %s lost; reopening every %g s', self.port, self.reconnect_interval)
        self._down_said = True
        self._deliver(self.decoder.flush())
        if ser is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                ser.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._serial is None:
                ser = self._open()
                if ser is None:
                    self._stop.wait(self.reconnect_interval)
                    continue
                with self._write_lock:
                    self._serial = ser
                self.connected.set()
            ser = self._serial
            try:
                data = ser.read(ser.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError, AttributeError):
                self.link.read_errors += 1
                self._drop()
                continue
            if data:
                self._got(data)
            else:
                self._idle()
        if self._serial is not None:
            self._serial.close()
            self._serial = None
            self.connected.clear()


class UdpReader(_Reader):
    """Datagrams on ``bind`` (host, port); each datagram is fed whole, then flushed (datagram = frame boundary).

    A UDP socket takes datagrams from anyone on the network: only those from ``sender`` (the device's host, by
    default SONIA's PathFinder at ``DVL_HOST``) are decoded; the others are dropped and counted
    (``foreign_datagrams``, the first one logged with its source). ``sender=None`` accepts every source.
    """

    def __init__(
        self,
        bind: tuple[str, int],
        decoder: StreamDecoder,
        on_item: Callable[[Any], None] | None = None,
        timeout: float = 0.5,
        poll: float = 0.05,
        sender: str | None = DVL_HOST,
    ) -> None:
        super().__init__(decoder, on_item, timeout, f'udp-{bind[0]}:{bind[1]}')
        self.sender = None if sender is None else _resolve(sender)
        self.foreign_datagrams = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise LinkError(f'cannot bind UDP {bind[0]}:{bind[1]}: {exc}') from None
        self.sock.settimeout(poll)
        self.address = self.sock.getsockname()
        self.connected.set()

    def stats(self) -> dict[str, Any]:
        return {**super().stats(), 'foreign_datagrams': self.foreign_datagrams}

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    data, source = self.sock.recvfrom(65535)
                except TimeoutError:
                    self._idle()
                    continue
                except OSError:
                    self.link.read_errors += 1
                    self._stop.wait(0.05)
                    continue
                if self.sender is not None and source[0] != self.sender:
                    if not self.foreign_datagrams:
                        log.warning(
                            'UDP %s:%d: dropping datagrams from %s:%d (only %s is accepted)',
                            *self.address[:2], *source[:2], self.sender,
                        )  # fmt: skip
                    self.foreign_datagrams += 1
                    continue
                self._got(data)
                self._deliver(self.decoder.flush())
        finally:
            self.sock.close()
            self.connected.clear()


def _resolve(host: str) -> str:
    """The IPv4 address datagrams from ``host`` carry as their source."""
    try:
        return socket.gethostbyname(host)
    except OSError as exc:
        raise LinkError(f'cannot resolve the UDP sender {host!r}: {exc}') from None


class TcpCommander:
    """The DVL's TCP command port: connects on demand, sends CR-terminated commands, collects the replies."""

    def __init__(self, address: tuple[str, int], connect_timeout: float = 1.0) -> None:
        self.address = address
        self.connect_timeout = connect_timeout
        self.link = LinkStats()
        self._sock: socket.socket | None = None
        self._replies = bytearray()

    def _connect(self) -> socket.socket | None:
        if self._sock is not None and not self._alive(self._sock):
            self._lost()
        if self._sock is None:
            try:
                self._sock = socket.create_connection(self.address, timeout=self.connect_timeout)
            except OSError:
                return None
            self.link.opens += 1
        return self._sock

    def _alive(self, sock: socket.socket) -> bool:
        # A peer that closed makes the socket readable with EOF; sendall() would still "succeed" once.
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            if not readable:
                return True
            chunk = sock.recv(4096)
        except OSError:
            return False
        if not chunk:
            return False
        self._replies += chunk
        return True

    def send(self, command: bytes) -> bool:
        """Send one command (b'CS\\r'); reconnects once if the connection was lost. False when it cannot."""
        for _ in range(2):
            sock = self._connect()
            if sock is None:
                break
            try:
                sock.sendall(command)
                self.link.writes += 1
                return True
            except OSError:
                self._lost()
        self.link.write_failures += 1
        return False

    def send_script(self, commands: Sequence[bytes], reply_wait: float = 0.0) -> int:
        """Send commands in order (waiting ``reply_wait`` s for each reply); returns how many were sent."""
        sent = 0
        for c in commands:
            if not self.send(c):
                break
            sent += 1
            if reply_wait:
                self.read_replies(reply_wait)
        return sent

    def read_replies(self, wait: float = 0.1) -> bytes:
        """Whatever the DVL answered within ``wait`` seconds (accumulated)."""
        sock = self._connect()
        if sock is not None:
            sock.settimeout(wait)
            try:
                chunk = sock.recv(4096)
                if chunk:
                    self._replies += chunk
                else:
                    self._lost()
            except TimeoutError:
                pass
            except OSError:
                self._lost()
        out = bytes(self._replies)
        self._replies.clear()
        return out

    def _lost(self) -> None:
        self._close_socket()
        self.link.disconnects += 1

    def _close_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def close(self) -> None:
        self._close_socket()
