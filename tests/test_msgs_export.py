"""`python -m proc_control msgs --out DIR`: the real rostopic, rospy and genpy load the written packages with
PYTHONPATH=DIR, md5-identical and byte-identical to the project's types; the catkin packages parse with catkin_pkg."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import RosMaster, wait_for
from proc_control.messages import default_types
from proc_control.messages.export import CATKIN_DIR, python_package_files, write_message_packages
from proc_control.messages.topics import TopicMap
from proc_control.messages.types import shipped_definitions
from proc_control.ros1 import Ros1Node

TYPES = default_types()
TOPICS = TopicMap.default()
SHIPPED = sorted(n.replace('/msg/', '/') for n in shipped_definitions())


@pytest.fixture(scope='module')
def msgs_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('msgs')
    write_message_packages(TYPES, out)
    return out


def _peer_env(env: dict[str, str], msgs: Path) -> dict[str, str]:
    return {**env, 'PYTHONPATH': str(msgs)}


def _sample(typename: str, salt: int = 1, types: Any = TYPES) -> Any:
    """A message of ``typename`` with every field set to a value other than its default (two-element sequences)."""
    _, fields = types.store.fielddefs[types.cls(typename).__msgtype__]
    values = {}
    for i, (name, (kind, detail)) in enumerate(fields, start=salt):
        values[name] = _value(int(kind), detail, i, types)
    return types.new(typename, **values)


_NP = {
    'float64': np.float64,
    'float32': np.float32,
    'uint8': np.uint8,
    'int8': np.int8,
    'uint16': np.uint16,
    'int16': np.int16,
}


def _value(kind: int, detail: Any, i: int, types: Any = TYPES) -> Any:
    if kind == 1:
        base = detail[0]
        if base == 'string':
            return f'café-{i}'
        if base == 'bool':
            return i % 2 == 1
        if base.startswith('float'):
            return i + 0.25
        return -i if base.startswith('int') else i
    if kind == 2:
        if detail.startswith('builtin_interfaces/'):
            return types.new(detail, sec=1_700_000_000 + i, nanosec=1000 * i)
        return _sample(detail, i, types)
    inner, count = detail
    inner_kind, inner_detail = int(inner[0]), inner[1]
    items = [_value(inner_kind, inner_detail, i + k, types) for k in range(count or 2)]
    if inner_kind == 1 and inner_detail[0] == 'bool':
        return np.array([True, False])
    if inner_kind == 1 and inner_detail[0] in _NP:
        return np.array(items, dtype=_NP[inner_detail[0]])
    return items


_LOAD = r"""
import io, json, sys, importlib
import genpy.dynamic
req = json.load(sys.stdin)
out = {}
for name, case in req.items():
    pkg, short = name.split('/')
    cls = getattr(importlib.import_module(pkg + '.msg'), short)
    ref = genpy.dynamic.generate_dynamic(name, case['full'])[name]  # genpy's own generator, as reference
    data = bytes.fromhex(case['hex'])
    msg = cls().deserialize(data)
    b = io.BytesIO(); msg.serialize(b)
    r = io.BytesIO(); ref().deserialize(data).serialize(r)
    d = io.BytesIO(); cls().serialize(d)
    rd = io.BytesIO(); ref().serialize(rd)
    out[name] = {
        'module': importlib.import_module(pkg).__file__, 'md5': cls._md5sum, 'type': cls._type,
        'ref_md5': ref._md5sum, 'slots': list(cls.__slots__), 'slot_types': list(cls._slot_types),
        'ref_slot_types': list(ref._slot_types), 'again': b.getvalue().hex(), 'ref_again': r.getvalue().hex(),
        'default': d.getvalue().hex(), 'ref_default': rd.getvalue().hex(),
        'header': cls._has_header, 'ref_header': ref._has_header, 'text': str(msg) == str(ref().deserialize(data)),
    }
json.dump(out, sys.stdout)
"""


def test_real_genpy_loads_every_type_md5_and_byte_identical(ros1: str, msgs_dir: Path) -> None:
    req = {}
    for name in SHIPPED:
        req[name] = {'full': TYPES.definition(name), 'hex': TYPES.serialize(_sample(name)).hex()}
    env = {**os.environ, 'PYTHONPATH': str(msgs_dir)}
    proc = subprocess.run(
        [ros1, '-c', _LOAD], input=json.dumps(req), env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout)
    assert sorted(got) == SHIPPED
    for name, r in got.items():
        assert r['module'].startswith(str(msgs_dir)), name
        assert r['md5'] == TYPES.md5sum(name) == r['ref_md5'], name
        assert r['type'] == name
        assert r['slot_types'] == r['ref_slot_types'], name
        assert r['again'] == req[name]['hex'] == r['ref_again'], name  # decode + encode: the very same bytes
        assert r['default'] == r['ref_default'] == TYPES.serialize(TYPES.new(name)).hex(), name
        assert r['header'] == r['ref_header'] and r['text'], name


def test_rostopic_echo_decodes_mpc_info_from_our_transport(rosmaster: RosMaster, msgs_dir: Path) -> None:
    node = Ros1Node('proc_control', TYPES, env=rosmaster.env)
    try:
        spec = TOPICS['controller_info']
        pub = node.advertise(spec.name, spec.typename, latched=True)
        node.start()
        gains = TYPES.new(
            'sonia_common/MpcGains', OV=np.array([70.0, 60.5]), MV=np.array([0.2]), max_thrust=30.0, min_thrust=-25.0
        )
        info = TYPES.new(
            'sonia_common/MpcInfo',
            is_mpc_alive=True,
            thrusters_status=np.array([True, False, True]),
            mpc_status=-3,
            mpc_mode=19,
            currentGains=gains,
        )
        pub.publish(info)
        echo = subprocess.run(
            ['rostopic', 'echo', '-n', '1', spec.name],
            env=_peer_env(rosmaster.env, msgs_dir),
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
    finally:
        node.close()
    assert echo.returncode == 0, echo.stderr
    doc = yaml.safe_load(echo.stdout.split('---')[0])
    assert doc['is_mpc_alive'] is True and doc['target_reached'] is False
    assert doc['thrusters_status'] == [True, False, True]
    assert doc['mpc_status'] == -3 and doc['mpc_mode'] == 19
    assert doc['currentGains'] == {'OV': [70.0, 60.5], 'MV': [0.2], 'MVR': [], 'max_thrust': 30.0, 'min_thrust': -25.0}


def test_without_the_packages_rostopic_cannot_load_the_type(rosmaster: RosMaster) -> None:
    """The failure the msgs command removes (rostopic has no sonia_common of its own)."""
    proc = subprocess.run(
        ['rostopic', 'pub', '-1', '/x', 'sonia_common/AddPose', '{}'],
        env=rosmaster.env,
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert proc.returncode != 0 and 'sonia_common/AddPose' in proc.stderr


def test_rostopic_pub_of_an_add_pose_reaches_our_side(rosmaster: RosMaster, msgs_dir: Path) -> None:
    got: list[Any] = []
    node = Ros1Node('proc_control', TYPES, env=rosmaster.env)
    try:
        spec = TOPICS['add_pose']
        node.subscribe(spec.name, spec.typename, got.append)
        node.start()
        pose = '{position: {x: 1.5, y: -2.0, z: 3.0}, orientation: {z: 90.0}, frame: 1, speed: 2, fine: 0.5, '
        pose += 'rotation: true}'
        pub = subprocess.Popen(
            ['rostopic', 'pub', '-r', '5', spec.name, 'sonia_common/AddPose', pose],
            env=_peer_env(rosmaster.env, msgs_dir),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            arrived = wait_for(lambda: got or pub.poll() is not None, timeout=30)
        finally:
            pub.terminate()
            _, err = pub.communicate(timeout=10)
    finally:
        node.close()
    assert arrived and got, err
    msg = got[0]
    assert (msg.position.x, msg.position.y, msg.position.z) == (1.5, -2.0, 3.0)
    assert (msg.orientation.x, msg.orientation.y, msg.orientation.z) == (0.0, 0.0, 90.0)
    assert (msg.frame, msg.speed, msg.fine, msg.rotation) == (1, 2, 0.5, True)


def test_catkin_packages_parse_and_hold_the_shipped_definitions(ros1: str, msgs_dir: Path) -> None:
    src = msgs_dir / CATKIN_DIR / 'src'
    check = r"""
import json, sys
from catkin_pkg.package import parse_package
out = {}
for path in sys.argv[1:]:
    p = parse_package(path)
    p.validate()
    out[p.name] = {'depends': sorted(d.name for d in p.build_depends + p.exec_depends),
                   'buildtool': [d.name for d in p.buildtool_depends]}
print(json.dumps(out))
"""
    paths = [str(p) for p in sorted(src.iterdir())]
    proc = subprocess.run([ros1, '-c', check, *paths], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    pkgs = json.loads(proc.stdout)
    assert pkgs['sonia_common']['depends'] == [
        'geometry_msgs',
        'geometry_msgs',
        'message_generation',
        'message_runtime',
        'std_msgs',
        'std_msgs',
    ]
    assert pkgs['gazebo_msgs']['buildtool'] == ['catkin']
    for name, text in shipped_definitions().items():
        pkg, _, short = name.split('/')
        assert (src / pkg / 'msg' / f'{short}.msg').read_text() == text
        assert f'  {short}.msg\n' in (src / pkg / 'CMakeLists.txt').read_text()


def test_cli_writes_the_packages_and_refuses_a_file_as_out(python: str, tmp_path: Path) -> None:
    out = tmp_path / 'msgs'
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'msgs', '--out', str(out), '--package', 'sonia_common', '--json'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report['md5sums']['sonia_common/MpcInfo'] == TYPES.md5sum('sonia_common/MpcInfo')
    assert 'gazebo_msgs/ModelState' not in report['md5sums'] and not (out / 'gazebo_msgs').exists()
    assert (out / 'sonia_common' / 'msg' / '_AddPose.py').is_file()
    # a second run replaces the packages whole, with nothing left over beside them
    first = (out / 'sonia_common' / 'msg' / '_MpcInfo.py').read_text()
    again = subprocess.run([python, '-m', 'proc_control', 'msgs', '--out', str(out)], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert (out / 'sonia_common' / 'msg' / '_MpcInfo.py').read_text() == first
    assert sorted(p.name for p in out.iterdir()) == [CATKIN_DIR, 'gazebo_msgs', 'sonia_common']
    blocked = tmp_path / 'a_file'
    blocked.write_text('x')
    bad = subprocess.run([python, '-m', 'proc_control', 'msgs', '--out', str(blocked)], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith(f'proc_control msgs: --out {blocked}:')
    assert 'Traceback' not in bad.stderr and blocked.read_text() == 'x'


def test_writing_the_packages_needs_no_ros(python: str) -> None:
    """The generator is plain text: importing it pulls in neither genpy nor rospy (the project never needs ROS)."""
    code = 'import sys, proc_control.cmd_msgs; print([m for m in ("genpy", "rospy", "genmsg") if m in sys.modules])'
    proc = subprocess.run([python, '-c', code], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == '[]'


def test_rosbag_check_and_rostopic_read_a_recording_with_sonia_types(ros1: str, msgs_dir: Path, tmp_path: Path) -> None:
    from test_recording import _record

    bag = tmp_path / 'rec.bag'
    _record(bag, 'none')
    env = {**os.environ, 'PYTHONPATH': str(msgs_dir)}
    check = subprocess.run(['rosbag', 'check', str(bag)], env=env, capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stderr
    assert 'sonia_common' not in check.stdout  # without the packages: "sonia_common/BodyVelocityDVL ... rules missing"
    topic = TOPICS['dvl'].name
    echo = subprocess.run(
        ['rostopic', 'echo', '-b', str(bag), '-n', '2', topic], env=env, capture_output=True, text=True, timeout=60
    )
    assert echo.returncode == 0, echo.stderr
    docs = [yaml.safe_load(d) for d in echo.stdout.split('---') if d.strip()]
    assert [(d['xVelBtm'], d['velocity1']) for d in docs] == [(0.0, 0.0), (0.5, 5.0)]


# every kind of field the generator knows, beyond what sonia_common uses
WEIRD = """string[] names
time[] stamps
duration d
float64[3] v
uint8[4] raw
int16[] shorts
char c
byte b
geometry_msgs/Point[2] pts
std_msgs/Header header
int32 K=7
string S=hello
"""


def test_every_field_kind_matches_genpy(ros1: str, tmp_path: Path) -> None:
    types = TYPES.with_definitions({'sonia_test/Weird': WEIRD})
    for rel, text in python_package_files(types, ['sonia_test/Weird']).items():
        path = tmp_path / 'sonia_test' / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    req = {'sonia_test/Weird': {'full': types.definition('sonia_test/Weird'), 'hex': ''}}
    req['sonia_test/Weird']['hex'] = types.serialize(_sample('sonia_test/Weird', types=types)).hex()
    env = {**os.environ, 'PYTHONPATH': str(tmp_path)}
    proc = subprocess.run(
        [ros1, '-c', _LOAD], input=json.dumps(req), env=env, capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)['sonia_test/Weird']
    assert r['md5'] == types.md5sum('sonia_test/Weird') == r['ref_md5']
    assert r['slot_types'] == r['ref_slot_types']
    assert r['again'] == req['sonia_test/Weird']['hex'] == r['ref_again']
    assert r['default'] == r['ref_default'] and r['text'] and r['header'] == r['ref_header']
    consts = subprocess.run(
        [ros1, '-c', 'from sonia_test.msg import Weird; print(Weird.K, Weird.S)'],
        env=env,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert consts.stdout.split() == ['7', 'hello'], consts.stderr
