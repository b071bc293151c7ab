"""Period of a 10 Hz publishing loop in our ROS 1 node while peers attack its slave API and TCPROS port (issue 19).

A real rosmaster on 127.0.0.1 (Debian ROS 1); our node subscribes to /bench/chatter and publishes /bench/pwm from a
10 Hz loop in this process, like the control loop. Phases, each ``--seconds`` long: quiet (the baseline), then
publisherUpdate with ``--uris`` bogus URIs (repeated every second), then ``--idle`` idle TCP connections to the
TCPROS and XML-RPC ports opened, held and closed, then ``--floods`` publishers (child processes of this script,
our publisher) blasting pre-serialised frames at /bench/chatter as fast as the socket takes them. Per phase: the
loop period's median, p99 and max, peak thread count, the reader's pauses (held to 10 %) and the late steps the
node's ReadGuard saw (it follows the loop, as `proc_control run` makes it follow the control step;
``--no-guard``: it follows nothing); ratio = phase max / quiet max. Before the fix (issue 19): gaps up to 0.5 s and
0.31 s.

    .venv/bin/python benchmarks/bench_ros1_hostile.py [--seconds 5] [--uris 2000] [--idle 800] [--floods 4]
        [--no-guard] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import xmlrpc.client
from pathlib import Path
from typing import Any

import numpy as np

from proc_control.messages import default_types
from proc_control.ros1 import ReadGuard, Ros1Node
from proc_control.ros1.header import frame
from proc_control.watchdog import PeriodWatchdog

PERIOD = 0.1
FLOOD_START = 3.0  # s for a flooding child to start and connect: its flood phase lasts --seconds more


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Loop:
    """A 10 Hz loop publishing one message per period; records each period."""

    def __init__(self, node: Ros1Node) -> None:
        self.pub = node.advertise('/bench/pwm', 'std_msgs/UInt16MultiArray')
        self.types = node.types
        self.periods: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.threads_peak = 0
        self.watchdog = PeriodWatchdog(2 * PERIOD, 3600.0, time.monotonic)  # what a guard follows

    def _run(self) -> None:
        last = time.monotonic()
        nxt = last + PERIOD
        while not self._stop.is_set():
            time.sleep(max(0.0, nxt - time.monotonic()))
            self.watchdog.tick()
            now = time.monotonic()
            self.periods.append(now - last)
            last = now
            nxt += PERIOD
            if nxt < now:
                nxt = now + PERIOD
            self.pub.publish(self.types.new('std_msgs/UInt16MultiArray', data=np.full(8, 1500, dtype=np.uint16)))
            self.threads_peak = max(self.threads_peak, threading.active_count())

    def phase(self, seconds: float, attack: Any = None) -> dict[str, float]:
        self.periods.clear()
        self.threads_peak = threading.active_count()
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if attack is not None:
                attack()
            time.sleep(min(1.0, max(0.0, deadline - time.monotonic())))
        p = sorted(self.periods)
        return {
            'median_s': statistics.median(p),
            'p99_s': p[min(len(p) - 1, int(0.99 * len(p)))],
            'max_s': p[-1],
            'threads_peak': self.threads_peak,
        }

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def flood_child(env: dict[str, str], seconds: float) -> int:
    """One flooding publisher: as many pre-serialised std_msgs/String frames as /bench/chatter's subscriber takes,
    for ``seconds`` from its connection; prints how many it handed to the socket."""
    types = default_types()
    payload = types.serialize(types.new('std_msgs/String', data='x' * 16), 'std_msgs/String')
    per = 4096
    chunk = frame(payload) * per
    with Ros1Node(f'bench_flood_{os.getpid()}', types, env=env) as node:
        pub = node.advertise('/bench/chatter', 'std_msgs/String')
        deadline = time.monotonic() + 30
        while not pub.publication.connections and time.monotonic() < deadline:
            time.sleep(0.01)
        pushed = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end and pub.publication.connections:
            conn = pub.publication.connections[0]
            if conn.sent >= pushed:  # one chunk in flight at a time: the subscriber's pace, no queue growing
                conn.push(chunk)
                pushed += 1
            else:
                time.sleep(0.0005)
        sent = conn.sent * per if pushed else 0
    print(sent, flush=True)
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=5.0, help='length of each phase')
    parser.add_argument('--uris', type=int, default=2000, help='bogus publisher URIs per publisherUpdate')
    parser.add_argument('--idle', type=int, default=800, help='idle TCP connections opened')
    parser.add_argument('--floods', type=int, default=4, help='flooding publishers in the last phase (0: none)')
    parser.add_argument('--no-guard', action='store_true', help="the node's ReadGuard follows no loop (before)")
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--flood-child', type=float, help=argparse.SUPPRESS)  # child: flood for this many s
    args = parser.parse_args()
    if args.flood_child is not None:
        return flood_child(dict(os.environ), args.flood_child)
    tmp = Path(tempfile.mkdtemp(prefix='bench_hostile_'))
    port = _free_port()
    env = {'ROS_MASTER_URI': f'http://127.0.0.1:{port}/', 'ROS_IP': '127.0.0.1', 'ROS_HOME': str(tmp)}
    master = subprocess.Popen(
        ['rosmaster', '--core', '-p', str(port)], env={**os.environ, **env},
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    out: dict[str, Any] = {}
    try:
        guard = ReadGuard()
        node = Ros1Node('bench_hostile', default_types(), env={**os.environ, **env}, guard=guard)
        chatter = node.subscribe('/bench/chatter', 'std_msgs/String', lambda m: None)
        loop = Loop(node)
        if not args.no_guard:
            guard.follow(loop.watchdog.since_last, PERIOD)
        node.start(wait_master=10.0)
        loop.start()
        out['quiet'] = loop.phase(args.seconds)
        with socket.socket() as closed:
            closed.bind(('127.0.0.1', 0))
            bogus = [f'http://127.0.0.1:{closed.getsockname()[1]}/b{i}' for i in range(args.uris)]
        slave = xmlrpc.client.ServerProxy(node.uri)

        def update() -> None:
            slave.publisherUpdate('/attacker', '/bench/chatter', bogus)

        out['bogus_publisher_update'] = loop.phase(args.seconds, update)
        host, tport = node.tcpros_address
        sport = int(node.uri.rsplit(':', 1)[1].strip('/'))
        idle: list[socket.socket] = []

        def flood() -> None:
            if idle:
                return
            for i in range(args.idle):
                with contextlib.suppress(OSError):
                    idle.append(socket.create_connection((host, tport if i % 4 else sport), timeout=2))

        out['idle_connections'] = loop.phase(args.seconds, flood)

        def close_all() -> None:
            while idle:
                idle.pop().close()

        out['idle_connections_closing'] = loop.phase(args.seconds, close_all)
        if args.floods:
            floods: list[subprocess.Popen[str]] = []

            def start_floods() -> None:
                if not floods:
                    floods.extend(
                        subprocess.Popen(
                            [sys.executable, __file__, '--flood-child', str(args.seconds)],
                            env={**os.environ, **env},
                            stdout=subprocess.PIPE,
                            text=True,
                        )
                        for _ in range(args.floods)
                    )

            name = f'flood_{args.floods}_publishers'
            out[name] = loop.phase(args.seconds + FLOOD_START, start_floods)  # the whole flood
            sent = sum(int(p.communicate(timeout=60)[0].strip() or 0) for p in floods)
            held = sum(c.throttled for c in chatter.connections)
            out[name].update({'sent_msgs': sent, 'reader_pauses': held, 'late_seen': guard.late_seen})
        loop.stop()
        node.close()
    finally:
        master.terminate()
        master.wait(5)
    base = out['quiet']['max_s']
    for r in out.values():
        r['max_ratio_to_quiet'] = r['max_s'] / base
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f'10 Hz loop period per phase ({args.seconds} s each; {args.uris} bogus URIs, {args.idle} idle connections, '
        f'{args.floods} flooding publishers; guard {"off" if args.no_guard else "following the loop"})'
    )
    print(f'{"phase":26s} {"median s":>9s} {"p99 s":>7s} {"max s":>7s} {"max/quiet":>9s} {"threads":>7s}')
    for name, r in out.items():
        print(f'{name:26s} {r["median_s"]:9.4f} {r["p99_s"]:7.4f} {r["max_s"]:7.4f} '
              f'{r["max_ratio_to_quiet"]:9.2f} {r["threads_peak"]:7d}')  # fmt: skip
        if 'sent_msgs' in r:
            rate = r['sent_msgs'] / args.seconds
            print(f'{"":26s} {rate:,.0f} msg/s flooded, {r["reader_pauses"]} reader pauses, '
                  f'{r["late_seen"]} late steps seen by the guard')  # fmt: skip
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
