"""``python -m bag_tools replay IN --out OUT [--vehicle auv8] [--remap /a:=/b ...] [--state-from sensors|odometry]
[--reference hold|FILE] [--adapter auto|none|auv7-odometry] [--report DIR] [--json]``

Feeds the recorded inputs through the control process on bag time and records what it publishes into OUT (.bag or
.mcap). --remap RECORDED:=NAME feeds a recorded topic under another name (a topic key such as imu:=/x remaps the
node instead). A legacy encoding is adapted when detected (--adapter auto, reported) or refused (--adapter none).
Exit 0 when done, 1 when IN was damaged (replayed up to the damage), 2 when the replay was refused.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping

from bag_tools.adapters import ADAPTERS
from bag_tools.progress import progress_bar
from bag_tools.reader import BagReadError
from bag_tools.replay import Replay, ReplayError, ReplayOptions, recorded_vehicle
from bag_tools.writer import RecordingError
from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle, vehicle_from_environment
from proc_control.messages import MessageError, TopicMap, default_types, parse_remap_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('input', metavar='IN', help='.bag or .mcap recording (never modified)')
    parser.add_argument('--out', required=True, metavar='OUT', help='.bag or .mcap for what the node publishes')
    parser.add_argument(
        '--vehicle',
        default=None,
        help='auv8, auv7 or a YAML path (e.g. with base: auv8); default: what the recording shows (AUV7 odometry '
        'encoding -> auv7), else AUV/LOCAL_AUV as sonia-deploy, else auv8 (the summary says which and why)',
    )
    parser.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='topic remaps')
    parser.add_argument('--state-from', choices=('sensors', 'odometry'), help='default: what the recording holds')
    parser.add_argument('--reference', default='auto', help='hold, or a waypoints YAML (default: recorded, else hold)')
    parser.add_argument('--adapter', default='auto', choices=('auto', 'none', *ADAPTERS), help='legacy encodings')
    parser.add_argument('--record-inputs', action='store_true', help='also record the inputs fed to the node')
    parser.add_argument('--compression', default='none', choices=('none', 'bz2', 'lz4', 'zstd'), help='of OUT')
    parser.add_argument('--report', metavar='DIR', help='write DIR/summary.json and PNG plots')
    parser.add_argument('--json', action='store_true', help='print the summary as one JSON object')


def choose_vehicle(arg: str | None, source: str, env: Mapping[str, str]) -> tuple[str, str]:
    """(vehicle, why): --vehicle, else the recording's evidence, else the environment (set), else auv8."""
    if arg:
        return arg, 'given by --vehicle'
    try:
        found = recorded_vehicle(source, default_types(), TopicMap.default())
    except BagReadError:
        found = None  # the replay itself reports the damage
    if found is not None:
        return found
    if env.get('AUV') or env.get('LOCAL_AUV'):
        return vehicle_from_environment(env), 'from AUV/LOCAL_AUV (sonia-deploy); nothing in the recording tells'
    return 'auv8', 'DEFAULTED: nothing in the recording tells which vehicle it is from (pass --vehicle)'


def run(args: argparse.Namespace) -> int:
    try:
        vehicle, why = choose_vehicle(args.vehicle, args.input, os.environ)
        cfg = load_vehicle(vehicle)
        remaps = parse_remap_args(args.remap)
    except (ConfigError, MessageError) as exc:
        raise CommandError(str(exc)) from None
    topics = TopicMap.default().remapped(cfg.topics)
    # /recorded:=/name feeds a recorded topic under another name; key:=/name (imu:=/x) renames the node's topic
    node_remaps = {k: v for k, v in remaps.items() if not k.startswith('/')}
    bag_remaps = tuple((k, v) for k, v in remaps.items() if k.startswith('/'))
    try:
        topics = topics.remapped(node_remaps)
    except MessageError as exc:
        raise CommandError(str(exc)) from None
    options = ReplayOptions(
        state_from=args.state_from,
        adapter=args.adapter,
        reference=args.reference,
        remap=bag_remaps,
        record_inputs=args.record_inputs,
        compression=args.compression,
    )
    try:
        replay = Replay(args.input, args.out, cfg, default_types(), topics, options)
        with progress_bar('replay', None, enabled=not args.json, unit='s') as update:
            result = replay.run(progress=update)
    except (ReplayError, BagReadError, RecordingError) as exc:
        raise CommandError(str(exc)) from None
    from bag_tools.report import findings, tracking

    summary = {**result.summary, 'vehicle_choice': {'vehicle': vehicle, 'why': why}}
    track = tracking(result.series.get('state'), result.series.get('reference'))
    lines = findings(summary, track)
    summary = {**summary, 'headline': lines[0], 'tracking': track.get('axes', {})}
    if args.report:
        from bag_tools.report import write_report

        files = write_report(args.report, summary, result.series)
        # the same list summary.json holds, so --json alone tells a script where the figures are
        summary = {**summary, 'report': str(args.report), 'plots': [f.name for f in files if f.suffix == '.png']}
    if args.json:
        print_json(summary)
    else:
        print(lines[0])
        _print(summary)
        print(f'  vehicle {vehicle}: {why}')
    for note in summary['adapter_notes']:
        print(f'bag_tools replay: adapter {summary["adapter"]}: {note}', file=sys.stderr)
    for warning in summary['warnings']:
        print(f'bag_tools replay: {warning}', file=sys.stderr)
    return 1 if summary.get('damage') else 0


def _print(s: dict) -> None:
    print(f'{s["out"]}: {sum(s["outputs"].values())} messages from the node over {s["duration_s"]:.1f} s of bag time'
          f' ({s["realtime_factor"]:.1f}x real time); state from {s["state_from"]}'
          + (f', adapter {s["adapter"]}' if s['adapter'] else ''))  # fmt: skip
    for key, c in s['comparison'].items():
        if c.get('samples'):
            unit = c['unit']
            rms, mx = c['rms_all'], c['max_all']
            print(f'  {key}: {c["samples"]} recorded samples; rms {rms:.3f} {unit}, max {mx:.3f} {unit}')
    if 'comparison_note' in s:
        print(f'  {s["comparison_note"]}')
