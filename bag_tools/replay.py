"""Replay a recording through the unchanged control process on bag time, record what it publishes, compare.

The loop (one thread, SimClock, deterministic): for each recorded input in time order, run the executor up to its
record time, then publish it on the bus; at the end run up to the last record time. Which timers fire before an
input recorded at the very same time as a timer (within ``EPS``) is taken from the recording when it holds the
node's own control outputs (``MARKER_KEYS``): a recorded output at T means the node's step at T ran at that point
of the stream. Without them timers go first (as the simulator runs them). The clock starts one whole number of
control periods before the first recorded control output, so the node's timers fall where the recorded ones did.

Recorded outputs of the node (topic map direction 'out') are never fed back; thruster PWM (µs) and the exact
thrust (N) recorded are compared with the new ones (zero-order hold of the new command at each recorded time).
Memory stays bounded: messages stream from the reader to the writer, and plot series are decimated.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.adapters import AdapterError, make_adapter
from bag_tools.analysis import looks_like_euler_degrees
from bag_tools.decoding import Decoder
from bag_tools.reader import BagReader, open_reader
from bag_tools.writer import BagRecorder
from proc_control.config import Behaviour, VehicleConfig
from proc_control.messages import Bus, Envelope, Executor, MessageError, SimClock, TopicMap
from proc_control.messages.convert import odometry_state
from proc_control.messages.types import MessageTypes
from proc_control.model.state import POSE

EPS = 1e-6  # s: record times this close to a timer's due time count as simultaneous
MARKER_KEYS = ('thrust_command', 'thruster_pwm', 'thruster_newton')
SENSOR_KEYS = ('imu', 'dvl', 'depth')
REFERENCE_KEYS = (
    'set_mode',
    'add_pose',
    'multi_addpose',
    'send_trajectory_list',
    'seed_add_pose',
    'compute_trajectory',
)
PROBE = 300  # odometry messages looked at to detect a legacy encoding


def recorded_vehicle(source: str | Path, types: MessageTypes, topics: TopicMap) -> tuple[str, str] | None:
    """(shipped vehicle, why) when the recording itself tells which vehicle it comes from, else None.

    AUV7's proc_navigation wrote Euler angles in degrees into the odometry quaternion (``looks_like_euler_degrees``);
    AUV8's stack never did. Probes the first ``PROBE`` odometry messages.
    """
    odom = topics['odometry_in'].name
    with open_reader(source) as reader:
        cids = {c for c, conn in reader.connections.items() if conn.topic == odom}
        if not cids:
            return None
        decoder = Decoder(types, reader.connections)
        n = euler = 0
        for _, cid, data in reader.messages(topics={odom}):
            if cid not in cids or not decoder.can_decode(cid):
                continue
            try:
                msg = decoder.decode(cid, data)
            except MessageError:
                continue
            n += 1
            euler += looks_like_euler_degrees(msg.pose.pose.orientation)
            if n >= PROBE:
                break
    if n and euler >= 0.9 * n:
        why = f'{odom} holds Euler angles in degrees in its quaternion ({euler}/{n} probed): AUV7 proc_navigation'
        return 'auv7', why
    return None


class ReplayError(Exception):
    """The recording cannot be replayed meaningfully (the message says why and what to do)."""


@dataclass(frozen=True)
class ReplayOptions:
    """Choices of a replay: state source, legacy adapter, reference, remaps, what to record and plot."""

    state_from: str | None = None  # None: sensors when IMU and DVL are recorded, else odometry
    adapter: str = 'auto'  # 'auto' (use a detected one and report it), 'none' (refuse legacy data), or a name
    reference: str = 'auto'  # 'auto' (recorded set_mode/waypoints, else hold), 'hold', or a waypoints YAML path
    remap: tuple[tuple[str, str], ...] = ()  # recorded topic name -> name fed to the node
    record_inputs: bool = False
    compression: str = 'none'
    plot_points: int = 4000


class Decimated:
    """A time series kept to at most ``limit`` points (every 2^k-th sample), whatever its length."""

    def __init__(self, limit: int) -> None:
        self.limit = max(limit, 16)
        self.t: list[float] = []
        self.v: list[np.ndarray] = []
        self._stride = 1
        self._n = 0

    def wants(self) -> bool:
        """Whether the next sample will be kept (so callers build it only then)."""
        return self._n % self._stride == 0

    def skip(self) -> None:
        self._n += 1

    def add(self, t: float, v: np.ndarray) -> None:
        if self._n % self._stride == 0:
            self.t.append(t)
            self.v.append(v)
            if len(self.t) >= self.limit:
                self.t, self.v = self.t[::2], self.v[::2]
                self._stride *= 2
        self._n += 1


class _Rows:
    """Samples (tuples of 1-D arrays, each of one shape) gathered into blocks and handed to ``fold`` ``ROWS`` at a
    time: numpy's cost per call (a few µs) is paid once a block instead of once a control step. Published
    messages are not modified afterwards (the bus hands the same object to every subscriber), so a sample may
    wait for its block."""

    def __init__(self, fold: Callable[[list[tuple[np.ndarray, ...]]], None]) -> None:
        self.fold = fold
        self.rows: list[tuple[np.ndarray, ...]] = []
        self._shapes: tuple[tuple[int, ...], ...] = ()

    def add(self, *row: np.ndarray) -> None:
        shapes = tuple(a.shape for a in row)
        if shapes != self._shapes:
            self.flush()
            self._shapes = shapes
        self.rows.append(row)
        if len(self.rows) >= ROWS:
            self.flush()

    def flush(self) -> None:
        if self.rows:
            rows, self.rows = self.rows, []
            self.fold(rows)


ROWS = 512  # samples per block of _Rows


@dataclass
class Comparison:
    """Recorded vs new commands of one topic, element by element."""

    unit: str
    n: int = 0
    sum_sq: np.ndarray | None = None
    max_abs: np.ndarray | None = None
    missing: int = 0  # recorded samples with no new command yet

    def __post_init__(self) -> None:
        self._rows = _Rows(self._fold)

    def add(self, recorded: np.ndarray, new: np.ndarray | None) -> None:
        if new is None or new.shape != recorded.shape:
            self.missing += 1
            return
        self._rows.add(recorded, new)
        self.n += 1

    def _fold(self, rows: list[tuple[np.ndarray, ...]]) -> None:
        d = np.array([new for _, new in rows], dtype=float) - np.array([rec for rec, _ in rows], dtype=float)
        if self.sum_sq is None or self.max_abs is None:
            self.sum_sq, self.max_abs = np.zeros_like(d[0]), np.zeros_like(d[0])
        # accumulate adds in sample order, as one += per sample did: the same sums to the last bit
        self.sum_sq = np.add.accumulate(np.vstack([self.sum_sq[None], d * d]), axis=0)[-1]
        self.max_abs = np.maximum(self.max_abs, np.abs(d).max(axis=0))

    def to_dict(self) -> dict[str, Any]:
        self._rows.flush()
        if self.n == 0 or self.sum_sq is None or self.max_abs is None:
            return {'unit': self.unit, 'samples': 0, 'missing': self.missing}
        rms = np.sqrt(self.sum_sq / self.n)
        return {
            'unit': self.unit,
            'samples': self.n,
            'missing': self.missing,
            'rms': [float(v) for v in rms],
            'max': [float(v) for v in self.max_abs],
            'rms_all': float(np.sqrt(self.sum_sq.sum() / (self.n * self.sum_sq.size))),
            'max_all': float(self.max_abs.max()),
        }


@dataclass(frozen=True)
class ReplayPlan:
    """What a replay feeds and compares, decided from the recording before the loop starts."""

    state_from: str  # sensors | odometry
    reference: str  # recorded | hold | a waypoints file
    feed: dict[int, str]  # connection id -> topic key of the node input it feeds
    markers: dict[int, str]  # connection id -> key of a recorded control output (timer order, see module doc)
    compare: dict[int, str]  # connection id -> key of a recorded command compared with the new one
    adapter: Callable[[Any], Any] | None  # legacy odometry adapter
    # recorded: set_mode to send, (record time, mode), when the recording has no set_mode (mode from controller_info);
    # the first is sent as soon as the node has its sensors
    modes: tuple[tuple[float, int], ...] = ()


@dataclass
class ReplayResult:
    """A replay's summary (JSON-able) and its decimated time series for the plots."""

    summary: dict[str, Any]
    series: dict[str, Decimated] = field(default_factory=dict)


def _array(msg: Any) -> np.ndarray:
    return np.asarray(msg.data)


class Replay:
    """One replay of ``source`` through ``ControlNode(cfg, bus, topics)`` into ``out``. Use once."""

    def __init__(
        self,
        source: str | Path,
        out: str | Path,
        cfg: VehicleConfig,
        types: MessageTypes,
        topics: TopicMap,
        options: ReplayOptions,
    ) -> None:
        self.source = Path(source)
        self.out = Path(out)
        if self.out.exists() and self.source.exists() and self.out.resolve() == self.source.resolve():
            raise ReplayError(f'{out}: output is the input file; the input is never modified')
        self.cfg, self.types, self.topics, self.options = cfg, types, topics, options
        self.warnings: list[str] = []
        self.adapter_notes: list[str] = []
        self.adapter_name: str | None = None
        self.clock_start = 0.0

    # -- planning -----------------------------------------------------------------------------------------
    def _plan(self, reader: BagReader, decoder: Decoder) -> ReplayPlan:
        """Decide state source, adapter and what to feed; raise ReplayError when the data cannot be used."""
        tm, opts = self.topics, self.options
        remap = dict(opts.remap)
        by_topic: dict[str, list[int]] = {}
        for cid, conn in reader.connections.items():
            by_topic.setdefault(remap.get(conn.topic, conn.topic), []).append(cid)
        present = set(by_topic)
        inputs = {s.name: s for s in tm if s.direction == 'in'}
        outputs = {s.name: s for s in tm if s.direction == 'out'}
        sensors = [tm[k].name for k in SENSOR_KEYS]
        odom = tm['odometry_in'].name
        state_from = opts.state_from
        if state_from is None:
            if tm['imu'].name in present and tm['dvl'].name in present:
                state_from = 'sensors'
            elif odom in present:
                state_from = 'odometry'
            else:
                raise ReplayError(
                    f'{self.source.name}: no state inputs: neither {tm["imu"].name} + {tm["dvl"].name} nor {odom}'
                    ' are recorded (use --remap RECORDED:=EXPECTED if they are under other names)'
                )
        if state_from == 'sensors':
            missing = [n for n in sensors[:2] if n not in present]
            if missing:
                raise ReplayError(f'--state-from sensors: {", ".join(missing)} not recorded')
            skip = {odom}
        else:
            if odom not in present:
                raise ReplayError(f'--state-from odometry: {odom} not recorded')
            skip = set(sensors)
        reference = opts.reference
        modes: tuple[tuple[float, int], ...] = ()
        if reference == 'auto':
            reference = 'recorded' if tm['set_mode'].name in present else 'hold'
            commands = [tm[k].name for k in REFERENCE_KEYS if k != 'set_mode' and tm[k].name in present]
            if reference == 'hold' and commands:  # a recording started mid-mission: the mode was set before it
                modes = self._recorded_modes(reader, decoder, by_topic, commands)
                if modes:
                    reference = 'recorded'
        if reference != 'recorded':
            skip |= {tm[k].name for k in REFERENCE_KEYS}
        feed: dict[int, str] = {}
        markers: dict[int, str] = {}
        compare: dict[int, str] = {}
        for name, cids in by_topic.items():
            if name in inputs and name not in skip:
                spec = inputs[name]
                for cid in cids:
                    chk = decoder.checks[cid]
                    conn = reader.connections[cid]
                    if conn.typename != spec.typename:
                        raise ReplayError(
                            f'{conn.topic} carries {conn.typename}, the node expects {spec.typename} on {name}'
                        )
                    if chk.status not in ('current', 'legacy'):  # legacy: upgraded by the decoder (2021 AddPose)
                        raise ReplayError(
                            f'{conn.topic}: {chk.detail}; the node cannot use it (no adapter for this definition)'
                        )
                    feed[cid] = spec.key
            elif name in outputs:
                key = outputs[name].key
                for cid in cids:
                    if key in MARKER_KEYS and decoder.checks[cid].status == 'current':
                        markers[cid] = key
                        if key in ('thruster_pwm', 'thrust_command'):
                            compare[cid] = key
        adapter = self._choose_adapter(reader, decoder, state_from, odom, by_topic)
        return ReplayPlan(state_from, reference, feed, markers, compare, adapter, modes)

    def _recorded_modes(
        self, reader: BagReader, decoder: Decoder, by_topic: dict[str, list[int]], commands: list[str]
    ) -> tuple[tuple[float, int], ...]:
        """The modes the recorded node was in (controller_info's mpc_mode, each change once), for a recording
        with reference commands but no set_mode; () with a warning saying what to add when they cannot be known."""
        tm = self.topics
        info, set_mode = tm['controller_info'].name, tm['set_mode'].name
        cids = {c for c in by_topic.get(info, []) if decoder.checks[c].status == 'current'}
        changes: list[tuple[float, int]] = []
        unknown: set[int] = set()
        for t_ns, cid, data in reader.messages(topics={reader.connections[c].topic for c in cids}):
            if cid not in cids:
                continue
            try:
                mode = int(decoder.decode(cid, data).mpc_mode)
            except (MessageError, AttributeError, TypeError, ValueError):
                continue
            if mode not in self.cfg.modes:
                unknown.add(mode)
            elif not changes or changes[-1][1] != mode:
                changes.append((t_ns * 1e-9, mode))
        reader.damage = None
        what = ', '.join(commands)
        if not changes:
            why = f'no readable {info} to infer it from' if not unknown else f'{info} shows modes {sorted(unknown)}'
            self.warnings.append(
                f'the recording holds {what} but no {set_mode} and {why}: the node only HOLDS its pose and the '
                f'recorded commands are ignored; record {set_mode} (start rosbag record before the mission) or '
                f'{info}, or replay with --reference WAYPOINTS.yaml'
            )
            return ()
        modes = ' -> '.join(f'{m} (t={t:.3f})' for t, m in changes)
        self.warnings.append(
            f'no {set_mode} recorded: the mode is inferred from the recorded {info} (mpc_mode): {modes}; the first is '
            f'sent as soon as the node has its sensors, each change at its record time'
            + (f'; modes {sorted(unknown)} are not in the mode table and were skipped' if unknown else '')
        )
        return ((-math.inf, changes[0][1]), *changes[1:])

    def _choose_adapter(
        self, reader: BagReader, decoder: Decoder, state_from: str, odom: str, by_topic: dict[str, list[int]]
    ) -> Callable[[Any], Any] | None:
        if state_from != 'odometry':
            return None
        cids = set(by_topic.get(odom, []))
        n = euler = 0
        roll_s = roll_c = 0.0
        for _, cid, data in reader.messages(topics={reader.connections[c].topic for c in cids}):
            if cid not in cids:
                continue
            try:
                msg = decoder.decode(cid, data)
            except MessageError:
                continue
            o = msg.pose.pose.orientation
            n += 1
            if looks_like_euler_degrees(o):
                euler += 1
                roll_s += math.sin(math.radians(o.x))
                roll_c += math.cos(math.radians(o.x))
            if n >= PROBE:
                break
        reader.damage = None
        name = self.options.adapter
        if not euler:
            if name not in ('auto', 'none'):
                raise ReplayError(f'--adapter {name}: {odom} holds unit quaternions, not the legacy encoding')
            return None
        what = (
            f'{odom}: orientation holds Euler angles in degrees, not a quaternion ({euler}/{n} messages probed;'
            ' AUV7 proc_navigation encoding)'
        )
        if name == 'none':
            raise ReplayError(
                f'{what}: the node would read nonsense; replay with --adapter auv7-odometry'
                ' (see `python -m bag_tools info` for the details)'
            )
        mean_roll = math.degrees(math.atan2(roll_s, roll_c))
        try:
            adapter = make_adapter('auv7-odometry' if name == 'auto' else name, self.types, abs(mean_roll) > 150.0)
        except AdapterError as exc:
            raise ReplayError(str(exc)) from None
        self.adapter_notes = [what, f'mean roll {mean_roll:.1f} deg', *adapter.describe()]  # type: ignore[attr-defined]
        self.adapter_name = adapter.name  # type: ignore[attr-defined]
        return adapter

    # -- running ------------------------------------------------------------------------------------------
    def run(self, progress: Callable[[float], None] | None = None) -> ReplayResult:
        wall0 = time.perf_counter()
        with open_reader(self.source) as reader:
            decoder = Decoder(self.types, reader.connections)
            plan = self._plan(reader, decoder)
            t_first, t_marker = self._first_times(reader, plan)
            if t_first is None:
                raise ReplayError(f'{self.source.name}: no messages to replay')
            ts = self.cfg.mpc.ts
            start = t_first
            if t_marker is not None:
                k = max(1, math.ceil((t_marker - t_first) / ts - 1e-9))
                start = t_marker - k * ts
            self.clock_start = start
            clock = SimClock(start)
            bus = Bus(self.types, clock)
            executor = Executor(bus)
            out_names = {s.name for s in self.topics if s.direction == 'out'}
            record = None if self.options.record_inputs else out_names
            latched = [s.name for s in self.topics if s.latched]
            recorder = BagRecorder(self.out, self.types, self.options.compression, topics=record, latched=latched)
            try:
                result = self._loop(_Session(reader, decoder, plan, clock, bus, executor, recorder, progress))
            except BaseException:
                recorder.abort()
                raise
            recorder.close()
            damage = reader.damage
        summary = result.summary
        summary.update(
            {
                'source': str(self.source),
                'out': str(self.out),
                'vehicle': self.cfg.source,
                'clock_start': start,
                'damage': damage,
                'warnings': self.warnings,
            }
        )
        if damage:
            self.warnings.append(f'input damaged, replayed up to the damage: {damage}')
        wall = time.perf_counter() - wall0
        summary['wall_s'] = wall
        summary['realtime_factor'] = summary['duration_s'] / wall if wall > 0 else None
        return result

    def _first_times(self, reader: BagReader, plan: ReplayPlan) -> tuple[float | None, float | None]:
        first = marker = None
        used = set(plan.feed) | set(plan.markers)
        for t_ns, cid, _ in reader.messages():
            if cid not in used:
                continue
            if first is None:
                first = t_ns * 1e-9
            if cid in plan.markers:
                marker = t_ns * 1e-9
                break
            if not plan.markers:
                break
        reader.damage = None
        return first, marker

    def _loop(self, session: _Session) -> ReplayResult:
        return _Loop(self, session).run()

    @staticmethod
    def _advance(executor: Executor, clock: SimClock, t: float, last_marker: float, has_markers: bool) -> None:
        """Run timers due before an input recorded at ``t``; a timer within EPS of ``t`` runs first only if the
        recording shows the node's step there already (or holds no markers at all)."""
        while True:
            due = clock.next_due()
            if due is None or due > t + EPS:
                break
            if due < t - EPS or not has_markers or last_marker >= due - EPS:
                executor.run_until(max(due, clock.now()))
                continue
            # the recorded step at `due` comes after this input: the input goes first. Move the clock without
            # running timers (run_until would fire one due within its own 1e-12 s tolerance).
            executor.bus.spin_once()  # what was published before is delivered at its own time
            clock.set(max(min(t, due), clock.now()))
            return
        # no timer left before t: deliver what is queued at its own time, then move the clock (one bus pass
        # instead of run_until's two: this is the per-message cost of the replay)
        executor.bus.spin_once()
        if t > clock.now():
            clock.set(t)


@dataclass(frozen=True)
class _Session:
    """What one replay loop works with, built by Replay.run."""

    reader: BagReader
    decoder: Decoder
    plan: ReplayPlan
    clock: SimClock
    bus: Bus
    executor: Executor
    recorder: BagRecorder
    progress: Callable[[float], None] | None = None


@dataclass
class Saturation:
    """How long each thruster's new command sat at a limit (every command counts one control period)."""

    low: float
    high: float
    period: float  # s, the control period a command is held for
    tol: float = 0.0  # within this of a limit counts as at it
    at_limit: np.ndarray | None = None  # samples at or beyond a limit, per thruster
    any_limit: int = 0  # samples with at least one thruster at a limit
    samples: int = 0

    def __post_init__(self) -> None:
        self._rows = _Rows(self._fold)

    def add(self, v: np.ndarray) -> None:
        self._rows.add(v)
        self.samples += 1

    def _fold(self, rows: list[tuple[np.ndarray, ...]]) -> None:
        block = np.array([v for (v,) in rows])
        hit = (block <= self.low + self.tol) | (block >= self.high - self.tol)
        counts = hit.sum(axis=0)
        self.at_limit = counts if self.at_limit is None else self.at_limit + counts
        self.any_limit += int(hit.any(axis=1).sum())

    def to_json(self, unit: str) -> dict[str, Any]:
        self._rows.flush()
        at = self.at_limit if self.at_limit is not None else np.zeros(0, dtype=int)
        return {
            'unit': unit,
            'limits': [self.low, self.high],
            'samples': self.samples,
            'at_limit_s': [float(n * self.period) for n in at],
            'fraction': [float(n / self.samples) for n in at] if self.samples else [],
            'any_at_limit_s': float(self.any_limit * self.period),
        }


class _Outputs:
    """The replay's bus tap: records everything published, counts the node's outputs, keeps its latest commands,
    the time spent at the thrust and PWM limits, and the plot series."""

    def __init__(self, topics: TopicMap, recorder: BagRecorder, plot_points: int, cfg: VehicleConfig) -> None:
        self.recorder = recorder
        out_names = {s.name for s in topics if s.direction == 'out'}
        self.counts: dict[str, int] = {}
        self.new_cmd: dict[str, np.ndarray | None] = {'thruster_pwm': None, 'thrust_command': None}
        self.series = {
            'new_pwm': Decimated(plot_points),
            'recorded_pwm': Decimated(plot_points),
            'new_thrust': Decimated(plot_points),
            'state': Decimated(plot_points),
            'reference': Decimated(plot_points),
            'recorded_thrust': Decimated(plot_points),
        }
        # a thrust within 1 mN of its bound is at it (the QP's solution lands on the bound up to its tolerance)
        mpc, power = cfg.mpc, cfg.power
        self.saturation = {
            'thrust_command': Saturation(mpc.tmin, mpc.tmax, mpc.ts, tol=1e-3),
            'thruster_pwm': Saturation(power.pwm_min, power.pwm_max, mpc.ts),
        }
        # topic -> (counted as a node output, what else is kept of it: a command key, 'state', 'reference' or
        # None); a topic not in it (an input fed) is only recorded: one lookup for each message on the bus
        roles: dict[str, tuple[bool, str | None]] = {name: (True, None) for name in out_names}
        for key, name in (('thruster_pwm', topics['thruster_pwm'].name),
                          ('thrust_command', topics['thrust_command'].name),
                          ('state', topics['auv_states'].name), ('reference', topics['reference'].name)):  # fmt: skip
            if roles.get(name, (False, None))[1] is None:  # the first role listed wins
                roles[name] = (name in out_names, key)
        self._roles = roles

    def __call__(self, env: Envelope) -> None:
        self.recorder.record(env)
        role = self._roles.get(env.topic)
        if role is None:
            return
        counted, key = role
        if counted:
            self.counts[env.topic] = self.counts.get(env.topic, 0) + 1
        if key is None:
            return
        if key == 'thruster_pwm' or key == 'thrust_command':
            cmd = self.new_cmd[key] = _array(env.msg)
            self.series['new_pwm' if key == 'thruster_pwm' else 'new_thrust'].add(env.t, cmd)
            self.saturation[key].add(cmd)
            return
        series = self.series[key]
        if series.wants():
            series.add(env.t, odometry_state(env.msg)[POSE])
        else:
            series.skip()


class _Loop:
    """One pass over the recording (see the module doc): recorded control outputs place the node's steps and are
    compared, recorded inputs are fed; the summary at the end."""

    def __init__(self, replay: Replay, session: _Session) -> None:
        from proc_control.node import ControlNode, NodeOptions

        self.replay, self.s = replay, session
        tm, bus, plan = replay.topics, session.bus, session.plan
        # dict.fromkeys, not set: the keys in the plan's order, so that the summary's order is the same every run
        fed_keys, compared = dict.fromkeys(plan.feed.values()), dict.fromkeys(plan.compare.values())
        self.pubs = {k: bus.advertise(tm[k].name, tm[k].typename, tm[k].latched) for k in fed_keys}
        self.outputs = _Outputs(tm, session.recorder, replay.options.plot_points, replay.cfg)
        bus.add_tap(self.outputs)
        self.node = ControlNode(replay.cfg, bus, tm, NodeOptions(state_from=plan.state_from))
        self.comparisons = {k: Comparison('us' if k == 'thruster_pwm' else 'N') for k in compared}
        self.fed: dict[str, int] = {}
        self.dropped: dict[str, str] = {}
        self.reference = _ReferenceInjector(replay, plan.reference, bus, plan.modes)
        self.last_marker = -math.inf
        self.t_last = self.t_report = session.clock.now()

    def run(self) -> ReplayResult:
        s = self.s
        try:
            self._pass()
            end = max(self.t_last, s.clock.now(), self.last_marker if math.isfinite(self.last_marker) else self.t_last)
            s.executor.run_until(end)
            health = self.node.health()
        finally:
            self.node.close()
            s.bus.remove_tap(self.outputs)
        for topic, why in self.dropped.items():
            self.replay.warnings.append(f'{topic}: messages dropped (undecodable), first {why}')
        return ReplayResult(self._summary(end, health), self.outputs.series)

    def _marker(self, t: float, cid: int, data: bytes) -> None:
        """The node's control step at t ran at this point of the recording: run it (and any timer due within EPS
        of t) now, then compare the recorded command with the new one."""
        s = self.s
        self.last_marker = max(self.last_marker, t)
        due = s.clock.next_due()
        while due is not None and due <= t + EPS:
            s.executor.run_until(max(due, s.clock.now()))
            due = s.clock.next_due()
        if t > s.clock.now():
            s.executor.run_until(t)
        key = s.plan.compare.get(cid)
        if key is None:
            return
        try:
            recorded = _array(s.decoder.decode(cid, data))
        except MessageError as exc:
            self.replay.warnings.append(f't={t:.3f}: recorded {key} unreadable: {exc}')
            return
        self.comparisons[key].add(recorded, self.outputs.new_cmd[key])
        self.outputs.series['recorded_pwm' if key == 'thruster_pwm' else 'recorded_thrust'].add(t, recorded)

    def _routes(self) -> dict[int, tuple[str, Callable[[bytes], Any] | None, str, str]]:
        """Per fed connection: its topic key, its generated decoder (None: decoded by ``_decode``), the topic and
        type it is published under."""
        s = self.s
        routes = {}
        for cid, key in s.plan.feed.items():
            adapted = s.plan.adapter is not None and key == 'odometry_in'
            pub = self.pubs[key]
            routes[cid] = (key, None if adapted else s.decoder.fast(cid), pub.topic, pub.typename)
        return routes

    def _pass(self) -> None:
        """One pass over the recording (see the module doc). An input's work (the clock, its decoding, publishing
        it, the counts) is written here with what it reads bound to locals: besides the node, this loop is the
        replay's cost per message."""
        s = self.s
        clock, bus, executor, reference, progress = s.clock, s.bus, s.executor, self.reference, s.progress
        next_due, now, set_clock, spin_once, publish = clock.next_due, clock.now, clock.set, bus.spin_once, bus.publish
        markers, has_markers, routes, fed = s.plan.markers, bool(s.plan.markers), self._routes(), self.fed
        inject = reference.wants_input()
        t_last = self.t_last
        for t_ns, cid, data in s.reader.messages():
            route = routes.get(cid)
            if route is None:
                if cid in markers:
                    self._marker(t_ns * 1e-9, cid, data)
                continue
            t = t_ns * 1e-9
            key, fast, topic, typename = route
            due = next_due()
            if due is not None and due <= t + EPS:
                Replay._advance(executor, clock, t, self.last_marker, has_markers)
            else:  # no timer before t: what Replay._advance ends with
                spin_once()
                if t > now():
                    set_clock(t)
            if fast is None:
                msg = self._decode(t, cid, key, data)
            else:
                try:
                    msg = fast(data)
                except Exception:  # _decode decodes it again and says why it cannot
                    msg = self._decode(t, cid, key, data)
            if msg is None:
                continue
            publish(topic, msg, typename)
            fed[key] = fed.get(key, 0) + 1
            if inject:
                inject = reference.after_input(t)
            if t > t_last:
                t_last = t
            if progress is not None and t - self.t_report >= 1.0:
                progress(t - self.t_report)
                self.t_report = t
        self.t_last = t_last

    def _decode(self, t: float, cid: int, key: str, data: bytes) -> Any:
        """The recorded input (adapted when the plan says so), or None when it cannot be decoded (counted)."""
        s = self.s
        try:
            msg = s.decoder.decode(cid, data)
            if s.plan.adapter is not None and key == 'odometry_in':
                msg = s.plan.adapter(msg)
        except (MessageError, AdapterError) as exc:
            topic = s.reader.connections[cid].topic
            if topic not in self.dropped:
                self.dropped[topic] = f't={t:.3f}: {exc}'
            return None
        return msg

    def _summary(self, end: float, health: dict[str, Any]) -> dict[str, Any]:
        replay, plan = self.replay, self.s.plan
        summary: dict[str, Any] = {
            'state_from': plan.state_from,
            'reference': self.reference.describe(),
            'adapter': replay.adapter_name,
            'adapter_notes': replay.adapter_notes,
            'duration_s': end - replay.clock_start,
            'inputs_fed': self.fed,
            'outputs': self.outputs.counts,
            'comparison': {k: c.to_dict() for k, c in self.comparisons.items()},
            'node': {k: health[k] for k in ('mode', 'status', 'errors', 'refusals', 'sensor_on', 'sensor_counters')},
            'thrusters': [th.name for th in replay.cfg.physics.thrusters],
            'saturation': {
                'thrust_command': self.outputs.saturation['thrust_command'].to_json('N'),
                'thruster_pwm': self.outputs.saturation['thruster_pwm'].to_json('us'),
            },
            'control_period_s': replay.cfg.mpc.ts,
        }
        if not self.comparisons:
            summary['comparison_note'] = 'no recorded thruster commands in the input: nothing to compare'
        return summary


class _ReferenceInjector:
    """What the replay adds when the recording has no set_mode: not killed, then a mode that holds the pose at
    the moment sensor_on turns true ('hold'), or that follows the waypoints of a YAML file."""

    def __init__(self, replay: Replay, reference: str, bus: Bus, modes: tuple[tuple[float, int], ...] = ()) -> None:
        self.reference = reference
        self.bus = bus
        self.replay = replay
        self.sent_at: float | None = None
        self.mode: int | None = None
        self.sensor_on: float | None = None  # when the node said it has its sensors (inferred modes wait for it)
        self.pending = list(modes)  # inferred set_mode still to send, (record time, mode)
        self.sent: list[dict[str, Any]] = []
        tm = replay.topics
        if reference == 'recorded':
            if self.pending:
                self._sensor_on = bus.subscribe(tm['sensor_on'].name, tm['sensor_on'].typename, queue_size=10)
                self._mode = bus.advertise(tm['set_mode'].name, tm['set_mode'].typename)
            return
        tm, cfg, types = replay.topics, replay.cfg, replay.types
        self.mode = next(
            (n for n, m in sorted(cfg.modes.items()) if m.behaviour is Behaviour.TRAJECTORY and m.gains != 'runtime'),
            None,
        )
        if self.mode is None:
            raise ReplayError(f'{cfg.source}: no trajectory mode in the mode table to hold or follow a reference')
        self.waypoints = None
        if reference != 'hold':
            from proc_control.trajectory.request import WaypointFileError, load_request
            from proc_control.trajectory.waypoint import Waypoint

            try:
                _, _, interpolation, waypoints = load_request(Path(reference))
            except WaypointFileError as exc:
                raise ReplayError(f'--reference: {exc}') from None
            poses = [_addpose(types, w) for w in waypoints if isinstance(w, Waypoint)]
            self.waypoints = types.new('sonia_common/MultiAddPose', interpolation_method=interpolation, pose=poses)
        # the node says on the bus when it has its sensors (it publishes sensor_on at once when that happens)
        self._sensor_on = bus.subscribe(tm['sensor_on'].name, tm['sensor_on'].typename, queue_size=10)
        kill = bus.advertise(tm['kill_switch'].name, tm['kill_switch'].typename, latched=True)
        kill.publish(types.new('std_msgs/Bool', data=True))  # data true = not killed
        self._mode = bus.advertise(tm['set_mode'].name, tm['set_mode'].typename)
        self._multi = bus.advertise(tm['multi_addpose'].name, tm['multi_addpose'].typename)

    def wants_input(self) -> bool:
        """Whether ``after_input`` has anything left to do (the replay stops calling it once it has not)."""
        return bool(self.pending) if self.reference == 'recorded' else self.sent_at is None

    def after_input(self, t: float) -> bool:
        """Called after each input fed at ``t``; returns ``wants_input()``."""
        if self.reference == 'recorded':
            if self.pending:
                self._send_recorded_modes(t)
            return self.wants_input()
        if self.sent_at is not None:
            return False
        self.bus.spin_once()
        if any(env.msg.data for env in self._sensor_on.take()):
            self._sensor_on.close()
            types = self.replay.types
            self._mode.publish(types.new('std_msgs/UInt8', data=self.mode))
            self.bus.spin_once()
            if self.waypoints is not None:
                self._multi.publish(self.waypoints)
                self.bus.spin_once()
            self.sent_at = t
        return self.wants_input()

    def _send_recorded_modes(self, t: float) -> None:
        if self.sensor_on is None:
            self.bus.spin_once()
            if not any(env.msg.data for env in self._sensor_on.take()):
                return
            self._sensor_on.close()
            self.sensor_on = t
        while self.pending and self.pending[0][0] <= t + EPS:
            recorded_at, mode = self.pending.pop(0)
            self._mode.publish(self.replay.types.new('std_msgs/UInt8', data=mode))
            self.bus.spin_once()
            self.sent.append({'mode': mode, 'recorded_at': recorded_at if math.isfinite(recorded_at) else None,
                              'sent_at': t})  # fmt: skip

    def describe(self) -> dict[str, Any]:
        if self.reference == 'recorded':
            if not self.sent and not self.pending:
                return {'kind': 'recorded'}
            info = self.replay.topics['controller_info'].name
            return {'kind': 'recorded', 'mode_from': f'{info} (mpc_mode)', 'modes_sent': self.sent}
        return {'kind': 'hold' if self.waypoints is None else 'file', 'source': self.reference, 'mode': self.mode,
                'sent_at': self.sent_at}  # fmt: skip


def _addpose(types: MessageTypes, w: Any) -> Any:
    return types.new(
        'sonia_common/AddPose',
        position=types.new('geometry_msgs/Point', x=w.position[0], y=w.position[1], z=w.position[2]),
        orientation=types.new('geometry_msgs/Vector3', x=w.orientation[0], y=w.orientation[1], z=w.orientation[2]),
        frame=w.frame,
        speed=w.speed,
        fine=w.fine,
        rotation=w.rotation,
    )
