"""python -m proc_control trajectory WAYPOINTS.yaml --vehicle auv8 --json (issue 5 CLI contract)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from proc_control.__main__ import COMMANDS
from proc_control.cli_support import run_cli

EXAMPLE = Path(__file__).resolve().parents[1] / 'proc_control' / 'trajectory' / 'examples' / 'square.yaml'


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = run_cli('proc_control', 'test', COMMANDS, list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_output_of_the_shipped_example() -> None:
    before = EXAMPLE.read_bytes()
    proc = subprocess.run(
        [sys.executable, '-m', 'proc_control', 'trajectory', str(EXAMPLE), '--vehicle', 'auv8', '--json'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    assert {'t', 'position', 'quaternion', 'linear_velocity', 'angular_velocity', 'status'} <= set(data)
    assert data['status'] == 0
    t = np.array(data['t'])
    n = len(t)
    assert n > 100 and np.allclose(np.diff(t), 0.1)
    assert np.array(data['position']).shape == (n, 3)
    assert np.array(data['quaternion']).shape == (n, 4)
    assert np.array(data['linear_velocity']).shape == (n, 3)
    assert np.array(data['angular_velocity']).shape == (n, 3)
    np.testing.assert_allclose(data['position'][0], [0, 0, 0.5])
    np.testing.assert_allclose(data['position'][-1], [0, 0, 0.5], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(data['quaternion'], axis=1), 1.0, atol=1e-12)
    positions = np.array(data['position'])
    for target in ([2, 0, 1], [0, 2, 1]):  # fine = 0 corners of the example
        assert np.min(np.linalg.norm(positions - target, axis=1)) <= 1e-3
    assert EXAMPLE.read_bytes() == before


def test_ts_option_and_text_output(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _cli(capsys, 'trajectory', str(EXAMPLE), '--ts', '0.05', '--json')
    assert code == 0
    assert np.allclose(np.diff(json.loads(out)['t']), 0.05)
    code, out, _ = _cli(capsys, 'trajectory', str(EXAMPLE))
    assert code == 0 and 'waypoint 4' in out and 'status 0' in out


def test_refused_waypoints_print_the_status_code(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / 'deep.yaml'
    f.write_text('waypoints:\n  - {position: [1, 0, 1]}\n  - {position: [1, 0, 6]}\n', encoding='utf-8')
    code, out, _ = _cli(capsys, 'trajectory', str(f), '--json')
    data = json.loads(out)
    assert code == 1 and data['status'] == -6 and 'waypoint 1' in data['message'] and data['t'] == []
    f.write_text('interpolation: 7\nwaypoints:\n  - {position: [1, 0, 1]}\n', encoding='utf-8')
    code, _, err = _cli(capsys, 'trajectory', str(f))
    assert code == 1 and 'status -1' in err


@pytest.mark.parametrize(
    'text, needle',
    [
        ('waypoints: [\n', 'not valid YAML'),
        ('- 1\n- 2\n', 'top level'),
        ('waypoints: {position: [1, 0, 1]}\n', 'must be a list'),
        ('waypoints:\n  - {position: [1, 0]}\n', 'waypoint 0'),
        ('waypoints:\n  - {position: [1, 0, 1], colour: red}\n', 'unknown keys'),
        ('start: {position: [0, 0]}\nwaypoints: []\n', 'start'),
    ],
)
def test_unusable_files_are_one_line_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, needle: str
) -> None:
    f = tmp_path / 'bad.yaml'
    f.write_text(text, encoding='utf-8')
    code, out, err = _cli(capsys, 'trajectory', str(f), '--json')
    assert code == 2 and out == ''
    assert needle in err and len(err.strip().splitlines()) == 1


def test_missing_file_and_unknown_vehicle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _cli(capsys, 'trajectory', str(tmp_path / 'nope.yaml'))
    assert code == 2 and 'no such file' in err
    code, _, err = _cli(capsys, 'trajectory', str(EXAMPLE), '--vehicle', 'auv99')
    assert code == 2 and 'unknown vehicle' in err


@pytest.mark.parametrize('example', sorted(EXAMPLE.parent.glob('*.yaml')), ids=lambda p: p.name)
def test_every_shipped_example_generates(example: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _cli(capsys, 'trajectory', str(example), '--json')
    assert code == 0, err
    assert json.loads(out)['status'] == 0


def test_relative_frames_example_lands_where_its_comments_say(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _cli(capsys, 'trajectory', str(EXAMPLE.parent / 'relative_frames.yaml'), '--json')
    assert code == 0
    data = json.loads(out)
    at = np.array(data['position'])[data['waypoint_index']]
    np.testing.assert_allclose(at, [[2, 0, 1], [2, 1.5, 1], [2, 1.5, 2], [0, 0, 1]], atol=1e-9)
