"""The closed loop in simulated time: control node + plant + emulated sensors on one bus, one SimClock.

What runs, in one thread, deterministic for a seed:
- one physics timer at the plant rate: step the plant with the latest thrust command (zero-order hold) over one
  tick, then publish the sensors due at this tick (sim.sensors) and the true state (topic key ``sim_truth``);
- the control node (proc_control.node.ControlNode) with its own control timer at cfg.mpc.ts, seeing only the bus;
- the scenario's events: kill switch released (latched, data true = not killed), the mode, then the waypoints
  (one MultiAddPose for a trajectory mode, AddPose messages for a single-waypoint mode).
The plant is driven by the node's exact thrust (topic key ``thrust_command``, N, unrounded), never by the rounded
telemetry. Every message on the bus goes to the run's bag and to the metrics' log.

``realtime_factor`` = simulated seconds / wall-clock seconds of the closed loop itself (``Executor.run_until``,
which includes the plant, the sensors, the node, the bag writer and the log), without setup, the bag's
finalisation and the plots.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.writer import BagRecorder
from proc_control.config import VehicleConfig
from proc_control.messages import Bus, Executor, SimClock, TopicMap, default_types
from proc_control.messages.clock import Clock, Timer
from proc_control.messages.convert import quat_to_ros, ros_quat_fields
from proc_control.model import VehicleModel
from proc_control.model.buoyancy import floating_depth
from proc_control.model.quaternion import quat_from_euler
from proc_control.model.state import N_STATES, POSITION, QUATERNION
from proc_control.node import ControlNode
from sim.disturbances import disturbances_from_settings
from sim.metrics import Limits, LogCollector, RunLog, check_acceptance, compute_metrics
from sim.noise import noise_from_settings
from sim.plant import Plant
from sim.scenario import Scenario, addpose_msg
from sim.sensors import EmulatedSensors

TRUTH_FRAME = 'ned'
TRUTH_CHILD_FRAME = 'base_link'
_ONCE = 1e9  # s, period of a one-shot timer (cancelled when it fires)


class SimulationError(RuntimeError):
    """The closed loop could not be built or did not run to the end (named part and time)."""


@dataclass(frozen=True)
class RunResult:
    """Outcome of ``sim run``: the scenario, its metrics, the log, the bag and the wall time (s)."""

    scenario: Scenario
    metrics: dict[str, Any]
    log: RunLog
    bag: Path | None
    wall_s: float  # closed loop only (see module docstring)


def initial_state(scenario: Scenario, model: VehicleModel) -> np.ndarray:
    """The plant's x0: the scenario's start pose, at rest (at the floating depth of the bounded-buoyancy plant
    when the scenario starts at the surface)."""
    roll, pitch, yaw = np.radians(scenario.start.orientation_deg)
    x0 = np.zeros(N_STATES)
    x0[POSITION] = scenario.start.position
    if scenario.start.at_surface:
        x0[2] = floating_depth(model)
    x0[QUATERNION] = quat_from_euler(float(roll), float(pitch), float(yaw))
    return x0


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
        at(clock, t0 + ev.set_mode, lambda _t: mode.publish(T.new('std_msgs/UInt8', data=s.mode))),
    ]
    behaviour = cfg.modes[s.mode].behaviour if s.mode in cfg.modes else None
    if behaviour == 'single_waypoint':
        add = bus.advertise(topics.name('add_pose'), topics['add_pose'].typename)
        timers.append(at(clock, t0 + ev.waypoints, lambda _t: [add.publish(addpose_msg(T, w)) for w in s.waypoints]))
    else:
        multi = bus.advertise(topics.name('multi_addpose'), topics['multi_addpose'].typename)
        msg = T.new(
            'sonia_common/MultiAddPose',
            interpolation_method=s.interpolation_method,
            pose=[addpose_msg(T, w) for w in s.waypoints],
        )
        timers.append(at(clock, t0 + ev.waypoints, lambda _t: multi.publish(msg)))
    return timers


def truth_classes(types: Any) -> dict[str, Any]:
    """The message classes of the truth message, looked up once (it is built at the truth rate)."""
    return {
        n.split('/')[-1]: types.cls(n)
        for n in ('nav_msgs/Odometry', 'std_msgs/Header', 'builtin_interfaces/Time', 'geometry_msgs/Pose',
                  'geometry_msgs/Point', 'geometry_msgs/Quaternion', 'geometry_msgs/Twist', 'geometry_msgs/Vector3',
                  'geometry_msgs/PoseWithCovariance', 'geometry_msgs/TwistWithCovariance')
    }  # fmt: skip


def truth_message(classes: dict[str, Any], t: float, x: np.ndarray) -> Any:
    """nav_msgs/Odometry of the true state, as /proc_nav/auv_states: NED pose, body twist; ``classes`` from
    :func:`truth_classes`."""
    c = classes
    ns = round(t * 1e9)
    stamp = c['Time'](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    v = [float(a) for a in x]
    pose = c['Pose'](
        position=c['Point'](x=v[0], y=v[1], z=v[2]), orientation=c['Quaternion'](**ros_quat_fields(v[QUATERNION]))
    )
    twist = c['Twist'](linear=c['Vector3'](x=v[7], y=v[8], z=v[9]), angular=c['Vector3'](x=v[10], y=v[11], z=v[12]))
    return c['Odometry'](
        header=c['Header'](seq=0, stamp=stamp, frame_id=TRUTH_FRAME),
        child_frame_id=TRUTH_CHILD_FRAME,
        pose=c['PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
        twist=c['TwistWithCovariance'](twist=twist, covariance=np.zeros(36)),
    )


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

        rates = scenario.rates
        self.dt = 1.0 / rates.plant
        seeds = np.random.SeedSequence(scenario.seed).spawn(2)
        self.model = VehicleModel.from_physics(cfg.physics)
        self.plant = Plant(
            self.model,
            cfg.physics,
            initial_state(scenario, self.model),
            disturbances=self._disturbances(seeds[0]),
            current_ned=np.array(scenario.current_ned, dtype=float),
            bounded_buoyancy=True,
        )
        self.sensors = EmulatedSensors(
            cfg,
            bus,
            topics,
            (rates.divider('imu'), rates.divider('dvl'), rates.divider('depth')),
            self.dt,
            self._noise(seeds[1]),
        )
        self._truth_div = rates.divider('truth')
        self._truth = bus.advertise(topics.name('sim_truth'), topics['sim_truth'].typename)
        self._cls = truth_classes(types)
        self.u = np.zeros(cfg.n_thrusters)
        self.thrust_commands = 0
        bus.subscribe(topics.name('thrust_command'), topics['thrust_command'].typename, self._on_thrust, None)
        self._x_prev: np.ndarray | None = None
        self._k = 0
        # The node after the plant's subscriptions; it registers its own control timer on the clock.
        self.node = ControlNode(cfg, bus, topics)
        self.clock.add_timer(self.dt, self._tick, start=0.0)
        self._schedule_events()
        # Last, so that a part refusing its settings above leaves no temporary bag behind.
        self.recorder: BagRecorder | None = None
        if bag_path is not None:
            latched = [s.name for s in topics if s.latched]
            self.recorder = BagRecorder(bag_path, types, latched=latched)
            bus.add_tap(self.recorder.record)

    # -- parts that depend on the scenario ----------------------------------------------------------------
    def _disturbances(self, seed: np.random.SeedSequence) -> Any:
        if not self.scenario.disturbances_enabled:
            return None
        return disturbances_from_settings(self.scenario.disturbances, self.cfg.physics, seed)

    def _noise(self, seed: np.random.SeedSequence) -> Any:
        if not self.scenario.noise_enabled:
            return None
        return noise_from_settings(self.scenario.noise, self.scenario.rates, seed)

    def _schedule_events(self) -> None:
        schedule_events(self.bus, self.topics, self.cfg, self.scenario, initial_state(self.scenario, self.model))

    # -- the loop -------------------------------------------------------------------------------------------
    def _on_thrust(self, msg: Any) -> None:
        u = np.array(msg.data, dtype=float)
        if u.shape != self.u.shape or not np.all(np.isfinite(u)):
            raise SimulationError(
                f't={self.clock.now():.3f} s: thrust command {u.tolist()} is not {self.u.size} finite N'
            )
        self.u = u
        self.thrust_commands += 1

    def _tick(self, t: float) -> None:
        k = self._k
        self._k += 1
        if k > 0:
            self.plant.step(self.u, self.dt)
        x = np.array(self.plant.state, dtype=float)
        if not np.all(np.isfinite(x)):
            raise SimulationError(f't={t:.3f} s: the plant state is not finite: {x.tolist()}')
        self.sensors.tick(k, t, x, self._x_prev)
        if k % self._truth_div == 0:
            self._truth.publish(self.truth_message(t, x))
        self._x_prev = x

    def truth_message(self, t: float, x: np.ndarray) -> Any:
        """nav_msgs/Odometry of the true state, as /proc_nav/auv_states: NED pose, body twist."""
        return truth_message(self._cls, t, x)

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
        )
        metrics['vehicle'] = self.cfg.source
        metrics['seed'] = self.scenario.seed
        metrics['disturbances'] = self.scenario.disturbances_enabled
        metrics['thrust_commands'] = self.thrust_commands
        metrics['wall_s'] = round(wall, 3)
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
