"""Gain sets × recordings through replay, on the campaign machinery (bag_tools.batch, Dask).

A gains file (YAML)::

    vehicle: auv8                  # the vehicle the sets overlay (shipped name or path on every worker)
    profile: null
    replay: {state_from: null, reference: auto, adapter: auto}   # bag_tools.replay.ReplayOptions
    sets:                          # named gain sets: overlays of the vehicle file (dotted keys allowed)
      baseline: {}
      heavy_rate: {mpc.gains.default.mvr: '0.3,0.3,0.3,0.3,0.3,0.3,0.3,0.3'}
    grid:                          # and/or the cartesian product of value lists (one set per combination)
      mpc.gains.default.mv: ['0.1,0.1,0.1,0.1,0.1,0.1,0.1,0.1', '0.4,0.4,0.4,0.4,0.4,0.4,0.4,0.4']

Every set is validated as a vehicle (proc_control.config) before anything runs. Each pair (recording, set) replays
the recording through the unchanged control process with that set (bag_tools.replay, public API) and records the
comparison of the new commands with the recorded ones: rms and max over all thrusters of the PWM (µs) and of the
exact thrust (N), the samples compared and the ones with no new command yet. Each set is also written as
``DIR/gains/<set>.yaml`` (``base: VEHICLE`` + its overlay), so that a row's command,
``python -m bag_tools replay BAG --out OUT --vehicle DIR/gains/<set>.yaml``, reruns that pair alone.
The recordings must be readable at the same path on every worker.
"""

from __future__ import annotations

import itertools
import json
import shlex
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from bag_tools.batch import Job, write_atomic
from proc_control.config.loader import ConfigError, load_vehicle, read_yaml_mapping, unflatten_dotted

COMPARED = ('thruster_pwm', 'thrust_command')
VALUE_COLUMNS = (
    *(f'{k}_{s}' for k in COMPARED for s in ('rms', 'max', 'samples', 'missing')),
    'duration_s',
    'realtime_factor',
    'damage',
)
KNOWN = {'vehicle', 'profile', 'replay', 'sets', 'grid'}
REPLAY_KEYS = {'state_from', 'reference', 'adapter', 'remap'}


class SweepError(ValueError):
    """A gains file or a recording list that cannot be swept (file, key and problem named)."""


@dataclass(frozen=True)
class GainSet:
    """One named set of gains to replay with: an overlay of the vehicle file."""

    name: str
    overlay: Mapping[str, Any]  # nested overlay of the vehicle file


@dataclass(frozen=True)
class Sweep:
    """A gains-sweep file, validated: the vehicle, the replay settings and the gain sets to try on each recording."""

    source: str
    vehicle: str
    profile: str | None
    replay: Mapping[str, Any]
    sets: tuple[GainSet, ...]


def load_sweep(path: str | Path) -> Sweep:
    data = read_yaml_mapping(Path(path), str(path), SweepError)
    return parse_sweep(data, str(path))


def parse_sweep(data: Mapping[str, Any], source: str = '<gains>') -> Sweep:
    extra = sorted(str(k) for k in data if k not in KNOWN)
    if extra:
        raise SweepError(f'{source}: {extra[0]}: unknown key (known: {", ".join(sorted(KNOWN))})')
    vehicle, profile = data.get('vehicle', 'auv8'), data.get('profile')
    if not isinstance(vehicle, str) or (profile is not None and not isinstance(profile, str)):
        raise SweepError(f'{source}: vehicle and profile must be names or paths')
    replay = data.get('replay') or {}
    if not isinstance(replay, Mapping) or set(replay) - REPLAY_KEYS:
        raise SweepError(f'{source}: replay: expected a mapping of {", ".join(sorted(REPLAY_KEYS))}, got {replay!r}')
    sets: list[GainSet] = []
    raw_sets = data.get('sets') or {}
    if not isinstance(raw_sets, Mapping):
        raise SweepError(f'{source}: sets: expected a mapping NAME: overlay')
    for name, overlay in raw_sets.items():
        if not isinstance(overlay, Mapping) and overlay is not None:
            raise SweepError(f'{source}: sets.{name}: expected a mapping of vehicle keys, got {overlay!r}')
        sets.append(GainSet(str(name), unflatten_dotted(overlay or {}, f'{source}: sets.{name}', SweepError)))
    grid = data.get('grid') or {}
    if not isinstance(grid, Mapping):
        raise SweepError(f'{source}: grid: expected a mapping KEY: [values]')
    keys = [str(k) for k in grid]
    for k in keys:
        if not isinstance(grid[k], list) or not grid[k]:
            raise SweepError(f'{source}: grid.{k}: expected a non-empty list of values, got {grid[k]!r}')
    if keys:
        for combo in itertools.product(*(grid[k] for k in keys)):
            flat = dict(zip(keys, combo, strict=True))
            name = ','.join(f'{k.rsplit(".", 1)[-1]}={v}' for k, v in flat.items())
            sets.append(GainSet(name, unflatten_dotted(flat, f'{source}: grid', SweepError)))
    if not sets:
        raise SweepError(f'{source}: no gain set: give sets: and/or grid:')
    names = [s.name for s in sets]
    if len(set(names)) != len(names):
        raise SweepError(f'{source}: two gain sets have the same name: {names}')
    for s in sets:  # every set is a valid vehicle before anything runs
        try:
            load_vehicle(vehicle, profile=profile, overrides=s.overlay)
        except ConfigError as exc:
            raise SweepError(f'{source}: gain set {s.name}: {exc}') from None
    return Sweep(source, vehicle, profile, dict(replay), tuple(sets))


def _slug(name: str) -> str:
    return ''.join(c if c.isalnum() or c in '-_.' else '_' for c in name)[:80]


def plan(sweep: Sweep, bags: list[Path], out: Path) -> list[Job]:
    """Every (recording, gain set) pair; writes DIR/gains/<set>.yaml for the rerun commands."""
    missing = [str(b) for b in bags if not b.is_file()]
    if missing:
        raise SweepError(f'no such recording: {", ".join(missing)}')
    stems = [b.stem for b in bags]
    if len(set(stems)) != len(stems):
        raise SweepError(f'two recordings have the same name: {stems}')
    gains_dir = out / 'gains'
    gains_dir.mkdir(parents=True, exist_ok=True)
    jobs = []
    for gs in sweep.sets:
        vehicle_file = gains_dir / f'{_slug(gs.name)}.yaml'
        body = {'base': sweep.vehicle, **gs.overlay}
        text = f'# gain set {gs.name} of {sweep.source}\n' + yaml.safe_dump(body, sort_keys=False)
        write_atomic(vehicle_file, text.encode('utf-8'))
        for bag in bags:
            rid = f'{bag.stem}--{_slug(gs.name)}'
            command = ['python', '-m', 'bag_tools', 'replay', str(bag.resolve()), '--out',
                       str(out / 'runs' / rid / 'replay.bag'), '--vehicle', str(vehicle_file.resolve())]  # fmt: skip
            command += _replay_flags(sweep.replay)
            fields = {'bag': str(bag.resolve()), 'gains': gs.name, 'overlay': json.dumps(gs.overlay, sort_keys=True),
                      'command': shlex.join(command)}  # fmt: skip
            payload = {'bag': str(bag.resolve()), 'vehicle': sweep.vehicle, 'profile': sweep.profile,
                       'overrides': dict(gs.overlay), 'replay': dict(sweep.replay)}  # fmt: skip
            jobs.append(Job(rid, fields, payload))
    return jobs


def _replay_flags(replay: Mapping[str, Any]) -> list[str]:
    flags = []
    if replay.get('state_from'):
        flags += ['--state-from', str(replay['state_from'])]
    if replay.get('reference', 'auto') != 'auto':
        flags += ['--reference', str(replay['reference'])]
    if replay.get('adapter', 'auto') != 'auto':
        flags += ['--adapter', str(replay['adapter'])]
    if replay.get('remap'):
        flags += ['--remap', *(str(r) for r in replay['remap'])]
    return flags


def execute_pair(payload: Mapping[str, Any]) -> dict[str, Any]:
    """One replay on a worker (output bag in a temporary folder, dropped): the comparison metrics."""
    from bag_tools.replay import Replay, ReplayOptions
    from proc_control.messages import TopicMap, default_types, parse_remap_args

    cfg = load_vehicle(payload['vehicle'], profile=payload['profile'], overrides=payload['overrides'])
    topics = TopicMap.default().remapped(cfg.topics) if cfg.topics else TopicMap.default()
    r = payload['replay']
    remaps = parse_remap_args(list(r.get('remap') or []))
    options = ReplayOptions(
        state_from=r.get('state_from'),
        adapter=r.get('adapter', 'auto'),
        reference=r.get('reference', 'auto'),
        remap=tuple((k, v) for k, v in remaps.items() if k.startswith('/')),
    )
    topics = topics.remapped({k: v for k, v in remaps.items() if not k.startswith('/')})
    with tempfile.TemporaryDirectory(prefix='sweep-') as tmp:
        result = Replay(payload['bag'], Path(tmp) / 'replay.bag', cfg, default_types(), topics, options).run()
    s = result.summary
    values: dict[str, Any] = {}
    for key in COMPARED:
        c = s.get('comparison', {}).get(key, {})
        values[f'{key}_rms'] = c.get('rms_all')
        values[f'{key}_max'] = c.get('max_all')
        values[f'{key}_samples'] = c.get('samples')
        values[f'{key}_missing'] = c.get('missing')
    values['duration_s'] = s.get('duration_s')
    values['realtime_factor'] = s.get('realtime_factor')
    values['damage'] = s.get('damage')
    summary = json.dumps(s, indent=2, default=lambda o: o.tolist() if hasattr(o, 'tolist') else str(o))
    return {'values': values, 'artifacts': {'summary.json': (summary + '\n').encode('utf-8')}}
