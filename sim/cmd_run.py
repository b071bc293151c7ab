"""``python -m sim run SCENARIO --vehicle auv8 --out DIR``: one closed-loop run, its bag, plots and metrics.

DIR receives ``<scenario>.bag`` (ROS 1 bag of every bus message: sensor inputs, /proc_nav/auv_states, references,
thrust and PWM, and the true state on /proc_simulation/true_state), ``metrics.json`` and the PNG figures of
sim.report. ``--json`` prints the metrics as one JSON object on stdout. ``--check`` exits with 1 when one of the
scenario's acceptance items fails.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from proc_control.cli_support import CommandError, print_json
from proc_control.config import ConfigError, load_vehicle
from proc_control.output import write_atomic
from sim.metrics import ERROR_METRICS

SUMMARY_KEYS = ('duration_s', *ERROR_METRICS, 'target_reached', 'target_reached_t', 'realtime_factor')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_scenario_arguments(parser, "simulated seconds (default: the scenario's)")


def add_scenario_arguments(parser: argparse.ArgumentParser, duration_help: str) -> None:
    """The options `sim run` and `sim hil` share; only what --duration counts differs."""
    from sim.scenario import shipped_scenarios

    parser.add_argument('scenario', help=f'shipped scenario ({", ".join(shipped_scenarios())}) or a scenario YAML')
    parser.add_argument('--vehicle', default='auv8', help='auv8, auv7 or a vehicle YAML (default auv8)')
    parser.add_argument('--profile', default=None, help='controller profile overlaid on the vehicle, e.g. seed2021')
    parser.add_argument('--out', required=True, type=Path, help='output folder (created if missing)')
    parser.add_argument('--seed', type=int, default=None, help="random seed (default: the scenario's)")
    parser.add_argument('--duration', type=float, default=None, help=duration_help)
    parser.add_argument('--no-disturbance', action='store_true', help='switch the disturbances off')
    parser.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='KEY=VALUE',
        help='override a scenario key (dotted path, YAML value), e.g. --set plant.physics.cdl.scale=0.8; repeatable '
        '(a campaign row gives the --set options that rerun it)',
    )
    parser.add_argument(
        '--overlay',
        action='append',
        default=[],
        metavar='FILE',
        help='a YAML mapping of scenario keys merged into the scenario before --set, e.g. a plant: section; a shipped '
        'name (sim/overlays: identification_truth, the hidden plant of issue 16) or a path; repeatable',
    )
    parser.add_argument('--no-plots', action='store_true', help='skip the PNG figures')
    parser.add_argument(
        '--plots',
        default=None,
        metavar='NAMES',
        help='draw only these figures, comma-separated (position, quaternion, thrust, path3d, errors, trajectory, '
        'euler, velocity, solve_time, pwm, disturbance_response; default: all those that apply, the open-loop set '
        'for a run without a reference)',
    )
    parser.add_argument('--json', action='store_true', help='print the metrics as one JSON object')
    parser.add_argument('--check', action='store_true', help='exit 1 when an acceptance item of the scenario fails')


def plot_names(args: argparse.Namespace) -> tuple[str, ...] | None:
    """--plots as checked figure names (None: the default set); a CommandError names an unknown one."""
    if getattr(args, 'plots', None) is None:
        return None
    from sim.report import ReportError, select_figures

    try:
        return select_figures(n.strip() for n in args.plots.split(',') if n.strip())
    except ReportError as exc:
        raise CommandError(f'--plots: {exc}') from None


def _write_json(path: Path, obj: Any) -> None:
    write_atomic(path, json.dumps(obj, indent=2, allow_nan=False) + '\n')


def run(args: argparse.Namespace) -> int:
    from sim.metrics import MetricsError
    from sim.scenario import ScenarioError, load_scenario, scenario_overrides

    try:
        cfg = load_vehicle(args.vehicle, profile=args.profile)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    try:
        scenario = load_scenario(args.scenario, scenario_overrides(args.overlay, args.set)).with_options(
            seed=args.seed, duration=args.duration, disturbances=False if args.no_disturbance else None
        )
    except ScenarioError as exc:
        raise CommandError(str(exc)) from None
    if args.seed is not None and args.seed < 0:
        raise CommandError(f'--seed must be >= 0, got {args.seed}')
    plot_names(args)  # an unknown figure fails before the run, not after it
    from sim.runner import scenario_problem

    problem = scenario_problem(cfg, scenario)
    if problem:
        raise CommandError(problem)
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CommandError(f'--out {out}: exists and is not a folder')
    out.mkdir(parents=True, exist_ok=True)

    from sim.disturbances import DisturbanceError
    from sim.loop import SimulationError
    from sim.noise import NoiseError
    from sim.plant import PlantError
    from sim.plant_effects import PlantSettingsError
    from sim.runner import run_scenario

    try:
        result = run_scenario(cfg, scenario, out / f'{scenario.name}.bag')
    except (SimulationError, MetricsError, DisturbanceError, NoiseError, PlantError, PlantSettingsError) as exc:
        raise CommandError(f'{scenario.name}: {exc}') from None
    return write_outputs(args, cfg, scenario, out, result)


def write_outputs(args: argparse.Namespace, cfg: Any, scenario: Any, out: Path, result: Any, extra: Any = None) -> int:
    """metrics.json, the figures and the summary (or --json) of a finished run; ``sim run`` and ``sim hil`` both.

    ``extra(metrics)`` prints what a kind of run adds to the summary. Returns the command's exit code."""
    from sim.metrics import Limits

    metrics = dict(result.metrics)
    metrics['profile'] = args.profile
    metrics['bag'] = str(result.bag) if result.bag else None
    if not args.no_plots:
        from sim.report import FigureLimits, write_plots

        plots = write_plots(
            result.log, out, scenario.name, Limits.from_mpc(cfg.mpc), cfg.mpc.ts, scenario, result.metrics,
            figures=plot_names(args), figure_limits=FigureLimits.from_config(cfg, scenario),
        )  # fmt: skip
        metrics['plots'] = [p.name for p in plots]
    _write_json(out / 'metrics.json', metrics)
    if args.json:
        print_json(metrics)
    else:
        _print_summary(metrics, out)
        if extra is not None:
            extra(metrics)
    if args.check and not metrics.get('accepted', True):
        return 1
    return 0


def _print_summary(metrics: dict[str, Any], out: Path) -> None:
    w = sys.stdout.write
    w(f'{metrics["scenario"]} ({metrics["vehicle"]}, seed {metrics["seed"]}, disturbances {metrics["disturbances"]})\n')
    na = set(metrics.get('not_applicable', ()))
    if na:
        w('  open loop (no reference): tracking metrics not applicable\n')
    for key in SUMMARY_KEYS:
        w(f'  {key:26s} {"n/a" if key in na else metrics.get(key)}\n')
    if na:
        for key in ('drift_m', 'max_tilt_deg', 'heading_change_deg'):
            w(f'  {key:26s} {metrics.get(key)}\n')
    w(f'  {"mpc_solve_ms":26s} {metrics["mpc_solve_ms"]}\n')
    if 'align_target' in metrics:
        a = metrics['align_target']
        w(f'  {"align target at the end":26s} {a["horizontal_distance_m"]} m horizontally, '
          f'{a["distance_m"]} m away, bearing error {a["bearing_error_deg"]} deg\n')  # fmt: skip
    for c in metrics.get('gate_crossings', []):
        w(f'  gate crossing {c["direction"]:8s} t={c["t"]:.1f} s offset {c["offset_m"]:+.3f} m inside={c["inside"]}\n')
    for key, check in metrics.get('acceptance', {}).items():
        w(f'  [{"pass" if check["passed"] else "FAIL"}] {key} = {check["value"]} (limit {check["threshold"]})\n')
    if 'safety_breaches' in metrics:
        breaches = metrics['safety_breaches']
        w(f'  scripted segments: {len(metrics["segments"])}, safety limits broken: {len(breaches)}\n')
        for b in breaches:
            w(f'  [SAFETY] {b}\n')
    w(f'  output: {out}\n')
