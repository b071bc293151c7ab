"""python -m proc_control status: the running control process's health; exit 0 when healthy, 1 otherwise."""

from __future__ import annotations

import argparse
import json

from proc_control.cli_support import print_json
from proc_control.health import ENV_PORT, health_port, query


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--port', type=int, default=None, help=f'health port (default ${ENV_PORT} or 11350)')
    parser.add_argument('--host', default='127.0.0.1', help='address of the health endpoint (default 127.0.0.1)')
    parser.add_argument('--timeout', type=float, default=2.0, help='seconds to wait for an answer')
    parser.add_argument('--json', action='store_true', help='print the report as one JSON object')


def run(args: argparse.Namespace) -> int:
    port = health_port(args.port)
    try:
        report = query(port, args.host, args.timeout)
    except (OSError, ValueError) as exc:
        report = {'healthy': False, 'error': f'no control process answers on {args.host}:{port} ({exc})'}
    if args.json:
        print_json(report)
    else:
        state = 'healthy' if report.get('healthy') else 'UNHEALTHY'
        print(f'proc_control: {state}')
        for key, value in report.items():
            if key != 'healthy':
                print(f'  {key}: {json.dumps(value)}')
    return 0 if report.get('healthy') else 1
