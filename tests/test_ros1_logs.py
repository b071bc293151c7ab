"""Quiet logs (issue 14): real rostopic and rosbag peers coming and going cost one INFO line per peer joining and
one per peer leaving in the log of `python -m proc_control run --transport ros1`; the connection detail and the
retries after a publisher left stay at DEBUG."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

from conftest import RosMaster, wait_for


def _peer_lines(log: str) -> list[str]:
    return [line for line in log.splitlines() if ' INFO proc_control.ros1.peers: ' in line]


def test_rostopic_and_rosbag_peers_cost_one_info_line_each_way(
    rosmaster: RosMaster, python: str, tmp_path: Path
) -> None:
    log_path = tmp_path / 'node.log'
    with log_path.open('w') as log_file:
        node = subprocess.Popen(
            [python, '-m', 'proc_control', 'run', '--vehicle', 'auv8', '--transport', 'ros1', '--health-port', '0'],
            env=rosmaster.env,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            text=True,
        )
    try:
        assert wait_for(lambda: 'registered /proc_control' in log_path.read_text(), 30), log_path.read_text()
        echoes = 3
        for _ in range(echoes):  # latched: each echo connects, gets the status, disconnects
            subprocess.run(
                ['rostopic', 'echo', '-n', '1', '/proc_control/status'],
                env=rosmaster.env,
                capture_output=True,
                timeout=30,
                check=True,
            )
        for _ in range(2):  # a publisher joining and leaving (we then retry it at DEBUG until the master drops it)
            subprocess.run(
                ['rostopic', 'pub', '-1', '/provider_depth/depth', 'std_msgs/Float32', 'data: 1.5'],
                env=rosmaster.env,
                capture_output=True,
                timeout=30,
                check=True,
            )
        record = subprocess.Popen(  # one peer on every topic of ours
            ['rosbag', 'record', '-a', '-O', str(tmp_path / 'all.bag')],
            env=rosmaster.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=tmp_path,
        )
        assert wait_for(lambda: sum('/record_' in x for x in _peer_lines(log_path.read_text())) >= 1, 30)
        time.sleep(1.0)  # it subscribes to every topic of ours
        record.send_signal(signal.SIGINT)
        record.wait(30)
        assert wait_for(lambda: len(_peer_lines(log_path.read_text())) >= 2 * (echoes + 2 + 1), 15), _peer_lines(
            log_path.read_text()
        )
        time.sleep(0.5)  # a straggler line would show up now
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(30)
    log = log_path.read_text()
    peers = _peer_lines(log)
    echo_lines = [x for x in peers if '/rostopic_' in x and 'subscriber' in x]
    pub_lines = [x for x in peers if '/rostopic_' in x and 'publisher' in x]
    record_lines = [x for x in peers if '/record_' in x]
    assert len(echo_lines) == 2 * echoes, peers
    assert sum('joined on /proc_control/status' in x for x in echo_lines) == echoes
    assert sum(x.endswith('left (/proc_control/status)') for x in echo_lines) == echoes
    assert len(pub_lines) == 4 and sum('joined on /provider_depth/depth' in x for x in pub_lines) == 2, peers
    assert len(record_lines) == 2, peers  # one join and one leave although it subscribed to every topic
    assert 'joined on' in record_lines[0] and 'topics)' in record_lines[1]
    others = [x for x in log.splitlines() if ' INFO ' in x and x not in peers]
    # the rest is the start (address, registration, parameters, running) and the stop: nothing about peers
    assert not [x for x in others if '/rostopic_' in x or '/record_' in x or 'subscriber' in x], others
    assert len(others) <= 8, others
    assert not [x for x in log.splitlines() if ' proc_control.ros1.tcpros: ' in x and ' INFO ' in x]
    assert node.returncode == 0, log


def test_peer_log_counts_connections_per_peer_and_each_close_once(caplog) -> None:
    from proc_control.ros1.peers import PeerLog

    peers = PeerLog()
    with caplog.at_level('DEBUG', logger='proc_control.ros1.peers'):
        peers('subscriber', '/rec', '/a', 1, True)
        peers('subscriber', '/rec', '/b', 2, True)
        peers('subscriber', '/rec', '/a', 1, False)
        peers('subscriber', '/rec', '/a', 1, False)  # the write failure and the liveness check both saw it
        assert peers.peers() == {('subscriber', '/rec'): 1}
        peers('subscriber', '/rec', '/b', 2, False)
    assert peers.peers() == {}
    info = [r.getMessage() for r in caplog.records if r.levelname == 'INFO']
    assert info == ['subscriber /rec joined on /a', 'subscriber /rec left (/a, /b)']
    assert len(caplog.records) == 4  # + the second topic's join and the first close at DEBUG
