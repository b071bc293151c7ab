"""Scenario files: the shipped ones load and say what the issue asks; bad files fail with a one-line reason."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from proc_control.config import load_vehicle
from proc_control.messages import default_types
from proc_control.model.quaternion import quat_from_euler
from proc_control.trajectory import Waypoint, generate
from sim.scenario import ScenarioError, addpose_msg, load_scenario, parse_scenario, shipped_scenarios

CFG = load_vehicle('auv8')


def test_shipped_scenarios():
    assert set(shipped_scenarios()) >= {'simulation1', 'prequalification', 'station_keeping'}


@pytest.mark.parametrize('name', ['simulation1', 'prequalification', 'station_keeping'])
def test_shipped_scenario_trajectory_is_valid_for_auv8(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.mode in CFG.modes
    q0 = quat_from_euler(*np.radians(s.start.orientation_deg))
    traj = generate(s.start.position, q0, s.waypoints, s.interpolation_method, CFG.trajectory, CFG.mpc.ts)
    # The trajectory ends before the run does, with time left to settle (target reached needs 3 s in tolerance).
    assert s.events.waypoints + traj.duration + CFG.target_reached.time_in_tolerance < s.duration
    assert s.rates.imu >= 100 and s.rates.dvl == pytest.approx(20) and s.rates.depth == pytest.approx(20)
    assert s.disturbances_enabled and s.noise_enabled


def test_simulation1_is_seed_10_1():
    s = load_scenario('simulation1')
    assert s.start.at_surface and s.start.position[2] == 0.0  # from the surface, floating
    last = s.waypoints[-1]
    assert last.position == (0.0, 2.0, 1.0)  # 1 m down, then 2 m forward after a 90° turn: east
    assert last.orientation[2] == 90.0
    assert s.mode == 10 and CFG.modes[10].behaviour == 'trajectory'
    assert s.acceptance['final_position_error_m'] == 0.05
    assert s.acceptance['rms_position_error_m'] == 0.10


def test_prequalification_is_robosub_gate_and_pole():
    s = load_scenario('prequalification')
    assert s.start.position[2] == 1.0
    assert s.gate is not None and s.gate.width == 3.0 and s.gate.position[0] == 10.0
    assert s.pole is not None and s.pole.position[0] == 20.0  # 10 m beyond the gate
    xs = [w.position[0] for w in s.waypoints]
    assert max(xs) > 20.0 and xs[-1] < 10.0  # goes beyond the pole, comes back through the gate
    # Somewhere around the pole depth and heading change together.
    pairs = list(zip(s.waypoints, s.waypoints[1:], strict=False))
    assert any(a.position[2] != b.position[2] and a.orientation[2] != b.orientation[2] for a, b in pairs)


def test_station_keeping_current_is_0_1_m_s():
    s = load_scenario('station_keeping')
    assert np.linalg.norm(s.current_ned) == pytest.approx(0.1, abs=1e-6)
    assert s.duration - s.events.waypoints >= 60.0
    assert CFG.modes[s.mode].behaviour == 'single_waypoint'


def test_with_options_overrides_without_touching_the_original():
    s = load_scenario('simulation1')
    t = s.with_options(seed=7, duration=5.0, disturbances=False)
    assert (t.seed, t.duration, t.disturbances_enabled) == (7, 5.0, False)
    assert (s.seed, s.duration, s.disturbances_enabled) == (1, 45.0, True)
    with pytest.raises(ScenarioError, match='duration'):
        s.with_options(duration=-1.0)
    with pytest.raises(ScenarioError, match='waypoints are sent'):
        s.with_options(duration=0.5)


def test_addpose_message_round_trips():
    types = default_types()
    wp = Waypoint((1.0, 2.0, 3.0), (0.0, 5.0, 90.0), frame=1, speed=2, fine=0.5, rotation=False)
    msg = types.deserialize(types.serialize(addpose_msg(types, wp)), 'sonia_common/AddPose')
    assert Waypoint.from_msg(msg) == wp


BASE = {
    'name': 'x',
    'duration': 10.0,
    'mode': 10,
    'waypoints': [{'position': [0, 0, 1]}],
}


@pytest.mark.parametrize(
    ('patch', 'match'),
    [
        ({'duration': -3}, 'duration: must be positive'),
        ({'duration': 'long'}, 'duration: expected a number'),
        ({'waypoints': []}, 'waypoints: expected a non-empty list'),
        ({'waypoints': [{'position': [0, 0]}]}, r'waypoints\[0\]'),
        ({'waypoints': [{'position': [0, 0, 1], 'frame': 9}]}, r'waypoints\[0\].*frame'),
        ({'waypoints': [{'position': [0, 0, 1], 'colour': 'red'}]}, r'waypoints\[0\].*unknown'),
        ({'start': {'position': [0, 0]}}, 'start.position: expected a list of 3'),
        ({'rates': {'plant': 100, 'dvl': 30}}, 'rates.dvl: 30 Hz must divide the plant rate'),
        ({'events': {'set_mode': 3, 'waypoints': 2}}, 'events'),
        ({'gate': {'position': [10, 0, 1]}}, 'gate.width: missing'),
        ({'acceptance': {'gate_passed_both_ways': True}}, 'needs a gate'),
        ({'acceptance': {'speed': 1}}, 'acceptance.speed: unknown key'),
        ({'flavour': 1}, 'flavour: unknown key'),
        ({'mode': 300}, 'mode'),
        ({'current': [0, 0, float('nan')]}, 'current'),
        ({'interpolation_method': 7}, 'interpolation_method'),
        ({'duration': 0.5}, 'must exceed events.waypoints'),
    ],
)
def test_bad_scenarios_are_refused_with_the_key(patch, match):
    with pytest.raises(ScenarioError, match=match):
        parse_scenario({**BASE, **patch}, 'bad.yaml')


def test_file_errors(tmp_path):
    with pytest.raises(ScenarioError, match='unknown scenario'):
        load_scenario('no_such_scenario')
    with pytest.raises(ScenarioError, match='no such file'):
        load_scenario(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('name: [unclosed\n')
    with pytest.raises(ScenarioError, match='not valid YAML'):
        load_scenario(bad)
    bad.write_text('- 1\n- 2\n')
    with pytest.raises(ScenarioError, match='top level must be a mapping'):
        load_scenario(bad)


def test_a_scenario_file_from_a_path(tmp_path):
    path = tmp_path / 'mine.yaml'
    path.write_text(yaml.safe_dump({**BASE, 'name': 'mine', 'gate': {'position': [5, 0, 1], 'width': 2.0}}))
    before = path.read_bytes()
    s = load_scenario(path)
    assert s.name == 'mine' and s.gate.width == 2.0 and s.waypoints[0].position == (0.0, 0.0, 1.0)
    assert path.read_bytes() == before
