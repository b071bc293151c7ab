"""Real-time factor of ``python -m sim run`` (issue #4 target: ≥ 20; issue 17: ≥ 100 at bench_model's f ≈ 18 µs).

Each scenario runs ``--repeat`` times exactly as the command does (node + plant + sensors + bag writer + metrics
log; the plots are not part of the loop). Reported per scenario: the real-time factor (median and worst of the
repeats; and from the process's CPU time, which the load of a shared machine does not change), the cost of one
physics tick (plant step + sensors + truth + their bag records; median and p99, µs, in wall time and in the
thread's CPU time), the MPC solve time the node reports (p50 / p99, ms), and, as the baseline of the same run, the
real-time factor of the simulator side alone (simulated seconds / time spent in physics ticks, wall and CPU) with its
share of the wall time.

    .venv/bin/python benchmarks/bench_sim.py [--scenario simulation1 ...] [--vehicle auv8] [--repeat 3] [--json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from proc_control.config import load_vehicle
from sim.runner import ClosedLoop
from sim.scenario import load_scenario

TARGET_RTF = 20.0


class TimedLoop(ClosedLoop):
    """The closed loop with each physics tick timed (the timer is registered with this bound method)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.tick_ns: list[int] = []
        self.tick_cpu_ns: list[int] = []  # the thread's CPU time: what the load of a shared machine does not change
        super().__init__(*args, **kwargs)
        # the plant's timer keeps its place in the clock's order; only its callback is wrapped
        tick = self.loop.tick
        entries = [e for e in self.clock._timers if e.callback == tick]
        if len(entries) != 1:
            raise RuntimeError('bench_sim: the plant tick timer was not found on the clock')
        entries[0].callback = self._timed_tick

    def _timed_tick(self, t: float) -> None:
        c0 = time.thread_time_ns()
        t0 = time.perf_counter_ns()
        self.loop.tick(t)
        self.tick_ns.append(time.perf_counter_ns() - t0)
        self.tick_cpu_ns.append(time.thread_time_ns() - c0)


def bench(scenario_name: str, vehicle: str, profile: str | None, repeat: int) -> dict[str, Any]:
    cfg = load_vehicle(vehicle, profile=profile)
    scenario = load_scenario(scenario_name)
    rtf, rtf_cpu, sim_rtf, sim_rtf_cpu, share, tick_us, tick_cpu_us, solve = [], [], [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            loop = TimedLoop(cfg, scenario, Path(tmp) / f'run{i}.bag')
            cpu = time.process_time()
            result = loop.run()
            rtf_cpu.append(scenario.duration / (time.process_time() - cpu))
            ticks_s = sum(loop.tick_ns) * 1e-9
            rtf.append(scenario.duration / result.wall_s)
            sim_rtf.append(scenario.duration / ticks_s)
            sim_rtf_cpu.append(scenario.duration / (sum(loop.tick_cpu_ns) * 1e-9))
            share.append(ticks_s / result.wall_s)
            tick_us.extend(np.array(loop.tick_ns) / 1e3)
            tick_cpu_us.extend(np.array(loop.tick_cpu_ns) / 1e3)
            solve.append(result.metrics['mpc_solve_ms'])
    tick, tick_cpu = np.array(tick_us), np.array(tick_cpu_us)
    return {
        'scenario': scenario_name,
        'profile': profile,
        'duration_s': scenario.duration,
        'repeat': repeat,
        'realtime_factor_median': round(float(np.median(rtf)), 2),
        'realtime_factor_worst': round(float(np.min(rtf)), 2),
        'realtime_factor_cpu_median': round(float(np.median(rtf_cpu)), 2),
        'target_realtime_factor': TARGET_RTF,
        'meets_target': bool(np.median(rtf) >= TARGET_RTF),
        'tick_us_median': round(float(np.median(tick)), 1),
        'tick_us_p99': round(float(np.percentile(tick, 99)), 1),
        'tick_cpu_us_median': round(float(np.median(tick_cpu)), 1),
        'tick_cpu_us_p99': round(float(np.percentile(tick_cpu, 99)), 1),
        'simulator_only_realtime_factor': round(float(np.median(sim_rtf)), 1),
        'simulator_only_realtime_factor_cpu': round(float(np.median(sim_rtf_cpu)), 1),
        'simulator_share_of_wall': round(float(np.median(share)), 3),
        'mpc_solve_ms_p50_median': round(float(np.median([s['p50'] for s in solve])), 3),
        'mpc_solve_ms_p99_median': round(float(np.median([s['p99'] for s in solve])), 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scenario', nargs='+', default=['simulation1', 'station_keeping', 'prequalification'])
    parser.add_argument('--vehicle', default='auv8')
    parser.add_argument('--profile', default=None)
    parser.add_argument('--repeat', type=int, default=3)
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    rows = [bench(name, args.vehicle, args.profile, args.repeat) for name in args.scenario]
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        target = 'yes' if r['meets_target'] else 'NO'
        print(
            f'{r["scenario"]:18s} {r["duration_s"]:6.0f} s  RTF median {r["realtime_factor_median"]:6.2f} '
            f'worst {r["realtime_factor_worst"]:6.2f} (target >= {TARGET_RTF:g}: {target}); '
            f'from CPU time {r["realtime_factor_cpu_median"]:6.2f}\n'
            f'{"":18s} tick {r["tick_us_median"]:.0f} us p99 {r["tick_us_p99"]:.0f} us '
            f'(CPU {r["tick_cpu_us_median"]:.0f} us p99 {r["tick_cpu_us_p99"]:.0f} us); '
            f'simulator alone RTF {r["simulator_only_realtime_factor"]:.0f} '
            f'(CPU {r["simulator_only_realtime_factor_cpu"]:.0f}; {100 * r["simulator_share_of_wall"]:.0f} % of wall); '
            f'MPC solve p50 {r["mpc_solve_ms_p50_median"]:.2f} ms p99 {r["mpc_solve_ms_p99_median"]:.2f} ms'
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
