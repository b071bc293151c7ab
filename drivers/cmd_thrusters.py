"""``python -m drivers thrusters --port /dev/RS485``: the thruster provider, thruster PWM -> RS-485 frames.

Subscribes to the thruster PWM topic (topic map key ``thruster_pwm``, std_msgs/UInt16MultiArray, eight values in
µs) and writes SONIA's RS-485 PWM frame (cmd CMD_PWM, eight big-endian u16) to the serial port, addressed to the
vehicle's board (``power.rs485_slave`` of the vehicle YAML: 8 = power management on AUV8, 5 = ESC on AUV7). The
SendRS485Msg of every frame is published on topic key ``rs485_tx`` as well (as SONIA's provider hands it to
interface_rs485). With ``--ros1`` the PWM comes from a ROS 1 graph (ROS_MASTER_URI or ``--master``) and the
SendRS485Msg goes out on it, from a node named as SONIA's provider (provider_thruster); this command then owns
/dev/RS485, so SONIA's interface_rs485 must not run beside it. Without ``--ros1`` the PWM comes from the
in-process bus (:class:`drivers.thrusters.ThrusterProvider` embedded in a process that publishes it, as the
HIL bench does).

The link is :class:`drivers.links.SerialReader` (reopened when the port is lost; a write while it is down is
counted as failed, never raised) and the conversion is :class:`drivers.adapters.ThrusterBridge` (out-of-range PWM
clipped to the vehicle's pwm_min/pwm_max and counted, a message without eight values refused and counted).

On exit (SIGINT, SIGTERM from ``docker stop``, ``--duration``) one neutral frame (every thruster at
``power.pwm_neutral``, 0 N) is sent before the port closes: the board and the ESCs keep the last PWM they were
given, so a provider that stopped without it would leave the thrusters turning at their last command. The ROS
link is closed first, so no late command can follow the neutral frame. (A SIGKILL cannot be caught: nothing is sent.)

Without ``--vehicle`` the vehicle comes from AUV=AUV8|AUV7|LOCAL (LOCAL: LOCAL_AUV, default AUV8), as
docker/entrypoint.sh selects it. The counters (sent, failed, clipped, refused, and the link's) are printed as one
JSON object on stderr at the end; the SendRS485Msg of each frame as a JSON line on stdout unless ``--quiet``.
Exit code 0, or 1 when the neutral frame could not be written (the port was down at the end).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from typing import Any

from drivers.devices import jsonable
from drivers.thrusters import NODE_NAME, ThrusterProvider
from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle, vehicle_from_environment
from proc_control.messages import Bus, MessageError, TopicMap, WallClock, default_types


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--port', required=True, help='RS-485 serial device (SONIA: /dev/RS485)')
    parser.add_argument('--baud', type=int, default=115200, help='serial speed (default 115200)')
    parser.add_argument(
        '--vehicle', default=None, help='auv8, auv7 or a YAML path (default: from AUV / LOCAL_AUV, else auv8)'
    )
    parser.add_argument('--duration', type=float, default=None, help='stop after this many seconds')
    parser.add_argument('--quiet', action='store_true', help='do not print the frames, only the final counters')
    parser.add_argument('--ros1', action='store_true', help='take the PWM from ROS 1 (ROS_MASTER_URI or --master)')
    parser.add_argument('--master', default=None, help='ROS master URI (default: ROS_MASTER_URI)')
    parser.add_argument('--node', default=NODE_NAME, help=f'ROS node name (default: {NODE_NAME})')


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and args.duration < 0:
        raise CommandError(f'--duration must be >= 0, got {args.duration:g}')
    try:
        cfg = load_vehicle(args.vehicle or vehicle_from_environment(os.environ))
        topics = TopicMap.default().remapped(cfg.topics)
    except (ConfigError, MessageError) as exc:
        raise CommandError(str(exc)) from None
    bus = Bus(default_types(), WallClock())
    if not args.quiet:
        bus.add_tap(_printer(topics.name('rs485_tx')))
    done = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):  # docker stop, Ctrl-C: leave the loop, then the neutral frame
            previous[sig] = signal.signal(sig, lambda *_: done.set())
    provider = ThrusterProvider(bus, cfg, topics, args.port, baud=args.baud)
    if not provider.start(connect_wait=0.5):
        print(f'drivers thrusters: {args.port} not open yet; retrying in the background', file=sys.stderr)
    bridge = None
    try:
        if args.ros1:
            bridge = _ros1(bus, topics, args)
        provider.serve(done, args.duration)
    finally:
        if bridge is not None:
            bridge.close()  # first: no command may arrive after the neutral frame
        provider.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    stats = provider.stats()
    if not stats['neutral_sent']:
        print(f'drivers thrusters: the neutral frame could not be written to {args.port}', file=sys.stderr)
    print(json.dumps(jsonable({'stats': stats})), file=sys.stderr)
    return 0 if stats['neutral_sent'] else 1


def _ros1(bus: Bus, topics: TopicMap, args: argparse.Namespace) -> Any:
    from proc_control.ros1 import Ros1Bridge, Ros1Error  # only when asked: the transport is not needed otherwise

    try:
        bridge = Ros1Bridge(
            bus, args.node, publish=[topics['rs485_tx']], subscribe=[topics['thruster_pwm']], master_uri=args.master
        )
        registered = bridge.start(wait_master=2.0)
    except Ros1Error as exc:
        raise CommandError(f'ROS 1: {exc}') from None
    if not registered:
        print('drivers thrusters: ROS master not reachable yet; retrying in the background', file=sys.stderr)
    return bridge


def _printer(topic: str) -> Any:
    def tap(env: Any) -> None:
        if env.topic == topic:
            print_json({'topic': env.topic, 'type': env.typename, 't': env.t, 'msg': jsonable(env.msg)})

    return tap
