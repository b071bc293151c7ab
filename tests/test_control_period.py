"""Issue 19 item 2: the control step runs on time whatever arrives (in-process bus, wall clock, the live plant).

Each test runs the node against sim.live's plant (station keeping) on a WallClock bus with the real executor, attacks
one input, and measures the PWM message times: no gap > 0.3 s (generous: the test machines are loaded; the period
p99 is printed for the report), and the health report carries the watchdog's figures.
"""

from __future__ import annotations

import gc
import logging
import threading
import time
from typing import Any

import numpy as np
import pytest

from proc_control.config import load_vehicle
from proc_control.messages import Bus, Executor, TopicMap, WallClock, default_types
from proc_control.node import ControlNode, NodeStatus
from proc_control.trajectory.waypoint import Waypoint
from proc_control.watchdog import PeriodWatchdog
from sim.live import attach_live
from sim.scenario import addpose_msg

CFG = load_vehicle('auv8')
TOPICS = TopicMap.default()
TYPES = default_types()
MAX_GAP = 0.3  # s


class LiveRig:
    """Node + live plant (station_keeping) on a wall-clock bus, the executor in its own thread."""

    def __init__(self, scenario: str = 'station_keeping') -> None:
        self.bus = Bus(default_types(), WallClock())
        self.node = ControlNode(CFG, self.bus, TOPICS)
        self.pwm = self.bus.subscribe(TOPICS.name('thruster_pwm'), 'std_msgs/UInt16MultiArray', None, queue_size=None)
        self.close_plant = attach_live(CFG, self.bus, scenario, seed=1)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=Executor(self.bus).spin, args=(self.stop,), daemon=True)

    def __enter__(self) -> LiveRig:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close_plant()
        self.stop.set()
        self.thread.join(10.0)
        self.node.close()

    def publish(self, key: str, msg: Any) -> None:
        self.bus.publish(TOPICS.name(key), msg, TOPICS[key].typename)

    def pwm_times(self) -> np.ndarray:
        return np.array([e.t for e in self.pwm.take()])


def gaps(times: np.ndarray) -> tuple[float, float]:
    d = np.diff(times)
    return float(d.max()), float(np.percentile(d, 99))


def test_watchdog_counts_misses_and_sees_a_stall_in_progress() -> None:
    now = [0.0]
    dog = PeriodWatchdog(0.2, 30.0, lambda: now[0])
    for _ in range(11):
        dog.tick()
        now[0] += 0.1
    rep = dog.report()
    assert rep.count == 10 and rep.last == pytest.approx(0.1) and rep.max == pytest.approx(0.1) and rep.ok
    now[0] += 0.5  # a stall, still running: seen before the next tick
    rep = dog.report()
    assert not rep.ok and rep.since_last == pytest.approx(0.6) and rep.missed == 0
    dog.tick()
    rep = dog.report()
    assert rep.missed == 1 and rep.missed_in_window == 1 and rep.max == pytest.approx(0.6) and not rep.ok
    for _ in range(301):  # 30 s of good periods: the miss leaves the window
        now[0] += 0.1
        dog.tick()
    rep = dog.report()
    assert rep.ok and rep.missed == 1 and rep.missed_in_window == 0 and rep.max == pytest.approx(0.1)


def test_executor_fires_due_timers_while_an_input_floods() -> None:
    """Callbacks slower than the publisher (0.3 ms each, published as fast as a thread can): an unbounded
    spin_once never returned to the timers; ``batch`` messages later they fire (drop policy: the queue's oldest)."""
    bus = Bus(default_types(), WallClock())
    ticks: list[float] = []
    bus.clock.add_timer(0.1, lambda t: ticks.append(time.monotonic()))

    def busy(msg: Any) -> None:  # holds the interpreter like a decoding callback (a sleep would release it)
        end = time.perf_counter() + 0.0003
        while time.perf_counter() < end:
            pass

    sub = bus.subscribe('/flood', 'std_msgs/Float32', busy)
    stop = threading.Event()
    msg = bus.new('std_msgs/Float32', data=1.0)

    def flood() -> None:
        while not stop.is_set():
            bus.publish('/flood', msg)

    spin = threading.Thread(target=Executor(bus).spin, args=(stop,), kwargs={'batch': 50}, daemon=True)
    attacker = threading.Thread(target=flood, daemon=True)
    attacker.start()
    spin.start()
    t0 = time.monotonic()
    time.sleep(2.0)
    t1 = time.monotonic()
    stop.set()
    spin.join(5.0)
    attacker.join(5.0)
    during = np.array([t for t in ticks if t < t1])
    # Unbounded, spin_once never returned while the flood lasted: every tick came after it, at once. The gaps left
    # are the interpreter's: a Python thread publishing flat out holds the GIL half of the time (see the ROS test).
    assert len(during) >= 10 and during[0] - t0 < 0.5 and float(np.max(np.diff(during))) < 1.0
    assert sub.dropped > 0


def test_health_and_controller_info_report_a_missed_period(caplog: pytest.LogCaptureFixture) -> None:
    """A callback that blocks the executor 0.6 s (what generating 3 M trajectory rows in it did): health says so
    while it lasts, the miss is counted and logged with the GC time within it (here a full collection of 0.3 s
    forced into the stall), and MpcInfo says not alive / PERIOD_MISSED."""

    def block(_msg: object) -> None:
        time.sleep(0.3)
        garbage = [[i] for i in range(300_000)]  # a full collection with something to walk through
        started = time.perf_counter()
        while time.perf_counter() - started < 0.3:
            gc.collect()
        del garbage

    caplog.set_level(logging.WARNING, logger='proc_control.node')
    with LiveRig() as rig:
        info = rig.bus.subscribe(TOPICS.name('controller_info'), 'sonia_common/MpcInfo', None, queue_size=None)
        blocker = rig.bus.subscribe('/test/block', 'std_msgs/Bool', block)
        time.sleep(2.5)
        before = rig.node.health()
        rig.bus.publish('/test/block', rig.bus.new('std_msgs/Bool', data=True))
        time.sleep(0.45)
        during = rig.node.health()
        time.sleep(1.5)
        after = rig.node.health()
        blocker.close()
        infos = [e.msg for e in info.take()]
    assert before['healthy'] and before['control_period']['ok'] and before['control_period']['missed'] == 0
    assert not during['healthy'] and during['control_period']['since_last_s'] > 0.3
    period = after['control_period']
    assert not after['healthy'] and period['missed'] == 1 and period['max_s'] > 0.55 and period['last_s'] < 0.2
    assert any(m.mpc_status == int(NodeStatus.PERIOD_MISSED) and not m.is_mpc_alive for m in infos)
    assert infos[0].is_mpc_alive
    late = [r.getMessage() for r in caplog.records if 'control step late' in r.getMessage()]
    assert len(late) == 1, late
    gc_s = float(late[0].split('garbage collection ')[1].split(' s')[0])
    assert 0.25 <= gc_s <= period['max_s'] and 'oldest generation 2' in late[0]


def test_depth_flood_does_not_slow_the_control_step() -> None:
    """A publisher of valid depth messages in another thread at ~75 k msg/s (the issue's rate; PWM fell to 1.1 Hz).
    Unthrottled, an in-process publisher mostly measures the GIL: the ROS test floods over real TCPROS instead."""
    stop = threading.Event()
    sent = [0]

    def flood(rig: LiveRig) -> None:
        pub = rig.bus.advertise(TOPICS.name('depth'), 'std_msgs/Float32')
        msg = rig.bus.new('std_msgs/Float32', data=1.5)
        start = time.monotonic()
        while not stop.is_set():
            for _ in range(750):
                pub.publish(msg)
            sent[0] += 750
            ahead = start + sent[0] / 75_000 - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)

    with LiveRig() as rig:
        time.sleep(2.0)
        rig.pwm.take()
        attacker = threading.Thread(target=flood, args=(rig,), daemon=True)
        t0 = time.monotonic()
        attacker.start()
        time.sleep(4.0)
        stop.set()
        attacker.join(5.0)
        rate = sent[0] / (time.monotonic() - t0)
        times = rig.pwm_times()
        health = rig.node.health()
        dropped = sum(s.dropped for s in rig.bus._topics[TOPICS.name('depth')].subscriptions)
    worst, p99 = gaps(times)
    print(f'depth flood {rate:.0f} msg/s: PWM max gap {worst:.3f} s, p99 {p99:.3f} s, {len(times)} PWM')
    assert rate > 30_000  # a flood, not a trickle
    assert len(times) >= 30 and worst < MAX_GAP
    assert 'control_period' in health and health['control_period']['count'] > 30
    assert dropped > 0  # the policy: oldest depth samples dropped, not queued without end


def _rss_mb() -> float:
    with open('/proc/self/status') as f:
        return next(int(line.split()[1]) for line in f if line.startswith('VmRSS')) / 1024


def _addpose(types: Any, x: float, y: float = 0.0, z: float = 1.5, frame: int = 0) -> Any:
    return addpose_msg(types, Waypoint((x, y, z), (0.0, 0.0, 30.0), frame=frame))


def _attack(rig: LiveRig, send: Any, settle: float = 2.5, after: float = 2.0) -> tuple[np.ndarray, float]:
    """Let the vehicle hold, send the attack, watch; (PWM times from the attack on, RSS growth in MB)."""
    time.sleep(settle)
    rig.pwm.take()
    rss = _rss_mb()
    send()
    time.sleep(after)
    return rig.pwm_times(), _rss_mb() - rss


@pytest.mark.parametrize('x', [1e5, 1e6])
def test_a_far_addpose_is_refused_without_stalling(x: float, caplog: pytest.LogCaptureFixture) -> None:
    """x = 1e5 built 3 M rows in the control thread (4.15 s without PWM, 1.05 GB); 1e6 raised MemoryError."""
    with caplog.at_level(logging.WARNING, logger='proc_control.node'), LiveRig() as rig:
        times, grown = _attack(rig, lambda: rig.publish('add_pose', _addpose(rig.bus.types, x)))
        health = rig.node.health()
        target = rig.node.current_target()
    worst, p99 = gaps(times)
    print(f'AddPose x={x:g}: PWM max gap {worst:.3f} s, p99 {p99:.3f} s, RSS +{grown:.1f} MB')
    assert worst < MAX_GAP and len(times) >= 15 and grown < 50
    assert rig.node.refusals == 1 and health['trajectory'] == {'generating': False, 'remaining_s': 0.0}
    assert any(
        'add_pose: waypoints refused (status -1)' in r.message and 'max_duration' in r.message for r in caplog.records
    )
    assert target is not None and abs(target[0]) < 0.05  # still holding the station
    assert health['control_period']['count'] > 30 and health['control_period']['max_s'] < MAX_GAP


def test_multi_addpose_of_10000_poses_is_refused_and_200_are_generated_off_the_control_path(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """10 000 poses cost 1.78 s of the control step; max_waypoints (200) are generated in the worker thread."""
    rng = np.random.default_rng(1)  # a zig-zag 60 m long at its largest

    def multi(n: int) -> Any:
        poses = [_addpose(TYPES, 0.3 * i, 0.3 * (i % 2) + rng.uniform(-0.05, 0.05)) for i in range(n)]
        return TYPES.new('sonia_common/MultiAddPose', interpolation_method=0, pose=poses)

    big, full = multi(10_000), multi(CFG.trajectory.max_waypoints)
    with caplog.at_level(logging.WARNING, logger='proc_control.node'), LiveRig() as rig:
        times, grown = _attack(rig, lambda: (rig.publish('multi_addpose', big), rig.publish('multi_addpose', full)))
        health = rig.node.health()
    worst, p99 = gaps(times)
    print(f'MultiAddPose 10 000 + 200: PWM max gap {worst:.3f} s, p99 {p99:.3f} s, RSS +{grown:.1f} MB')
    assert worst < MAX_GAP and len(times) >= 15
    assert rig.node.refusals == 1
    assert any('10000 waypoints: at most 200' in r.message for r in caplog.records)
    assert health['trajectory']['remaining_s'] > 100  # the 200 were generated and are being followed


def test_appended_trajectories_keep_memory_bounded() -> None:
    """Each relative AddPose appends ~150 s; beyond trajectory/max_total_duration they are refused."""
    with LiveRig() as rig:

        def send() -> None:
            for _ in range(40):
                rig.publish('add_pose', _addpose(rig.bus.types, 50.0, z=0.0, frame=2))
                time.sleep(0.05)

        times, grown = _attack(rig, send, after=1.0)
        remaining = rig.node.trajectory.remaining * CFG.mpc.ts
        refusals = rig.node.refusals
    worst, p99 = gaps(times)
    print(f'40 appends: PWM max gap {worst:.3f} s, p99 {p99:.3f} s, RSS +{grown:.1f} MB, {remaining:.0f} s buffered')
    assert worst < MAX_GAP
    assert 3000 < remaining <= CFG.trajectory.max_total_duration and refusals >= 10
    assert grown < 50
