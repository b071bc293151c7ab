"""bag_tools sweep: gain sets x recordings through replay on Dask, the comparison per pair, rerun commands."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest
import yaml

from bag_tools.__main__ import COMMANDS
from bag_tools.batch import read_results
from proc_control.cli_support import run_cli
from proc_control.config import load_vehicle

pytest.importorskip('distributed')
STIFF = ','.join(['1.5'] * 8)


def bag_tools(*args: str) -> int:
    return run_cli('bag_tools', 'test', COMMANDS, list(args))


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4 s station-keeping run (mode 11: gain set c11) recorded by the simulator."""
    from sim.runner import run_scenario
    from sim.scenario import load_scenario

    path = tmp_path_factory.mktemp('sim') / 'station_keeping.bag'
    run_scenario(load_vehicle('auv8'), load_scenario('station_keeping').with_options(duration=4.0), path)
    return path


def test_sweep_compares_every_gain_set_with_the_recording_and_each_row_reruns(sim_bag, tmp_path, capsys):
    gains = tmp_path / 'gains.yaml'
    gains.write_text(yaml.safe_dump({
        'sets': {'baseline': {}, 'stiff_rate': {'mpc.gains.c11.mvr': STIFF}},
        'grid': {'mpc.gains.c11.ov': ['30,30,30,45,45,45,45,0,0,0,0,0,0', '90,90,90,45,45,45,45,0,0,0,0,0,0']},
    }))  # fmt: skip
    out = tmp_path / 'sweep'
    assert bag_tools('sweep', str(sim_bag), '--gains', str(gains), '--out', str(out), '--workers', '2', '--json') == 0
    summary = json.loads(capsys.readouterr().out)
    rows = {r['gains']: r for r in read_results(out / 'results.csv')}
    assert len(rows) == 4 and {r['status'] for r in rows.values()} == {'ok'}
    base = rows['baseline']
    assert base['thruster_pwm_samples'] == 40 and base['thruster_pwm_missing'] == 0
    assert base['thruster_pwm_max'] <= 1.0 and base['thrust_command_rms'] < 1e-6  # the unchanged controller
    assert rows['stiff_rate']['thrust_command_rms'] > 0.01  # other gains, other commands
    same = next(r for name, r in rows.items() if name.startswith('ov=30,30,30,45'))  # c11's own ov: no change
    other = next(r for name, r in rows.items() if name.startswith('ov=90'))
    assert same['thrust_command_rms'] < 1e-6 < other['thrust_command_rms']
    assert summary['sets']['stiff_rate']['thrust_command_rms_mean'] == pytest.approx(
        rows['stiff_rate']['thrust_command_rms'], abs=1e-6
    )
    # the row's command reruns that pair alone (vehicle file gains/<set>.yaml: base auv8 + the overlay)
    argv = shlex.split(rows['stiff_rate']['command'])
    assert argv[:4] == ['python', '-m', 'bag_tools', 'replay']
    argv[argv.index('--out') + 1] = str(tmp_path / 'rerun.bag')
    assert yaml.safe_load(Path(argv[argv.index('--vehicle') + 1]).read_text()) == {
        'base': 'auv8', 'mpc': {'gains': {'c11': {'mvr': STIFF}}}
    }  # fmt: skip
    assert bag_tools(*argv[3:], '--json') == 0
    rerun = json.loads(capsys.readouterr().out)['comparison']['thrust_command']
    assert rerun['rms_all'] == pytest.approx(rows['stiff_rate']['thrust_command_rms'], rel=1e-12)


def test_a_gain_set_that_is_not_a_valid_vehicle_is_refused_before_anything_runs(sim_bag, tmp_path, capsys):
    gains = tmp_path / 'gains.yaml'
    gains.write_text(yaml.safe_dump({'sets': {'short': {'mpc.gains.c11.mv': '1,2'}}}))
    assert bag_tools('sweep', str(sim_bag), '--gains', str(gains), '--out', str(tmp_path / 'o')) == 2
    err = capsys.readouterr().err
    assert 'gain set short' in err and 'mpc/gains/c11/mv' in err
    assert not (tmp_path / 'o' / 'results.csv').exists()
    assert bag_tools('sweep', str(tmp_path / 'none.bag'), '--gains', str(gains), '--out', str(tmp_path / 'o')) == 2
