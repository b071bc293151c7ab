"""python -m proc_control run: the control process on an in-process bus or joined to a ROS 1 graph.

The command is the composition root: it picks the clock, the transport and (with --sim) the simulator's plant, and
hands the node a bus. The node itself never imports a transport, a driver or the simulator.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import logging
import os
import signal
import threading
import time
from types import ModuleType

from proc_control.cli_support import CommandError
from proc_control.config import ConfigError, load_vehicle, vehicle_from_environment
from proc_control.config.loader import (
    PARAMETER_PREFIX,
    PARAMETER_SERVER,
    VehicleConfig,
    changed_parameters,
    sonia_parameters,
)
from proc_control.health import ENV_PORT, HealthServer, health_port
from proc_control.messages import Bus, Executor, TopicMap, WallClock, default_types, parse_remap_args
from proc_control.messages.errors import MessageError
from proc_control.node import ControlNode, NodeOptions

LOG = logging.getLogger('proc_control')
LOG_LEVELS = ('DEBUG', 'INFO', 'WARNING', 'ERROR', 'CRITICAL')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--vehicle',
        default=None,
        help='auv8, auv7 or a YAML path (default: from AUV/LOCAL_AUV as sonia-deploy, else auv8)',
    )
    parser.add_argument('--profile', default=None, help='controller profile overlay, e.g. seed2021')
    parser.add_argument(
        '--transport',
        choices=('inproc', 'ros1'),
        default='inproc',
        help='inproc: the in-process bus only (default); ros1: join the ROS 1 graph at ROS_MASTER_URI as proc_control',
    )
    parser.add_argument(
        '--sim',
        metavar='SCENARIO',
        default=None,
        help=f"the simulator's plant replaces the sensors: a shipped scenario ({_scenario_names()}) or a scenario "
        'YAML; with --transport ros1 its IMU, DVL, depth and true state are published on their SONIA topics',
    )
    parser.add_argument('--seed', type=int, default=None, help="simulator seed (with --sim; default: the scenario's)")
    parser.add_argument(
        '--state-from',
        choices=('sensors', 'odometry'),
        default='sensors',
        help='sensors: estimate the state from IMU, DVL and depth (default); '
        'odometry: take the whole state from /proc_navigation/odom',
    )
    parser.add_argument('--duration', type=float, default=None, help='stop after this many seconds')
    parser.add_argument('--health-port', type=int, default=None, help='local health endpoint port (0: off)')
    parser.add_argument('--unity-bridge', action='store_true', help='publish /pos_rot for Unity')
    parser.add_argument(
        '--gazebo-bridge',
        action='store_true',
        help='publish /gazebo/set_model_state (pose in ENU with a z-up body, twist in the world frame)',
    )
    parser.add_argument(
        '--log-level',
        type=str.upper,
        choices=LOG_LEVELS,
        default='INFO',
        help='log threshold (case-insensitive): %(choices)s; default %(default)s',
    )
    parser.add_argument('ros_args', nargs='*', help='ROS arguments: __name:=NAME, /from:=/to remappings')


def _scenario_names() -> str:
    """The simulator's shipped scenarios, for --help (the simulator is optional here, as in _attach_sim)."""
    try:
        return ', '.join(importlib.import_module('sim.scenario').shipped_scenarios())
    except ModuleNotFoundError:
        return 'none: the simulator is not installed'


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(), format='%(asctime)s %(levelname)s %(name)s: %(message)s')
    types = default_types()
    bus = Bus(types, WallClock())
    try:
        args.vehicle = args.vehicle or vehicle_from_environment(os.environ)
        cfg = load_vehicle(args.vehicle, args.profile)
        topics = TopicMap.default().remapped(cfg.topics)
        if args.transport == 'inproc':  # with ros1 the bridge applies ROS remappings on the graph side
            topics = topics.remapped(parse_remap_args([a for a in args.ros_args if not a.startswith('__')]))
    except (ConfigError, MessageError) as exc:
        raise CommandError(str(exc)) from None
    if cfg.name == 'auv8_2021' and not args.sim:
        LOG.warning('vehicle auv8_2021 is the seed\'s 2021 model (vertical thrusters T5-T8 of the opposite sign to '
                    'the AUV8 wiring): for the study and the simulator, not for the vehicle')  # fmt: skip
    closers = []
    node_name = 'proc_control'
    stop = threading.Event()
    node: ControlNode | None = None
    running: list[VehicleConfig] = []  # the configuration the node runs with, once known (parameter changes)
    where = ''  # where the effective parameters were shared, for the start line
    try:
        # local resources first: a start-up that fails here has told the ROS master nothing
        server = _bind_health(args.health_port, lambda: node.health() if node else _starting())
        if server is not None:
            closers.append(server.close)
        if args.transport == 'ros1':
            from proc_control.ros1 import LocalAddressError, Ros1Bridge, control_topics

            publish, subscribe = control_topics(topics)
            if args.sim:  # the simulator's sensors and true state go out on ROS 1 (rosbag record -a holds them)
                emitted = _sim_module().EMITTED_TOPICS
                subscribe = [s for s in subscribe if s.key not in emitted]
                publish += [topics[k] for k in emitted if all(s.key != k for s in publish)]

            def on_shutdown(reason: str) -> None:
                LOG.warning('ROS shutdown request: %s', reason)
                stop.set()

            bridge = Ros1Bridge(
                bus,
                node_name,
                publish,
                subscribe,
                argv=args.ros_args,
                # rosnode kill, or another node taking our name: stop rather than run on off the graph
                on_shutdown=on_shutdown,
                on_param=lambda key, _value: _parameter_changed(key, args, running, bridge, topics),
            )
            closers.append(bridge.close)
            try:
                bridge.start(wait_master=0.0)
            except LocalAddressError as exc:
                raise CommandError(str(exc)) from None
            node_name = bridge.node.name.lstrip('/')
            logging.getLogger('proc_control').addHandler(bridge.rosout_handler())
            overrides = bridge.parameters()
            if overrides:
                LOG.info('vehicle parameters from the parameter server: %d values under /proc_control', len(overrides))
                try:
                    cfg = load_vehicle(args.vehicle, args.profile, overrides, PARAMETER_SERVER)
                except ConfigError as exc:  # an unknown key already names the parameter server; a bad value not
                    text = str(exc)
                    raise CommandError(
                        text if text.startswith(PARAMETER_SERVER) else f'{PARAMETER_SERVER}: {text}'
                    ) from None
        if args.transport == 'ros1':
            from proc_control.ros1 import Ros1Error, SharedParameters

            running.append(cfg)
            shared = SharedParameters(bridge.node.master, sonia_parameters(cfg))
            try:
                shared.share(bridge.node.uri)
                closers.append(shared.withdraw)
                where = f', parameters on {shared.namespace}'
            except Ros1Error as exc:  # the master is down: the node runs (and retries registering) regardless
                LOG.warning('effective parameters not shared on the parameter server: %s', exc)
        node = ControlNode(
            cfg,
            bus,
            topics,
            NodeOptions(
                state_from=args.state_from,
                unity_bridge=args.unity_bridge,
                gazebo_bridge=args.gazebo_bridge,
                node_name=node_name,
            ),
        )
        closers.append(node.close)
        if args.transport == 'ros1':
            bridge.on_refused = node.input_refused  # a second publisher on a sensor topic: health says so
            # while the control step is late, every ROS input is held to 10 % of the interpreter (ros1.duty)
            bridge.guard.follow(node.watchdog.since_last, cfg.mpc.ts)
        if args.sim:
            closers.append(_attach_sim(cfg, bus, args.sim, args.seed))
        if server is not None:
            server.start()
            LOG.info('health on 127.0.0.1:%d', server.port)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        if args.duration is not None:
            timer = threading.Timer(args.duration, stop.set)
            timer.daemon = True  # a signal must not wait for it
            timer.start()
        LOG.info('%s running: vehicle %s, transport %s%s', node_name, cfg.name, args.transport, where)
        started = time.monotonic()
        Executor(bus).spin(stop)
        LOG.info('%s stopped after %.1f s', node_name, time.monotonic() - started)
    finally:
        for close in reversed(closers):
            try:
                close()
            except Exception:
                LOG.exception('error while shutting down')
    return 0


def _starting() -> dict[str, object]:
    """The health report before the node exists (docs/status.md: no report)."""
    return {'healthy': False, 'error': 'the control process is starting'}


def _parameter_changed(key: str, args: argparse.Namespace, running: list[VehicleConfig], bridge, topics) -> None:
    """A /proc_control parameter changed on the server: the node read them at start; say what a restart would do."""
    if not running:
        return
    key = key.rstrip('/')
    try:
        new = load_vehicle(args.vehicle, args.profile, bridge.parameters(), PARAMETER_SERVER)
    except ConfigError as exc:
        LOG.warning('parameter %s changed: the next start would refuse it: %s', key, exc)
        return
    changes = changed_parameters(running[0], new)
    if not changes:
        LOG.debug('parameter %s set to the value the node runs with', key)
    for name, old, value in changes:
        hint = ''
        if name.startswith('mpc/gains/'):
            hint = f'; gains change at run time on {topics["set_mpc_gains"].name} (sonia_common/MpcGains)'
        LOG.warning(
            'parameter %s%s changed to %r (running with %r): takes effect at restart%s',
            PARAMETER_PREFIX,
            name,
            value,
            old,
            hint,
        )


def _bind_health(option: int | None, report) -> HealthServer | None:
    """The health endpoint's socket, bound (not yet serving), or None when turned off."""
    try:
        port = health_port(option)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if not port:
        return None
    try:
        return HealthServer(report, port)
    except OSError as exc:
        where = '--health-port' if option is not None else f'--health-port (or {ENV_PORT})'
        if exc.errno == errno.EADDRINUSE:
            raise CommandError(
                f'health port {port} is already in use (another proc_control running?): '
                f'choose a free port with {where}, or 0 to turn the endpoint off'
            ) from None
        raise CommandError(f'health port {port}: {exc.strerror or exc}; set another with {where}') from None


def _sim_module() -> ModuleType:
    try:
        return importlib.import_module('sim.live')
    except ModuleNotFoundError:
        raise CommandError('--sim: the simulator has no live mode (sim.live) yet') from None


def _attach_sim(cfg, bus: Bus, scenario: str, seed: int | None):
    """The simulator's plant on the bus, in wall time (the sim package provides ``attach_live``)."""
    live = _sim_module()
    try:
        return live.attach_live(cfg, bus, scenario, seed)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        raise CommandError(f'--sim {scenario}: {exc}') from None
