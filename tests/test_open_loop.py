"""Open-loop scenarios (mode 0, the open-loop modes 20/21 with a scripted twist; seed figures 21–22): they run to the
end, the metrics that need a reference are not applicable, and the scripted twist reaches the thrusters."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.model import VehicleModel
from sim.metrics import REFERENCE_METRICS
from sim.runner import run_scenario
from sim.scenario import ScenarioError, TwistSegment, load_scenario, parse_scenario, twist_at

CFG = load_vehicle('auv8')
ROOT = Path(__file__).resolve().parents[1]


def _open(**extra: object) -> dict:
    return {'name': 'ol', 'duration': 6.0, 'mode': 20, 'start': {'position': [0, 0, 1]}, **extra}


def test_twist_segments_shapes_and_sum():
    step, doublet = TwistSegment(0, 1.0, 2.0, 'step', 0.5), TwistSegment(0, 2.0, 2.0, 'doublet', 0.8)
    chirp = TwistSegment(5, 0.0, 10.0, 'chirp', 0.4, 0.1, 0.5)
    segs = (step, doublet, chirp)
    assert twist_at(segs, 0.99)[0] == 0.0 and twist_at(segs, 1.5)[0] == 0.5
    assert twist_at(segs, 2.5)[0] == 1.0  # 0.5 + 0.8 clipped to full stick
    assert twist_at(segs, 3.5)[0] == pytest.approx(-0.8) and twist_at(segs, 4.0)[0] == 0.0  # end excluded
    tau = 4.0
    phase = 2 * math.pi * (0.1 * tau + 0.4 * tau**2 / 20.0)
    assert twist_at(segs, tau)[5] == pytest.approx(0.4 * math.sin(phase))
    s = parse_scenario(_open(twist=[{'axis': 'yaw', 'start': 1, 'duration': 2, 'chirp': {'amplitude': 0.3,
                                     'f0': 0.1, 'f1': 2.0}}]))  # fmt: skip
    assert s.waypoints == () and s.twist[0].axis == 5 and s.twist[0].f1 == 2.0


@pytest.mark.parametrize(
    ('segment', 'message'),
    [
        ({'axis': 'up', 'start': 1, 'duration': 1, 'step': 0.5}, r'twist\[0\]\.axis: must be one of surge'),
        ({'axis': 'surge', 'start': 1, 'duration': 1, 'step': 0.5, 'doublet': 0.2}, 'exactly one of'),
        ({'axis': 'surge', 'start': 1, 'duration': 1, 'step': 1.5}, r'in \[-1, 1\]'),
        ({'axis': 'surge', 'start': 5, 'duration': 2, 'step': 0.5}, 'after the run'),
        ({'axis': 'surge', 'start': 1, 'duration': 2, 'chirp': {'amplitude': 0.2, 'f0': 0.1, 'f1': 8}}, 'quarter'),
        ({'axis': 'surge', 'start': -1, 'duration': 2, 'step': 0.1}, r'start'),
    ],
)
def test_twist_errors_name_the_segment(segment: dict, message: str):
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(_open(twist=[segment]), 'ol.yaml')


def test_scripted_twist_drives_the_open_loop_thrust_and_no_reference_is_not_an_error():
    s = parse_scenario(_open(twist=[{'axis': 'surge', 'start': 2.0, 'duration': 2.0, 'step': 0.5}], duration=5.0))
    r = run_scenario(CFG, s)
    m, log = r.metrics, r.log
    assert len(log.t_ref) == 0 and sorted(m['not_applicable']) == sorted(REFERENCE_METRICS)
    assert all(m[k] is None for k in REFERENCE_METRICS)
    assert m['max_thrust_violation_n'] == 0.0 and m['drift_m'] > 0.0 and m['max_tilt_deg'] >= 0.0
    json.dumps(m, allow_nan=False)
    alloc = np.linalg.pinv(VehicleModel.from_physics(CFG.physics).T)
    expected = alloc @ np.array([0.5 * CFG.manual.max_force, 0, 0, 0, 0, 0])
    during = log.thrust[(log.t_thrust > 2.2) & (log.t_thrust < 3.9)]
    before = log.thrust[(log.t_thrust > 0.6) & (log.t_thrust < 1.9)]
    after = log.thrust[log.t_thrust > 4.2]
    assert len(during) > 10 and np.allclose(during, expected, atol=1e-9)
    assert np.all(before == 0.0) and np.all(after == 0.0)  # zero twist outside the step (and released after it)
    # the surge step moved the vehicle forward: about 10 N over 2 s
    x = log.x_truth[:, 0]
    assert x[log.t_truth >= 4.9][0] - x[log.t_truth >= 2.0][0] > 0.05


def test_mode_0_scenario_without_waypoints_drifts_under_the_disturbances():
    s = parse_scenario({**_open(), 'mode': 0, 'duration': 4.0})
    m = run_scenario(CFG, s).metrics
    assert m['samples'] is None and m['rms_position_error_m'] is None and m['drift_m'] > 0.01
    assert m['mpc_solve_ms']['count'] == 0


def test_shipped_open_loop_scenario_cli_writes_the_disturbance_response(tmp_path: Path):
    out = tmp_path / 'ol'
    cmd = [sys.executable, '-m', 'sim', 'run', 'open_loop', '--out', str(out), '--duration', '17', '--json',
           '--plots', 'disturbance_response,euler']  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    assert m['plots'] == ['euler.png', 'disturbance_response.png']
    assert m['rms_position_error_m'] is None and 'rms_position_error_m' in m['not_applicable']
    assert (out / 'disturbance_response.png').read_bytes()[:4] == b'\x89PNG'
    assert json.loads((out / 'metrics.json').read_text()) == m
    assert load_scenario('open_loop').twist[0].start == 15.0  # the step is inside the --duration 17 run
    bad = subprocess.run([*cmd[:-1], 'nope'], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert bad.returncode != 0 and "unknown figure 'nope'" in bad.stderr and 'Traceback' not in bad.stderr
