"""The command-line contract: every package answers --help, and an unknown vehicle is one clear line, no traceback."""

from __future__ import annotations

import subprocess

import pytest


@pytest.mark.parametrize('package', ['proc_control', 'drivers', 'bag_tools', 'sim'])
def test_every_package_has_help(python: str, package: str) -> None:
    proc = subprocess.run([python, '-m', package, '--help'], capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f'usage: {package}')


def test_commands_of_the_contract_are_listed(python: str) -> None:
    expected = {
        'proc_control': ('run', 'analyze', 'trajectory', 'status'),
        'drivers': ('decode', 'stream', 'thrust-to-pwm'),
        'bag_tools': ('info', 'convert', 'replay'),
        'sim': ('run', 'hil'),
    }
    for package, commands in expected.items():
        out = subprocess.run([python, '-m', package, '--help'], capture_output=True, text=True, timeout=60).stdout
        for command in commands:
            assert f'    {command}' in out, (package, command)


def test_unknown_vehicle_is_one_line(python: str) -> None:
    proc = subprocess.run(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv9', '--duration', '1'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    shipped = 'auv8, auv7, auv8_2021'
    assert proc.stderr.strip() == f'proc_control run: auv9: unknown vehicle (shipped: {shipped}; or give a YAML path)'
