"""Seed fidelity (issue 18): the seed2021 profile's weights in the modes the scenarios run, the seed's thruster sign
and linear study (§6.1, §6.2) reproduced with its 2021 model (vehicle auv8_2021), `analyze --at`."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bag_tools.reader import open_reader
from proc_control import cmd_analyze
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap, default_types
from proc_control.model import VehicleModel
from proc_control.model.analysis import ZERO_POLE_TOLERANCE, floating_study

TABLEAU_7 = {
    'ov': [70, 60, 70, 50, 50, 50, 50, 0, 0, 0, 0, 0, 0],
    'mv': [0.2] * 8,
    'mvr': [0.1] * 4 + [0.3] * 4,
}
# seed §6.1–6.3 as printed: the floating equilibrium, the dynamic rows of B (u v w p q r × T1..T8), the poles
SEED_X_SS = (0.2243, -0.02362, -0.00787)  # z (m), φ, θ (rad)
SEED_B = np.array(
    [
        [0.02123, 0.02123, 0.01984, 0.01984, 0.002735, 0.002785, -0.002796, -0.002724],
        [-0.02018, 0.02075, -0.02074, 0.02019, 0.003023, -0.00302, -0.002803, 0.0028],
        [0, 0, 0, 0, 0.02969, -0.02989, 0.02925, -0.02904],
        [0.01516, -0.01167, 0.0117, -0.01514, 0.1119, -0.1118, -0.1038, 0.1037],
        [0.01144, 0.01147, 0.01085, 0.01088, -0.1012, -0.1032, 0.1035, 0.101],
        [-0.2357, -0.2377, 0.2326, 0.2306, -0.0007, 0.001002, 0.0006211, -0.0009375],
    ]
)
SEED_POLES = sorted(
    [0, 0, 0, 0, -10.3468, -1.9938 + 4.6887j, -1.9938 - 4.6887j, -3.4244 - 4.4289j, -3.4244 + 4.4289j, -1.3006,
     -2.0618, -1.7292],
    key=lambda p: (p.real, p.imag),
)  # fmt: skip


def test_profile_runs_the_seed_weights_in_every_mpc_mode_the_scenarios_use() -> None:
    cfg = load_vehicle('auv8', profile='seed2021')
    for number in (2, 10, 11, 30, 40):
        gains = cfg.mpc.gains[cfg.modes[number].gains]
        for part, expected in TABLEAU_7.items():
            np.testing.assert_array_equal(getattr(gains, part), expected, err_msg=f'mode {number} {part}')
    # every MPC mode of the vehicle (a mode added later too) runs one of the seed's sets, or the uploaded one
    for number, mode in cfg.modes.items():
        assert mode.gains in (None, 'runtime', 'seed2021', 'seed2021_velocity'), (number, mode.gains)
    velocity = cfg.mpc.gains[cfg.modes[19].gains]
    np.testing.assert_array_equal(velocity.ov, [0] * 7 + TABLEAU_7['ov'][:6])
    assert cfg.modes[1].gains == cfg.modes[19].gains and cfg.modes[31].gains == 'runtime'
    # the physics stay the vehicle's (2023)
    assert cfg.physics.mass == load_vehicle('auv8').physics.mass == 35.42
    # without the profile, mode 10 runs SONIA's c10
    assert load_vehicle('auv8').modes[10].gains == 'c10'


def test_sim_run_simulation1_with_the_profile_records_the_seed_weights(tmp_path: Path) -> None:
    out = tmp_path / 'run'
    cmd = [sys.executable, '-m', 'sim', 'run', 'simulation1', '--profile', 'seed2021', '--out', str(out)]
    res = subprocess.run([*cmd, '--duration', '4', '--no-plots'], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    types, topic = default_types(), TopicMap.default().name('controller_info')
    with open_reader(out / 'simulation1.bag') as reader:
        ids = {c for c, info in reader.connections.items() if info.topic == topic}
        infos = [types.deserialize(d, reader.connections[c].typename) for _, c, d in reader.messages() if c in ids]
    in_mode_10 = [m for m in infos if m.mpc_mode == 10]
    assert in_mode_10, [m.mpc_mode for m in infos]
    for m in in_mode_10:
        np.testing.assert_array_equal(m.currentGains.OV, TABLEAU_7['ov'])
        np.testing.assert_array_equal(m.currentGains.MV, TABLEAU_7['mv'])
        np.testing.assert_array_equal(m.currentGains.MVR, TABLEAU_7['mvr'])
        assert (m.currentGains.max_thrust, m.currentGains.min_thrust) == (29.0, -24.0)


@pytest.fixture(scope='module')
def seed_point():
    return floating_study(VehicleModel.from_physics(load_vehicle('auv8_2021').physics))


def test_the_seed_2021_model_reproduces_its_linear_study(seed_point) -> None:
    """§6.1: x_ss; §6.3: the poles; §6.2: B within 0.6 % (3.4 % for T1–T4 in r: the seed's symbolic matrix had
    slightly other yaw arms for T1–T4); controllability and observability ranks 12 (§6.4, §6.5)."""
    x = seed_point.equilibrium
    np.testing.assert_allclose(x[2:5], SEED_X_SS, atol=5e-5)
    np.testing.assert_array_equal(x[[0, 1, 5]], 0.0)
    np.testing.assert_array_equal(seed_point.thrust, 0.0)
    np.testing.assert_allclose(seed_point.poles, SEED_POLES, atol=1e-4)
    B = seed_point.B[6:]
    np.testing.assert_allclose(B[2, :4], 0.0, atol=1e-4)  # printed 0: only couplings through M⁻¹
    nz = SEED_B != 0
    ratio = B[nz] / SEED_B[nz]
    assert np.all(np.sign(B[nz]) == np.sign(SEED_B[nz]))
    assert np.abs(ratio - 1).max() < 0.035
    np.testing.assert_allclose(B[:5], SEED_B[:5], rtol=6e-3, atol=6e-5)
    np.testing.assert_array_equal(seed_point.B[:6], 0.0)
    assert seed_point.controllability_rank == 12 and seed_point.observability_rank == 12
    # A, a few entries of the printed matrix: restoring roll/pitch, damping, a coupling
    A = seed_point.A
    for (i, j), value in {(9, 3): -31.2, (10, 4): -25.92, (6, 6): -1.344, (11, 11): -10.35, (6, 4): 1.562}.items():
        assert A[i, j] == pytest.approx(value, rel=2e-3)
    np.testing.assert_array_equal(A[:, [0, 1, 2, 5]], 0.0)  # the four zero columns the seed notes


def test_the_2023_vehicle_has_the_opposite_vertical_thruster_sign() -> None:
    """auv8.yaml (SONIA's rows through ThrusterVector.m, as flown) against the seed's B: T1–T4 agree in sign, T5–T8
    are opposite in w, p, q (and u, v); the profile keeps the 2023 sign (it changes the controller only)."""
    model = VehicleModel.from_physics(load_vehicle('auv8', profile='seed2021').physics)
    B = model.M_inv_T
    for row in (2, 3, 4):  # w, p, q
        assert np.all(np.sign(B[row, 4:]) == -np.sign(SEED_B[row, 4:]))
    assert np.all(np.sign(B[[0, 1, 3, 4, 5], :4]) == np.sign(SEED_B[[0, 1, 3, 4, 5], :4]))
    np.testing.assert_allclose(model.T[2, 4:], [-1, 1, -1, 1])
    seed = VehicleModel.from_physics(load_vehicle('auv8_2021').physics)
    np.testing.assert_allclose(seed.T[2, 4:], [1, -1, 1, -1])
    np.testing.assert_allclose(seed.T[:, :4], model.T[:, :4], atol=0.02)  # same horizontal geometry, other rg


def run_analyze(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, '-m', 'proc_control', 'analyze', *args], capture_output=True, text=True, timeout=60
    )


def analyze_text(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    """The command in this process (its CLI is checked once by subprocess below)."""
    parser = argparse.ArgumentParser()
    cmd_analyze.add_arguments(parser)
    assert cmd_analyze.run(parser.parse_args(list(args))) == 0
    return capsys.readouterr().out


def test_analyze_at_floating_and_both(seed_point, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    res = run_analyze('--vehicle', 'auv8_2021', '--at', 'floating', '--json')
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert set(out) == {'thruster_matrix', 'floating_equilibrium', 'floating'}
    np.testing.assert_allclose(out['floating']['A'], seed_point.A)
    np.testing.assert_allclose(out['floating']['B'], seed_point.B)
    assert out['floating']['controllability_rank'] == 12
    text = analyze_text(capsys, '--vehicle', 'auv8_2021')  # default: both points
    assert '== Trim point' in text and '== Floating point' in text
    assert 'z = 0.2243 m, φ = -0.02362 rad, θ = -0.00787 rad' in text
    assert text.count('Controllability rank 12 / 12') == 2
    assert text.count(f'(4 at zero, |λ| < {ZERO_POLE_TOLERANCE:g})') == 2
    assert 'vertical thrusters: T5 pushes down, T6 lifts, T7 pushes down, T8 lifts' in text  # the seed's sign
    trim_only = analyze_text(capsys, '--at', 'trim', '--profile', 'seed2021')
    assert '== Trim point' in trim_only and 'Floating point' not in trim_only
    assert 'vertical thrusters: T5 lifts, T6 pushes down, T7 lifts, T8 pushes down' in trim_only  # AUV8's, kept
    heavy = tmp_path / 'heavy.yaml'
    heavy.write_text('base: auv8\nphysics: {volume: 0.027}\n')  # seed §5.2: 27 L, it sinks
    assert json.loads(analyze_text(capsys, '--vehicle', str(heavy), '--at', 'floating', '--json'))['floating'] is None
    assert 'none, the vehicle sinks' in analyze_text(capsys, '--vehicle', str(heavy), '--at', 'floating')


def test_running_the_2021_model_outside_the_simulator_warns() -> None:
    cmd = [sys.executable, '-m', 'proc_control', 'run', '--vehicle', 'auv8_2021', '--duration', '0.2']
    res = subprocess.run(
        [*cmd, '--health-port', '0'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    assert "auv8_2021 is the seed's 2021 model" in res.stderr and 'not for the vehicle' in res.stderr
