"""The replay's per-message paths: an undecodable input is dropped and reported (the generated decoder's error
goes to the slow path), the command statistics folded in blocks equal the per-sample arithmetic, and the
recorder routes a topic that changes type to a connection of each type."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from bag_tools.reader import open_reader
from bag_tools.replay import ROWS, Comparison, Replay, ReplayOptions, Saturation
from bag_tools.writer import BagRecorder, BagWriter, ConnectionInfo
from proc_control.config import load_vehicle
from proc_control.messages import Envelope, TopicMap, default_types

TOPICS = TopicMap.default()


def _sensor_bag(path: Path, bad: set[int]) -> int:
    """2 s of IMU (100 Hz) and DVL (20 Hz); the IMU messages numbered in ``bad`` cut to 10 bytes. Returns the
    number of IMU messages."""
    types = default_types()
    with BagWriter(path) as w:
        ids = {}
        for key, typename in (('imu', 'sensor_msgs/Imu'), ('dvl', 'sonia_common/BodyVelocityDVL')):
            name = TOPICS[key].name
            info = ConnectionInfo(name, typename, types.md5sum(typename), types.definition(typename))
            ids[key] = w.add_connection(info)
        imu = types.serialize(
            types.new('sensor_msgs/Imu', orientation=types.new('geometry_msgs/Quaternion', w=1.0)), 'sensor_msgs/Imu'
        )
        dvl = types.serialize(types.new('sonia_common/BodyVelocityDVL'), 'sonia_common/BodyVelocityDVL')
        n = 200
        for i in range(n):
            t_ns = 10_000_000_000 + i * 10_000_000
            w.write(ids['imu'], t_ns, imu[:10] if i in bad else imu)
            if i % 5 == 0:
                w.write(ids['dvl'], t_ns, dvl)
    return n


def test_an_undecodable_input_is_dropped_counted_and_reported(tmp_path: Path) -> None:
    cfg, types = load_vehicle('auv8'), default_types()
    topics = TOPICS.remapped(cfg.topics)
    summaries = {}
    for name, bad in (('good', set()), ('bad', {30, 31, 150})):
        bag = tmp_path / f'{name}.bag'
        n = _sensor_bag(bag, bad)
        res = Replay(bag, tmp_path / f'{name}.out.bag', cfg, types, topics, ReplayOptions()).run()
        summaries[name] = res.summary
        assert res.summary['inputs_fed'] == {'imu': n - len(bad), 'dvl': 40}
    warnings = [w for w in summaries['bad']['warnings'] if 'dropped' in w]
    assert len(warnings) == 1 and TOPICS['imu'].name in warnings[0] and 't=10.300' in warnings[0]
    assert 'cannot deserialise 10 bytes as sensor_msgs/Imu' in warnings[0]
    assert not [w for w in summaries['good']['warnings'] if 'dropped' in w]


def _per_sample_comparison(pairs: list[tuple[np.ndarray, np.ndarray | None]]) -> tuple[int, int, list, list]:
    """What Comparison computed with one numpy update per sample."""
    n = missing = 0
    sum_sq = max_abs = None
    for recorded, new in pairs:
        if new is None or new.shape != recorded.shape:
            missing += 1
            continue
        d = new.astype(float) - recorded.astype(float)
        if sum_sq is None:
            sum_sq, max_abs = np.zeros_like(d), np.zeros_like(d)
        sum_sq += d * d
        max_abs = np.maximum(max_abs, np.abs(d))
        n += 1
    return n, missing, list(sum_sq), list(max_abs)


def test_comparison_and_saturation_in_blocks_equal_the_per_sample_arithmetic() -> None:
    rng = np.random.default_rng(3)
    n = 2 * ROWS + 77  # two whole blocks and a partial one
    pairs: list[tuple[np.ndarray, np.ndarray | None]] = []
    for i in range(n):
        recorded = rng.normal(0.0, 20.0, 8) * (1e3 if i % 7 == 0 else 1.0)
        new = None if i % 50 == 0 else recorded[:6] if i % 61 == 0 else rng.normal(0.0, 20.0, 8)
        pairs.append((recorded, new))
    cmp = Comparison('N')
    for recorded, new in pairs:
        cmp.add(recorded, new)
    got = cmp.to_dict()
    samples, missing, sum_sq, max_abs = _per_sample_comparison(pairs)
    assert (got['samples'], got['missing']) == (samples, missing)
    assert got['rms'] == [float(v) for v in np.sqrt(np.array(sum_sq) / samples)]  # to the last bit
    assert got['max'] == [float(v) for v in max_abs]

    thrust = [np.clip(rng.normal(0.0, 30.0, 8), -25.0, 30.0) for _ in range(n)]
    sat = Saturation(-25.0, 30.0, 0.1, tol=1e-3)
    for v in thrust:
        sat.add(v)
    hits = [(v <= -25.0 + 1e-3) | (v >= 30.0 - 1e-3) for v in thrust]
    out = sat.to_json('N')
    assert out['samples'] == n
    assert out['at_limit_s'] == [float(k * 0.1) for k in np.sum(hits, axis=0)]
    assert out['any_at_limit_s'] == float(sum(bool(h.any()) for h in hits) * 0.1)


def test_recorder_gives_a_topic_a_connection_per_type_and_skips_what_it_does_not_record(tmp_path: Path) -> None:
    types = default_types()
    path = tmp_path / 'r.bag'
    with BagRecorder(path, types, topics=['/a']) as rec:
        for i in range(6):
            if i % 2:
                msg, typename = types.new('std_msgs/Float32', data=float(i)), 'std_msgs/Float32'
            else:
                msg, typename = types.new('std_msgs/UInt8', data=i), 'std_msgs/UInt8'
            rec.record(Envelope('/a', typename, msg, 1.0 + i, i))
            rec.record(Envelope('/b', typename, msg, 1.0 + i, i))
    with open_reader(path) as r:
        got = [(t, r.connections[c].topic, r.connections[c].typename, d) for t, c, d in r.messages()]
        assert sorted({(c.topic, c.typename) for c in r.connections.values()}) == [
            ('/a', 'std_msgs/Float32'),
            ('/a', 'std_msgs/UInt8'),
        ]
    assert [t for t, *_ in got] == [(1 + i) * 1_000_000_000 for i in range(6)]
    assert all(topic == '/a' for _, topic, _, _ in got)
    assert [d for *_, d in got] == [struct.pack('<f', float(i)) if i % 2 else bytes([i]) for i in range(6)]
