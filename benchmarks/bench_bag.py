"""Bag tools performance: replay speed (× real time) of a 10-minute synthetic pool bag, and info / convert
throughput (messages/s) beside plain rosbags iteration of the same file, all in the same run.

    .venv/bin/python benchmarks/bench_bag.py [--minutes 10] [--repeat 3] [--json]

The pool bag: IMU 100 Hz, DVL 20 Hz, depth 20 Hz (a vehicle drifting and yawing slowly at 1.5 m), kill switch
released, mode 11 and one AddPose at the start, so the node runs its MPC at 10 Hz for the whole replay.
Throughput figures are medians over --repeat runs, with the slowest run as the tail (p99 of so few runs is the
max). For replay the per-step MPC solve times (the node's own mpc_solve_time topic) give median and p99.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bag_tools.convert import convert
from bag_tools.inspect import inspect
from bag_tools.reader import open_reader
from bag_tools.replay import Replay, ReplayOptions
from bag_tools.writer import BagRecorder
from proc_control.config import load_vehicle
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types, header, quat_to_ros
from proc_control.model.quaternion import quat_from_euler

T0 = 1_700_000_000.0


def yaw_rate(s: float) -> float:
    return 0.3 * 2 * math.pi / 60 * math.cos(2 * math.pi * s / 60)


def make_pool_bag(path: Path, minutes: float) -> int:
    types = default_types()
    topics = TopicMap.default()
    clock = SimClock(T0)
    bus = Bus(types, clock)
    pub = {k: bus.advertise(topics[k].name, topics[k].typename, topics[k].latched) for k in
           ('imu', 'dvl', 'depth', 'kill_switch', 'set_mode', 'add_pose')}  # fmt: skip
    rec = BagRecorder(path, types, latched=[topics['kill_switch'].name])
    bus.add_tap(rec.record)
    ex = Executor(bus)
    n = round(minutes * 60 * 100)
    for i in range(n + 1):
        t = T0 + i * 0.01
        ex.run_until(t)
        s = i * 0.01
        yaw = 0.3 * math.sin(2 * math.pi * s / 60.0)
        q = quat_from_euler(0.01 * math.sin(s), 0.01 * math.cos(s), yaw)
        pub['imu'].publish(
            types.new(
                'sensor_msgs/Imu',
                header=header(types, t, 'imu'),
                orientation=quat_to_ros(types, q),
                angular_velocity=types.new('geometry_msgs/Vector3', z=yaw_rate(s)),
            )
        )  # fmt: skip
        if i % 5 == 0:
            pub['dvl'].publish(
                types.new(
                    'sonia_common/BodyVelocityDVL', header=header(types, t, 'dvl'), xVelBtm=0.05 * math.sin(s / 7)
                )
            )
            pub['depth'].publish(types.new('std_msgs/Float32', data=1.5 + 0.05 * math.sin(s / 11)))
        if i == 10:
            pub['kill_switch'].publish(types.new('std_msgs/Bool', data=True))
        if i == 50:
            pub['set_mode'].publish(types.new('std_msgs/UInt8', data=11))
        if i == 100:
            pub['add_pose'].publish(
                types.new('sonia_common/AddPose', position=types.new('geometry_msgs/Point', z=1.5), frame=0)
            )
    count = rec.count
    rec.close()
    return count


def node_floor(bag: Path, cfg, topics: TopicMap) -> tuple[float, float]:
    """The same node on the same inputs, decoded beforehand and published with the plain loop (run_until(t);
    publish), no reader and no recorder: what the node and the bus cost by themselves; (wall s, CPU s)."""
    from proc_control.node import ControlNode, NodeOptions

    types = default_types()
    inputs = []
    with open_reader(bag) as r:
        for t, c, d in r.messages():
            conn = r.connections[c]
            inputs.append((t * 1e-9, conn.topic, types.deserialize(d, conn.typename)))
    clock = SimClock(inputs[0][0])
    bus = Bus(types, clock)
    pubs = {}
    for _, topic, _msg in inputs:
        if topic not in pubs:
            spec = topics.by_name(topic)
            pubs[topic] = bus.advertise(topic, spec.typename, spec.latched)
    node = ControlNode(cfg, bus, topics, NodeOptions())
    ex = Executor(bus)
    start, cpu = time.perf_counter(), time.process_time()
    for t, topic, msg in inputs:
        ex.run_until(t)
        pubs[topic].publish(msg)
    ex.run_until(inputs[-1][0])
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    node.close()
    return wall, cpu


def _status_kb(field: str) -> int:
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith(field + ':'):
            return int(line.split()[1])
    raise RuntimeError(f'{field} not in /proc/self/status (Linux only)')


def child_replay_rss(bag: Path) -> tuple[int, int]:
    """In this process: replay ``bag``; (peak RSS above the RSS before the replay, peak RSS) in kB.

    Linux: the peak (VmHWM) is reset through /proc/self/clear_refs once the node is imported (ru_maxrss would
    carry the parent's peak across exec)."""
    import proc_control.node  # noqa: F401  # imported before the baseline: count the replay, not scipy

    cfg = load_vehicle('auv8')
    Path('/proc/self/clear_refs').write_text('5')
    base = _status_kb('VmRSS')
    with tempfile.TemporaryDirectory(prefix='bench_bag_mem_') as tmp:
        Replay(bag, Path(tmp) / 'o.bag', cfg, default_types(), TopicMap.default(), ReplayOptions()).run()
    peak = _status_kb('VmHWM')
    return peak - base, peak


def replay_memory(root: Path, bags: dict[str, Path]) -> dict[str, dict[str, int]]:
    """Each replay in a fresh child process, so the peaks do not mix."""
    import subprocess

    out = {}
    for name, bag in bags.items():
        proc = subprocess.run([sys.executable, __file__, '--child-replay', str(bag)], capture_output=True, text=True,
                              check=True)  # fmt: skip
        growth, peak = (int(v) for v in proc.stdout.split())
        out[name] = {'peak_rss_kb': peak, 'growth_during_replay_kb': growth}
    return out


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--json', action='store_true')
    ap.add_argument('--memory', action='store_true', help='also replay 2- and 10-minute bags in child processes')
    ap.add_argument('--child-replay', type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_replay:
        print(*child_replay_rss(args.child_replay))
        return 0
    types = default_types()
    with tempfile.TemporaryDirectory(prefix='bench_bag_') as tmp:
        root = Path(tmp)
        bag = root / 'pool.bag'
        t = time.perf_counter()
        n = make_pool_bag(bag, args.minutes)
        gen_s = time.perf_counter() - t
        duration = args.minutes * 60

        def rosbags_iter() -> None:
            from rosbags.rosbag1 import Reader

            with Reader(bag) as r:
                for _ in r.messages():
                    pass

        def ours_iter() -> None:
            with open_reader(bag) as r:
                for _ in r.messages():
                    pass

        def rosbags_deser() -> None:
            from rosbags.rosbag1 import Reader

            with Reader(bag) as r:
                for c, _, d in r.messages():
                    types.store.deserialize_ros1(d, c.msgtype)

        def info() -> None:
            inspect(bag, types, TopicMap.default())

        outs = iter(range(10**6))

        def conv_mcap() -> None:
            convert(bag, root / f'c{next(outs)}.mcap', types, compression='zstd')

        def conv_lz4() -> None:
            convert(bag, root / f'c{next(outs)}.bag', types, compression='lz4')

        rows = {}
        for name, fn in (
            ('rosbags iteration (raw)', rosbags_iter),
            ('bag_tools reader (raw)', ours_iter),
            ('rosbags iteration + deserialize', rosbags_deser),
            ('info (decode + validity)', info),
            ('convert .bag -> .mcap zstd', conv_mcap),
            ('convert .bag -> .bag lz4', conv_lz4),
        ):
            times = timed(fn, args.repeat)
            med = statistics.median(times)
            rows[name] = {'median_s': med, 'max_s': max(times), 'msgs_per_s_median': n / med,
                          'msgs_per_s_worst': n / max(times)}  # fmt: skip
        base = rows['rosbags iteration (raw)']['msgs_per_s_median']
        base_deser = rows['rosbags iteration + deserialize']['msgs_per_s_median']
        for r in rows.values():
            r['vs_rosbags_raw'] = r['msgs_per_s_median'] / base
            r['vs_rosbags_deserialize'] = r['msgs_per_s_median'] / base_deser

        cfg = load_vehicle('auv8')
        topics = TopicMap.default().remapped(cfg.topics)
        out = root / 'replay.bag'
        t, c = time.perf_counter(), time.process_time()
        res = Replay(bag, out, cfg, types, topics, ReplayOptions()).run()
        replay_s, replay_cpu_s = time.perf_counter() - t, time.process_time() - c
        floor_s, floor_cpu_s = node_floor(bag, cfg, topics)
        solve = []
        with open_reader(out) as r:
            ids = {c for c, i in r.connections.items() if i.topic == topics['mpc_solve_time'].name}
            for _, c, d in r.messages():
                if c in ids:
                    solve.append(types.deserialize(d, 'std_msgs/Float32').data)
        solve_ms = np.array(solve)
        replay = {
            'bag_seconds': duration,
            'wall_s': replay_s,
            'realtime_factor': duration / replay_s,
            'cpu_s': replay_cpu_s,
            'realtime_factor_cpu': duration / replay_cpu_s,  # what a shared machine's load does not change
            'target_realtime_factor': 50.0,
            'mpc_steps': int(solve_ms.size),
            'mpc_solve_ms_median': float(np.median(solve_ms)) if solve_ms.size else None,
            'mpc_solve_ms_p99': float(np.percentile(solve_ms, 99)) if solve_ms.size else None,
            'mpc_share_of_wall': float(solve_ms.sum() / 1e3 / replay_s) if solve_ms.size else None,
            'node_mode_at_end': res.summary['node']['mode'],
            'node_floor_wall_s': floor_s,
            'node_floor_realtime_factor': duration / floor_s,
            'node_floor_cpu_s': floor_cpu_s,
            'node_floor_realtime_factor_cpu': duration / floor_cpu_s,
            'replay_overhead': replay_s / floor_s,
        }
        if args.memory:
            short = root / 'short.bag'
            make_pool_bag(short, 2.0)
            replay['memory'] = replay_memory(root, {'2 min': short, f'{args.minutes:g} min': bag})
        report = {'messages': n, 'bag_bytes': bag.stat().st_size, 'generate_s': gen_s, 'throughput': rows,
                  'replay': replay}  # fmt: skip
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        print()
        return 0
    print(
        f'pool bag: {args.minutes:g} min, {n} messages, {report["bag_bytes"] / 1e6:.1f} MB (generated in {gen_s:.1f} s)'
    )
    print(f'{"":34} {"median msgs/s":>14} {"worst msgs/s":>13} {"vs rosbags raw":>15} {"vs rosbags+deser":>17}')
    for name, r in rows.items():
        print(f'{name:34} {r["msgs_per_s_median"]:14.0f} {r["msgs_per_s_worst"]:13.0f} {r["vs_rosbags_raw"]:15.2f}'
              f' {r["vs_rosbags_deserialize"]:17.2f}')  # fmt: skip
    rp = replay
    print(f'replay: {rp["bag_seconds"]:.0f} s of bag in {rp["wall_s"]:.1f} s = {rp["realtime_factor"]:.1f}x real time'
          f' (target {rp["target_realtime_factor"]:.0f}x); {rp["mpc_steps"]} MPC steps, solve median'
          f' {rp["mpc_solve_ms_median"]:.2f} ms, p99 {rp["mpc_solve_ms_p99"]:.2f} ms,'
          f' {100 * rp["mpc_share_of_wall"]:.0f}% of the wall time in the solver')  # fmt: skip
    print(f'replay CPU time of this process: {rp["cpu_s"]:.1f} s = {rp["realtime_factor_cpu"]:.1f}x real time')
    floor, factor = rp['node_floor_wall_s'], rp['node_floor_realtime_factor']
    print(f'node + bus alone on the same inputs (pre-decoded, nothing recorded): {floor:.1f} s = {factor:.1f}x'
          f' real time ({rp["node_floor_realtime_factor_cpu"]:.1f}x from CPU time); replay / node alone ='
          f' {rp["replay_overhead"]:.2f}')  # fmt: skip
    for name, mem in rp.get('memory', {}).items():
        print(f'memory, replay of a {name} bag: peak RSS {mem["peak_rss_kb"] / 1024:.0f} MB, grew'
              f' {mem["growth_during_replay_kb"] / 1024:.1f} MB during the replay')  # fmt: skip
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
