"""The one list of Debian test packages: it covers what the tests use, set-up installs it, CI=true checks it first."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import (
    DEBIAN_TEST_PACKAGES,
    ROOT,
    DebianPackage,
    missing_debian_packages,
    missing_report,
    read_debian_packages,
)
from proc_control.messages.topics import TopicMap
from proc_control.messages.types import shipped_definitions

PACKAGES = read_debian_packages()
TEST_SOURCES = {p.name: p.read_text(encoding='utf-8') for p in sorted((ROOT / 'tests').glob('*.py'))}
# a ROS command run by a test: ['rostopic', 'echo', ...] or run_tool(master, 'rosparam', 'set', ...)
_COMMAND = re.compile(r"""(?:\[\s*|run_tool\(\s*\w+,\s*)['"](ros[a-z]+)['"]\s*,""")
# an import anywhere, also inside the peer scripts the tests hand to /usr/bin/python3
_IMPORT = re.compile(r'(?m)(?:^|;)\s*(?:import|from)\s+([A-Za-z_]\w*)')


def _ros_modules_used() -> set[str]:
    """Top-level modules the tests import that this venv cannot: those are the Debian peer's."""
    names = {m for text in TEST_SOURCES.values() for m in _IMPORT.findall(text)}
    # peers also import message modules by name (importlib): every standard package of the topic map
    shipped = {n.split('/')[0] for n in shipped_definitions()}
    names |= {s.typename.split('/')[0] for s in TopicMap.default()} - shipped
    return {n for n in names if importlib.util.find_spec(n) is None}


def test_list_covers_every_ros_module_and_command_the_tests_use() -> None:
    modules = {m for p in PACKAGES for m in p.modules}
    commands = {c for p in PACKAGES for c in p.commands}
    used_commands = {c for text in TEST_SOURCES.values() for c in _COMMAND.findall(text)}
    assert {'rosmaster', 'rostopic', 'rosnode', 'rosparam', 'rosbag'} <= used_commands  # the scan itself works
    assert used_commands <= commands, f'add to {DEBIAN_TEST_PACKAGES.name}: {sorted(used_commands - commands)}'
    used_modules = _ros_modules_used()
    assert {'rospy', 'genpy', 'std_msgs', 'trajectory_msgs'} <= used_modules
    assert used_modules <= modules, f'add to {DEBIAN_TEST_PACKAGES.name}: {sorted(used_modules - modules)}'


def test_setup_installs_exactly_the_list() -> None:
    setup = (ROOT / 'scripts' / 'setup.sh').read_text()
    line = next(ln for ln in setup.splitlines() if ln.startswith('ROS1_DEBS='))
    out = subprocess.run(
        ['bash', '-c', f'{line}; echo "$ROS1_DEBS"'], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == [p.name for p in PACKAGES]
    assert {'python3-rosnode', 'python3-trajectory-msgs'} <= set(out.stdout.split())


def test_parse_refuses_a_malformed_line(tmp_path: Path) -> None:
    bad = tmp_path / 'list.txt'
    bad.write_text('# comment\npython3-x   module:x  # why\npython3-y  modul:y\n')
    try:
        read_debian_packages(bad)
    except ValueError as exc:
        assert f'{bad}:3' in str(exc) and "'modul:y'" in str(exc)
    else:
        raise AssertionError('a malformed line was accepted')


def test_check_names_exactly_the_missing_packages() -> None:
    packages = [
        DebianPackage('python3-present', ('json',), ('sh',)),
        DebianPackage('python3-no-module', ('sonia_no_such_module',), ()),
        DebianPackage('python3-no-command', (), ('sonia-no-such-command',)),
    ]
    missing = missing_debian_packages(packages, python=sys.executable)
    assert [p.name for p in missing] == ['python3-no-module', 'python3-no-command']
    report = missing_report(missing)
    assert 'python3-no-module: module sonia_no_such_module' in report
    assert 'python3-no-command: command sonia-no-such-command' in report
    assert 'apt-get install python3-no-module python3-no-command' in report
    # no interpreter at all: every package with a module is missing
    gone = missing_debian_packages(packages, python='/nonexistent/python3')
    assert [p.name for p in gone] == ['python3-present', 'python3-no-module', 'python3-no-command']


def test_ci_session_stops_at_once_naming_the_missing_package(tmp_path: Path) -> None:
    """CI=true with rosnode off PATH: pytest stops before collecting anything and names python3-rosnode."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for package in PACKAGES:
        for command in package.commands:
            found = shutil.which(command)
            if found and command != 'rosnode':
                (bin_dir / command).symlink_to(found)
    env = {**os.environ, 'CI': 'true', 'PATH': str(bin_dir)}
    proc = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider', __file__],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 4, out
    assert 'python3-rosnode: command rosnode' in out
    assert 'apt-get install' in out and 'passed' not in out
