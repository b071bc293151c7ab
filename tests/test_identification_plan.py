"""The identification test plan (issue 16): scripted segments in a scenario (sim.segments), what ``sim run`` sends for
them on the bus, and ``python -m sim plan`` (commands, safety, the rosbag record line from the topic map)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bag_tools.identify_data import RECORD_KEYS
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap
from sim.runner import ClosedLoop, net_buoyancy_twist, scenario_problem
from sim.scenario import ScenarioError, load_scenario, parse_scenario, read_overlay, scenario_overrides
from sim.segments import WAYPOINT_DELAY, prbs_levels

CFG = load_vehicle('auv8')
TOPICS = TopicMap.default()
ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent(
    """
    name: scripted
    start: {position: [0, 0, 1.5], orientation: [0, 0, 0]}
    events: {kill_switch: 0.0, set_mode: 0.5}
    noise: {enabled: false}
    disturbances: {enabled: false}
    segments:
      - {name: hold, mode: 11, duration: 2.0, waypoint: {position: [0, 0, 1.5], orientation: [0, 0, 0]}}
      - {name: push, mode: 20, trim: buoyancy, twist: {axis: surge, levels: [0.5, -0.5], hold: 1.0}}
      - {name: rest, mode: 0, duration: 1.0}
    """
)


def _scripted(text: str = SCRIPT) -> object:
    import yaml

    return parse_scenario(yaml.safe_load(text), 'scripted.yaml')


def test_segments_run_back_to_back_from_set_mode_and_the_duration_is_their_end():
    s = _scripted()
    assert [(g.name, g.start, g.end) for g in s.segments] == [
        ('hold', 0.5, 2.5),
        ('push', 2.5, 4.5),
        ('rest', 4.5, 5.5),
    ]
    assert s.duration == 5.5 and s.mode == 11 and s.modes_used == (0, 11, 20) and s.waypoints == ()
    push = s.segments[1]
    trim = net_buoyancy_twist(CFG)
    assert trim == pytest.approx((CFG.physics.buoyancy - CFG.physics.weight) / CFG.manual.max_force)
    assert 0.45 < trim < 0.55  # auv8: 9.9 N of net buoyancy against 20 N of full stick
    times = [t for t, _ in push.twists(trim)]
    values = np.array([v for _, v in push.twists(trim)])
    assert times == [2.5, 3.5]
    np.testing.assert_allclose(values[:, 0], [0.5, -0.5])
    np.testing.assert_allclose(values[:, 2], [trim, trim])


@pytest.mark.parametrize(
    ('change', 'message'),
    [
        ('  - {name: bad, mode: 20, twist: {axis: surgee, levels: [0.1], hold: 1}}', 'twist.axis: expected one of'),
        ('  - {name: bad, mode: 20, twist: [0, 0, 0]}', 'twist: expected 6 numbers'),
        ('  - {name: bad, mode: 20, duration: 1, twist: {axis: yaw, levels: [0.1, 0.2], hold: 1}}', 'shorter than'),
        ('  - {name: bad, mode: 20, duration: 1, colour: red}', 'colour: unknown key'),
        ('  - {name: bad, mode: 300, duration: 1}', 'mode: expected a mode number'),
        ('  - {name: bad, mode: 20, twist: {axis: yaw, prbs: {amplitude: 0.2, bit: 1, order: 2}}}', 'order'),
    ],
)
def test_a_bad_segment_is_refused_naming_the_segment_and_the_key(change: str, message: str):
    with pytest.raises(ScenarioError) as err:
        _scripted(SCRIPT + change + '\n')
    assert 'scripted.yaml: segments[3] (bad):' in str(err.value) and message in str(err.value)


def test_mode_and_waypoints_beside_segments_are_refused_and_safety_needs_segments():
    with pytest.raises(ScenarioError, match='mode: a scenario with segments gives its modes'):
        _scripted(SCRIPT + 'mode: 10\n')
    with pytest.raises(ScenarioError, match='safety: belongs to a scenario with segments'):
        load_scenario('simulation1', {'safety': {'max_depth': 2.0}})


def test_a_twist_the_node_would_clip_is_refused_before_the_run():
    s = _scripted(SCRIPT.replace('levels: [0.5, -0.5]', 'levels: [0.5, 0.6]').replace('axis: surge', 'axis: heave'))
    problem = scenario_problem(CFG, s)
    assert problem is not None and "segment 'push'" in problem and 'leaves [-1, 1]' in problem


def test_the_hidden_truth_overlay_changes_the_plant_only_and_set_wins_over_it():
    truth = read_overlay('identification_truth')['plant']['physics']
    s = load_scenario('identification', scenario_overrides(['identification_truth'], ['plant.physics.volume.scale=1']))
    plant, file = s.plant.plant_physics(CFG.physics), CFG.physics
    np.testing.assert_allclose(plant.cdl, file.cdl * np.array(truth['cdl']['scale']))
    np.testing.assert_allclose(plant.rb, file.rb + np.array(truth['rb']['offset']))
    assert truth['volume'] == {'scale': 1.015} and plant.volume == file.volume  # --set replaced the overlay's
    with pytest.raises(ScenarioError, match='unknown overlay'):
        scenario_overrides(['no_such_truth'], [])


def test_prbs_is_a_maximal_length_sequence():
    for order in (3, 5, 7):
        seq = np.array(prbs_levels(order, 1.0))
        n = 2**order - 1
        assert seq.size == n and int((seq > 0).sum()) == 2 ** (order - 1)  # one more +1 than -1
        # two-valued autocorrelation of an m-sequence: n at lag 0, -1 at every other lag
        for lag in range(1, n):
            assert int(seq @ np.roll(seq, lag)) == -1


def test_sim_run_sends_each_segment_and_the_node_obeys_it():
    loop = ClosedLoop(CFG, _scripted())
    seen: list[tuple[float, str, object]] = []
    watch = {TOPICS.name(k): k for k in ('set_mode', 'spacenav', 'add_pose', 'controller_info', 'thrust_command')}
    loop.bus.add_tap(lambda env: seen.append((env.t, watch[env.topic], env.msg)) if env.topic in watch else None)
    result = loop.run()
    modes = [(round(t, 3), m.data) for t, k, m in seen if k == 'set_mode']
    assert modes == [(0.5, 11), (2.5, 20), (4.5, 0)]
    poses = [round(t, 3) for t, k, _ in seen if k == 'add_pose']
    assert poses == [round(0.5 + WAYPOINT_DELAY, 3)]
    twists = [(round(t, 3), m.linear.x, round(m.linear.z, 4)) for t, k, m in seen if k == 'spacenav']
    trim = round(net_buoyancy_twist(CFG), 4)
    # sent at rates.twist (20 Hz) from the push's start to its end, then the stick released
    assert twists[0] == (2.5, 0.5, trim) and [v[0] for v in twists[:40]] == [round(2.5 + k / 20, 3) for k in range(40)]
    assert {v[1:] for v in twists[:20]} == {(0.5, trim)} and {v[1:] for v in twists[20:40]} == {(-0.5, trim)}
    assert {v[1:] for v in twists[40:]} == {(0.0, 0.0)} and twists[-1][0] < 4.6
    # open loop: the thrust is the allocation of twist x max force (surge 10 N, heave = the file's net buoyancy)
    thrust = [(t, np.array(m.data)) for t, k, m in seen if k == 'thrust_command']
    u = next(u for t, u in thrust if 2.65 < t < 3.4)
    tau = np.asarray(loop.model.T) @ u
    np.testing.assert_allclose(tau[:3], [10.0, 0.0, trim * CFG.manual.max_force], atol=0.01)
    assert not np.any([np.any(u != 0) for t, u in thrust if t > 4.65])  # idle: zero thrust
    report = result.metrics  # the default safety limits: every segment's extremes, none broken
    assert [s['name'] for s in report['segments']] == ['hold', 'push', 'rest'] and report['safety_breaches'] == []
    assert 1.4 < report['segments'][1]['depth_m'][0] <= report['segments'][1]['depth_m'][1] < 1.6


def test_sim_plan_prints_the_commands_the_safety_limits_and_the_record_line():
    from sim.cmd_plan import build_plan

    scenario = load_scenario('identification')
    plan = json.loads(json.dumps(build_plan(CFG, scenario)))  # what --json prints
    assert [s['name'] for s in plan['segments']] == [g.name for g in scenario.segments]
    assert plan['duration_s'] == pytest.approx(scenario.segments[-1].end)
    assert 240 <= plan['duration_s'] <= 600  # a pool session of 4 to 10 minutes
    record = plan['record'].split()
    assert record[:4] == ['rosbag', 'record', '-O', 'identification.bag']
    assert record[4:] == [TOPICS.name(k) for k in RECORD_KEYS]  # what identify reads, one list
    for key in ('imu', 'dvl', 'depth', 'thrust_command', 'thruster_pwm', 'controller_info'):
        assert TOPICS.name(key) in record
    assert TOPICS.name('sim_truth') not in record and TOPICS.name('sim_truth') in plan['record_simulation']
    # surge, sway, heave and yaw in SONIA's velocity mode, roll, pitch (and fast yaw) open loop, each axis alone
    axes = {(s['signal']['axis'], s['mode']) for s in plan['segments'] if 'signal' in s}
    assert axes == {('surge', 19), ('sway', 19), ('heave', 19), ('yaw', 19), ('yaw', 20), ('roll', 20), ('pitch', 20)}
    assert {s['mode'] for s in plan['segments'] if 'signal' not in s} == {0, 11}  # rests and holds
    surge = next(s for s in plan['segments'] if s['name'] == 'surge steps')
    assert surge['commands'][0] == f'rostopic pub -1 {TOPICS.name("set_mode")} std_msgs/UInt8 "data: 19"'
    assert '"{linear: {x: 0.3, y: 0, z: 0}, angular: {x: 0, y: 0, z: 0}}"' in surge['commands'][1]
    env = {'PYTHONPATH': str(ROOT)}
    out = subprocess.run(
        [sys.executable, '-m', 'sim', 'plan', 'identification'], capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    assert 'SAFETY: kill the vehicle' in out.stdout and plan['record'] in out.stdout


def test_sim_plan_refuses_a_scenario_without_segments(capsys: pytest.CaptureFixture[str]):
    from proc_control.cli_support import run_cli
    from sim.__main__ import COMMANDS

    assert run_cli('sim', 'sim', COMMANDS, ['plan', 'simulation1']) == 2
    assert 'has no segments' in capsys.readouterr().err


@pytest.mark.slow
def test_the_identification_plan_keeps_to_its_safety_limits_on_the_vehicle_file():
    from sim.runner import run_scenario

    result = run_scenario(CFG, load_scenario('identification'))
    m = result.metrics
    assert m['safety_breaches'] == []
    assert len(m['segments']) == len(result.scenario.segments)
    heave = next(s for s in m['segments'] if s['name'] == 'heave steps')
    assert heave['depth_m'][1] > 2.0  # the heave steps really moved the vehicle
