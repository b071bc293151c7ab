"""The strip-theory added-mass prior (seed §5.3, proc_control.model.added_mass) and ``analyze --added-mass``."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from proc_control.cli_support import run_cli
from proc_control.config import ConfigError, load_vehicle
from proc_control.model.added_mass import (
    AddedMassError,
    added_mass_prior,
    spheroid_surge_factor,
    strip_theory_added_mass,
)

CONFIG = Path(__file__).resolve().parents[1] / 'proc_control' / 'config'


def _analyze(*argv: str) -> int:
    from proc_control.__main__ import COMMANDS

    return run_cli('proc_control', 'proc_control', COMMANDS, ['analyze', *argv])


def test_surge_factor_is_lambs_k1_of_the_prolate_spheroid():
    # Lamb's k1 (Fossen 1994 table 2.1 / Imlay 1961): a sphere 0.5; length/diameter 2, 5 and 10
    for ratio, k1 in ((1.0, 0.5), (2.0, 0.210), (5.0, 0.059), (10.0, 0.021)):
        assert spheroid_surge_factor(2.0 * ratio, 1.0) == pytest.approx(k1, abs=6e-4)


def test_a_circular_cylinder_has_its_displaced_mass_across_and_nothing_in_roll():
    rho, r, L = 1000.0, 0.1, 2.0
    d = -strip_theory_added_mass(rho, L, 2 * r, 2 * r)
    displaced = rho * math.pi * r * r * L  # the 2-D circle's added mass is its displaced mass (Ca = 1)
    assert d[1] == pytest.approx(displaced) and d[2] == pytest.approx(displaced)
    assert d[3] == pytest.approx(0.0, abs=1e-12)
    assert d[4] == pytest.approx(displaced * L**2 / 12) and d[5] == pytest.approx(displaced * L**2 / 12)
    # surge: the spheroid of the same length and radius, length/diameter 10
    assert d[0] == pytest.approx(spheroid_surge_factor(L, r) * rho * 4 / 3 * math.pi * (L / 2) * r * r)


def test_an_elliptic_section_swaps_sway_and_heave_with_its_axes_and_rolls():
    wide = -strip_theory_added_mass(998.0, 0.6, 0.4, 0.2)
    tall = -strip_theory_added_mass(998.0, 0.6, 0.2, 0.4)
    assert wide[2] > wide[1] and wide[2] == pytest.approx(tall[1]) and wide[1] == pytest.approx(tall[2])
    assert wide[3] == pytest.approx(998.0 * math.pi * (0.2**2 - 0.1**2) ** 2 / 8 * 0.6)
    with pytest.raises(AddedMassError, match='width must be a positive number'):
        strip_theory_added_mass(998.0, 0.6, 0.0, 0.3)


def test_the_vehicle_files_give_a_hull_and_the_prior_is_negative_sname():
    for name in ('auv8', 'auv7'):
        ph = load_vehicle(name).physics
        assert ph.hull_length and ph.hull_width
        prior = added_mass_prior(ph)
        assert prior.shape == (6,) and np.all(prior <= 0)
        # the assumed envelopes displace the file's volume within 5 % (elliptic cylinder)
        assert math.pi / 4 * ph.hull_length * ph.hull_width * ph.sub_height == pytest.approx(ph.volume, rel=0.05)
    with pytest.raises(AddedMassError, match='no physics/hull'):
        added_mass_prior(dataclasses.replace(load_vehicle('auv8').physics, hull_length=None))


def test_the_loader_validates_the_hull(tmp_path: Path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('base: auv8\nphysics: {hull: {length: -1.0, width: 0.3}}\n')
    with pytest.raises(ConfigError, match='physics/hull/length'):
        load_vehicle(str(bad))
    bad.write_text('base: auv8\nphysics: {hull: {length: 0.6, widht: 0.3}}\n')
    with pytest.raises(ConfigError, match='physics/hull/widht: unknown key'):
        load_vehicle(str(bad))


def test_analyze_added_mass_prints_the_prior_beside_the_file(capsys: pytest.CaptureFixture[str], tmp_path: Path):
    assert _analyze('--added-mass', '--json') == 0
    out = json.loads(capsys.readouterr().out)
    ph = load_vehicle('auv8').physics
    assert out['strip_theory'] == pytest.approx(added_mass_prior(ph).tolist(), abs=1e-6)
    assert out['vehicle_file'] == ph.added_mass.tolist() and out['hull_m']['height'] == ph.sub_height
    assert _analyze('--added-mass') == 0
    text = capsys.readouterr().out
    assert 'strip theory' in text and 'heave   Z_wdot' in text and f'{ph.added_mass[2]:14.4f}' in text
    # a vehicle file without a hull: one line naming what is missing, exit 2
    lines = (CONFIG / 'auv8.yaml').read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.strip().startswith('hull:'))
    nohull = tmp_path / 'nohull.yaml'
    nohull.write_text('\n'.join(lines[:start] + lines[start + 3 :]) + '\n')
    assert _analyze('--added-mass', '--vehicle', str(nohull)) == 2
    assert 'no physics/hull' in capsys.readouterr().err
