"""Driver performance: decode throughput per format, and serial-to-bus latency through a real pseudo-terminal.

    .venv/bin/python benchmarks/bench_drivers.py [--frames 20000] [--repeat 7] [--latency 1000] [--json]

Throughput: a stream of ``--frames`` frames, fed in 4 KiB chunks as serial reads deliver them; frames/s from CPU
time (the machine is shared), median over ``--repeat`` runs and the slowest run as the tail. The per-frame cost
(one frame per ``feed``, wall clock) gives median and p99 in µs. Baseline in the same run, each of its runs right
after one of ours: the least work a decoder must do (struct unpack of the values, or split + number conversion,
plus the checksum; no framing, no resynchronisation, no frame object): "ratio" = baseline time / ours (1.0 = as
fast as the minimum). Targets (issue #7): >= 100 k frames/s for VN-100 binary and PD4, >= 50 k/s for ASCII;
(issue #17) ratio >= 0.5 streaming.

Adversarial (``--adversarial``): every worst-case pattern of drivers/adversarial.py decoded at 10 KB and 1 MB
(median of ``--repeat`` runs, CPU time): µs per byte at each size and their ratio (1.0 = linear; the quadratic
PathFinder decoder of issue 19 spent 5.25 s on one 64 KB datagram of ':', a ratio of ~100 here).

Batch (``--batch``): ``drivers decode DEVICE FILE``'s path over a whole capture (drivers/batch.py) on a clean capture
of ``--frames`` frames per format, in the same run as the stream decoder (fed in the CLI's 64 KiB reads) and the
minimal-decode baseline (per frame, as above): frames/s (CPU time) medians over ``--repeat`` runs and their ratios.
"batch" = frames found, checked and counted (what ``--no-frames --stats`` costs); "batch+values" adds the structured
array of every value; "cli" = the whole CLI run in-process (JSON lines written to /dev/null), batch and ``--streaming``.
Target (issue #17): batch >= 1 M frames/s for VN-100 binary and PD4.

Latency: a writer thread writes one VN-100 frame at a time into the master side of a pty (every 2 ms); the
SerialReader on the slave decodes it, builds the sensor_msgs/Imu and publishes on the bus; a bus tap takes the
time. Baseline: the raw pty hop (write -> a thread blocked in read wakes up). Target: p99 <= 2 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import struct
import sys
import threading
import time
import tty
from collections.abc import Callable

import numpy as np

from drivers import adversarial, batch, cmd_decode, depth, pathfinder, rs485, vn100
from drivers.adapters import SensorDriver
from drivers.bus_messages import imu_message
from drivers.framing import crc16_xmodem, decode_all, sum16, xor8
from drivers.links import SerialReader
from proc_control.messages import Bus, TopicMap, WallClock, default_types

TARGETS = {'vn100-binary': 100_000, 'pd4': 100_000, 'vn100-ascii': 50_000, 'isdpt': 50_000, 'pd6': 50_000}


def frames(n: int) -> dict[str, tuple[list[bytes], Callable[[], object], Callable[[bytes], object]]]:
    rng = np.random.default_rng(1)
    ids = rs485.Rs485Ids.from_types()
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    vnb = [
        vn100.encode_binary(
            {'common.time_startup': i, 'common.quaternion': tuple(q[i]), 'common.angular_rate': (0.01, -0.02, 0.03),
             'common.accel': (0.1, 0.2, -9.8)}
        ) for i in range(n)
    ]  # fmt: skip
    vna = [vn100.encode_vnqmr(tuple(q[i]), (1, 0, 0), (0.1, 0.2, -9.81), (0.01, -0.02, 0.03)) for i in range(n)]
    pd4 = [pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * (i % 500), -0.2, 0.01), (2, 2, 2, 2)))
           for i in range(n)]  # fmt: skip
    ext = pathfinder.Pd5Extra(35, 12, 100, -200, 9000, (1, 2, 3, 4), (5, 6, 7, 8))
    pd5 = [
        pathfinder.encode_pd45(pathfinder.pd4_from_velocity((0.001 * (i % 500), 0.1, 0.0), pd5=ext)) for i in range(n)
    ]
    pd0 = [pathfinder.encode_pd0(bottom=pathfinder.bottom_from_velocity((0.001 * (i % 500), 0.1, 0.0), (2,) * 4))
           for i in range(n)]  # fmt: skip
    pd6 = [pathfinder.encode_pd6_line('BI', [i % 500, -6, -20, -4, 'A']) for i in range(n)]
    isd = [depth.encode_isdpt(0.001 * (i % 5000)) for i in range(n)]
    r485 = [rs485.encode_pwm([1100 + (i + k) % 800 for k in range(8)], ids) for i in range(n)]

    pd4s = struct.Struct('<BBHB4h4HB4h2HB4BHHh')
    pd5s = struct.Struct('<BBHB4h4HB4h2HB4BHHhBHhhH4i4i')
    bottom = struct.Struct('<HHHBBBBH4s4H4h4B4B4BHHH4h4B4B4BH4BB4B')
    vnbs = struct.Struct('<Q4f3f3f')

    def base_vnb(f: bytes) -> object:
        assert crc16_xmodem(f[1:]) == 0
        return vnbs.unpack_from(f, 4)

    def base_ascii(f: bytes) -> object:
        star = f.rindex(b'*')
        assert xor8(f[1:star]) == int(f[star + 1 : star + 3], 16)
        return [float(x) for x in f[1:star].split(b',')[1:]]

    def base_pd4(f: bytes) -> object:
        assert sum16(f[:-2]) == f[-2] | f[-1] << 8
        return pd4s.unpack_from(f)

    def base_pd5(f: bytes) -> object:
        assert sum16(f[:-2]) == f[-2] | f[-1] << 8
        return pd5s.unpack_from(f)

    def base_pd0(f: bytes) -> object:
        assert sum16(f[:-2]) == f[-2] | f[-1] << 8
        offsets = struct.unpack_from(f'<{f[5]}H', f, 6)
        return [bottom.unpack_from(f, off) for off in offsets]  # these ensembles hold the bottom track only

    def base_pd6(f: bytes) -> object:
        fields = [x.strip() for x in f[4:-2].split(b',')]
        return [int(x) for x in fields[:4]], fields[4] in (b'A', b'V')

    def base_isd(f: bytes) -> object:
        star = f.rindex(b'*')
        assert xor8(f[1:star]) == int(f[star + 1 : star + 3], 16)
        p = f[1:star].split(b',')
        return float(p[1]), float(p[3]), float(p[5])

    def base_rs(f: bytes) -> object:
        return rs485.checksum(f[1], f[2], f[4:-3]) == (f[-3] << 8 | f[-2]), struct.unpack('>8H', f[4:20])

    return {
        'vn100-binary': (vnb, vn100.Vn100Decoder, base_vnb),
        'vn100-ascii': (vna, vn100.Vn100Decoder, base_ascii),
        'pd4': (pd4, pathfinder.PathfinderDecoder, base_pd4),
        'pd5': (pd5, pathfinder.PathfinderDecoder, base_pd5),
        'pd0': (pd0, pathfinder.PathfinderDecoder, base_pd0),
        'pd6': (pd6, pathfinder.PathfinderDecoder, base_pd6),
        'isdpt': (isd, depth.DepthDecoder, base_isd),
        'rs485': (r485, rs485.Rs485Decoder, base_rs),
    }


def pct(values: list[float], p: float) -> float:
    return float(np.percentile(values, p))


def bench_decode(n: int, repeat: int) -> dict[str, dict]:
    results = {}
    for name, (fs, make, baseline) in frames(n).items():
        stream = b''.join(fs)
        rates = []
        base_rates = []
        for _ in range(repeat):
            dec = make()
            t0 = time.process_time()
            count = 0
            for i in range(0, len(stream), 4096):
                count += len(dec.feed(stream[i : i + 4096]))
            count += len(dec.flush())
            dt = time.process_time() - t0
            assert count == n and dec.stats.frames == n, (name, count, dec.stats)
            rates.append(n / dt)
            t0 = time.process_time()
            for f in fs:
                baseline(f)
            base_rates.append(n / (time.process_time() - t0))
        per_frame = []
        dec = make()
        for f in fs[: min(n, 5000)]:
            t0 = time.perf_counter_ns()
            dec.feed(f)
            per_frame.append((time.perf_counter_ns() - t0) / 1000)
        med = statistics.median(rates)
        results[name] = {
            'frames_per_s_median': med,
            'frames_per_s_slowest': min(rates),
            'frame_us_median': statistics.median(per_frame),
            'frame_us_p99': pct(per_frame, 99),
            'baseline_frames_per_s_median': statistics.median(base_rates),
            'ratio_to_baseline': med / statistics.median(base_rates),
            'target_frames_per_s': TARGETS.get(name),
            'meets_target': None if name not in TARGETS else med >= TARGETS[name],
            'bytes_per_frame': len(fs[0]),
        }
    return results


def bench_latency(count: int, period: float, kind: str) -> dict:
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    types = default_types()
    bus = Bus(types, WallClock())
    spec = TopicMap.default()['imu']
    driver = SensorDriver(bus, spec.name, spec.typename, imu_message)
    arrivals: list[float] = []
    bus.add_tap(lambda env: arrivals.append(time.perf_counter()))
    if kind == 'binary':
        fields = {'common.quaternion': (0, 0, 0, 1), 'common.angular_rate': (0, 0, 0.1), 'common.accel': (0, 0, -9.8)}
        data = [vn100.encode_binary({**fields, 'common.time_startup': i}) for i in range(count)]
    else:
        data = [vn100.encode_ascii('VNQMR', [0, 0, 0, 1, 0.1, 0.2, 0.3, 0, 0, -9.81, 0, 0, 0.1], count=i)
                for i in range(count)]  # fmt: skip
    sent: list[float] = []
    reader = SerialReader(path, vn100.Vn100Decoder(), driver.handle, baud=115200)
    reader.start()
    try:
        if not reader.connected.wait(5):
            raise SystemExit('the pty did not open')
        time.sleep(0.05)
        for frame in data:
            sent.append(time.perf_counter())
            os.write(master, frame)
            time.sleep(period)
        deadline = time.monotonic() + 5
        while len(arrivals) < count and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        reader.close()
        os.close(master)
        os.close(slave)
    lat = [(a - s) * 1000 for s, a in zip(sent, arrivals, strict=False)]
    return {
        'frames': count,
        'received': len(arrivals),
        'latency_ms_median': statistics.median(lat),
        'latency_ms_p99': pct(lat, 99),
        'latency_ms_max': max(lat),
        'meets_target_p99_2ms': pct(lat, 99) <= 2.0,
    }


def bench_raw_pty(count: int, period: float) -> dict:
    master, slave = os.openpty()
    tty.setraw(slave)
    arrivals: list[float] = []
    stop = threading.Event()

    def reader() -> None:
        while not stop.is_set() and len(arrivals) < count:
            try:
                chunk = os.read(slave, 4096)
            except OSError:  # the pty was closed under us at the end of the run
                return
            if chunk:
                arrivals.append(time.perf_counter())

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    sent = []
    frame = b'$VNQMR,' + b'0' * 100 + b'*00\r\n'
    for _ in range(count):
        sent.append(time.perf_counter())
        os.write(master, frame)
        time.sleep(period)
    t.join(2)
    stop.set()
    os.close(master)
    os.close(slave)
    lat = [(a - s) * 1000 for s, a in zip(sent, arrivals, strict=False)]
    return {'latency_ms_median': statistics.median(lat), 'latency_ms_p99': pct(lat, 99)}


def bench_adversarial(repeat: int, sizes: tuple[int, int] = (10_000, 1_000_000)) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for name, pats in adversarial.patterns().items():
        for label, unit in pats.items():
            per_byte = []
            for size in sizes:
                data = adversarial.repeat(unit, size)
                runs = []
                for _ in range(repeat if size < 100_000 else max(1, repeat // 3)):
                    dec = adversarial.DECODERS[name]()
                    t0 = time.process_time()
                    decode_all(dec, data)
                    runs.append(time.process_time() - t0)
                per_byte.append(statistics.median(runs) / size * 1e6)
            out[f'{name}/{label}'] = {
                'us_per_byte_small': per_byte[0],
                'us_per_byte_large': per_byte[1],
                'ratio_large_to_small': per_byte[1] / per_byte[0] if per_byte[0] > 0 else None,
                'sizes': list(sizes),
            }
    return out


BATCH_FORMATS = {'vn100-binary': 'vn100', 'pd4': 'pathfinder', 'pd5': 'pathfinder', 'vn100-ascii': 'vn100',
                 'pd0': 'pathfinder'}  # fmt: skip


def _median_rate(n: int, repeat: int, fn: Callable[[], object]) -> float:
    rates = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        rates.append(n / (time.process_time() - t0))
    return statistics.median(rates)


def _cli_rate(device: str, path: str, n: int, repeat: int, *extra: str) -> float:
    import contextlib

    parser = argparse.ArgumentParser()
    cmd_decode.add_arguments(parser)
    args = parser.parse_args([device, path, *extra])

    def once() -> None:
        with open(os.devnull, 'w') as null, contextlib.redirect_stdout(null):
            cmd_decode.run(args)

    return _median_rate(n, repeat, once)


def bench_batch(n: int, repeat: int, formats: list[str], cli: bool) -> dict[str, dict]:
    import tempfile

    results = {}
    all_frames = frames(n)
    for name in formats:
        fs, make, baseline = all_frames[name]
        device = BATCH_FORMATS[name]
        data = b''.join(fs)

        def run_batch(data: bytes = data, device: str = device) -> None:
            assert batch.decode(device, data).stats.frames == n

        def run_values(data: bytes = data, device: str = device) -> None:
            r = batch.decode(device, data)
            assert sum(len(b.fmt.arrays(data, b.starts)) for b in r.blocks()) == r.stats.frames == n or not r.blocks()

        def run_stream(data: bytes = data, make: Callable = make) -> None:
            dec = make()
            for i in range(0, len(data), batch.CHUNK):
                dec.feed(data[i : i + batch.CHUNK])
            dec.flush()
            assert dec.stats.frames == n

        def run_base(fs: list[bytes] = fs, baseline: Callable = baseline) -> None:
            for f in fs:
                baseline(f)

        rates = {}
        for label, fn in (('batch', run_batch), ('batch_values', run_values), ('streaming', run_stream),
                          ('baseline', run_base)):  # fmt: skip
            rates[label] = _median_rate(n, repeat, fn)
        if cli:
            with tempfile.NamedTemporaryFile(suffix='.bin') as fh:
                fh.write(data)
                fh.flush()
                cli_repeat = max(1, repeat // 2)
                rates['cli_batch'] = _cli_rate(device, fh.name, n, cli_repeat)
                rates['cli_streaming'] = _cli_rate(device, fh.name, n, cli_repeat, '--streaming')
                rates['cli_batch_no_frames'] = _cli_rate(device, fh.name, n, cli_repeat, '--no-frames', '--stats')
        blocks = batch.decode(device, data).blocks()
        results[name] = {
            **{f'{k}_frames_per_s': v for k, v in rates.items()},
            'batch_to_streaming': rates['batch'] / rates['streaming'],
            'batch_to_baseline': rates['batch'] / rates['baseline'],
            'batch_values_to_streaming': rates['batch_values'] / rates['streaming'],
            'frames_in_blocks': sum(len(b.starts) for b in blocks),
            'meets_target_1M': rates['batch'] >= 1_000_000 if name in ('vn100-binary', 'pd4') else None,
            'bytes_per_frame': len(fs[0]),
        }
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--frames', type=int, default=20000)
    parser.add_argument('--repeat', type=int, default=7)
    parser.add_argument('--latency', type=int, default=1000, help='frames for the serial-to-bus latency')
    parser.add_argument('--json', action='store_true')
    parser.add_argument(
        '--adversarial', action='store_true', help='only the worst-case inputs: µs/byte at 10 KB and 1 MB, ratio'
    )
    parser.add_argument(
        '--batch', action='store_true', help='only the batch path of drivers decode FILE vs streaming and baseline'
    )
    parser.add_argument(
        '--batch-formats',
        default='vn100-binary,pd4',
        help=f'formats for --batch, comma-separated, of {",".join(BATCH_FORMATS)} (default vn100-binary,pd4)',
    )
    parser.add_argument('--no-cli', action='store_true', help='with --batch: skip the in-process CLI runs')
    args = parser.parse_args(argv)
    if args.batch:
        res = bench_batch(args.frames, args.repeat, args.batch_formats.split(','), not args.no_cli)
        if args.json:
            print(json.dumps(res, indent=2))
            return 0
        print(f'batch decode of a clean capture ({args.frames} frames, median of {args.repeat} runs), frames/s')
        cols = ['batch', 'batch_values', 'streaming', 'baseline', 'cli_batch', 'cli_streaming', 'cli_batch_no_frames']
        print(f'{"format":13s} ' + ' '.join(f'{c:>13s}' for c in cols) + f' {"b/stream":>9s} {"b/base":>7s}')
        for name, r in res.items():
            vals = [r.get(f'{c}_frames_per_s') for c in cols]
            met = r['meets_target_1M']
            print(f'{name:13s} ' + ' '.join(f'{"-":>13s}' if v is None else f'{v:13,.0f}' for v in vals)
                  + f' {r["batch_to_streaming"]:9.1f} {r["batch_to_baseline"]:7.1f}'
                  + ('' if met is None else f'  >= 1M: {"ok" if met else "MISSED"}'))  # fmt: skip
        return 0
    if args.adversarial:
        adv = bench_adversarial(args.repeat)
        if args.json:
            print(json.dumps(adv, indent=2))
            return 0
        print(f'{"decoder/pattern":36s} {"µs/B 10KB":>10s} {"µs/B 1MB":>10s} {"ratio":>6s}')
        for k, r in adv.items():
            ratio = r['ratio_large_to_small']
            print(f'{k:36s} {r["us_per_byte_small"]:10.3f} {r["us_per_byte_large"]:10.3f} '
                  f'{"-" if ratio is None else f"{ratio:6.2f}"}')  # fmt: skip
        return 0
    decode = bench_decode(args.frames, args.repeat)
    raw = bench_raw_pty(args.latency, 0.002)
    latency = {k: bench_latency(args.latency, 0.002, k) for k in ('ascii', 'binary')}
    for v in latency.values():
        v['ratio_to_raw_pty_p99'] = v['latency_ms_p99'] / raw['latency_ms_p99']
    out = {'decode': decode, 'serial_to_bus': latency, 'raw_pty': raw, 'python': sys.version.split()[0]}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f'decode throughput, CPU time ({args.frames} frames, {args.repeat} runs; per-frame µs on one feed per frame)')
    print(f'{"format":14s} {"B":>4s} {"median f/s":>12s} {"slowest":>10s} {"µs med":>7s} {"µs p99":>7s} '
          f'{"baseline f/s":>13s} {"ratio":>6s}  target')  # fmt: skip
    for name, r in decode.items():
        tgt = r['target_frames_per_s']
        verdict = '' if tgt is None else f'>= {tgt // 1000}k: {"ok" if r["meets_target"] else "MISSED"}'
        print(f'{name:14s} {r["bytes_per_frame"]:4d} {r["frames_per_s_median"]:12,.0f} '
              f'{r["frames_per_s_slowest"]:10,.0f} {r["frame_us_median"]:7.2f} {r["frame_us_p99"]:7.2f} '
              f'{r["baseline_frames_per_s_median"]:13,.0f} '
              f'{r["ratio_to_baseline"]:6.2f}  {verdict}')  # fmt: skip
    print(f'\nserial-to-bus latency through a pty ({args.latency} frames at 500 Hz)')
    print(f'raw pty hop: median {raw["latency_ms_median"]:.3f} ms, p99 {raw["latency_ms_p99"]:.3f} ms')
    for k, v in latency.items():
        print(f'VN-100 {k:6s}: received {v["received"]}/{v["frames"]}, median {v["latency_ms_median"]:.3f} ms, '
              f'p99 {v["latency_ms_p99"]:.3f} ms, max {v["latency_ms_max"]:.3f} ms, '
              f'p99/raw {v["ratio_to_raw_pty_p99"]:.1f}x'
              f'  (target p99 <= 2 ms: {"ok" if v["meets_target_p99_2ms"] else "MISSED"})')  # fmt: skip
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
