"""``python -m drivers thrust-to-pwm --voltage 16 F1 ... F8``: T-200 PWM (µs) for eight thrusts (N)."""

from __future__ import annotations

import argparse

import numpy as np

from proc_control.actuation import T200, T200Error
from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('thrust', nargs='+', type=float, help='thrust per thruster, N (T1..T8)')
    parser.add_argument('--voltage', type=float, default=None, help="battery voltage, V (default: the vehicle's)")
    parser.add_argument('--vehicle', default='auv8', help='vehicle name or YAML path (PWM range, current limit)')
    parser.add_argument('--limit-current', action='store_true', help='scale the thrusts into the current budget')
    parser.add_argument('--json', action='store_true', help='one JSON object with PWM, currents and thrusts')


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_vehicle(args.vehicle)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    if len(args.thrust) != cfg.n_thrusters:
        raise CommandError(f'{cfg.name} has {cfg.n_thrusters} thrusters, got {len(args.thrust)} thrust values')
    try:
        t200 = T200.from_power(cfg.power, voltage=args.voltage)
    except T200Error as exc:
        raise CommandError(str(exc)) from None
    thrust = np.asarray(args.thrust, dtype=float)
    if not np.all(np.isfinite(thrust)):
        raise CommandError('thrust values must be finite numbers')
    if args.limit_current:
        thrust = t200.limit_current(thrust)
    pwm = t200.thrust_to_pwm(thrust)
    if args.json:
        amps = t200.current_at_pwm(pwm)
        print_json(
            {
                'voltage': t200.voltage,
                'pwm': pwm.tolist(),
                'thrust': thrust.tolist(),
                'thrust_at_pwm': t200.pwm_to_thrust(pwm).tolist(),
                'current_a': amps.tolist(),
                'total_current_a': float(amps.sum()),
                'current_limit_a': t200.current_limit,
            }
        )
    else:
        print(' '.join(str(p) for p in pwm.tolist()))
    return 0
