"""sim.live: the plant and its emulated sensors on a wall-clock bus, as ``python -m proc_control run --sim`` uses it."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from conftest import free_port
from proc_control.config import load_vehicle
from proc_control.health import query
from proc_control.messages import Bus, Executor, TopicMap, WallClock, default_types
from proc_control.model import VehicleModel
from proc_control.model.buoyancy import floating_depth
from proc_control.node import ControlNode
from sim.live import LiveError, LivePlant, attach_live
from sim.metrics import odometry_state
from sim.scenario import load_scenario

CFG = load_vehicle('auv8')
TOPICS = TopicMap.default()


def test_attach_live_runs_the_node_against_the_plant_in_wall_time():
    bus = Bus(default_types(), WallClock())
    node = ControlNode(CFG, bus, TOPICS)
    truth = bus.subscribe(TOPICS.name('sim_truth'), 'nav_msgs/Odometry', None, queue_size=None)
    modes = bus.subscribe(TOPICS.name('set_mode'), 'std_msgs/UInt8', None, queue_size=None)
    close = attach_live(CFG, bus, 'simulation1', seed=3)
    stop = threading.Event()
    spin = threading.Thread(target=Executor(bus).spin, args=(stop,), daemon=True)
    t0 = time.time()
    spin.start()
    try:
        time.sleep(4.0)
    finally:
        close()
        time.sleep(0.2)  # a tick already due may still fire
        stop.set()
        spin.join(5.0)
    rows = [(e.t - t0, odometry_state(e.msg)) for e in truth.take()]
    assert [e.msg.data for e in modes.take()] == [10]  # the scenario's mode, sent once
    assert node.mode == 10 and node.sensor_on and node.errors == 0
    # 50 Hz truth over 4 s of wall time, starting at the floating depth and diving towards 1 m.
    assert 150 <= len(rows) <= 210
    z = np.array([r[1][2] for r in rows])
    assert z[0] == pytest.approx(floating_depth(VehicleModel.from_physics(CFG.physics)), abs=0.01)
    assert z[-1] > z[0] + 0.15
    # The node's estimate follows the plant it controls.
    est = node.estimator.state()
    assert np.linalg.norm(est[:3] - rows[-1][1][:3]) < 0.05
    # Once closed, nothing is published any more.
    time.sleep(0.1)
    assert truth.take() == []


def test_live_plant_refuses_a_mode_the_vehicle_does_not_have():
    from dataclasses import replace

    bus = Bus(default_types(), WallClock())
    scenario = replace(load_scenario('simulation1'), mode=99)
    with pytest.raises(LiveError, match='mode 99'):
        LivePlant(CFG, bus, scenario)


def test_proc_control_run_with_sim_through_the_cli():
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, '-m', 'proc_control', 'run', '--sim', 'simulation1', '--duration', '5',
         '--health-port', str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    health = None
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                h = query(port, timeout=1.0)
            except OSError:
                time.sleep(0.1)
                continue
            if h.get('mode') == 10 and h.get('t', 0) > 0:
                health = h
                time.sleep(1.0)
                health = query(port, timeout=1.0)
                break
            time.sleep(0.1)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert health is not None, err
    assert health['mode'] == 10 and health['sensor_on'] and health['healthy'] and health['errors'] == 0
    assert health['imu_age_s'] < 0.1 and health['dvl_age_s'] < 0.2  # 100 Hz and 20 Hz, live
    assert health['sensor_counters']['imu'] > 100
    assert 'mode 10 (trajectory)' in err


def test_proc_control_run_with_an_unknown_scenario_is_one_line():
    proc = subprocess.run(
        [sys.executable, '-m', 'proc_control', 'run', '--sim', 'nosuch', '--duration', '1', '--health-port', '0'],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert '--sim nosuch' in last and 'Traceback' not in proc.stderr
