"""The acceptance of issue 16 on an identify summary, shared by the offline and the ROS-path tests of the shipped
plan: the hidden truth (sim/overlays/identification_truth.yaml, the one definition) and the issue's bounds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from proc_control.config import load_vehicle

TRUTH_OVERLAY = Path(__file__).resolve().parents[1] / 'sim' / 'overlays' / 'identification_truth.yaml'
TRUTH = yaml.safe_load(TRUTH_OVERLAY.read_text())['plant']['physics']
DOF = ('surge', 'sway', 'heave', 'roll', 'pitch', 'yaw')


def truth() -> dict[str, np.ndarray]:
    """The hidden plant's constants: auv8.yaml's scaled (or, for rb, offset) as the overlay says."""
    ph = load_vehicle('auv8').physics
    out = {k: np.asarray(getattr(ph, k), dtype=float) * np.asarray(TRUTH[k]['scale']) for k in ('cdl', 'cdq')}
    out['added_mass'] = np.asarray(ph.added_mass) * np.asarray(TRUTH['added_mass']['scale'])
    out['volume'] = np.array([ph.volume * TRUTH['volume']['scale']])
    out['rb'] = np.asarray(ph.rb) + np.asarray(TRUTH['rb']['offset'])
    return out


def estimate(summary: dict, name: str) -> dict:
    return next(e for e in summary['estimates'] if e['name'] == name)


def issue_checks() -> list[tuple[str, float, float | None]]:
    """(estimate name, true value, relative bound; None: rb's 2 mm) of every value the issue bounds."""
    true_values = truth()
    checks: list[tuple[str, float, float | None]] = [('volume', float(true_values['volume'][0]), 0.01)]
    checks += [(f'rb[{a}]', float(true_values['rb'][i]), None) for i, a in enumerate('xy')]
    checks += [(f'cdl[{DOF[i]}]', float(true_values['cdl'][i]), 0.15) for i in (0, 1, 2, 5)]
    checks += [(f'added_mass[{DOF[i]}]', float(true_values['added_mass'][i]), 0.30) for i in (0, 1, 2)]
    return checks


def assert_issue_bounds(summary: dict, nrmse: bool = True) -> None:
    """Volume within 1 %, rb x and y within 2 mm, cdl of surge, sway, heave and yaw within 15 %, added mass of surge,
    sway and heave within 30 %, each true value inside 3 standard errors; with ``nrmse``,
    held-out open-loop velocity NRMSE with the identified file at most half the vehicle file's on those four axes."""
    for name, true, rel in issue_checks():
        e = estimate(summary, name)
        assert e['identified'], (name, e['note'])
        bound = 0.002 if rel is None else rel * abs(true)
        assert abs(e['value'] - true) <= bound and abs(e['value'] - true) <= 3 * e['se'], (name, e, true)
    if nrmse:
        fq = summary['fit_quality']
        for d in ('surge', 'sway', 'heave', 'yaw'):
            assert fq['identified']['open_loop_nrmse'][d] <= 0.5 * fq['vehicle_file']['open_loop_nrmse'][d], d
