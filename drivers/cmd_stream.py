"""``python -m drivers stream DEVICE --port PATH [--baud N]``: read a sensor and publish its messages on the bus.

The messages go onto the in-process bus under the topic map's names and are printed as JSON lines (topic, type,
time, fields); the pathfinder publishes its beam ranges and altitude besides its velocity, and ``--count`` counts
the messages of every topic. With ``--ros1`` they are also published on a ROS 1 graph (the project's pure-Python
transport, ROS_MASTER_URI or ``--master``) by a node named as SONIA's provider (provider_imu, provider_dvl,
provider_depth). Values beyond the plausibility limits (proc_control.limits: the sensors' specifications, or the
``limits:`` of ``--vehicle``) are not published; ``implausible`` in the final counters says how many.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time

from drivers.adapters import SensorDriver
from drivers.devices import DEVICES, jsonable
from drivers.links import (
    DVL_COMMAND_PORT,
    DVL_DATA_PORT,
    DVL_HOST,
    LinkError,
    SerialReader,
    TcpCommander,
    UdpReader,
)
from drivers.pathfinder import config_script
from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.limits import DEFAULT_LIMITS
from proc_control.messages import Bus, TopicMap, WallClock, default_types

STREAMABLE = ('vn100', 'pathfinder', 'depth')
NODE_NAMES = {'vn100': 'provider_imu', 'pathfinder': 'provider_dvl', 'depth': 'provider_depth'}


def _address(text: str, default_port: int) -> tuple[str, int]:
    host, _, port = text.rpartition(':')
    if not host:
        host, port = text, str(default_port)
    try:
        return host, int(port)
    except ValueError:
        raise CommandError(f'bad address {text!r} (HOST:PORT expected)') from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('device', choices=STREAMABLE, help=f'the sensor: {", ".join(STREAMABLE)}')
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument('--port', help='serial device (e.g. /dev/IMU)')
    src.add_argument('--udp', help=f'pathfinder only: listen for ensembles on HOST:PORT (SONIA: port {DVL_DATA_PORT})')
    parser.add_argument(
        '--udp-sender',
        default=None,
        metavar='HOST',
        help=f'with --udp: decode only datagrams from HOST, drop and count the others (default: the --tcp host, '
        f"else SONIA's DVL {DVL_HOST}; 'any' accepts every sender)",
    )
    parser.add_argument('--baud', type=int, default=115200, help='serial speed with --port (default 115200)')
    parser.add_argument(
        '--tcp', help=f'pathfinder only: command port HOST:PORT (SONIA: 192.168.0.32:{DVL_COMMAND_PORT})'
    )
    parser.add_argument('--configure', choices=('pd4', 'pd5'), help="send SONIA's configuration script first")
    parser.add_argument('--count', type=int, default=None, help='stop after this many messages')
    parser.add_argument('--duration', type=float, default=None, help='stop after this many seconds')
    parser.add_argument('--quiet', action='store_true', help='do not print the messages, only the final counters')
    parser.add_argument('--ros1', action='store_true', help='also publish on ROS 1 (ROS_MASTER_URI or --master)')
    parser.add_argument('--master', default=None, help='ROS master URI (default: ROS_MASTER_URI)')
    parser.add_argument('--node', default=None, help="ROS node name (default: SONIA's provider name)")
    parser.add_argument(
        '--vehicle',
        default=None,
        help="auv8, auv7 or a YAML path: its limits: bound the published values (default: the sensors' "
        'specifications, proc_control/limits.py)',
    )


def run(args: argparse.Namespace) -> int:
    # stderr: the link's state (port missing, lost, back); stdout stays the JSON lines
    logging.basicConfig(level=logging.INFO, format='%(asctime)s %(levelname)s %(name)s: %(message)s')
    device = DEVICES[args.device]
    if args.udp and args.device != 'pathfinder':
        raise CommandError('--udp is for the pathfinder DVL')
    if (args.tcp or args.configure) and args.device != 'pathfinder':
        raise CommandError('--tcp and --configure are for the pathfinder DVL')
    types = default_types()
    bus = Bus(types, WallClock())
    outputs = device.outputs(TopicMap.default())  # the pathfinder: velocity, then beam ranges and altitude
    (spec, build), *extras = outputs
    try:
        limits = load_vehicle(args.vehicle).limits if args.vehicle else DEFAULT_LIMITS
    except ConfigError as exc:
        raise CommandError(f'--vehicle: {exc}') from None
    driver = SensorDriver(
        bus, spec.name, spec.typename, build, [(s.name, s.typename, b) for s, b in extras], limits=limits
    )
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
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: done.set())  # docker stop / kill: stop cleanly
    reader: SerialReader | UdpReader
    if args.port:
        reader = SerialReader(args.port, device.decoder(), driver.handle, baud=args.baud)
    else:
        try:
            sender = args.udp_sender or (_address(args.tcp, DVL_COMMAND_PORT)[0] if args.tcp else DVL_HOST)
            sender = None if sender == 'any' else sender
            reader = UdpReader(_address(args.udp, DVL_DATA_PORT), device.decoder(), driver.handle, sender=sender)
        except LinkError as exc:
            raise CommandError(str(exc)) from None
    bridge = None
    try:
        if args.ros1:
            from proc_control.ros1 import Ros1Bridge  # only when asked: the transport is not needed otherwise

            node = args.node or NODE_NAMES[args.device]
            bridge = Ros1Bridge(bus, node, publish=[s for s, _ in outputs], master_uri=args.master)
            if not bridge.start(wait_master=2.0):
                print('drivers stream: ROS master not reachable yet; retrying in the background', file=sys.stderr)
        reader.start()
        if args.configure:
            _configure(args, reader)
        start = time.monotonic()
        while not done.is_set():
            if args.duration is not None and time.monotonic() - start >= args.duration:
                break
            done.wait(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        reader.close()
        if bridge is not None:
            bridge.close()
    stats = {**reader.stats(), 'published': driver.published, 'skipped': driver.skipped}
    stats['implausible'] = driver.implausible
    if driver.extra_published:
        stats['extra_published'] = driver.extra_published
    print(json.dumps(jsonable({'stats': stats})), file=sys.stderr)
    return 0


def _configure(args: argparse.Namespace, reader: SerialReader | UdpReader) -> None:
    script = config_script(4 if args.configure == 'pd4' else 5)
    if args.tcp:
        target = TcpCommander(_address(args.tcp, DVL_COMMAND_PORT))
        sent = target.send_script(script)
        target.close()
    elif isinstance(reader, SerialReader):
        reader.connected.wait(2.0)
        sent = sum(reader.write(c) for c in script)
    else:
        raise CommandError('--configure over UDP needs --tcp HOST:PORT (the DVL takes commands on TCP)')
    if sent != len(script):
        print(f'drivers stream: configuration sent {sent} of {len(script)} commands', file=sys.stderr)
