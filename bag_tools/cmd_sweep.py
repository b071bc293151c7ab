"""``python -m bag_tools sweep BAGS... --gains GRID.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--resume]``

Gain sets × recordings through replay (bag_tools.sweep) on Dask distributed, like ``sim campaign``: a local
cluster of N processes by default, or an existing one (``dask scheduler`` / ``dask worker ADDRESS``). DIR receives
plan.json, results.csv (one row per pair as it finishes: recording, gain set, the PWM and thrust comparison with
the recorded commands, the rerun command), gains/<set>.yaml (the vehicle of each set, ``base:`` + overlay),
runs/<id>/summary.json (the replay's summary) and summary.json (per gain set: mean and max over the recordings).
The recordings must exist at the same path on every worker.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from bag_tools.batch import add_engine_arguments
from proc_control.cli_support import CommandError, print_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bags', nargs='+', type=Path, metavar='BAG', help='recordings (.bag or .mcap), never modified')
    parser.add_argument('--gains', required=True, type=Path, metavar='GRID.yaml', help='gain sets and/or a grid')
    parser.add_argument('--out', required=True, type=Path, help='sweep folder (created if missing)')
    add_engine_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from bag_tools.batch import BatchError, read_results, run_batch, write_atomic
    from bag_tools.sweep import VALUE_COLUMNS, SweepError, execute_pair, load_sweep, plan

    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CommandError(f'--out {out}: exists and is not a folder')
    try:
        sweep = load_sweep(args.gains)
        jobs = plan(sweep, list(args.bags), out)
        meta = {'kind': 'sweep', 'gains': str(args.gains), 'vehicle': sweep.vehicle, 'profile': sweep.profile,
                'sets': [s.name for s in sweep.sets], 'bags': [str(b) for b in args.bags]}  # fmt: skip
        result = run_batch(jobs, execute_pair, out, VALUE_COLUMNS, workers=args.workers, scheduler=args.scheduler,
                           resume=args.resume, progress=not args.json, desc='sweep', meta=meta)  # fmt: skip
    except (SweepError, BatchError) as exc:
        raise CommandError(str(exc)) from None
    if result.interrupted:
        print(f'bag_tools sweep: interrupted; {result.ran} pairs recorded; --resume continues', file=sys.stderr)
        return 130
    rows = read_results(out / 'results.csv')
    summary = summarise(meta, rows)
    write_atomic(out / 'summary.json', (json.dumps(summary, indent=2, allow_nan=False) + '\n').encode('utf-8'))
    if args.json:
        print_json(summary)
    else:
        w = sys.stdout.write
        w(f'sweep: {len(rows)} pairs ({summary["failed"]} failed) in {out}\n')
        for name, g in summary['sets'].items():
            w(f'  {name:30s} pwm rms mean {_g(g["thruster_pwm_rms_mean"])} µs, max {_g(g["thruster_pwm_max"])} µs;'
              f' thrust rms mean {_g(g["thrust_command_rms_mean"])} N ({g["pairs"]} recordings)\n')  # fmt: skip
        for r in rows:
            if r['status'] != 'ok':
                w(f'  {r["status"]} {r["run_id"]}: {r["error"]}\n')
    return 0


def summarise(meta: dict[str, Any], rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per gain set: the mean rms and the max error over its recordings (ok pairs only)."""
    sets: dict[str, Any] = {}
    for name in meta['sets']:
        ok = [r for r in rows if r['gains'] == name and r['status'] == 'ok']
        entry: dict[str, Any] = {'pairs': len(ok)}
        for key in ('thruster_pwm', 'thrust_command'):
            rms = [r[f'{key}_rms'] for r in ok if isinstance(r.get(f'{key}_rms'), (int, float))]
            mx = [r[f'{key}_max'] for r in ok if isinstance(r.get(f'{key}_max'), (int, float))]
            entry[f'{key}_rms_mean'] = round(sum(rms) / len(rms), 6) if rms else None
            entry[f'{key}_max'] = round(max(mx), 6) if mx else None
        sets[name] = entry
    return {'sweep': meta['gains'], 'pairs': len(rows), 'failed': sum(r['status'] != 'ok' for r in rows),
            'sets': sets, 'rows': [{k: r.get(k) for k in ('run_id', 'status', 'error', 'thruster_pwm_rms',
                                    'thrust_command_rms', 'command')} for r in rows]}  # fmt: skip


def _g(v: object) -> str:
    return 'n/a' if v is None else f'{v:.4g}' if isinstance(v, float) else str(v)
