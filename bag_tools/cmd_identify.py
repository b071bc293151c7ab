"""``python -m bag_tools identify BAG... --vehicle auv8 --out identified.yaml [--report DIR] [--params ...] [--json]``

Estimates the hydrodynamic constants of the vehicle file from pool recordings (method: docs/identification.md,
maths: bag_tools.identify) and writes a vehicle overlay (``base: auv8`` plus the identified values) that
``--vehicle identified.yaml`` accepts everywhere. The last ``--holdout`` of the usable time is not used for the fit:
the one-step and open-loop velocity predictions of the vehicle file and of the identified file are scored on it
(NRMSE per DOF) and, with ``--report DIR``, plotted against the recording. Exit 0 when done, 2 when refused (a
recording without the topics, nothing usable, a bad option): one line saying what is missing.
"""

from __future__ import annotations

import argparse
import datetime as dt
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bag_tools.identify import (
    DEFAULT_GROUPS,
    DOF,
    GROUPS,
    Filtered,
    Identification,
    IdentificationError,
    estimate_delay,
    fit_quality,
    identify,
    smooth,
)
from bag_tools.identify_data import IdentifyError, Segment, held_average, read_usable, segments_of
from bag_tools.identify_oe import refine
from bag_tools.identify_static import choose, static_estimates
from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, VehicleConfig, load_vehicle
from proc_control.config.loader import SHIPPED_VEHICLES
from proc_control.model import VehicleModel
from proc_control.output import write_atomic


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bags', nargs='+', metavar='BAG', help='.bag or .mcap recordings (never modified)')
    parser.add_argument('--vehicle', default='auv8', help='auv8, auv7 or a YAML path: the priors and the known '
                        'rigid body (mass, inertia, rg, thrusters); default auv8')  # fmt: skip
    parser.add_argument('--out', required=True, metavar='YAML', help='the identified vehicle overlay to write')
    parser.add_argument('--report', metavar='DIR', help='write DIR/summary.json and fit-quality PNG plots')
    parser.add_argument(
        '--params',
        default=','.join(DEFAULT_GROUPS),
        help=f'comma-separated groups to estimate among {", ".join(GROUPS)} (default: %(default)s; thrust_scale: '
        'a scale per thruster, written to physics/thrust_scale where identified)',
    )
    parser.add_argument('--holdout', type=float, default=0.3, help='fraction of the usable time kept for scoring '
                        '(the last part; default %(default)s)')  # fmt: skip
    parser.add_argument('--rate', type=float, default=20.0, help='grid rate in Hz (default %(default)s: the DVL)')
    parser.add_argument('--window', type=float, default=1.0, help='Savitzky-Golay window in s (default %(default)s)')
    parser.add_argument('--voltage', type=float, default=None, help='battery voltage (V) for PWM -> thrust when '
                        'only PWM was recorded (default: the vehicle file power.voltage)')  # fmt: skip
    parser.add_argument('--min-depth', type=float, default=None, help='drop samples shallower than this (m); '
                        'default: keep the surface (the model has the bounded buoyancy)')  # fmt: skip
    parser.add_argument('--min-segment', type=float, default=3.0, help='shortest usable stretch in s (default '
                        '%(default)s)')  # fmt: skip
    parser.add_argument('--thrust-delay', default='auto', metavar='S|auto', help='time (s) from a recorded thrust '
                        'to the force on the hull (ESC, propeller); auto: the one that best explains the data, '
                        'searched in [-0.05, 0.25] s (default)')  # fmt: skip
    parser.add_argument(
        '--method',
        choices=('oe', 'ee'),
        default='oe',
        help='oe: equation error, then output '
        'error over windows (default); ee: equation error only (faster, biased in closed loop)',
    )
    parser.add_argument('--horizon', type=float, default=4.0, help='output-error window in s (default %(default)s)')
    parser.add_argument('--json', action='store_true', help='print the summary as one JSON object')


def _groups(text: str) -> tuple[str, ...]:
    groups = tuple(g.strip() for g in text.split(',') if g.strip())
    unknown = [g for g in groups if g not in GROUPS]
    if unknown or not groups:
        raise CommandError(f'--params: unknown group {unknown[0] if unknown else text!r} (known: {", ".join(GROUPS)})')
    return groups


def _delay_value(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise CommandError(f'--thrust-delay: expected seconds or auto, got {text!r}') from None
    if not -1.0 <= value <= 1.0:
        raise CommandError(f'--thrust-delay: expected a delay within [-1, 1] s, got {value:g}')
    return value


def split_holdout(segments: list[Segment], fraction: float) -> tuple[list[Segment], list[Segment]]:
    """(fit, held out): the last ``fraction`` of the total usable time is held out."""
    total = sum(s.duration for s in segments)
    target = (1.0 - fraction) * total
    fit: list[Segment] = []
    held: list[Segment] = []
    acc = 0.0
    for s in segments:
        if acc + s.duration <= target:
            fit.append(s)
        elif acc >= target:
            held.append(s)
        else:
            a, b = s.cut(float(s.t[0]) + target - acc)
            fit += [a] if a is not None else []
            held += [b] if b is not None else []
        acc += s.duration
    return fit, held


def _base_ref(vehicle: str) -> str:
    if vehicle.lower() in SHIPPED_VEHICLES:
        return vehicle.lower()
    return str(Path(vehicle).resolve())


def overlay_text(cfg: VehicleConfig, base: str, result: Identification, sources: list[str]) -> str:
    """The YAML overlay: base, name, identified physics; a comment per value with its standard error."""
    physics = result.physics_overlay(cfg.physics)
    lines = [
        f'# Identified by python -m bag_tools identify on {dt.datetime.now(dt.timezone.utc):%Y-%m-%d %H:%M} UTC',
        f'# from {", ".join(sources)}; method: docs/identification.md (equation error, Newey-West standard errors).',
        '# Each value: estimate (standard error). Not identifiable from these recordings (base value kept):',
    ]
    for e in result.estimates:
        if e.identified:
            how = '   static (at rest / holding)' if e.source == 'static' else ''
            lines.append(f'#   {e.name:<24} {e.value:.6g} ({e.se:.2g})   file: {e.prior:.6g}{how}')
        else:
            lines.append(f'#   {e.name:<24} KEPT {e.prior:.6g}: {e.note}')
    body = {'base': base, 'name': f'{cfg.name}-identified', 'physics': physics}
    return '\n'.join(lines) + '\n' + yaml.safe_dump(body, sort_keys=False, default_flow_style=None)


def _write_overlay(path: Path, text: str) -> VehicleConfig:
    """Check that the overlay loads (in the destination folder, so a relative base resolves), then write it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', dir=path.parent, delete=True, encoding='utf-8') as tmp:
        tmp.write(text)
        tmp.flush()
        try:
            load_vehicle(tmp.name)
        except ConfigError as exc:  # a bug: never write a file --vehicle would refuse
            raise CommandError(f'the identified overlay does not load ({exc}); nothing written') from None
    write_atomic(path, text)
    return load_vehicle(path)


def run(args: argparse.Namespace) -> int:
    groups = _groups(args.params)
    if not 0.0 < args.holdout < 0.9:
        raise CommandError(f'--holdout: expected a fraction in (0, 0.9), got {args.holdout:g}')
    if not args.rate > 0 or not args.window > 0:
        raise CommandError('--rate and --window must be positive')
    try:
        cfg = load_vehicle(args.vehicle)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    try:
        usable, dropped = read_usable(
            args.bags, cfg, min_duration=args.min_segment, voltage=args.voltage, min_depth=args.min_depth
        )
    except IdentifyError as exc:
        raise CommandError(str(exc)) from None
    recordings = [rec for rec, _ in usable]
    model = VehicleModel.from_physics(cfg.physics)

    def fit_part(delay: float) -> tuple[list[Segment], list[Segment], list[Filtered]]:
        fit, held = split_holdout(segments_of(usable, cfg, args.rate, delay), args.holdout)
        smoothed = (smooth(s, args.window, cfg.physics.sub_height) for s in fit)
        return fit, held, [f for f in smoothed if f is not None]

    curve: list[tuple[float, float]] = []
    if args.thrust_delay == 'auto':
        delay, curve = estimate_delay(lambda d: fit_part(d)[2], model, cfg.physics, groups)
    else:
        delay = _delay_value(args.thrust_delay)
    fit, held, filtered = fit_part(delay)
    segments = fit + held
    try:
        result = identify(model, cfg.physics, filtered, groups, [t.name for t in cfg.physics.thrusters])
    except IdentificationError as exc:
        raise CommandError(f'{", ".join(args.bags)}: {exc}') from None
    delay_se: float | None = None
    if args.method == 'oe':
        recs = {rec.source: rec for rec in recordings}

        def thrust_of(d: float) -> list[np.ndarray]:
            return [
                held_average(recs[s.source].thrust_t + d, recs[s.source].thrust, s.t + 0.5 / args.rate) for s in fit
            ]

        try:
            result, delay, delay_se = refine(
                model, cfg.physics, result, fit, thrust_of, delay, horizon=args.horizon,
                fit_delay=args.thrust_delay == 'auto',
            )  # fmt: skip
        except ValueError as exc:
            raise CommandError(f'{", ".join(args.bags)}: output error: {exc}') from None
    # the static estimates (seed §5.4) beside the fit's, from the fitted part; the smaller error goes in the file
    dynamic = {e.name: e.to_dict() for e in result.estimates}
    static = static_estimates(model, cfg.physics, fit, result)
    chosen = choose(result, static, cfg.physics)
    # scored as the controller will use the file: the thrust at its recorded time for both models
    held = split_holdout(segments_of(usable, cfg, args.rate, 0.0), args.holdout)[1]
    out = Path(args.out)
    identified = _write_overlay(out, overlay_text(cfg, _base_ref(args.vehicle), result, list(args.bags)))
    model_id = VehicleModel.from_physics(identified.physics)
    held = [s for s in held if s.t.size > 2]
    before = fit_quality(model, held) if held else None
    after = fit_quality(model_id, held) if held else None
    summary = _summary(args, cfg, result, segments, fit, held, dropped, recordings, before, after, out)
    summary['thrust_delay_s'] = round(delay, 4)
    summary['thrust_delay_se_s'] = None if delay_se is None else round(delay_se, 4)
    summary['method'] = result.extra.get('method', 'equation error')
    summary['thrust_delay_search'] = [{'delay_s': round(d, 3), 'misfit': c} for d, c in curve]
    summary['static'] = [
        {**st.to_dict(), 'dynamic': {k: dynamic[st.name][k] for k in ('value', 'se', 'identified')},
         'in_overlay': chosen.get(st.name, 'dynamic')}
        for st in static
    ]  # fmt: skip
    for key in ('disturbance_sd', 'consistency'):
        if key in result.extra:
            summary[key] = result.extra[key]
    if args.report:
        from bag_tools.identify_report import write_identify_report

        summary['plots'] = [p.name for p in write_identify_report(Path(args.report), summary, held, before, after)]
    if args.json:
        print_json(summary)
    else:
        print(format_summary(summary))
    return 0


def _quality(q: dict[str, Any] | None) -> dict[str, Any] | None:
    if q is None:
        return None
    return {key: dict(zip(DOF, q[key], strict=True)) for key in ('open_loop_nrmse', 'one_step_nrmse')}


def _summary(
    args: argparse.Namespace,
    cfg: VehicleConfig,
    result: Identification,
    segments: list[Segment],
    fit: list[Segment],
    held: list[Segment],
    dropped: list[Any],
    recordings: list[Any],
    before: dict[str, Any] | None,
    after: dict[str, Any] | None,
    out: Path,
) -> dict[str, Any]:
    return {
        'out': str(out),
        'vehicle': cfg.source,
        'bags': list(args.bags),
        'thrust_from': sorted({r.thrust_source for r in recordings}),
        'rejected_samples': [r.rejected for r in recordings],
        'segments': [
            {'source': s.source, 'start': round(float(s.t[0]), 3), 'end': round(float(s.t[-1]), 3)} for s in segments
        ],
        'fit_seconds': round(sum(s.duration for s in fit), 3),
        'holdout_seconds': round(sum(s.duration for s in held), 3),
        'dropped': [d.to_dict() for d in dropped],
        'estimates': [e.to_dict() for e in result.estimates],
        'not_identifiable': [e.name for e in result.estimates if not e.identified],
        'correlations': [{'a': a, 'b': b, 'r': round(r, 3)} for a, b, r in result.correlations],
        'condition_number': result.condition_number,
        'condition_number_identified': result.extra.get('condition_number_identified'),
        'residual_std': dict(zip(DOF, result.residual_std, strict=True)),
        'samples': result.samples,
        'fit_quality': {'vehicle_file': _quality(before), 'identified': _quality(after)},
    }


def format_summary(s: dict[str, Any]) -> str:
    lines = [
        f'identified: {s["out"]} (base {s["vehicle"]}; {s["fit_seconds"]:.1f} s fitted, '
        f'{s["holdout_seconds"]:.1f} s held out; thrust from {", ".join(s["thrust_from"])})',
        f'{"parameter":<24} {"vehicle file":>12} {"identified":>12} {"std error":>10}',
    ]
    for e in s['estimates']:
        if e['identified']:
            lines.append(f'{e["name"]:<24} {e["prior"]:12.5g} {e["value"]:12.5g} {e["se"]:10.2g}  {e["note"]}')
        else:
            lines.append(f'{e["name"]:<24} {e["prior"]:12.5g} {"kept":>12} {"":>10}  {e["note"]}')
    if s['correlations']:
        lines.append(
            'correlated estimates: ' + ', '.join(f'{c["a"]}~{c["b"]} ({c["r"]:+.2f})' for c in s['correlations'])
        )
    for st in s.get('static', []):
        d = st['dynamic']
        fit = f'{d["value"]:.6g} ({d["se"]:.2g})' if d['identified'] else 'not identifiable'
        lines.append(
            f'static {st["name"]}: {st["value"]:.6g} ({st["se"]:.2g}) from the {st["how"]}, {st["seconds"]:.0f} s; '
            f'fit {fit}; in the overlay: {st["in_overlay"]}'
        )
    fq = s['fit_quality']
    if fq['vehicle_file'] is not None:
        lines.append('held-out velocity NRMSE per DOF (vehicle file -> identified):')
        for kind in ('open_loop_nrmse', 'one_step_nrmse'):
            a, b = fq['vehicle_file'][kind], fq['identified'][kind]
            parts = [f'{d} {_num(a[d])}->{_num(b[d])}' for d in DOF]
            lines.append(f'  {kind.replace("_nrmse", "").replace("_", "-")}: ' + ', '.join(parts))
    for d in s['dropped']:
        lines.append(f'dropped {d["source"]} {d["start"]:.2f}-{d["end"]:.2f} s: {d["reason"]}')
    return '\n'.join(lines)


def _num(x: float | None) -> str:
    return '-' if x is None else f'{x:.3f}'
