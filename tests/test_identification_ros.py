"""The ROS path of system identification (issue 16): a live ``proc_control run --transport ros1 --sim`` of a short
scripted session on the hidden plant (sim/overlays/identification_truth.yaml) is recorded by the real ``rosbag record``
(Debian ROS 1) with the topic list ``sim plan`` prints; the bag read back holds every topic ``bag_tools identify``
reads at its rate, and ``identify`` turns it into a vehicle overlay the loader accepts."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import RosMaster, free_port, wait_for
from identification_checks import assert_issue_bounds
from proc_control.config import load_vehicle
from proc_control.messages import TopicMap
from sim.scenario import apply_overlay, read_overlay

TOPICS = TopicMap.default()
HOLD = {'position': [0.0, 0.0, 1.5], 'orientation': [0.0, 0.0, 0.0]}
# the identification plan in brief: a hold at 1.5 m (net buoyancy), then surge, sway, heave and yaw velocity steps
SESSION = {
    'name': 'identification_short',
    'seed': 4,
    'start': {'position': [0.0, 0.0, 1.5], 'orientation': [0.0, 0.0, 0.0]},
    'events': {'kill_switch': 0.0, 'set_mode': 0.5},
    'disturbances': {'enabled': False},
    'noise': {'enabled': True},
    'segments': [
        {'name': 'hold', 'mode': 11, 'duration': 3.0, 'waypoint': HOLD},
        *[
            {'name': f'{axis} steps', 'mode': 19, 'twist': {'axis': axis, 'levels': [a, -a], 'hold': 1.0}}
            for axis, a in (('surge', 0.4), ('sway', 0.4), ('heave', 0.25), ('yaw', 1.0))
        ],
    ],
}
RATES = {  # Hz, what the scenario's sensors and the node publish (sim.scenario.Rates, proc_control.node)
    'imu': 100.0, 'dvl': 20.0, 'depth': 20.0, 'sim_truth': 50.0, 'thrust_command': 10.0, 'thruster_newton': 10.0,
    'thruster_pwm': 10.0, 'controller_info': 1.0,
}  # fmt: skip


def record_live(tmp: Path, session: dict, duration: float) -> tuple[Path, dict]:
    """A live ``proc_control run --transport ros1 --sim`` of ``session`` on the hidden plant for ``duration`` s,
    recorded by the real rosbag record with the plan's topic list: (the closed bag, {'topics': that list})."""
    import sys

    from sim.cmd_plan import record_topics

    master = RosMaster(tmp)
    master.start()
    scenario = tmp / 'session.yaml'
    scenario.write_text(yaml.safe_dump(apply_overlay(session, read_overlay('identification_truth'))))
    bag = tmp / 'session.bag'
    topics = record_topics(load_vehicle('auv8'), simulation=True)
    record = subprocess.Popen(
        ['rosbag', 'record', '-O', str(bag), *topics],
        env=master.env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp,
    )  # fmt: skip
    env = {**master.env, 'PROC_CONTROL_HEALTH_PORT': str(free_port())}
    node = subprocess.Popen(
        [sys.executable, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--sim',
         str(scenario), '--duration', str(duration)],
        env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        out, _ = node.communicate(timeout=duration + 80)
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
        time.sleep(0.5)  # the last messages reach the recorder
        record.send_signal(signal.SIGINT)
        record.wait(30)
        master.stop()
    assert node.returncode == 0, out
    assert wait_for(bag.exists, 10), 'rosbag record left no closed bag'
    return bag, {'topics': topics}


@pytest.fixture(scope='module')
def recording(ros1: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The real rosbag record of the live 12 s session, and the plan's record line for it."""
    return record_live(tmp_path_factory.mktemp('ident_ros'), SESSION, 12.0)


def test_the_real_rosbag_holds_every_topic_identify_reads_at_its_rate(recording: tuple[Path, dict]):
    from bag_tools.reader import open_reader

    bag, info = recording
    with open_reader(bag) as reader:
        conns = reader.connections
        stamps: dict[str, list[int]] = {}
        for t, cid, _ in reader.messages():
            stamps.setdefault(conns[cid].topic, []).append(t)
        types = {c.topic: c.typename for c in conns.values()}
    for key, hz in RATES.items():
        name = TOPICS.name(key)
        assert name in info['topics'] and types.get(name) == TOPICS[key].typename, (name, types)
        t = np.array(stamps[name]) / 1e9
        span = t[-1] - t[0]
        assert span > 8.0, (name, span)  # the whole session, not a moment of it
        assert len(t) / span == pytest.approx(hz, rel=0.3), (name, len(t), span)
        if hz >= 10:  # holes identify would cut (> 0.2 s: a wall-time loop on a loaded machine) are rare
            dt = np.diff(t)
            assert dt[dt > 0.2].sum() < 0.1 * span, (name, np.sort(dt)[-5:])


def test_identify_turns_the_ros_recording_into_a_vehicle_overlay(recording: tuple[Path, dict], tmp_path: Path):
    from sim.identification import identify

    bag, _ = recording
    out = tmp_path / 'identified.yaml'
    summary = identify([bag], out)  # python -m bag_tools identify BAG --vehicle auv8 --out OUT --json, in-process
    overlay = yaml.safe_load(out.read_text())
    assert overlay['base'] in ('auv8', 'auv8.yaml'), overlay['base']  # an overlay on the shipped file
    cfg = load_vehicle(out)
    file = load_vehicle('auv8').physics
    truth = read_overlay('identification_truth')['plant']['physics']
    # 12 s of a wall-time loop on a shared machine: the holds give the net buoyancy and the rb moments as well as
    # offline (volume 1 %, rb 2 mm); the 2 s velocity steps only roughly the damping and added mass (a quiet run gave
    # cdl surge/sway +3 %/-1 %, added mass surge/sway/heave +9/+7/+9 %; a loaded one cdl sway -33 %): checked loosely
    est = {e['name']: e for e in summary['estimates']}
    true_volume = file.volume * truth['volume']['scale']
    assert cfg.physics.volume == pytest.approx(true_volume, rel=0.01), est['volume']
    assert cfg.physics.volume == pytest.approx(est['volume']['value'], rel=1e-5)  # the overlay holds the estimate
    true_rb = file.rb + np.array(truth['rb']['offset'])
    assert np.abs(cfg.physics.rb[:2] - true_rb[:2]).max() < 0.002, (cfg.physics.rb, true_rb)
    for i, dof in ((0, 'surge'), (1, 'sway')):
        true_cdl = file.cdl[i] * truth['cdl']['scale'][i]
        if est[f'cdl[{dof}]']['identified']:  # under load a 2 s step can come out "not identifiable" (said below)
            assert cfg.physics.cdl[i] == pytest.approx(true_cdl, rel=0.5), (dof, est[f'cdl[{dof}]'], true_cdl)
    for i, dof in ((0, 'surge'), (1, 'sway'), (2, 'heave')):
        true_am = file.added_mass[i] * truth['added_mass']['scale'][i]
        if est[f'added_mass[{dof}]']['identified']:
            assert cfg.physics.added_mass[i] == pytest.approx(true_am, rel=0.6), (
                dof,
                est[f'added_mass[{dof}]'],
                true_am,
            )
    # what the 12 s could not separate is kept from the file, and said
    for name in summary['not_identifiable']:
        assert est[name]['value'] is None and 'not identifiable' in est[name]['note']


@pytest.mark.slow
def test_the_shipped_plan_flown_live_over_ros_meets_the_offline_acceptance(ros1: str, tmp_path: Path):
    """The whole shipped plan (``sim run identification``'s 6.6 minutes, sensor noise on, disturbances off) flown
    live by ``proc_control run --transport ros1 --sim`` and recorded by the real rosbag record: identify meets the
    issue's bounds as on the offline recording (tests/test_identify.py)."""
    from sim.identification import identify
    from sim.scenario import load_scenario, scenario_mapping

    plan, _ = scenario_mapping('identification')
    assert plan['disturbances'] == {'enabled': False}  # a calm pool, as the offline acceptance
    bag, _ = record_live(tmp_path, plan, load_scenario('identification').duration + 2.0)
    assert_issue_bounds(identify([bag], tmp_path / 'identified.yaml'))
