"""When a TCPROS reader is held to a share of the interpreter (proc_control.ros1.duty, issues 19 and 17): above its
topic's budget, or while the process's control loop is late; a legitimate fast stream never is.

The pure rules are checked on explicit times; then over a real rosmaster, our publisher blasting pre-serialised
frames at our subscriber: held or not is what the reader's pause counter says (speeds are bench_ros1's business).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from conftest import RosMaster, wait_for
from proc_control.messages import TopicMap, default_types
from proc_control.ros1 import ReadBudget, ReadGuard, Ros1Bridge, Ros1Node, control_topics, input_budget
from proc_control.ros1.duty import HOLD, LATE_FRACTION, MAX_DUTY, ReadMeter
from proc_control.ros1.header import frame
from proc_control.watchdog import PeriodWatchdog

TOPICS = TopicMap.default()


def test_a_connection_within_its_budget_works_freely_and_above_it_is_held_to_its_share() -> None:
    t0 = time.monotonic()
    meter = ReadMeter(ReadBudget(rate=500.0, burst=1.0), None)
    # a 1 s burst of 500 frames passes whole (a 200 Hz IMU catching up), 10 ms of work and no rest: no pause
    assert meter.pause(500, 500 * 300, t0, t0 + 0.010, 0.0) == 0.0
    # the bucket is empty: 100 more frames 0.1 s later (50 tokens back) are over it, held to 10 %: 9 x the work
    # minus the rest already taken in recv
    pause = meter.pause(100, 100 * 300, t0 + 0.100, t0 + 0.110, 0.05)
    assert pause == pytest.approx(0.010 * (1 / MAX_DUTY - 1) - 0.05)  # 0.04 s
    # 1 s later the budget is back, but not for 100 frames of 1 MB: each counts as 256 frames of 4 KiB
    assert meter.pause(100, 100 * 300, t0 + 1.2, t0 + 1.21, 1.0) == 0.0
    assert meter.pause(100, 100 << 20, t0 + 2.4, t0 + 2.41, 0.0) == pytest.approx(0.09)
    # an input with no expected rate (the commands) is always held; no budget and no guard: never
    assert ReadMeter(ReadBudget(rate=0.0), None).pause(1, 300, t0, t0 + 0.01, 0.0) == pytest.approx(0.09)
    assert ReadMeter(None, None).pause(10**6, 10**8, t0, t0 + 1.0, 0.0) == 0.0
    assert ReadMeter(None, ReadGuard()).pause(10**6, 10**8, t0, t0 + 1.0, 0.0) == 0.0  # a guard that follows no loop


def test_the_guard_holds_every_reader_while_the_loop_is_late_and_while_the_flood_goes_on(
    caplog: pytest.LogCaptureFixture,
) -> None:
    now = [0.0]
    watchdog = PeriodWatchdog(0.2, 30.0, lambda: now[0])
    guard = ReadGuard()
    guard.follow(watchdog.since_last, 0.1)
    meter = ReadMeter(None, guard)
    t = time.monotonic()
    assert not guard.pressed(t)  # before the loop's first step
    watchdog.tick()
    now[0] = 0.1 * (1 + LATE_FRACTION) - 0.001
    # on time: a flood works freely
    assert not guard.pressed(t) and meter.pause(10**5, 10**6, t, t + 0.05, 0.0) == 0.0
    now[0] = 0.1 * (1 + LATE_FRACTION) + 0.001  # the step is late: held at once, for HOLD s
    assert meter.pause(10**5, 10**6, t, t + 0.05, 0.0) == pytest.approx(0.05 * (1 / MAX_DUTY - 1))
    assert guard.late_seen == 1
    assert caplog.text.count('every ROS input held to 10 % of the time for 2 s') == 1  # why the inputs slow down
    watchdog.tick()  # the loop is back on time, but the held reader was over its share: held HOLD s from then
    assert guard.pressed(t + 0.05 + HOLD - 0.01) and not guard.pressed(t + 0.05 + HOLD + 0.01)
    assert guard.late_seen == 1


@pytest.mark.parametrize(
    ('make', 'what'),
    [
        (lambda: ReadBudget(rate=-1.0), 'rate must be finite and >= 0'),
        (lambda: ReadBudget(rate=float('nan')), 'rate must be finite'),
        (lambda: ReadBudget(rate=10.0, burst=float('inf')), 'burst must be finite'),
        (lambda: ReadBudget(rate=10.0, max_duty=0.0), r'max_duty must be in \(0, 1\]'),
        (lambda: ReadBudget(rate=10.0, frame_bytes=0), 'frame_bytes must be >= 1'),
        (lambda: ReadGuard(max_duty=1.5), r'max_duty must be in \(0, 1\]'),
        (lambda: ReadGuard(hold=-1.0), 'hold must be finite'),
        (lambda: ReadGuard().follow(lambda: 0.0, 0.0), 'period must be a positive'),
    ],
)
def test_bad_budgets_and_guards_are_refused_naming_the_value(make: Any, what: str) -> None:
    with pytest.raises(ValueError, match=what):
        make()


def test_the_control_bridge_budgets_sensors_by_their_rate_and_holds_commands() -> None:
    _publish, subscribe = control_topics(TOPICS)
    budgets = {s.key: input_budget(s) for s in subscribe}
    assert budgets['imu'] == ReadBudget(rate=TOPICS['imu'].max_rate or 0.0, burst=1.0)
    assert budgets['imu'].rate == 500.0 and budgets['vision_target'].rate == 100.0
    assert budgets['add_pose'].rate == 0.0 and budgets['multi_addpose'].rate == 0.0  # held whenever they work


def _blast(pub_node: Ros1Node, topic: str, n: int, payload: bytes) -> None:
    pub = pub_node._pubs[topic]
    assert wait_for(lambda: len(pub.connections) == 1, 10.0)
    pub.connections[0].push(frame(payload) * n)  # n complete frames in one write: no publisher cost in the way


def test_over_ros_a_fast_stream_is_not_held_a_flood_above_its_budget_is_and_any_while_the_loop_is_late(
    rosmaster: RosMaster,
) -> None:
    types = default_types()
    one = types.serialize(types.new('sensor_msgs/Imu'), 'sensor_msgs/Imu')
    n = 20_000
    now = [0.0]
    watchdog = PeriodWatchdog(0.2, 30.0, lambda: now[0])
    guard = ReadGuard()
    guard.follow(watchdog.since_last, 0.1)
    watchdog.tick()
    got: dict[str, int] = {'/free': 0, '/imu': 0, '/late': 0}
    lock = threading.Lock()

    def counter(topic: str) -> Any:
        def cb(_payload: bytes) -> None:
            with lock:
                got[topic] += 1

        return cb

    with (
        Ros1Node('duty_pub', types, env=rosmaster.env) as pub_node,
        Ros1Node('duty_sub', types, env=rosmaster.env, guard=guard) as sub_node,
    ):
        for topic in got:
            pub_node.advertise(topic, 'sensor_msgs/Imu')
        free = sub_node.subscribe('/free', 'sensor_msgs/Imu', counter('/free'), raw=True)
        imu = sub_node.subscribe(
            '/imu', 'sensor_msgs/Imu', counter('/imu'), raw=True, budget=input_budget(TOPICS['imu'])
        )
        late = sub_node.subscribe('/late', 'sensor_msgs/Imu', counter('/late'), raw=True)
        # the loop on time: no budget, a fast stream, never held
        _blast(pub_node, '/free', n, one)
        assert wait_for(lambda: got['/free'] == n, 30.0), got
        # the same stream on the IMU's budget (500 msg/s): a flood for it, held
        _blast(pub_node, '/imu', n, one)
        assert wait_for(lambda: got['/imu'] == n, 60.0), got  # held, not dropped: TCP holds the sender back
        # the control loop is late: every reader is held, the one without a budget too
        now[0] = 1.0
        _blast(pub_node, '/late', n, one)
        assert wait_for(lambda: got['/late'] == n, 60.0), got
        held = {s.topic: sum(c.throttled for c in s.connections) for s in (free, imu, late)}
    print(f'reader pauses: {held}; late steps seen by the guard: {guard.late_seen}')
    assert held['/free'] == 0
    assert held['/imu'] > 0 and held['/late'] > 0
    assert guard.late_seen >= 1


def test_the_control_bridge_follows_its_guard_and_budgets_its_inputs(rosmaster: RosMaster) -> None:
    from proc_control.messages import Bus, WallClock

    bus = Bus(default_types(), WallClock())
    _publish, subscribe = control_topics(TOPICS)
    guard = ReadGuard()
    bridge = Ros1Bridge(bus, 'duty_bridge', [], subscribe, env=rosmaster.env, guard=guard)
    try:
        bridge.start(wait_master=10.0)
        subs = {s.topic: s for s in bridge.node._subs.values()}
        assert bridge.guard is guard and all(s.guard is guard for s in subs.values())
        assert subs[TOPICS['imu'].name].budget == input_budget(TOPICS['imu'])
        assert subs[TOPICS['add_pose'].name].budget == ReadBudget(rate=0.0, burst=1.0)
    finally:
        bridge.close()
    own = Ros1Bridge(Bus(default_types(), WallClock()), 'duty_bridge2', [], subscribe[:1], env=rosmaster.env)
    assert isinstance(own.guard, ReadGuard) and own.node.guard is own.guard  # one of its own, following no loop yet
