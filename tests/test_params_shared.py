"""The node's effective parameters on the parameter server under SONIA's names (real rosmaster, rosparam, rospy);
a later change is logged as taking effect at restart; what the node added is withdrawn when it stops."""

from __future__ import annotations

import subprocess
import threading
import time
from typing import Any

import numpy as np
import yaml

from conftest import RosMaster, free_port, wait_for
from proc_control.config import load_vehicle
from proc_control.config.loader import changed_parameters, sonia_parameters
from proc_control.ros1 import MasterClient, nest


def test_shared_parameters_load_back_to_the_same_configuration() -> None:
    for vehicle, profile in (('auv8', None), ('auv7', None), ('auv8', 'seed2021')):
        cfg = load_vehicle(vehicle, profile)
        flat = sonia_parameters(cfg)
        assert all(k.startswith('/proc_control/') for k in flat)
        assert flat['/proc_control/physics/mass'] == cfg.physics.mass
        assert isinstance(flat['/proc_control/physics/I'], str)  # arrays as SONIA's files write them
        other = 'auv7' if vehicle == 'auv8' else 'auv8'  # the parameters alone decide, whatever the file
        back = load_vehicle(other, None, flat)
        assert changed_parameters(cfg, back) == []
        assert np.array_equal(back.physics.inertia, cfg.physics.inertia) and back.mpc.ts == cfg.mpc.ts
        assert nest(flat, '/proc_control')['mpc']['tmax'] == cfg.mpc.tmax


def _rosparam(master: RosMaster, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(['rosparam', *args], env=master.env, capture_output=True, text=True, timeout=30)


class _Lines:
    """The node's stderr, read continuously (so its pipe never fills)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            self.lines.append(line.rstrip('\n'))

    def has(self, text: str) -> bool:
        return any(text in line for line in self.lines)


RUN = ['run', '--vehicle', 'auv8', '--transport', 'ros1', '--duration', '60']

ROSPY_GET = r"""
import json, sys, rospy
print(json.dumps([rospy.get_param('/proc_control/mpc/tmax'), rospy.get_param('/proc_control/physics/I'),
                  rospy.get_param('/proc_control/modes/10/gains')]))
"""


def test_node_shares_its_parameters_and_logs_later_changes(rosmaster: RosMaster, python: str, ros1: str) -> None:
    master = MasterClient(rosmaster.uri, '/tester')
    assert _rosparam(rosmaster, 'set', '/proc_control/physics/mass', '40.5').returncode == 0  # an override
    env = {**rosmaster.env, 'PROC_CONTROL_HEALTH_PORT': str(free_port())}
    proc = subprocess.Popen(
        [python, '-m', 'proc_control', *RUN], env=env, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    log = _Lines(proc)
    try:
        assert wait_for(lambda: log.has('running: vehicle auv8'), timeout=30), '\n'.join(log.lines[-20:])
        expected = sonia_parameters(load_vehicle('auv8', None, {'/proc_control/physics/mass': 40.5}))
        got = master.get_param('/proc_control')
        assert nest(expected, '/proc_control') == got
        assert yaml.safe_load(_rosparam(rosmaster, 'get', '/proc_control/physics/mass').stdout) == 40.5
        peer = subprocess.run([ros1, '-c', ROSPY_GET], env=rosmaster.env, capture_output=True, text=True, timeout=30)
        assert peer.returncode == 0, peer.stderr
        tmax, inertia, gains = yaml.safe_load(peer.stdout)
        assert tmax == 30.0 and gains == 'c10'
        assert [float(x) for x in inertia.split(',')][:2] == [0.502, -0.0013]

        assert _rosparam(rosmaster, 'set', '/proc_control/mpc/tmax', '20').returncode == 0
        assert wait_for(lambda: log.has('parameter /proc_control/mpc/tmax changed to 20'), timeout=15), log.lines[-5:]
        line = next(x for x in log.lines if 'parameter /proc_control/mpc/tmax changed' in x)
        assert 'WARNING' in line and '(running with 30.0): takes effect at restart' in line
        ov = '1,60,70,90,90,90,90,0,0,0,0,0,0'
        assert _rosparam(rosmaster, 'set', '/proc_control/mpc/gains/default/ov', ov).returncode == 0
        assert wait_for(lambda: log.has('parameter /proc_control/mpc/gains/default/ov changed'), timeout=15)
        line = next(x for x in log.lines if 'gains/default/ov changed' in x)
        assert 'takes effect at restart; gains change at run time on /proc_control/set_mpc_gains' in line
        assert _rosparam(rosmaster, 'set', '/proc_control/mpc/tmx', '5').returncode == 0
        assert wait_for(lambda: log.has('/proc_control/mpc/tmx: unknown key'), timeout=15)
        line = next(x for x in log.lines if '/proc_control/mpc/tmx: unknown key' in x)
        assert 'the next start would refuse it' in line and '(did you mean /proc_control/mpc/tmax?)' in line
        assert proc.poll() is None  # the node runs on with what it started with
    finally:
        proc.terminate()
        proc.wait(30)
    # withdrawn: what the node added and nobody changed; kept: the override set before and the user's changes
    left: dict[str, Any] = master.get_param('/proc_control')
    assert left == {'physics': {'mass': 40.5}, 'mpc': {'tmax': 20, 'tmx': 5, 'gains': {'default': {'ov': ov}}}}
    assert 'Traceback' not in '\n'.join(log.lines)


def test_node_without_parameters_leaves_the_server_empty(rosmaster: RosMaster, python: str) -> None:
    env = {**rosmaster.env, 'PROC_CONTROL_HEALTH_PORT': str(free_port())}
    proc = subprocess.Popen(
        [python, '-m', 'proc_control', *RUN], env=env, text=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    log = _Lines(proc)
    master = MasterClient(rosmaster.uri, '/tester')
    try:
        assert wait_for(lambda: log.has('running: vehicle auv8'), timeout=30), '\n'.join(log.lines[-20:])
        assert master.get_param('/proc_control/mpc/tmax') == 30.0
    finally:
        proc.terminate()
        proc.wait(30)
    deadline = time.monotonic() + 5
    while master.has_param('/proc_control') and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not master.has_param('/proc_control')
