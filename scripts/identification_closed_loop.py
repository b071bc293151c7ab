"""Closed loop after system identification (issue 16): simulation1 on the hidden plant, flown with the unmodified
vehicle file, with the file identified from a simulated pool session on the same plant, and with the plant's true
constants. Prints the three.

    python scripts/identification_closed_loop.py --out DIR [--seeds 1 2 3] [--json]

Steps (sim.identification): ``sim run identification --overlay identification_truth`` -> DIR/session/identification.bag,
``bag_tools identify`` -> DIR/identified.yaml, then ``simulation1`` on the same plant with each file
(the overlay's ``plant.vehicle`` keeps the plant the same whatever file the controller flies with).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

COLUMNS = ('vehicle_file', 'identified', 'truth')  # sim.identification.compare's flights


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, required=True, help='folder for the session bag and identified.yaml')
    parser.add_argument('--vehicle', default='auv8', help='the vehicle file before identification (default auv8)')
    parser.add_argument('--scenario', default='simulation1', help='the scenario flown (default simulation1)')
    parser.add_argument('--seeds', type=int, nargs='+', default=[1], help='seeds of the flights (default 1)')
    parser.add_argument('--identified', type=Path, default=None, help='an identified overlay (skip the session)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    args = parser.parse_args(argv)

    from sim.identification import compare, identify, record_session

    t0 = time.perf_counter()
    identified = args.identified
    summary = None
    if identified is None:
        bag = record_session(args.out / 'session', args.vehicle)
        identified = args.out / 'identified.yaml'
        summary = identify([bag], identified, args.vehicle)
    result = compare(identified, args.vehicle, args.scenario, seeds=args.seeds)
    result['identified_file'] = str(identified)
    result['not_identifiable'] = summary['not_identifiable'] if summary else None
    result['wall_s'] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    w = sys.stdout.write
    w(f'{result["scenario"]} on the hidden plant {result["plant"]}; identified file {identified}\n')
    for run in result['runs']:
        w(f'seed {run["seed"]}\n')
        keys = [k for k in run['vehicle_file'] if k != 'vehicle']
        w(f'  {"":28s}{"vehicle file":>14s}{"identified":>14s}{"truth":>14s}\n')
        for k in keys:
            w(f'  {k:28s}' + ''.join(f'{run[c][k]!s:>14s}' for c in COLUMNS) + '\n')
    w(f'({result["wall_s"]} s)\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
