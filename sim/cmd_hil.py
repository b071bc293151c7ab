"""``python -m sim hil SCENARIO --vehicle auv8 --out DIR``: hardware-in-the-loop run in wall time (sim.hil).

The control process runs with its drivers on pseudo-terminals and UDP on 127.0.0.1 while the simulator emulates
the VN-100, the PathFinder, the depth sensor and the thruster board. DIR receives what ``sim run`` writes
(``<scenario>.bag``, ``metrics.json``, the PNG figures) with the bench's report under ``metrics['hil']``: set-up
replies, fault counts, driver counters (what the drivers rejected), achieved rates, the controller's statuses.

Faults (DEVICE is imu, dvl, depth or thrusters; repeat the option for several devices):
  --corrupt [DEVICE=]RATE   bit flips per byte (without DEVICE: every emulated link)
  --drop DEVICE=P           probability that a frame is lost
  --unplug DEVICE=START:DURATION   the device is silent from START for DURATION seconds
  --latency DEVICE=SECONDS  added delay before each frame reaches the link
  --drift DEVICE=FRACTION   the sensor's clock runs slow by FRACTION (0.01: its periods last 1 % longer)
A device given by path (--imu-port /dev/IMU, --depth-port, --thruster-port, --dvl-port) or a PathFinder on
Ethernet (--dvl-udp HOST:PORT [--dvl-tcp HOST:PORT]) is the real one: nothing is emulated for it. The VN-100's
output must fit its baud rate (10 bits a byte): binary 200 Hz fits 115200, 400 Hz needs --imu-baud 230400, ASCII
VNQMR fits 100 Hz; otherwise the sensor answers $VNERR 12 and the run stops with that error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from proc_control.cli_support import CommandError
from proc_control.config import ConfigError, load_vehicle
from sim.cmd_run import add_scenario_arguments, write_outputs

FAULT_OPTIONS = ('corrupt', 'drop', 'unplug', 'latency', 'drift')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser, "wall-clock seconds (default: the scenario's)")
    dev = parser.add_argument_group('devices')
    dev.add_argument('--imu-format', choices=('binary', 'ascii'), default='binary', help='VN-100 output (binary)')
    dev.add_argument('--imu-rate', type=int, default=200, help='VN-100 output rate, Hz (default 200)')
    dev.add_argument('--imu-baud', type=int, default=115200, help='VN-100 baud rate (default 115200)')
    dev.add_argument('--dvl-link', choices=('udp', 'serial'), default='udp', help='PathFinder link (default udp)')
    dev.add_argument('--dvl-format', type=int, choices=(4, 5), default=5, help='PD4 or PD5 (default 5)')
    dev.add_argument('--dvl-rate', type=float, default=None, help="PathFinder ensembles per second (scenario's)")
    dev.add_argument('--imu-port', help='a real VN-100 (serial device path)')
    dev.add_argument('--dvl-port', help='a real PathFinder on a serial port')
    dev.add_argument('--dvl-udp', metavar='HOST:PORT', help='a real PathFinder on Ethernet: where its ensembles arrive')
    dev.add_argument('--dvl-tcp', metavar='HOST:PORT', help="the real PathFinder's command port (with --dvl-udp)")
    dev.add_argument(
        '--dvl-sender',
        metavar='HOST',
        help="with --dvl-udp: take datagrams only from HOST (default: the --dvl-tcp host, else SONIA's DVL address)",
    )
    dev.add_argument('--depth-port', help='a real depth sensor (serial device path)')
    dev.add_argument('--thruster-port', help='a real thruster board (RS-485 serial device path)')
    faults = parser.add_argument_group('fault injection')
    faults.add_argument(
        '--corrupt',
        action='append',
        default=[],
        metavar='[DEVICE=]RATE',
        help='bit flips per byte (without DEVICE: every emulated link); DEVICE: imu, dvl, depth, thrusters',
    )
    faults.add_argument('--drop', action='append', default=[], metavar='DEVICE=P', help='probability a frame is lost')
    faults.add_argument(
        '--unplug',
        action='append',
        default=[],
        metavar='DEVICE=START:DURATION',
        help='the device is unplugged from START for DURATION s (a serial port disappears, UDP goes silent)',
    )
    faults.add_argument(
        '--latency', action='append', default=[], metavar='DEVICE=SECONDS', help='delay added to each frame'
    )
    faults.add_argument(
        '--drift',
        action='append',
        default=[],
        metavar='DEVICE=FRACTION',
        help="a sensor's clock rate error (0.01: its periods last 1 %% longer)",
    )
    faults.add_argument('--fault-seed', type=int, default=0, help='seed of the fault injection (default 0)')
    faults.add_argument('--kill-at', type=float, default=None, help='press the kill switch at this time (s)')


def _number(option: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise CommandError(f'--{option} {text!r}: not a number') from None


def _address(option: str, text: str | None) -> tuple[str, int] | None:
    if text is None:
        return None
    host, sep, port = text.rpartition(':')
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CommandError(f'--{option} {text!r}: expected HOST:PORT')
    return host, int(port)


def parse_faults(args: argparse.Namespace) -> dict[str, Any]:
    """The fault options -> {device: Faults}."""
    from sim.emulators import EmulatorError, Faults
    from sim.hil import FAULT_DEVICES

    values: dict[str, dict[str, Any]] = {}

    def device(option: str, text: str, allow_all: bool = False) -> tuple[list[str], str]:
        name, sep, value = text.partition('=')
        if not sep:
            if allow_all:
                return list(FAULT_DEVICES), text
            raise CommandError(f'--{option} {text!r}: expected DEVICE=VALUE (devices: {", ".join(FAULT_DEVICES)})')
        if name not in FAULT_DEVICES:
            raise CommandError(f'--{option} {text!r}: unknown device {name!r} (devices: {", ".join(FAULT_DEVICES)})')
        return [name], value

    for text in args.corrupt:
        names, value = device('corrupt', text, allow_all=True)
        for n in names:
            values.setdefault(n, {})['corrupt_rate'] = _number('corrupt', value)
    for option, key in (('drop', 'drop_rate'), ('latency', 'latency'), ('drift', 'drift')):
        for text in getattr(args, option):
            names, value = device(option, text)
            values.setdefault(names[0], {})[key] = _number(option, value)
    for text in args.unplug:
        names, value = device('unplug', text)
        start, sep, duration = value.partition(':')
        if not sep:
            raise CommandError(f'--unplug {text!r}: expected DEVICE=START:DURATION (seconds)')
        windows = values.setdefault(names[0], {}).setdefault('unplug', ())
        values[names[0]]['unplug'] = (*windows, (_number('unplug', start), _number('unplug', duration)))
    try:
        return {name: Faults(**v) for name, v in values.items()}
    except EmulatorError as exc:
        raise CommandError(f'fault injection: {exc}') from None


def run(args: argparse.Namespace) -> int:
    from sim.emulators import EmulatorError
    from sim.hil import HilError, HilOptions, run_hil
    from sim.metrics import MetricsError
    from sim.scenario import ScenarioError, load_scenario, scenario_overrides

    try:
        cfg = load_vehicle(args.vehicle, profile=args.profile)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    if args.seed is not None and args.seed < 0:
        raise CommandError(f'--seed must be >= 0, got {args.seed}')
    try:
        scenario = load_scenario(args.scenario, scenario_overrides(args.overlay, args.set)).with_options(
            seed=args.seed, duration=args.duration, disturbances=False if args.no_disturbance else None
        )
    except ScenarioError as exc:
        raise CommandError(str(exc)) from None
    from sim.runner import scenario_problem

    problem = scenario_problem(cfg, scenario)
    if problem:
        raise CommandError(problem)
    try:
        options = HilOptions(
            imu_format=args.imu_format,
            imu_rate=args.imu_rate,
            imu_baud=args.imu_baud,
            dvl_link=args.dvl_link,
            dvl_format=args.dvl_format,
            dvl_rate=args.dvl_rate,
            imu_port=args.imu_port,
            dvl_port=args.dvl_port,
            dvl_udp=_address('dvl-udp', args.dvl_udp),
            dvl_tcp=_address('dvl-tcp', args.dvl_tcp),
            dvl_sender=args.dvl_sender,
            depth_port=args.depth_port,
            thruster_port=args.thruster_port,
            faults=parse_faults(args),
            kill_at=args.kill_at,
            seed=args.fault_seed,
        )
    except HilError as exc:
        raise CommandError(str(exc)) from None
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CommandError(f'--out {out}: exists and is not a folder')
    out.mkdir(parents=True, exist_ok=True)
    try:
        result = run_hil(cfg, scenario, options, out / f'{scenario.name}.bag')
    except (HilError, EmulatorError, MetricsError, OSError) as exc:
        raise CommandError(f'{scenario.name} (hil): {exc}') from None
    return write_outputs(args, cfg, scenario, out, result, extra=lambda m: _print_hil(m['hil']))


def _print_hil(hil: dict[str, Any]) -> None:
    w = sys.stdout.write
    w(f'  {"rates_hz":26s} {hil["rates_hz"]}\n')
    w(f'  {"plant_tick_late_ms":26s} {hil["plant_tick_late_ms"]}\n')
    for name, d in hil['drivers'].items():
        w(
            f'  driver {name:8s} bytes {d["bytes"]} frames {d["frames"]} bad_checksums {d["bad_checksums"]} '
            f'malformed {d["malformed"]} garbage_bytes {d["garbage_bytes"]} timeouts {d["timeouts"]} '
            f'disconnects {d["disconnects"]}\n'
        )
    for name, e in hil['emulators'].items():
        w(f'  device {name:8s} {e["faults"]}\n')
    w(f'  {"controller":26s} {hil["controller"]["status_changes"]}\n')
    w(f'  {"thruster_provider":26s} {hil["thruster_provider"]}\n')
    if 'kill' in hil:
        w(f'  {"kill":26s} {hil["kill"]}\n')
