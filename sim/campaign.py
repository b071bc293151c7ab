"""Campaigns: scenarios × plant variants × seeds, each run alone reproducible, on Dask (bag_tools.batch).

A campaign file (YAML)::

    name: robustness
    vehicle: auv8                 # shipped name or path (a path must exist on every worker)
    profile: null                 # controller profile overlaid on the vehicle
    scenarios: [simulation1, station_keeping]   # shipped names or paths (relative to the campaign file)
    seeds: [1, 2]                 # or {count: 3, start: 1}; {count: 1, start: 1, per_variant: true}: each
                                  # variant its own seeds (variant i: start + i*count ...)
    set: {duration: 20.0}         # overlay on every run (dotted keys allowed)
    variants:                     # ONE of grid / random / list (none: the scenario as it is)
      grid: {plant.physics.cdl.scale: [0.8, 1.0, 1.2]}          # cartesian product of the value lists
      random:                                                    # seeded draws, per variant
        count: 50
        seed: 15
        nominal: true             # variant 0 is the unchanged plant
        parameters:
          plant.physics.cdl.scale: {uniform: [0.7, 1.3]}
          plant.physics.rb.offset: {uniform: [[-0.005, -0.005, -0.005], [0.005, 0.005, 0.005]]}
          plant.sensors.dvl.latency: {normal: [0.05, 0.02], clip: [0.0, 0.1]}
          plant.thrusters.pwm: {choice: [true, false]}
      list: [{name: nominal, set: {}}, {name: soft, set: {plant.physics.cdl.scale: 0.7}}]
    acceptance:                   # per scenario, over its runs: STAT <= threshold (p50, p95, p99, max, mean)
      final_position_error_m: {p95: 0.05}
      max_thrust_violation_n: {max: 0.0}
    worst: {by: final_position_error_m, count: 5}

A variant is an overlay deep-merged into the scenario's mapping (sim.scenario.apply_overlay) after the campaign's
``set``, then validated by the scenario loader like any scenario, before anything runs. Random draws come from
``numpy.random.default_rng([seed, variant])`` (a variant's values do not depend on the count) and are rounded to
6 significant digits, so the rerun command carries exactly the values that ran. Every run's row holds the
scenario, the variant's parameters, the seed and the one ``python -m sim run ... --set KEY=VALUE`` command that
reruns it. Acceptance is checked per scenario; ``failed_runs`` (runs that raised, were lost or produced a
non-finite metric) must be zero.
"""

from __future__ import annotations

import io
import itertools
import json
import math
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from bag_tools.batch import Job
from proc_control.config.loader import read_yaml_mapping
from proc_control.output import jsonable
from sim.metrics import RUN_METRICS
from sim.scenario import ScenarioError, apply_overlay, parse_scenario, scenario_mapping, shipped_scenarios

# Deterministic per-run metrics (identical for the same run on any worker) and the wall-clock ones.
METRIC_COLUMNS = (*RUN_METRICS, 'accepted', 'samples', 'thrust_commands', 'non_finite')
TIMING_COLUMNS = ('wall_s', 'realtime_factor', 'mpc_solve_p99_ms')
STATS = ('p50', 'p95', 'p99', 'max', 'mean')
DEFAULT_STATS_METRICS = (
    'rms_position_error_m',
    'final_position_error_m',
    'max_position_error_m',
    'rms_attitude_error_deg',
    'final_attitude_error_deg',
    'max_thrust_violation_n',
)
LOG_DECIMATION = 5  # truth kept every 5th plant-truth sample in log.npz (50 Hz -> 10 Hz): figures, not metrics


class CampaignError(ValueError):
    """A campaign file is missing, malformed or one of its runs would not be a valid scenario."""


@dataclass(frozen=True)
class Variant:
    """One plant or controller variant of a campaign: its index, name and flat overlay of settings."""

    index: int
    name: str
    overlay: Mapping[str, Any]  # dotted key -> value (flat)


@dataclass(frozen=True)
class Campaign:
    """A campaign file, validated: scenarios x variants x seeds, the acceptance thresholds and the report's choices."""

    name: str
    source: str
    description: str
    vehicle: str
    profile: str | None
    scenarios: tuple[str, ...]  # shipped names or resolved paths
    seeds: tuple[int, ...]  # of variant 0; see seeds_of
    common: Mapping[str, Any]  # flat overlay of every run
    variants: tuple[Variant, ...]
    variant_kind: str  # none, grid, random, list
    parameters: tuple[str, ...]  # dotted keys the variants set
    acceptance: Mapping[str, Mapping[str, float]]  # metric -> {stat: threshold}
    worst_by: str
    worst_count: int
    stats_metrics: tuple[str, ...] = DEFAULT_STATS_METRICS
    raw: Mapping[str, Any] = field(default_factory=dict)
    seeds_per_variant: bool = False

    def seeds_of(self, variant: Variant) -> tuple[int, ...]:
        """The seeds a variant runs with: the same for all, or (per_variant) a block of its own."""
        if not self.seeds_per_variant:
            return self.seeds
        n = len(self.seeds)
        return tuple(s + variant.index * n for s in self.seeds)


# -- helpers ------------------------------------------------------------------------------------------------
def flatten(mapping: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested mapping -> dotted leaves (lists and scalars are leaves; an empty mapping is dropped)."""
    out: dict[str, Any] = {}
    for key, value in mapping.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, f'{name}.'))
        else:
            out[name] = value
    return out


def _round(value: float) -> float:
    return float(f'{value:.6g}')


def _fail(source: str, key: str, problem: str) -> CampaignError:
    return CampaignError(f'{source}: {key}: {problem}')


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _bounds(source: str, key: str, spec: Any, n: int = 2) -> list[Any]:
    if not isinstance(spec, list) or len(spec) != n:
        raise _fail(source, key, f'expected [{", ".join("ab"[:n])}] (numbers or equal-length lists), got {spec!r}')
    a, b = spec
    if _number(a) and _number(b):
        return [float(a), float(b)]
    if (
        isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and a
        and all(_number(v) for v in [*a, *b])
    ):  # fmt: skip
        return [np.array(a, dtype=float), np.array(b, dtype=float)]
    raise _fail(source, key, f'expected two numbers or two lists of numbers of the same length, got {spec!r}')


# -- parameter distributions --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Distribution:
    """How one campaign parameter is drawn: uniform, normal, a choice or fixed, optionally clipped."""

    key: str
    kind: str  # uniform, normal, choice, fixed
    args: tuple[Any, ...]
    clip: tuple[Any, Any] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == 'fixed':
            return self.args[0]
        if self.kind == 'choice':
            return self.args[int(rng.integers(len(self.args)))]
        a, b = self.args
        shape = np.shape(a)
        v = rng.uniform(a, b, size=shape) if self.kind == 'uniform' else rng.normal(a, b, size=shape)
        if self.clip is not None:
            v = np.clip(v, self.clip[0], self.clip[1])
        if shape:
            return [_round(float(x)) for x in np.ravel(v)]
        return _round(float(v))


def parse_distribution(source: str, key: str, spec: Any) -> Distribution:
    where = f'variants.random.parameters.{key}'
    if not isinstance(spec, Mapping):
        return Distribution(key, 'fixed', (spec,))
    kinds = [k for k in ('uniform', 'normal', 'choice') if k in spec]
    extra = sorted(set(spec) - {'uniform', 'normal', 'choice', 'clip'})
    if len(kinds) != 1 or extra:
        raise _fail(source, where, 'expected exactly one of uniform: [lo, hi], normal: [mean, sd], choice: [...]'
                    f' (and optionally clip: [lo, hi]), got {dict(spec)!r}')  # fmt: skip
    kind = kinds[0]
    if kind == 'choice':
        values = spec['choice']
        if not isinstance(values, list) or not values:
            raise _fail(source, f'{where}.choice', f'expected a non-empty list, got {values!r}')
        if 'clip' in spec:
            raise _fail(source, f'{where}.clip', 'does not apply to choice')
        return Distribution(key, 'choice', tuple(values))
    a, b = _bounds(source, f'{where}.{kind}', spec[kind])
    if kind == 'uniform' and np.any(np.asarray(a) > np.asarray(b)):
        raise _fail(source, f'{where}.uniform', f'lower bound above upper bound: {spec[kind]!r}')
    if kind == 'normal' and np.any(np.asarray(b) < 0):
        raise _fail(source, f'{where}.normal', f'standard deviation must be >= 0: {spec[kind]!r}')
    clip = None
    if 'clip' in spec:
        lo, hi = _bounds(source, f'{where}.clip', spec['clip'])
        if np.shape(lo) not in ((), np.shape(a)):
            raise _fail(source, f'{where}.clip', 'bounds must have the shape of the parameter')
        clip = (lo, hi)
    if np.shape(a) != np.shape(b):
        raise _fail(source, f'{where}.{kind}', 'both bounds must have the same shape')
    return Distribution(key, kind, (a, b), clip)


# -- the campaign file --------------------------------------------------------------------------------------
KNOWN_KEYS = {'name', 'description', 'vehicle', 'profile', 'scenarios', 'seeds', 'set', 'variants', 'acceptance',
              'worst', 'stats'}  # fmt: skip


def load_campaign(path: str | Path) -> Campaign:
    path = Path(path)
    data = read_yaml_mapping(path, str(path), CampaignError)
    return parse_campaign(data, str(path), base=path.parent)


def parse_campaign(data: Mapping[str, Any], source: str = '<campaign>', base: Path | None = None) -> Campaign:
    """Validate a campaign mapping and every scenario × variant it makes (the scenario loader's checks)."""
    extra = sorted(str(k) for k in data if k not in KNOWN_KEYS)
    if extra:
        raise _fail(source, extra[0], f'unknown key (known: {", ".join(sorted(KNOWN_KEYS))})')
    name = data.get('name', Path(source).stem if not source.startswith('<') else 'campaign')
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in '-_' for c in name):
        raise _fail(source, 'name', f'expected a name of letters, digits, - and _, got {name!r}')
    description = data.get('description', '') or ''
    if not isinstance(description, str):
        raise _fail(source, 'description', 'expected a string')
    vehicle = data.get('vehicle', 'auv8')
    profile = data.get('profile')
    if not isinstance(vehicle, str) or not vehicle:
        raise _fail(source, 'vehicle', f'expected a vehicle name or path, got {vehicle!r}')
    if profile is not None and not isinstance(profile, str):
        raise _fail(source, 'profile', f'expected a profile name or path, got {profile!r}')

    scenarios = _scenarios(source, data.get('scenarios'), base)
    seeds, per_variant = _seeds(source, data.get('seeds', [0]))
    common_raw = data.get('set') or {}
    if not isinstance(common_raw, Mapping):
        raise _fail(source, 'set', f'expected a mapping of scenario keys, got {common_raw!r}')
    common = flatten(common_raw)
    kind, variants, parameters = _variants(source, data.get('variants'))
    acceptance = _acceptance(source, data.get('acceptance') or {})
    worst = data.get('worst') or {}
    if not isinstance(worst, Mapping) or set(worst) - {'by', 'count'}:
        raise _fail(source, 'worst', f'expected {{by: METRIC, count: N}}, got {worst!r}')
    worst_by = worst.get('by', 'final_position_error_m')
    if worst_by not in METRIC_COLUMNS:
        raise _fail(source, 'worst.by', f'unknown metric {worst_by!r} (known: {", ".join(METRIC_COLUMNS)})')
    worst_count = worst.get('count', 5)
    if not isinstance(worst_count, int) or isinstance(worst_count, bool) or worst_count < 0:
        raise _fail(source, 'worst.count', f'expected an integer >= 0, got {worst_count!r}')
    stats = data.get('stats', list(DEFAULT_STATS_METRICS))
    if not isinstance(stats, list) or not stats or any(m not in METRIC_COLUMNS for m in stats):
        raise _fail(source, 'stats', f'expected a list of metrics among {", ".join(METRIC_COLUMNS)}, got {stats!r}')
    campaign = Campaign(
        name=name,
        source=source,
        description=description.strip(),
        vehicle=vehicle,
        profile=profile,
        scenarios=scenarios,
        seeds=seeds,
        seeds_per_variant=per_variant,
        common=common,
        variants=variants,
        variant_kind=kind,
        parameters=parameters,
        acceptance=acceptance,
        worst_by=worst_by,
        worst_count=worst_count,
        stats_metrics=tuple(stats),
        raw=dict(data),
    )
    for scenario in scenarios:  # every run is a valid scenario before anything runs
        for variant in variants:
            run_mapping(campaign, scenario, variant)
    return campaign


def _scenarios(source: str, value: Any, base: Path | None) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise _fail(source, 'scenarios', f'expected a non-empty list of scenario names or paths, got {value!r}')
    out = []
    for v in value:
        if v in shipped_scenarios():
            out.append(v)
            continue
        p = Path(v)
        if not p.is_absolute() and base is not None:
            p = base / p
        if not p.exists():
            raise _fail(source, 'scenarios', f'{v}: no such scenario (shipped: {", ".join(shipped_scenarios())})')
        out.append(str(p.resolve()))
    labels = [scenario_label(s) for s in out]
    if len(set(labels)) != len(labels):
        raise _fail(source, 'scenarios', f'two scenarios have the same name: {labels}')
    return tuple(out)


def _seeds(source: str, value: Any) -> tuple[tuple[int, ...], bool]:
    def integer(v: Any) -> TypeGuard[int]:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0

    if isinstance(value, Mapping):
        count, start, per = value.get('count'), value.get('start', 0), value.get('per_variant', False)
        bad = set(value) - {'count', 'start', 'per_variant'} or not isinstance(per, bool)
        if bad or not integer(count) or count < 1 or not integer(start):
            raise _fail(source, 'seeds', f'expected {{count: N >= 1, start: S >= 0, per_variant: BOOL}}, got'
                        f' {dict(value)!r}')  # fmt: skip
        return tuple(range(start, start + count)), per
    if not isinstance(value, list) or not value or not all(integer(v) for v in value):
        raise _fail(source, 'seeds', f'expected a list of integers >= 0 or {{count, start}}, got {value!r}')
    if len(set(value)) != len(value):
        raise _fail(source, 'seeds', f'a seed is given twice: {value!r}')
    return tuple(value), False


def _variants(source: str, value: Any) -> tuple[str, tuple[Variant, ...], tuple[str, ...]]:
    if value is None:
        return 'none', (Variant(0, 'nominal', {}),), ()
    if not isinstance(value, Mapping) or len(value) != 1 or next(iter(value)) not in ('grid', 'random', 'list'):
        raise _fail(source, 'variants', f'expected one of grid:, random: or list:, got {value!r}')
    kind, spec = next(iter(value.items()))
    if kind == 'grid':
        if not isinstance(spec, Mapping) or not spec:
            raise _fail(source, 'variants.grid', 'expected a mapping of KEY: [values]')
        keys = [str(k) for k in spec]
        for k in keys:
            if not isinstance(spec[k], list) or not spec[k]:
                raise _fail(source, f'variants.grid.{k}', f'expected a non-empty list of values, got {spec[k]!r}')
        combos = itertools.product(*(spec[k] for k in keys))
        variants = tuple(Variant(i, _grid_name(keys, c), dict(zip(keys, c, strict=True))) for i, c in enumerate(combos))
        return 'grid', variants, tuple(keys)
    if kind == 'list':
        if not isinstance(spec, list) or not spec:
            raise _fail(source, 'variants.list', 'expected a non-empty list of {name, set}')
        variants_l = []
        for i, item in enumerate(spec):
            bad = not isinstance(item, Mapping) or set(item) - {'name', 'set'}
            if bad or not isinstance(item.get('set') or {}, Mapping):
                raise _fail(source, f'variants.list[{i}]', f'expected {{name: NAME, set: {{...}}}}, got {item!r}')
            vname = str(item.get('name', f'v{i:03d}'))
            variants_l.append(Variant(i, vname, flatten(item.get('set') or {})))
        names = [v.name for v in variants_l]
        if len(set(names)) != len(names):
            raise _fail(source, 'variants.list', f'two variants have the same name: {names}')
        keys_l: list[str] = []
        for v in variants_l:
            keys_l += [k for k in v.overlay if k not in keys_l]
        return 'list', tuple(variants_l), tuple(keys_l)
    if not isinstance(spec, Mapping) or set(spec) - {'count', 'seed', 'nominal', 'parameters'}:
        raise _fail(source, 'variants.random', 'expected {count, seed, nominal, parameters}')
    count, seed, nominal = spec.get('count'), spec.get('seed', 0), spec.get('nominal', False)
    if not isinstance(count, int) or isinstance(count, bool) or count < 1:
        raise _fail(source, 'variants.random.count', f'expected an integer >= 1, got {count!r}')
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _fail(source, 'variants.random.seed', f'expected an integer >= 0, got {seed!r}')
    if not isinstance(nominal, bool):
        raise _fail(source, 'variants.random.nominal', f'expected true or false, got {nominal!r}')
    params = spec.get('parameters')
    if not isinstance(params, Mapping) or not params:
        raise _fail(source, 'variants.random.parameters', 'expected a mapping of KEY: distribution')
    dists = [parse_distribution(source, str(k), v) for k, v in params.items()]
    out: list[Variant] = [Variant(0, 'nominal', {})] if nominal else []
    for i in range(count):
        index = len(out)
        rng = np.random.default_rng([seed, i])
        out.append(Variant(index, f'random{i:03d}', {d.key: d.draw(rng) for d in dists}))
    return 'random', tuple(out), tuple(d.key for d in dists)


def _grid_name(keys: Sequence[str], values: Sequence[Any]) -> str:
    return ','.join(f'{k}={json.dumps(v)}' for k, v in zip(keys, values, strict=True))


def _acceptance(source: str, value: Any) -> dict[str, dict[str, float]]:
    if not isinstance(value, Mapping):
        raise _fail(source, 'acceptance', 'expected a mapping METRIC: {STAT: threshold}')
    out: dict[str, dict[str, float]] = {}
    for metric, spec in value.items():
        where = f'acceptance.{metric}'
        if metric not in METRIC_COLUMNS:
            raise _fail(source, where, f'unknown metric (known: {", ".join(METRIC_COLUMNS)})')
        if not isinstance(spec, Mapping) or not spec:
            raise _fail(source, where, f'expected {{STAT: threshold}} with STAT in {", ".join(STATS)}')
        items = {}
        for stat, threshold in spec.items():
            if stat not in STATS:
                raise _fail(source, f'{where}.{stat}', f'unknown statistic (known: {", ".join(STATS)})')
            if not _number(threshold):
                raise _fail(source, f'{where}.{stat}', f'expected a finite number, got {threshold!r}')
            items[str(stat)] = float(threshold)
        out[str(metric)] = items
    return out


# -- the runs -----------------------------------------------------------------------------------------------
def scenario_label(scenario: str) -> str:
    return scenario if scenario in shipped_scenarios() else Path(scenario).stem


def run_overlay(campaign: Campaign, variant: Variant) -> dict[str, Any]:
    """The flat overlay of a run: the campaign's ``set``, then the variant's keys (they win)."""
    overlay = {k: v for k, v in campaign.common.items() if not _shadowed(k, variant.overlay)}
    overlay.update(variant.overlay)
    return overlay


def _shadowed(key: str, overlay: Mapping[str, Any]) -> bool:
    """Whether a variant's key replaces ``key`` (the same key, or a parent or child of it)."""
    return any(key == k or key.startswith(f'{k}.') or k.startswith(f'{key}.') for k in overlay)


def run_mapping(campaign: Campaign, scenario: str, variant: Variant) -> tuple[dict[str, Any], str]:
    """The scenario mapping of a run (validated) and its source label."""
    try:
        data, source = scenario_mapping(scenario)
        merged = apply_overlay(data, run_overlay(campaign, variant), source)
        label = f'{source} + {campaign.name} variant {variant.name}'
        parse_scenario(merged, label)
    except ScenarioError as exc:
        raise CampaignError(f'{campaign.source}: variant {variant.name} of {scenario_label(scenario)}: {exc}') from None
    return merged, label


def run_id(scenario: str, variant: Variant, seed: int) -> str:
    return f'{scenario_label(scenario)}-v{variant.index:03d}-s{seed}'


def rerun_command(campaign: Campaign, scenario: str, variant: Variant, seed: int, out: str) -> str:
    """The one ``python -m sim run`` command that reruns a campaign run alone."""
    args = ['python', '-m', 'sim', 'run', scenario, '--vehicle', campaign.vehicle]
    if campaign.profile:
        args += ['--profile', campaign.profile]
    args += ['--seed', str(seed)]
    for key, value in run_overlay(campaign, variant).items():
        args += ['--set', f'{key}={json.dumps(value, separators=(",", ":"))}']
    args += ['--out', out]
    return shlex.join(args)


def param_column(key: str) -> str:
    return f'param:{key}'


def plan(campaign: Campaign, out: Path) -> list[Job]:
    """Every run of the campaign, in order scenario, variant, seed."""
    jobs = []
    for scenario in campaign.scenarios:
        for variant in campaign.variants:
            mapping, label = run_mapping(campaign, scenario, variant)
            for seed in campaign.seeds_of(variant):
                rid = run_id(scenario, variant, seed)
                fields: dict[str, Any] = {
                    'scenario': scenario_label(scenario),
                    'variant': variant.name,
                    'seed': seed,
                    **{param_column(k): variant.overlay.get(k) for k in campaign.parameters},
                    'command': rerun_command(campaign, scenario, variant, seed, str(out / 'runs' / rid / 'rerun')),
                }
                payload = {
                    'scenario': mapping,
                    'source': label,
                    'seed': seed,
                    'vehicle': campaign.vehicle,
                    'profile': campaign.profile,
                }
                jobs.append(Job(rid, fields, payload))
    return jobs


def execute_run(payload: Mapping[str, Any]) -> dict[str, Any]:
    """One campaign run on a worker: the closed loop without a bag; its metrics and a compact log."""
    from proc_control.config import load_vehicle
    from sim.runner import run_scenario, scenario_problem

    cfg = load_vehicle(payload['vehicle'], profile=payload['profile'])
    scenario = parse_scenario(payload['scenario'], payload['source']).with_options(seed=payload['seed'])
    problem = scenario_problem(cfg, scenario)
    if problem:
        raise CampaignError(problem)
    result = run_scenario(cfg, scenario, None)
    metrics = result.metrics
    values = {k: metrics.get(k) for k in METRIC_COLUMNS if k != 'non_finite'}
    values['non_finite'] = not all_finite(metrics)
    values['wall_s'] = metrics.get('wall_s')
    values['realtime_factor'] = metrics.get('realtime_factor')
    values['mpc_solve_p99_ms'] = (metrics.get('mpc_solve_ms') or {}).get('p99')
    return {
        'values': values,
        'artifacts': {
            'log.npz': log_bytes(result.log),
            'metrics.json': (json.dumps(metrics, indent=2, default=jsonable) + '\n').encode('utf-8'),
        },
    }


def all_finite(obj: Any) -> bool:
    """Whether every number in a (nested) metrics object is finite."""
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return True
    if isinstance(obj, (int, float)):
        return math.isfinite(obj)
    if isinstance(obj, Mapping):
        return all(all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(all_finite(v) for v in obj)
    return True


def log_bytes(log: Any) -> bytes:
    """A RunLog as a compressed npz (truth decimated to 1/LOG_DECIMATION, states float32): for figures."""
    arrays: dict[str, np.ndarray] = {}
    for name in ('t_truth', 'x_truth', 't_ref', 'x_ref', 't_est', 'x_est', 't_thrust', 'thrust', 't_target', 'target'):
        a = np.asarray(getattr(log, name))
        if name in ('t_truth', 'x_truth'):
            a = a[::LOG_DECIMATION]
        if name.startswith('x_') or name == 'thrust':
            a = a.astype(np.float32)
        arrays[name] = a
    buf = io.BytesIO()
    # allow_pickle: numpy's default, spelled out (else mypy takes **arrays as a candidate for that bool)
    np.savez_compressed(buf, allow_pickle=True, **arrays)
    return buf.getvalue()


def load_log(path: Path) -> Any:
    """A RunLog back from :func:`log_bytes`'s npz."""
    from sim.metrics import RunLog

    with np.load(path) as z:
        kw = {k: np.asarray(z[k], dtype=bool if k == 'target' else float) for k in z.files}
    return RunLog(**kw)
