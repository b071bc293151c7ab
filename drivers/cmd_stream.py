"""``python -m drivers stream DEVICE --port PATH [--baud N]``: read a sensor and publish its messages on the bus.

The messages go onto the in-process bus under the topic map's names and are printed as JSON lines (topic, type,
time, fields). Publishing to a ROS 1 graph is not part of this command yet: it needs the project's ROS 1
transport plugged on the bus.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

from drivers.devices import DEVICES, jsonable
from drivers.links import DVL_COMMAND_PORT, DVL_DATA_PORT, SensorDriver, SerialReader, TcpCommander, UdpReader
from drivers.pathfinder import config_script
from proc_control.cli_support import CommandError, print_json
from proc_control.messages import Bus, TopicMap, WallClock, default_types

STREAMABLE = ('vn100', 'pathfinder', 'depth')


def _address(text: str, default_port: int) -> tuple[str, int]:
    host, _, port = text.rpartition(':')
    if not host:
        host, port = text, str(default_port)
    try:
        return host, int(port)
    except ValueError:
        raise CommandError(f'bad address {text!r} (HOST:PORT expected)') from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('device', choices=STREAMABLE)
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument('--port', help='serial device (e.g. /dev/IMU)')
    src.add_argument('--udp', help=f'pathfinder only: listen for ensembles on HOST:PORT (SONIA: port {DVL_DATA_PORT})')
    parser.add_argument('--baud', type=int, default=115200)
    parser.add_argument(
        '--tcp', help=f'pathfinder only: command port HOST:PORT (SONIA: 192.168.0.32:{DVL_COMMAND_PORT})'
    )
    parser.add_argument('--configure', choices=('pd4', 'pd5'), help="send SONIA's configuration script first")
    parser.add_argument('--count', type=int, default=None, help='stop after this many messages')
    parser.add_argument('--duration', type=float, default=None, help='stop after this many seconds')
    parser.add_argument('--quiet', action='store_true', help='do not print the messages, only the final counters')


def run(args: argparse.Namespace) -> int:
    device = DEVICES[args.device]
    if args.udp and args.device != 'pathfinder':
        raise CommandError('--udp is for the pathfinder DVL')
    if (args.tcp or args.configure) and args.device != 'pathfinder':
        raise CommandError('--tcp and --configure are for the pathfinder DVL')
    types = default_types()
    bus = Bus(types, WallClock())
    spec = TopicMap.default()[device.topic_key]
    driver = SensorDriver(bus, spec.name, spec.typename, device.build)
    done = threading.Event()
    lock = threading.Lock()
    seen = [0]

    def tap(env) -> None:
        with lock:
            if done.is_set():
                return  # --count reached: messages still arriving until the reader stops are not printed
            if not args.quiet:
                print_json({'topic': env.topic, 'type': env.typename, 't': env.t, 'msg': jsonable(env.msg)})
            seen[0] += 1
            if args.count is not None and seen[0] >= args.count:
                done.set()

    bus.add_tap(tap)
    if args.port:
        reader = SerialReader(args.port, device.decoder(), driver.handle, baud=args.baud)
    else:
        try:
            reader = UdpReader(_address(args.udp, DVL_DATA_PORT), device.decoder(), driver.handle)
        except OSError as exc:
            raise CommandError(str(exc)) from None
    reader.start()
    if args.configure:
        target = args.tcp and TcpCommander(_address(args.tcp, DVL_COMMAND_PORT))
        script = config_script(4 if args.configure == 'pd4' else 5)
        if target:
            sent = target.send_script(script)
            target.close()
        else:
            reader.connected.wait(2.0)
            sent = sum(reader.write(c) for c in script)  # type: ignore[union-attr]
        if sent != len(script):
            print(f'drivers stream: configuration sent {sent} of {len(script)} commands', file=sys.stderr)
    start = time.monotonic()
    try:
        while not done.is_set():
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            done.wait(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        reader.close()
    stats = {**reader.stats(), 'published': driver.published, 'skipped': driver.skipped}
    print(jsonable({'stats': stats}), file=sys.stderr)
    return 0
