"""bag_tools replay: simulator bags reproduced exactly, changed gains show in the report, the legacy recording goes
through its adapter or is refused, remaps, determinism."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bag_tools.reader import open_reader
from bag_tools.writer import BagRecorder
from conftest import LEGACY_BAG
from proc_control.config import load_vehicle
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types
from proc_control.model.quaternion import euler_from_quat

TOPICS = TopicMap.default()
GAINS_YAML = """base: auv8
mpc:
  gains:
    c11: {ov: '90,90,90,45,45,45,45,0,0,0,0,0,0', mv: '0,0,0,0,0,0,0,0', mvr: '0.1,0.1,0.1,0.1,0.1,0.1,0.1,0.1'}
"""


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'bag_tools', *args], capture_output=True, text=True, timeout=300, env=env
    )


@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 6 s station-keeping run of the simulator (node + plant + sensors), recorded by bag_tools.writer."""
    from sim.runner import run_scenario
    from sim.scenario import load_scenario

    path = tmp_path_factory.mktemp('sim') / 'station_keeping.bag'
    run_scenario(load_vehicle('auv8'), load_scenario('station_keeping').with_options(duration=6.0), path)
    return path


def _series(path: Path, topic: str) -> list[tuple[int, np.ndarray]]:
    types = default_types()
    out = []
    with open_reader(path) as r:
        ids = {c for c, i in r.connections.items() if i.topic == topic}
        for t, c, d in r.messages():
            if c in ids:
                out.append((t, types.deserialize(d, r.connections[c].typename)))
    return out


def test_replay_reproduces_the_simulated_commands(sim_bag: Path, tmp_path: Path) -> None:
    out, report = tmp_path / 'replay.bag', tmp_path / 'report'
    proc = _cli('replay', str(sim_bag), '--out', str(out), '--report', str(report), '--json')
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    recorded = _series(sim_bag, TOPICS['thruster_pwm'].name)
    pwm = s['comparison']['thruster_pwm']
    assert pwm['samples'] == len(recorded) == 60 and pwm['missing'] == 0
    assert pwm['max_all'] <= 1.0  # the acceptance bound; in practice bit-identical
    assert s['comparison']['thrust_command']['max_all'] < 1e-3
    assert s['state_from'] == 'sensors' and s['reference'] == {'kind': 'recorded'} and s['adapter'] is None
    assert s['inputs_fed']['imu'] == len(_series(sim_bag, TOPICS['imu'].name))
    assert s['inputs_fed']['set_mode'] == 1 and s['inputs_fed']['add_pose'] == 1
    assert s['node']['mode'] == 11 and s['node']['errors'] == 0
    # what the node published is in OUT, its inputs are not (no --record-inputs)
    with open_reader(out) as r:
        names = {c.topic for c in r.connections.values()}
    assert TOPICS['thruster_pwm'].name in names and TOPICS['imu'].name not in names
    new = _series(out, TOPICS['thruster_pwm'].name)
    assert [t for t, _ in new] == [t for t, _ in recorded]
    diffs = [
        np.abs(a.data.astype(int) - b.data.astype(int)).max() for (_, a), (_, b) in zip(new, recorded, strict=True)
    ]
    assert max(diffs) <= 1
    summary = json.loads((report / 'summary.json').read_text())
    assert summary['comparison'] == s['comparison']
    assert s['plots'] == summary['plots'] and s['plots'] and all((report / p).is_file() for p in s['plots'])
    assert (report / 'thruster_pwm.png').stat().st_size > 10_000 and (report / 'pose.png').exists()


def test_replay_is_deterministic_and_reads_mcap(sim_bag: Path, tmp_path: Path) -> None:
    mcap = tmp_path / 'sim.mcap'
    assert _cli('convert', str(sim_bag), str(mcap), '--compression', 'zstd').returncode == 0
    a, b, c = tmp_path / 'a.bag', tmp_path / 'b.bag', tmp_path / 'c.mcap'
    for src, dst in ((sim_bag, a), (sim_bag, b), (mcap, c)):
        proc = _cli('replay', str(src), '--out', str(dst))
        assert proc.returncode == 0, proc.stderr
    # bit for bit, but for the solver's wall-clock solve time
    timed = TOPICS['mpc_solve_time'].name
    with open_reader(a) as ra, open_reader(b) as rb:
        msgs_a = [(t, ra.connections[c].topic, d) for t, c, d in ra.messages() if ra.connections[c].topic != timed]
        msgs_b = [(t, rb.connections[c].topic, d) for t, c, d in rb.messages() if rb.connections[c].topic != timed]
    assert msgs_a == msgs_b and len(msgs_a) > 500
    pwm_a = [(t, m.data.tolist()) for t, m in _series(a, TOPICS['thruster_pwm'].name)]
    pwm_c = [(t, m.data.tolist()) for t, m in _series(c, TOPICS['thruster_pwm'].name)]
    assert pwm_a == pwm_c and len(pwm_a) == 60


def test_changed_gains_give_different_commands_and_the_report_shows_it(sim_bag: Path, tmp_path: Path) -> None:
    vehicle = tmp_path / 'stiffer.yaml'
    vehicle.write_text(GAINS_YAML)
    report = tmp_path / 'report'
    proc = _cli('replay', str(sim_bag), '--out', str(tmp_path / 'o.bag'), '--vehicle', str(vehicle), '--report',
                str(report), '--json')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    s = json.loads((report / 'summary.json').read_text())
    pwm = s['comparison']['thruster_pwm']
    assert pwm['samples'] == 60
    assert pwm['max_all'] > 5.0 and pwm['rms_all'] > 0.5
    assert len(pwm['rms']) == 8 and max(pwm['max']) == pwm['max_all']
    assert s['vehicle'].endswith('stiffer.yaml')
    assert 'thruster_pwm.png' in s['plots']


def _odd_names_bag(path: Path) -> None:
    """A short bag with the sensors under other names (as an older launch file would have them)."""
    types = default_types()
    clock = SimClock(10.0)
    bus = Bus(types, clock)
    imu = bus.advertise('/old/imu', 'sensor_msgs/Imu')
    dvl = bus.advertise('/old/dvl', 'sonia_common/BodyVelocityDVL')
    with BagRecorder(path, types) as rec:
        bus.add_tap(rec.record)
        ex = Executor(bus)
        for i in range(1, 101):
            ex.run_until(10.0 + 0.01 * i)
            imu.publish(types.new('sensor_msgs/Imu', orientation=types.new('geometry_msgs/Quaternion', w=1.0)))
            if i % 5 == 0:
                dvl.publish(types.new('sonia_common/BodyVelocityDVL'))


def test_remap_feeds_recorded_topics_under_the_expected_names(tmp_path: Path) -> None:
    bag = tmp_path / 'odd.bag'
    _odd_names_bag(bag)
    refused = _cli('replay', str(bag), '--out', str(tmp_path / 'x.bag'))
    assert refused.returncode == 2 and 'no state inputs' in refused.stderr and '--remap' in refused.stderr
    assert not (tmp_path / 'x.bag').exists()
    imu, dvl = TOPICS['imu'].name, TOPICS['dvl'].name
    proc = _cli('replay', str(bag), '--out', str(tmp_path / 'y.bag'), '--remap', f'/old/imu:={imu}',
                f'/old/dvl:={dvl}', '--json')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s['inputs_fed'] == {'imu': 100, 'dvl': 20}
    assert s['reference']['kind'] == 'hold' and s['node']['mode'] == s['reference']['mode']
    assert s['outputs'][TOPICS['thruster_pwm'].name] == 9  # control steps at 10.11 ... 10.91 s (0.1 s period)
    proc = _cli('replay', str(bag), '--out', str(tmp_path / 'z.mcap'), '--remap', f'/old/imu:={imu}',
                f'/old/dvl:={dvl}', '--record-inputs', '--compression', 'zstd')  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    with open_reader(tmp_path / 'z.mcap') as r:
        counts: dict[str, int] = {}
        for _, cid, _ in r.messages():
            counts[r.connections[cid].topic] = counts.get(r.connections[cid].topic, 0) + 1
    assert counts[imu] == 100 and counts[dvl] == 20 and counts[TOPICS['thruster_pwm'].name] == 9


@pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
def test_legacy_recording_refused_without_adapter(tmp_path: Path) -> None:
    out = tmp_path / 'x.bag'
    proc = _cli('replay', str(LEGACY_BAG), '--out', str(out), '--adapter', 'none')
    assert proc.returncode == 2
    assert 'holds Euler angles in degrees' in proc.stderr and '--adapter auv7-odometry' in proc.stderr
    assert 'Traceback' not in proc.stderr and not out.exists()
    proc = _cli('replay', str(LEGACY_BAG), '--out', str(out), '--state-from', 'sensors')
    assert proc.returncode == 2 and 'not recorded' in proc.stderr


@pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
def test_legacy_recording_through_the_detected_adapter(tmp_path: Path) -> None:
    out = tmp_path / 'legacy_replay.bag'
    proc = _cli('replay', str(LEGACY_BAG), '--out', str(out), '--json')
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s['adapter'] == 'auv7-odometry' and s['state_from'] == 'odometry'
    assert any('rolled over' in n for n in s['adapter_notes'])
    assert 'adapter auv7-odometry' in proc.stderr  # reported, not silent
    assert s['inputs_fed'] == {'odometry_in': 4977}
    assert s['node']['sensor_on'] and s['node']['errors'] == 0
    assert s['node']['sensor_counters']['odometry'] == 4977  # none rejected as non-unit quaternions
    assert s['comparison'] == {} and 'nothing to compare' in s['comparison_note']
    cfg = load_vehicle('auv8')
    pwm = np.array([m.data for _, m in _series(out, TOPICS['thruster_pwm'].name)], dtype=int)
    assert len(pwm) == pytest.approx(498, abs=2)
    assert pwm.min() >= cfg.power.pwm_min and pwm.max() <= cfg.power.pwm_max
    # the adapted attitude: upright (roll near 0 once the rolled-over frame is undone), yaw as recorded (~140°)
    states = _series(out, TOPICS['auv_states'].name)
    o = states[len(states) // 2][1].pose.pose.orientation
    roll, _, yaw = euler_from_quat(np.array([o.w, o.x, o.y, o.z]))
    assert abs(math.degrees(roll)) < 10.0 and math.degrees(yaw) == pytest.approx(140.0, abs=8.0)


def test_replay_of_a_real_rosbag_recording(ros1: str, tmp_path: Path) -> None:
    """SONIA topics written by the Debian rosbag (genpy dynamic sonia_common), with planted bad IMU samples and
    recorded (fake) PWM: the node holds the pose, rejects the bad samples, and the comparison is reported."""
    from test_bag_tools import MSG_DIR, WRITER

    bag = tmp_path / 'pool.bag'
    proc = subprocess.run([ros1, '-c', WRITER, str(bag), 'lz4', str(MSG_DIR)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    report = tmp_path / 'report'
    proc = _cli('replay', str(bag), '--out', str(tmp_path / 'out.mcap'), '--report', str(report), '--json')
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s['state_from'] == 'sensors' and s['reference']['kind'] == 'hold'
    assert s['inputs_fed'] == {'kill_switch': 1, 'imu': 300, 'dvl': 60, 'depth': 60}
    counters = s['node']['sensor_counters']
    assert counters['rejected_imu'] == 2 and counters['imu'] == 298  # the NaN rate and the |q| = 2 sample
    assert s['node']['errors'] == 0 and s['node']['mode'] == s['reference']['mode']
    pwm = s['comparison']['thruster_pwm']
    assert pwm['samples'] == 30 and pwm['max_all'] > 0  # the recorded values are a ramp, not this controller's
    assert json.loads((report / 'summary.json').read_text())['comparison'] == s['comparison']


def test_reference_from_a_waypoints_file(tmp_path: Path) -> None:
    bag = tmp_path / 'odd.bag'
    _odd_names_bag(bag)
    remap = ['--remap', f'/old/imu:={TOPICS["imu"].name}', f'/old/dvl:={TOPICS["dvl"].name}']
    waypoints = tmp_path / 'go.yaml'
    waypoints.write_text(
        'interpolation: 0\nwaypoints:\n  - {position: [1.0, 0.0, 1.0], orientation: [0, 0, 0], frame: 0, speed: 1}\n'
    )
    runs = {}
    for ref in ('hold', str(waypoints)):
        proc = _cli(
            'replay', str(bag), '--out', str(tmp_path / f'{len(runs)}.bag'), '--reference', ref, *remap, '--json'
        )
        assert proc.returncode == 0, proc.stderr
        runs[ref] = json.loads(proc.stdout)
    s = runs[str(waypoints)]
    assert s['reference']['kind'] == 'file' and s['node']['refusals'] == 0 and s['node']['errors'] == 0
    hold = [m.data for _, m in _series(tmp_path / '0.bag', TOPICS['thruster_pwm'].name)]
    go = [m.data for _, m in _series(tmp_path / '1.bag', TOPICS['thruster_pwm'].name)]
    assert len(hold) == len(go) == 9
    assert max(int(np.abs(a.astype(int) - b.astype(int)).max()) for a, b in zip(hold, go, strict=True)) > 10
    bad = _cli('replay', str(bag), '--out', str(tmp_path / 'x.bag'), '--reference', str(tmp_path / 'nope.yaml'), *remap)
    assert bad.returncode == 2 and 'no such file' in bad.stderr and not (tmp_path / 'x.bag').exists()


def test_progress_bar_only_on_a_terminal(sim_bag: Path, tmp_path: Path) -> None:
    import fcntl
    import os
    import struct
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack('HHHH', 24, 100, 0, 0))  # a terminal has a size
    try:
        proc = subprocess.run([sys.executable, '-m', 'bag_tools', 'info', str(sim_bag)], stdout=subprocess.PIPE,
                              stderr=slave, timeout=60)  # fmt: skip
        os.set_blocking(master, False)
        try:
            tty = os.read(master, 65536).decode(errors='replace')
        except BlockingIOError:
            tty = ''
    finally:
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0 and 'msg' in tty and 'info' in tty  # tqdm drew on the terminal
    piped = _cli('info', str(sim_bag))
    assert piped.returncode == 0 and piped.stderr == ''  # nothing on a pipe


def test_replay_of_a_truncated_recording_stops_at_the_damage(sim_bag: Path, tmp_path: Path) -> None:
    from bag_tools.writer import BagWriter

    chunked = tmp_path / 'chunked.bag'  # the same recording in 64 kB chunks, as a long pool bag would be
    with open_reader(sim_bag) as r, BagWriter(chunked, 'lz4', chunk_size=64 * 1024) as w:
        ids = {cid: w.add_connection(info) for cid, info in r.connections.items()}
        for t, cid, data in r.messages():
            w.write(ids[cid], t, data)
    cut = tmp_path / 'cut.bag'
    data = chunked.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    out = tmp_path / 'out.bag'
    proc = _cli('replay', str(cut), '--out', str(out), '--json')
    assert proc.returncode == 1, proc.stderr
    s = json.loads(proc.stdout)
    assert s['damage'] and 'damaged at byte' in s['damage']
    assert 'replayed up to the damage' in proc.stderr
    pwm = s['comparison']['thruster_pwm']
    assert 0 < pwm['samples'] < 60 and pwm['max_all'] <= 1.0  # what was read replays exactly
    with open_reader(out) as r:
        assert r.damage is None and sum(1 for _ in r.messages()) > 0  # the output itself is complete


def _cut(src: Path, dst: Path, after_s: float, drop: set[str]) -> Path:
    """``src`` as a `rosbag record` started ``after_s`` into the mission would hold it, without ``drop``."""
    from bag_tools.writer import BagWriter

    with open_reader(src) as r:
        writer = BagWriter(dst)
        ids: dict[int, int] = {}
        for t, cid, data in r.messages():
            conn = r.connections[cid]
            if conn.topic in drop or t < after_s * 1e9:
                continue
            if cid not in ids:
                ids[cid] = writer.add_connection(conn)
            writer.write(ids[cid], t, data)
        writer.close()
    return dst


@pytest.fixture(scope='module')
def mission_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Seed simulation 1 (mode 10, MultiAddPose at 1 s) for 6 s, recorded by bag_tools.writer."""
    from sim.runner import run_scenario
    from sim.scenario import load_scenario

    path = tmp_path_factory.mktemp('mission') / 'simulation1.bag'
    run_scenario(load_vehicle('auv8'), load_scenario('simulation1').with_options(duration=6.0), path)
    return path


def test_mid_mission_recording_takes_the_mode_from_controller_info(mission_bag: Path, tmp_path: Path) -> None:
    """A recording started after set_mode (0.5 s) but before the waypoints (1 s): mode 10 is inferred from the
    recorded controller_info, said so, and the recorded trajectory is followed (the hold fallback is not)."""
    bag = _cut(mission_bag, tmp_path / 'mid.bag', 0.7, set())
    with open_reader(bag) as r:
        topics = {c.topic for c in r.connections.values()}
    assert TOPICS['set_mode'].name not in topics and TOPICS['multi_addpose'].name in topics
    proc = _cli('replay', str(bag), '--out', str(tmp_path / 'inferred.bag'), '--json')
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    info = TOPICS['controller_info'].name
    assert s['reference']['kind'] == 'recorded' and s['reference']['mode_from'] == f'{info} (mpc_mode)'
    assert [m['mode'] for m in s['reference']['modes_sent']] == [10]
    assert s['reference']['modes_sent'][0]['sent_at'] == pytest.approx(0.7, abs=0.05)  # with the first sensors
    assert s['node']['mode'] == 10 and s['node']['refusals'] == 0
    assert f'mode is inferred from the recorded {info} (mpc_mode): 10 (t=1.000)' in proc.stderr
    assert any('inferred' in w for w in s['warnings'])
    hold = json.loads(
        _cli('replay', str(bag), '--out', str(tmp_path / 'hold.bag'), '--json', '--reference', 'hold').stdout
    )
    assert hold['node']['mode'] != 10
    inferred_rms = s['comparison']['thruster_pwm']['rms_all']
    assert inferred_rms < 0.5 * hold['comparison']['thruster_pwm']['rms_all']  # measured 56 vs 242 µs


def test_mid_mission_recording_without_controller_info_warns_what_to_record(mission_bag: Path, tmp_path: Path) -> None:
    bag = _cut(mission_bag, tmp_path / 'bare.bag', 0.7, {TOPICS['controller_info'].name})
    proc = _cli('replay', str(bag), '--out', str(tmp_path / 'out.bag'), '--json')
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s['reference']['kind'] == 'hold'
    line = next(x for x in proc.stderr.splitlines() if 'HOLDS' in x)
    assert TOPICS['multi_addpose'].name in line and f'no {TOPICS["set_mode"].name}' in line
    assert 'start rosbag record before the mission' in line and '--reference' in line


def _no_auv_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ('AUV', 'LOCAL_AUV')}


@pytest.mark.skipif(not LEGACY_BAG.exists(), reason=f'legacy recording not found at {LEGACY_BAG}')
def test_legacy_report_for_a_control_engineer(tmp_path: Path) -> None:
    """The 2017 AUV7 recording: vehicle detected and said why, first line says what could not be shown, each axis
    with its error (angles in degrees), thrust and PWM with their limits and the time spent at them."""
    out, report = tmp_path / 'legacy.bag', tmp_path / 'report'
    proc = _cli('replay', str(LEGACY_BAG), '--out', str(out), '--report', str(report), '--json', env=_no_auv_env())
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)
    assert s['vehicle_choice']['vehicle'] == 'auv7' and 'AUV7 proc_navigation' in s['vehicle_choice']['why']
    assert s['vehicle'] == 'auv7.yaml'
    lines = (report / 'report.txt').read_text().splitlines()
    assert lines[0] == s['headline'] and lines[0].startswith('Could show: ')
    assert 'no recorded thruster commands: nothing to compare' in lines[0]
    assert 'no recorded set_mode or waypoints' in lines[0] and 'the state is the recorded one' in lines[0]
    assert lines[1].startswith('vehicle: auv7 (/proc_navigation/odom holds Euler angles in degrees')
    # tracking error per axis, recomputed here from what the node published (reference minus estimate)
    axes = s['tracking']
    assert list(axes) == ['x', 'y', 'z', 'roll', 'pitch', 'yaw']
    assert [axes[a]['unit'] for a in axes] == ['m', 'm', 'm', 'deg', 'deg', 'deg']
    states, refs = _series(out, TOPICS['auv_states'].name), _series(out, TOPICS['reference'].name)
    ts = np.array([t for t, _ in states]) * 1e-9
    tr = np.array([t for t, _ in refs]) * 1e-9
    tr_in = (tr >= ts[0]) & (tr <= ts[-1])
    z_err = np.array([m.pose.pose.position.z for _, m in refs])[tr_in] - np.interp(
        tr[tr_in], ts, [m.pose.pose.position.z for _, m in states]
    )
    assert axes['z']['rms'] == pytest.approx(float(np.sqrt(np.mean(z_err**2))), rel=1e-6)
    assert axes['z']['max_abs'] == pytest.approx(float(np.abs(z_err).max()), rel=1e-6)
    assert 0.1 < axes['yaw']['max_abs'] < 30.0  # degrees: a radian figure would be ~60 times smaller
    assert f'  z     rms {axes["z"]["rms"]:.3f} m, max {axes["z"]["max_abs"]:.3f} m' in lines
    # time at the limits, recomputed from the recorded new thrust
    cfg = load_vehicle('auv7')
    sat = s['saturation']['thrust_command']
    assert sat['limits'] == [cfg.mpc.tmin, cfg.mpc.tmax] and sat['unit'] == 'N'
    thrust = np.array([m.data for _, m in _series(out, TOPICS['thrust_command'].name)])
    at = ((thrust <= cfg.mpc.tmin + 1e-3) | (thrust >= cfg.mpc.tmax - 1e-3)).sum(axis=0) * cfg.mpc.ts
    assert sat['samples'] == len(thrust) and sat['at_limit_s'] == pytest.approx(at.tolist())
    assert max(sat['at_limit_s']) > 1.0  # open loop: the disturbance estimate winds the thrust up to the bounds
    pwm = s['saturation']['thruster_pwm']
    assert pwm['limits'] == [cfg.power.pwm_min, cfg.power.pwm_max] and pwm['unit'] == 'us'
    line = next(x for x in lines if x.startswith('thrust at its limits [-25, 30] N'))
    assert (
        f'T1 {sat["at_limit_s"][0]:.1f} s' in line and f'any thruster at a limit {sat["any_at_limit_s"]:.1f} s' in line
    )
    assert any(x.startswith('PWM at its limits [1100, 1900] µs') for x in lines)
    assert s['plots'] == ['pose.png', 'thrust.png', 'thruster_pwm.png']
    for name in s['plots']:
        data = (report / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20_000
    assert json.loads((report / 'summary.json').read_text())['headline'] == s['headline']


def test_vehicle_defaulted_is_said_and_environment_is_used(sim_bag: Path, tmp_path: Path) -> None:
    proc = _cli('replay', str(sim_bag), '--out', str(tmp_path / 'a.bag'), env=_no_auv_env())
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[0].startswith('Could show: how this controller (auv8)')
    assert 'vehicle auv8: DEFAULTED: nothing in the recording tells which vehicle' in proc.stdout
    env = {**_no_auv_env(), 'AUV': 'AUV7'}
    s = json.loads(_cli('replay', str(sim_bag), '--out', str(tmp_path / 'b.bag'), '--json', env=env).stdout)
    assert s['vehicle_choice'] == {
        'vehicle': 'auv7',
        'why': 'from AUV/LOCAL_AUV (sonia-deploy); nothing in the recording tells',
    }
    s = json.loads(_cli('replay', str(sim_bag), '--out', str(tmp_path / 'c.bag'), '--json', '--vehicle', 'auv8').stdout)
    assert s['vehicle_choice'] == {'vehicle': 'auv8', 'why': 'given by --vehicle'}
