"""Unknown keys are refused with the key path and a close match, in vehicle files, profiles and ROS parameters."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from conftest import RosMaster, free_port
from proc_control.config import ConfigError, load_vehicle
from proc_control.config.loader import PARAMETER_SERVER, SONIA_UNUSED_KEYS, resolve_vehicle, unknown_keys


def _refused(vehicle: str | Path, profile: str | Path | None = None, overrides: dict | None = None) -> str:
    with pytest.raises(ConfigError) as info:
        load_vehicle(vehicle, profile, overrides)
    text = str(info.value)
    assert '\n' not in text
    return text


def _file(tmp_path: Path, text: str, name: str = 'mine.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ('text', 'expected'),
    [
        ('base: auv8\nmpc: {tmx: 20}\n', 'mpc/tmx: unknown key (did you mean mpc/tmax?)'),
        ('base: auv8\nphysics: {mas: 30}\n', 'physics/mas: unknown key (did you mean physics/mass?)'),
        ('base: auv8\nmcp: {tmax: 20}\n', 'mcp/tmax: unknown key (did you mean mpc/tmax?)'),
        ('base: auv8\n/proc_control/mpc/tmx: 20\n', 'mpc/tmx: unknown key (did you mean mpc/tmax?)'),  # SONIA's flat
        ("base: auv8\nmpc: {gains: {default: {ovv: '1'}}}\n", 'mpc/gains/default/ovv: unknown key (did you mean '),
        ('base: auv8\nmodes: {10: {behaviour: trajectory, gain: c10}}\n', 'modes/10/gain: unknown key (did you mean '),
        ('base: auv8\nsafety: {imu_timout: 0.3}\n', 'safety/imu_timout: unknown key (did you mean safety/imu_t'),
        ('base: auv8\ncolour: blue\n', 'colour: unknown key'),
    ],
)
def test_vehicle_file_unknown_key(tmp_path: Path, text: str, expected: str) -> None:
    path = _file(tmp_path, text)
    message = _refused(path)
    assert message.startswith(f'{path}: ') and expected in message, message


def test_suggestions_name_the_right_key(tmp_path: Path) -> None:
    assert _refused(_file(tmp_path, "base: auv8\nmpc: {gains: {default: {ovv: '1'}}}\n")).endswith(
        '(did you mean mpc/gains/default/ov?)'
    )
    assert _refused(_file(tmp_path, 'base: auv8\nmodes: {10: {behaviour: trajectory, gain: c10}}\n')).endswith(
        '(did you mean modes/10/gains?)'
    )
    assert _refused(_file(tmp_path, 'base: auv8\ncolour: blue\n')).endswith('colour: unknown key')


def test_a_full_file_with_a_misspelt_required_key_names_the_typo(tmp_path: Path) -> None:
    """Without base:, tmax is then missing: the error is the misspelling, not "mpc/tmax: missing"."""
    data, _ = resolve_vehicle('auv8')
    data['mpc']['tmx'] = data['mpc'].pop('tmax')
    path = _file(tmp_path, yaml.safe_dump(data))
    assert _refused(path) == f'{path}: mpc/tmx: unknown key (did you mean mpc/tmax?)'
    del data['mpc']['tmx']  # really missing, and nothing like it: the plain message stays
    path = _file(tmp_path, yaml.safe_dump(data), 'missing.yaml')
    assert _refused(path) == f'{path}: mpc/tmax: missing'


def test_profile_unknown_key_names_the_profile(tmp_path: Path) -> None:
    profile = _file(tmp_path, 'mpc: {p: 4, tmx: 20}\n', 'prof.yaml')
    assert _refused('auv8', profile) == f'{profile}: mpc/tmx: unknown key (did you mean mpc/tmax?)'


def test_parameter_unknown_key_in_sonias_names() -> None:
    with pytest.raises(ConfigError) as info:
        load_vehicle('auv8', None, {'/proc_control/mpc/tmx': 5, '/proc_control/physics/mass': 36.0}, PARAMETER_SERVER)
    assert str(info.value) == (
        'parameter server: /proc_control/mpc/tmx: unknown key (did you mean /proc_control/mpc/tmax?)'
    )
    # nested overrides (bag_tools sweep's gain sets) are named as such, in their own form
    assert _refused('auv8', overrides={'mpc': {'tmx': 5}}) == 'overrides: mpc/tmx: unknown key (did you mean mpc/tmax?)'


def test_what_sonias_own_files_carry_still_loads(tmp_path: Path) -> None:
    """SONIA's unused pose keys and partial gain sets (noDvl: mv only) are SONIA's names, not typos."""
    assert set(SONIA_UNUSED_KEYS) <= {'physics/hydro_pose', 'physics/sonar_pose'}
    path = _file(
        tmp_path,
        'base: auv8\n/proc_control/physics/hydro_pose: "0.1, 0, 0.1"\n'
        '/proc_control/mpc/gains/noDvl/mv: "0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2"\nname: mine\n'
        'topics: {imu: /my/imu}\n',
    )
    cfg = load_vehicle(path, 'seed2021', {'/proc_control/mpc/tmax': 28.0})
    assert cfg.name == 'mine' and cfg.mpc.tmax == 28.0 and cfg.topics['imu'] == '/my/imu'
    for vehicle in ('auv8', 'auv7'):
        data, _ = resolve_vehicle(vehicle)
        assert unknown_keys(data, set()) != []  # the check itself sees keys...
        load_vehicle(vehicle, 'seed2021')  # ...and every shipped key is a known one


def _run(python: str, master: RosMaster, *extra: str) -> subprocess.CompletedProcess[str]:
    env = {**master.env, 'PROC_CONTROL_HEALTH_PORT': str(free_port())}
    return subprocess.run(
        [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--duration', '20', *extra],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_rosparam_unknown_key_stops_the_node_at_start(rosmaster: RosMaster, python: str) -> None:
    subprocess.run(['rosparam', 'set', '/proc_control/mpc/tmx', '5'], env=rosmaster.env, check=True, timeout=30)
    proc = _run(python, rosmaster)
    assert proc.returncode == 2, proc.stderr[-2000:]
    last = proc.stderr.strip().splitlines()[-1]
    assert last == (
        'proc_control run: parameter server: /proc_control/mpc/tmx: unknown key (did you mean /proc_control/mpc/tmax?)'
    )
    assert 'Traceback' not in proc.stderr
