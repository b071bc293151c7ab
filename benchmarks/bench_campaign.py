"""Campaign throughput on Dask (runs per minute, 2 workers against 1) and the engine's per-run overhead against a
plain loop of the same runs, in one process run.

The same small campaign (one scenario, ``--runs`` seeds, ``--duration`` simulated seconds each) runs, after one
untimed warm-up run in each process (imports, first solver set-up), ``--repeat`` times (median wall):
  plain      sim.campaign.execute_run over the plan in this process, one after the other (no Dask, no CSV)
  engine 1w  bag_tools.batch.run_batch on a LocalCluster of 1 worker (CSV rows, artifacts, progress off)
  engine 2w  the same on 2 workers
Cluster start-up is timed apart (and excluded from the throughput): campaigns start one cluster for all runs.
Per-run overhead = (engine 1w wall − plain wall) / runs: submission, pickling, the result's trip back, the CSV
line with its fsync and the artifacts. The 2w/1w ratio is bounded by the cores: on a 2-core machine ≤ 2.

    .venv/bin/python benchmarks/bench_campaign.py [--runs 12] [--duration 8] [--repeat 3] [--scenario NAME] [--json]
"""

from __future__ import annotations

import argparse
import json
import os

# Dask's nanny starts workers with one BLAS/OpenMP thread each (distributed.nanny.pre-spawn-environ); the plain loop
# gets the same, before numpy loads, or the comparison measures thread contention instead of the engine.
for _var in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS'):
    os.environ[_var] = '1'

import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from bag_tools.batch import dask_client, run_batch  # noqa: E402
from sim.campaign import METRIC_COLUMNS, TIMING_COLUMNS, execute_run, parse_campaign, plan  # noqa: E402


def _campaign(scenario: str, runs: int, duration: float) -> Any:
    return parse_campaign(
        {'name': 'bench', 'scenarios': [scenario], 'seeds': {'count': runs, 'start': 1}, 'set': {'duration': duration}}
    )


def _engine(jobs: list[Any], out: Path, workers: int, repeat: int) -> dict[str, float]:
    t0 = time.perf_counter()
    with dask_client(workers) as client:
        client.wait_for_workers(workers)
        started = time.perf_counter()
        client.run(execute_run, jobs[0].payload)  # warm-up on every worker (imports, first solver set-up)
        walls = []
        for i in range(repeat):
            t = time.perf_counter()
            summary = run_batch(jobs, execute_run, out / f'r{i}', (*METRIC_COLUMNS, *TIMING_COLUMNS), client=client,
                                progress=False)  # fmt: skip
            walls.append(time.perf_counter() - t)
            assert summary.ok == len(jobs), summary
    return {'startup_s': started - t0, 'wall_s': float(np.median(walls))}


def bench(scenario: str, runs: int, duration: float, repeat: int) -> dict[str, Any]:
    campaign = _campaign(scenario, runs, duration)
    load_before = round(os.getloadavg()[0], 2)
    with tempfile.TemporaryDirectory() as tmp:
        jobs = plan(campaign, Path(tmp))
        execute_run(jobs[0].payload)  # warm-up, as the workers get
        plains = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for job in jobs:
                execute_run(job.payload)
            plains.append(time.perf_counter() - t0)
        plain = float(np.median(plains))
        one = _engine(jobs, Path(tmp) / 'w1', 1, repeat)
        two = _engine(jobs, Path(tmp) / 'w2', 2, repeat)
    walls = {'plain': plain, 'engine_1w': one['wall_s'], 'engine_2w': two['wall_s']}
    rpm = {k: 60.0 * runs / v for k, v in walls.items()}
    return {
        'scenario': scenario,
        'runs': runs,
        'duration_s': duration,
        'repeat': repeat,
        'runs_per_minute': {k: round(v, 2) for k, v in rpm.items()},
        'speedup_2w_over_1w': round(rpm['engine_2w'] / rpm['engine_1w'], 3),
        'wall_s': {k: round(v, 3) for k, v in walls.items()},
        'per_run_s': {'plain': round(plain / runs, 4), 'engine_1w': round(one['wall_s'] / runs, 4)},
        'overhead_per_run_ms': round(1000 * (one['wall_s'] - plain) / runs, 1),
        'overhead_fraction_1w': round((one['wall_s'] - plain) / plain, 4),
        'cluster_startup_s': {'1w': round(one['startup_s'], 2), '2w': round(two['startup_s'], 2)},
        # other processes on the machine share the cores: the ratio means little when this exceeds the core count
        'load_average_1min': {'before': load_before, 'after': round(os.getloadavg()[0], 2)},
        'cores': os.cpu_count(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--scenario', default='station_keeping', help='scenario of every run (station_keeping)')
    parser.add_argument('--runs', type=int, default=12, help='runs (seeds) per configuration (12)')
    parser.add_argument('--duration', type=float, default=8.0, help='simulated seconds per run (8)')
    parser.add_argument('--repeat', type=int, default=3, help='timed repeats per configuration, median (3)')
    parser.add_argument('--json', action='store_true', help='one JSON object')
    args = parser.parse_args()
    result = bench(args.scenario, args.runs, args.duration, args.repeat)
    if args.json:
        print(json.dumps(result))
        return
    print(f'{result["runs"]} runs of {result["scenario"]} ({result["duration_s"]:g} s simulated each)')
    for k, v in result['runs_per_minute'].items():
        print(f'  {k:10s} {v:8.1f} runs/min   wall {result["wall_s"][k]:7.2f} s')
    print(f'  2 workers / 1 worker: {result["speedup_2w_over_1w"]:.2f}x')
    print(f'  engine overhead per run (1 worker vs plain loop): {result["overhead_per_run_ms"]:.1f} ms'
          f' ({100 * result["overhead_fraction_1w"]:.1f} % of a run)')  # fmt: skip
    print(f'  cluster start-up: {result["cluster_startup_s"]["1w"]:.2f} s (1 worker), '
          f'{result["cluster_startup_s"]["2w"]:.2f} s (2 workers)')  # fmt: skip
    load = result['load_average_1min']
    print(f'  load average {load["before"]} -> {load["after"]} on {result["cores"]} cores')


if __name__ == '__main__':
    main()
