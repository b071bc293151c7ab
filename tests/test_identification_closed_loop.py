"""Closed loop after system identification (issue 16, sim.identification): simulation1 on the hidden plant
(sim/overlays/identification_truth.yaml) flown with the unmodified auv8.yaml, with the file identified from the pool
plan recorded on that plant, and with the true constants themselves. Slow: a 337 s session, identify, six flights."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.identification import compare, identify, record_session

SEEDS = (1, 2)


@pytest.mark.slow
def test_simulation1_with_the_identified_file_flies_as_well_as_the_file_and_the_truth(tmp_path: Path):
    bag = record_session(tmp_path / 'session')
    identified = tmp_path / 'identified.yaml'
    identify([bag], identified)
    result = compare(identified, seeds=SEEDS)
    for run in result['runs']:
        file, ident, best = run['vehicle_file'], run['identified'], run['truth']
        print(f'seed {run["seed"]}: file {file}\n  identified {ident}\n  truth {best}')  # the figures, with -s
        for row in (file, ident):  # simulation1's acceptance (issue 4) holds on this plant for both files
            assert row['final_position_error_m'] <= 0.05 and row['rms_position_error_m'] <= 0.10
            assert row['final_attitude_error_deg'] <= 2.0 and row['max_thrust_violation_n'] == 0.0
            assert row['target_reached'] is True
        # the acceptance: at least as good as the unmodified file in rms position and attitude (measured on seeds
        # 1-5: position -2 to -8 %, attitude -13 to -37 %); the final position within 1 mm (seed 3: +0.3 mm)
        assert ident['rms_position_error_m'] <= file['rms_position_error_m']
        assert ident['rms_attitude_error_deg'] <= file['rms_attitude_error_deg']
        assert ident['final_position_error_m'] <= file['final_position_error_m'] + 1e-3
        # every metric within 5 % of what the true constants give: the identified model is as good as a model gets
        for key in ('rms_position_error_m', 'final_position_error_m', 'rms_attitude_error_deg'):
            assert ident[key] == pytest.approx(best[key], rel=0.05, abs=1e-3), key
