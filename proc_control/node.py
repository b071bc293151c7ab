"""The control process (seed §8–9, sonia-interface.md): modes, estimation, trajectory, MPC, safety, outputs.

It talks only through the bus, so the same node runs live, in simulation, in bag replay and in hardware-in-the-loop;
what differs is what is plugged into the bus and which clock drives it. Construction subscribes the inputs,
advertises the outputs and registers the timers on ``bus.clock``; nothing runs until the executor does.

Safety rules (each one checked at every control step, in this order):
1. killed (kill switch data false) -> mode 0 and neutral thrust at once; released -> mode stays 0 until set again;
2. mode 0 (idle) -> 0 N (1500 µs);
3. no IMU for ``safety.imu_timeout`` s -> neutral thrust, status IMU_TIMEOUT, closed loop resumes when data returns;
4. no DVL for ``safety.dvl_timeout`` s -> velocity predicted by the model for ``safety.dvl_hold_time`` s (DVL_HOLD),
   then neutral thrust (DVL_LOST) until data returns;
5. the MPC's output is checked: a non-finite value or an exception gives neutral thrust (never NaN, never out of
   bounds); thrusts are clipped to [tmin, tmax] and scaled to the power boards' current budget.
Inputs are checked against the vehicle's plausibility limits (cfg.limits, proc_control.limits, the same checks as
the drivers'): an implausible sensor sample, initial condition, gain set or planner point is dropped, counted per
input in health's ``rejected`` and logged; while a sensor's samples are being rejected (and ``limits.fault_hold`` s
after) health is not healthy (``degraded`` names the sensors) and the MPC's disturbance estimate is frozen.
Dry run: newtons are published, PWM is not. set_mode is refused while killed, before sensor_on (IMU and DVL both
seen, or odometry) and for numbers not in the configuration's mode table; a refusal is logged and the mode stays.
"""

from __future__ import annotations

import enum
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from proc_control.actuation import T200
from proc_control.align import AlignTracker, vision_angles
from proc_control.config import Behaviour, Gains, VehicleConfig
from proc_control.estimation import StateEstimator
from proc_control.limits import RejectionLog, check_gains, check_ping, check_pose, check_vision_target
from proc_control.messages import Bus, Subscription, TopicMap, header, quat_from_ros, quat_to_ros, ros_quat_fields
from proc_control.model import VehicleModel, f
from proc_control.model.quaternion import attitude_error_angle, pose_enu_flu, twist_enu
from proc_control.model.state import N_STATES, POSE, POSITION, QUATERNION, VELOCITY
from proc_control.mpc import MpcController, MpcStatus
from proc_control.trajectory import TargetReachedDetector, TrajectoryManager
from proc_control.trajectory.jobs import Outcome, TrajectoryJobs
from proc_control.watchdog import GcMeter, PeriodWatchdog

LOG = logging.getLogger('proc_control.node')
AUV_STATES_RATE = 50.0  # Hz, as SONIA's proc_control
INFO_RATE = 1.0  # Hz: controller_info, current_target, sensor_on, status
REFUSAL_LOGS_PER_S = 5
# 'out' topics of the map that other parts publish (the thruster driver's RS-485, the simulator's truth and τ_E)
SIMULATOR_OUTPUTS = ('rs485_tx', 'sim_truth', 'sim_disturbance')
SENSOR_INPUTS = frozenset({'imu', 'dvl', 'depth', 'odometry_in'})  # their rejections set fault_hold, not command_hold


class NodeStatus(enum.IntEnum):
    """MpcInfo.mpc_status values set by the node itself; the MPC's own codes (proc_control.mpc.MpcStatus) are
    1, 2 when solved and negative on failure, so the two ranges never meet."""

    IDLE = 10
    KILLED = 11
    WAITING_FOR_SENSORS = 12
    IMU_TIMEOUT = 13
    DVL_HOLD = 14
    DVL_LOST = 15
    CONTROLLER_ERROR = 16
    OPEN_LOOP = 17
    # MpcInfo only: the watchdog saw a control period > safety.control_period_factor × mpc.ts within its window
    # (MpcInfo has no field for a duration; the figures are in the status JSON). is_mpc_alive is false meanwhile.
    PERIOD_MISSED = 18


def status_name(code: int) -> str:
    """The name of a status code (MpcInfo.mpc_status): the node's own (NodeStatus) or the MPC's (MpcStatus)."""
    for kind in (NodeStatus, MpcStatus):
        if code in kind._value2member_map_:
            return kind(code).name
    return f'UNKNOWN_{code}'


@dataclass(frozen=True)
class NodeOptions:
    """How the node is wired: where the state comes from and which simulator bridges it publishes."""

    state_from: str = 'sensors'  # or 'odometry': take the whole state from the odometry_in topic
    unity_bridge: bool = False  # publish /pos_rot (seed §9.3)
    gazebo_bridge: bool = False  # publish /gazebo/set_model_state (ENU/FLU, see _gazebo_state)
    node_name: str = 'proc_control'
    # True in simulation and replay: the solver is bounded by iterations only (a wall-time limit would make the
    # result depend on the machine's load), the control period is measured on the bus clock and trajectories are
    # generated inline, so that a run is the same bit for bit. None: as the bus clock declares (Clock.simulated).
    simulated_time: bool | None = None


def spacenav_velocity(cfg: VehicleConfig, twist: np.ndarray) -> np.ndarray:
    """The SpaceNav twist (6, each axis clipped to −1..1) -> body velocity reference (u v w p q r; m/s, rad/s) by the
    vehicle's ``manual/spacenav`` rule: 'seed2021' (Tableau 13) takes each axis as the velocity; 'sonia' (SONIA's
    later rule) scales by the MPC's soft limits and negates the angular axes."""
    if cfg.manual.spacenav == 'seed2021':
        return np.array(twist, dtype=float)
    mpc = cfg.mpc
    scale = np.array([mpc.max_linear_velocity] * 3 + [mpc.max_angular_velocity] * 3)
    return np.asarray(twist, dtype=float) * np.array([1, 1, 1, -1, -1, -1]) * scale


def _clip(v: float, lo: float, hi: float) -> float:
    """np.clip of one float (the value itself when it equals a bound, as np.clip keeps it)."""
    return lo if v < lo else (hi if v > hi else v)


def _pose_row(position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    row = np.zeros(N_STATES)
    row[POSITION] = position
    row[QUATERNION] = quaternion
    return row


class ControlNode:
    """The control process on a bus: subscribes the inputs, runs estimation, mode logic, trajectory and MPC
    at ``mpc.ts`` under the safety rules of the module docstring, and publishes thrust, PWM and status."""

    def __init__(
        self,
        cfg: VehicleConfig,
        bus: Bus,
        topics: TopicMap | None = None,
        options: NodeOptions | None = None,
    ) -> None:
        self.cfg = cfg
        self.bus = bus
        self.types = bus.types
        self.topics = topics or TopicMap.default().remapped(cfg.topics)
        self.options = options or NodeOptions()
        if self.options.state_from not in ('sensors', 'odometry'):
            raise ValueError(f"state_from must be 'sensors' or 'odometry', got {self.options.state_from!r}")
        self.model = VehicleModel.from_physics(cfg.physics)
        simulated = self.options.simulated_time
        if simulated is None:
            simulated = bus.clock.simulated
        self.mpc = MpcController(cfg, self.model, solver_settings={'time_limit': 1e10} if simulated else None)
        # The period is measured on the machine's monotonic clock live (wall time may jump), on the bus's clock
        # in simulation and replay (deterministic there).
        self._monotonic = bus.clock.now if simulated else time.monotonic
        self.watchdog = PeriodWatchdog(
            cfg.safety.control_period_factor * cfg.mpc.ts, cfg.safety.watchdog_window, self._monotonic
        )
        # live, a missed period is logged with the GC time within it (issue 19: a 1.34 s stall of unknown cause)
        self._gc = None if simulated else GcMeter()
        self._late_logged = -math.inf
        self._refusal_second, self._refusals_logged, self._refusals_unlogged = -math.inf, 0, 0
        self.t200 = T200.from_power(cfg.power)
        self.estimator = StateEstimator(cfg)
        self.trajectory = TrajectoryManager(cfg, ts=cfg.mpc.ts)
        self.jobs = TrajectoryJobs(self.trajectory, threaded=not simulated)  # live: generated off the control path
        self.target = TargetReachedDetector(cfg.target_reached)
        self.align = AlignTracker(cfg.align)
        self._align_done = False
        self._alloc = np.linalg.pinv(self.model.T)
        self._odom_classes = {
            name.split('/')[1]: self.types.cls(name)
            for name in (
                'geometry_msgs/Point',
                'geometry_msgs/Quaternion',
                'geometry_msgs/Pose',
                'geometry_msgs/Vector3',
                'geometry_msgs/Twist',
                'geometry_msgs/PoseWithCovariance',
                'geometry_msgs/TwistWithCovariance',
                'nav_msgs/Odometry',
            )
        }
        n = cfg.n_thrusters
        self.mode = 0
        self.killed = False
        self.dry_run = False
        self.thrust = np.zeros(n)
        self.status = int(NodeStatus.WAITING_FOR_SENSORS)  # until the first step says otherwise
        self.closed_loop = False  # the last output came from the MPC (MpcInfo.is_mpc_alive, with the watchdog)
        self.mpc_status = 0
        self.target_reached = False
        self.hold: np.ndarray | None = None
        self.runtime_gains: Gains | None = None
        self.twist = np.zeros(6)
        self.errors = 0
        self.refusals = 0
        self.last_solve_ms = math.nan
        # attitude watch (safety.attitude_loss_*): the estimate's angle to the MPC's reference, since when too far
        self.attitude_error_deg: float | None = None
        self._attitude_far_since: float | None = None
        self.attitude_lost = False
        self.limits = cfg.limits
        self.rejections = RejectionLog(LOG, self.options.node_name)
        self._fault_until: dict[str, float] = {}  # sensor -> time its fault_hold ends (the disturbance is frozen)
        self._alert_until: dict[str, float] = {}  # refused command or second publisher -> time its command_hold ends
        self._subs: list[Subscription] = []
        self._pubs: dict[str, Any] = {}
        self._sensor_on_said = False
        self._timers = []
        self._subscribe_inputs()
        for spec in self.topics:
            if spec.direction == 'out' and spec.key not in SIMULATOR_OUTPUTS:
                self._pubs[spec.key] = bus.advertise(spec.name, spec.typename, spec.latched)
        clock = bus.clock
        self._timers.append(clock.add_timer(cfg.mpc.ts, self._safe(self.control_step, 'control step')))
        self._timers.append(clock.add_timer(1.0 / AUV_STATES_RATE, self._safe(self._publish_state, 'auv_states')))
        self._timers.append(clock.add_timer(1.0 / INFO_RATE, self._safe(self._publish_info, 'info')))

    # ------------------------------------------------------------------------------------------------------------
    # wiring
    def _subscribe_inputs(self) -> None:
        handlers: dict[str, Callable[[Any], object]] = {
            'set_mode': self._on_set_mode,
            'kill_switch': self._on_kill,
            'reset_pos': self._on_reset_pos,
            'dry_run': self._on_dry_run,
            'thrusters_failed': self._on_thrusters_failed,
            'reset_trajectory': self._on_reset_trajectory,
            'start_simulation': lambda m: self._on_initial_condition(m, 'start_simulation'),
            'initial_condition': self._on_initial_condition,
            'spacenav': self._on_twist,
            'send_trajectory_list': self._on_trajectory_point,
            'add_pose': lambda m: self._add_poses([m], 0, 'add_pose'),
            'multi_addpose': lambda m: self._add_poses(m.pose, int(m.interpolation_method), 'multi_addpose'),
            'set_mpc_gains': self._on_gains,
            'seed_add_pose': self._on_seed_add_pose,
            'compute_trajectory': self._on_compute_trajectory,
            'clear_waypoints': self._on_clear_waypoints,
            'ping': self._on_ping,
            'vision_target': self._on_vision_target,
            'align_approach': self._on_align_approach,
        }
        e = self.estimator
        if self.options.state_from == 'odometry':
            handlers['odometry_in'] = self._sensor('odometry_in', e.on_odometry)
        else:
            handlers['imu'] = self._sensor('imu', e.on_imu)
            handlers['dvl'] = self._sensor('dvl', e.on_dvl)
            handlers['depth'] = self._sensor('depth', e.on_depth)
        for key, handler in handlers.items():
            if key in ('odometry_in', 'imu', 'dvl'):
                handler = self._announcing_sensor_on(handler)
            spec = self.topics[key]
            self._subs.append(self.bus.subscribe(spec.name, spec.typename, self._safe(handler, spec.name)))

    def _announcing_sensor_on(self, handler: Callable[[Any], object]) -> Callable[[Any], None]:
        """sensor_on is published the moment it turns true (besides at INFO_RATE): a mission (or a replay) waiting
        for it to send set_mode learns it from the bus at once."""

        def run(msg: Any) -> None:
            handler(msg)
            if not self._sensor_on_said and self.sensor_on:
                self._sensor_on_said = True
                self._publish('sensor_on', self.types.new('std_msgs/Bool', data=True))

        return run

    def _sensor(self, key: str, take: Callable[[Any, float], bool]) -> Callable[[Any], None]:
        """A sensor input: the estimator takes the sample or rejects it (implausible: counted, never integrated)."""

        def handle(msg: Any) -> None:
            t = self.bus.clock.now()
            if not take(msg, t):
                self._reject_input(key, self.estimator.last_reason or 'rejected', t)
                self._fault_until[key] = t + self.limits.fault_hold

        return handle

    def _reject_input(self, key: str, reason: str, t: float | None = None) -> None:
        """An implausible input dropped: counted and logged; a command (not a sensor: those set their fault_hold)
        also makes health unhealthy for limits.command_hold s."""
        t = self.bus.clock.now() if t is None else t
        self.rejections.reject(key, reason, t)
        if key not in SENSOR_INPUTS:
            self._alert_until[key] = t + self.limits.command_hold

    def _command_refused(self, key: str, why: str) -> None:
        """A command refused for a reason other than plausibility (too many waypoints, a bad size): logged by
        _refuse, counted in ``rejected`` and unhealthy for limits.command_hold s, like an implausible one."""
        self._refuse(why)
        t = self.bus.clock.now()
        self.rejections.reject(key, why, t, kind='refused', quiet=True)
        self._alert_until[key] = t + self.limits.command_hold

    def input_refused(self, key: str, reason: str, count: int = 1) -> None:
        """``count`` messages of input ``key`` refused before decoding by the transport (the ROS 1 bridge's
        ``on_refused``: a second publisher on a sensor topic). Thread-safe (called from a connection thread):
        counted as ``<key>_second_publisher``, logged once per second, unhealthy for limits.command_hold s."""
        what = f'{key}_second_publisher'
        t = self.bus.clock.now()
        self.rejections.reject(what, reason, t, count, kind='second publisher')
        self._alert_until[what] = t + self.limits.command_hold

    def faulty_sensors(self, t: float | None = None) -> list[str]:
        """Sensors whose samples were rejected less than limits.fault_hold s ago."""
        now = self.bus.clock.now() if t is None else t
        return sorted(k for k, until in list(self._fault_until.items()) if now < until)

    def degraded(self, t: float | None = None) -> list[str]:
        """Health's ``degraded``: faulty sensors, and inputs refused less than limits.command_hold s ago."""
        now = self.bus.clock.now() if t is None else t
        alerts = [k for k, until in list(self._alert_until.items()) if now < until]
        return sorted({*self.faulty_sensors(now), *alerts})

    def _safe(self, fn: Callable[[Any], Any], what: str) -> Callable[[Any], None]:
        """A corrupted message or a bug in one handler is logged and counted; the control loop goes on."""

        def run(arg: Any) -> None:
            try:
                fn(arg)
            except Exception:
                self.errors += 1
                LOG.exception('%s: error handling %s', self.options.node_name, what)

        return run

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        for timer in self._timers:
            timer.cancel()
        self._subs.clear()
        self.jobs.close()
        if self._gc is not None:
            self._gc.close()

    def _publish(self, key: str, msg: Any) -> None:
        self._pubs[key].publish(msg)

    # ------------------------------------------------------------------------------------------------------------
    # inputs
    @property
    def sensor_on(self) -> bool:
        e = self.estimator
        if self.options.state_from == 'odometry':
            return e.last_odometry is not None
        return e.last_imu is not None and e.last_dvl is not None

    def _log_late(self, period: float, gc_s: float, gc_n: int, gc_gen: int) -> None:
        """A missed control period, with what may explain it; at most one line a second (the count is in health)."""
        now = self._monotonic()
        if now - self._late_logged < 1.0:
            return
        self._late_logged = now
        LOG.warning(
            '%s: control step late: %.3f s since the previous one (limit %.3f s), %d missed so far; garbage '
            'collection %.3f s in %d collections (oldest generation %d) meanwhile; previous MPC solve %.1f ms',
            self.options.node_name,
            period,
            self.watchdog.limit,
            self.watchdog.missed,
            gc_s,
            gc_n,
            gc_gen,
            self.last_solve_ms,
        )

    def _refuse(self, why: str) -> None:
        """Counted always; logged up to REFUSAL_LOGS_PER_S lines a second, then one line saying how many were not
        (a flood of bad commands must not turn into a flood of log lines and /rosout messages)."""
        self.refusals += 1
        now = self._monotonic()
        if now - self._refusal_second >= 1.0:
            if self._refusals_unlogged:
                LOG.warning('%s: %d more refusals not logged', self.options.node_name, self._refusals_unlogged)
            self._refusal_second, self._refusals_logged, self._refusals_unlogged = now, 0, 0
        if self._refusals_logged < REFUSAL_LOGS_PER_S:
            self._refusals_logged += 1
            LOG.warning('%s: %s', self.options.node_name, why)
        else:
            self._refusals_unlogged += 1

    def _on_set_mode(self, msg: Any) -> None:
        number = int(msg.data)
        if self.killed:
            return self._refuse(f'set_mode {number} refused: killed')
        if number not in self.cfg.modes:
            return self._command_refused(
                'set_mode', f'set_mode {number} refused: not in the mode table ({sorted(self.cfg.modes)})'
            )
        if number != 0 and not self.sensor_on:
            return self._refuse(f'set_mode {number} refused: IMU and DVL not both seen yet (sensor_on false)')
        self._enter_mode(number)

    def _enter_mode(self, number: int) -> None:
        self.mode = number
        self._clear_trajectory()
        self.mpc.reset()
        LOG.info('%s: mode %d (%s)', self.options.node_name, number, self.cfg.modes[number].behaviour)

    def _clear_trajectory(self) -> None:
        self.jobs.cancel()
        self.trajectory.clear()
        self.target.reset()
        self.target_reached = False
        x = self.estimator.state()
        # a non-finite estimate never becomes the held pose: the hold is taken from the next finite one
        self.hold = _pose_row(x[POSITION], x[QUATERNION]) if np.all(np.isfinite(x[POSE])) else None
        self.align.reset(x if self.hold is not None else None)  # no approach until asked again
        self._align_done = False

    def _on_kill(self, msg: Any) -> None:
        killed = not bool(msg.data)  # SONIA: data true means NOT killed
        if killed and not self.killed:
            LOG.warning('%s: kill switch: thrusters neutral, mode 0', self.options.node_name)
            self.killed = True
            self.mode = 0
            self._clear_trajectory()
            self._output(np.zeros(self.cfg.n_thrusters), int(NodeStatus.KILLED))
        elif not killed and self.killed:
            LOG.info('%s: kill switch released; mode stays 0', self.options.node_name)
            self.killed = False

    def _on_reset_pos(self, msg: Any) -> None:
        if msg.data:
            self.estimator.reset_position()

    def _on_reset_trajectory(self, msg: Any) -> None:
        if msg.data:
            self._clear_trajectory()

    def _on_dry_run(self, msg: Any) -> None:
        self.dry_run = bool(msg.data)

    def _on_thrusters_failed(self, msg: Any) -> None:
        """One value per thruster, 1 = failed: the MPC keeps those at 0 N (MpcInfo.thrusters_status false)."""
        values = [int(v) for v in msg.data]
        n = self.cfg.n_thrusters
        if len(values) != n or any(v not in (0, 1) for v in values):
            return self._command_refused(
                'thrusters_failed', f'thrusters_failed refused: expected {n} values 0/1 (T1..T{n}), got {values}'
            )
        if all(values):
            return self._command_refused('thrusters_failed', 'thrusters_failed refused: every thruster declared failed')
        self.mpc.set_failed(np.array(values, dtype=bool))
        failed = [f'T{i + 1}' for i, v in enumerate(values) if v]
        LOG.warning('%s: thrusters declared failed: %s', self.options.node_name, ', '.join(failed) or 'none')

    def _on_initial_condition(self, msg: Any, key: str = 'initial_condition') -> None:
        reason = check_pose(self.limits, msg)
        if reason:
            return self._reject_input(key, f'pose {reason}')
        p = msg.position
        self.estimator.set_pose(np.array([p.x, p.y, p.z]), quat_from_ros(msg.orientation))
        self._clear_trajectory()

    # the alignment mode's inputs (proc_control.align): bearings are kept in every mode, used in 'align'
    def _on_ping(self, msg: Any) -> None:
        reason = check_ping(self.limits, msg)
        if reason:
            return self._reject_input('ping', reason)
        x = self.estimator.state()
        if np.all(np.isfinite(x[QUATERNION])):
            self.align.add('hydrophone', self.bus.clock.now(), x[QUATERNION], float(msg.heading), float(msg.elevation))

    def _on_vision_target(self, msg: Any) -> None:
        reason = check_vision_target(self.limits, msg)
        if reason:
            return self._reject_input('vision_target', reason)
        x = self.estimator.state()
        if np.all(np.isfinite(x[QUATERNION])):
            heading, elevation, rng = vision_angles(
                self.cfg.align, float(msg.obj_ctr.x), float(msg.obj_ctr.y), float(msg.obj_size)
            )
            self.align.add('vision', self.bus.clock.now(), x[QUATERNION], heading, elevation, rng)

    def _on_align_approach(self, msg: Any) -> None:
        depth = float(msg.data)
        if not math.isfinite(depth) or depth > self.cfg.trajectory.max_depth:
            deepest = self.cfg.trajectory.max_depth
            why = f'align_approach {depth!r} refused: a depth in [0, {deepest:g}] m, or < 0 to face only'
            return self._command_refused('align_approach', why)
        self.align.set_approach(depth)
        self.target.reset()
        self.target_reached = False

    def _on_twist(self, msg: Any) -> None:
        tw = np.array([msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z])
        self.twist = np.clip(tw, -1.0, 1.0) if np.all(np.isfinite(tw)) else np.zeros(6)

    def _on_gains(self, msg: Any) -> None:
        n = self.cfg.n_thrusters
        ov, mv, mvr = (np.asarray(a, dtype=float) for a in (msg.OV, msg.MV, msg.MVR))
        if ov.size != 13 or mv.size != n or mvr.size != n:
            sizes = f'{ov.size}, {mv.size}, {mvr.size}'
            why = f'set_mpc_gains refused: need OV 13, MV {n}, MVR {n}; got {sizes}'
            return self._command_refused('set_mpc_gains', why)
        reason = check_gains(self.limits, {'OV': ov, 'MV': mv, 'MVR': mvr})
        if reason:
            return self._reject_input('set_mpc_gains', f'weight {reason}')
        self.runtime_gains = Gains(ov, mv, mvr)

    def _start_pose(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.estimator.state()
        return x[POSITION], x[QUATERNION]

    def _add_poses(self, poses: Any, interpolation: int, what: str) -> None:
        """Waypoints to generate (live: in the trajectory worker; the vehicle holds its target meanwhile)."""
        outcome = self.jobs.submit(poses, interpolation, self._start_pose(), what)
        if outcome is not None:
            self._trajectory_outcome(outcome)
        elif self.jobs.busy:
            self.target.reset()  # a new goal is coming: the old one is not "reached"
            self.target_reached = False

    def _trajectory_outcome(self, outcome: Outcome) -> None:
        if outcome.status != 0:  # nothing applied unless the status is 0 (valid)
            why = f'{outcome.what}: waypoints refused (status {outcome.status}): {outcome.message}'
            self._command_refused(outcome.what, why)
        else:
            self.target.reset()
            self.target_reached = False

    def _on_trajectory_point(self, msg: Any) -> None:
        status, message = self.trajectory.add_points([msg])
        if status != 0:
            return self._reject_input('send_trajectory_list', f'planner point refused (status {status}): {message}')
        self.target.reset()
        self.target_reached = False

    # the seed's flow (2021): add_pose queues waypoints, compute_trajectory generates them, clear_waypoints drops them
    def _on_seed_add_pose(self, msg: Any) -> None:
        status, message = self.trajectory.add_pending(msg)
        if status != 0:
            self._command_refused('seed_add_pose', f'waypoint refused (status {status}): {message}')

    def _on_compute_trajectory(self, msg: Any) -> None:
        if msg.data and self.trajectory.pending:
            pending = self.trajectory.pending
            self.trajectory.clear_waypoints()  # dropped once computed, as the seed does
            self._add_poses(pending, 0, 'compute_trajectory')

    def _on_clear_waypoints(self, msg: Any) -> None:
        # Tableau 11: empties the list of waypoints waiting for compute_trajectory; the trajectory being followed
        # goes on (SONIA's /proc_control/reset_trajectory is the one that drops it)
        if msg.data:
            self.trajectory.clear_waypoints()

    # ------------------------------------------------------------------------------------------------------------
    # control
    def _gains(self) -> Gains | None:
        name = self.cfg.modes[self.mode].gains
        if name == 'runtime':
            return self.runtime_gains or self.cfg.mpc.gains['default']
        return self.cfg.mpc.gains.get(name or 'default')

    def _reference(self, behaviour: Behaviour, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """(p, 13) reference and whether it comes from the trajectory buffer."""
        p = self.cfg.mpc.p
        if behaviour is Behaviour.ALIGN:
            rows, self._align_done = self.align.reference(x, self.bus.clock.now(), p, self.cfg.mpc.ts)
            return rows, False
        if behaviour is Behaviour.SPACENAV:
            row = _pose_row(x[POSITION], x[QUATERNION])
            row[VELOCITY] = spacenav_velocity(self.cfg, self.twist)
            return np.tile(row, (p, 1)), False
        ref = self.trajectory.horizon(p)
        if ref is not None:
            return ref, True
        if self.hold is None or not np.all(np.isfinite(self.hold)):
            self.hold = _pose_row(x[POSITION], x[QUATERNION])
        return np.tile(self.hold, (p, 1)), False

    def control_step(self, t: float) -> None:
        period = self.watchdog.tick()
        if self._gc is not None:
            gc_s, gc_n, gc_gen = self._gc.take()
            if period is not None and period > self.watchdog.limit:
                self._log_late(period, gc_s, gc_n, gc_gen)
        for outcome in self.jobs.poll():
            self._trajectory_outcome(outcome)
        est = self.estimator
        est.propagate(t)
        n = self.cfg.n_thrusters
        behaviour = self.cfg.modes[self.mode].behaviour
        zero = np.zeros(n)
        if self.killed:
            return self._output(zero, int(NodeStatus.KILLED))
        if behaviour is Behaviour.IDLE:
            return self._output(zero, int(NodeStatus.IDLE if self.sensor_on else NodeStatus.WAITING_FOR_SENSORS))
        if not self.sensor_on:
            return self._output(zero, int(NodeStatus.WAITING_FOR_SENSORS))
        safety = self.cfg.safety
        if est.age(est.last_imu, t) > safety.imu_timeout:
            return self._output(zero, int(NodeStatus.IMU_TIMEOUT))
        status_override = None
        dvl_age = est.age(est.last_dvl, t)
        if dvl_age > safety.dvl_timeout:
            if dvl_age > safety.dvl_timeout + safety.dvl_hold_time:
                return self._output(zero, int(NodeStatus.DVL_LOST))
            thrust = self.thrust.copy()
            est.predict_velocity(lambda xs: f(self.model, xs, thrust), t, self.cfg.mpc.ts)
            status_override = int(NodeStatus.DVL_HOLD)
        x = est.state()
        if behaviour is Behaviour.OPEN_LOOP:
            man = self.cfg.manual
            tau = self.twist * np.array([man.max_force] * 3 + [man.max_torque] * 3)
            return self._output(self._alloc @ tau, int(NodeStatus.OPEN_LOOP))
        ref, from_buffer = self._reference(behaviour, x)
        try:
            gated = self.mpc.gated
            result = self.mpc.step(x, ref, self._gains(), freeze_disturbance=bool(self.faulty_sensors(t)))
            if self.mpc.gated > gated:  # a velocity jump no force explains: the state's sensors are suspect
                self._fault_until['velocity_innovation'] = t + self.limits.fault_hold
            thrust = np.asarray(result.thrust, dtype=float)
            status = int(result.status)
            self.last_solve_ms = 1e3 * float(result.solve_time_s)
        except Exception:
            self.errors += 1
            LOG.exception('%s: controller failed; neutral thrust', self.options.node_name)
            thrust, status = zero, int(NodeStatus.CONTROLLER_ERROR)
        self.mpc_status = status
        if from_buffer:
            self.trajectory.advance()
        last = self.trajectory.last_sample if from_buffer else ref[-1]
        if behaviour in (Behaviour.TRAJECTORY, Behaviour.SINGLE_WAYPOINT, Behaviour.ALIGN) and last is not None:
            done = self._align_done if behaviour is Behaviour.ALIGN else self._trajectory_done
            self.target_reached = bool(
                self.target.update(t, x[POSITION], x[QUATERNION], last[POSITION], last[QUATERNION], done)
            )
            self._publish('target_reached', self.types.new('std_msgs/Bool', data=self.target_reached))
            self._publish('seed_target_reached', self.types.new('std_msgs/Bool', data=self.target_reached))
        self._watch_attitude(t, x, ref[0])
        self._publish_reference(t, ref[0])
        self._output(
            thrust,
            status if status_override is None else status_override,
            closed_loop=status != int(NodeStatus.CONTROLLER_ERROR),
        )

    def _output(self, thrust: np.ndarray, status: int, closed_loop: bool = False) -> None:
        """The one place thrust leaves the node: sanitised, bounded, budgeted, converted. ``closed_loop``: the
        thrust is the MPC's. Plain floats where numpy's per-call cost exceeds the arithmetic of n thrusters (the
        same values as the array operations: _clip is np.clip, round() np.rint)."""
        mpc = self.cfg.mpc
        n = self.cfg.n_thrusters
        array = np.asarray(thrust, dtype=float)
        values = array.tolist() if array.shape == (n,) else None
        if values is None or not all(map(math.isfinite, values)):
            values = [0.0] * n
            status = int(NodeStatus.CONTROLLER_ERROR)
            closed_loop = False
        self.closed_loop = closed_loop
        lo, hi = mpc.tmin, mpc.tmax
        limited, pwm = self.t200.limit_current_pwm([_clip(v, lo, hi) for v in values])
        # unscaled, the budgeted thrusts are the clipped ones (clipping again changes nothing); a scaled set is
        # clipped again and its PWM computed from the final thrust
        thrust = limited if pwm is not None else np.clip(limited, lo, hi)
        self.thrust = thrust
        self.status = status
        t = self.types
        self._publish('thrust_command', t.new('std_msgs/Float64MultiArray', data=thrust.astype(np.float64)))
        rounded = [min(max(round(v), -128), 127) for v in thrust.tolist()]
        self._publish('thruster_newton', t.new('std_msgs/Int8MultiArray', data=np.array(rounded, dtype=np.int8)))
        if not math.isnan(self.last_solve_ms):  # once per solve: idle and killed outputs solve nothing
            self._publish('mpc_solve_time', t.new('std_msgs/Float32', data=float(self.last_solve_ms)))
            self.last_solve_ms = math.nan
        if not self.dry_run:
            pwm = np.asarray(self.t200.thrust_to_pwm(thrust) if pwm is None else pwm, dtype=np.uint16)
            self._publish('thruster_pwm', t.new('std_msgs/UInt16MultiArray', data=pwm))

    # ------------------------------------------------------------------------------------------------------------
    # periodic outputs
    def _odometry(self, t: float, row: np.ndarray, frame: str) -> Any:
        """nav_msgs/Odometry of a 13-row (pose NED, body twist); built from the classes: 60 times a second."""
        c = self._odom_classes
        x, y, z, qw, qx, qy, qz, u, v, w, p, q, r = row.tolist()
        pose = c['Pose'](
            position=c['Point'](x=x, y=y, z=z), orientation=c['Quaternion'](**ros_quat_fields((qw, qx, qy, qz)))
        )
        twist = c['Twist'](linear=c['Vector3'](x=u, y=v, z=w), angular=c['Vector3'](x=p, y=q, z=r))
        return c['Odometry'](
            header=header(self.types, max(t, 0.0), frame),
            child_frame_id='base_link',
            pose=c['PoseWithCovariance'](pose=pose, covariance=np.zeros(36)),
            twist=c['TwistWithCovariance'](twist=twist, covariance=np.zeros(36)),
        )

    def _publish_reference(self, t: float, row: np.ndarray) -> None:
        self._publish('reference', self._odometry(t, row, 'odom'))

    def _publish_state(self, t: float) -> None:
        x = self.estimator.state()
        odom = self._odometry(t, x, 'odom')
        self._publish('auv_states', odom)
        if self.options.unity_bridge:
            self._publish('pos_rot', odom.pose.pose)
        if self.options.gazebo_bridge:
            self._publish('gazebo_model_state', self._gazebo_state(x))

    def _gazebo_state(self, x: np.ndarray) -> Any:
        """gazebo_msgs/ModelState of the estimate (seed Tableau 16): Gazebo's world is ENU with a z-up body (FLU), and
        its twist is in the reference frame ('world'), not the body."""
        tp = self.types
        position, q = pose_enu_flu(x[POSITION], x[QUATERNION])
        linear, angular = twist_enu(x[QUATERNION], x[VELOCITY][:3], x[VELOCITY][3:])

        def vec(kind: str, v: np.ndarray) -> Any:
            return tp.new(kind, x=float(v[0]), y=float(v[1]), z=float(v[2]))

        return tp.new(
            'gazebo_msgs/ModelState',
            model_name=self.cfg.name,
            pose=tp.new(
                'geometry_msgs/Pose', position=vec('geometry_msgs/Point', position), orientation=quat_to_ros(tp, q)
            ),
            twist=tp.new(
                'geometry_msgs/Twist',
                linear=vec('geometry_msgs/Vector3', linear),
                angular=vec('geometry_msgs/Vector3', angular),
            ),
            reference_frame='world',
        )

    @property
    def _trajectory_done(self) -> bool:
        """Done when the buffer is at its end and no trajectory is being generated."""
        return bool(self.trajectory.is_done and not self.jobs.busy)

    def current_target(self) -> np.ndarray | None:
        last = self.trajectory.last_sample
        return last if last is not None else self.hold

    def _publish_info(self, t: float) -> None:
        tp = self.types
        gains = self._gains() or self.cfg.mpc.gains['default']
        mpc_gains = tp.new(
            'sonia_common/MpcGains',
            OV=np.array(gains.ov, dtype=np.float64),
            MV=np.array(gains.mv, dtype=np.float64),
            MVR=np.array(gains.mvr, dtype=np.float64),
            max_thrust=float(self.cfg.mpc.tmax),
            min_thrust=float(self.cfg.mpc.tmin),
        )
        on_time = self.watchdog.report().ok
        status = self.status if on_time else int(NodeStatus.PERIOD_MISSED)
        info = tp.new(
            'sonia_common/MpcInfo',
            is_mpc_alive=bool(self.closed_loop and on_time),
            target_reached=self.target_reached,
            is_trajectory_done=self._trajectory_done,
            thrusters_status=~self.mpc.failed,
            mpc_status=int(np.clip(status, -128, 127)),
            mpc_mode=self.mode,
            currentGains=mpc_gains,
        )
        self._publish('controller_info', info)
        self._publish('sensor_on', tp.new('std_msgs/Bool', data=self.sensor_on))
        target = self.current_target()
        if target is not None:
            self._publish('current_target', self._odometry(t, target, 'odom').pose.pose)
        self._publish('status', tp.new('std_msgs/String', data=json.dumps(self.health(t), allow_nan=False)))

    def _watch_attitude(self, t: float, x: np.ndarray, ref: np.ndarray) -> None:
        """An attitude loss is never silent: farther than safety.attitude_loss_deg from the reference for
        safety.attitude_loss_time s makes health unhealthy (``attitude.lost``) and is logged, once per loss."""
        safety = self.cfg.safety
        err = math.degrees(attitude_error_angle(x[QUATERNION], ref[QUATERNION]))
        self.attitude_error_deg = err if math.isfinite(err) else None
        if not err <= safety.attitude_loss_deg:  # NaN too
            if self._attitude_far_since is None:
                self._attitude_far_since = t
            if not self.attitude_lost and t - self._attitude_far_since >= safety.attitude_loss_time:
                self.attitude_lost = True
                LOG.error(
                    '%s: attitude lost: %.0f° from the reference for %.1f s (safety/attitude_loss_deg %g)',
                    self.options.node_name, err, t - self._attitude_far_since, safety.attitude_loss_deg,
                )  # fmt: skip
        else:
            if self.attitude_lost:
                LOG.warning('%s: attitude back within %g° of the reference', self.options.node_name,
                            safety.attitude_loss_deg)  # fmt: skip
            self._attitude_far_since, self.attitude_lost = None, False

    def health(self, t: float | None = None) -> dict[str, Any]:
        """What `python -m proc_control status` and /proc_control/status report (schema: docs/status.md); healthy =
        no controller error, fresh sensors and the control step on time (``control_period``: the watchdog's figures,
        see proc_control.watchdog). ``status`` is always a name, ``status_code`` the number MpcInfo carries."""
        now = self.bus.clock.now() if t is None else t
        e = self.estimator

        def age(last: float | None) -> float | None:
            return None if last is None else round(now - last, 3)

        stale = self.status in (
            NodeStatus.IMU_TIMEOUT,
            NodeStatus.DVL_LOST,
            NodeStatus.CONTROLLER_ERROR,
            MpcStatus.ZERO_THRUST,
        )
        period = self.watchdog.report()
        degraded = self.degraded(now)
        last = self.rejections.last
        return {
            'node': self.options.node_name,
            'vehicle': self.cfg.name,
            't': round(now, 3),
            'healthy': not stale and period.ok and not degraded and not self.attitude_lost,
            'degraded': degraded,
            'mode': self.mode,
            'killed': self.killed,
            'dry_run': self.dry_run,
            'sensor_on': self.sensor_on,
            'status': status_name(self.status),
            'status_code': int(self.status),
            'mpc_status': int(self.mpc_status),
            'imu_age_s': age(e.last_imu),
            'dvl_age_s': age(e.last_dvl),
            'errors': self.errors,
            'refusals': self.refusals,
            'sensor_counters': e.counters.__dict__,
            'control_period': period.to_dict(),
            'trajectory': {
                'generating': self.jobs.busy,
                'remaining_s': round(self.trajectory.remaining * self.trajectory.ts, 3),
            },
            'rejected': dict(self.rejections.counts),
            'last_rejection': None
            if last is None
            else {'input': last[0], 'reason': last[1], 'age_s': round(now - last[2], 3)},
            'disturbance_gated': self.mpc.gated,
            'attitude': {
                'error_deg': None if self.attitude_error_deg is None else round(self.attitude_error_deg, 2),
                'lost': self.attitude_lost,
            },
            'align': self.align.report(now),
        }
