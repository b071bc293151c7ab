"""Shared fixtures: the real ROS 1 peer (Debian packages, run by /usr/bin/python3), free ports, the vehicle."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROS_PYTHON = '/usr/bin/python3'
SHARED = Path(__file__).resolve().parents[1].parent / 'shared'
LEGACY_BAG = SHARED / 'data' / 'legacy_bags' / '2017-06-04-21-52-57.bag'


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption('--run-slow', action='store_true', help='run long fuzz, soak and full-length scenario tests')


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not config.getoption('--run-slow'):
        skip = pytest.mark.skip(reason='long run: use --run-slow')
        for item in items:
            if 'slow' in item.keywords:
                item.add_marker(skip)


def _ros1_missing() -> str | None:
    if not Path(ROS_PYTHON).exists():
        return f'{ROS_PYTHON} not found'
    probe = subprocess.run(
        [ROS_PYTHON, '-c', 'import rospy, rosgraph, genpy, rosbag, std_msgs.msg, sensor_msgs.msg'],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode:
        return 'Debian ROS 1 packages missing: ' + probe.stderr.strip().splitlines()[-1]
    for tool in ('rosmaster', 'rostopic', 'rosbag'):
        if not shutil.which(tool):
            return f'{tool} not on PATH'
    return None


@pytest.fixture(scope='session')
def ros1() -> str:
    """Skip (or fail under CI=true) when real ROS 1 is not installed; returns the peer's python."""
    missing = _ros1_missing()
    if missing:
        if os.environ.get('CI') == 'true':
            pytest.fail(f'CI=true requires real ROS 1: {missing}')
        pytest.skip(f'real ROS 1 not available: {missing}')
    return ROS_PYTHON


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
