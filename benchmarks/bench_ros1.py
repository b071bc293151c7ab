"""Throughput and latency of sensor_msgs/Imu over TCPROS: ours -> rospy, rospy -> ours, rospy -> rospy (baseline).

One run starts its own rosmaster on 127.0.0.1 (real Debian ROS 1; peers under /usr/bin/python3) and stops everything
it started. Throughput: N messages published back to back, rate measured at the receiver from first to last
message (median over REPEATS runs). Latency: receive time minus header.stamp (set just before publish, same host
clock) at a steady RATE; p50 and p99. Publisher and subscriber sides are compared against rospy's own:
ours -> rospy vs rospy -> rospy measures our publisher, rospy -> ours vs rospy -> rospy our subscriber (bounded by
rospy's publisher), ours -> ours vs ours -> rospy both subscribers behind our faster publisher (ours in a child
process of this script). blast -> X: X's capacity on one pre-serialised stream (no publisher cost in the way).

Our subscriber always runs with issue 19's reader defence as the control process has it (proc_control.ros1.duty):
a ReadGuard following a 10 Hz loop beside the reader (a control step of LOOP_WORK s of CPU; its period's p50, p99
and max are printed), so the reader is held to 10 % of the interpreter while that loop is late. blast -> ours/imu
subscribes with the topic map's IMU budget (500 msg/s): the same stream is then a flood and is held.

    .venv/bin/python benchmarks/bench_ros1.py [--count 20000] [--repeats 5] [--rate 500] [--latency-count 1500]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from proc_control.messages import TopicMap, default_types
from proc_control.ros1 import ReadBudget, ReadGuard, Ros1Node, input_budget
from proc_control.ros1.header import frame
from proc_control.watchdog import PeriodWatchdog

ROS_PYTHON = '/usr/bin/python3'
TOPIC_A = '/bench/imu_a'
TOPIC_B = '/bench/imu_b'
LOOP_PERIOD = 0.1  # s: the control step's period (mpc/ts)
LOOP_WORK = 0.002  # s of CPU per step: about an MPC step under load

PUB = """
import sys, time, rospy
from sensor_msgs.msg import Imu
topic, count, rate, subs = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
rospy.init_node('bench_pub', anonymous=True, disable_signals=True)
pub = rospy.Publisher(topic, Imu, queue_size=max(count, 1))
while pub.get_num_connections() < subs:
    time.sleep(0.01)
time.sleep(0.5)
msg = Imu()
msg.orientation.w = 1.0
period = 1.0 / rate if rate > 0 else 0.0
t_next = time.time()
for i in range(count):
    if period:
        t_next += period
        delay = t_next - time.time()
        if delay > 0:
            time.sleep(delay)
    msg.linear_acceleration.x = float(i)
    msg.header.stamp = rospy.Time.from_sec(time.time())
    pub.publish(msg)
print('DONE', flush=True)
while not rospy.is_shutdown():
    time.sleep(0.1)
"""

SUB = """
import sys, json, time, rospy
from sensor_msgs.msg import Imu
topic, count = sys.argv[1], int(sys.argv[2])
rospy.init_node('bench_sub', anonymous=True, disable_signals=True)
times, lat = [], []
def cb(msg):
    now = time.time()
    times.append(now)
    lat.append(now - msg.header.stamp.to_sec())
rospy.Subscriber(topic, Imu, cb, queue_size=max(count, 1), tcp_nodelay=True)
print('READY', flush=True)
last = None
while len(times) < count:
    time.sleep(0.02)
    if times and last == len(times) and time.time() - times[-1] > 3.0:
        break
    last = len(times)
print('RESULT', json.dumps({'n': len(times), 'elapsed': times[-1] - times[0] if len(times) > 1 else 0.0,
                           'lat': lat}), flush=True)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


class Rig:
    """rosmaster + rospy peers on 127.0.0.1; everything started here is stopped by close()."""

    def __init__(self, tmp: Path) -> None:
        port = _free_port()
        self.env = {
            **os.environ,
            'ROS_MASTER_URI': f'http://127.0.0.1:{port}/',
            'ROS_IP': '127.0.0.1',
            'ROS_HOME': str(tmp / 'home'),
            'ROS_LOG_DIR': str(tmp / 'log'),
            'PYTHONUNBUFFERED': '1',
        }
        self.env.pop('ROS_HOSTNAME', None)
        self.procs: list[subprocess.Popen[str]] = []
        self.master = subprocess.Popen(
            ['rosmaster', '--core', '-p', str(port)], env=self.env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with socket.socket() as s:
                if s.connect_ex(('127.0.0.1', port)) == 0:
                    return
            time.sleep(0.05)
        raise RuntimeError('rosmaster did not start')

    def peer(self, code: str, *args: str) -> subprocess.Popen[str]:
        return self.command([ROS_PYTHON, '-c', code, *args])

    def command(self, cmd: list[str]) -> subprocess.Popen[str]:
        proc = subprocess.Popen(cmd, env=self.env, text=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        self.procs.append(proc)
        return proc

    @staticmethod
    def expect(proc: subprocess.Popen[str], prefix: str) -> str:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith(prefix):
                return line[len(prefix) :].strip()
        raise RuntimeError(f'peer exited without {prefix!r}')

    def stop(self, proc: subprocess.Popen[str]) -> None:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    def close(self) -> None:
        for proc in self.procs:
            self.stop(proc)
        self.stop(self.master)  # type: ignore[arg-type]


def rospy_to_rospy(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    sub = rig.peer(SUB, TOPIC_B, str(count))
    rig.expect(sub, 'READY')
    pub = rig.peer(PUB, TOPIC_B, str(count), str(rate), '1')
    result = json.loads(rig.expect(sub, 'RESULT'))
    rig.stop(pub)
    rig.stop(sub)
    return result


def ours_to_rospy(rig: Rig, count: int, rate: float, subscriber: list[str] | None = None) -> dict[str, Any]:
    types = default_types()
    with Ros1Node('bench_ours_pub', types, env=rig.env) as node:
        pub = node.advertise(TOPIC_A, 'sensor_msgs/Imu', queue_size=max(count, 1))
        sub = rig.peer(SUB, TOPIC_A, str(count)) if subscriber is None else rig.command([*subscriber, str(count)])
        rig.expect(sub, 'READY')
        while pub.subscriber_count < 1:
            time.sleep(0.01)
        time.sleep(0.5)
        msg = types.new('sensor_msgs/Imu')
        msg.orientation.w = 1.0
        period = 1.0 / rate if rate > 0 else 0.0
        t_next = time.time()
        for i in range(count):
            if period:
                t_next += period
                delay = t_next - time.time()
                if delay > 0:
                    time.sleep(delay)
            msg.linear_acceleration.x = float(i)
            now = time.time()
            msg.header.stamp.sec = int(now)
            msg.header.stamp.nanosec = int((now - int(now)) * 1e9)
            pub.publish(msg)
        result = json.loads(rig.expect(sub, 'RESULT'))
        rig.stop(sub)
    return result


def blast(rig: Rig, count: int, subscriber: list[str] | None) -> dict[str, Any]:
    """Subscriber capacity: ``count`` pre-serialised Imu frames handed to the socket in one write (no publisher
    cost in the way), to rospy's subscriber (``subscriber`` None) or to ours."""
    types = default_types()
    with Ros1Node('bench_blast', types, env=rig.env) as node:
        pub = node.advertise(TOPIC_A, 'sensor_msgs/Imu')
        sub = rig.peer(SUB, TOPIC_A, str(count)) if subscriber is None else rig.command([*subscriber, str(count)])
        rig.expect(sub, 'READY')
        while pub.subscriber_count < 1:
            time.sleep(0.01)
        time.sleep(0.5)
        msg = types.new('sensor_msgs/Imu')
        msg.header.stamp.sec = int(time.time())
        one = types.serialize(msg)
        pub.publication.connections[0].push(frame(one) * count)  # one push of ``count`` complete frames
        result = json.loads(rig.expect(sub, 'RESULT'))
        rig.stop(sub)
    return result


def blast_to_rospy(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    return blast(rig, count, None)


def blast_to_ours(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    return blast(rig, count, [sys.executable, __file__, '--subscriber'])


def blast_to_ours_imu(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    """The same with the IMU input's budget of the topic map: this stream is a flood for it, held to 10 %."""
    return blast(rig, count, [sys.executable, __file__, '--budget', 'imu', '--subscriber'])


def ours_to_ours(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    """Our publisher (this process) to our subscriber (another process): our subscriber behind a fast publisher."""
    return ours_to_rospy(rig, count, rate, subscriber=[sys.executable, __file__, '--subscriber'])


def rospy_to_ours(rig: Rig, count: int, rate: float) -> dict[str, Any]:
    pub = rig.peer(PUB, TOPIC_A, str(count), str(rate), '1')
    result = receive(rig.env, count, lambda: rig.expect(pub, 'DONE'))
    rig.stop(pub)
    return result


class Loop:
    """A 10 Hz loop beside the reader, as the control step: LOOP_WORK s of CPU per step, its periods recorded by the
    node's PeriodWatchdog, which ``guard`` follows (the readers are held while it is late)."""

    def __init__(self, guard: ReadGuard) -> None:
        self.watchdog = PeriodWatchdog(2 * LOOP_PERIOD, 3600.0, time.monotonic)
        guard.follow(self.watchdog.since_last, LOOP_PERIOD)
        self.periods: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        a = np.ones((20, 20))
        nxt = time.monotonic()
        while not self._stop.is_set():
            period = self.watchdog.tick()
            if period is not None:
                self.periods.append(period)
            t = time.thread_time()
            while time.thread_time() - t < LOOP_WORK:
                a = a @ a / 20.0
            nxt += LOOP_PERIOD
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def close(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join(2.0)
        p = np.array(self.periods or [0.0])
        return {'p50': float(np.median(p)), 'p99': float(np.percentile(p, 99)), 'max': float(p.max())}


def receive(env: dict[str, str], count: int, wait_sent: Any = None, budget: ReadBudget | None = None) -> dict[str, Any]:
    """Our subscriber (with the guard and its loop, see Loop): ``count`` Imu messages on TOPIC_A, receive times and
    latencies, the loop's period and how often the reader was held."""
    times: list[float] = []
    lat: list[float] = []
    done = threading.Event()

    def cb(msg: Any) -> None:
        now = time.time()
        times.append(now)
        lat.append(now - (msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))
        if len(times) >= count:
            done.set()

    guard = ReadGuard()
    loop = Loop(guard)
    with Ros1Node(f'bench_ours_sub_{os.getpid()}', default_types(), env=env, guard=guard) as node:
        sub = node.subscribe(TOPIC_A, 'sensor_msgs/Imu', cb, queue_size=max(count, 1), budget=budget)
        if wait_sent is not None:
            wait_sent()
        else:
            print('READY', flush=True)
        last = -1
        while not done.wait(3.0) and last != len(times):  # stop early only if nothing arrives for 3 s
            last = len(times)
        held = sum(c.throttled for c in sub.connections)
    return {
        'n': len(times),
        'elapsed': times[-1] - times[0] if len(times) > 1 else 0.0,
        'lat': lat,
        'loop': loop.close(),
        'held': held,
        'late_seen': guard.late_seen,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--count', type=int, default=20000, help='messages per throughput run')
    parser.add_argument('--repeats', type=int, default=5, help='throughput runs per direction (median reported)')
    parser.add_argument('--rate', type=float, default=500.0, help='Hz for the latency runs')
    parser.add_argument('--latency-count', type=int, default=1500, help='messages per latency run')
    parser.add_argument('--subscriber', type=int, metavar='COUNT', help=argparse.SUPPRESS)  # child of ours -> ours
    parser.add_argument('--budget', help=argparse.SUPPRESS)  # child: the topic map input whose budget it takes
    args = parser.parse_args()
    if args.subscriber is not None:
        budget = input_budget(TopicMap.default()[args.budget]) if args.budget else None
        print('RESULT', json.dumps(receive(dict(os.environ), args.subscriber, budget=budget)), flush=True)
        return 0
    cases = {
        'ours -> rospy': ours_to_rospy,
        'rospy -> ours': rospy_to_ours,
        'rospy -> rospy': rospy_to_rospy,
        'ours -> ours': ours_to_ours,
        'blast -> rospy': blast_to_rospy,
        'blast -> ours': blast_to_ours,
        'blast -> ours/imu': blast_to_ours_imu,
    }
    latency_cases = ('ours -> rospy', 'rospy -> ours', 'rospy -> rospy', 'ours -> ours')
    thr: dict[str, list[float]] = {k: [] for k in cases}
    loss: dict[str, int] = {k: 0 for k in cases}
    loops: dict[str, list[dict[str, Any]]] = {k: [] for k in cases}
    lat: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory() as tmp:
        rig = Rig(Path(tmp))
        try:
            for _ in range(args.repeats):
                for name, case in cases.items():  # interleaved so load changes hit every case alike
                    r = case(rig, args.count, 0.0)
                    thr[name].append((r['n'] - 1) / r['elapsed'] if r['elapsed'] else 0.0)
                    loss[name] += args.count - r['n']
                    if 'loop' in r:
                        loops[name].append({**r['loop'], 'held': r['held'], 'late_seen': r['late_seen']})
            for name in latency_cases:
                r = cases[name](rig, args.latency_count, args.rate)
                lat[name] = np.array(r['lat'][50:]) * 1e3  # skip the warm-up
        finally:
            rig.close()
    print(
        f'sensor_msgs/Imu over TCPROS, 127.0.0.1; throughput: {args.count} msgs x {args.repeats} runs back to back; '
        f'latency: {args.latency_count} msgs at {args.rate:g} Hz'
    )
    head = f'{"direction":<16}{"thr median msg/s":>18}  {"runs (msg/s)":<44}{"lost":>7}'
    print(head + f'{"lat p50 ms":>12}{"lat p99 ms":>12}')
    for name in cases:
        runs = ', '.join(f'{v:,.0f}' for v in thr[name])
        p50, p99 = (f'{np.percentile(lat[name], q):>12.3f}' for q in (50, 99)) if name in lat else (f'{"-":>12}',) * 2
        print(f'{name:<16}{statistics.median(thr[name]):>18,.0f}  {runs:<44}{loss[name]:>7}{p50}{p99}')

    def ratio(a: str, b: str) -> str:
        return f'{statistics.median(thr[a]) / statistics.median(thr[b]):.2f}'

    def lat_ratio(a: str, b: str) -> str:
        return f'{np.percentile(lat[a], 50) / np.percentile(lat[b], 50):.2f}'

    print('throughput ratios (target >= 1):')
    print(f'  publisher:  ours->rospy / rospy->rospy = {ratio("ours -> rospy", "rospy -> rospy")}')
    print(
        f'  subscriber: rospy->ours / rospy->rospy = {ratio("rospy -> ours", "rospy -> rospy")}'
        " (both bounded by rospy's publisher)"
    )
    print(
        f'  subscriber: blast->ours / blast->rospy = {ratio("blast -> ours", "blast -> rospy")}'
        ' (same pre-serialised stream, capacity; reader guard on, following the 10 Hz loop)'
    )
    print(
        f'  subscriber: blast->ours/imu / blast->rospy = {ratio("blast -> ours/imu", "blast -> rospy")}'
        ' (the same with the IMU input budget, 500 msg/s: a flood for it, held to 10 %)'
    )
    print(f'  ours->ours / rospy->rospy = {ratio("ours -> ours", "rospy -> rospy")}')
    print(f'the 10 Hz loop beside our reader ({LOOP_WORK * 1e3:g} ms CPU a step), per run: period p50 / p99 / max ms, '
          'reader pauses (held), late steps the guard saw')  # fmt: skip
    for name, runs in loops.items():
        if runs:
            text = '; '.join(
                f'{r["p50"] * 1e3:.0f}/{r["p99"] * 1e3:.0f}/{r["max"] * 1e3:.0f} held {r["held"]} late {r["late_seen"]}'
                for r in runs
            )
            print(f'  {name:<18}{text}')
    print(
        f'latency p50 ratios: ours->rospy / rospy->rospy = {lat_ratio("ours -> rospy", "rospy -> rospy")}, '
        f'rospy->ours / rospy->rospy = {lat_ratio("rospy -> ours", "rospy -> rospy")}'
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())
