"""``python -m drivers decode DEVICE [FILE|-]``: raw bytes -> one JSON object per frame (or per rejection)."""

from __future__ import annotations

import argparse
import sys
from typing import BinaryIO

from drivers.devices import DEVICES, jsonable
from proc_control.cli_support import CommandError, print_json

CHUNK = 65536


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('device', choices=sorted(DEVICES), help='protocol of the bytes')
    parser.add_argument('file', nargs='?', default='-', help='raw capture to decode, - for stdin (default)')
    parser.add_argument('--stats', action='store_true', help='print the decoder counters as a last JSON object')
    parser.add_argument('--no-garbage', action='store_true', help='do not print bytes found outside frames')


def run(args: argparse.Namespace) -> int:
    decoder = DEVICES[args.device].decoder()
    if args.file == '-':
        return _decode(decoder, sys.stdin.buffer, args)
    try:
        fh = open(args.file, 'rb')  # noqa: SIM115 - closed below
    except OSError as exc:
        raise CommandError(f'cannot read {args.file}: {exc.strerror}') from None
    with fh:
        return _decode(decoder, fh, args)


def _decode(decoder, stream: BinaryIO, args: argparse.Namespace) -> int:
    try:
        while True:
            chunk = stream.read(CHUNK)
            if not chunk:
                break
            _emit(decoder.feed(chunk), args)
        _emit(decoder.flush(), args)
        if args.stats:
            print_json({'stats': decoder.stats.to_dict()})
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    return 0


def _emit(items, args: argparse.Namespace) -> None:
    for item in items:
        d = item.to_dict()
        if args.no_garbage and d.get('kind') == 'garbage':
            continue
        print_json(jsonable(d))
