"""System identification (issue 16): ``bag_tools identify`` on simulated pool sessions with a hidden truth.

The truth is a plant whose constants differ from auv8.yaml (sim/overlays/identification_truth.yaml, docs/plant.md)
by up to ±30 % (damping, added mass), +1.5 % of volume and a millimetre of rb; the recording is a real ``sim run``
bag with the sensor noise on (a short test-local session, the shipped plan being 6 minutes long).
The vehicle overlays it writes (``base: auv8``) are loaded by the real commands.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from bag_tools.decoding import Decoder
from bag_tools.reader import open_reader
from bag_tools.writer import BagWriter
from conftest import LEGACY_BAG
from identification_checks import DOF, TRUTH, TRUTH_OVERLAY, assert_issue_bounds, estimate, issue_checks
from proc_control.config import ConfigError, load_vehicle
from proc_control.messages import default_types

# one axis at a time between holds at 1.5 m (test-local until the shipped `identification` scenario is used);
# the first 8 s float at rest at the surface with zero thrust (seed §5.4)
SCENARIO = {
    'name': 'excite',
    'duration': 150.0,
    'seed': 3,
    'start': {'position': [0.0, 0.0, 0.0], 'at_surface': True},
    'mode': 10,
    'events': {'kill_switch': 0.0, 'set_mode': 8.0, 'waypoints': 8.5},
    'disturbances': {'enabled': False},
    'noise': {'enabled': True},
    'plant': {'physics': TRUTH},
    'waypoints': [
        {'position': p, 'orientation': [0.0, 0.0, yaw], 'speed': s}
        for p, yaw, s in [
            ([0, 0, 1.5], 0, 1), ([3, 0, 1.5], 0, 1), ([0, 0, 1.5], 0, 1), ([0, 2, 1.5], 0, 1), ([0, 0, 1.5], 0, 1),
            ([0, 0, 1.5], 90, 1), ([0, 0, 1.5], 0, 1), ([0, 0, 2.5], 0, 1), ([0, 0, 1.5], 0, 1),
            ([2, 1.5, 1.5], 45, 0), ([0, 0, 2.0], -45, 1), ([-1.5, 1, 1.5], 30, 1), ([0, 0, 1.5], 0, 0),
        ]
    ],
}  # fmt: skip


def _cli(pkg: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', pkg, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope='module')
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The recording of the excitation scenario on the hidden plant (a real ``sim run``)."""
    root = tmp_path_factory.mktemp('ident')
    scenario = root / 'excite.yaml'
    scenario.write_text(yaml.safe_dump(SCENARIO))
    proc = _cli('sim', 'run', str(scenario), '--vehicle', 'auv8', '--out', str(root / 'run'), '--json')
    assert proc.returncode == 0, proc.stderr
    return Path(json.loads(proc.stdout)['bag'])


@pytest.fixture(scope='module')
def identified(session: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Path]:
    root = tmp_path_factory.mktemp('identified')
    out, report = root / 'identified.yaml', root / 'report'
    proc = _cli('bag_tools', 'identify', str(session), '--vehicle', 'auv8', '--out', str(out), '--report',
                str(report), '--json')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(proc.stdout), report


# --- the overlay loader -------------------------------------------------------------------------------------------


def test_base_overlay_relative_chained_and_validated(tmp_path: Path) -> None:
    (tmp_path / 'sub').mkdir()
    (tmp_path / 'sub' / 'one.yaml').write_text('base: auv8\nphysics: {volume: 0.037}\n')
    (tmp_path / 'two.yaml').write_text('base: sub/one.yaml\nname: two\nphysics: {cdl: [1, 2, 3, 4, 5, 6]}\n')
    cfg = load_vehicle(tmp_path / 'two.yaml')
    assert cfg.name == 'two' and cfg.physics.volume == 0.037 and cfg.physics.cdl.tolist() == [1, 2, 3, 4, 5, 6]
    assert cfg.physics.mass == 35.42  # from auv8 through the chain
    (tmp_path / 'loop.yaml').write_text('base: loop2.yaml\n')
    (tmp_path / 'loop2.yaml').write_text('base: loop.yaml\n')
    with pytest.raises(ConfigError, match=r'loop2\.yaml: base: the chain of bases loops'):
        load_vehicle(tmp_path / 'loop.yaml')
    (tmp_path / 'bad.yaml').write_text('base: auv9\n')
    with pytest.raises(ConfigError, match=r"bad\.yaml: base: 'auv9' is neither a shipped vehicle"):
        load_vehicle(tmp_path / 'bad.yaml')
    (tmp_path / 'num.yaml').write_text('base: 8\n')
    with pytest.raises(ConfigError, match=r'num\.yaml: base: expected a shipped vehicle'):
        load_vehicle(tmp_path / 'num.yaml')
    (tmp_path / 'typo.yaml').write_text('base: auv8\nphysics: {volum: 0.04}\n')
    with pytest.raises(ConfigError, match=r'typo\.yaml: physics/volum: unknown key \(did you mean physics/volume'):
        load_vehicle(tmp_path / 'typo.yaml')


# --- refusals -------------------------------------------------------------------------------------------------------


@pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
def test_legacy_odometry_recording_is_refused_saying_what_to_record(tmp_path: Path) -> None:
    out = tmp_path / 'x.yaml'
    proc = _cli('bag_tools', 'identify', str(LEGACY_BAG), '--vehicle', 'auv8', '--out', str(out))
    assert proc.returncode == 2 and not out.exists() and proc.stdout == ''
    msg = proc.stderr.strip()
    assert msg.count('\n') == 0, msg  # one line
    assert msg.startswith(f'bag_tools identify: {LEGACY_BAG}: cannot identify: missing imu (/provider_imu/imu_info')
    for topic in ('/provider_dvl/dvl_velocity', '/provider_depth/depth', 'the applied thrust (one of'):
        assert topic in msg
    assert 'It holds only /proc_navigation/odom (nav_msgs/Odometry)' in msg
    assert 'rosbag record /provider_imu/imu_info' in msg and '/proc_control/thrust_command' in msg


def test_bad_options_are_refused(session: Path, tmp_path: Path) -> None:
    proc = _cli('bag_tools', 'identify', str(session), '--out', str(tmp_path / 'x.yaml'), '--params', 'cdl,mass')
    assert proc.returncode == 2 and "--params: unknown group 'mass'" in proc.stderr


def _damaged(src: Path, dst: Path, until: float) -> None:
    """``src`` up to ``until`` s with a 2 s DVL gap at 20 s, a kill from 30 to 32 s, a saturated command at 40 s."""
    types = default_types()
    with open_reader(src) as reader, BagWriter(dst) as writer:
        dec = Decoder(types, reader.connections)
        ids = {cid: writer.add_connection(c) for cid, c in reader.connections.items()}
        by_topic = {c.topic: cid for cid, c in reader.connections.items()}
        kill = ids[by_topic['/provider_kill_mission/kill_switch_msg']]
        saturated = False
        for t_ns, cid, data in reader.messages():
            t = t_ns * 1e-9
            if t > until:
                break
            topic = reader.connections[cid].topic
            if topic == '/provider_dvl/dvl_velocity' and 20.0 <= t < 22.0:
                continue
            if topic == '/proc_control/thrust_command' and t >= 40.0 and not saturated:
                msg = dec.decode(cid, data)
                msg.data = np.array(msg.data, dtype=float)
                msg.data[2] = 30.0
                data = types.serialize(msg, 'std_msgs/Float64MultiArray')
                saturated = True
            writer.write(ids[cid], t_ns, data)
            if topic == '/provider_imu/imu_info' and abs(t - 30.0) < 1e-6:
                writer.write(kill, t_ns, types.serialize(types.new('std_msgs/Bool', data=False), 'std_msgs/Bool'))
            if topic == '/provider_imu/imu_info' and abs(t - 32.0) < 1e-6:
                writer.write(kill, t_ns, types.serialize(types.new('std_msgs/Bool', data=True), 'std_msgs/Bool'))


def test_gap_kill_and_saturation_are_dropped_and_said(session: Path, tmp_path: Path) -> None:
    bag = tmp_path / 'damaged.bag'
    _damaged(session, bag, 60.0)
    out = tmp_path / 'id.yaml'
    proc = _cli('bag_tools', 'identify', str(bag), '--out', str(out), '--json', '--thrust-delay', '0', '--method', 'ee')
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    reasons = {d['reason'].split(' (')[0].split(' of ')[0]: d for d in summary['dropped']}
    assert 'DVL gap' in reasons and 19.4 < reasons['DVL gap']['start'] < 20.0 < 22.0 < reasons['DVL gap']['end']
    assert 30.0 > reasons['killed']['start'] > 29.0 and reasons['killed']['end'] == pytest.approx(33.0, abs=0.01)
    sat = reasons['thrust saturated']
    assert 39.0 < sat['start'] < 40.0 < sat['end'] < 41.0
    for d in summary['dropped']:  # nothing used from a dropped stretch
        for s in summary['segments']:
            assert s['end'] <= d['start'] + 1e-6 or s['start'] >= d['end'] - 1e-6
    assert load_vehicle(out).name == 'auv8-identified'


# --- acceptance (issue 16) ------------------------------------------------------------------------------------------


def test_identify_recovers_the_hidden_plant_within_the_issue_bounds(identified: tuple[Path, dict, Path]) -> None:
    out, summary, _ = identified
    assert_issue_bounds(summary, nrmse=False)  # the held-out prediction: its own test below
    for name, true, _ in issue_checks():
        e = estimate(summary, name)
        # and the vehicle file is not: the data decided. Not the surge added mass in these 105 s fitted once the
        # fit models a force per window (it finds 0.1-0.3 N here): -1.69 ± 0.24 against the file's -1.46 and a true
        # -1.90; the shipped plan decides it (the slow test below)
        if name != 'added_mass[surge]':
            assert abs(e['prior'] - true) > 3 * e['se'], (name, e['prior'], true, e['se'])
    # what the data cannot separate is said, not returned: the quadratic damping here
    for i in range(6):
        e = estimate(summary, f'cdq[{DOF[i]}]')
        assert not e['identified'] and e['value'] is None and 'not identifiable' in e['note']
        assert e['name'] in summary['not_identifiable']
    # the overlay holds the identified values and the base's where not identified
    cfg = load_vehicle(out)
    assert cfg.physics.volume == pytest.approx(estimate(summary, 'volume')['value'])
    assert cfg.physics.cdq.tolist() == load_vehicle('auv8').physics.cdq.tolist()
    assert cfg.physics.cdl[5] == pytest.approx(estimate(summary, 'cdl[yaw]')['value'])
    assert yaml.safe_load(out.read_text())['base'] == 'auv8'


def test_identified_file_predicts_held_out_velocity_at_least_twice_better(identified: tuple[Path, dict, Path]) -> None:
    _, summary, report = identified
    fq = summary['fit_quality']
    assert summary['holdout_seconds'] > 40.0
    for d in ('surge', 'sway', 'heave', 'yaw'):
        before, after = fq['vehicle_file']['open_loop_nrmse'][d], fq['identified']['open_loop_nrmse'][d]
        assert after <= 0.5 * before, (d, before, after)
        assert fq['identified']['one_step_nrmse'][d] <= fq['vehicle_file']['one_step_nrmse'][d] + 1e-3
    written = json.loads((report / 'summary.json').read_text())
    assert written['fit_quality'] == fq and sorted(written['plots']) == ['estimates.png', 'open_loop.png']
    for name in written['plots']:
        assert (report / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert not list(report.glob('*.tmp*')) and not list(report.glob('.*'))


def test_the_identified_overlay_is_accepted_by_every_command(identified: tuple[Path, dict, Path], session: Path,
                                                             tmp_path: Path) -> None:  # fmt: skip
    out = str(identified[0])
    proc = _cli('proc_control', 'analyze', '--vehicle', out, '--json')
    assert proc.returncode == 0, proc.stderr
    assert len(json.loads(proc.stdout)['poles']) == 12
    proc = _cli('sim', 'run', 'simulation1', '--vehicle', out, '--out', str(tmp_path / 'sim'), '--duration', '3',
                '--json')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    bag = json.loads(proc.stdout)['bag']
    proc = _cli('bag_tools', 'replay', bag, '--out', str(tmp_path / 'replayed.bag'), '--vehicle', out, '--json')
    assert proc.returncode == 0, proc.stderr
    proc = _cli('proc_control', 'run', '--vehicle', out, '--sim', 'simulation1', '--duration', '1',
                '--health-port', '0')  # fmt: skip
    assert proc.returncode == 0, proc.stderr


@pytest.mark.slow
def test_the_shipped_identification_plan_recovers_the_hidden_plant(tmp_path: Path) -> None:
    """``sim run identification`` (ident-plan's 6-minute pool plan) on the hidden truth, sensor noise on and the
    disturbances off (with the scenario's random disturbance forces on, the added mass and the heave damping are not
    recovered: docs/identification.md). The same check on the plan flown live over ROS 1:
    tests/test_identification_ros.py."""
    proc = _cli('sim', 'run', 'identification', '--overlay', str(TRUTH_OVERLAY), '--set', 'disturbances.enabled=false',
                '--vehicle', 'auv8', '--out', str(tmp_path / 'run'), '--json')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    bag = json.loads(proc.stdout)['bag']
    proc = _cli('bag_tools', 'identify', bag, '--vehicle', 'auv8', '--out', str(tmp_path / 'id.yaml'), '--json')
    assert proc.returncode == 0, proc.stderr
    assert_issue_bounds(json.loads(proc.stdout))
