"""Message types: md5sums and definitions as real genpy computes them, byte round-trips, defaults, conversions."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from proc_control.messages import (
    MessageError,
    UnknownTypeError,
    default_types,
    quat_from_ros,
    quat_to_ros,
    sec_to_stamp,
    stamp_to_sec,
)
from proc_control.messages.topics import TopicMap
from proc_control.messages.types import shipped_definitions

TYPES = default_types()
SHIPPED = sorted(n.replace('/msg/', '/') for n in shipped_definitions())
STANDARD = sorted(
    {s.typename for s in TopicMap.default() if s.typename.split('/')[0] not in ('sonia_common', 'gazebo_msgs')}
    | {'rosgraph_msgs/Log', 'std_msgs/Header', 'geometry_msgs/PoseStamped', 'sensor_msgs/Imu'}
)

_GENPY_SCRIPT = r"""
import json, sys, importlib
import genpy.dynamic
req = json.load(sys.stdin)
out = {}
for name, full in req["dynamic"].items():
    cls = genpy.dynamic.generate_dynamic(name, full)[name]
    out[name] = {"md5": cls._md5sum, "type": cls._type}
for name in req["installed"]:
    pkg, msg = name.split("/")
    cls = getattr(importlib.import_module(pkg + ".msg"), msg)
    out[name] = {"md5": cls._md5sum, "full": cls._full_text}
json.dump(out, sys.stdout)
"""


_BUILTINS = {
    'bool',
    'byte',
    'char',
    'int8',
    'uint8',
    'int16',
    'uint16',
    'int32',
    'uint32',
    'int64',
    'uint64',
    'float32',
    'float64',
    'string',
    'time',
    'duration',
}


def _strip(text: str) -> list[str]:
    """Definition lines without comments, blank lines and spacing, with package-relative names qualified.

    genpy keeps the .msg text as written ("Point position", comments); rosbags writes qualified names
    ("geometry_msgs/Point position"). Both give the same md5sum; this compares what the md5 is made of.
    """
    lines, pkg = [], ''
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        if line.startswith('MSG: '):
            pkg = line[5:].split('/')[0]
        elif not line.startswith('=') and '=' not in line:
            ftype, *rest = line.split()
            base = ftype.split('[')[0]
            if base == 'Header':
                ftype = 'std_msgs/' + ftype
            elif base not in _BUILTINS and '/' not in base and pkg:
                ftype = f'{pkg}/{ftype}'
            line = ' '.join([ftype, *rest])
        lines.append(' '.join(line.replace('=', ' = ').split()))
    return lines


@pytest.fixture(scope='module')
def genpy_answers(ros1: str) -> dict:
    req = {'dynamic': {n: TYPES.definition(n) for n in SHIPPED}, 'installed': STANDARD}
    # the first block of a full text has no MSG: line; its package is the type's own
    proc = subprocess.run(
        [ros1, '-c', _GENPY_SCRIPT], input=json.dumps(req), capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize('typename', SHIPPED)
def test_shipped_md5_equals_genpy(genpy_answers: dict, typename: str) -> None:
    assert TYPES.md5sum(typename) == genpy_answers[typename]['md5']


@pytest.mark.parametrize('typename', STANDARD)
def test_standard_md5_and_definition_equal_debian_genpy(genpy_answers: dict, typename: str) -> None:
    assert TYPES.md5sum(typename) == genpy_answers[typename]['md5']
    # genpy keeps comments in full text; the fields, constants and dependency order must be identical.
    pkg_line = f'MSG: {typename}\n'
    assert _strip(pkg_line + TYPES.definition(typename)) == _strip(pkg_line + genpy_answers[typename]['full'])


_GENPY_BYTES = r"""
import json, sys, genpy.dynamic
req = json.load(sys.stdin)
mods = genpy.dynamic.generate_dynamic("sonia_common/MpcInfo", req["full"])
info = mods["sonia_common/MpcInfo"]()
info.is_mpc_alive = True; info.target_reached = False; info.is_trajectory_done = True
info.thrusters_status = [True, False, True]; info.mpc_status = -3; info.mpc_mode = 19
info.currentGains.OV = [70.0, 60.5]; info.currentGains.MV = [0.2]; info.currentGains.MVR = []
info.currentGains.max_thrust = 30.0; info.currentGains.min_thrust = -25.0
import io; b = io.BytesIO(); info.serialize(b); print(b.getvalue().hex())
"""


def _mpc_info():
    gains = TYPES.new(
        'sonia_common/MpcGains', OV=np.array([70.0, 60.5]), MV=np.array([0.2]), max_thrust=30.0, min_thrust=-25.0
    )
    return TYPES.new(
        'sonia_common/MpcInfo',
        is_mpc_alive=True,
        is_trajectory_done=True,
        thrusters_status=np.array([True, False, True]),
        mpc_status=-3,
        mpc_mode=19,
        currentGains=gains,
    )


def test_bytes_equal_genpy_serialisation(ros1: str) -> None:
    full = TYPES.definition('sonia_common/MpcInfo')
    proc = subprocess.run(
        [ros1, '-c', _GENPY_BYTES], input=json.dumps({'full': full}), capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert TYPES.serialize(_mpc_info()).hex() == proc.stdout.strip()


@pytest.mark.parametrize('typename', SHIPPED + STANDARD)
def test_default_message_round_trips(typename: str) -> None:
    msg = TYPES.new(typename)
    data = TYPES.serialize(msg)
    back = TYPES.deserialize(data, typename)
    assert TYPES.serialize(back) == data


def test_populated_round_trip_keeps_values() -> None:
    data = TYPES.serialize(_mpc_info())
    back = TYPES.deserialize(data, 'sonia_common/MpcInfo')
    assert back.mpc_status == -3 and back.mpc_mode == 19
    assert list(back.thrusters_status) == [True, False, True]
    assert list(back.currentGains.OV) == [70.0, 60.5]
    assert back.currentGains.min_thrust == -25.0


def test_constants_of_send_rs485() -> None:
    consts = TYPES.constants('sonia_common/SendRS485Msg')
    assert consts['SLAVE_PWR_MANAGEMENT'] == 8 and consts['CMD_PWM'] == 17 and consts['SLAVE_ESC'] == 5


def test_errors_name_the_problem() -> None:
    with pytest.raises(UnknownTypeError, match='sonia_common/Nope'):
        TYPES.new('sonia_common/Nope')
    with pytest.raises(MessageError, match='no field.*bogus'):
        TYPES.new('std_msgs/Bool', bogus=1)
    with pytest.raises(MessageError, match=r'cannot deserialise 3 bytes as sensor_msgs/Imu'):
        TYPES.deserialize(b'\x01\x02\x03', 'sensor_msgs/Imu')
    with pytest.raises(UnknownTypeError, match='malformed'):
        TYPES.cls('Imu')


def test_with_definitions_adds_a_type_without_changing_the_original() -> None:
    extended = TYPES.with_definitions({'old_pkg/Legacy': 'float64 a\nint32 b\n'})
    assert extended.has('old_pkg/Legacy') and not TYPES.has('old_pkg/Legacy')
    msg = extended.new('old_pkg/Legacy', a=1.5, b=-2)
    assert extended.deserialize(extended.serialize(msg), 'old_pkg/Legacy').b == -2


def test_quaternion_conversion_is_scalar_first_inside() -> None:
    ros = TYPES.new('geometry_msgs/Quaternion', x=0.1, y=0.2, z=0.3, w=0.9)
    q = quat_from_ros(ros)
    assert q.tolist() == [0.9, 0.1, 0.2, 0.3]
    back = quat_to_ros(TYPES, q)
    assert (back.x, back.y, back.z, back.w) == (0.1, 0.2, 0.3, 0.9)


def test_stamps() -> None:
    st = sec_to_stamp(TYPES, 12.000000001)
    assert (st.sec, st.nanosec) == (12, 1)
    assert math.isclose(stamp_to_sec(st), 12.000000001)
    with pytest.raises(ValueError, match='non-negative'):
        sec_to_stamp(TYPES, -1.0)


def _random_value(rng: np.random.Generator, kind: int, detail: object) -> object:
    """A random value of a field description of rosbags' typestore (the ranges its ROS 1 serialiser accepts)."""
    store = TYPES.store
    kind = int(kind)
    if kind == 1:
        base = detail[0]  # type: ignore[index]
        if base == 'string':
            return ''.join(rng.choice(list('aé✓ z'), int(rng.integers(0, 5))))
        if base == 'bool':
            return bool(rng.integers(0, 2))
        if base.startswith('float'):
            return float(np.float32(rng.normal())) if base == 'float32' else float(rng.normal())
        info = np.iinfo({'byte': 'int8', 'char': 'uint8'}.get(base, base))
        return int(rng.integers(info.min, info.max, dtype=np.uint64 if base == 'uint64' else np.int64))
    if kind == 2:
        _, fields = store.fielddefs[detail]
        return store.types[detail](**{f: _random_value(rng, k, d) for f, (k, d) in fields})
    (inner_kind, inner), count = detail  # type: ignore[misc]
    n = count if kind == 3 else int(rng.integers(0, 4))
    if int(inner_kind) == 1 and inner[0] != 'string':
        dtype = TYPES._default((kind, detail)).dtype
        if dtype.kind == 'f':
            return rng.normal(size=n).astype(dtype)
        if dtype.kind == 'b':
            return rng.integers(0, 2, n).astype(dtype)
        return rng.integers(np.iinfo(dtype).min, np.iinfo(dtype).max, n, dtype=dtype)
    return [_random_value(rng, inner_kind, inner) for _ in range(n)]


def _same(a: object, b: object) -> bool:
    import dataclasses
    import struct

    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return (a.dtype, a.shape, a.tobytes(), a.flags.writeable) == (b.dtype, b.shape, b.tobytes(), b.flags.writeable)
    if dataclasses.is_dataclass(a):
        return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float):
        return struct.pack('<d', a) == struct.pack('<d', b)
    return a == b


def test_generated_decoders_give_rosbags_objects_and_refuse_the_same_bytes() -> None:
    """proc_control.messages.fastcodec against rosbags' deserialize_ros1, on random messages of every known type:
    the same classes, values, array dtypes and read-only views; bytes one short, one long or cut in half refused
    by both."""
    import struct

    from proc_control.messages.fastcodec import compile_decoder

    store, rng = TYPES.store, np.random.default_rng(17)
    covered = []
    for name in sorted(store.fielddefs):
        decode = compile_decoder(store, name)
        if decode is None:
            continue
        covered.append(name)
        for _ in range(3):
            raw = bytes(store.serialize_ros1(_random_value(rng, 2, name), name))
            assert _same(decode(raw), store.deserialize_ros1(raw, name)), name
            for bad in (raw[:-1], raw + b'\0', raw[: len(raw) // 2]):
                try:
                    store.deserialize_ros1(bad, name)
                    refused = False
                except Exception:
                    refused = True
                try:
                    decode(bad)
                    assert not refused, (name, bad)
                except (ValueError, struct.error, UnicodeDecodeError):
                    assert refused, (name, bad)
    assert len(covered) > 100 and {'sensor_msgs/msg/Imu', 'nav_msgs/msg/Odometry'} <= set(covered), len(covered)
    with pytest.raises(MessageError, match='cannot deserialise 3 bytes as sensor_msgs/Imu'):
        TYPES.deserialize(b'\x00\x00\x00', 'sensor_msgs/Imu')


def test_generated_encoders_give_rosbags_bytes_and_refusals() -> None:
    """fastcodec's encoders against rosbags' serialize_ros1: the same bytes for random messages of every known
    type, and for values off the fast path (other dtypes, lengths, lists, big-endian or strided arrays, ints for
    floats, bad strings) the same bytes or the same refusal."""
    import copy

    from proc_control.messages.fastcodec import compile_encoder

    store, rng = TYPES.store, np.random.default_rng(23)

    def outcome(fn: object, msg: object) -> object:
        try:
            return fn(msg)  # type: ignore[operator]
        except Exception as exc:
            return type(exc)

    covered = 0
    for name in sorted(store.fielddefs):
        encode = compile_encoder(store, name)
        if encode is None:
            continue
        covered += 1
        for _ in range(3):
            msg = _random_value(rng, 2, name)
            assert encode(msg) == bytes(store.serialize_ros1(msg, name)), name
    assert covered > 150, covered
    name = 'sensor_msgs/msg/Imu'
    encode = compile_encoder(store, name)
    odd = [
        ('orientation_covariance', np.zeros(9, np.float32)),
        ('orientation_covariance', np.zeros(8)),
        ('orientation_covariance', [0.0] * 9),
        ('orientation_covariance', np.zeros(9, '>f8') + 1.5),
        ('orientation_covariance', np.arange(18.0)[::2]),
        ('orientation', 3),
    ]
    for fname, value in odd:
        msg = TYPES.new('sensor_msgs/Imu')
        setattr(msg, fname, value)
        assert outcome(encode, msg) == outcome(lambda m: bytes(store.serialize_ros1(m, name)), msg), (fname, value)
    for part, fname, value in (('header', 'seq', -1), ('header', 'frame_id', '\udc80'),
                               ('orientation', 'x', np.float32(0.1)), ('orientation', 'x', 2)):  # fmt: skip
        msg = copy.deepcopy(TYPES.new('sensor_msgs/Imu'))
        setattr(getattr(msg, part), fname, value)
        assert outcome(encode, msg) == outcome(lambda m: bytes(store.serialize_ros1(m, name)), msg)
    with pytest.raises(MessageError, match='cannot serialise sensor_msgs/Imu'):
        TYPES.serialize(TYPES.new('std_msgs/Header'), 'sensor_msgs/Imu')
