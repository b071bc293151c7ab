"""ROS 1 (de)serialisers generated per message type: rosbags' objects and bytes, faster.

rosbags reads and writes field by field; on the hot paths (TCPROS readers and publishers, bag replay, info and
every recording) the per-message cost is that codec. Here a type's layout is flattened once into its leaves
(numbers, strings, numeric arrays, nested messages), and consecutive fixed-size leaves — across nested messages —
are read or written with one ``struct`` call.

Decoding: numeric arrays are ``np.frombuffer`` views of the input (read-only, as rosbags gives them) and the
nested objects are built bottom-up with the typestore's classes. The generated function raises ValueError or
struct.error on bytes that do not match the definition (too short, too long, invalid UTF-8). Arrays of strings or
of messages and rosbags' placeholder of empty messages keep rosbags' decoder (``compile_decoder`` returns None).

Encoding: numeric arrays must be C-contiguous 1-D arrays of exactly the field's dtype (and length); any value the
generated code does not take as it is goes to rosbags' encoder, so the bytes and the refusals stay rosbags'.

tests/test_messages.py checks both against rosbags on random messages of every known type.
"""

from __future__ import annotations

import keyword
import struct
from collections.abc import Callable
from typing import Any

import numpy as np

# genpy's struct codes per ROS 1 base type (char is uint8, byte is int8, bool one byte); msgs export writes them
STRUCT_CODES = {
    'bool': 'B',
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
# ROS 1 base types: struct format (genpy's codes, but bool as '?': rosbags gives a Python bool) and numpy dtype
_FORMATS = {**STRUCT_CODES, 'bool': '?'}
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


class _Source:
    """The generated function's lines and its constants, named by a counter (shared by decoder and encoder)."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.lines: list[str] = []
        self.consts: dict[str, Any] = {}
        self.n = 0

    def var(self, prefix: str) -> str:
        self.n += 1
        return f'{prefix}{self.n}'

    def const(self, prefix: str, value: Any) -> str:
        name = self.var(prefix)
        self.consts[name] = value
        return name


class _Emitter(_Source):
    """Emits the statements of one decoder: runs of fixed-size leaves read by one ``struct`` call, then the objects."""

    def __init__(self, store: Any) -> None:
        super().__init__(store)
        self.run: list[tuple[str, str, Any]] = []  # pending fixed-size leaves: (var, kind, detail)
        self.objects: list[tuple[str, str]] = []  # (variable, constructor call), children before their parents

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
        for _, (kind, detail) in fields:
            args.append(self.field(int(kind), detail))  # positional: the class's fields are in this order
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


class _Encoder(_Source):
    """Emits the statements of one encoder: fixed-size leaves (scalars and checked numeric arrays) packed by one
    ``struct`` call per run, strings and sequences between the runs."""

    def __init__(self, store: Any) -> None:
        super().__init__(store)
        self.fmt = '<'
        self.values: list[str] = []

    def flush(self) -> None:
        if self.values:
            st = self.const('S', struct.Struct(self.fmt))
            self.lines.append(f'parts.append({st}.pack({", ".join(self.values)}))')
        self.fmt, self.values = '<', []

    def array(self, expr: str, dtype: np.dtype, count: int | None) -> str:
        """A variable holding the bytes of the numeric array ``expr``; anything but a C-contiguous 1-D array of
        exactly this dtype (and length, when fixed) goes to rosbags' encoder (which converts or refuses it)."""
        a, dt = self.var('a'), self.const('D', dtype)
        shape = f' or {a}.shape != ({count},)' if count is not None else f' or {a}.ndim != 1'
        self.lines += [
            f'{a} = {expr}',
            f'if type({a}) is not ndarray or {a}.dtype != {dt}{shape} or not {a}.flags.c_contiguous:',
            '    raise _Fallback',
        ]
        return a

    def message(self, typename: str, expr: str) -> None:
        _, fields = self.store.fielddefs[typename]
        if any(fname == 'structure_needs_at_least_one_member' for fname, _ in fields):
            raise _UnsupportedError('empty message')
        if not fields:
            return
        if any(keyword.iskeyword(fname) or not fname.isidentifier() for fname, _ in fields):
            # rosbags' class renames such a field (from -> from_): its own encoder knows how
            raise _UnsupportedError('a field name that is not a Python identifier')
        obj = self.var('m')
        self.lines.append(f'{obj} = {expr}')
        for fname, (kind, detail) in fields:
            self.field(int(kind), detail, f'{obj}.{fname}')

    def field(self, kind: int, detail: Any, expr: str) -> None:
        if kind == _NAME:
            self.message(detail, expr)
            return
        if kind == _BASE:
            base = detail[0]
            if base == 'string':
                self.flush()
                s = self.var('s')
                self.lines += [f'{s} = {expr}.encode()', f'parts.append(U32.pack(len({s})))', f'parts.append({s})']
                return
            if base not in _FORMATS:
                raise _UnsupportedError(base)
            self.fmt += _FORMATS[base]
            self.values.append(expr)
            return
        (inner_kind, inner), count = detail
        if int(inner_kind) == _NAME or (int(inner_kind) == _BASE and inner[0] == 'string'):
            self.items(kind, int(inner_kind), inner, int(count), expr)
            return
        if int(inner_kind) != _BASE or inner[0] not in _DTYPES:
            raise _UnsupportedError(f'array of {inner}')
        dtype = _DTYPES[inner[0]]
        if kind == _ARRAY:
            a = self.array(expr, dtype, int(count))
            self.fmt += f'{dtype.itemsize * int(count)}s'
            self.values.append(f'{a}.tobytes()')
            return
        self.flush()
        a = self.array(expr, dtype, None)
        self.lines += [f'parts.append(U32.pack(len({a})))', f'parts.append({a}.tobytes())']

    def items(self, kind: int, inner_kind: int, inner: Any, count: int, expr: str) -> None:
        """An array or sequence of strings or messages: one loop (a message item by its own generated encoder)."""
        self.flush()
        seq, item = self.var('q'), self.var('i')
        self.lines.append(f'{seq} = {expr}')
        if kind == _ARRAY:
            self.lines += [f'if len({seq}) != {count}:', '    raise _Fallback']
        else:
            self.lines.append(f'parts.append(U32.pack(len({seq})))')
        self.lines.append(f'for {item} in {seq}:')
        if inner_kind == _NAME:
            sub = _fast_encoder(self.store, inner)
            if sub is None:
                raise _UnsupportedError(f'array of {inner}')
            self.lines.append(f'    parts.append({self.const("E", sub)}({item}))')
        else:
            b = self.var('s')
            self.lines += [f'    {b} = {item}.encode()', f'    parts += (U32.pack(len({b})), {b})']


class _Fallback(Exception):  # noqa: N818  # not an error: the value is left to rosbags' encoder
    pass


def _fast_encoder(store: Any, typename: str) -> Callable[[Any], bytes] | None:
    """The generated ``message -> bytes`` of ``typename`` without the fallback (raises on any value it does not
    take as it is), or None when the type has a field kind left to rosbags."""
    em = _Encoder(store)
    try:
        em.message(typename, 'message')
    except _UnsupportedError:
        return None
    em.flush()
    body = [
        'def encode_fast(message):',
        '    parts = []',
        *(f'    {line}' for line in em.lines),
        "    return b''.join(parts)",
    ]
    namespace: dict[str, Any] = {'ndarray': np.ndarray, 'U32': struct.Struct('<I'), '_Fallback': _Fallback, **em.consts}
    source = '\n'.join(body)
    exec(compile(source, f'<ros1 encoder {typename}>', 'exec'), namespace)
    namespace['encode_fast'].source = source  # for reading what was generated
    encoder: Callable[[Any], bytes] = namespace['encode_fast']
    return encoder


def compile_encoder(store: Any, typename: str) -> Callable[[Any], bytes] | None:
    """A function ``message -> bytes`` equal to ``bytes(store.serialize_ros1(message, typename))``, or None when
    the type has a field kind left to rosbags. A value the generated code does not take as it is (another array
    dtype or shape, a wrong type, a number out of range) is encoded by rosbags instead, which converts or refuses
    it as it always did: the bytes, and the errors, are rosbags'."""
    fast = _fast_encoder(store, typename)
    if fast is None:
        return None

    def encode(message: Any) -> bytes:
        try:
            return fast(message)
        except Exception:
            return bytes(store.serialize_ros1(message, typename))

    return encode
