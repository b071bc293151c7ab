"""python -m proc_control trajectory WAYPOINTS.yaml --vehicle auv8 [--json]

WAYPOINTS.yaml: see :mod:`proc_control.trajectory.request` (the parser, shared with bag_tools replay).
Exit 0 for a valid trajectory, 1 when the waypoints are refused (status code and message printed), 2 for an unusable
file or vehicle.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.trajectory.generator import generate
from proc_control.trajectory.manager import feasible_limits
from proc_control.trajectory.request import WaypointFileError, load_request
from proc_control.trajectory.status import TrajectoryError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('waypoints', metavar='WAYPOINTS.yaml', help='start pose, interpolation and waypoints')
    parser.add_argument('--vehicle', default='auv8', help='shipped vehicle name or YAML path (default auv8)')
    parser.add_argument('--ts', type=float, default=None, help='sample time in s (default: the vehicle mpc.ts)')
    parser.add_argument('--json', action='store_true', help='print one JSON object on stdout')


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_vehicle(args.vehicle)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    ts = cfg.mpc.ts if args.ts is None else args.ts
    if not (math.isfinite(ts) and ts > 0):
        raise CommandError(f'--ts must be positive, got {ts!r}')
    try:
        p0, q0, interpolation, waypoints = load_request(Path(args.waypoints))
    except WaypointFileError as exc:
        raise CommandError(str(exc)) from None
    try:
        traj = generate(p0, q0, waypoints, interpolation, feasible_limits(cfg), ts)  # what the node follows
    except TrajectoryError as exc:
        if args.json:
            empty: list[Any] = []
            print_json(
                {
                    't': empty,
                    'position': empty,
                    'quaternion': empty,
                    'linear_velocity': empty,
                    'angular_velocity': empty,
                    'status': int(exc.status),
                    'message': str(exc),
                }
            )
        else:
            print(f'refused, status {int(exc.status)} ({exc.status.name.lower()}): {exc}', file=sys.stderr)
        return 1
    if args.json:
        print_json(
            {
                't': traj.t,
                'position': traj.position,
                'quaternion': traj.quaternion,
                'linear_velocity': traj.linear_velocity,
                'angular_velocity': traj.angular_velocity,
                'status': traj.status,
                'message': 'valid',
                'waypoint_index': traj.waypoint_index,
            }
        )
        return 0
    print(f'{len(waypoints)} waypoint(s), {len(traj.t)} samples at {ts:g} s, duration {traj.duration:.1f} s, status 0')
    for i, (pose, k) in enumerate(zip(traj.waypoints, traj.waypoint_index, strict=True)):
        x, y, z = pose.position
        print(f'  waypoint {i}: t = {traj.t[k]:7.1f} s  position = ({x:.3f}, {y:.3f}, {z:.3f}) m')
    return 0
