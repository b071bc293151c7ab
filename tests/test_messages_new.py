"""MessageTypes.new: the generated constructors build what the plan builds, with fresh defaults and the same errors."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from proc_control.messages import MessageError, default_types
from proc_control.messages.types import MessageTypes

TYPES = default_types()
ALL = sorted(TYPES.store.fielddefs)


def _same(a: Any, b: Any) -> bool:
    """Same class and equal values all the way down (arrays: same dtype and elements)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and bool(np.array_equal(a, b))
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if dataclasses.is_dataclass(a):
        return all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return bool(a == b)


def _mutable_parts(msg: Any) -> list[Any]:
    """Every list, array and nested message inside ``msg`` (itself included)."""
    out = [msg]
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if dataclasses.is_dataclass(v):
            out += _mutable_parts(v)
        elif isinstance(v, list):
            out.append(v)
            for x in v:
                if dataclasses.is_dataclass(x):
                    out += _mutable_parts(x)
        elif isinstance(v, np.ndarray):
            out.append(v)
    return out


def test_every_type_is_built_as_the_plan_builds_it() -> None:
    assert len(ALL) > 150
    for name in ALL:
        made = TYPES.new(name)
        assert _same(made, TYPES._new_from_plan(name)), name
        assert made.__msgtype__ == name
        # every field given: each value is the object passed, in its place
        given = {f: object() for f, _ in TYPES.store.fielddefs[name][1]}
        full = TYPES.new(name, **given)
        assert all(getattr(full, f) is v for f, v in given.items()), name


def test_hot_path_messages_equal_the_plan_path() -> None:
    stamp = TYPES.new('builtin_interfaces/Time', sec=3, nanosec=4)
    cases: list[tuple[str, dict[str, Any]]] = [
        ('std_msgs/Header', {'seq': 1, 'stamp': stamp, 'frame_id': 'odom'}),
        ('std_msgs/Header', {'seq': 2}),
        ('std_msgs/Bool', {'data': True}),
        ('std_msgs/Float32', {'data': 1.5}),
        ('std_msgs/Float64MultiArray', {'data': np.arange(8.0)}),
        ('std_msgs/UInt16MultiArray', {'data': np.arange(8, dtype=np.uint16)}),
        ('std_msgs/msg/MultiArrayLayout', {}),
        ('geometry_msgs/Vector3', {'x': 1.0, 'z': 3.0}),
        ('sonia_common/MpcGains', {'OV': np.ones(12), 'max_thrust': 30.0}),
        ('sensor_msgs/Imu', {}),
    ]
    for name, kw in cases:
        assert _same(TYPES.new(name, **kw), TYPES._new_from_plan(name, **kw)), name


HOT = ['sensor_msgs/Imu', 'std_msgs/Float64MultiArray', 'nav_msgs/Odometry', 'std_msgs/Header', 'sonia_common/MpcInfo']


@pytest.mark.parametrize('name', HOT)
def test_mutable_defaults_are_made_afresh(name: str) -> None:
    a, b = TYPES.new(name), TYPES.new(name)
    shared = {id(x) for x in _mutable_parts(a)} & {id(x) for x in _mutable_parts(b)}
    assert not shared, name
    layout = TYPES.new('std_msgs/msg/MultiArrayLayout')
    layout.dim.append(TYPES.new('std_msgs/MultiArrayDimension', label='x'))
    assert TYPES.new('std_msgs/msg/MultiArrayLayout').dim == []


def test_unknown_fields_name_the_type_and_the_fields() -> None:
    with pytest.raises(MessageError, match=r'^std_msgs/Bool has no field\(s\) bogus$'):
        TYPES.new('std_msgs/Bool', bogus=1)
    with pytest.raises(MessageError, match=r'^std_msgs/Header has no field\(s\) a, zz$'):
        TYPES.new('std_msgs/msg/Header', zz=1, seq=2, a=3)
    with pytest.raises(MessageError, match=r'^std_msgs/Empty has no field\(s\) x$'):
        TYPES.new('std_msgs/Empty', x=1)


def test_a_type_error_from_a_default_is_not_called_an_unknown_field(monkeypatch: pytest.MonkeyPatch) -> None:
    fresh = MessageTypes(TYPES.store)
    real = MessageTypes._default

    def broken(self: MessageTypes, desc: tuple[Any, Any]) -> Any:
        if int(desc[0]) == 2:
            raise TypeError('made in the default')
        return real(self, desc)

    monkeypatch.setattr(MessageTypes, '_default', broken)
    with pytest.raises(TypeError, match='made in the default'):
        fresh.new('std_msgs/Header', seq=1)  # stamp's default raises
    assert fresh.new('std_msgs/Header', seq=1, stamp=None).seq == 1  # given: its default is not made


def test_keyword_field_names_are_built_without_generated_code() -> None:
    odd = 'int32 from\nfloat64[] lambda\nstd_msgs/Header import\nint8 x\n'  # rosbags takes these names
    extended = TYPES.with_definitions({'odd_msgs/Odd': odd})
    msg = extended.new('odd_msgs/Odd', x=3, **{'from': 7})  # the definition's names (rosbags' class says from_)
    assert (msg.from_, msg.x, list(msg.lambda_)) == (7, 3, [])
    assert msg.import_ is not extended.new('odd_msgs/Odd').import_
    assert _same(msg, extended._new_from_plan('odd_msgs/Odd', x=3, **{'from': 7}))
    with pytest.raises(MessageError, match=r'^odd_msgs/Odd has no field\(s\) y$'):
        extended.new('odd_msgs/Odd', y=1)


def test_keyword_field_names_go_through_the_wire_both_ways() -> None:
    # the generated encoder wrote m.from (a SyntaxError at the first serialise): such a type is left to rosbags
    odd = 'int32 from\nfloat64[] lambda\nstd_msgs/Header import\nint8 x\n'
    extended = TYPES.with_definitions({'odd_msgs/Odd': odd})
    msg = extended.new('odd_msgs/Odd', x=3, **{'from': 7, 'lambda': np.array([1.5, -2.0])})
    data = extended.serialize(msg, 'odd_msgs/Odd')
    assert data == bytes(extended.store.serialize_ros1(msg, 'odd_msgs/msg/Odd'))
    back = extended.deserialize(data, 'odd_msgs/Odd')
    assert (back.from_, back.x, back.lambda_.tolist()) == (7, 3, [1.5, -2.0])


def test_names_of_the_generated_code_are_not_used_as_parameters() -> None:
    # rosbags refuses a leading underscore today; a plan with such names (_cls, _unset, _d0) still gets the plan path
    @dataclasses.dataclass
    class Clash:
        _cls: int
        _unset: list[int]
        _d0: int

    fresh = MessageTypes(TYPES.store)
    fields = (('_cls', 0, None), ('_unset', None, list), ('_d0', 5, None))
    fresh._plans['odd_msgs/Clash'] = (Clash, frozenset({'_cls', '_unset', '_d0'}), fields)
    made = fresh.new('odd_msgs/Clash', _cls=1)
    assert (made._cls, made._unset, made._d0) == (1, [], 5)
    assert made._unset is not fresh.new('odd_msgs/Clash')._unset
    with pytest.raises(MessageError, match=r'^odd_msgs/Clash has no field\(s\) _m0$'):
        fresh.new('odd_msgs/Clash', _m0=1)


def test_fields_named_like_the_parameters_of_new() -> None:
    # new(typename, **fields) took a field named typename (or self) as its own argument: a TypeError
    odd = 'string typename\nint32 self\nint8 x\n'
    extended = TYPES.with_definitions({'odd_msgs/Named': odd})
    msg = extended.new('odd_msgs/Named', typename='sensor', self=4, x=1)
    assert (msg.typename, msg.self, msg.x) == ('sensor', 4, 1)
    assert _same(msg, extended._new_from_plan('odd_msgs/Named', typename='sensor', self=4, x=1))
    empty = extended.new('odd_msgs/Named')
    assert (empty.typename, empty.self) == ('', 0)
