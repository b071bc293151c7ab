"""Full simulation1 through hardware-in-the-loop (sim.hil), against ``sim run`` of the same scenario as baseline.

The HIL run is in wall time: it lasts the scenario's 45 s (plus ~1 s of set-up). Faults as in the issue's acceptance
item: 1e-4 bit flips per byte on every link and the DVL unplugged for 1 s (from 5 s, during the dive). Printed:
the tracking metrics of both runs and their acceptance items, the driver counters (what the drivers rejected),
the fault counts of the emulated devices, the achieved loop rates, the plant tick lateness and the control period
(median and p99, from the thrust commands' bus times), and the MPC solve time of both runs (median, p99, ratio).

    .venv/bin/python benchmarks/bench_hil.py [--duration 45] [--corrupt 1e-4] [--unplug-at 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from proc_control.config import load_vehicle
from sim.emulators import Faults
from sim.hil import FAULT_DEVICES, HilOptions, run_hil
from sim.metrics import RUN_METRICS
from sim.runner import run_scenario
from sim.scenario import load_scenario

COUNTERS = ('bytes', 'frames', 'bad_checksums', 'malformed', 'garbage_bytes', 'resyncs', 'timeouts', 'disconnects')


def _pct(values: np.ndarray) -> dict[str, float | None]:
    if values.size == 0:
        return {'p50': None, 'p99': None}
    return {'p50': round(float(np.percentile(values, 50)), 3), 'p99': round(float(np.percentile(values, 99)), 3)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', default='simulation1')
    parser.add_argument('--duration', type=float, default=None, help="seconds (default: the scenario's)")
    parser.add_argument('--corrupt', type=float, default=1e-4, help='bit flips per byte on every link')
    parser.add_argument('--unplug-at', type=float, default=5.0, help='DVL unplugged at this time (s) for 1 s')
    parser.add_argument('--imu-format', choices=('binary', 'ascii'), default='binary')
    parser.add_argument('--imu-rate', type=int, default=200)
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    args = parser.parse_args()

    cfg = load_vehicle('auv8')
    scenario = load_scenario(args.scenario).with_options(duration=args.duration)
    w0 = time.perf_counter()
    base = run_scenario(cfg, scenario)
    base_wall = time.perf_counter() - w0

    faults = {d: Faults(corrupt_rate=args.corrupt) for d in FAULT_DEVICES}
    faults['dvl'] = Faults(corrupt_rate=args.corrupt, unplug=((args.unplug_at, 1.0),))
    options = HilOptions(imu_format=args.imu_format, imu_rate=args.imu_rate, faults=faults, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        w0 = time.perf_counter()
        hil = run_hil(cfg, scenario, options, Path(tmp) / 'hil.bag')
        hil_wall = time.perf_counter() - w0
    m, b = hil.metrics, base.metrics
    report = m['hil']
    period_ms = 1e3 * np.diff(hil.log.t_thrust[hil.log.t_thrust >= 0.0])
    out: dict[str, Any] = {
        'scenario': scenario.name,
        'duration_s': scenario.duration,
        'wall_s': {'hil': round(hil_wall, 2), 'sim_run': round(base_wall, 2)},
        'metrics': {k: {'hil': m.get(k), 'sim_run': b.get(k)} for k in RUN_METRICS},
        'accepted': {'hil': m.get('accepted'), 'sim_run': b.get('accepted')},
        'acceptance_hil': {k: [v['value'], v['threshold'], v['passed']] for k, v in m.get('acceptance', {}).items()},
        'rates_hz': report['rates_hz'],
        'plant_tick_late_ms': report['plant_tick_late_ms'],
        'control_period_ms': _pct(period_ms),
        'mpc_solve_ms': {
            'hil': {k: m['mpc_solve_ms'][k] for k in ('p50', 'p99')},
            'sim_run': {k: b['mpc_solve_ms'][k] for k in ('p50', 'p99')},
            'ratio_p50': round(m['mpc_solve_ms']['p50'] / b['mpc_solve_ms']['p50'], 2),
            'ratio_p99': round(m['mpc_solve_ms']['p99'] / b['mpc_solve_ms']['p99'], 2),
        },
        'drivers': {
            d: {k: v.get(k) for k in (*COUNTERS, 'published', 'skipped', 'rejected', 'sent', 'failed') if k in v}
            for d, v in report['drivers'].items()
        },
        'devices': {d: v['faults'] for d, v in report['emulators'].items()},
        'board': {k: report['emulators']['thrusters'][k] for k in ('pwm_frames', 'other_frames', 'bad_values')}
        | {k: report['emulators']['thrusters']['decoder'][k] for k in ('bad_checksums', 'malformed', 'garbage_bytes')},
        'controller': report['controller']['status_changes'],
        'setup': report['setup'],
    }
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write('\n')
        return 0
    w = sys.stdout.write
    w(f'{scenario.name}: HIL {hil_wall:.1f} s wall for {scenario.duration:.0f} s (sim run {base_wall:.1f} s)\n')
    w(f'  faults: {args.corrupt:g} bit flips/byte on every link, DVL unplugged {args.unplug_at:g}-'
      f'{args.unplug_at + 1:g} s; IMU {args.imu_format} {args.imu_rate} Hz\n')  # fmt: skip
    w(f'  {"metric":28s} {"hil":>12s} {"sim run":>12s}\n')
    for k, v in out['metrics'].items():
        w(f'  {k:28s} {v["hil"]!s:>12s} {v["sim_run"]!s:>12s}\n')
    w(f'  {"accepted":28s} {out["accepted"]["hil"]!s:>12s} {out["accepted"]["sim_run"]!s:>12s}\n')
    w(f'  rates (Hz): {out["rates_hz"]}\n')
    w(f'  plant tick lateness (ms): {out["plant_tick_late_ms"]}\n')
    w(f'  control period (ms, ts = {1e3 * cfg.mpc.ts:.0f}): {out["control_period_ms"]}\n')
    s = out['mpc_solve_ms']
    w(f'  MPC solve (ms): hil {s["hil"]}, sim run {s["sim_run"]}, ratio p50 {s["ratio_p50"]} p99 {s["ratio_p99"]}\n')
    for d, v in out['drivers'].items():
        w(f'  driver {d:9s} {v}\n')
    for d, v in out['devices'].items():
        w(f'  device {d:9s} {v}\n')
    w(f'  thruster board (RS-485 frames applied and rejected): {out["board"]}\n')
    w(f'  controller statuses: {out["controller"]}\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
