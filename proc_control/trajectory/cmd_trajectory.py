"""python -m proc_control trajectory WAYPOINTS.yaml --vehicle auv8 [--json]

WAYPOINTS.yaml:
    start: {position: [x, y, z], orientation: [roll, pitch, yaw]}     # degrees
    interpolation: 0                                                  # 0 pchip, 1 cubic spline, 2 fifth order
    waypoints:
      - {position: [x, y, z], orientation: [roll, pitch, yaw], frame: 0, speed: 0, fine: 0.0, rotation: true}
Exit 0 for a valid trajectory, 1 when the waypoints are refused (status code and message printed), 2 for an unusable
file or vehicle.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.model.kinematics import quat_from_euler
from proc_control.trajectory.generator import generate
from proc_control.trajectory.manager import feasible_limits
from proc_control.trajectory.status import TrajectoryError
from proc_control.trajectory.waypoint import Waypoint


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('waypoints', metavar='WAYPOINTS.yaml', help='start pose, interpolation and waypoints')
    parser.add_argument('--vehicle', default='auv8', help='shipped vehicle name or YAML path (default auv8)')
    parser.add_argument('--ts', type=float, default=None, help='sample time in s (default: the vehicle mpc.ts)')
    parser.add_argument('--json', action='store_true', help='print one JSON object on stdout')


def _vector(data: Any, key: str, where: str) -> list[float]:
    value = data.get(key, [0.0, 0.0, 0.0])
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise CommandError(f'{where}: {key} must be 3 numbers, got {value!r}') from None
    if len(out) != 3:
        raise CommandError(f'{where}: {key} must be 3 numbers, got {value!r}')
    return out


def load_request(path: Path) -> tuple[np.ndarray, np.ndarray, int, list[Waypoint]]:
    """WAYPOINTS.yaml -> (start position, start quaternion, interpolation, waypoints); CommandError if unusable."""
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise CommandError(f'{path}: no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CommandError(f'{path}: cannot read ({exc})') from None
    except yaml.YAMLError as exc:
        raise CommandError(f'{path}: not valid YAML ({getattr(exc, "problem", exc)})') from None
    if not isinstance(data, dict):
        raise CommandError(f'{path}: top level must be a mapping with start, interpolation and waypoints')
    start = data.get('start') or {}
    if not isinstance(start, dict):
        raise CommandError(f'{path}: start must be a mapping {{position, orientation}}')
    position = _vector(start, 'position', f'{path}: start')
    roll, pitch, yaw = (math.radians(v) for v in _vector(start, 'orientation', f'{path}: start'))
    interpolation = data.get('interpolation', 0)
    if isinstance(interpolation, bool) or not isinstance(interpolation, int):
        raise CommandError(f'{path}: interpolation must be an integer (0 pchip, 1 cubic spline, 2 fifth order)')
    raw = data.get('waypoints')
    if not isinstance(raw, list):
        raise CommandError(f'{path}: waypoints must be a list')
    try:
        waypoints = [Waypoint.from_mapping(w, f'{path}: waypoint {i}') for i, w in enumerate(raw)]
    except TrajectoryError as exc:
        raise CommandError(str(exc)) from None
    return np.array(position), quat_from_euler(roll, pitch, yaw), interpolation, waypoints


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_vehicle(args.vehicle)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    ts = cfg.mpc.ts if args.ts is None else args.ts
    if not (math.isfinite(ts) and ts > 0):
        raise CommandError(f'--ts must be positive, got {ts!r}')
    p0, q0, interpolation, waypoints = load_request(Path(args.waypoints))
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
