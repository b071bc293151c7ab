"""Vehicle configuration: shipped files load with vehicles.md values; bad cases fail in one line naming the key."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from proc_control.config import ConfigError, build_config, load_vehicle
from proc_control.config.loader import resolve_vehicle


def test_auv8_values_from_vehicles_md() -> None:
    cfg = load_vehicle('auv8')
    ph = cfg.physics
    assert (ph.mass, ph.volume, ph.rho, ph.g) == (35.42, 0.0365, 998.0, 9.81)
    assert ph.inertia[0, 0] == 0.5020 and ph.inertia[1, 2] == -0.0021 and ph.inertia[2, 1] == -0.0021
    assert ph.thrusters[0].position.tolist() == [0.292, 0.173, 0.082]
    assert ph.thrusters[5].angles_deg.tolist() == [0.0, 180.0, 0.0]
    assert (cfg.mpc.tmax, cfg.mpc.tmin, cfg.mpc.p, cfg.mpc.m, cfg.mpc.ts) == (30.0, -25.0, 10, 1, 0.1)
    assert cfg.mpc.gains['default'].ov.tolist() == [70, 60, 70, 90, 90, 90, 90, 0, 0, 0, 0, 0, 0]
    assert cfg.mpc.gains['c19'].mvr.tolist() == [0.1] * 4 + [0.3] * 4
    assert cfg.target_reached.time_in_tolerance == 3.0
    assert cfg.modes[19].behaviour == 'spacenav' and cfg.modes[2].behaviour == 'trajectory'
    assert cfg.trajectory.speed_profiles[1].linear_speed == 0.8


def test_auv7_and_seed_profile() -> None:
    auv7 = load_vehicle('auv7')
    assert auv7.physics.mass == 43.78 and auv7.physics.added_mass[0] == -12.4686
    seed = load_vehicle('auv8', profile='seed2021')
    assert (seed.mpc.tmax, seed.mpc.tmin, seed.mpc.p, seed.mpc.m, seed.mpc.ts) == (29.0, -24.0, 4, 2, 0.25)
    assert seed.mpc.gains['default'].ov[3] == 50 and seed.physics.mass == 35.42


def test_config_is_immutable() -> None:
    cfg = load_vehicle('auv8')
    with pytest.raises(ValueError, match='read-only'):
        cfg.physics.inertia[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cfg.physics.mass = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        cfg.mpc.gains['x'] = cfg.mpc.gains['default']  # type: ignore[index]


def test_sonia_flat_parameter_file_with_base(tmp_path: Path) -> None:
    path = tmp_path / 'AUV8.yaml'
    path.write_text(
        'base: auv8\n/proc_control/mpc/tmax : 40.0\n/proc_control/mpc/tmin : -30.0\n'
        "/proc_control/mpc/gains/default/ov : '30,30,30,45,45,45,45,0,0,0,0,0,0'\n"
        '/proc_control/mpc/gains/noDvl/mv : "0.2,0.2,0.2,0.2,0.2,0.2,0.2,0.2"\n'
    )
    cfg = load_vehicle(path)
    assert cfg.mpc.tmax == 40.0 and cfg.mpc.gains['default'].ov[0] == 30 and 'noDvl' not in cfg.mpc.gains
    assert cfg.physics.mass == 35.42


def test_overrides_as_from_the_parameter_server() -> None:
    cfg = load_vehicle('auv8', overrides={'/proc_control/physics/mass': 36.0, '/proc_control/mpc/p': 8})
    assert cfg.physics.mass == 36.0 and cfg.mpc.p == 8


def _base() -> dict:
    data, _ = resolve_vehicle('auv8')
    return data


def _set(data: dict, key: str, value) -> dict:
    node = data
    parts = key.split('/')
    for part in parts[:-1]:
        node = node[int(part)] if part.isdigit() else node[part]
    last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return data


_DELETE = object()
_BAD_INERTIA = '0.5, 0.1, 0, 0, 1.5, 0, 0, 0, 1.6'  # not symmetric
_INDEFINITE = '1, 0, 0, 0, -1, 0, 0, 0, 1'

CASES = [
    ('physics/mass', _DELETE, 'physics/mass: missing'),
    ('physics/mass', -3.0, 'physics/mass: must be positive'),
    ('physics/mass', 'heavy', 'physics/mass: expected a number'),
    ('physics/volume', 0, 'physics/volume: must be positive'),
    ('physics/I', '1, 2, 3', 'physics/I: expected 9 values, got 3'),
    ('physics/I', _BAD_INERTIA, 'physics/I: inertia matrix is not symmetric'),
    ('physics/I', _INDEFINITE, 'physics/I: inertia matrix is not positive definite'),
    ('physics/rg', '0, 0', 'physics/rg: expected 3 values, got 2'),
    ('physics/cdl', '1, 2, x, 4, 5, 6', 'physics/cdl: non-numeric element'),
    ('physics/added_mass', '1, 0, 0, 0, 0, 0', 'physics/added_mass: SNAME sign'),
    ('physics/thrusters/T3', '0.1, 0.2, 0.3, 45', 'physics/thrusters/T3: thruster row malformed: expected 6 values'),
    ('physics/thrusters/T8', _DELETE, 'physics/thrusters: expected 8 thrusters'),
    ('mpc/tmax', -1.0, 'mpc/tmin: thrust bounds must satisfy tmin < 0 < tmax'),
    ('mpc/p', 0, 'mpc/p: must be >= 1'),
    ('mpc/m', 12, 'mpc/m: control horizon m=12 exceeds prediction horizon p=10'),
    ('mpc/p', 2.5, 'mpc/p: expected an integer'),
    ('mpc/gains/default/ov', '1, 2, 3', 'mpc/gains/default/ov: expected 13 values, got 3'),
    ('mpc/gains/c10/mv', '-1,0,0,0,0,0,0,0', 'mpc/gains/c10/mv: weights must be >= 0'),
    ('mpc/gains/default', _DELETE, 'mpc/gains/default: missing'),
    ('target_reached/linear_tolerance', 0.0, 'target_reached/linear_tolerance: must be positive'),
    ('modes/19/gains', 'c99', "modes/19/gains: unknown gain set 'c99'"),
    ('modes/7', {'behaviour': 'dance'}, 'modes/7/behaviour: expected one of'),
    ('modes/0', {'behaviour': 'trajectory'}, 'modes/0: mode 0 must exist and be idle'),
    ('power/voltage', 48.0, 'power/voltage: T-200 tables cover 10-20 V'),
    ('power/pwm_neutral', 1000, 'power/pwm_neutral: must lie strictly between'),
    ('power/rs485_slave', 256, 'power/rs485_slave: an RS-485 slave address is a byte (0..255), got 256'),
    ('estimation/depth_gain', 2.0, 'estimation/depth_gain: must be in (0, 1]'),
    ('physics/rho', float('nan'), 'physics/rho: must be finite'),
    ('physics/thrust_scale', '1, 1, 1, 1, 1, 1, 1', 'physics/thrust_scale: expected 8 values, got 7'),
    ('physics/thrust_scale', '1,1,0,1,1,1,1,1', 'physics/thrust_scale: a scale per thruster T1..T8, each > 0; got T3'),
    ('physics/thrust_scale', '1, 1, 1, 1, 1, 1, 1, inf', 'physics/thrust_scale: values must be finite'),
]


@pytest.mark.parametrize(
    ('key', 'value', 'message'), CASES, ids=[c[2].split(':')[0] + '-' + str(i) for i, c in enumerate(CASES)]
)
def test_malformed_configuration_fails_with_one_line_naming_the_key(key: str, value, message: str) -> None:
    data = _set(_base(), key, value)
    with pytest.raises(ConfigError) as info:
        build_config(data, 'bad.yaml')
    text = str(info.value)
    assert '\n' not in text
    assert text.startswith('bad.yaml: ') and message in text, text


def test_file_level_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match='unknown vehicle'):
        load_vehicle('auv9')
    with pytest.raises(ConfigError, match='no such file'):
        load_vehicle(tmp_path / 'missing.yaml')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('physics: [1, 2\n')
    with pytest.raises(ConfigError, match=r'broken.yaml: line \d+: not valid YAML'):
        load_vehicle(broken)
    listy = tmp_path / 'list.yaml'
    listy.write_text(yaml.safe_dump([1, 2]))
    with pytest.raises(ConfigError, match='top level must be a mapping'):
        load_vehicle(listy)


def test_lists_and_comma_strings_are_equivalent() -> None:
    data = _base()
    data['physics']['rg'] = [0.0028, 0.0001, 0.0222]
    assert np.array_equal(build_config(data).physics.rg, load_vehicle('auv8').physics.rg)
