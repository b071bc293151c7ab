"""python -m proc_control analyze: thruster matrix, equilibria, linearisation, poles and ranks of seed §6.

Two operating points (``--at``, default both): ``trim`` (at rest at ``--depth``, level, with the trim thrust) and
``floating`` (the seed's own point, §6.1: the plant's floating equilibrium with zero thrust). ``--json`` keeps the
trim point's keys at the top level (when it is asked for) and gives the floating point as ``floating`` (null if the
vehicle sinks). ``--added-mass`` prints instead the strip-theory added-mass prior (seed §5.3,
proc_control.model.added_mass) from the file's hull envelope beside the file's added mass."""

from __future__ import annotations

import argparse

import numpy as np

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.model.analysis import ZERO_POLE_TOLERANCE, LinearPoint, floating_study, linear_study
from proc_control.model.vehicle import ModelError, VehicleModel

STATE_NAMES = ('x', 'y', 'z', 'φ', 'θ', 'ψ', 'u', 'v', 'w', 'p', 'q', 'r')
WRENCH_NAMES = ('Fx', 'Fy', 'Fz', 'Mx', 'My', 'Mz')
POINTS = ('trim', 'floating', 'both')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--vehicle', default='auv8', help="auv8, auv7, auv8_2021 (the seed's 2021 model) or a YAML path (default auv8)"
    )
    parser.add_argument('--profile', default=None, help='controller profile overlay (e.g. seed2021)')
    parser.add_argument('--depth', type=float, default=1.0, help='depth of the trim equilibrium in m (default 1)')
    parser.add_argument(
        '--at',
        choices=POINTS,
        default='both',
        help="operating point: trim (rest at --depth, trim thrust), floating (the seed's §6.1 point: floating "
        'equilibrium, zero thrust) or both (default)',
    )
    parser.add_argument(
        '--added-mass',
        action='store_true',
        help="print only the strip-theory added-mass prior (seed §5.3) from physics/hull beside the file's values",
    )
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _matrix(rows: np.ndarray, row_names: tuple[str, ...], col_names: list[str], fmt: str = '{:9.4f}') -> list[str]:
    lines = ['      ' + ''.join(f'{c:>9}' for c in col_names)]
    for name, row in zip(row_names, rows, strict=True):
        lines.append(f'{name:>5} ' + ''.join(fmt.format(v) for v in row))
    return lines


def _point_lines(point: LinearPoint, thrusters: list[str]) -> list[str]:
    """A, B, poles and ranks of one operating point, as the readable report prints them."""
    out = ['', 'A = ∂f/∂x of the Euler model:', *_matrix(point.A, STATE_NAMES, list(STATE_NAMES))]
    out += ['', 'B = ∂f/∂u:', *_matrix(point.B, STATE_NAMES, thrusters)]
    out += ['', f'Poles ({point.zero_poles} at zero, |λ| < {ZERO_POLE_TOLERANCE:g}):']
    out += [f'  {p.real:10.4f} {p.imag:+10.4f}j' for p in point.poles]
    stable = all(p.real < 0 for p in point.poles if abs(p) >= ZERO_POLE_TOLERANCE)
    out += [f'  others {"all" if stable else "NOT all"} in the left half-plane']
    out += [
        '',
        f'Controllability rank {point.controllability_rank} / 12, observability rank (C = I) '
        f'{point.observability_rank} / 12',
    ]
    return out


DOF_NAMES = ('surge', 'sway', 'heave', 'roll', 'pitch', 'yaw')
SNAME_NAMES = ('X_udot', 'Y_vdot', 'Z_wdot', 'K_pdot', 'M_qdot', 'N_rdot')


def _added_mass(args: argparse.Namespace) -> int:
    """``--added-mass``: the strip-theory prior beside the vehicle file's added mass."""
    from proc_control.model.added_mass import AddedMassError, added_mass_prior

    try:
        cfg = load_vehicle(args.vehicle, profile=args.profile)
        prior = added_mass_prior(cfg.physics)
    except (ConfigError, AddedMassError) as exc:
        raise CommandError(f'{args.vehicle}: {exc}') from None
    ph = cfg.physics
    file = np.asarray(ph.added_mass, dtype=float)
    hull = {'length': ph.hull_length, 'width': ph.hull_width, 'height': ph.sub_height}
    if args.json:
        print_json({
            'vehicle': cfg.source, 'hull_m': hull, 'rho': ph.rho, 'dof': list(DOF_NAMES),
            'strip_theory': [round(float(v), 6) for v in prior], 'vehicle_file': [float(v) for v in file],
        })  # fmt: skip
        return 0
    lines = [
        f'Added mass of {cfg.source} (SNAME sign, kg and kg·m²): strip theory (seed §5.3; Fossen 1994 §2.4.1) of an '
        f'elliptic-section hull {hull["length"]:g} × {hull["width"]:g} × {hull["height"]:g} m (length × width × '
        'height) beside the file',
        f'{"":16s}{"strip theory":>14s}{"vehicle file":>14s}{"ratio":>8s}',
    ]
    for dof, name, p, v in zip(DOF_NAMES, SNAME_NAMES, prior, file, strict=True):
        ratio = f'{p / v:8.2f}' if v != 0 else f'{"-":>8s}'
        lines.append(f'{dof:8s}{name:8s}{p:14.4f}{v:14.4f}{ratio}')
    print('\n'.join(lines))
    return 0


def run(args: argparse.Namespace) -> int:
    if getattr(args, 'added_mass', False):
        return _added_mass(args)
    at = getattr(args, 'at', 'both')
    try:
        cfg = load_vehicle(args.vehicle, profile=args.profile)
        model = VehicleModel.from_physics(cfg.physics)
        study = linear_study(model, depth=args.depth)
        floating = floating_study(model) if at in ('floating', 'both') else None
    except (ConfigError, ModelError) as exc:
        raise CommandError(str(exc)) from None
    if args.json:
        obj = study.to_dict()
        if at == 'floating':
            obj = {k: obj[k] for k in ('thruster_matrix', 'floating_equilibrium')}
        if at in ('floating', 'both'):
            obj['floating'] = None if floating is None else floating.to_dict()
        print_json(obj)
        return 0
    thrusters = [t.name for t in cfg.physics.thrusters]
    out = [f'Vehicle {cfg.name} ({cfg.source}): m = {model.m} kg, W = {model.W:.2f} N, B = {model.B:.2f} N']
    out += ['', 'Thruster matrix T (N, N·m per N of thrust):', *_matrix(study.thruster_matrix, WRENCH_NAMES, thrusters)]
    out += ['  (reaction on the hull of a positive thrust, body frame x forward, y starboard, z down: seed §4.14)']
    vertical = [(n, fz) for n, fz in zip(thrusters, study.thruster_matrix[2], strict=True) if abs(fz) > 0.5]
    if vertical:  # the sign that differs between the seed's §6.2 B and SONIA's later matrix (auv8.yaml comments)
        out += ['  positive thrust of the vertical thrusters: ' + ', '.join(
            f'{n} {"lifts" if fz < 0 else "pushes down"}' for n, fz in vertical)]  # fmt: skip
    if at in ('trim', 'both'):
        out += ['', f'== Trim point: at rest, level, {args.depth} m deep (constant volume); u (N) =']
        out += ['  ' + '  '.join(f'{n}={v:.3f}' for n, v in zip(thrusters, study.trim_thrust, strict=True))]
        out += _point_lines(
            LinearPoint(
                'trim',
                study.equilibrium,
                study.trim_thrust,
                np.zeros(12),
                study.A,
                study.B,
                study.poles,
                study.controllability_rank,
                study.observability_rank,
            ),
            thrusters,
        )
    if at in ('floating', 'both'):
        if floating is None:
            out += ['', '== Floating point (seed §6.1, zero thrust): none, the vehicle sinks (W ≥ B)']
        else:
            fe = floating.equilibrium
            out += [
                '',
                '== Floating point (seed §6.1): plant at rest with bounded buoyancy and zero thrust: '
                f'z = {fe[2]:.4f} m, φ = {fe[3]:.5f} rad, θ = {fe[4]:.5f} rad (x = y = ψ = 0, ν = 0, u = 0)',
                '  linearised with the constant-volume model, as the seed; its ẋ there (net B − W): '
                + ' '.join(f'{n}={v:.4f}' for n, v in zip(STATE_NAMES[6:], floating.residual[6:], strict=True)),
            ]
            out += _point_lines(floating, thrusters)
    print('\n'.join(out))
    return 0
