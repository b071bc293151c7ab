"""Deployment: hadolint and the compose schema accept docker/, the entrypoint runs natively against a real rosmaster
(the image cannot be built here: no Docker engine), and the image installs exactly as the README does."""

from __future__ import annotations

import os
import re
import shutil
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
    assert env['ROS_MASTER_URI'].startswith('http://${ADRESS_IP:?') and env['ROS_IP'].startswith('${ADRESS_IP:?')
    assert env['AUV'] == '${AUV:-LOCAL}'
    devices = {d.split(':')[0] for s in svc.values() for d in s.get('devices', [])}
    assert devices == {'/dev/IMU', '/dev/DEPTH', '/dev/RS485'}
    assert all(s.get('privileged') for s in svc.values() if s.get('devices'))
    assert svc['ros-master']['image'] == 'ros:noetic-ros-core' and svc['ros-master']['command'] == ['roscore']
    assert 'simulation' in svc['proc_control_sim']['profiles']


# the container names of sonia-deploy's docker-compose.auv8.yml (and its ros-master): ours run beside them
SONIA_CONTAINERS = {'proc_control', 'provider_imu', 'provider_depth', 'provider_dvl', 'provider_thruster', 'ros-master'}


def _compose() -> dict:
    import yaml

    return yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())


def test_container_names_are_prefixed_apart_from_sonias() -> None:
    names = {name: svc['container_name'] for name, svc in _compose()['services'].items()}
    assert set(names.values()).isdisjoint(SONIA_CONTAINERS)
    assert names == {name: f'sonia-control-{name}' for name in names}
    assert len(set(names.values())) == len(names)


def _expand(value: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Expand a compose value with bash: the same POSIX ${VAR:?message} / ${VAR:-default} rules compose follows
    (the real compose CLI is not installed here)."""
    return subprocess.run(
        ['bash', '-c', f'printf %s "{value}"'], env={'PATH': os.environ['PATH'], **env}, capture_output=True, text=True
    )


def test_unset_adress_ip_fails_with_a_message_in_every_service() -> None:
    text = (ROOT / 'docker' / 'compose.yaml').read_text()
    assert '${ADRESS_IP:-' not in text and '${ADRESS_IP}' not in text
    doc = _compose()
    subs = [svc for svc in doc['services'].values() if 'sub' in svc['profiles']]
    assert subs and all('environment' in svc for svc in subs)
    for name, svc in doc['services'].items():
        for key, value in (svc.get('environment') or {}).items():
            if 'ADRESS_IP' not in str(value):
                continue
            unset = _expand(value, {})
            assert unset.returncode != 0, (name, key)
            assert 'ADRESS_IP: set ADRESS_IP to the ROS address of this machine' in unset.stderr, (name, key)
            given = _expand(value, {'ADRESS_IP': '192.168.0.11'})
            assert given.returncode == 0 and given.stdout in ('http://192.168.0.11:11311', '192.168.0.11'), (name, key)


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


def _checkout_copy(tmp_path: Path, venv: bool) -> Path:
    """docker/entrypoint.sh in a fresh checkout layout, with or without the .venv scripts/setup.sh creates."""
    (tmp_path / 'docker').mkdir()
    entry = tmp_path / 'docker' / 'entrypoint.sh'
    entry.write_text((ROOT / 'docker' / 'entrypoint.sh').read_text())
    if venv:
        (tmp_path / '.venv' / 'bin').mkdir(parents=True)
        python = tmp_path / '.venv' / 'bin' / 'python'
        python.write_text(f'#!/bin/sh\nexec {sys.executable} "$@"\n')  # stands for the venv setup.sh would make
        python.chmod(0o755)
    return entry


def test_entrypoint_without_proc_control_python_uses_the_checkouts_venv(tmp_path: Path) -> None:
    entry = _checkout_copy(tmp_path, venv=True)
    env = {k: v for k, v in os.environ.items() if k != 'PROC_CONTROL_PYTHON'}
    # the project's own check answers (unknown AUV): it ran the venv's Python, not a bare python3
    proc = subprocess.run(['bash', str(entry)], env={**env, 'AUV': 'AUV9'}, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and 'AUV must be AUV8, AUV7 or LOCAL' in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr


def test_entrypoint_without_any_project_python_says_what_to_set(tmp_path: Path) -> None:
    entry = _checkout_copy(tmp_path, venv=False)
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    # a python3 without the project: the venv's interpreter linked outside its venv has only the base library
    (bin_dir / 'python3').symlink_to(os.path.realpath(sys.executable))
    for tool in ('dirname', 'bash'):
        (bin_dir / tool).symlink_to(shutil.which(tool))
    env = {'PATH': str(bin_dir), 'PYTHONNOUSERSITE': '1', 'AUV': 'AUV8'}
    proc = subprocess.run(['bash', str(entry)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().startswith('entrypoint: no Python with sonia-control installed')
    assert 'set PROC_CONTROL_PYTHON=/path/to/.venv/bin/python' in proc.stderr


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
