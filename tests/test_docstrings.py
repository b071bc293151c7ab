"""Every project module imports, and every public class says what it is (issue 20: it cannot regress).

A class counts as documented when it has its own docstring; the signature line that dataclasses and NamedTuples
generate (``Name(field, ...)``) does not count.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import types
import typing

import pytest

PACKAGES = ('proc_control', 'drivers', 'bag_tools', 'sim')


def _modules() -> list[str]:
    names = []
    for pkg in PACKAGES:
        root = importlib.import_module(pkg)
        names.append(pkg)
        names += [info.name for info in pkgutil.walk_packages(root.__path__, f'{pkg}.')]
    return sorted(names)


MODULES = _modules()


def undocumented_classes(module: types.ModuleType) -> list[str]:
    """Public classes defined in ``module`` without a docstring of their own."""
    out = []
    for name, obj in vars(module).items():
        if name.startswith('_') or not inspect.isclass(obj) or obj.__module__ != module.__name__:
            continue
        doc = (obj.__dict__.get('__doc__') or '').strip()
        if not doc or doc.startswith(f'{name}('):
            out.append(f'{module.__name__}.{name}')
    return out


def test_the_walk_finds_the_packages_and_the_check_catches_a_bare_class() -> None:
    assert {'proc_control.node', 'drivers.vn100', 'bag_tools.reader', 'sim.runner'} <= set(MODULES)
    assert 'proc_control.model.quaternion' in MODULES
    # the check itself: a bare dataclass or NamedTuple is reported, a documented one and a private one are not
    probe = types.ModuleType('probe')

    @dataclasses.dataclass
    class Bare:
        value: int

    @dataclasses.dataclass
    class Documented:
        """Has a docstring."""

        value: int

    class _Private:
        pass

    class Pair(typing.NamedTuple):
        a: int
        b: int

    for cls in (Bare, Documented, _Private, Pair):
        cls.__module__ = 'probe'
        setattr(probe, cls.__name__, cls)
    assert undocumented_classes(probe) == ['probe.Bare', 'probe.Pair']


@pytest.mark.parametrize('module_name', MODULES)
def test_public_classes_have_docstrings(module_name: str) -> None:
    assert undocumented_classes(importlib.import_module(module_name)) == []
