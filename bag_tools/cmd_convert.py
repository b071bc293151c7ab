"""``python -m bag_tools convert IN OUT [--compression none|bz2|lz4|zstd] [--topics ...] [--start S] [--end S]``

The container follows OUT's extension (.bag or .mcap); zstd exists only in MCAP and bz2 only in .bag. --start and
--end are seconds from the first message of IN. Exit 0 when done, 1 when IN was damaged (the output holds
everything that could be read: a ROS 1 bag up to the damage, an indexed MCAP all but its damaged chunks; the
message says what was lost), 2 for an unusable request or an input damaged before its first message (no output).
"""

from __future__ import annotations

import argparse
import sys

from bag_tools.convert import ConvertError, convert
from bag_tools.progress import progress_bar
from bag_tools.reader import BagReadError
from bag_tools.writer import RecordingError
from proc_control.cli_support import CommandError, print_json
from proc_control.messages import default_types


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('input', metavar='IN', help='.bag or .mcap to read (never modified)')
    parser.add_argument('output', metavar='OUT', help='.bag or .mcap to write (temporary file renamed when complete)')
    parser.add_argument('--compression', choices=('none', 'bz2', 'lz4', 'zstd'), help='default: as IN if possible')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='copy only these topics')
    parser.add_argument('--start', type=float, metavar='S', help='seconds from the first message (inclusive)')
    parser.add_argument('--end', type=float, metavar='S', help='seconds from the first message (exclusive)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def run(args: argparse.Namespace) -> int:
    try:
        with progress_bar('convert', None, enabled=not args.json) as update:
            res = convert(
                args.input,
                args.output,
                default_types(),
                compression=args.compression,
                topics=args.topics,
                start=args.start,
                end=args.end,
                progress=update,
            )
    except (BagReadError, ConvertError, RecordingError) as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        print_json(res.to_dict())
    else:
        print(f'{res.output}: {res.messages} messages ({res.compression})')
        for topic, why in sorted(res.passed_through.items()):
            print(f'  passed through undecoded: {topic}: {why}')
    if res.damage:
        print(f'bag_tools convert: input damaged, copied all that could be read: {res.damage}', file=sys.stderr)
        return 1
    return 0
