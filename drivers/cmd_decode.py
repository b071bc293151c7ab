"""``python -m drivers decode DEVICE [FILE|-]``: raw bytes -> one JSON object per frame (or per rejection).

A regular FILE of a VN-100 or a PathFinder is decoded by the batch path (drivers/batch.py: numpy over the whole capture
for its fixed-length frames, the stream decoder elsewhere; the same output); stdin and the other devices, or
``--streaming``, by the stream decoder fed in CHUNK reads as a live link would.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import os
import stat
import sys
from collections.abc import Callable, Iterable
from typing import Any, BinaryIO

from drivers import batch
from drivers.devices import DEVICES, jsonable
from drivers.framing import Rejected
from proc_control.cli_support import CommandError, print_json

CHUNK = batch.CHUNK
_LINES = 4096  # lines per write on the batch path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('device', choices=sorted(DEVICES), help='protocol of the bytes')
    parser.add_argument('file', nargs='?', default='-', help='raw capture to decode, - for stdin (default)')
    parser.add_argument('--stats', action='store_true', help='print the decoder counters as a last JSON object')
    parser.add_argument('--no-garbage', action='store_true', help='do not print bytes found outside frames')
    parser.add_argument(
        '--no-frames', action='store_true', help='do not print decoded frames (only rejections, and --stats)'
    )
    parser.add_argument(
        '--streaming',
        action='store_true',
        help=f'decode a FILE with the stream decoder in {CHUNK}-byte reads instead of the batch path over the whole '
        f'file ({", ".join(sorted(batch.BATCH_DEVICES))}); same output, the work counter "scanned" aside',
    )


def run(args: argparse.Namespace) -> int:
    if args.file == '-':
        return _decode(DEVICES[args.device].decoder(), sys.stdin.buffer, args)
    try:
        fh = open(args.file, 'rb')  # noqa: SIM115 - closed below
    except OSError as exc:
        raise CommandError(f'cannot read {args.file}: {exc.strerror}') from None
    with fh:
        # Only a regular file: a FIFO or a serial device named as FILE is a live stream (read() would wait for EOF).
        regular = stat.S_ISREG(os.fstat(fh.fileno()).st_mode)
        if args.device in batch.BATCH_DEVICES and not args.streaming and regular:
            try:
                data = fh.read()
            except OSError as exc:
                raise CommandError(f'cannot read {args.file}: {exc.strerror}') from None
            return _decode_batch(batch.decode(args.device, data, CHUNK), args)
        return _decode(DEVICES[args.device].decoder(), fh, args)


def _decode(decoder, stream: BinaryIO, args: argparse.Namespace) -> int:
    dumps = line_encoder()
    try:
        while True:
            chunk = stream.read(CHUNK)
            if not chunk:
                break
            _write(_lines(decoder.feed(chunk), args, dumps))  # a read's lines together, then flushed: still live
        _write(_lines(decoder.flush(), args, dumps))
        if args.stats:
            print_json({'stats': decoder.stats.to_dict()})
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
        return 0
    return 0


def line_encoder() -> Callable[[dict[str, Any]], str]:
    """``d`` -> the text ``print_json(jsonable(d))`` writes, without its newline: the C encoder made once (one
    JSONEncoder.encode builds it again per call, and print_json's json.dump runs the pure-Python one)."""
    # getattr: typeshed does not declare the C encoder (json.encoder sets it to None without the accelerator)
    make = getattr(json.encoder, 'c_make_encoder', None)
    chunks: Callable[[dict[str, Any]], Iterable[str]]
    if make is None:  # a Python without the _json accelerator
        chunks = functools.partial(
            json.JSONEncoder(separators=(',', ':'), allow_nan=False, default=jsonable).iterencode, _one_shot=True
        )
    else:
        # markers None: no circular check (a decoded frame's dict holds no cycle); no indent, no key sorting.
        encode = make(None, jsonable, json.encoder.encode_basestring_ascii, None, ':', ',', False, False, False)

        def c_chunks(d: dict[str, Any]) -> Any:
            return encode(d, 0)

        chunks = c_chunks

    def dumps(d: dict[str, Any]) -> str:
        # The dict as is gives print_json's text (string keys, finite floats); a NaN or an infinity (refused here)
        # goes through jsonable (-> null) as print_json does.
        try:
            return ''.join(chunks(d))
        except ValueError:
            return ''.join(chunks(jsonable(d)))

    return dumps


def _lines(items: Iterable[Any], args: argparse.Namespace, dumps: Callable[[dict[str, Any]], str]) -> list[str]:
    """The JSON lines of ``items`` that the options show."""
    no_frames, no_garbage = args.no_frames, args.no_garbage
    out = []
    for item in items:
        if isinstance(item, Rejected):
            d = item.to_dict()
            if no_garbage and d['kind'] == 'garbage':
                continue
        elif no_frames:
            continue
        else:
            d = item.to_dict()
        out.append(dumps(d))
    return out


def _write(lines: list[str]) -> None:
    if lines:
        sys.stdout.write('\n'.join(lines) + '\n')
        sys.stdout.flush()


def _decode_batch(result: batch.BatchResult, args: argparse.Namespace) -> int:
    """The same lines as print_json, written a block at a time (one write per line is the cost otherwise)."""
    dumps = line_encoder()
    items = result.items(frames=not args.no_frames)
    try:
        while block := list(itertools.islice(items, _LINES)):
            lines = _lines(block, args, dumps)
            if lines:
                sys.stdout.write('\n'.join(lines) + '\n')
        sys.stdout.flush()
        if args.stats:
            print_json({'stats': result.stats.to_dict()})
    except BrokenPipeError:
        sys.stderr.close()
        return 0
    return 0
