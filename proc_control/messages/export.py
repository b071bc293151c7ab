"""The shipped message types for ROS 1's own tools: Python message packages in genpy's layout, and catkin packages.

``python -m proc_control msgs --out DIR`` writes, for each shipped package (sonia_common, gazebo_msgs):

- ``DIR/<pkg>/msg/_<Name>.py``: a class as genpy generates it (``genpy.Message`` subclass with ``_md5sum``, ``_type``,
  ``_full_text``, ``__slots__``, ``_slot_types``, ``serialize``/``deserialize``), so rostopic, rosbag and rospy load
  it with ``PYTHONPATH=DIR``. The generated code imports genpy, which ROS provides; this module does not (the
  project never needs ROS at run time): md5sums and definitions come from the project's typestore, which the tests
  check against genpy.
- ``DIR/catkin_ws/src/<pkg>/``: package.xml, CMakeLists.txt and msg/*.msg, for a catkin workspace.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any, cast

from proc_control.messages.fastcodec import STRUCT_CODES
from proc_control.messages.types import MessageTypes, ros1_name, shipped_definitions, store_name

GENERATOR = 'python -m proc_control msgs'
CATKIN_DIR = 'catkin_ws'

_TIME = {'builtin_interfaces/msg/Time': ('time', '2I'), 'builtin_interfaces/msg/Duration': ('duration', '2i')}
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_Desc = tuple[int, Any]  # a field description of rosbags' type store: (node type, detail)


class _Gen:
    """Emits one genpy-layout module; field walks are recursive so nested messages are (de)serialised inline."""

    def __init__(self, types: MessageTypes, typename: str) -> None:
        self.types = types
        self.name = store_name(typename)
        self.pkg, _, self.short = self.name.split('/')
        self.structs: set[str] = set()
        self.imports: set[str] = set()
        self.depth = 0

    # -- descriptions -----------------------------------------------------------------------------------
    def fields(self, name: str) -> list[tuple[str, _Desc]]:
        return [(f, (int(d[0]), d[1])) for f, d in self.types.store.fielddefs[name][1]]

    def slot_type(self, desc: _Desc) -> str:
        kind, detail = desc
        if kind == _BASE:
            return str(detail[0])
        if kind == _NAME:
            return _TIME[detail][0] if detail in _TIME else ros1_name(detail)
        inner, count = detail
        return f'{self.slot_type((int(inner[0]), inner[1]))}[{count if kind == _ARRAY else ""}]'

    def cls(self, name: str) -> str:
        pkg = name.split('/')[0]
        self.imports.add(pkg)
        return f'{pkg}.msg.{name.split("/")[-1]}'

    def default(self, desc: _Desc) -> str:
        kind, detail = desc
        if kind == _BASE:
            base = detail[0]
            return (
                "''" if base == 'string' else 'False' if base == 'bool' else '0.' if base.startswith('float') else '0'
            )
        if kind == _NAME:
            if detail in _TIME:
                return f'genpy.{_TIME[detail][0].capitalize()}()'
            return f'{self.cls(detail)}()'
        inner, count = detail
        inner = (int(inner[0]), inner[1])
        if inner[0] == _BASE and inner[1][0] in ('uint8', 'char'):
            return f"b'\\0' * {count}" if kind == _ARRAY else "b''"
        if kind == _SEQUENCE:
            return '[]'
        if inner[0] == _BASE:
            return f'[{self.default(inner)}] * {count}'
        return f'[{self.default(inner)} for _ in range({count})]'

    def struct(self, code: str) -> str:
        self.structs.add(code)
        return f'_struct_{code}'

    # -- serialise ----------------------------------------------------------------------------------------
    def ser(self, desc: _Desc, expr: str, out: list[str], ind: str) -> None:
        kind, detail = desc
        if kind == _BASE:
            base = detail[0]
            if base == 'string':
                out += [
                    f'{ind}_x = {expr}',
                    f"{ind}_x = _x.encode('utf-8') if isinstance(_x, str) else _x",
                    f'{ind}buff.write(_struct_I.pack(len(_x)))',
                    f'{ind}buff.write(_x)',
                ]
            else:
                out.append(f'{ind}buff.write({self.struct(STRUCT_CODES[base])}.pack({expr}))')
        elif kind == _NAME and detail in _TIME:
            out.append(f'{ind}buff.write({self.struct(_TIME[detail][1])}.pack({expr}.secs, {expr}.nsecs))')
        elif kind == _NAME:
            for fname, fdesc in self.fields(detail):
                self.ser(fdesc, f'{expr}.{fname}', out, ind)
        else:
            inner = (int(detail[0][0]), detail[0][1])
            if kind == _SEQUENCE:  # a fixed array has no length prefix
                out.append(f'{ind}buff.write(_struct_I.pack(len({expr})))')
            if inner[0] == _BASE and inner[1][0] in ('uint8', 'char'):
                out += [
                    f'{ind}_x = {expr}',
                    f'{ind}if isinstance(_x, (bytes, bytearray)):',
                    f'{ind}  buff.write(_x)',
                    f'{ind}else:',
                    f"{ind}  buff.write(struct.Struct('<%sB' % len(_x)).pack(*_x))",
                ]
            elif inner[0] == _BASE and inner[1][0] != 'string':
                code = STRUCT_CODES[inner[1][0]]
                out.append(f"{ind}buff.write(struct.Struct('<%s{code}' % len({expr})).pack(*{expr}))")
            else:
                self.depth += 1
                var = f'val{self.depth}'
                out.append(f'{ind}for {var} in {expr}:')
                self.ser(inner, var, out, ind + '  ')
                self.depth -= 1

    # -- deserialise --------------------------------------------------------------------------------------
    def take(self, size: str, out: list[str], ind: str) -> None:
        out += [f'{ind}start = end', f'{ind}end += {size}']

    def deser(self, desc: _Desc, expr: str, out: list[str], ind: str) -> None:
        kind, detail = desc
        if kind == _BASE:
            base = detail[0]
            if base == 'string':
                self.take('4', out, ind)
                out.append(f'{ind}(length,) = _struct_I.unpack(str[start:end])')
                self.take('length', out, ind)
                out.append(f"{ind}{expr} = str[start:end].decode('utf-8', 'rosmsg')")
            else:
                st = self.struct(STRUCT_CODES[base])
                self.take(f'{st}.size', out, ind)
                value = f'{st}.unpack(str[start:end])[0]'
                out.append(f'{ind}{expr} = {"bool(" + value + ")" if base == "bool" else value}')
        elif kind == _NAME and detail in _TIME:
            st = self.struct(_TIME[detail][1])
            self.take(f'{st}.size', out, ind)
            out.append(f'{ind}({expr}.secs, {expr}.nsecs) = {st}.unpack(str[start:end])')
        elif kind == _NAME:
            for fname, fdesc in self.fields(detail):
                self.deser(fdesc, f'{expr}.{fname}', out, ind)
        else:
            inner, count = detail
            inner = (int(inner[0]), inner[1])
            if kind == _SEQUENCE:
                self.take('4', out, ind)
                out.append(f'{ind}(length,) = _struct_I.unpack(str[start:end])')
                n = 'length'
            else:
                n = str(count)
            if inner[0] == _BASE and inner[1][0] in ('uint8', 'char'):
                self.take(n, out, ind)
                out.append(f'{ind}{expr} = bytes(str[start:end])')
            elif inner[0] == _BASE and inner[1][0] != 'string':
                code = STRUCT_CODES[inner[1][0]]
                out += [f"{ind}s = struct.Struct('<%s{code}' % {n})"]
                self.take('s.size', out, ind)
                value = 's.unpack(str[start:end])'
                out.append(f'{ind}{expr} = {"list(map(bool, " + value + "))" if inner[1][0] == "bool" else value}')
            else:
                self.depth += 1
                var = f'val{self.depth}'
                out += [f'{ind}{expr} = []', f'{ind}for _ in range({n}):']
                if inner[0] == _NAME and inner[1] not in _TIME:
                    out.append(f'{ind}  {var} = {self.cls(inner[1])}()')
                elif inner[0] == _NAME:
                    out.append(f'{ind}  {var} = {self.default(inner)}')
                self.deser(inner, var, out, ind + '  ')
                out.append(f'{ind}  {expr}.append({var})')
                self.depth -= 1

    # -- module -------------------------------------------------------------------------------------------
    def module(self) -> str:
        fields = self.fields(self.name)
        consts = self.types.store.fielddefs[self.name][0]
        names = [f for f, _ in fields]
        slots = [self.slot_type(d) for _, d in fields]
        full_text, md5 = self.types.store.generate_msgdef(self.name, ros_version=1)
        defaults = [(f, self.default(d)) for f, d in fields]
        # the bodies first: emitting them collects the structs and imports the module's head needs
        ser: list[str] = []
        deser: list[str] = []
        for fname, desc in fields:
            self.ser(desc, f'self.{fname}', ser, '      ')
            self.deser(desc, f'self.{fname}', deser, '      ')
        nested = [(f, self.default(d)) for f, d in fields if d[0] == _NAME]
        lines = [
            '# This Python file uses the following encoding: utf-8',
            f'"""autogenerated by {GENERATOR} from {self.pkg}/{self.short}.msg in genpy\'s layout. Do not edit."""',
            'import codecs',
            'import struct',
            '',
            'import genpy',
            *(f'import {pkg}.msg' for pkg in sorted(self.imports | {self.pkg})),
            '',
            '_struct_I = genpy.struct_I',
            *(f"_struct_{code} = struct.Struct('<{code}')" for code in sorted(self.structs - {'I'})),
            '',
            '',
            f'class {self.short}(genpy.Message):',
            f'  _md5sum = {md5!r}',
            f'  _type = {ros1_name(self.name)!r}',
            f'  _has_header = {bool(fields) and slots[0] == "std_msgs/Header"}',
            f'  _full_text = {full_text!r}',
            *(f'  {cname} = {value!r}' for cname, _, value in consts),
            '',
            f'  __slots__ = {names!r}',
            f'  _slot_types = {slots!r}',
            '',
            '  def __init__(self, *args, **kwds):',
            '    """Fields by keyword (or all, in .msg order); any left out or None get their default."""',
            '    if args or kwds:',
            f'      super({self.short}, self).__init__(*args, **kwds)',
            *(line for f, value in defaults for line in (f'      if self.{f} is None:', f'        self.{f} = {value}')),
            '    else:',
            *(f'      self.{f} = {value}' for f, value in defaults),
            *([] if defaults else ['      pass']),
            '',
            '  def _get_types(self):',
            '    return self._slot_types',
            '',
            '  def serialize(self, buff):',
            '    try:',
            *(ser or ['      pass']),
            '    except struct.error as se:',
            "      self._check_types(struct.error(\"%s: '%s' when writing '%s'\" % (type(se), se, self)))",
            '    except TypeError as te:',
            "      self._check_types(ValueError(\"%s: '%s' when writing '%s'\" % (type(te), te, self)))",
            '',
            '  def deserialize(self, str):',
            '    codecs.lookup_error("rosmsg").msg_type = self._type',
            '    try:',
            *(line for f, value in nested for line in (f'      if self.{f} is None:', f'        self.{f} = {value}')),
            '      end = 0',
            *deser,
            '      return self',
            '    except struct.error as e:',
            '      raise genpy.DeserializationError(e)  # most likely buffer underfill',
            '',
            '  def serialize_numpy(self, buff, numpy):',
            '    self.serialize(buff)',
            '',
            '  def deserialize_numpy(self, str, numpy):',
            '    return self.deserialize(str)',
            '',
        ]
        return '\n'.join(lines)


def _module_text(types: MessageTypes, typename: str) -> str:
    return _Gen(types, typename).module()


def python_package_files(types: MessageTypes, names: Iterable[str]) -> dict[str, str]:
    """The files of one Python message package (relative path -> text) for ``names`` (``pkg/Name``, one package)."""
    full = [store_name(n) for n in names]
    shorts = [n.split('/')[-1] for n in full]
    files = {f'msg/_{s}.py': _module_text(types, n) for s, n in zip(shorts, full, strict=True)}
    files['__init__.py'] = f'# written by {GENERATOR}\n'
    files['msg/__init__.py'] = ''.join(f'from ._{s} import *\n' for s in shorts)
    return files


def _packages(types: MessageTypes, packages: Iterable[str] | None) -> dict[str, list[str]]:
    names = sorted(shipped_definitions())
    chosen = {n.split('/')[0] for n in names} if packages is None else set(packages)
    by_pkg: dict[str, list[str]] = {}
    for name in names:
        pkg = name.split('/')[0]
        if pkg in chosen:
            by_pkg.setdefault(pkg, []).append(name)
    unknown = chosen - set(by_pkg)
    if unknown:
        shipped = ', '.join(sorted({n.split('/')[0] for n in names}))
        raise ValueError(f'no shipped message package {", ".join(sorted(unknown))} (shipped: {shipped})')
    return by_pkg


def _dependencies(types: MessageTypes, names: list[str], own: str) -> list[str]:
    """Other message packages the .msg files of ``own`` name directly (for package.xml and CMakeLists.txt)."""
    deps = set()
    for name in names:
        for _, (node, spec) in types.store.fielddefs[name][1]:
            kind, detail = int(node), cast(Any, spec)
            if kind in (_ARRAY, _SEQUENCE):
                kind, detail = int(detail[0][0]), detail[0][1]
            if kind == _NAME and detail not in _TIME:
                deps.add(detail.split('/')[0])
    if any('Header' in shipped_definitions()[n].split() for n in names):
        deps.add('std_msgs')
    return sorted(deps - {own})


def _package_xml(pkg: str, deps: list[str]) -> str:
    depends = ''.join(f'  <depend>{d}</depend>\n' for d in deps)
    return (
        '<?xml version="1.0"?>\n'
        f'<!-- written by {GENERATOR}: the message definitions sonia-control speaks -->\n'
        '<package format="2">\n'
        f'  <name>{pkg}</name>\n'
        '  <version>0.0.0</version>\n'
        f'  <description>{pkg} messages as sonia-control uses them</description>\n'
        '  <maintainer email="sonia@etsmtl.net">S.O.N.I.A.</maintainer>\n'
        '  <license>MIT</license>\n'
        '  <buildtool_depend>catkin</buildtool_depend>\n'
        '  <build_depend>message_generation</build_depend>\n'
        f'{depends}'
        '  <exec_depend>message_runtime</exec_depend>\n'
        '</package>\n'
    )


def _cmakelists(pkg: str, msgs: list[str], deps: list[str]) -> str:
    files = '\n'.join(f'  {m}.msg' for m in msgs)
    dep = ' '.join(deps)
    return (
        f'# written by {GENERATOR}\n'
        'cmake_minimum_required(VERSION 3.0.2)\n'
        f'project({pkg})\n'
        f'find_package(catkin REQUIRED COMPONENTS message_generation {dep})\n'
        f'add_message_files(FILES\n{files}\n)\n'
        f'generate_messages(DEPENDENCIES {dep})\n'
        f'catkin_package(CATKIN_DEPENDS message_runtime {dep})\n'
    )


def write_message_packages(types: MessageTypes, out: Path, packages: Iterable[str] | None = None) -> list[Path]:
    """Write the Python packages and the catkin packages under ``out``; returns the package folders written.

    Each package is built in a temporary folder beside its destination and moved into place whole, so a failure
    never leaves a half-written package (an existing one is replaced only by a complete one).
    """
    by_pkg = _packages(types, packages)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for pkg, names in by_pkg.items():
        shorts = [n.split('/')[-1] for n in names]
        deps = _dependencies(types, names, pkg)
        py = python_package_files(types, names)
        catkin = {f'msg/{s}.msg': shipped_definitions()[n] for s, n in zip(shorts, names, strict=True)}
        catkin['package.xml'] = _package_xml(pkg, deps)
        catkin['CMakeLists.txt'] = _cmakelists(pkg, shorts, deps)
        for dest, files in ((out / pkg, py), (out / CATKIN_DIR / 'src' / pkg, catkin)):
            _write_tree(dest, files)
            written.append(dest)
    return written


def _write_tree(dest: Path, files: dict[str, str]) -> None:
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{dest.name}.', dir=dest.parent))
    try:
        for rel, text in files.items():
            path = tmp / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding='utf-8')
        if dest.exists():
            old = dest.with_name(f'.{dest.name}.old')
            shutil.rmtree(old, ignore_errors=True)
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, dest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
