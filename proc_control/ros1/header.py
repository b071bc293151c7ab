"""TCPROS connection headers and message framing (wiki.ros.org/ROS/Connection Header, ROS/TCPROS).

A header is a 4-byte little-endian length followed by fields, each a 4-byte length and ``key=value`` bytes.
A message frame is a 4-byte little-endian length followed by the serialised message.
"""

from __future__ import annotations

import socket
import struct

from proc_control.ros1.errors import HeaderError

_LEN = struct.Struct('<I')
MAX_HEADER = 1 << 20  # a real header is a few kB (message_definition); refuse absurd lengths from garbage peers


def encode_header(fields: dict[str, str]) -> bytes:
    """``{'callerid': '/n', ...}`` -> wire bytes including the leading total length."""
    parts = []
    for key, value in fields.items():
        item = f'{key}={value}'.encode()
        parts.append(_LEN.pack(len(item)) + item)
    body = b''.join(parts)
    return _LEN.pack(len(body)) + body


def decode_header(body: bytes) -> dict[str, str]:
    """Header body (without the leading total length) -> fields; HeaderError naming what is wrong."""
    fields: dict[str, str] = {}
    pos = 0
    while pos < len(body):
        if pos + 4 > len(body):
            raise HeaderError(f'connection header truncated at byte {pos} of {len(body)}')
        (size,) = _LEN.unpack_from(body, pos)
        pos += 4
        if pos + size > len(body):
            raise HeaderError(f'connection header field at byte {pos} claims {size} bytes, only {len(body) - pos} left')
        item = body[pos : pos + size].decode('utf-8', errors='replace')
        pos += size
        key, sep, value = item.partition('=')
        if not sep:
            raise HeaderError(f'connection header field {item[:40]!r} has no "="')
        fields[key] = value
    return fields


def recv_exact(sock: socket.socket, size: int) -> bytes:
    """Exactly ``size`` bytes or HeaderError when the peer closes first."""
    buf = bytearray()
    while len(buf) < size:
        chunk = sock.recv(size - len(buf))
        if not chunk:
            raise HeaderError(f'peer closed the connection after {len(buf)} of {size} bytes')
        buf += chunk
    return bytes(buf)


def read_header(sock: socket.socket) -> dict[str, str]:
    (size,) = _LEN.unpack(recv_exact(sock, 4))
    if size > MAX_HEADER:
        raise HeaderError(f'connection header of {size} bytes refused (limit {MAX_HEADER})')
    return decode_header(recv_exact(sock, size))


def frame(payload: bytes) -> bytes:
    return _LEN.pack(len(payload)) + payload


def split_frames(buf: bytearray) -> tuple[list[bytes], int]:
    """Complete frames at the start of ``buf`` and how many bytes they used (the caller trims)."""
    out: list[bytes] = []
    append, unpack = out.append, _LEN.unpack_from  # bound once: this runs per frame on every subscription
    pos = 0
    end = len(buf) - 4
    with memoryview(buf) as view:  # one copy per frame (a bytearray slice would be a second); released for del
        while pos <= end:
            start = pos + 4
            stop = start + unpack(buf, pos)[0]
            if stop > end + 4:
                break
            append(view[start:stop].tobytes())
            pos = stop
    return out, pos
