"""Linear study of seed §6 and the `python -m proc_control analyze` command."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model import ModelError, VehicleModel, g, quat_from_euler
from proc_control.model.analysis import ZERO_POLE_TOLERANCE, floating_equilibrium, linear_study
from proc_control.model.buoyancy import bounded_buoyancy, submerged_volume
from proc_control.model.euler import f_euler

KEYS = {
    'thruster_matrix',
    'trim_thrust',
    'equilibrium',
    'A',
    'B',
    'poles',
    'controllability_rank',
    'observability_rank',
    'floating_equilibrium',
}


@pytest.fixture(scope='module', params=['auv8', 'auv7'])
def study(request):
    model = VehicleModel.from_physics(load_vehicle(request.param).physics)
    return model, linear_study(model)


def test_four_zero_poles_others_stable_full_ranks(study):
    _, s = study
    zero = np.abs(s.poles) < ZERO_POLE_TOLERANCE
    assert int(zero.sum()) == 4
    assert np.all(s.poles[~zero].real < -1e-3)
    assert s.controllability_rank == 12
    assert s.observability_rank == 12
    # the zero poles come from the x, y, z, ψ columns (pure integrations, seed §6.3)
    np.testing.assert_array_equal(s.A[:, [0, 1, 2, 5]], 0.0)


def test_trim_cancels_restoring_forces(study):
    model, s = study
    np.testing.assert_allclose(s.equilibrium, [0, 0, 1.0, *np.zeros(9)])
    g0 = g(model, quat_from_euler(0, 0, 0))
    np.testing.assert_allclose(model.T @ s.trim_thrust, g0, atol=1e-10)
    assert abs(g0[2] - (model.B - model.W)) < 1e-9 and model.B > model.W
    np.testing.assert_allclose(f_euler(model, s.equilibrium, s.trim_thrust), 0.0, atol=1e-10)
    # least squares = minimum norm: no horizontal thrust is needed for a vertical force and roll/pitch moments
    np.testing.assert_allclose(s.trim_thrust[:4], 0.0, atol=1e-9)
    np.testing.assert_allclose(s.B[6:], model.M_inv @ model.T, atol=1e-12)


def test_floating_equilibrium_of_the_plant(study):
    model, s = study
    fe = s.floating_equilibrium
    np.testing.assert_array_equal(fe, floating_equilibrium(model))
    buoyancy = bounded_buoyancy(model)
    assert abs(buoyancy(fe[2]) - model.W) < 1e-9
    assert 0.0 < fe[2] < model.sub_height
    np.testing.assert_allclose(f_euler(model, fe, np.zeros(8), buoyancy=buoyancy), 0.0, atol=1e-9)


def test_submerged_volume_shape():
    V, H = 0.0365, 0.3
    assert submerged_volume(H / 2, V, H) == pytest.approx(V / 2)
    assert submerged_volume(0.0, V, H) < 0.003 * V
    assert submerged_volume(H, V, H) > 0.997 * V
    assert submerged_volume(-1.0, V, H) >= 0.0 and submerged_volume(5.0, V, H) == pytest.approx(V)


def run_analyze(*args):
    return subprocess.run(
        [sys.executable, '-m', 'proc_control', 'analyze', *args], capture_output=True, text=True, timeout=60
    )


def test_cli_json_contract():
    res = run_analyze('--vehicle', 'auv8', '--json')
    assert res.returncode == 0, res.stderr
    assert res.stdout.count('\n') == 1
    out = json.loads(res.stdout)
    assert set(out) == KEYS | {'floating'}  # --at both (default): the trim point's keys and the floating point
    assert set(out['floating']) == {'equilibrium', 'thrust', 'residual', 'A', 'B', 'poles', 'controllability_rank',
                                    'observability_rank'}  # fmt: skip
    assert out['floating']['equilibrium'] == out['floating_equilibrium']
    assert np.array(out['thruster_matrix']).shape == (6, 8)
    assert np.array(out['A']).shape == (12, 12) and np.array(out['B']).shape == (12, 8)
    assert len(out['trim_thrust']) == 8 and len(out['equilibrium']) == 12 and len(out['floating_equilibrium']) == 12
    poles = np.array(out['poles'])
    assert poles.shape == (12, 2)
    assert int((np.hypot(poles[:, 0], poles[:, 1]) < ZERO_POLE_TOLERANCE).sum()) == 4
    assert out['controllability_rank'] == 12 and out['observability_rank'] == 12
    ref = linear_study(VehicleModel.from_physics(load_vehicle('auv8').physics))
    np.testing.assert_allclose(out['A'], ref.A)
    np.testing.assert_allclose(out['trim_thrust'], ref.trim_thrust)


def test_cli_readable_report_and_errors():
    res = run_analyze('--vehicle', 'auv7')
    assert res.returncode == 0, res.stderr
    assert 'Poles (4 at zero' in res.stdout and 'Controllability rank 12 / 12' in res.stdout
    bad = run_analyze('--vehicle', 'no_such_vehicle')
    assert bad.returncode == 2
    assert 'no_such_vehicle' in bad.stderr and 'Traceback' not in bad.stderr and bad.stderr.count('\n') == 1


def test_sinking_vehicle_has_no_floating_equilibrium():
    physics = load_vehicle('auv8').physics
    heavy = VehicleModel.from_physics(dataclasses.replace(physics, volume=0.027))  # seed §5.2: 27 L, it sinks
    with pytest.raises(ModelError, match='does not float'):
        floating_equilibrium(heavy)
    s = linear_study(heavy)
    assert s.floating_equilibrium is None and s.to_dict()['floating_equilibrium'] is None
    assert (heavy.T @ s.trim_thrust)[2] < 0  # trim pushes up
    assert s.zero_poles == 4 and s.controllability_rank == 12
