"""The plant apart from the controller: a scenario's ``plant:`` section (docs/plant.md).

    plant:
      vehicle: auv8            # the plant's own vehicle file (default: the controller's); physics applies to it
      physics: {cdl: {scale: 0.7}, mass: 31.0, rb: {offset: [0, 0, 0.005]}}   # any field of the vehicle's physics
      thrusters:
        pwm: true              # thrust -> PWM (node's T-200 conversion, whole µs) -> T-200 table at the battery
        lag_s: 0.1             # first-order spin-up time constant (s); 0: none
        battery: [16.8, 14.8]  # V at the start and at the end of the run (linear sag); needs pwm
        faults: [{thruster: T3, at: 5.0, scale: 0.0}]   # from t = at, the thruster gives scale x its thrust
        declared_failed: [T3]  # told to the controller at t = 0 (topic key thrusters_failed): its bounds become 0
      sensors:
        dvl: {latency: 0.05, dropout: 0.02, outlier_rate: 0.01, outlier: 0.5}   # s, probability, probability, m/s
        depth: {latency: 0.02, offset: 0.03}                                     # s, m
        imu: {gyro_bias_walk: 1.0e-4}                                            # rad/s/√s

Absent, every effect is off and the plant is the controller's own model driven by the exact thrust, sensors
answering at once: bit for bit the runs of before this section existed. Only the plant changes: the controller
keeps the vehicle file.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from proc_control.actuation import T200
from proc_control.config import ConfigError, Physics, VehicleConfig, load_vehicle
from proc_control.config.loader import closest_key, leaf_keys

THRUSTER_FIELDS = ('position', 'angles_deg')
PHYSICS_OPERATIONS = ('scale', 'offset', 'value')
THRUSTER_KEYS = ('pwm', 'lag_s', 'battery', 'faults', 'declared_failed')
SENSOR_KEYS = {'dvl': ('latency', 'dropout', 'outlier_rate', 'outlier'), 'depth': ('latency', 'offset'),
               'imu': ('latency', 'gyro_bias_walk')}  # fmt: skip


class PlantSettingsError(ValueError):
    """A ``plant:`` section that cannot be applied (the message names the key)."""


@dataclass(frozen=True)
class ThrusterFault:
    """From ``at`` s on, thruster ``index`` (0-based, T1 = 0) gives ``scale`` times its thrust (0: failed)."""

    index: int
    at: float
    scale: float


@dataclass(frozen=True)
class ThrusterPath:
    """What happens between the node's thrust and the plant's (each effect off by default)."""

    pwm: bool = False
    lag_s: float = 0.0
    battery_v: tuple[float, float] | None = None  # (start, end) V, linear over the run
    faults: tuple[ThrusterFault, ...] = ()
    declared_failed: tuple[int, ...] = ()

    @property
    def active(self) -> bool:
        return self.pwm or self.lag_s > 0 or bool(self.faults)


@dataclass(frozen=True)
class SensorEffects:
    """Sensor imperfections (each off by default); latencies in s, probabilities per message."""

    dvl_latency: float = 0.0
    dvl_dropout: float = 0.0
    dvl_outlier_rate: float = 0.0
    dvl_outlier: float = 0.5  # m/s, size of an outlier on each axis
    depth_latency: float = 0.0
    depth_offset: float = 0.0  # m
    imu_latency: float = 0.0
    gyro_bias_walk: float = 0.0  # rad/s/√s

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) != f.default for f in dataclasses.fields(self))


@dataclass(frozen=True)
class PlantSettings:
    """The validated ``plant:`` section; ``physics`` is the raw overlay (field -> value or {scale|offset|value});
    ``vehicle`` the physics of ``plant.vehicle`` (the plant's own vehicle file), None for the controller's."""

    physics: Mapping[str, Any] = field(default_factory=dict)
    thrusters: ThrusterPath = field(default_factory=ThrusterPath)
    sensors: SensorEffects = field(default_factory=SensorEffects)
    vehicle: Physics | None = None

    def plant_physics(self, base: Physics) -> Physics:
        """The plant's physics: ``plant.vehicle``'s, else ``base`` (the controller's), with the overlay applied.
        With ``plant.vehicle`` the plant is the same whatever file the controller flies with (a hidden truth)."""
        own = base if self.vehicle is None else self.vehicle
        return apply_physics(own, self.physics) if self.physics else own


def _number(value: Any, where: str, minimum: float | None = None, maximum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PlantSettingsError(f'plant.{where}: expected a finite number, got {value!r}')
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise PlantSettingsError(f'plant.{where}: {value!r} outside [{minimum}, {maximum}]')
    return float(value)


def _unknown(data: Mapping[str, Any], known: set[str], where: str) -> None:
    extra = set(data) - known
    if extra:
        raise PlantSettingsError(f'plant.{where}: unknown keys {sorted(extra)} (known: {", ".join(sorted(known))})')


def _operate(base: Any, spec: Any, where: str) -> Any:
    """value, {value: v}, {scale: s} or {offset: o} applied to ``base`` (number or array, shape kept)."""
    if isinstance(spec, Mapping):
        _unknown(spec, set(PHYSICS_OPERATIONS), where)
        if len(spec) != 1:
            raise PlantSettingsError(f'plant.{where}: give one of {", ".join(PHYSICS_OPERATIONS)}')
        ((op, arg),) = spec.items()
    else:
        op, arg = 'value', spec
    arr = np.asarray(base, dtype=float)
    try:
        a = np.asarray(arg, dtype=float)
        out = {'value': lambda: np.broadcast_to(a, arr.shape), 'scale': lambda: arr * a, 'offset': lambda: arr + a}[
            op
        ]()
    except (ValueError, TypeError):
        raise PlantSettingsError(f'plant.{where}: {op} {arg!r} does not fit the shape {arr.shape}') from None
    if out.shape != arr.shape or not np.all(np.isfinite(out)):
        raise PlantSettingsError(f'plant.{where}: {op} {arg!r} gives {out.tolist()}, not {arr.shape} finite values')
    return float(out) if arr.ndim == 0 else np.array(out, dtype=float)


def apply_physics(base: Physics, overlay: Mapping[str, Any]) -> Physics:
    """``base`` with each overlaid field replaced (thrusters: ``{T3: {position: {offset: [..]}}}``)."""
    names = {f.name for f in dataclasses.fields(base)}
    changes: dict[str, Any] = {}
    for key, spec in overlay.items():
        if key not in names:
            raise PlantSettingsError(f'plant.physics.{key}: not a physics field (fields: {", ".join(sorted(names))})')
        if key == 'thrusters':
            if not isinstance(spec, Mapping):
                raise PlantSettingsError('plant.physics.thrusters: expected {T1: {position: ..., angles_deg: ...}}')
            by_name = {t.name: t for t in base.thrusters}
            for name, tspec in spec.items():
                if name not in by_name or not isinstance(tspec, Mapping):
                    raise PlantSettingsError(f'plant.physics.thrusters.{name}: unknown thruster or not a mapping')
                _unknown(tspec, set(THRUSTER_FIELDS), f'physics.thrusters.{name}')
                t = by_name[name]
                by_name[name] = dataclasses.replace(
                    t, **{k: _operate(getattr(t, k), v, f'physics.thrusters.{name}.{k}') for k, v in tspec.items()}
                )
            changes['thrusters'] = tuple(by_name[t.name] for t in base.thrusters)
        else:
            changes[key] = _operate(getattr(base, key), spec, f'physics.{key}')
    return dataclasses.replace(base, **changes)


def _thruster_index(name: Any, names: tuple[str, ...], where: str) -> int:
    if name in names:
        return names.index(name)
    raise PlantSettingsError(f'plant.{where}: unknown thruster {name!r} (thrusters: {", ".join(names)})')


def known_keys(thrusters: tuple[str, ...]) -> set[str]:
    """Every key path of a ``plant:`` section ('physics/cdl/scale', 'sensors/dvl/latency', ...) and their parents."""
    leaves = ['vehicle'] + [f'thrusters/{k}' for k in THRUSTER_KEYS]
    leaves += [f'sensors/{s}/{k}' for s, keys in SENSOR_KEYS.items() for k in keys]
    for f in dataclasses.fields(Physics):
        if f.name == 'thrusters':
            bases = [f'physics/thrusters/{t}/{k}' for t in thrusters for k in THRUSTER_FIELDS]
        else:
            bases = [f'physics/{f.name}']
        for base in bases:
            leaves += [base] + [f'{base}/{op}' for op in PHYSICS_OPERATIONS]
    known = set(leaves)
    for leaf in leaves:  # an empty mapping is a leaf too
        parts = leaf.split('/')
        known.update('/'.join(parts[:i]) for i in range(1, len(parts)))
    return known


def check_keys(data: Mapping[str, Any], thrusters: tuple[str, ...]) -> None:
    """Refuse the first unknown key of a ``plant:`` mapping, naming it and the key it most likely misspells (the
    vehicle loader's did-you-mean): caught when the scenario, a campaign's variants or ``--set`` are parsed,
    before anything runs."""
    known = known_keys(thrusters)
    for path in leaf_keys(data):
        if path not in known:
            close = closest_key(path, known)
            hint = f' (did you mean plant.{close.replace("/", ".")}?)' if close else ''
            raise PlantSettingsError(f'plant.{path.replace("/", ".")}: unknown key{hint}')


# The default vehicle's thruster names (a constant: mypy 2.5 does not resolve a generator's variable in a default)
_DEFAULT_THRUSTERS = tuple(f'T{i}' for i in range(1, 9))


def parse_plant(data: Any, cfg_thrusters: tuple[str, ...] = _DEFAULT_THRUSTERS) -> PlantSettings:
    """The ``plant:`` mapping -> PlantSettings (PlantSettingsError naming the key)."""
    if data is None:
        return PlantSettings()
    if not isinstance(data, Mapping):
        raise PlantSettingsError('plant: expected a mapping {physics, thrusters, sensors}')
    check_keys(data, cfg_thrusters)
    _unknown(data, {'vehicle', 'physics', 'thrusters', 'sensors'}, '')
    vehicle = _plant_vehicle(data.get('vehicle'), cfg_thrusters)
    physics = data.get('physics') or {}
    if not isinstance(physics, Mapping):
        raise PlantSettingsError('plant.physics: expected a mapping of physics fields')
    th = data.get('thrusters') or {}
    if not isinstance(th, Mapping):
        raise PlantSettingsError('plant.thrusters: expected a mapping')
    _unknown(th, set(THRUSTER_KEYS), 'thrusters')
    battery = th.get('battery')
    battery_v: tuple[float, float] | None = None
    if battery is not None:
        if not isinstance(battery, (list, tuple)) or len(battery) != 2:
            raise PlantSettingsError('plant.thrusters.battery: expected [start V, end V]')
        battery_v = (
            _number(battery[0], 'thrusters.battery', 10.0, 20.0),
            _number(battery[1], 'thrusters.battery', 10.0, 20.0),
        )
        if not th.get('pwm'):
            raise PlantSettingsError('plant.thrusters.battery: acts on the PWM path; set plant.thrusters.pwm: true')
    faults = []
    for i, f in enumerate(th.get('faults') or []):
        if not isinstance(f, Mapping):
            raise PlantSettingsError(f'plant.thrusters.faults[{i}]: expected {{thruster, at, scale}}')
        _unknown(f, {'thruster', 'at', 'scale'}, f'thrusters.faults[{i}]')
        faults.append(
            ThrusterFault(
                _thruster_index(f.get('thruster'), cfg_thrusters, f'thrusters.faults[{i}].thruster'),
                _number(f.get('at', 0.0), f'thrusters.faults[{i}].at', 0.0),
                _number(f.get('scale', 0.0), f'thrusters.faults[{i}].scale', 0.0, 1.0),
            )
        )
    names = th.get('declared_failed') or []
    declared = tuple(sorted({_thruster_index(n, cfg_thrusters, 'thrusters.declared_failed') for n in names}))
    path = ThrusterPath(
        pwm=bool(th.get('pwm', False)),
        lag_s=_number(th.get('lag_s', 0.0), 'thrusters.lag_s', 0.0, 5.0),
        battery_v=battery_v,
        faults=tuple(faults),
        declared_failed=declared,
    )
    se = data.get('sensors') or {}
    if not isinstance(se, Mapping):
        raise PlantSettingsError('plant.sensors: expected {dvl, depth, imu}')
    _unknown(se, {'dvl', 'depth', 'imu'}, 'sensors')
    dvl, depth, imu = (se.get(k) or {} for k in ('dvl', 'depth', 'imu'))
    for name, section in (('dvl', dvl), ('depth', depth), ('imu', imu)):
        _unknown(section, set(SENSOR_KEYS[name]), f'sensors.{name}')
    sensors = SensorEffects(
        dvl_latency=_number(dvl.get('latency', 0.0), 'sensors.dvl.latency', 0.0, 2.0),
        dvl_dropout=_number(dvl.get('dropout', 0.0), 'sensors.dvl.dropout', 0.0, 1.0),
        dvl_outlier_rate=_number(dvl.get('outlier_rate', 0.0), 'sensors.dvl.outlier_rate', 0.0, 1.0),
        dvl_outlier=_number(dvl.get('outlier', 0.5), 'sensors.dvl.outlier', 0.0),
        depth_latency=_number(depth.get('latency', 0.0), 'sensors.depth.latency', 0.0, 2.0),
        depth_offset=_number(depth.get('offset', 0.0), 'sensors.depth.offset'),
        imu_latency=_number(imu.get('latency', 0.0), 'sensors.imu.latency', 0.0, 2.0),
        gyro_bias_walk=_number(imu.get('gyro_bias_walk', 0.0), 'sensors.imu.gyro_bias_walk', 0.0),
    )
    return PlantSettings(dict(physics), path, sensors, vehicle)


def _plant_vehicle(name: Any, thrusters: tuple[str, ...]) -> Physics | None:
    """``plant.vehicle``: a shipped vehicle name or a vehicle YAML path -> its physics (None when absent)."""
    if name is None:
        return None
    if not isinstance(name, str) or not name:
        raise PlantSettingsError(f'plant.vehicle: expected a vehicle name or YAML path, got {name!r}')
    try:
        physics = load_vehicle(name).physics
    except ConfigError as exc:
        raise PlantSettingsError(f'plant.vehicle: {exc}') from None
    names = tuple(t.name for t in physics.thrusters)
    if names != thrusters:
        raise PlantSettingsError(f'plant.vehicle: {name} has thrusters {", ".join(names)}, not {", ".join(thrusters)}')
    return physics


class Actuators:
    """The thruster path of the plant: commanded thrust (N) -> the thrust the plant receives (N), per tick."""

    def __init__(self, cfg: VehicleConfig, path: ThrusterPath, duration: float, dt: float) -> None:
        self.path = path
        self.dt = dt
        self.duration = duration
        self.node_t200 = T200.from_power(cfg.power)  # the node's conversion (its configured voltage)
        self._tables: dict[float, T200] = {}
        n = cfg.n_thrusters
        self.applied = np.zeros(n)
        # exact discretisation of τ·ḟ = f_cmd − f over one tick
        self._alpha = 1.0 - math.exp(-dt / path.lag_s) if path.lag_s > 0 else 1.0

    def battery(self, t: float) -> float:
        """Battery voltage (V) at run time ``t`` (the vehicle's configured voltage without a sag)."""
        if self.path.battery_v is None:
            return self.node_t200.voltage
        v0, v1 = self.path.battery_v
        return v0 + (v1 - v0) * min(max(t / self.duration, 0.0), 1.0)

    def _t200(self, voltage: float) -> T200:
        key = round(voltage, 2)  # 10 mV steps: a table per step, built once
        table = self._tables.get(key)
        if table is None:
            table = self._tables[key] = self.node_t200.at_voltage(key)
        return table

    def target(self, u: np.ndarray, t: float) -> np.ndarray:
        """The thrust the thrusters settle to for command ``u`` at ``t`` (no lag)."""
        f = np.asarray(u, dtype=float)
        if self.path.pwm:
            pwm = self.node_t200.thrust_to_pwm(f)  # what the node sends, whole µs
            f = self._t200(self.battery(t)).pwm_to_thrust(pwm)
        for fault in self.path.faults:
            if t >= fault.at:
                f = f.copy()
                f[fault.index] *= fault.scale
        return f

    def step(self, u: np.ndarray, t: float) -> np.ndarray:
        """The thrust applied over the tick starting at ``t``."""
        self.applied = self.applied + self._alpha * (self.target(u, t) - self.applied)
        return self.applied
