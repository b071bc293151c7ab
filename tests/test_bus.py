"""The in-process bus and the clocks: order, latching, drop policy, types, determinism on a simulated clock."""

from __future__ import annotations

import threading

import pytest

from proc_control.messages import Bus, BusError, ClockError, Executor, SimClock, TopicMap, WallClock, default_types
from proc_control.messages.errors import MessageError
from proc_control.messages.topics import parse_remap_args

TYPES = default_types()


def _bus(start: float = 0.0) -> Bus:
    return Bus(TYPES, SimClock(start))


def _u8(v: int):
    return TYPES.new('std_msgs/UInt8', data=v)


def test_messages_reach_subscribers_in_order() -> None:
    bus = _bus()
    got_a, got_b = [], []
    bus.subscribe('/a', 'std_msgs/UInt8', lambda m: got_a.append(m.data))
    bus.subscribe('/a', 'std_msgs/UInt8', lambda m: got_b.append(m.data))
    pub = bus.advertise('/a', 'std_msgs/UInt8')
    for i in range(50):
        pub.publish(_u8(i))
    assert got_a == [] and bus.pending() == 100  # delivery happens in spin_once, not in publish
    assert bus.spin_once() == 100
    assert got_a == list(range(50)) and got_b == list(range(50))


def test_global_publish_order_across_topics() -> None:
    bus = _bus()
    seen = []
    bus.subscribe('/a', 'std_msgs/UInt8', lambda m: seen.append(('a', m.data)))
    bus.subscribe('/b', 'std_msgs/UInt8', lambda m: seen.append(('b', m.data)))
    for i in range(5):
        bus.publish('/b' if i % 2 else '/a', _u8(i))
    bus.spin_once()
    assert seen == [('a', 0), ('b', 1), ('a', 2), ('b', 3), ('a', 4)]


def test_late_subscriber_of_latched_topic_gets_the_last_message() -> None:
    bus = _bus()
    pub = bus.advertise('/kill', 'std_msgs/Bool', latched=True)
    pub.publish(TYPES.new('std_msgs/Bool', data=False))
    pub.publish(TYPES.new('std_msgs/Bool', data=True))
    got = []
    bus.subscribe('/kill', 'std_msgs/Bool', lambda m: got.append(m.data))
    bus.spin_once()
    assert got == [True]
    # not latched: a late subscriber gets nothing
    bus.publish('/plain', _u8(1))
    late = bus.subscribe('/plain', 'std_msgs/UInt8')
    assert late.take() == []


def test_full_queue_drops_the_oldest_and_never_blocks_the_publisher() -> None:
    bus = _bus()
    got = []
    sub = bus.subscribe('/a', 'std_msgs/UInt8', lambda m: got.append(m.data), queue_size=3)
    for i in range(10):
        bus.publish('/a', _u8(i))
    assert sub.dropped == 7 and sub.received == 10
    bus.spin_once()
    assert got == [7, 8, 9]


def test_unbounded_queue_for_recorders() -> None:
    bus = _bus()
    sub = bus.subscribe('/a', 'std_msgs/UInt8', queue_size=None)
    for i in range(5000):
        bus.publish('/a', _u8(i % 256))
    assert len(sub.take()) == 5000 and sub.dropped == 0


def test_type_mismatch_is_refused() -> None:
    bus = _bus()
    bus.advertise('/a', 'std_msgs/UInt8')
    with pytest.raises(BusError, match='/a carries std_msgs/UInt8, not std_msgs/Bool'):
        bus.subscribe('/a', 'std_msgs/Bool')
    with pytest.raises(BusError, match='published on /a'):
        bus.publish('/a', TYPES.new('std_msgs/Bool'), 'std_msgs/UInt8')
    with pytest.raises(MessageError):
        bus.advertise('/x', 'nope_msgs/Nope')


def test_taps_see_every_message_with_clock_time() -> None:
    bus = _bus(start=5.0)
    seen = []
    bus.add_tap(lambda env: seen.append((env.topic, env.t, env.seq)))
    bus.publish('/a', _u8(1))
    bus.clock.set(6.5)
    bus.publish('/b', _u8(2))
    assert [(t, tt) for t, tt, _ in seen] == [('/a', 5.0), ('/b', 6.5)]
    assert seen[0][2] < seen[1][2]


def test_sim_clock_timers_fire_in_time_order_and_never_go_back() -> None:
    clock = SimClock(0.0)
    bus = Bus(TYPES, clock)
    fired = []
    clock.add_timer(0.1, lambda t: fired.append(('fast', round(t, 6))))
    clock.add_timer(0.25, lambda t: fired.append(('slow', round(t, 6))))
    Executor(bus).run_until(0.5)
    assert fired == [
        ('fast', 0.1),
        ('fast', 0.2),
        ('slow', 0.25),
        ('fast', 0.3),
        ('fast', 0.4),
        ('fast', 0.5),
        ('slow', 0.5),
    ]
    assert clock.now() == 0.5
    with pytest.raises(ClockError, match='backwards'):
        clock.set(0.4)
    with pytest.raises(ClockError, match='positive'):
        clock.add_timer(0.0, lambda t: None)


def _pipeline_run() -> list[bytes]:
    """A sensor timer, a processing subscriber that publishes, a recorder: the shape of every run."""
    clock = SimClock(100.0)
    bus = Bus(TYPES, clock)
    out: list[bytes] = []
    bus.add_tap(lambda env: out.append(env.topic.encode() + repr(env.t).encode() + TYPES.serialize(env.msg)))
    state = {'acc': 0.0}

    def on_depth(msg) -> None:
        state['acc'] = 0.9 * state['acc'] + 0.1 * msg.data

    bus.subscribe('/depth', 'std_msgs/Float32', on_depth)
    clock.add_timer(0.05, lambda t: bus.publish('/depth', TYPES.new('std_msgs/Float32', data=(t * 7.3) % 1.0)))
    clock.add_timer(0.1, lambda t: bus.publish('/filtered', TYPES.new('std_msgs/Float64', data=state['acc'])))
    Executor(bus).run_until(110.0)
    return out


def test_two_runs_on_a_simulated_clock_are_identical() -> None:
    a, b = _pipeline_run(), _pipeline_run()
    assert len(a) == 300 and a == b


def test_wall_clock_executor_delivers_and_fires() -> None:
    bus = Bus(TYPES, WallClock())
    got, ticks = [], []
    bus.subscribe('/a', 'std_msgs/UInt8', lambda m: got.append(m.data))
    bus.clock.add_timer(0.01, ticks.append)
    stop = threading.Event()
    th = threading.Thread(target=Executor(bus).spin, args=(stop,))
    th.start()
    try:
        for i in range(20):
            bus.publish('/a', _u8(i))  # from another thread than the executor's
        deadline = bus.clock.now() + 5
        while (len(got) < 20 or len(ticks) < 5) and bus.clock.now() < deadline:
            threading.Event().wait(0.01)
    finally:
        stop.set()
        th.join(5)
    assert got == list(range(20)) and len(ticks) >= 5


def test_topic_map_defaults_and_remaps() -> None:
    tm = TopicMap.default()
    assert tm.name('imu') == '/provider_imu/imu_info'
    assert tm['thruster_pwm'].typename == 'std_msgs/UInt16MultiArray' and tm['thruster_pwm'].direction == 'out'
    assert tm['kill_switch'].latched
    re = tm.remapped({'imu': '/vn100/imu', '/provider_depth/depth': '/depth'})
    assert (
        re.name('imu') == '/vn100/imu' and re.name('depth') == '/depth' and tm.name('imu') == '/provider_imu/imu_info'
    )
    assert len({s.name for s in tm}) == len(list(tm)), 'two keys share a topic name'
    with pytest.raises(MessageError, match='no such topic'):
        tm.remapped({'/nope': '/x'})
    with pytest.raises(MessageError, match='absolute'):
        tm.remapped({'imu': 'relative'})
    assert parse_remap_args(['/a:=/b']) == {'/a': '/b'}
    with pytest.raises(MessageError, match='FROM:=TO'):
        parse_remap_args(['/a=/b'])


def test_delivery_order_survives_drops_and_a_bus_nobody_spins() -> None:
    bus = _bus()
    got = []
    bus.subscribe('/a', 'std_msgs/UInt8', lambda m: got.append(('a', m.data)), queue_size=2)
    bus.subscribe('/b', 'std_msgs/UInt8', lambda m: got.append(('b', m.data)), queue_size=1000)
    for i in range(250_000):  # far past the compaction threshold, never spun
        bus.publish('/a' if i % 2 else '/b', _u8(i % 256))
    assert len(bus._ready) <= 100_000
    bus.spin_once()
    # /b kept its last 1000 messages, /a its last 2, all in publish order
    assert len(got) == 1002
    assert [v for k, v in got if k == 'a'] == [249_997 % 256, 249_999 % 256]
    assert got[-1] == ('a', 249_999 % 256)
