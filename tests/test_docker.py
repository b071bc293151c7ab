"""Deployment: hadolint and the compose schema accept docker/, the entrypoint runs natively against a real rosmaster
(the image cannot be built here: no Docker engine), and the image installs exactly as the README does."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import xmlrpc.client
from pathlib import Path

import pytest

from conftest import RosMaster, free_port

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _tool(name: str) -> str:
    path = BIN / name
    if not path.exists():
        pytest.fail(f'{name} missing: the test extra (pip install -e .[test]) installs it')
    return str(path)


def test_hadolint_passes_with_no_finding() -> None:
    proc = subprocess.run(
        [_tool('hadolint'), 'docker/Dockerfile'], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0 and proc.stdout.strip() == '', proc.stdout + proc.stderr


def test_compose_file_validates_against_the_compose_spec() -> None:
    proc = subprocess.run(
        [_tool('check-jsonschema'), '--builtin-schema', 'vendor.compose-spec', 'docker/compose.yaml'],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_compose_declares_what_sonia_deploy_does() -> None:
    import yaml

    doc = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
    svc = doc['services']
    pc = svc['proc_control']
    assert pc['network_mode'] == 'host'
    env = pc['environment']
    assert (
        env['ROS_MASTER_URI'] == 'http://${ADRESS_IP:-127.0.0.1}:11311' and env['ROS_IP'] == '${ADRESS_IP:-127.0.0.1}'
    )
    assert env['AUV'] == '${AUV:-LOCAL}'
    devices = {d.split(':')[0] for s in svc.values() for d in s.get('devices', [])}
    assert devices == {'/dev/IMU', '/dev/DEPTH', '/dev/RS485'}
    assert all(s.get('privileged') for s in svc.values() if s.get('devices'))
    assert svc['ros-master']['image'] == 'ros:noetic-ros-core' and svc['ros-master']['command'] == ['roscore']
    assert 'simulation' in svc['proc_control_sim']['profiles']


def test_image_installs_with_the_readme_setup_script() -> None:
    dockerfile = (ROOT / 'docker' / 'Dockerfile').read_text()
    runs = re.findall(r'^RUN (.+?)(?<!\\)$', dockerfile, flags=re.M | re.S)
    installs = [r for r in runs if 'pip' in r or 'setup.sh' in r]
    assert installs == ['bash scripts/setup.sh && chown -R sonia:sonia /opt/sonia-control']
    assert 'pip install' not in dockerfile
    for script in ('scripts/demo.sh', 'scripts/test.sh'):
        assert 'bash scripts/setup.sh' in (ROOT / script).read_text()
    readme = (ROOT / 'README.md').read_text()
    assert 'bash scripts/demo.sh' in readme and 'bash scripts/test.sh' in readme
    assert 'useradd --uid "${SONIA_UID}"' in dockerfile and 'ARG SONIA_UID=50000' in dockerfile
    assert 'HEALTHCHECK' in dockerfile and '"proc_control", "status"' in dockerfile


def _entrypoint(env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        ['bash', str(ROOT / 'docker' / 'entrypoint.sh'), *args],
        env={**env, 'PROC_CONTROL_PYTHON': sys.executable},
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def test_entrypoint_refuses_an_unknown_vehicle() -> None:
    proc = _entrypoint({**os.environ, 'AUV': 'AUV9'})
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2 and 'AUV must be AUV8, AUV7 or LOCAL' in out


def test_entrypoint_natively_registers_and_reports_healthy(rosmaster: RosMaster) -> None:
    port = free_port()
    env = {**rosmaster.env, 'AUV': 'LOCAL', 'LOCAL_AUV': 'AUV7', 'PROC_CONTROL_HEALTH_PORT': str(port)}
    proc = _entrypoint(env)
    try:
        master = xmlrpc.client.ServerProxy(rosmaster.uri)
        deadline = time.monotonic() + 30
        registered = False
        while time.monotonic() < deadline and not registered:
            code, _, state = master.getSystemState('/test')
            registered = code == 1 and any('/proc_control' in nodes for _, nodes in state[0])
            time.sleep(0.2)
        assert registered, 'proc_control never registered a publication with the master'
        status = None
        while time.monotonic() < deadline:
            status = subprocess.run(
                [sys.executable, '-m', 'proc_control', 'status', '--port', str(port)],
                capture_output=True,
                text=True,
                timeout=20,
                check=False,
            )
            if status.returncode == 0:
                break
            time.sleep(0.3)
        assert status is not None and status.returncode == 0, status.stdout if status else ''
        assert 'proc_control: healthy' in status.stdout and '"auv7"' in status.stdout
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    assert 'entrypoint: proc_control, AUV=LOCAL LOCAL_AUV=AUV7, transport ros1' in out
    assert 'running: vehicle auv7, transport ros1' in out
