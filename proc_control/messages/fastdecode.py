"""ROS 1 deserialisers generated per message type: the same objects as rosbags' ``deserialize_ros1``, faster.

rosbags decodes field by field; on the receive paths (TCPROS readers, bag replay and info) the per-message cost is
the decoding itself. Here a type's layout is flattened once into its leaves (numbers, strings, numeric arrays,
nested messages), consecutive fixed-size numbers — across nested messages — are read with one ``struct`` call,
numeric arrays are ``np.frombuffer`` views of the input (read-only, as rosbags gives them), and the nested
objects are built bottom-up with their classes from the typestore. A type with a field this does not cover
(arrays of strings or of messages, rosbags' placeholder of empty messages) keeps rosbags' decoder
(``compile_decoder`` returns None).

The generated function raises ValueError or struct.error on bytes that do not match the definition (too short,
too long, an invalid UTF-8 string); tests/test_messages.py checks it against rosbags on every known type.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

import numpy as np

# ROS 1 base types: struct format and numpy dtype (as rosbags maps them)
_FORMATS = {
    'bool': '?',
    'int8': 'b',
    'uint8': 'B',
    'byte': 'b',
    'char': 'B',
    'int16': 'h',
    'uint16': 'H',
    'int32': 'i',
    'uint32': 'I',
    'int64': 'q',
    'uint64': 'Q',
    'float32': 'f',
    'float64': 'd',
}
_DTYPES = {
    'bool': np.dtype('bool'),
    'int8': np.dtype('<i1'),
    'uint8': np.dtype('<u1'),
    'byte': np.dtype('<u1'),
    'char': np.dtype('<u1'),
    'int16': np.dtype('<i2'),
    'uint16': np.dtype('<u2'),
    'int32': np.dtype('<i4'),
    'uint32': np.dtype('<u4'),
    'int64': np.dtype('<i8'),
    'uint64': np.dtype('<u8'),
    'float32': np.dtype('<f4'),
    'float64': np.dtype('<f8'),
}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4


class _UnsupportedError(Exception):
    """A field kind the generator leaves to rosbags."""


class _Emitter:
    def __init__(self, store: Any) -> None:
        self.store = store
        self.lines: list[str] = []
        self.consts: dict[str, Any] = {}
        self.n = 0
        self.run: list[tuple[str, str, Any]] = []  # pending fixed-size leaves: (var, kind, detail)
        self.objects: list[tuple[str, str]] = []  # (variable, constructor call), children before their parents

    def var(self, prefix: str) -> str:
        self.n += 1
        return f'{prefix}{self.n}'

    def const(self, prefix: str, value: Any) -> str:
        name = self.var(prefix)
        self.consts[name] = value
        return name

    # a run of fixed-size leaves is read at once when something variable (or the end) comes
    def flush(self) -> None:
        if not self.run:
            return
        fmt = '<'
        offset = 0
        scalars, arrays = [], []
        for var, kind, detail in self.run:
            if kind == 'num':
                fmt += detail
                scalars.append(var)
                offset += struct.calcsize('<' + detail)
            else:  # fixed numeric array: (dtype, count)
                dtype, count = detail
                arrays.append((var, dtype, count, offset))
                fmt += f'{dtype.itemsize * count}x'
                offset += dtype.itemsize * count
        st = self.const('S', struct.Struct(fmt))
        if scalars:
            self.lines.append(f'{", ".join(scalars)}{"," if len(scalars) == 1 else ""} = {st}.unpack_from(b, pos)')
        else:
            self.lines.append(f'{st}.unpack_from(b, pos)')  # bounds check
        for var, dtype, count, off in arrays:
            dt = self.const('D', dtype)
            self.lines.append(f'{var} = frombuffer(b, {dt}, {count}, pos + {off})')
        self.lines.append(f'pos += {offset}')
        self.run = []

    def message(self, typename: str) -> str:
        """Emit the leaves of ``typename`` and its construction; returns the variable holding the object."""
        _, fields = self.store.fielddefs[typename]
        if any(fname == 'structure_needs_at_least_one_member' for fname, _ in fields):
            raise _UnsupportedError('empty message')  # rosbags' placeholder field, absent from the ROS 1 bytes
        cls = self.const('C', self.store.types[typename])
        args = []
        for fname, (kind, detail) in fields:
            args.append(f'{fname}={self.field(int(kind), detail)}')
        obj = self.var('o')
        self.objects.append((obj, f'{cls}({", ".join(args)})'))  # built once every leaf is read
        return obj

    def field(self, kind: int, detail: Any) -> str:
        if kind == _NAME:
            return self.message(detail)
        if kind == _BASE:
            base = detail[0]
            if base == 'string':
                self.flush()
                v = self.var('s')
                self.lines += [
                    '(n,) = U32.unpack_from(b, pos)',
                    'pos += 4',
                    'if pos + n > size:',
                    "    raise ValueError('string beyond the end of the message')",
                    f'{v} = b[pos : pos + n].decode()',
                    'pos += n',
                ]
                return v
            if base not in _FORMATS:
                raise _UnsupportedError(base)
            v = self.var('v')
            self.run.append((v, 'num', _FORMATS[base]))
            return v
        (inner_kind, inner), count = detail
        if int(inner_kind) != _BASE or inner[0] not in _DTYPES:
            raise _UnsupportedError(f'array of {inner}')
        dtype = _DTYPES[inner[0]]
        v = self.var('a')
        if kind == _ARRAY:
            self.run.append((v, 'array', (dtype, int(count))))
            return v
        self.flush()
        dt = self.const('D', dtype)
        self.lines += [
            '(n,) = U32.unpack_from(b, pos)',
            'pos += 4',
            f'{v} = frombuffer(b, {dt}, n, pos)',
            f'pos += n * {dtype.itemsize}',
        ]
        return v


def compile_decoder(store: Any, typename: str) -> Callable[[bytes], Any] | None:
    """A function ``bytes -> message`` equal to ``store.deserialize_ros1(data, typename)`` for a type rosbags'
    typestore ``store`` knows, or None when the type has a field kind left to rosbags."""
    em = _Emitter(store)
    try:
        root = em.message(typename)
    except _UnsupportedError:
        return None
    em.flush()
    body = [
        'def decode(b):',
        '    size = len(b)',
        '    pos = 0',
        *(f'    {line}' for line in em.lines),
        '    if pos != size:',
        "        raise ValueError(f'{size} bytes, the definition reads {pos}')",
        *(f'    {obj} = {expr}' for obj, expr in em.objects),
        f'    return {root}',
    ]
    namespace: dict[str, Any] = {'frombuffer': np.frombuffer, 'U32': struct.Struct('<I'), **em.consts}
    source = '\n'.join(body)
    exec(compile(source, f'<ros1 decoder {typename}>', 'exec'), namespace)
    namespace['decode'].source = source  # for reading what was generated
    decoder: Callable[[bytes], Any] = namespace['decode']
    return decoder
