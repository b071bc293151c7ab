"""Closed-loop scenarios: what the simulated vehicle is asked to do, loaded once from YAML and frozen.

A scenario names the vehicle's start pose, the waypoints it is sent (SONIA's AddPose fields, seed §9, as
proc_control.trajectory.Waypoint), the mode
that follows them (the vehicle's mode table: 10 trajectory, 11 single waypoint), when the kill switch, the mode and
the waypoints are published, the disturbances, the water current, the sensor noise and rates, the run's length
and seed, and optionally a gate and a pole (RoboSub pre-qualification, seed §10.2) and acceptance thresholds.
Instead of one mode and its waypoints, a scenario may give ``segments:`` (sim.segments): a timed script of modes,
open-loop twists and hold waypoints, with the ``safety`` limits a pool crew keeps to (``sim plan`` prints it).

Open-loop scenarios (mode 0, or the open-loop modes 20/21, seed figures 21–22) need no waypoints; a ``twist:`` list
scripts the SpaceNav input (/spacenav/twist, each axis in [−1, 1]) that modes 20/21 turn into a wrench (and
modes 1/19 into a velocity reference): steps, doublets and linear chirps per axis, summed where they overlap::

    twist:
      - {axis: surge, start: 2.0, duration: 3.0, step: 0.5}
      - {axis: yaw, start: 8.0, duration: 20.0, chirp: {amplitude: 0.4, f0: 0.05, f1: 0.5}}
      - {axis: heave, start: 30.0, duration: 4.0, doublet: 0.3}  # +0.3 for the first half, -0.3 for the second

Shipped scenarios live in ``sim/scenarios/<name>.yaml``; ``load_scenario`` takes a shipped name or a path.
Every problem is one line naming the file, the key and what is wrong (``ScenarioError``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml

from proc_control.config.loader import check_number, merge, read_yaml_mapping
from proc_control.config.loader import unflatten_dotted as _unflatten_dotted
from proc_control.trajectory import TrajectoryError, Waypoint
from proc_control.trajectory.waypoint import validate_waypoint
from sim.metrics import ERROR_METRICS
from sim.plant_effects import PlantSettings, PlantSettingsError, parse_plant
from sim.segments import AXES as TWIST_AXES
from sim.segments import Segment, SegmentError, parse_segments
from sim.targets import PingerSettings, TargetSettingsError, VisionSettings, parse_pinger, parse_vision

INTERPOLATIONS = (0, 1, 2)  # MultiAddPose.interpolation_method: pchip, cubic spline, fifth order
TWIST_SHAPES = ('step', 'doublet', 'chirp')
METRIC_THRESHOLDS = ERROR_METRICS  # what an acceptance section may bound


class ScenarioError(ValueError):
    """A scenario file is missing, malformed or inconsistent."""


def _frozen(values: Any) -> np.ndarray:
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


def addpose_msg(types: Any, wp: Waypoint) -> Any:
    """The sonia_common/AddPose message of a waypoint (types: proc_control.messages.MessageTypes)."""
    px, py, pz = (float(v) for v in wp.position)
    ox, oy, oz = (float(v) for v in wp.orientation)
    return types.new(
        'sonia_common/AddPose',
        position=types.new('geometry_msgs/Point', x=px, y=py, z=pz),
        orientation=types.new('geometry_msgs/Vector3', x=ox, y=oy, z=oz),
        frame=wp.frame,
        speed=wp.speed,
        fine=float(wp.fine),
        rotation=bool(wp.rotation),
    )


@dataclass(frozen=True)
class StartPose:
    """Where the vehicle starts: NED position (m) and ZYX attitude (deg), or floating at the surface."""

    position: np.ndarray  # m, NED
    orientation_deg: np.ndarray  # roll, pitch, yaw (deg), ZYX
    at_surface: bool = False  # start floating at rest: depth = the plant's floating depth, position[2] ignored


@dataclass(frozen=True)
class Events:
    """Simulated times (s) at which the runner publishes the kill switch (not killed), the mode, the waypoints."""

    kill_switch: float = 0.0
    set_mode: float = 0.5
    waypoints: float = 1.0


@dataclass(frozen=True)
class Rates:
    """Plant step and sensor rates (Hz). Sensor rates divide the plant rate so emission times are exact ticks."""

    plant: float = 100.0
    imu: float = 100.0
    dvl: float = 20.0
    depth: float = 20.0
    truth: float = 50.0
    twist: float = 20.0  # a scripted twist is published at this rate

    def divider(self, name: str) -> int:
        return round(self.plant / getattr(self, name))


@dataclass(frozen=True)
class TwistSegment:
    """One scripted input on one twist axis, active over [start, start + duration) s of scenario time.

    step: ``amplitude`` throughout; doublet: +amplitude for the first half, −amplitude for the second; chirp:
    amplitude·sin(2π(f0·τ + (f1 − f0)·τ²/(2·duration))), τ = t − start (a linear sweep f0 -> f1, Hz)."""

    axis: int  # index in TWIST_AXES
    start: float  # s
    duration: float  # s
    shape: str  # one of TWIST_SHAPES
    amplitude: float  # in [-1, 1] (the SpaceNav's range)
    f0: float = 0.0  # Hz (chirp)
    f1: float = 0.0  # Hz (chirp)

    @property
    def end(self) -> float:
        return self.start + self.duration

    def value(self, t: float) -> float:
        tau = t - self.start
        if not 0.0 <= tau < self.duration:
            return 0.0
        if self.shape == 'step':
            return self.amplitude
        if self.shape == 'doublet':
            return self.amplitude if tau < 0.5 * self.duration else -self.amplitude
        phase = 2.0 * math.pi * (self.f0 * tau + (self.f1 - self.f0) * tau * tau / (2.0 * self.duration))
        return self.amplitude * math.sin(phase)


def align_target(scenario: Scenario) -> tuple[float, float, float] | None:
    """The NED position (m) of the scenario's emulated pinger, else of its vision target, else None."""
    for target in (scenario.pinger, scenario.vision_target):
        if target is not None:
            return target.position
    return None


def twist_at(segments: tuple[TwistSegment, ...], t: float) -> np.ndarray:
    """The scripted twist at time t (s): 6 values (linear x y z, angular x y z), summed over the segments, clipped to
    the SpaceNav's [−1, 1]."""
    out = np.zeros(6)
    for seg in segments:
        out[seg.axis] += seg.value(t)
    return np.clip(out, -1.0, 1.0)


@dataclass(frozen=True)
class Gate:
    """A gate the vehicle must pass: a vertical plane x = position[0] (NED), open over |y - position[1]| ≤ width/2."""

    position: np.ndarray  # m, centre of the opening
    width: float  # m
    height: float | None = None  # m, opening height about position[2] (None: not checked)


@dataclass(frozen=True)
class Pole:
    """A vertical pole of the scenario (an obstacle to go around)."""

    position: np.ndarray  # m, (x, y) NED of the vertical pole


@dataclass(frozen=True)
class Safety:
    """Limits a scripted test keeps to (pool crew: kill beyond them; ``sim run`` reports the run's extremes)."""

    max_depth: float = 3.0  # m
    min_depth: float = 0.5  # m, during the excitation segments (off the surface, the bottom of the plan's holds)
    max_speed: float = 0.8  # m/s, |velocity| of the body
    max_rate: float = 0.6  # rad/s, |angular velocity|
    max_tilt_deg: float = 35.0  # deg, roll and pitch


@dataclass(frozen=True)
class Scenario:
    """A scenario file, validated: start, mode, waypoints, duration (s), seed, events, rates, plant effects."""

    name: str
    source: str
    description: str
    duration: float  # s of simulated time
    seed: int
    start: StartPose
    mode: int
    waypoints: tuple[Waypoint, ...]  # empty: none sent (open-loop and station-holding scenarios)
    interpolation_method: int = 0
    events: Events = field(default_factory=Events)
    rates: Rates = field(default_factory=Rates)
    disturbances: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({'enabled': True}))
    current_ned: np.ndarray = field(default_factory=lambda: _frozen([0.0, 0.0, 0.0]))  # m/s
    noise: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({'enabled': True}))
    gate: Gate | None = None
    pole: Pole | None = None
    acceptance: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    plant: PlantSettings = field(default_factory=PlantSettings)  # the plant apart from the controller
    twist: tuple[TwistSegment, ...] = ()  # scripted /spacenav/twist (open-loop and SpaceNav modes)
    pinger: PingerSettings | None = None  # emulated pinger (sim.targets) for the alignment mode
    vision_target: VisionSettings | None = None  # emulated camera target (sim.targets)
    align_approach: tuple[float, float] | None = None  # (t s, depth m): /proc_control/align_approach sent then
    segments: tuple[Segment, ...] = ()  # a scripted scenario's segments (then ``mode`` is the first one's)
    safety: Safety | None = None  # a scripted scenario's limits

    @property
    def modes_used(self) -> tuple[int, ...]:
        """Every mode the scenario sets (its segments' or its one mode)."""
        return tuple(sorted({s.mode for s in self.segments})) if self.segments else (self.mode,)

    @property
    def disturbances_enabled(self) -> bool:
        return bool(self.disturbances.get('enabled', True))

    @property
    def noise_enabled(self) -> bool:
        return bool(self.noise.get('enabled', True))

    def with_options(
        self, seed: int | None = None, duration: float | None = None, disturbances: bool | None = None
    ) -> Scenario:
        """A copy with the command line's overrides applied (this one is unchanged)."""
        out = self
        if seed is not None:
            out = replace(out, seed=int(seed))
        if duration is not None:
            first = self.events.set_mode if self.segments else self.events.waypoints
            if not (math.isfinite(duration) and duration > first):
                what = 'the first segment starts' if self.segments else 'the waypoints are sent'
                raise ScenarioError(
                    f'{self.source}: duration must exceed the time {what} ({first:g} s), got {duration!r}'
                )
            out = replace(out, duration=float(duration))
        if disturbances is not None:
            out = replace(out, disturbances=MappingProxyType({**out.disturbances, 'enabled': bool(disturbances)}))
        return out


# ------------------------------------------------------------------------------------------------------------
def shipped_scenarios() -> tuple[str, ...]:
    root = resources.files('sim') / 'scenarios'
    return tuple(sorted(e.name[:-5] for e in root.iterdir() if e.name.endswith('.yaml')))


def scenario_mapping(scenario: str | Path) -> tuple[dict[str, Any], str]:
    """A shipped scenario name or a YAML path -> (its raw mapping, source label), not yet validated."""
    text = str(scenario)
    if text in shipped_scenarios():
        entry = resources.files('sim') / 'scenarios' / f'{text}.yaml'
        return _read(entry, f'{text}.yaml'), f'{text}.yaml'
    path = Path(text)
    if not path.suffix and not path.exists():
        shipped = ', '.join(shipped_scenarios())
        raise ScenarioError(f'{text}: unknown scenario (shipped: {shipped}; or give a YAML path)')
    return _read(path, text), text


def load_scenario(scenario: str | Path, overlay: Mapping[str, Any] | None = None) -> Scenario:
    """A shipped scenario name (``simulation1``) or a path to a YAML file -> frozen Scenario.

    ``overlay`` (nested, dotted keys allowed: ``{'plant.physics.cdl.scale': 0.8}``) is deep-merged into the file's
    mapping before validation: ``sim run --set`` and the campaign variants (sim.campaign) use it."""
    data, source = scenario_mapping(scenario)
    if overlay:
        data = apply_overlay(data, overlay, source)
        source = f'{source} (with overrides)'
    return parse_scenario(data, source)


def unflatten_dotted(overlay: Mapping[str, Any], source: str = '<overlay>') -> dict[str, Any]:
    """``{'a.b': 1, 'a': {'c': 2}}`` -> ``{'a': {'b': 1, 'c': 2}}`` (proc_control.config.loader.unflatten_dotted)."""
    return _unflatten_dotted(overlay, source, ScenarioError)


def apply_overlay(data: Mapping[str, Any], overlay: Mapping[str, Any], source: str = '<overlay>') -> dict[str, Any]:
    """A new scenario mapping: ``overlay`` (dotted keys allowed) deep-merged into ``data`` (overlay wins)."""
    return merge(data, unflatten_dotted(overlay, source))


def shipped_overlays() -> tuple[str, ...]:
    """Names of the overlays shipped in ``sim/overlays/`` (e.g. identification_truth: issue 16's hidden plant)."""
    root = resources.files('sim') / 'overlays'
    return tuple(sorted(e.name[:-5] for e in root.iterdir() if e.name.endswith('.yaml')))


def read_overlay(overlay: str | Path) -> dict[str, Any]:
    """A shipped overlay name or a YAML path -> its mapping (scenario keys, nested or dotted), not yet validated."""
    text = str(overlay)
    if text in shipped_overlays():
        return _read(resources.files('sim') / 'overlays' / f'{text}.yaml', f'{text}.yaml')
    path = Path(text)
    if not path.suffix and not path.exists():
        raise ScenarioError(f'{text}: unknown overlay (shipped: {", ".join(shipped_overlays())}; or give a YAML path)')
    return _read(path, text)


def scenario_overrides(overlays: list[str] | tuple[str, ...], sets: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """``--overlay FILE`` mappings merged in order, then the ``--set KEY=VALUE`` options on top (they win)."""
    out: dict[str, Any] = {}
    for overlay in overlays:
        out = apply_overlay(out, read_overlay(overlay), str(overlay))
    return apply_overlay(out, parse_set_options(sets), '--set') if sets else out


def parse_set_options(items: list[str] | tuple[str, ...]) -> dict[str, Any]:
    """``--set KEY=VALUE`` options -> an overlay; VALUE is YAML (``0.8``, ``true``, ``[0, 0, 0.01]``)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition('=')
        key = key.strip()
        if not sep or not key:
            raise ScenarioError(f'--set {item!r}: expected KEY=VALUE (e.g. plant.physics.cdl.scale=0.8)')
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ScenarioError(f'--set {key}: value {text!r} is not valid YAML ({exc})') from None
        if key in out:
            raise ScenarioError(f'--set {key}: given twice')
        out[key] = value
    return out


def _read(entry: Any, source: str) -> dict[str, Any]:
    return read_yaml_mapping(entry, source, ScenarioError)


class _Reader:
    """Typed access with errors naming the file and the key."""

    def __init__(self, data: Mapping[str, Any], source: str, prefix: str = '') -> None:
        self.data = data
        self.source = source
        self.prefix = prefix

    def fail(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f'{self.source}: {self.prefix}{key}: {problem}')

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def sub(self, key: str) -> _Reader:
        value = self.data.get(key, {})
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise self.fail(key, f'expected a mapping, got {value!r}')
        return _Reader(value, self.source, f'{self.prefix}{key}.')

    def number(self, key: str, default: Any = ..., positive: bool = False, minimum: float | None = None) -> float:
        if key not in self.data:
            if default is ...:
                raise self.fail(key, 'missing')
            return default
        return check_number(self.data[key], lambda p: self.fail(key, p), positive, minimum)

    def integer(self, key: str, default: Any = ..., choices: tuple[int, ...] | None = None) -> int:
        value = self.number(key, default)
        if value != int(value):
            raise self.fail(key, f'expected an integer, got {value:g}')
        if choices is not None and int(value) not in choices:
            raise self.fail(key, f'must be one of {", ".join(map(str, choices))}, got {int(value)}')
        return int(value)

    def boolean(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, f'expected true or false, got {value!r}')
        return value

    def vector(self, key: str, length: int, default: Any = ...) -> np.ndarray:
        if key not in self.data:
            if default is ...:
                raise self.fail(key, 'missing')
            return _frozen(default)
        value = self.data[key]
        if not isinstance(value, (list, tuple)) or len(value) != length:
            raise self.fail(key, f'expected a list of {length} numbers, got {value!r}')
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value):
            raise self.fail(key, f'expected finite numbers, got {value!r}')
        return _frozen(value)

    def unknown(self, known: set[str]) -> None:
        extra = sorted(str(k) for k in self.data if k not in known)
        if extra:
            raise self.fail(extra[0], f'unknown key (known: {", ".join(sorted(known))})')


def parse_scenario(data: Mapping[str, Any], source: str = '<scenario>') -> Scenario:
    """Validate a scenario mapping (as loaded from YAML) and freeze it."""
    r = _Reader(data, source)
    r.unknown(
        {
            'name', 'description', 'duration', 'seed', 'start', 'mode', 'waypoints', 'interpolation_method',
            'events', 'rates', 'disturbances', 'current', 'noise', 'gate', 'pole', 'acceptance', 'plant', 'twist',
            'segments', 'safety',
            'pinger', 'vision_target', 'align_approach',
        }
    )  # fmt: skip
    name = data.get('name', Path(source).stem)
    if not isinstance(name, str) or not name:
        raise r.fail('name', f'expected a non-empty string, got {name!r}')
    description = data.get('description', '')
    if not isinstance(description, str):
        raise r.fail('description', 'expected a string')

    s = r.sub('start')
    s.unknown({'position', 'orientation', 'at_surface'})
    start = StartPose(
        s.vector('position', 3, [0.0, 0.0, 0.0]),
        s.vector('orientation', 3, [0.0, 0.0, 0.0]),
        s.boolean('at_surface', False),
    )

    e = r.sub('events')
    e.unknown({'kill_switch', 'set_mode', 'waypoints'})
    events = Events(
        e.number('kill_switch', 0.0, minimum=0.0), e.number('set_mode', 0.5, minimum=0.0),
        e.number('waypoints', 1.0, minimum=0.0),
    )  # fmt: skip
    if not events.kill_switch <= events.set_mode <= events.waypoints:
        raise e.fail('set_mode', 'events must come in the order kill_switch <= set_mode <= waypoints')

    rates = _rates(r.sub('rates'))
    segments: tuple[Segment, ...] = ()
    safety = None
    if r.has('segments'):
        for key in ('mode', 'waypoints', 'twist'):
            if key in data:
                raise r.fail(key, 'a scenario with segments gives its modes, waypoints and twists in the segments')
        try:
            segments = parse_segments(data['segments'], events.set_mode, lambda m, where: _waypoint(r, m, where))
        except SegmentError as exc:
            raise ScenarioError(f'{source}: {exc}') from None
        waypoints: tuple[Waypoint, ...] = ()
        mode = segments[0].mode
        safety = _safety(r.sub('safety'))
        duration = r.number('duration', segments[-1].end, positive=True)
        if duration <= events.set_mode:
            raise r.fail('duration', f'must exceed events.set_mode ({events.set_mode:g} s), got {duration:g}')
    else:
        if r.has('safety'):
            raise r.fail('safety', 'belongs to a scenario with segments')
        waypoints = _waypoints(r, data.get('waypoints')) if 'waypoints' in data else ()
        mode = r.integer('mode')
        if mode < 0 or mode > 255:
            raise r.fail('mode', f'a mode is a uint8, got {mode}')
        duration = r.number('duration', positive=True)
        if duration <= events.waypoints:
            raise r.fail('duration', f'must exceed events.waypoints ({events.waypoints:g} s), got {duration:g}')

    disturbances = _passthrough(r, 'disturbances')
    noise = _passthrough(r, 'noise')
    gate = None
    if r.has('gate'):
        g = r.sub('gate')
        g.unknown({'position', 'width', 'height'})
        gate = Gate(g.vector('position', 3), g.number('width', positive=True), g.number('height', None, positive=True))
    pole = None
    if r.has('pole'):
        p = r.sub('pole')
        p.unknown({'position'})
        pole = Pole(p.vector('position', 2))
    a = r.sub('acceptance')
    a.unknown({*METRIC_THRESHOLDS, 'target_reached', 'gate_passed_both_ways'})
    acceptance = {k: a.number(k, minimum=0.0) for k in METRIC_THRESHOLDS if k in a.data}
    for flag in ('target_reached', 'gate_passed_both_ways'):
        if flag in a.data:
            acceptance[flag] = a.boolean(flag, False)
    if acceptance.get('gate_passed_both_ways') and gate is None:
        raise a.fail('gate_passed_both_ways', 'needs a gate')

    twist = _twist(r, data.get('twist'), duration, rates.twist)
    try:
        pinger = parse_pinger(data.get('pinger'))
        vision = parse_vision(data.get('vision_target'))
    except TargetSettingsError as exc:
        raise ScenarioError(f'{source}: {exc}') from None
    if vision is not None:
        ratio = rates.plant / vision.rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise r.fail('vision_target.rate', f'{vision.rate:g} Hz must divide the plant rate {rates.plant:g} Hz')
    approach = None
    if r.has('align_approach'):
        ap = r.sub('align_approach')
        ap.unknown({'t', 'depth'})
        approach = (ap.number('t', minimum=0.0), ap.number('depth'))
    try:
        plant = parse_plant(data.get('plant'))
    except PlantSettingsError as exc:
        raise ScenarioError(f'{source}: {exc}') from None
    return Scenario(
        name=name,
        source=source,
        description=description.strip(),
        duration=duration,
        seed=r.integer('seed', 0),
        start=start,
        mode=mode,
        waypoints=waypoints,
        interpolation_method=r.integer('interpolation_method', 0, INTERPOLATIONS),
        events=events,
        rates=rates,
        disturbances=disturbances,
        current_ned=r.vector('current', 3, [0.0, 0.0, 0.0]),
        noise=noise,
        gate=gate,
        pole=pole,
        acceptance=MappingProxyType(acceptance),
        plant=plant,
        twist=twist,
        segments=segments,
        safety=safety,
        pinger=pinger,
        vision_target=vision,
        align_approach=approach,
    )


def _waypoint(r: _Reader, item: Any, where: str) -> Waypoint:
    """One AddPose mapping, parsed and checked by the trajectory package (one definition of a waypoint)."""
    try:
        wp = Waypoint.from_mapping(dict(item) if isinstance(item, Mapping) else item, where)
        validate_waypoint(wp, 0)
    except TrajectoryError as exc:
        raise r.fail(where, str(exc)) from None
    return wp


def _safety(r: _Reader) -> Safety:
    d = Safety()
    names = ('max_depth', 'min_depth', 'max_speed', 'max_rate', 'max_tilt_deg')
    r.unknown(set(names))
    out = Safety(**{n: r.number(n, getattr(d, n), positive=True) for n in names})
    if out.min_depth >= out.max_depth:
        raise r.fail('min_depth', f'must be below max_depth ({out.max_depth:g} m), got {out.min_depth:g}')
    return out


def _twist(r: _Reader, value: Any, duration: float, rate: float) -> tuple[TwistSegment, ...]:
    """The ``twist:`` list (module docstring): each segment one axis, one shape, inside the run."""
    if value is None:
        return ()
    if not isinstance(value, list):
        raise r.fail('twist', 'expected a list of segments like {axis: surge, start: 2, duration: 3, step: 0.5}')
    out = []
    for i, item in enumerate(value):
        key = f'twist[{i}]'
        if not isinstance(item, Mapping):
            raise r.fail(key, f'expected a mapping, got {item!r}')
        s = _Reader(item, r.source, f'{r.prefix}{key}.')
        s.unknown({'axis', 'start', 'duration', *TWIST_SHAPES})
        axis = item.get('axis')
        if axis not in TWIST_AXES:
            raise s.fail('axis', f'must be one of {", ".join(TWIST_AXES)}, got {axis!r}')
        shapes = [k for k in TWIST_SHAPES if k in item]
        if len(shapes) != 1:
            raise s.fail('step', f'give exactly one of {", ".join(TWIST_SHAPES)}, got {shapes or "none"}')
        shape = shapes[0]
        start, length = s.number('start', minimum=0.0), s.number('duration', positive=True)
        if start + length > duration + 1e-9:
            raise s.fail('duration', f'the segment ends at {start + length:g} s, after the run ({duration:g} s)')
        f0 = f1 = 0.0
        if shape == 'chirp':
            c = s.sub('chirp')
            c.unknown({'amplitude', 'f0', 'f1'})
            amplitude, f0, f1 = c.number('amplitude'), c.number('f0', positive=True), c.number('f1', positive=True)
            if max(f0, f1) > rate / 4:
                raise c.fail('f1', f'{max(f0, f1):g} Hz: at most a quarter of rates.twist ({rate:g} Hz) is sampled')
        else:
            amplitude = s.number(shape)
        if abs(amplitude) > 1.0:
            raise s.fail(shape, f'a twist axis is in [-1, 1] (full stick), got {amplitude:g}')
        out.append(TwistSegment(TWIST_AXES.index(axis), start, length, shape, amplitude, f0, f1))
    return tuple(out)


def _waypoints(r: _Reader, value: Any) -> tuple[Waypoint, ...]:
    """AddPose mappings, parsed and checked by the trajectory package (one definition of a waypoint)."""
    if not isinstance(value, list) or not value:
        raise r.fail('waypoints', 'expected a non-empty list of AddPose mappings')
    out = []
    for i, item in enumerate(value):
        try:
            wp = Waypoint.from_mapping(dict(item) if isinstance(item, Mapping) else item, f'waypoints[{i}]')
            validate_waypoint(wp, i)
        except TrajectoryError as exc:
            raise r.fail(f'waypoints[{i}]', str(exc)) from None
        out.append(wp)
    return tuple(out)


def _rates(r: _Reader) -> Rates:
    r.unknown({'plant', 'imu', 'dvl', 'depth', 'truth', 'twist'})
    d = Rates()
    rates = Rates(
        plant=r.number('plant', d.plant, positive=True),
        imu=r.number('imu', d.imu, positive=True),
        dvl=r.number('dvl', d.dvl, positive=True),
        depth=r.number('depth', d.depth, positive=True),
        truth=r.number('truth', d.truth, positive=True),
        twist=r.number('twist', d.twist, positive=True),
    )
    for name in ('imu', 'dvl', 'depth', 'truth', 'twist'):
        ratio = rates.plant / getattr(rates, name)
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise r.fail(name, f'{getattr(rates, name):g} Hz must divide the plant rate {rates.plant:g} Hz')
    return rates


def _passthrough(r: _Reader, key: str) -> Mapping[str, Any]:
    """Settings handed to another module (disturbances, noise): a mapping with an optional ``enabled`` flag."""
    sub = r.sub(key)
    sub.boolean('enabled', True)
    return MappingProxyType({'enabled': True, **sub.data})
