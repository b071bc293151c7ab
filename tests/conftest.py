"""Shared fixtures: the real ROS 1 peer (Debian packages, run by /usr/bin/python3), free ports, the vehicle."""

from __future__ import annotations

import functools
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROS_PYTHON = '/usr/bin/python3'
ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / 'shared'
DEBIAN_TEST_PACKAGES = ROOT / 'scripts' / 'debian-test-packages.txt'
LEGACY_BAG = SHARED / 'data' / 'legacy_bags' / '2017-06-04-21-52-57.bag'


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption('--run-slow', action='store_true', help='run long fuzz, soak and full-length scenario tests')
    parser.addoption(
        '--fuzz-inputs',
        type=int,
        default=200_000,
        help='inputs per decoder of the decoder fuzz soak (with --run-slow; issue 19 acceptance: 10000000)',
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.getoption('--run-slow'):
        skip = pytest.mark.skip(reason='long run: use --run-slow')
        for item in items:
            if 'slow' in item.keywords:
                item.add_marker(skip)


@dataclass(frozen=True)
class DebianPackage:
    """One line of scripts/debian-test-packages.txt: a package and the modules and commands the tests use from it."""

    name: str
    modules: tuple[str, ...]
    commands: tuple[str, ...]

    def uses(self) -> str:
        return ', '.join([*(f'module {m}' for m in self.modules), *(f'command {c}' for c in self.commands)])


def read_debian_packages(path: Path = DEBIAN_TEST_PACKAGES) -> list[DebianPackage]:
    """Parse the one list of Debian test packages (``package  module:NAME  cmd:NAME ...``, ``#`` comments)."""
    packages = []
    for number, raw in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
        words = raw.split('#', 1)[0].split()
        if not words:
            continue
        modules, commands = [], []
        for word in words[1:]:
            kind, _, name = word.partition(':')
            if kind not in ('module', 'cmd') or not name:
                raise ValueError(f'{path}:{number}: {word!r} is neither module:NAME nor cmd:NAME')
            (modules if kind == 'module' else commands).append(name)
        packages.append(DebianPackage(words[0], tuple(modules), tuple(commands)))
    return packages


_FIND_MODULES = 'import importlib.util as u, sys; print(" ".join(m for m in sys.argv[1:] if u.find_spec(m) is None))'


def missing_debian_packages(
    packages: list[DebianPackage], python: str = ROS_PYTHON, which: Callable[[str], str | None] = shutil.which
) -> list[DebianPackage]:
    """The packages of which a module does not import under ``python`` or a command is not on PATH."""
    modules = [m for p in packages for m in p.modules]
    if not Path(python).exists():
        absent = set(modules)
    else:
        probe = subprocess.run([python, '-c', _FIND_MODULES, *modules], capture_output=True, text=True, check=False)
        absent = set(modules) if probe.returncode else set(probe.stdout.split())
    return [p for p in packages if absent.intersection(p.modules) or any(which(c) is None for c in p.commands)]


BROWSER_PACKAGES = ('chromium',)  # the headless browser of the report tests; every other listed package is ROS 1


def missing_report(missing: list[DebianPackage], what: str = 'real ROS 1 test peers') -> str:
    """One message naming every missing package, what the tests use from it, and how to install them."""
    lines = [f'  {p.name}: {p.uses()}' for p in missing]
    names = ' '.join(p.name for p in missing)
    return '\n'.join(
        [
            f'{what} missing ({len(missing)} Debian packages, listed in {DEBIAN_TEST_PACKAGES.name}):',
            *lines,
            f'install them: apt-get install {names}   (or, as root: bash scripts/setup.sh test)',
        ]
    )


@functools.cache
def _debian_missing(browser: bool) -> str | None:
    """The report on the missing ROS 1 packages (``browser`` false) or on the missing browser (true)."""
    wanted = [p for p in read_debian_packages() if (p.name in BROWSER_PACKAGES) == browser]
    missing = missing_debian_packages(wanted)
    if not missing:
        return None
    return missing_report(missing, 'headless browser' if browser else 'real ROS 1 test peers')


def _ros1_missing() -> str | None:
    return _debian_missing(False)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under CI=true every listed peer must be there: stop at once, naming the missing packages, not deep in the
    run."""
    if os.environ.get('CI') == 'true':
        missing = [m for m in (_debian_missing(False), _debian_missing(True)) if m]
        if missing:
            pytest.exit(f'CI=true: {" ".join(missing)}', returncode=pytest.ExitCode.USAGE_ERROR)


@pytest.fixture(scope='session')
def ros1() -> str:
    """Skip (or fail under CI=true) when real ROS 1 is not installed; returns the peer's python."""
    missing = _ros1_missing()
    if missing:
        if os.environ.get('CI') == 'true':
            pytest.fail(f'CI=true requires real ROS 1: {missing}')
        pytest.skip(missing)
    return ROS_PYTHON


@pytest.fixture(scope='session')
def chromium() -> str:
    """Debian's chromium for the HTML report tests: skip (or fail under CI=true) when it is not installed."""
    missing = _debian_missing(True)
    if missing:
        if os.environ.get('CI') == 'true':
            pytest.fail(f'CI=true requires chromium: {missing}')
        pytest.skip(missing)
    return str(shutil.which('chromium'))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float = 10.0) -> bool:
    """Poll ``predicate`` every 2 ms until it holds or ``timeout`` s pass; its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return bool(predicate())


def wait_port(port: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(('127.0.0.1', port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f'nothing listening on 127.0.0.1:{port} after {timeout} s')


class RosMaster:
    """A real rosmaster on 127.0.0.1 with its own ROS_HOME; ``env`` is what peers and our node need."""

    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.uri = f'http://127.0.0.1:{self.port}/'
        self.env = {
            **os.environ,
            'ROS_MASTER_URI': self.uri,
            'ROS_IP': '127.0.0.1',
            'ROS_HOME': str(tmp / 'ros_home'),
            'ROS_LOG_DIR': str(tmp / 'ros_log'),
            'PYTHONUNBUFFERED': '1',
        }
        self.env.pop('ROS_HOSTNAME', None)
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen(
            ['rosmaster', '--core', '-p', str(self.port)],
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wait_port(self.port)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def restart(self) -> None:
        self.stop()
        self.start()

    def peer(self, code: str, *args: str) -> subprocess.Popen[str]:
        """Start a rospy script (source text) under the Debian python, pointed at this master."""
        return subprocess.Popen(
            [ROS_PYTHON, '-c', code, *args],
            env=self.env,
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )


@pytest.fixture
def rosmaster(ros1: str, tmp_path: Path) -> Iterator[RosMaster]:
    master = RosMaster(tmp_path)
    master.start()
    try:
        yield master
    finally:
        master.stop()


@pytest.fixture(scope='session')
def python() -> str:
    """The interpreter running the tests (the project's venv), for running our CLIs as subprocesses."""
    return sys.executable


@pytest.fixture(scope='module')
def cfg():
    """The shipped auv8 vehicle file (a module's own `cfg` fixture takes precedence)."""
    from proc_control.config import load_vehicle

    return load_vehicle('auv8')


@pytest.fixture(scope='module')
def model(cfg):
    """The model of `cfg`."""
    from proc_control.model import VehicleModel

    return VehicleModel.from_physics(cfg.physics)
