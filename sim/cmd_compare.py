"""``python -m sim compare DIR_A DIR_B [--out DIR] [--json]``: two runs or two campaigns side by side.

Runs: folders of ``sim run`` (metrics.json + bag) or a campaign's ``runs/<id>/``; every scalar metric of A and B
and B − A. Campaigns: folders of ``sim campaign``; p50 / p95 / max of each metric per scenario and the acceptance
items of both. ``--out DIR`` also writes DIR/compare.html (self-contained) with the overlaid plots: tracking errors
and x, y, z over time for runs, box plots of A and B per scenario for campaigns.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from proc_control.cli_support import CommandError, print_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('a', type=Path, metavar='DIR_A', help='a run folder or a campaign folder')
    parser.add_argument('b', type=Path, metavar='DIR_B', help='a folder of the same kind')
    parser.add_argument('--out', type=Path, help='write DIR/compare.html with the overlaid plots')
    parser.add_argument('--vehicle', default='auv8', help="the runs' vehicle: its mpc.ts aligns the reference (auv8)")
    parser.add_argument('--profile', default=None, help="the runs' controller profile, if any")
    parser.add_argument('--json', action='store_true', help='print the comparison as one JSON object')


def run(args: argparse.Namespace) -> int:
    from bag_tools.batch import BatchError
    from proc_control.config import ConfigError, load_vehicle
    from sim.compare import CompareError, compare, write_compare

    for folder in (args.a, args.b):
        if not folder.is_dir():
            raise CommandError(f'{folder}: no such folder')
    try:
        if args.out:
            lead = load_vehicle(args.vehicle, profile=args.profile).mpc.ts
            result, path = write_compare(args.a, args.b, args.out, lead)
            result = {**result, 'html': str(path)}
        else:
            result = compare(args.a, args.b)
    except (CompareError, BatchError, ConfigError) as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        print_json(result)
        return 0
    w = sys.stdout.write
    w(f'A: {result["a"]}\nB: {result["b"]}\n')
    if result['kind'] == 'run':
        w(f'  {"metric":28s} {"A":>12s} {"B":>12s} {"B - A":>12s}\n')
        for k, v in result['metrics'].items():
            w(f'  {k:28s} {_g(v["a"]):>12s} {_g(v["b"]):>12s} {_g(v["b_minus_a"]):>12s}\n')
    else:
        w(f'  runs {result["runs"]}, failed {result["failed"]}, accepted {result["accepted"]}\n')
        for s, metrics in result['stats'].items():
            w(f'  {s}\n')
            for m, v in metrics.items():
                a, b = v['a'], v['b']
                w(f'    {m:26s} p95 {_g(a["p95"]):>10s} -> {_g(b["p95"]):>10s}   max {_g(a["max"]):>10s} ->'
                  f' {_g(b["max"]):>10s}\n')  # fmt: skip
    if 'html' in result:
        w(f'  report: {result["html"]}\n')
    return 0


def _g(v: object) -> str:
    return 'n/a' if v is None else f'{v:.5g}' if isinstance(v, float) else str(v)
