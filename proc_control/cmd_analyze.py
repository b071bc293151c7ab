"""python -m proc_control analyze: thruster matrix, trim, linearisation, poles and ranks of seed §6."""

from __future__ import annotations

import argparse

import numpy as np

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.model.analysis import ZERO_POLE_TOLERANCE, linear_study
from proc_control.model.vehicle import ModelError, VehicleModel

STATE_NAMES = ('x', 'y', 'z', 'φ', 'θ', 'ψ', 'u', 'v', 'w', 'p', 'q', 'r')
WRENCH_NAMES = ('Fx', 'Fy', 'Fz', 'Mx', 'My', 'Mz')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--vehicle', default='auv8', help='auv8, auv7 or a YAML path (default auv8)')
    parser.add_argument('--profile', default=None, help='controller profile overlay (e.g. seed2021)')
    parser.add_argument('--depth', type=float, default=1.0, help='depth of the trim equilibrium in m (default 1)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _matrix(rows: np.ndarray, row_names: tuple[str, ...], col_names: list[str], fmt: str = '{:9.4f}') -> list[str]:
    lines = ['      ' + ''.join(f'{c:>9}' for c in col_names)]
    for name, row in zip(row_names, rows, strict=True):
        lines.append(f'{name:>5} ' + ''.join(fmt.format(v) for v in row))
    return lines


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_vehicle(args.vehicle, profile=args.profile)
        model = VehicleModel.from_physics(cfg.physics)
        study = linear_study(model, depth=args.depth)
    except (ConfigError, ModelError) as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        print_json(study.to_dict())
        return 0
    thrusters = [t.name for t in cfg.physics.thrusters]
    out = [f'Vehicle {cfg.name} ({cfg.source}): m = {model.m} kg, W = {model.W:.2f} N, B = {model.B:.2f} N']
    out += ['', 'Thruster matrix T (N, N·m per N of thrust):', *_matrix(study.thruster_matrix, WRENCH_NAMES, thrusters)]
    out += ['', f'Trim at rest, level, {args.depth} m deep (constant volume): u (N) =']
    out += ['  ' + '  '.join(f'{n}={v:.3f}' for n, v in zip(thrusters, study.trim_thrust, strict=True))]
    out += ['', 'A = ∂f/∂x of the Euler model at the trim:', *_matrix(study.A, STATE_NAMES, list(STATE_NAMES))]
    out += ['', 'B = ∂f/∂u:', *_matrix(study.B, STATE_NAMES, thrusters)]
    out += ['', f'Poles ({study.zero_poles} at zero, |λ| < {ZERO_POLE_TOLERANCE:g}):']
    out += [f'  {p.real:10.4f} {p.imag:+10.4f}j' for p in study.poles]
    stable = all(p.real < 0 for p in study.poles if abs(p) >= ZERO_POLE_TOLERANCE)
    out += [f'  others {"all" if stable else "NOT all"} in the left half-plane']
    out += [
        '',
        f'Controllability rank {study.controllability_rank} / 12, observability rank (C = I) '
        f'{study.observability_rank} / 12',
    ]
    if study.floating_equilibrium is None:
        out += ['', 'Floating equilibrium (plant, zero thrust): none, the vehicle sinks']
    else:
        fe = study.floating_equilibrium
        out += [
            '',
            f'Floating equilibrium (plant, bounded buoyancy, zero thrust): z = {fe[2]:.4f} m, '
            f'φ = {fe[3]:.4f} rad, θ = {fe[4]:.4f} rad',
        ]
    print('\n'.join(out))
    return 0
