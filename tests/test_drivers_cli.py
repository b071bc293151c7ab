"""``python -m drivers decode | thrust-to-pwm`` as a user runs them: JSON lines, errors without tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivers import depth, pathfinder, rs485, vn100
from proc_control.actuation import T200
from proc_control.config import load_vehicle

ROOT = Path(__file__).resolve().parents[1]


def run(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'drivers', *args], cwd=ROOT, input=stdin, capture_output=True, timeout=60, check=False
    )


def lines(proc: subprocess.CompletedProcess) -> list[dict]:
    return [json.loads(x) for x in proc.stdout.decode().splitlines()]


def test_decode_vn100_file_frames_and_errors(tmp_path):
    good = vn100.encode_vnqmr((0.1, 0.2, 0.3, 0.9), (1, 0, 0), (0, 0, -9.81), (0.01, 0.02, 0.03))
    bad = bytearray(good)
    bad[12] ^= 0x01
    binary = vn100.encode_binary({'common.quaternion': (0, 0, 0, 1), 'imu.temp': float('nan')})
    path = tmp_path / 'imu.bin'
    path.write_bytes(b'\x00\x01' + good + bytes(bad) + binary + vn100.encode_error(3))
    before = path.read_bytes()
    proc = run('decode', 'vn100', str(path))
    assert proc.returncode == 0 and proc.stderr == b''
    out = lines(proc)
    assert [o.get('type', 'error' if 'error' in o else None) for o in out] == [
        'error',
        'VNQMR',
        'error',
        'binary',
        'VNERR',
    ]
    assert out[0]['kind'] == 'garbage' and out[0]['offset'] == 0 and out[0]['length'] == 2
    assert out[1]['qw'] == 0.9 and out[1]['checksum'] == 'xor'
    assert out[2]['kind'] == 'checksum' and out[2]['offset'] == 2 + len(good)
    assert out[3]['common.quaternion'] == [0, 0, 0, 1] and out[3]['imu.temp'] is None  # NaN as sent -> null
    assert out[4]['message'] == 'invalid checksum'
    assert path.read_bytes() == before  # input untouched


def test_decode_pathfinder_depth_rs485_from_stdin():
    pd4 = pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.1, -0.2, 0.0), (1.5, 1.5, 1.5, 1.5)))
    out = lines(run('decode', 'pathfinder', '-', stdin=pd4 + b':BI, +24, -6, -20, -4,A\r\n'))
    assert [o['type'] for o in out] == ['PD4', 'PD6:BI']
    assert out[0]['velocity'] == [100, -200, 0, 0] and out[0]['si']['altitude_m'] == 1.5
    out = lines(run('decode', 'depth', stdin=depth.encode_isdpt(2.5)))
    assert out[0]['type'] == 'ISDPT' and out[0]['depth'] == 2.5
    frame = rs485.encode_pwm([1500] * 8, rs485.Rs485Ids.from_types())
    out = lines(run('decode', 'rs485', '--stats', stdin=frame + frame[:5]))
    assert out[0]['pwm'] == [1500] * 8 and out[1]['kind'] == 'truncated' and out[2]['stats']['frames'] == 1


@pytest.mark.parametrize('device', ['vn100', 'pathfinder', 'depth', 'rs485'])
def test_decode_random_bytes_never_tracebacks(device):
    data = np.random.default_rng(5).integers(0, 256, 20_000, dtype=np.uint8).tobytes()
    proc = run('decode', device, stdin=data)
    assert proc.returncode == 0 and b'Traceback' not in proc.stderr
    assert all('error' in o for o in lines(proc))


def test_decode_missing_file_is_one_line_error(tmp_path):
    proc = run('decode', 'vn100', str(tmp_path / 'nope.bin'))
    assert proc.returncode == 2 and proc.stdout == b''
    assert proc.stderr.decode().strip().count('\n') == 0 and 'cannot read' in proc.stderr.decode()


def test_thrust_to_pwm_matches_the_actuation_module():
    thrust = ['0', '10', '-10', '51.48', '-39.9', '0.1', '-2', '80']
    proc = run('thrust-to-pwm', '--voltage', '16', *thrust)
    assert proc.returncode == 0, proc.stderr
    expected = T200.from_power(load_vehicle('auv8').power, voltage=16).thrust_to_pwm([float(x) for x in thrust])
    assert [int(x) for x in proc.stdout.split()] == expected.tolist()
    assert expected[0] == 1500 and expected[-1] == 1900
    js = json.loads(run('thrust-to-pwm', '--json', '--limit-current', *['50'] * 8).stdout)
    assert js['total_current_a'] <= js['current_limit_a'] and js['voltage'] == 16.0


def test_thrust_to_pwm_user_errors():
    for args in (['1', '2'], ['--voltage', '25', *['0'] * 8], ['--vehicle', 'nosuch', *['0'] * 8]):
        proc = run('thrust-to-pwm', *args)
        assert proc.returncode == 2 and b'Traceback' not in proc.stderr and proc.stderr.strip(), args
    env_help = run('--help')
    assert env_help.returncode == 0 and b'thrust-to-pwm' in env_help.stdout
