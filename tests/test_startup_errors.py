"""Start-up failures of `python -m proc_control run --transport ros1`: one line naming the cause and the option,
exit 2, no traceback, and nothing left registered with the (real) rosmaster (issue 14, issue 19 item 6)."""

from __future__ import annotations

import socket
import subprocess
import xmlrpc.client

import pytest

from conftest import RosMaster, free_port


def _run(python: str, env: dict[str, str], *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--duration', '5', *extra],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def _registered_nodes(master: RosMaster) -> set[str]:
    """Every node the master lists as publisher or subscriber (getSystemState), and what `rosnode list` shows."""
    state = xmlrpc.client.ServerProxy(master.uri).getSystemState('/test')[2]
    nodes = {n for section in state for _topic, names in section for n in names}
    listed = subprocess.run(['rosnode', 'list'], env=master.env, capture_output=True, text=True, timeout=30)
    return nodes | set(listed.stdout.split())


def _assert_one_line_exit_2(proc: subprocess.CompletedProcess[str], *expected: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith('proc_control run:')]
    assert len(errors) == 1, proc.stderr
    for text in expected:
        assert text in errors[0], errors[0]
    return errors[0]


def test_busy_health_port_names_the_option_and_registers_nothing(rosmaster: RosMaster, python: str) -> None:
    port = free_port()
    with socket.create_server(('127.0.0.1', port)):  # another proc_control's health endpoint
        proc = _run(python, rosmaster.env, '--health-port', str(port))
        from_env = _run(python, {**rosmaster.env, 'PROC_CONTROL_HEALTH_PORT': str(port)})
    _assert_one_line_exit_2(proc, f'health port {port} is already in use', '--health-port')
    _assert_one_line_exit_2(from_env, f'health port {port} is already in use', 'PROC_CONTROL_HEALTH_PORT')
    assert '/proc_control' not in _registered_nodes(rosmaster)


@pytest.mark.parametrize(
    ('how', 'source'),
    [({'ROS_IP': '10.255.254.253'}, 'ROS_IP'), ({'ROS_HOSTNAME': '10.255.254.253'}, 'ROS_HOSTNAME')],
)
def test_ros_ip_not_of_this_machine_names_the_variable(
    rosmaster: RosMaster, python: str, how: dict[str, str], source: str
) -> None:
    env = {**rosmaster.env, **how}
    proc = _run(python, env, '--health-port', '0')
    line = _assert_one_line_exit_2(proc, "cannot listen on '10.255.254.253'", 'Cannot assign requested address')
    assert f'comes from {source}' in line
    assert '/proc_control' not in _registered_nodes(rosmaster)


def test_ip_argument_not_of_this_machine(rosmaster: RosMaster, python: str) -> None:
    proc = _run(python, rosmaster.env, '--health-port', '0', '__ip:=10.255.254.253')
    _assert_one_line_exit_2(proc, 'comes from __ip:=')
    assert '/proc_control' not in _registered_nodes(rosmaster)


def test_bad_server_parameter_after_registration_unregisters(rosmaster: RosMaster, python: str) -> None:
    """A failure that can only be seen once registered (the parameter server's values) leaves nothing behind."""
    xmlrpc.client.ServerProxy(rosmaster.uri).setParam('/test', '/proc_control/physics/mass', -3.0)
    proc = _run(python, rosmaster.env, '--health-port', '0')
    _assert_one_line_exit_2(proc, 'parameter server', 'physics/mass')
    assert '/proc_control' not in _registered_nodes(rosmaster)


def test_unknown_log_level_lists_the_choices(python: str) -> None:
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'run', '--log-level', 'verbose'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert 'Traceback' not in proc.stderr
    assert "argument --log-level: invalid choice: 'VERBOSE'" in proc.stderr
    assert "'DEBUG', 'INFO', 'WARNING', 'ERROR'" in proc.stderr


def test_log_level_is_case_insensitive(python: str) -> None:
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'run', '--log-level', 'warning', '--duration', '0.3', '--health-port', '0'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert ' INFO ' not in proc.stderr  # the INFO start/stop lines are below the threshold
