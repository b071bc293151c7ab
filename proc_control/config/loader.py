"""Vehicle configuration: load once, validate, freeze.

Accepts the nested layout of the shipped files (``physics: {mass: ...}``) and SONIA's flat parameter files
(``/proc_control/physics/mass: 35.42``); arrays as YAML lists or comma strings. Every problem is reported in
one line naming the file, the key and what is wrong.
"""

from __future__ import annotations

import copy
import difflib
import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml

from proc_control.limits import Limits, LimitsError
from proc_control.model.state import N_STATES  # ov weighs the state, one weight per component

SHIPPED_VEHICLES = ('auv8', 'auv7', 'auv8_2021')  # auv8_2021: the seed's 2021 model, for analysis
SHIPPED_PROFILES = ('seed2021',)


class Behaviour(str, enum.Enum):
    """What the node does in a mode (the ``behaviour`` of a ``modes`` entry). A str, so the file's spelling
    compares equal; the node compares members."""

    IDLE = 'idle'  # neutral thrust
    TRAJECTORY = 'trajectory'  # follow the trajectory buffer (MultiAddPose, AddPose appended), else hold
    SINGLE_WAYPOINT = 'single_waypoint'  # each AddPose replaces the target
    SPACENAV = 'spacenav'  # the MPC follows the joystick's velocity
    OPEN_LOOP = 'open_loop'  # the joystick's wrench allocated to the thrusters, no MPC
    ALIGN = 'align'  # face a pinger or a vision target, approach it when asked (seed §9.2, docs/alignment.md)

    def __str__(self) -> str:
        return self.value


BEHAVIOURS = tuple(b.value for b in Behaviour)
SPEED_PROFILE_NAMES = ('normal', 'fast', 'slow')  # index = AddPose.speed


# SONIA's own parameters this controller does not use: their files carry them, so they are accepted and ignored.
SONIA_UNUSED_KEYS = ('physics/hydro_pose', 'physics/sonar_pose')
_META_KEYS = ('name', 'base')  # the vehicle's name; the shipped vehicle a file overrides
_OPAQUE_KEYS = ('topics',)  # topic key -> name: TopicMap.remapped refuses an unknown topic key itself


class ConfigError(ValueError):
    """A configuration file is missing, malformed or physically invalid; ``missing``: the key path not found."""

    def __init__(self, message: str, missing: str | None = None) -> None:
        super().__init__(message)
        self.missing = missing


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Thruster:
    """One thruster of ``physics.thrusters`` (seed §4.14, SONIA's ThrusterVector.m)."""

    name: str  # T1..Tn, the column order of the thruster matrix and of every thrust vector
    position: np.ndarray  # (3,) m, body frame
    angles_deg: np.ndarray  # (3,) deg, SONIA's columns: rotation about z, then y, then x


@dataclass(frozen=True)
class Physics:
    """``physics``: the constants of the Fossen model (seed §4.8–4.14) and the sensors' mounting; SI units."""

    rho: float  # kg/m³, water density
    g: float  # m/s²
    mass: float  # kg
    volume: float  # m³, displaced volume (B = ρ·g·V)
    sub_height: float  # m, hull height over which the plant's buoyancy goes from 0 to B at the surface
    inertia: np.ndarray  # (3, 3) kg·m², about the body origin
    rg: np.ndarray  # (3,) m, centre of gravity, body frame
    rb: np.ndarray  # (3,) m, centre of buoyancy, body frame
    cdl: np.ndarray  # (6,) linear damping, N·s/m (surge, sway, heave) and N·m·s/rad (roll, pitch, yaw)
    cdq: np.ndarray  # (6,) quadratic damping, N·s²/m² and N·m·s²/rad²
    added_mass: np.ndarray  # (6,) SNAME derivatives X_u̇..N_ṙ (negative), kg and kg·m²
    dvl_rotation: np.ndarray  # (3,) rad, DVL -> body as SONIA's ZYX triplet (yaw, pitch, roll)
    depth_pose: np.ndarray  # (3,) m, depth sensor position, body frame
    thrusters: tuple[Thruster, ...]
    # hull envelope for the strip-theory added-mass prior (proc_control.model.added_mass); height is sub_height
    hull_length: float | None = None  # m, along x
    hull_width: float | None = None  # m, along y
    # (n,) force per newton commanded, T1..Tn (1: the T-200 table's thrust); multiplies the thruster matrix's columns
    thrust_scale: np.ndarray | None = None

    @property
    def weight(self) -> float:
        """W = m·g (N)."""
        return self.mass * self.g

    @property
    def buoyancy(self) -> float:
        """B = ρ·g·V (N)."""
        return self.rho * self.g * self.volume


@dataclass(frozen=True)
class Gains:
    """One MPC weight set of ``mpc.gains`` in SONIA's format (seed §7.3); weights are squared in the cost."""

    ov: np.ndarray  # (13,) output weights, state order; cost ov²·error² with errors in m, -, m/s, rad/s
    mv: np.ndarray  # (n,) weight on each thrust's distance to the steady-state thrust (error in N)
    mvr: np.ndarray  # (n,) weight on each thrust's change from one step to the next (N)


@dataclass(frozen=True)
class MpcConfig:
    """``mpc``: horizon, sample time, thrust bounds and soft velocity limits of the controller (seed §7)."""

    tmax: float  # N, largest thrust of one thruster (> 0)
    tmin: float  # N, most negative thrust of one thruster (< 0)
    p: int  # prediction horizon (steps)
    m: int  # control horizon (moves; the rest is held, move blocking)
    ts: float  # s, controller sample time
    max_linear_velocity: float  # m/s, soft limit on |u|, |v|, |w|
    max_angular_velocity: float  # rad/s, soft limit on |p|, |q|, |r|
    max_failures: int  # consecutive solver failures before zero thrust
    gains: Mapping[str, Gains]  # weight sets by name (the modes refer to them)


@dataclass(frozen=True)
class TargetReached:
    """``target_reached``: how close, and for how long, counts as at the target (seed §9.1)."""

    linear_tolerance: float  # m, position error
    angular_tolerance: float  # rad, attitude error angle
    time_in_tolerance: float  # s, both within tolerance without a break


@dataclass(frozen=True)
class SpeedProfile:
    """One of ``trajectory.speed_profiles`` (AddPose.speed): limits applied per axis to every sample."""

    acceleration: float  # m/s² (and rad/s² for angles)
    linear_speed: float  # m/s
    angular_speed: float  # rad/s


@dataclass(frozen=True)
class TrajectoryConfig:
    """``trajectory``: limits of the trajectory generator."""

    max_depth: float  # m, deepest waypoint accepted (z, positive down)
    speed_profiles: tuple[SpeedProfile, ...]  # index = AddPose.speed (0 normal, 1 fast, 2 slow)
    # Size bounds (issue 19): a request beyond them is refused (status -1) before anything is sampled.
    max_waypoints: int = 200  # per AddPose / MultiAddPose / compute_trajectory request (and pending list)
    max_duration: float = 1200.0  # s of reference per generated trajectory
    max_total_duration: float = 3600.0  # s of reference in the buffer, appended trajectories included


@dataclass(frozen=True)
class Mode:
    """One entry of ``modes``: SONIA's mode number -> what the node does and with which weights."""

    number: int  # as received on set_mode
    behaviour: Behaviour
    gains: str | None  # name in mpc.gains ('runtime': the ones uploaded at run time); None for no MPC


@dataclass(frozen=True)
class Safety:
    """``safety``: sensor time-outs and the control-period watchdog (seed §9). SONIA's ``dvl_max_speed`` is read
    as ``limits/dvl_speed`` (see `proc_control.limits`)."""

    imu_timeout: float  # s without IMU -> neutral thrust
    dvl_timeout: float  # s without DVL -> hold on the model-predicted velocity
    dvl_hold_time: float  # s of model-predicted velocity before neutral thrust
    # a control period longer than this many mpc.ts is a miss (one step skipped): health unhealthy, MpcInfo not alive
    control_period_factor: float = 2.0
    watchdog_window: float = 30.0  # s over which the watchdog reports max / p99 and a miss keeps health unhealthy
    # attitude farther than this from the MPC's reference (deg) for attitude_loss_time s: attitude lost (health)
    attitude_loss_deg: float = 30.0
    attitude_loss_time: float = 2.0


@dataclass(frozen=True)
class Estimation:
    """``estimation``: the complementary filter's rates and weights (proc_control.estimation)."""

    imu_rate: float  # Hz expected from the IMU
    depth_gain: float  # (0, 1], weight of a depth sample against dead reckoning
    dvl_gain: float  # (0, 1], weight of a DVL sample against the current velocity
    # m/s², the largest acceleration a DVL sample may show against the last one before it is an outlier
    dvl_max_acceleration: float = 3.0


SPACENAV_RULES = ('sonia', 'seed2021')  # manual/spacenav: how /spacenav/twist becomes the velocity reference


@dataclass(frozen=True)
class Manual:
    """``manual``: the SpaceNav. Open-loop modes (20/21): a twist component of 1 asks for ``max_force`` (N) or
    ``max_torque`` (N·m). SpaceNav modes (MPC, velocity reference), ``spacenav``: 'sonia' (SONIA's later rule: the
    linear axes times mpc.max_linear_velocity, the angular axes negated and times mpc.max_angular_velocity) or
    'seed2021' (seed Tableau 13: each axis, −1..1, is the velocity itself in m/s and rad/s)."""

    max_force: float
    max_torque: float
    spacenav: str = 'sonia'


@dataclass(frozen=True)
class Align:
    """``align``: the alignment mode (behaviour 'align', seed §9.2, docs/alignment.md). Bearings come from the
    hydrophones (/proc_hydro/ping) and a camera (vision_target); angles in the file in degrees (``*_deg``), here
    in radians."""

    approach_speed: float = 0.25  # m/s along the bearing, and up or down to the approach depth
    acceleration: float = 0.1  # m/s²: the forward speed's ramp (SONIA's 'normal' speed profile)
    turn_rate: float = 0.3  # rad/s: the fastest the reference turns towards the bearing
    heading_tolerance: float = math.radians(10.0)  # rad: the vehicle moves forward only this close to the bearing
    stop_elevation: float = math.radians(70.0)  # rad: hydrophone approach ends with the pinger this far below
    stop_range: float = 1.5  # m: vision approach ends at this range (when the target's width gives one)
    outlier_gate: float = math.radians(15.0)  # rad: a bearing this far from every other of the window is an outlier
    window: int = 3  # last bearings per source kept for the consensus and the mean
    bearing_timeout: float = 10.0  # s: an older good bearing is not followed (the vehicle holds where it is)
    camera_hfov: float = math.radians(60.0)  # rad: the front camera's horizontal field of view
    image_width: float = 640.0  # px
    image_height: float = 480.0  # px
    camera_yaw: float = 0.0  # rad: the camera's axis from the bow, positive to starboard
    target_width: float = 0.0  # m: the vision target's real width (0: unknown, no range from vision)

    @property
    def focal_px(self) -> float:
        """Pinhole focal length (px) of the camera: (width / 2) / tan(hfov / 2)."""
        return 0.5 * self.image_width / math.tan(0.5 * self.camera_hfov)


@dataclass(frozen=True)
class Power:
    """``power``: the thrusters' supply and PWM range (T-200 tables, seed §3.3)."""

    voltage: float  # V, battery voltage for the T-200 tables (10-20)
    current_limit: float  # A, what the power boards deliver to all thrusters together
    pwm_min: int  # µs
    pwm_max: int  # µs
    pwm_neutral: int  # µs, zero thrust
    rs485_slave: int  # RS-485 address of the board that takes the thruster PWM frame


@dataclass(frozen=True)
class VehicleConfig:
    """A whole vehicle file, validated and frozen (`load_vehicle`); passed to every part that needs it."""

    name: str  # e.g. auv8
    source: str  # the file (or files, with a profile) it was read from, for messages
    physics: Physics
    mpc: MpcConfig
    target_reached: TargetReached
    trajectory: TrajectoryConfig
    modes: Mapping[int, Mode]
    safety: Safety
    estimation: Estimation
    power: Power
    manual: Manual
    align: Align = field(default_factory=Align)
    topics: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))  # topic-map overrides
    # every value the loader read, by its key path (physics/mass, mpc/gains/default/ov, ...), as parsed: SI floats,
    # ints, read-only arrays, mode strings (sonia_parameters() writes them in SONIA's layout)
    parameters: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    limits: Limits = field(default_factory=Limits)  # plausibility limits of sensors and commands

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters (columns of T, length of a thrust vector)."""
        return len(self.physics.thrusters)


# ------------------------------------------------------------------------------------------------------------
class _Reader:
    """Typed access to a nested mapping with errors that name the file and the key."""

    def __init__(self, data: Mapping[str, Any], source: str) -> None:
        self.data = data
        self.source = source
        self.read: set[str] = set()  # every key asked for: what a file may hold (unknown_keys)
        self.values: dict[str, Any] = {}  # every value read, parsed: VehicleConfig.parameters

    def record(self, key: str, value: Any) -> Any:
        """``value`` is the effective value of ``key`` (returned, for chaining)."""
        self.read.add(key)
        self.values[key] = value
        return value

    def fail(self, key: str, problem: str) -> ConfigError:
        return ConfigError(f'{self.source}: {key}: {problem}', key if problem == 'missing' else None)

    def mark(self, key: str) -> None:
        """``key`` is read, though not through raw() (iterated mappings)."""
        self.read.add(key)

    def raw(self, key: str, default: Any = ...) -> Any:
        self.read.add(key)
        node: Any = self.data
        for part in key.split('/'):
            if not isinstance(node, Mapping) or part not in node:
                if default is not ...:
                    return default
                raise self.fail(key, 'missing')
            node = node[part]
        return node

    def number(self, key: str, default: Any = ..., positive: bool = False, minimum: float | None = None) -> float:
        # SONIA's parameter files write some numbers as strings: accepted here
        value = check_number(self.raw(key, default), lambda p: self.fail(key, p), positive, minimum, strings=True)
        return self.record(key, value)

    def integer(self, key: str, default: Any = ..., minimum: int | None = None) -> int:
        value = self.number(key, default)
        if value != int(value):
            raise self.fail(key, f'expected an integer, got {value:g}')
        if minimum is not None and value < minimum:
            raise self.fail(key, f'must be >= {minimum}, got {int(value)}')
        return self.record(key, int(value))

    def array(self, key: str, length: int | None = None, default: Any = ...) -> np.ndarray:
        return self.record(key, parse_array(self.raw(key, default), length, lambda p: self.fail(key, p)))


def check_number(
    value: Any, fail: Any, positive: bool = False, minimum: float | None = None, strings: bool = False
) -> float:
    """``value`` as a finite float, else ``fail(problem)`` is raised; ``strings`` also accepts '35.42'."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            if not strings:
                raise ValueError
            value = float(str(value).strip())
        except ValueError:
            raise fail(f'expected a number, got {value!r}') from None
    value = float(value)
    if not math.isfinite(value):
        raise fail(f'must be finite, got {value!r}')
    if positive and value <= 0:
        raise fail(f'must be positive, got {value:g}')
    if minimum is not None and value < minimum:
        raise fail(f'must be >= {minimum:g}, got {value:g}')
    return value


def parse_array(value: Any, length: int | None, fail: Any) -> np.ndarray:
    """A YAML list or a SONIA comma string -> read-only float array of ``length`` (if given)."""
    parts: list[Any]
    if isinstance(value, str):
        parts = [p.strip() for p in value.replace(';', ',').split(',') if p.strip()]
    elif isinstance(value, (list, tuple)):
        parts = list(value)
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        parts = [value]
    else:
        raise fail(f'expected a list or a comma-separated string, got {value!r}')
    try:
        arr = np.array([float(p) for p in parts], dtype=float)
    except (TypeError, ValueError):
        raise fail(f'non-numeric element in {value!r}') from None
    if length is not None and arr.size != length:
        raise fail(f'expected {length} values, got {arr.size}')
    if not np.all(np.isfinite(arr)):
        raise fail('values must be finite')
    return _frozen(arr)


def _unflatten(data: Mapping[str, Any]) -> dict[str, Any]:
    """SONIA's ``/proc_control/physics/mass: v`` keys -> nested dicts; nested input passes through."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        key = str(key)
        if key.startswith('/'):
            parts = [p for p in key.split('/') if p]
            if parts and parts[0] == 'proc_control':
                parts = parts[1:]
            node = out
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        else:
            out[key] = _unflatten(value) if isinstance(value, Mapping) and key != 'modes' else value
    return out


def unflatten_dotted(
    overlay: Mapping[str, Any], source: str = '<overlay>', error: type[Exception] = ConfigError
) -> dict[str, Any]:
    """An overlay with dotted keys -> nested dicts: ``{'a.b': 1, 'a': {'c': 2}}`` -> ``{'a': {'b': 1, 'c': 2}}``.

    Scenario overrides (``sim run --set``, campaign variants) and gain sets (``bag_tools sweep``) use it; a key set
    twice is an ``error`` naming it."""
    out: dict[str, Any] = {}
    for key, value in overlay.items():
        parts = str(key).split('.')
        if not all(parts):
            raise error(f'{source}: {key!r}: empty part in a dotted key')
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise error(f'{source}: {".".join(parts[: i + 1])}: set both to a value and as a mapping')
            node = child
        leaf = unflatten_dotted(value, source, error) if isinstance(value, Mapping) else value
        if parts[-1] in node:
            leaf = _join(node[parts[-1]], leaf, str(key), source, error)
        node[parts[-1]] = leaf
    return out


def _join(a: Any, b: Any, where: str, source: str, error: type[Exception]) -> Any:
    """Two parts of one overlay that meet at ``where``: mappings join, a value given twice is an error."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        raise error(f'{source}: {where}: given twice')
    out = dict(a)
    for k, v in b.items():
        out[k] = _join(out[k], v, f'{where}.{k}', source, error) if k in out else v
    return out


def merge(base: Mapping[str, Any], overlay: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge (new dict); overlay wins."""
    out = copy.deepcopy(dict(base))
    for key, value in overlay.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def read_yaml_mapping(path: Path | Any, source: str, error: type[Exception] = ConfigError) -> dict[str, Any]:
    """A YAML file whose top level is a mapping (empty file: {}); every problem is one ``error`` naming ``source``.

    ``path`` is a Path or an importlib.resources entry; vehicle files and the simulator's scenarios both use it."""
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (FileNotFoundError, IsADirectoryError):
        raise error(f'{source}: no such file') from None
    except UnicodeDecodeError:
        raise error(f'{source}: not a UTF-8 text file') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' line {mark.line + 1}:' if mark else ''
        raise error(f'{source}:{where} not valid YAML ({getattr(exc, "problem", exc)})') from None
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise error(f'{source}: top level must be a mapping, got {type(data).__name__}')
    return dict(data)


def _read_yaml(path: Path | Any, source: str) -> dict[str, Any]:
    return _unflatten(read_yaml_mapping(path, source))


def _shipped(name: str) -> Any:
    return resources.files('proc_control.config') / f'{name}.yaml'


AUV_VEHICLES = {'AUV8': 'auv8', 'AUV7': 'auv7'}  # sonia-deploy's AUV variable -> shipped vehicle


def vehicle_from_environment(env: Mapping[str, str]) -> str:
    """sonia-deploy's rule: AUV=AUV8|AUV7|LOCAL, LOCAL uses LOCAL_AUV (default AUV8) -> shipped vehicle name."""
    auv = env.get('AUV') or 'LOCAL'
    chosen = (env.get('LOCAL_AUV') or 'AUV8') if auv == 'LOCAL' else auv
    vehicle = AUV_VEHICLES.get(chosen.upper())
    if vehicle is None:
        raise ConfigError(f'AUV must be AUV8, AUV7 or LOCAL (with LOCAL_AUV=AUV8|AUV7), got {env.get("AUV", "")!r}')
    return vehicle


def resolve_vehicle(vehicle: str | Path, _chain: tuple[str, ...] = ()) -> tuple[dict[str, Any], str]:
    """A shipped vehicle name or a path -> (raw nested data, source label).

    A file with ``base: NAME`` overrides another vehicle (an identified overlay of ``bag_tools identify``, a SONIA
    parameter file): NAME is a shipped vehicle or a YAML path, relative to the overlaying file's folder; bases
    may chain, a loop is refused."""
    text = str(vehicle)
    if text.lower() in SHIPPED_VEHICLES:
        text = f'{text.lower()}.yaml'
        data = _read_yaml(_shipped(text[:-5]), text)
        path = None
    else:
        path = Path(text)
        if not path.suffix and not path.exists():
            raise ConfigError(f'{text}: unknown vehicle (shipped: {", ".join(SHIPPED_VEHICLES)}; or give a YAML path)')
        data = _read_yaml(path, text)
    if 'base' not in data:
        return data, text
    base_name = data['base']
    if not isinstance(base_name, str) or not base_name.strip():
        raise ConfigError(f'{text}: base: expected a shipped vehicle ({", ".join(SHIPPED_VEHICLES)}) or a YAML path')
    base_name = base_name.strip()
    here = text if path is None else str(path.resolve())
    if base_name.lower() in (*_chain, here) or f'{base_name.lower()}.yaml' in (*_chain, here):
        raise ConfigError(f'{text}: base: the chain of bases loops ({" -> ".join((*_chain, here, base_name))})')
    if base_name.lower() not in SHIPPED_VEHICLES:
        if path is None:
            raise ConfigError(f'{text}: base: a shipped vehicle is based on a shipped one, got {base_name!r}')
        base_path = Path(base_name).expanduser()
        if not base_path.is_absolute():
            base_path = path.parent / base_path
        if not base_path.exists():
            raise ConfigError(
                f'{text}: base: {base_name!r} is neither a shipped vehicle ({", ".join(SHIPPED_VEHICLES)}) '
                f'nor a file (looked for {base_path})'
            )
        if str(base_path.resolve()) in (*_chain, here):
            loop = ' -> '.join((*_chain, here, str(base_path.resolve())))
            raise ConfigError(f'{text}: base: the chain of bases loops ({loop})')
        base_name = str(base_path)
    base, _ = resolve_vehicle(base_name, (*_chain, here))
    return merge(base, {k: v for k, v in data.items() if k != 'base'}), text


def load_vehicle(
    vehicle: str | Path,
    profile: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    overrides_source: str = 'overrides',
) -> VehicleConfig:
    """Load, overlay a controller profile and overrides, validate, freeze.

    A key no layer reads is refused, naming the layer (the file, the profile, or ``overrides_source`` for
    ``overrides``: PARAMETER_SERVER for the parameter server's) and the closest known key, in SONIA's
    ``/proc_control/...`` form when the overrides are written so.
    """
    data, source = resolve_vehicle(vehicle)
    layers: list[tuple[Mapping[str, Any], str, str]] = [(data, source, '')]
    if profile:
        ptext = str(profile)
        if ptext in SHIPPED_PROFILES:
            pdata = _read_yaml(resources.files('proc_control.config') / 'profiles' / f'{ptext}.yaml', ptext)
        else:
            pdata = _read_yaml(Path(ptext), ptext)
        data = merge(data, pdata)
        source = f'{source}+{ptext}'
        layers.append((pdata, ptext, ''))
    if overrides:
        odata = _unflatten(overrides)
        data = merge(data, odata)
        flat = any(str(k).startswith(PARAMETER_PREFIX) for k in overrides)
        layers.append((odata, overrides_source, PARAMETER_PREFIX if flat else ''))
    return build_config(data, source, layers)


PARAMETER_SERVER = 'parameter server'
PARAMETER_PREFIX = '/proc_control/'  # SONIA's names of the vehicle keys on the parameter server


def _leaf_keys(tree: Mapping[str, Any], prefix: str = '') -> list[str]:
    """Every key path of ``tree`` down to its values (lists and strings are values); opaque sections whole."""
    out = []
    for key, value in tree.items():
        path = f'{prefix}{key}'
        if isinstance(value, Mapping) and value and path not in _OPAQUE_KEYS:
            out.extend(_leaf_keys(value, f'{path}/'))
        else:
            out.append(path)
    return out


def unknown_keys(tree: Mapping[str, Any], known: set[str]) -> list[tuple[str, str | None]]:
    """(key path, closest known path or None) for every key of ``tree`` that ``known`` does not hold."""
    accepted = known | set(SONIA_UNUSED_KEYS)
    out = []
    for path in _leaf_keys(tree):
        top = path.split('/')[0]
        if path in accepted or top in _META_KEYS or top in _OPAQUE_KEYS:
            continue
        out.append((path, _closest(path, accepted)))
    return out


def leaf_keys(tree: Mapping[str, Any]) -> list[str]:
    """Every key path ('a/b/c') of ``tree`` down to its values (lists and strings are values)."""
    return _leaf_keys(tree)


def closest_key(path: str, known: set[str]) -> str | None:
    """The known key path ``path`` is most likely a misspelling of, or None (see ``_closest``)."""
    return _closest(path, known)


def _closest(path: str, known: set[str]) -> str | None:
    """A misspelt last part among its siblings (mpc/tmx -> mpc/tmax), else a misspelt section (mcp/tmax)."""
    parent, _, last = path.rpartition('/')
    siblings = {k.rpartition('/')[2]: k for k in known if k.rpartition('/')[0] == parent}
    close = difflib.get_close_matches(last, sorted(siblings), n=1, cutoff=0.6)
    if close:
        return siblings[close[0]]
    same_last = sorted(k for k in known if k.rpartition('/')[2] == last)
    close = difflib.get_close_matches(path, same_last, n=1, cutoff=0.6)
    return close[0] if close else None


def _refuse_unknown(layers: list[tuple[Mapping[str, Any], str, str]], known: set[str], only: str | None = None) -> None:
    """Raise for the first unknown key of the first layer that has one (``only``: just an unknown whose closest
    known key is ``only``)."""
    for tree, label, prefix in layers:
        for path, close in unknown_keys(tree, known):
            if only is not None and close != only:
                continue
            hint = f' (did you mean {prefix}{close}?)' if close else ''
            raise ConfigError(f'{label}: {prefix}{path}: unknown key{hint}')


def build_config(
    data: Mapping[str, Any],
    source: str = '<config>',
    layers: list[tuple[Mapping[str, Any], str, str]] | None = None,
) -> VehicleConfig:
    """Validate and freeze ``data``; unknown keys of each layer ((tree, label, key prefix); default: ``data``
    itself) are refused after a successful build, and a build failing on a missing key that an unknown key
    resembles ("mpc/tmx" for "mpc/tmax") reports the unknown key instead."""
    layers = layers if layers is not None else [(data, source, '')]
    r = _Reader(data, source)
    try:
        cfg = _build(r, source)
    except ConfigError as exc:
        if exc.missing:
            _refuse_unknown(layers, r.read, only=exc.missing)
        raise
    _refuse_unknown(layers, r.read)
    return cfg


def _build(r: _Reader, source: str) -> VehicleConfig:
    physics = _physics(r)
    n = len(physics.thrusters)
    mpc = _mpc(r, n)
    tr = TargetReached(
        r.number('target_reached/linear_tolerance', positive=True),
        r.number('target_reached/angular_tolerance', positive=True),
        r.number('target_reached/time_in_tolerance', minimum=0.0),
    )
    profiles = []
    for pname in SPEED_PROFILE_NAMES:
        key = f'trajectory/speed_profiles/{pname}'
        profiles.append(
            SpeedProfile(
                r.number(f'{key}/acceleration', positive=True),
                r.number(f'{key}/linear_speed', positive=True),
                r.number(f'{key}/angular_speed', positive=True),
            )
        )
    traj = TrajectoryConfig(
        r.number('trajectory/max_depth', positive=True),
        tuple(profiles),
        r.integer('trajectory/max_waypoints', TrajectoryConfig.max_waypoints, minimum=1),
        r.number('trajectory/max_duration', TrajectoryConfig.max_duration, positive=True),
        r.number('trajectory/max_total_duration', TrajectoryConfig.max_total_duration, positive=True),
    )
    if traj.max_total_duration < traj.max_duration:
        raise r.fail('trajectory/max_total_duration', f'must be >= trajectory/max_duration ({traj.max_duration:g} s)')
    modes = _modes(r, mpc)
    safety = Safety(
        r.number('safety/imu_timeout', positive=True),
        r.number('safety/dvl_timeout', positive=True),
        r.number('safety/dvl_hold_time', minimum=0.0),
        r.number('safety/control_period_factor', Safety.control_period_factor, positive=True),
        r.number('safety/watchdog_window', Safety.watchdog_window, positive=True),
        r.number('safety/attitude_loss_deg', Safety.attitude_loss_deg, positive=True),
        r.number('safety/attitude_loss_time', Safety.attitude_loss_time, positive=True),
    )
    if safety.control_period_factor <= 1:
        raise r.fail(
            'safety/control_period_factor', f'must be > 1 (periods of mpc/ts), got {safety.control_period_factor:g}'
        )
    est = Estimation(
        r.number('estimation/imu_rate', positive=True),
        r.number('estimation/depth_gain', positive=True),
        r.number('estimation/dvl_gain', positive=True),
        r.number('estimation/dvl_max_acceleration', Estimation.dvl_max_acceleration, positive=True),
    )
    for key, value in (('estimation/depth_gain', est.depth_gain), ('estimation/dvl_gain', est.dvl_gain)):
        if value > 1:
            raise r.fail(key, f'must be in (0, 1], got {value:g}')
    power = Power(
        r.number('power/voltage', positive=True),
        r.number('power/current_limit', positive=True),
        r.integer('power/pwm_min', minimum=0),
        r.integer('power/pwm_max', minimum=0),
        r.integer('power/pwm_neutral', minimum=0),
        _rs485_slave(r),
    )
    if not power.pwm_min < power.pwm_neutral < power.pwm_max:
        raise r.fail('power/pwm_neutral', f'must lie strictly between pwm_min and pwm_max, got {power.pwm_neutral}')
    if not 10.0 <= power.voltage <= 20.0:
        raise r.fail('power/voltage', f'T-200 tables cover 10-20 V, got {power.voltage:g}')
    spacenav = r.record('manual/spacenav', str(r.raw('manual/spacenav', 'sonia')))
    if spacenav not in SPACENAV_RULES:
        raise r.fail('manual/spacenav', f'expected one of {", ".join(SPACENAV_RULES)}, got {spacenav!r}')
    manual = Manual(
        r.number('manual/max_force', 20.0, positive=True), r.number('manual/max_torque', 5.0, positive=True), spacenav
    )
    align = _align(r)
    topics = r.raw('topics', {}) or {}
    if not isinstance(topics, Mapping) or not all(isinstance(v, str) for v in topics.values()):
        raise r.fail('topics', 'must map topic keys or names to topic names')
    name = str(r.raw('name', Path(source.split('+')[0]).stem))
    return VehicleConfig(
        name=name,
        source=source,
        physics=physics,
        mpc=mpc,
        target_reached=tr,
        trajectory=traj,
        modes=modes,
        safety=safety,
        estimation=est,
        power=power,
        manual=manual,
        align=align,
        topics=MappingProxyType({str(k): v for k, v in topics.items()}),
        parameters=MappingProxyType(dict(r.values)),
        limits=_limits(r),
    )


def _sonia_value(value: Any) -> Any:
    """A parsed value as SONIA's files write it: arrays as comma-separated strings (exact float repr)."""
    if isinstance(value, np.ndarray):
        return ', '.join(repr(float(x)) for x in value)
    return value


def sonia_parameters(cfg: VehicleConfig) -> dict[str, Any]:
    """The effective configuration as flat parameter-server entries under SONIA's names
    (``/proc_control/physics/mass: 35.42``, ``/proc_control/physics/I: '0.502, -0.0013, ...'``); loading them back
    as ``overrides`` gives the same configuration."""
    return {f'{PARAMETER_PREFIX}{key}': _sonia_value(value) for key, value in sorted(cfg.parameters.items())}


def changed_parameters(old: VehicleConfig, new: VehicleConfig) -> list[tuple[str, Any, Any]]:
    """(key, running value, new value) for every parameter whose effective value differs, values in SONIA's form."""
    out = []
    for key in sorted(set(old.parameters) | set(new.parameters)):
        a, b = old.parameters.get(key), new.parameters.get(key)
        same = np.array_equal(a, b) if isinstance(a, np.ndarray) and isinstance(b, np.ndarray) else a == b
        if not same:
            out.append((key, _sonia_value(a), _sonia_value(b)))
    return out


def _limits(r: _Reader) -> Limits:
    """The ``limits:`` section over proc_control.limits.Limits' defaults; SONIA's ``safety/dvl_max_speed`` is the
    DVL limit when ``limits/dvl_speed`` is not given."""
    raw = r.raw('limits', {}) or {}
    if not isinstance(raw, Mapping):
        raise r.fail('limits', f'expected a mapping of {", ".join(Limits.names())}')
    unknown = sorted(set(map(str, raw)) - set(Limits.names()))
    if unknown:
        raise r.fail(f'limits/{unknown[0]}', f'unknown limit (known: {", ".join(Limits.names())})')
    values = {key: r.number(f'limits/{key}') for key in Limits.names() if key in raw}
    legacy = r.raw('safety/dvl_max_speed', None)  # always asked for: a SONIA file holding it is not refused
    if 'dvl_speed' not in values and legacy is not None:
        values['dvl_speed'] = r.number('safety/dvl_max_speed', positive=True)
    try:
        return Limits(**values)
    except LimitsError as exc:
        raise ConfigError(f'{r.source}: {exc}') from None


def _align(r: _Reader) -> Align:
    """The ``align:`` section over Align's defaults (angles given in degrees)."""
    d = Align()
    deg = math.degrees

    def angle(key: str, default: float, upper: float) -> float:
        value = math.radians(r.number(f'align/{key}_deg', deg(default), positive=True))
        if value > math.radians(upper):
            raise r.fail(f'align/{key}_deg', f'must be at most {upper:g} deg, got {deg(value):g}')
        return value

    a = Align(
        approach_speed=r.number('align/approach_speed', d.approach_speed, positive=True),
        acceleration=r.number('align/acceleration', d.acceleration, positive=True),
        turn_rate=r.number('align/turn_rate', d.turn_rate, positive=True),
        heading_tolerance=angle('heading_tolerance', d.heading_tolerance, 90.0),
        stop_elevation=angle('stop_elevation', d.stop_elevation, 89.0),
        stop_range=r.number('align/stop_range', d.stop_range, positive=True),
        outlier_gate=angle('outlier_gate', d.outlier_gate, 180.0),
        window=r.integer('align/window', d.window, minimum=2),
        bearing_timeout=r.number('align/bearing_timeout', d.bearing_timeout, positive=True),
        camera_hfov=angle('camera_hfov', d.camera_hfov, 179.0),
        image_width=r.number('align/image_width', d.image_width, positive=True),
        image_height=r.number('align/image_height', d.image_height, positive=True),
        camera_yaw=math.radians(r.number('align/camera_yaw_deg', deg(d.camera_yaw))),
        target_width=r.number('align/target_width', d.target_width, minimum=0.0),
    )
    return a


def _rs485_slave(r: _Reader) -> int:
    """power/rs485_slave (0..255); absent (SONIA's own files): the power-management board of SendRS485Msg."""
    if r.raw('power/rs485_slave', None) is None:
        from proc_control.messages import default_types  # only then: the typestore holds the constant

        return int(default_types().constants('sonia_common/SendRS485Msg')['SLAVE_PWR_MANAGEMENT'])
    slave = r.integer('power/rs485_slave')
    if not 0 <= slave <= 255:
        raise r.fail('power/rs485_slave', f'an RS-485 slave address is a byte (0..255), got {slave}')
    return slave


def _physics(r: _Reader) -> Physics:
    inertia = r.array('physics/I', 9).reshape(3, 3)
    if not np.allclose(inertia, inertia.T, atol=1e-9):
        raise r.fail('physics/I', 'inertia matrix is not symmetric')
    if np.min(np.linalg.eigvalsh(inertia)) <= 0:
        raise r.fail('physics/I', 'inertia matrix is not positive definite')
    raw = r.raw('physics/thrusters')
    if isinstance(raw, Mapping):
        rows = [(str(k), v) for k, v in raw.items()]
    elif isinstance(raw, list):
        rows = [(f'T{i + 1}', v) for i, v in enumerate(raw)]
    else:
        raise r.fail('physics/thrusters', 'expected a mapping T1..Tn or a list of rows')
    if len(rows) != 8:
        raise r.fail('physics/thrusters', f'expected 8 thrusters (T1..T8), got {len(rows)}')
    thrusters = []
    for tname, row in rows:
        key = f'physics/thrusters/{tname}'
        arr = r.record(key, parse_array(row, 6, lambda p, key=key: r.fail(key, f'thruster row malformed: {p}')))
        thrusters.append(Thruster(tname, _frozen(arr[:3]), _frozen(arr[3:])))
    added = r.array('physics/added_mass', 6)
    if np.any(added > 0):
        raise r.fail('physics/added_mass', 'SNAME sign: added-mass derivatives must be <= 0')
    scale = r.array('physics/thrust_scale', len(thrusters), default=[1.0] * len(thrusters))
    if np.any(scale <= 0):
        names = ', '.join(f'{t.name} {v:g}' for t, v in zip(thrusters, scale, strict=True) if v <= 0)
        raise r.fail('physics/thrust_scale', f'a scale per thruster T1..T{len(thrusters)}, each > 0; got {names}')
    cdl = r.array('physics/cdl', 6)
    cdq = r.array('physics/cdq', 6)
    for key, arr in (('physics/cdl', cdl), ('physics/cdq', cdq)):
        if np.any(arr < 0):
            raise r.fail(key, 'damping coefficients must be >= 0')
    return Physics(
        rho=r.number('physics/rho', positive=True),
        g=r.number('physics/g', positive=True),
        mass=r.number('physics/mass', positive=True),
        volume=r.number('physics/volume', positive=True),
        sub_height=r.number('physics/sub_height', positive=True),
        inertia=_frozen(inertia),
        rg=r.array('physics/rg', 3),
        rb=r.array('physics/rb', 3),
        cdl=cdl,
        cdq=cdq,
        added_mass=added,
        dvl_rotation=r.array('physics/dvl_rotation', 3),
        depth_pose=r.array('physics/depth_pose', 3),
        thrusters=tuple(thrusters),
        thrust_scale=scale,
        **_hull(r),
    )


def _hull(r: _Reader) -> dict[str, float]:
    """``physics/hull: {length, width}`` (m, optional): the envelope of the strip-theory added-mass prior."""
    if r.raw('physics/hull', None) is None:
        return {}
    if not isinstance(r.raw('physics/hull'), Mapping):
        raise r.fail('physics/hull', 'expected {length: m, width: m}')
    return {
        'hull_length': r.number('physics/hull/length', positive=True),
        'hull_width': r.number('physics/hull/width', positive=True),
    }


def _gains(r: _Reader, key: str, n: int) -> Gains:
    g = Gains(r.array(f'{key}/ov', N_STATES), r.array(f'{key}/mv', n), r.array(f'{key}/mvr', n))
    for part, arr in (('ov', g.ov), ('mv', g.mv), ('mvr', g.mvr)):
        if np.any(arr < 0):
            raise r.fail(f'{key}/{part}', 'weights must be >= 0')
    return g


def _mpc(r: _Reader, n: int) -> MpcConfig:
    tmax = r.number('mpc/tmax')
    tmin = r.number('mpc/tmin')
    if not tmin < 0 < tmax:
        raise r.fail('mpc/tmin', f'thrust bounds must satisfy tmin < 0 < tmax, got [{tmin:g}, {tmax:g}]')
    p = r.integer('mpc/p', minimum=1)
    m = r.integer('mpc/m', minimum=1)
    if m > p:
        raise r.fail('mpc/m', f'control horizon m={m} exceeds prediction horizon p={p}')
    raw_gains = r.raw('mpc/gains')
    if not isinstance(raw_gains, Mapping) or 'default' not in raw_gains:
        raise r.fail('mpc/gains/default', 'missing')
    gains = {}
    for gname, gdata in raw_gains.items():
        if not isinstance(gdata, Mapping) or not {'ov', 'mv', 'mvr'} <= set(gdata):
            # SONIA's partial sets (noDvl: mv only) are not full gain sets: their parts are known, and unused
            for part in ('ov', 'mv', 'mvr'):
                r.mark(f'mpc/gains/{gname}/{part}')
            continue
        gains[str(gname)] = _gains(r, f'mpc/gains/{gname}', n)
    return MpcConfig(
        tmax=tmax,
        tmin=tmin,
        p=p,
        m=m,
        ts=r.number('mpc/ts', 0.1, positive=True),
        max_linear_velocity=r.number('mpc/max_linear_velocity', 1.0, positive=True),
        max_angular_velocity=r.number('mpc/max_angular_velocity', 0.2, positive=True),
        max_failures=r.integer('mpc/max_failures', 5, minimum=1),
        gains=MappingProxyType(gains),
    )


def _modes(r: _Reader, mpc: MpcConfig) -> Mapping[int, Mode]:
    raw = r.raw('modes')
    if not isinstance(raw, Mapping) or not raw:
        raise r.fail('modes', 'expected a non-empty mapping of mode number -> {behaviour, gains}')
    modes: dict[int, Mode] = {}
    for key, spec in raw.items():
        try:
            number = int(key)
        except (TypeError, ValueError):
            raise r.fail(f'modes/{key}', 'mode numbers must be integers') from None
        if not 0 <= number <= 255:
            raise r.fail(f'modes/{key}', 'mode numbers are std_msgs/UInt8 (0..255)')
        r.mark(f'modes/{key}/behaviour')
        r.mark(f'modes/{key}/gains')
        if not isinstance(spec, Mapping) or spec.get('behaviour') not in BEHAVIOURS:
            raise r.fail(f'modes/{key}/behaviour', f'expected one of {", ".join(BEHAVIOURS)}')
        gains = spec.get('gains')
        if gains is not None and gains != 'runtime' and gains not in mpc.gains:
            raise r.fail(f'modes/{key}/gains', f'unknown gain set {gains!r} (have: {", ".join(mpc.gains)})')
        modes[number] = Mode(number, Behaviour(spec['behaviour']), None if gains is None else str(gains))
        r.record(f'modes/{key}/behaviour', modes[number].behaviour.value)
        if gains is not None:
            r.record(f'modes/{key}/gains', modes[number].gains)
    if 0 not in modes or modes[0].behaviour is not Behaviour.IDLE:
        raise r.fail('modes/0', 'mode 0 must exist and be idle')
    return MappingProxyType(modes)
