"""``python -m bag_tools info BAG [--json]``: topics, types, counts, rates, gaps, validity, what is unusual.

Exit 0 when the file was read to its end, 1 when it is damaged (everything that could be read is reported, and
``damage`` says where and what was lost), 2 when it cannot be read at all or is damaged before its first message.
"""

from __future__ import annotations

import argparse
import datetime as dt
from typing import Any

from bag_tools.inspect import inspect
from bag_tools.progress import progress_bar
from bag_tools.reader import BagReadError
from proc_control.cli_support import CommandError, print_json
from proc_control.messages import TopicMap, default_types


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='.bag (ROS 1 v2.0) or .mcap (ros1 profile)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def run(args: argparse.Namespace) -> int:
    try:
        with progress_bar('info', None, enabled=not args.json) as update:
            ins = inspect(args.bag, default_types(), TopicMap.default(), progress=update)
    except BagReadError as exc:
        raise CommandError(str(exc)) from None
    report = ins.to_dict()
    if args.json:
        print_json(report)
    else:
        print(format_report(report))
    return 1 if ins.damage else 0


def _time(t: float | None) -> str:
    if t is None:
        return '-'
    stamp = dt.datetime.fromtimestamp(t, dt.timezone.utc).strftime('%Y-%m-%d %H:%M:%S.%f')[:-3]
    return f'{t:.3f} ({stamp} UTC)'


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f'path:        {r["path"]}',
        f'format:      {r["format"]} (compression: {r["compression"]})',
        f'messages:    {r["messages"]}',
        f'start:       {_time(r["start"])}',
        f'end:         {_time(r["end"])}',
        f'duration:    {r["duration"]:.3f} s',
        'topics:',
    ]
    width = max((len(t) for t in r['topics']), default=10)
    for name, t in r['topics'].items():
        rate = f'{t["rate_hz"]:8.2f} Hz' if t['rate_hz'] else '       - Hz'
        gaps = t['gaps']
        gap = f'{gaps["count"]} gaps' + (f' (max {gaps["largest"][0]["length"]:.3f} s)' if gaps['largest'] else '')
        status = 'ok' if t['valid'] else 'INVALID'
        lines.append(f'  {name:<{width}}  {t["count"]:7d} msgs {rate}  {gap:<22} {status:7}  {t["type"]}')
    lines.append('types:')
    for name, c in r['types'].items():
        lines.append(f'  {name:<{width}}  {c["type"]} [{c["md5"]}] {c["status"]}')
    if r['anomalies']:
        lines.append('anomalies:')
        lines += [f'  - {a}' for a in r['anomalies']]
    if r['legacy'].get('detected'):
        adapter = r['legacy'].get('adapter')
        lines.append(
            'legacy recording: '
            + (f'replay with --adapter {adapter}' if adapter else 'no adapter known; replay will refuse')
        )
    if r['damage']:
        lines.append(f'damage:      {r["damage"]}')
    if r['notes']:
        lines.append('notes:')
        lines += [f'  - {n}' for n in r['notes']]
    return '\n'.join(lines)
