"""The closed loop in simulated time: control node + plant + emulated sensors on one bus, one SimClock.

What runs, in one thread, deterministic for a seed:
- one physics timer at the plant rate: step the plant with the latest thrust command (zero-order hold) over one
  tick, then publish the sensors due at this tick (sim.sensors) and the true state (topic key ``sim_truth``);
- the control node (proc_control.node.ControlNode) with its own control timer at cfg.mpc.ts, seeing only the bus;
- the scenario's events: kill switch released (latched, data true = not killed), the mode, then the waypoints
  (one MultiAddPose for a trajectory mode, AddPose messages for a single-waypoint mode; none when the scenario has
  none), and the scripted twist (``twist:``, on /spacenav/twist at rates.twist while a segment is active, then zero).
The plant is driven by the node's exact thrust (topic key ``thrust_command``, N, unrounded), never by the rounded
telemetry. The plant, its seeding and the tick are sim.loop's (shared with sim.live and sim.hil). Every message
on the bus goes to the run's bag and to the metrics' log.

``realtime_factor`` = simulated seconds / wall-clock seconds of the closed loop itself (``Executor.run_until``,
which includes the plant, the sensors, the node, the bag writer and the log), without setup, the bag's
finalisation and the plots.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.writer import BagRecorder
from proc_control.config import Behaviour, VehicleConfig
from proc_control.messages import Bus, Executor, Publisher, SimClock, TopicMap, default_types
from proc_control.messages.clock import Clock, Timer
from proc_control.messages.convert import quat_to_ros
from proc_control.model.state import QUATERNION
from proc_control.node import ControlNode, NodeOptions
from sim.loop import PlantLoop
from sim.metrics import Limits, LogCollector, RunLog, check_acceptance, compute_metrics
from sim.plant import Plant
from sim.scenario import Scenario, TwistSegment, addpose_msg, align_target, twist_at
from sim.segments import WAYPOINT_DELAY, Segment, check_twist_range, segment_report
from sim.sensors import EmulatedSensors
from sim.truth import initial_state

_ONCE = 1e9  # s, period of a one-shot timer (cancelled when it fires)


@dataclass(frozen=True)
class RunResult:
    """Outcome of ``sim run``: the scenario, its metrics, the log, the bag and the wall time (s)."""

    scenario: Scenario
    metrics: dict[str, Any]
    log: RunLog
    bag: Path | None
    wall_s: float  # closed loop only (see module docstring)


def topic_map(cfg: VehicleConfig) -> TopicMap:
    topics = TopicMap.default()
    return topics.remapped(cfg.topics) if cfg.topics else topics


def at(clock: Clock, t: float, callback: Callable[[float], None]) -> Timer:
    """Call ``callback(t)`` once, at clock time ``t``; returns the timer (cancel it to call nothing)."""
    holder: list[Any] = []

    def fire(now: float) -> None:
        holder[0].cancel()
        callback(now)

    holder.append(clock.add_timer(_ONCE, fire, start=t))
    return holder[0]


def publish_at(clock: Clock, t: float, publisher: Publisher, msg: Any) -> Timer:
    """Publish ``msg`` (bound now) once, at clock time ``t``."""

    def fire(_t: float) -> None:
        publisher.publish(msg)

    return at(clock, t, fire)


def schedule_events(
    bus: Bus, topics: TopicMap, cfg: VehicleConfig, scenario: Scenario, x0: np.ndarray, t0: float = 0.0
) -> list[Timer]:
    """The scenario's events on ``bus.clock`` at t0 + their times: start pose and kill switch released (latched,
    data true = not killed), the mode, then the waypoints (MultiAddPose for a trajectory mode, AddPose messages for
    a single-waypoint mode). Shared by the simulated-time loop, sim.live and sim.hil."""
    s, T, clock = scenario, bus.types, bus.clock
    ev = s.events
    kill = bus.advertise(topics.name('kill_switch'), topics['kill_switch'].typename, latched=True)
    mode = bus.advertise(topics.name('set_mode'), topics['set_mode'].typename)
    start = bus.advertise(topics.name('start_simulation'), topics['start_simulation'].typename)
    pose = T.new(
        'geometry_msgs/Pose',
        position=T.new('geometry_msgs/Point', x=float(x0[0]), y=float(x0[1]), z=float(x0[2])),
        orientation=quat_to_ros(T, x0[QUATERNION]),
    )
    # The simulator tells the node where the vehicle starts (SONIA's /proc_simulation/start_simulation): dead
    # reckoning has no absolute x, y otherwise.
    timers = [
        at(clock, t0 + ev.kill_switch, lambda _t: start.publish(pose)),
        at(clock, t0 + ev.kill_switch, lambda _t: kill.publish(T.new('std_msgs/Bool', data=True))),
    ]
    if not s.segments:
        timers.append(at(clock, t0 + ev.set_mode, lambda _t: mode.publish(T.new('std_msgs/UInt8', data=s.mode))))
    declared = s.plant.thrusters.declared_failed
    if declared:  # the scenario's failed thrusters, told to the controller as an operator would (latched)
        spec = topics['thrusters_failed']
        failed = bus.advertise(spec.name, spec.typename, latched=True)
        flags = [1 if i in declared else 0 for i in range(cfg.n_thrusters)]
        timers.append(at(clock, t0, lambda _t: failed.publish(T.new(spec.typename, data=np.array(flags, np.uint8)))))
    if s.twist:
        timers += schedule_twist(bus, topics, scenario, t0)
    if s.align_approach is not None:  # the alignment mode's approach command (std_msgs/Float32: the depth)
        spec, (t_ap, depth) = topics['align_approach'], s.align_approach
        approach = bus.advertise(spec.name, spec.typename)
        timers.append(at(clock, t0 + t_ap, lambda _t: approach.publish(T.new(spec.typename, data=float(depth)))))
    behaviour = cfg.modes[s.mode].behaviour if s.mode in cfg.modes else None
    if s.segments:
        return timers + _schedule_segments(bus, topics, cfg, s, t0)
    if not s.waypoints:
        return timers
    if behaviour is Behaviour.SINGLE_WAYPOINT:
        add = bus.advertise(topics.name('add_pose'), topics['add_pose'].typename)

        def add_waypoints(_t: float) -> None:
            for w in s.waypoints:
                add.publish(addpose_msg(T, w))

        timers.append(at(clock, t0 + ev.waypoints, add_waypoints))
    else:
        multi = bus.advertise(topics.name('multi_addpose'), topics['multi_addpose'].typename)
        msg = T.new(
            'sonia_common/MultiAddPose',
            interpolation_method=s.interpolation_method,
            pose=[addpose_msg(T, w) for w in s.waypoints],
        )
        timers.append(at(clock, t0 + ev.waypoints, lambda _t: multi.publish(msg)))
    return timers


def schedule_twist(
    bus: Bus, topics: TopicMap, scenario: Scenario, t0: float = 0.0, segments: tuple[TwistSegment, ...] | None = None
) -> list[Timer]:
    """The scenario's scripted twist on the ``spacenav`` topic: every 1/rates.twist s from the first segment's start
    to the last one's end, then one zero twist (the stick released). ``segments``: these instead of
    ``scenario.twist`` (a scripted scenario's, from :func:`segment_twists`)."""
    T, clock = bus.types, bus.clock
    segments = scenario.twist if segments is None else segments
    spec = topics['spacenav']
    pub = bus.advertise(spec.name, spec.typename)
    first, last = min(g.start for g in segments), max(g.end for g in segments)

    def twist(v: np.ndarray) -> Any:
        vec = [T.new('geometry_msgs/Vector3', x=float(v[i]), y=float(v[i + 1]), z=float(v[i + 2])) for i in (0, 3)]
        return T.new('geometry_msgs/Twist', linear=vec[0], angular=vec[1])

    holder: list[Timer] = []
    n_last = math.floor((last - first) * scenario.rates.twist + 1e-9)  # index of the last tick inside the segments

    def tick(t: float) -> None:
        k = round((t - t0 - first) * scenario.rates.twist)
        if k > n_last:
            holder[0].cancel()
            pub.publish(twist(np.zeros(6)))
            return
        pub.publish(twist(twist_at(segments, t - t0)))

    holder.append(clock.add_timer(1.0 / scenario.rates.twist, tick, start=t0 + first))
    return holder


def net_buoyancy_twist(cfg: VehicleConfig) -> float:
    """The heave twist (open loop, normalised) that cancels the vehicle file's net buoyancy: (B − W)/max_force."""
    return (cfg.physics.buoyancy - cfg.physics.weight) / cfg.manual.max_force


def scenario_problem(cfg: VehicleConfig, scenario: Scenario) -> str | None:
    """Why the scenario cannot run on this vehicle (a mode it sets is not in the table, a scripted twist the node
    would clip), or None. Every world asks it before it starts (sim run, sim hil, proc_control run --sim, campaigns)."""
    for mode in scenario.modes_used:
        if mode not in cfg.modes:
            return f'{scenario.source}: mode {mode} is not in {cfg.source} (modes {sorted(cfg.modes)})'
    if scenario.segments:
        problem = check_twist_range(scenario.segments, net_buoyancy_twist(cfg))
        if problem:
            return f'{scenario.source}: {problem}'
    return None


def segment_twists(segments: tuple[Segment, ...], trim: float) -> tuple[TwistSegment, ...]:
    """A scripted scenario's twists (sim.segments, trim = :func:`net_buoyancy_twist`) as steps of the scenario's
    scripted-twist form (sim.scenario.TwistSegment): one step per axis and piece of constant twist."""
    out = []
    for seg in segments:
        changes = seg.twists(trim)
        for k, (t, v) in enumerate(changes):
            end = changes[k + 1][0] if k + 1 < len(changes) else seg.end
            out += [TwistSegment(i, t, end - t, 'step', float(v[i])) for i in range(6) if v[i] != 0.0 and end > t]
    return tuple(out)


def _schedule_segments(bus: Bus, topics: TopicMap, cfg: VehicleConfig, s: Scenario, t0: float) -> list[Timer]:
    """A scripted scenario's segments (sim.segments): each segment's set_mode at its start, its AddPose
    WAYPOINT_DELAY s later, its twist on /spacenav/twist as the scripted twist is sent (:func:`schedule_twist`)."""
    T, clock = bus.types, bus.clock
    mode = bus.advertise(topics.name('set_mode'), topics['set_mode'].typename)
    add = bus.advertise(topics.name('add_pose'), topics['add_pose'].typename)
    timers: list[Timer] = []
    twists = segment_twists(s.segments, net_buoyancy_twist(cfg))
    if twists:
        timers += schedule_twist(bus, topics, s, t0, twists)
    for seg in s.segments:
        number = T.new('std_msgs/UInt8', data=seg.mode)
        timers.append(publish_at(clock, t0 + seg.start, mode, number))
        if seg.waypoint is not None:
            pose = addpose_msg(T, seg.waypoint)
            timers.append(publish_at(clock, t0 + seg.start + WAYPOINT_DELAY, add, pose))
    return timers


class ClosedLoop:
    """Builds the loop on a fresh bus; ``run()`` advances it to the scenario's end. Use once."""

    def __init__(self, cfg: VehicleConfig, scenario: Scenario, bag_path: Path | None = None) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.types = types = default_types()
        self.topics = topics = topic_map(cfg)
        self.clock = SimClock(0.0)
        self.bus = bus = Bus(types, self.clock)
        self.collector = LogCollector(topics)
        bus.add_tap(self.collector.add)
        self.loop = PlantLoop(cfg, scenario, bus, topics, strict=True)
        self.dt = self.loop.dt
        self.model = self.loop.model
        self.loop.subscribe_thrust(queue_size=None)
        # The node after the plant's subscriptions; it registers its own control timer on the clock.
        self.node = ControlNode(cfg, bus, topics, NodeOptions(simulated_time=True))
        self.clock.add_timer(self.dt, self.loop.tick, start=0.0)
        schedule_events(bus, topics, cfg, scenario, initial_state(scenario, self.model))
        # Last, so that a part refusing its settings above leaves no temporary bag behind.
        self.recorder: BagRecorder | None = None
        if bag_path is not None:
            latched = [s.name for s in topics if s.latched]
            self.recorder = BagRecorder(bag_path, types, latched=latched)
            bus.add_tap(self.recorder.record)

    @property
    def plant(self) -> Plant:
        return self.loop.plant

    @property
    def sensors(self) -> EmulatedSensors:
        assert self.loop.sensors is not None
        return self.loop.sensors

    @property
    def u(self) -> np.ndarray:
        """The thrust command the plant holds (N)."""
        return self.loop.u

    @property
    def thrust_commands(self) -> int:
        return self.loop.thrust_commands

    def run(self) -> RunResult:
        executor = Executor(self.bus)
        start = time.perf_counter()
        try:
            executor.run_until(self.scenario.duration)
        except Exception:
            self.close(abort=True)
            raise
        wall = time.perf_counter() - start
        bag = self.close()
        log = self.collector.log()
        metrics = compute_metrics(
            log,
            Limits.from_mpc(self.cfg.mpc),
            self.scenario.name,
            self.scenario.duration,
            gate=self.scenario.gate,
            reference_lead_s=self.cfg.mpc.ts,
            realtime_factor=self.scenario.duration / wall if wall > 0 else None,
            target=align_target(self.scenario),
        )
        metrics['vehicle'] = self.cfg.source
        metrics['seed'] = self.scenario.seed
        metrics['disturbances'] = self.scenario.disturbances_enabled
        metrics['thrust_commands'] = self.thrust_commands
        metrics['wall_s'] = round(wall, 3)
        if self.scenario.segments and self.scenario.safety is not None:
            metrics.update(segment_report(self.scenario.segments, self.scenario.safety, log.t_truth, log.x_truth))
        if self.scenario.acceptance:
            checks = check_acceptance(metrics, self.scenario.acceptance)
            metrics['acceptance'] = checks
            metrics['accepted'] = all(c['passed'] for c in checks.values())
        return RunResult(self.scenario, metrics, log, bag, wall)

    def close(self, abort: bool = False) -> Path | None:
        close = getattr(self.node, 'close', None)
        if close is not None:
            close()
        if self.recorder is None:
            return None
        if abort:
            self.recorder.abort()
            return None
        return self.recorder.close()


def run_scenario(cfg: VehicleConfig, scenario: Scenario, bag_path: Path | None = None) -> RunResult:
    """Build the closed loop, run it to the scenario's end, return metrics, time series and the bag's path."""
    return ClosedLoop(cfg, scenario, bag_path).run()
