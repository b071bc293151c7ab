"""What a closed-loop run achieved, computed from the messages of the run (live, or read back from its bag).

Definitions (all errors are between the TRUE plant state and the controller's reference; never the estimate):

- Samples: one per reference message (topic key ``reference``, nav_msgs/Odometry, published by the control node
  at each control step t_c with header stamp t_c). That row is the MPC's target for its first predicted stage
  (proc_control.mpc: outputs at stages 1..p), i.e. for time t_k = t_c + Ts: ``reference_lead_s`` = cfg.mpc.ts.
  The true state at t_k is the ``sim_truth`` topic (nav_msgs/Odometry, plant state at the plant's ticks)
  interpolated linearly in time for the position, and taken at the nearest tick for the attitude. Samples whose
  t_k lies after the last truth sample are dropped.
- Position error e_k = ‖p_true(t_k) − p_ref(t_k)‖₂ (m, NED). ``rms_position_error_m`` = sqrt(mean e_k²) over
  every sample; ``max_position_error_m`` = max e_k; ``final_position_error_m`` = e at the last sample.
- Attitude error θ_k = angle of q_e = q_ref* ⊗ q_true, 2·atan2(‖ε_e‖, |η_e|) (deg, in [0, 180]; q and −q are the
  same attitude, proc_control.model.kinematics.attitude_error_angle); rms and final as for the position.
- ``max_thrust_violation_n``: max over the commanded thrusts (topic ``thrust_command``, the exact values the
  plant was driven with) of max(u − tmax, tmin − u, 0), in N. 0 means every command was within bounds.
- ``max_velocity_violation``: max over the true body velocities (every truth sample) of
  max(|u|, |v|, |w|)/v_max − 1 and max(|p|, |q|, |r|)/ω_max − 1, floored at 0: the relative excess over the
  soft limits (0.05 = 5 % above the limit).
- ``final_navigation_error_m``: ‖p_est − p_true‖ at the node's last state estimate (topic ``auv_states``): how far
  the node's dead reckoning has drifted from the truth (a controller cannot correct what it cannot see); null
  without estimates.
- ``target_reached``: the last value on the ``target_reached`` topic (false if none); ``target_reached_t``: the
  first time it became true (null if never).
- ``mpc_solve_ms``: p50, p99 and max of the times the node reports on ``mpc_solve_time`` (ms): the whole MPC step
  (disturbance update, linearisation, QP update and OSQP solve), as proc_control.mpc measures it, wall clock.
- Open loop (no reference: mode 0, the open-loop modes 20/21): the metrics that compare with a reference
  (``REFERENCE_METRICS``) are null and listed in ``not_applicable``; never an error. In every run:
  ``drift_m`` = ‖p_true(end) − p_true(start)‖ (m), ``max_tilt_deg`` = max over the truth of the angle between the
  body z axis and the vertical (roll and pitch together, deg), ``heading_change_deg`` = yaw(end) − yaw(start)
  wrapped to (−180, 180] (deg): seed figures 21–22, the response to the disturbances with no command.
- ``align_target`` (scenarios with an emulated pinger or vision target, the alignment mode): at the last truth
  sample, ``horizontal_distance_m`` = ‖(p_target − p_true)_xy‖, ``distance_m`` (3-D), and ``bearing_error_deg`` =
  the target's bearing atan2(Δy, Δx) minus the true yaw, wrapped to (−180, 180] (meaningless right above it).
- Gate crossings (scenarios with a gate): every time the true position crosses the gate's plane x = x_gate,
  linearly interpolated between truth samples, with the lateral offset y − y_gate, the depth, the direction
  (+1 forward = increasing x, −1 back) and whether it was inside the opening (|y − y_gate| ≤ width/2, and
  |z − z_gate| ≤ height/2 when a height is given). ``gate_passed_both_ways``: at least one crossing each way and
  every crossing inside.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from proc_control.messages.bus import Envelope
from proc_control.messages.convert import odometry_state, stamp_to_sec
from proc_control.messages.topics import TopicMap
from proc_control.model.quaternion import attitude_error_angle
from proc_control.model.state import ANGULAR_VELOCITY, LINEAR_VELOCITY, N_STATES, POSITION, QUATERNION

#: The one list of metric names. Error metrics of a run (lower is better), each one a scenario may set a threshold on:
ERROR_METRICS = (
    'rms_position_error_m',
    'max_position_error_m',
    'final_position_error_m',
    'rms_attitude_error_deg',
    'final_attitude_error_deg',
    'max_thrust_violation_n',
    'max_velocity_violation',
)
#: Metrics that compare the truth with the controller's reference: not applicable (null) in an open-loop run.
REFERENCE_METRICS = (*ERROR_METRICS[:5], 'samples')
#: Every deterministic per-run metric of compute_metrics (same for the same run on any machine), in report order.
RUN_METRICS = (
    *ERROR_METRICS,
    'final_navigation_error_m',
    'target_reached',
    'target_reached_t',
    'gate_passed_both_ways',
    'drift_m',
    'max_tilt_deg',
    'heading_change_deg',
)


class MetricsError(ValueError):
    """A run's data cannot be measured (no truth, no reference, inconsistent arrays)."""


def _empty(*shape: int) -> np.ndarray:
    return np.zeros((0, *shape))


@dataclass(frozen=True)
class RunLog:
    """The time series of one run (seconds of simulated time; states as 13 vectors x y z qw qx qy qz u v w p q r)."""

    t_truth: np.ndarray = field(default_factory=lambda: _empty())
    x_truth: np.ndarray = field(default_factory=lambda: _empty(N_STATES))
    t_ref: np.ndarray = field(default_factory=lambda: _empty())
    x_ref: np.ndarray = field(default_factory=lambda: _empty(N_STATES))
    t_est: np.ndarray = field(default_factory=lambda: _empty())
    x_est: np.ndarray = field(default_factory=lambda: _empty(N_STATES))
    t_thrust: np.ndarray = field(default_factory=lambda: _empty())
    thrust: np.ndarray = field(default_factory=lambda: _empty(8))
    t_pwm: np.ndarray = field(default_factory=lambda: _empty())
    pwm: np.ndarray = field(default_factory=lambda: _empty(8))
    t_solve: np.ndarray = field(default_factory=lambda: _empty())
    solve_ms: np.ndarray = field(default_factory=lambda: _empty())
    t_target: np.ndarray = field(default_factory=lambda: _empty())
    target: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    t_disturbance: np.ndarray = field(default_factory=lambda: _empty())
    disturbance: np.ndarray = field(default_factory=lambda: _empty(6))  # τ_E, body frame (N, N·m)


def _odometry_row(msg: Any, t: float) -> tuple[float, np.ndarray]:
    """Stamped: the header stamp, the 13-state of a nav_msgs/Odometry."""
    return stamp_to_sec(msg.header.stamp), odometry_state(msg)


def _wrench_row(msg: Any, t: float) -> tuple[float, np.ndarray]:
    """Stamped: the header stamp, τ of a geometry_msgs/WrenchStamped (N, N·m)."""
    f, m = msg.wrench.force, msg.wrench.torque
    return stamp_to_sec(msg.header.stamp), np.array([f.x, f.y, f.z, m.x, m.y, m.z])


def _array_row(msg: Any, t: float) -> tuple[float, np.ndarray]:
    return t, np.array(msg.data, dtype=float)


def _data_row(msg: Any, t: float) -> tuple[float, Any]:
    return t, msg.data


class LogCollector:
    """Builds a RunLog from bus Envelopes (``bus.add_tap(collector.add)``) or from a bag's messages.

    Times: the header stamp for stamped messages (Odometry), the envelope's clock time otherwise.
    """

    def __init__(self, topics: TopicMap | None = None) -> None:
        topics = topics or TopicMap.default()
        row = {'sim_truth': _odometry_row, 'reference': _odometry_row, 'auv_states': _odometry_row,
               'thrust_command': _array_row, 'thruster_pwm': _array_row, 'mpc_solve_time': _data_row,
               'target_reached': _data_row, 'sim_disturbance': _wrench_row}  # fmt: skip
        self._rows: dict[str, list[tuple[float, Any]]] = {k: [] for k in row}
        # topic name -> (append to its key's rows, the row of a message): one lookup per bus message
        self._routes = {topics.name(k): (self._rows[k].append, f) for k, f in row.items()}

    def add(self, env: Envelope) -> None:
        route = self._routes.get(env.topic)
        if route is not None:  # most of the bus's messages are not logged (the sensor inputs, most node outputs)
            route[0](route[1](env.msg, env.t))

    def add_message(self, topic: str, msg: Any, t: float) -> None:
        route = self._routes.get(topic)
        if route is not None:
            route[0](route[1](msg, t))

    def log(self) -> RunLog:
        def series(key: str, width: int | None) -> tuple[np.ndarray, np.ndarray]:
            rows = self._rows[key]
            t = np.array([r[0] for r in rows], dtype=float)
            if width is None:
                return t, np.array([r[1] for r in rows])
            if not rows:
                return t, _empty(width)
            return t, np.vstack([r[1] for r in rows])

        n_thrust = max((len(r[1]) for r in self._rows['thrust_command']), default=8)
        t_truth, x_truth = series('sim_truth', N_STATES)
        t_ref, x_ref = series('reference', N_STATES)
        t_est, x_est = series('auv_states', N_STATES)
        t_thrust, thrust = series('thrust_command', n_thrust)
        t_pwm, pwm = series('thruster_pwm', n_thrust)
        t_solve, solve = series('mpc_solve_time', None)
        t_target, target = series('target_reached', None)
        t_dist, dist = series('sim_disturbance', 6)
        return RunLog(
            t_truth, x_truth, t_ref, x_ref, t_est, x_est, t_thrust, thrust, t_pwm, pwm,
            t_solve, solve.astype(float), t_target, target.astype(bool), t_dist, dist,
        )  # fmt: skip


# ------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Limits:
    """The bounds a run is checked against: thrust (N) and the soft velocity limits (m/s, rad/s)."""

    tmin: float
    tmax: float
    max_linear_velocity: float
    max_angular_velocity: float

    @classmethod
    def from_mpc(cls, mpc: Any) -> Limits:
        return cls(float(mpc.tmin), float(mpc.tmax), float(mpc.max_linear_velocity), float(mpc.max_angular_velocity))


@dataclass(frozen=True)
class GateCrossing:
    """One crossing of a gate's plane by the true trajectory, and whether it went through the gate."""

    t: float  # s
    direction: int  # +1 forward (increasing x), −1 back
    offset_m: float  # y − y_gate (m)
    depth_m: float  # z at the crossing (m)
    inside: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            't': round(self.t, 4),
            'direction': 'forward' if self.direction > 0 else 'back',
            'offset_m': round(self.offset_m, 4),
            'depth_m': round(self.depth_m, 4),
            'inside': self.inside,
        }


def gate_crossings(
    t: np.ndarray,
    position: np.ndarray,
    gate_position: np.ndarray,
    width: float,
    height: float | None = None,
) -> list[GateCrossing]:
    """Every crossing of the plane x = gate_position[0] by the path ``position`` (N×3) sampled at ``t`` (N)."""
    t = np.asarray(t, dtype=float)
    position = np.asarray(position, dtype=float)
    if position.ndim != 2 or position.shape[1] != 3 or len(t) != len(position):
        raise MetricsError(f'gate crossings need t (N,) and positions (N, 3), got {t.shape} and {position.shape}')
    gx, gy, gz = (float(v) for v in gate_position)
    s = position[:, 0] - gx
    out: list[GateCrossing] = []
    # A crossing lies between samples i and i+1 where the side changes; a sample exactly on the plane counts once.
    side = np.sign(s)
    i = 0
    n = len(s)
    while i < n - 1:
        if side[i] == 0:
            i += 1
            continue
        j = i + 1
        while j < n and side[j] == 0:
            j += 1
        if j < n and side[j] != side[i]:
            a = s[i] / (s[i] - s[j])
            p = position[i] + a * (position[j] - position[i])
            tc = t[i] + a * (t[j] - t[i])
            offset = float(p[1] - gy)
            inside = abs(offset) <= 0.5 * width and (height is None or abs(float(p[2]) - gz) <= 0.5 * height)
            out.append(GateCrossing(float(tc), 1 if side[j] > 0 else -1, offset, float(p[2]), bool(inside)))
        i = j
    return out


def _stats_ms(values: np.ndarray) -> dict[str, float | None]:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {'p50': None, 'p99': None, 'max': None, 'count': 0}
    return {
        'p50': round(float(np.percentile(values, 50)), 4),
        'p99': round(float(np.percentile(values, 99)), 4),
        'max': round(float(values.max()), 4),
        'count': int(values.size),
    }


def tracking_errors(log: RunLog, reference_lead_s: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_k, position error e_k in m, attitude error θ_k in deg) at every reference sample (see module docstring)."""
    if len(log.t_truth) < 2:
        raise MetricsError('no true state recorded (sim_truth): at least two samples are needed')
    order = np.argsort(log.t_truth, kind='stable')
    tt, xt = log.t_truth[order], log.x_truth[order]
    t_ref = log.t_ref + reference_lead_s
    keep = t_ref <= tt[-1] + 1e-9
    t_ref, x_ref = t_ref[keep], log.x_ref[keep]
    if len(t_ref) == 0:
        raise MetricsError('no reference recorded: the controller never published one')
    p_true = np.column_stack([np.interp(t_ref, tt, xt[:, i]) for i in range(3)])
    e_pos = np.linalg.norm(p_true - x_ref[:, POSITION], axis=1)
    nearest = np.clip(np.searchsorted(tt, t_ref), 1, len(tt) - 1)
    nearest = np.where(np.abs(tt[nearest - 1] - t_ref) <= np.abs(tt[nearest] - t_ref), nearest - 1, nearest)
    pairs = zip(xt[nearest, QUATERNION], x_ref[:, QUATERNION], strict=True)
    e_att = np.array([math.degrees(attitude_error_angle(q, q_ref)) for q, q_ref in pairs])
    return t_ref, e_pos, e_att


def thrust_violation(thrust: np.ndarray, tmin: float, tmax: float) -> float:
    """max(u − tmax, tmin − u, 0) over every command (N)."""
    thrust = np.asarray(thrust, dtype=float)
    if thrust.size == 0:
        return 0.0
    if not np.all(np.isfinite(thrust)):
        return math.inf
    return float(max(0.0, np.max(thrust - tmax), np.max(tmin - thrust)))


def velocity_violation(x: np.ndarray, max_linear: float, max_angular: float) -> float:
    """Relative excess of the body velocities over the soft limits, floored at 0 (see module docstring)."""
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return 0.0
    lin = np.max(np.abs(x[:, LINEAR_VELOCITY])) / max_linear - 1.0
    ang = np.max(np.abs(x[:, ANGULAR_VELOCITY])) / max_angular - 1.0
    return float(max(0.0, lin, ang))


def _navigation_error(log: RunLog) -> float | None:
    if len(log.t_est) == 0 or len(log.t_truth) < 2:
        return None
    t = float(log.t_est[-1])
    p_true = np.array([np.interp(t, log.t_truth, log.x_truth[:, i]) for i in range(3)])
    return _r(float(np.linalg.norm(log.x_est[-1, POSITION] - p_true)))


def _r(v: float, digits: int = 5) -> float:
    return round(float(v), digits)


def open_loop_metrics(log: RunLog) -> dict[str, float | None]:
    """drift_m, max_tilt_deg, heading_change_deg of the true state (module docstring); null without truth."""
    if len(log.t_truth) < 2:
        return {'drift_m': None, 'max_tilt_deg': None, 'heading_change_deg': None}
    x = log.x_truth
    qw, qx, qy, qz = (x[:, i] for i in range(3, 7))
    cos_tilt = np.clip(1.0 - 2.0 * (qx**2 + qy**2), -1.0, 1.0)  # R33 of R(q): body z against the vertical
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    turn = math.degrees(math.remainder(float(yaw[-1] - yaw[0]), 2 * math.pi))
    return {
        'drift_m': _r(float(np.linalg.norm(x[-1, POSITION] - x[0, POSITION]))),
        'max_tilt_deg': _r(math.degrees(float(np.max(np.arccos(cos_tilt))))),
        'heading_change_deg': _r(turn),
    }


def target_metrics(log: RunLog, target: Any) -> dict[str, float]:
    """``align_target`` of the module docstring: where the run ended relative to the target at NED ``target``."""
    x = log.x_truth[-1]
    d = np.asarray(target, dtype=float) - x[POSITION]
    qw, qx, qy, qz = (float(v) for v in x[QUATERNION])
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return {
        'horizontal_distance_m': _r(math.hypot(float(d[0]), float(d[1]))),
        'distance_m': _r(float(np.linalg.norm(d))),
        'bearing_error_deg': _r(math.degrees(math.remainder(math.atan2(float(d[1]), float(d[0])) - yaw, 2 * math.pi))),
    }


def compute_metrics(
    log: RunLog,
    limits: Limits,
    scenario: str,
    duration_s: float,
    gate: Any | None = None,
    realtime_factor: float | None = None,
    reference_lead_s: float = 0.0,
    target: Any | None = None,
) -> dict[str, Any]:
    """The metrics dictionary (JSON-ready, no NaN) of one run; ``gate``: a sim.scenario.Gate or None;
    ``reference_lead_s``: how far ahead of its stamp a reference row is meant (cfg.mpc.ts for the node's);
    ``target``: the NED position (m) of the alignment mode's target (``align_target`` metrics), or None."""
    if len(log.t_truth) < 2:
        raise MetricsError('no true state recorded (sim_truth): at least two samples are needed')
    first_true = np.flatnonzero(log.target)
    out: dict[str, Any] = {'scenario': scenario, 'duration_s': _r(duration_s, 3)}
    if len(log.t_ref):
        _, e_pos, e_att = tracking_errors(log, reference_lead_s)
        out.update({
            'rms_position_error_m': _r(math.sqrt(float(np.mean(e_pos**2)))),
            'max_position_error_m': _r(float(np.max(e_pos))),
            'final_position_error_m': _r(float(e_pos[-1])),
            'rms_attitude_error_deg': _r(math.sqrt(float(np.mean(e_att**2)))),
            'final_attitude_error_deg': _r(float(e_att[-1])),
        })  # fmt: skip
        samples: int | None = len(e_pos)
    else:  # open loop: nothing to track
        out.update(dict.fromkeys(REFERENCE_METRICS[:-1]))
        out['not_applicable'] = list(REFERENCE_METRICS)
        samples = None
    out.update({
        'max_thrust_violation_n': _r(thrust_violation(log.thrust, limits.tmin, limits.tmax)),
        'max_velocity_violation': _r(
            velocity_violation(log.x_truth, limits.max_linear_velocity, limits.max_angular_velocity)
        ),
        'final_navigation_error_m': _navigation_error(log),
        'target_reached': bool(log.target[-1]) if len(log.target) else False,
        'target_reached_t': _r(float(log.t_target[first_true[0]]), 3) if first_true.size else None,
        'mpc_solve_ms': _stats_ms(log.solve_ms),
        'realtime_factor': None if realtime_factor is None else _r(realtime_factor, 2),
        'samples': samples,
        **open_loop_metrics(log),
    })  # fmt: skip
    if target is not None:
        out['align_target'] = target_metrics(log, target)
    if gate is not None:
        crossings = gate_crossings(log.t_truth, log.x_truth[:, POSITION], gate.position, gate.width, gate.height)
        forward = [c for c in crossings if c.direction > 0]
        back = [c for c in crossings if c.direction < 0]
        out['gate_crossings'] = [c.to_dict() for c in crossings]
        out['gate_passed_both_ways'] = bool(forward and back and all(c.inside for c in crossings))
    return out


def check_acceptance(metrics: Mapping[str, Any], acceptance: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each acceptance item -> {threshold, value, passed}. Numeric thresholds are upper bounds; flags must match."""
    out: dict[str, dict[str, Any]] = {}
    for key, threshold in acceptance.items():
        value = metrics.get(key)
        if isinstance(threshold, bool):
            passed = value is threshold
        else:
            passed = value is not None and float(value) <= float(threshold)
        out[key] = {'threshold': threshold, 'value': value, 'passed': bool(passed)}
    return out


def series_from_messages(messages: Iterable[tuple[str, Any, float]], topics: TopicMap | None = None) -> RunLog:
    """A RunLog from (topic, message, time) triples, e.g. read back from the run's bag."""
    collector = LogCollector(topics)
    for topic, msg, t in messages:
        collector.add_message(topic, msg, t)
    return collector.log()
