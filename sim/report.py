"""Plots of a run, like the seed's figures (§4, §10): each axis against its reference (52–54, 64), the quaternion
(55–58, 65), the eight thrust commands with their bounds (59, 66), a 3-D path (60–61), the tracking errors; the
generated trajectory alone against its speed profile's limits (50–51, 62–63), the Euler angles in degrees, the body
velocities, the MPC solve time per step and the PWM with its limits; and, for an open-loop run (no reference), the
response to the disturbances τ_E (21–22) instead of the tracking errors.

Every figure is drawn from the run's RunLog (the messages of the bus, the same as the bag's). ``figures`` selects
a subset by name (``sim run --plots``) to keep the cost of a run low where only some are wanted.

Every figure is written to a temporary file in the output folder and renamed, so a failed run never leaves a
half-written PNG. Matplotlib's non-interactive Agg canvas is used directly (no global pyplot state).
"""

from __future__ import annotations

import io
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from proc_control.model.quaternion import continuous_batch, euler_from_quat_batch, rotation_matrix_batch
from proc_control.model.state import ANGULAR_VELOCITY, LINEAR_VELOCITY, POSITION, QUATERNION
from proc_control.output import write_atomic
from sim.metrics import Limits, RunLog, gate_crossings, tracking_errors
from sim.scenario import TWIST_AXES, align_target

TRUE_STYLE = {'color': 'tab:blue', 'lw': 1.6, 'label': 'true state (plant)'}
REF_STYLE = {'color': 'tab:orange', 'lw': 1.4, 'ls': '--', 'label': 'reference'}
EST_STYLE = {'color': 'tab:green', 'lw': 0.9, 'alpha': 0.8, 'label': 'estimate (/proc_nav/auv_states)'}
BOUND_STYLE: Mapping[str, Any] = {'color': 'tab:red', 'lw': 1.0, 'ls': ':'}
DPI = 110


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, format='png')
    return write_atomic(path, buf.getvalue())


def _title(fig: Figure, title: str, subtitle: str) -> None:
    fig.suptitle(f'{title}\n{subtitle}', fontsize=11)


def _ref_t(log: RunLog, lead: float) -> np.ndarray:
    return log.t_ref + lead


def plot_axes(log: RunLog, out: Path, name: str, lead: float) -> Path:
    """Figures 52–54 / 64: x, y, z (m) of the plant against the reference (and the node's estimate)."""
    fig = Figure(figsize=(10, 8.5), layout='constrained')
    axes = fig.subplots(3, 1, sharex=True)
    for i, (ax, label) in enumerate(zip(axes, ('x (north)', 'y (east)', 'z (depth, down)'), strict=True)):
        ax.plot(log.t_truth, log.x_truth[:, i], **TRUE_STYLE)
        ax.plot(_ref_t(log, lead), log.x_ref[:, i], **REF_STYLE)
        if len(log.t_est):
            ax.plot(log.t_est, log.x_est[:, i], **EST_STYLE)
        ax.set_ylabel(f'{label} [m]')
        ax.grid(True, alpha=0.3)
        if i == 2:
            ax.invert_yaxis()
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    _title(fig, f'{name}: position response (NED)', 'cf. seed figures 52–54, 64')
    return _save(fig, out / 'position.png')


def _continuous(q: np.ndarray, like: np.ndarray | None = None) -> np.ndarray:
    """Quaternions with a continuous sign (q ≡ −q) for plotting; aligned with ``like`` row by row when given."""
    q = np.array(q, dtype=float)
    if len(q) == 0 or like is None:
        return continuous_batch(q)
    return q * np.where(np.sum(q * like, axis=1) < 0, -1.0, 1.0)[:, None]


def plot_quaternion(log: RunLog, out: Path, name: str, lead: float) -> Path:
    """Figures 55–58 / 65: η, ε1, ε2, ε3 of the plant against the reference."""
    fig = Figure(figsize=(10, 9), layout='constrained')
    axes = fig.subplots(4, 1, sharex=True)
    q_true = _continuous(log.x_truth[:, QUATERNION])
    t_ref = _ref_t(log, lead)
    like = np.column_stack([np.interp(t_ref, log.t_truth, q_true[:, i]) for i in range(4)]) if len(t_ref) else None
    q_ref = _continuous(log.x_ref[:, QUATERNION], like)
    for i, (ax, label) in enumerate(zip(axes, ('η (qw)', 'ε1 (qx)', 'ε2 (qy)', 'ε3 (qz)'), strict=True)):
        ax.plot(log.t_truth, q_true[:, i], **TRUE_STYLE)
        ax.plot(t_ref, q_ref[:, i], **REF_STYLE)
        ax.set_ylabel(f'{label} [-]')
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    _title(fig, f'{name}: attitude quaternion response (body → NED, scalar first)', 'cf. seed figures 55–58, 65')
    return _save(fig, out / 'quaternion.png')


def _per_thruster(t: np.ndarray, values: np.ndarray, label: str, unit: str, draw_limits: Any) -> Figure:
    """A 2-column grid with one axis per thruster: ``values[:, j]`` stepped over ``t`` with its limits drawn by
    ``draw_limits(ax)``; the thrust and the PWM figures share it."""
    n = values.shape[1] if values.ndim == 2 and values.shape[1] else 8
    rows = (n + 1) // 2
    fig = Figure(figsize=(11, 1.9 * rows + 1.2), layout='constrained')
    axes = np.atleast_2d(fig.subplots(rows, 2, sharex=True, sharey=True))
    for j in range(rows * 2):
        ax = axes[j // 2, j % 2]
        if j >= n:
            ax.set_visible(False)
            continue
        if len(t):
            ax.step(t, values[:, j], where='post', color='tab:blue', lw=1.0, label=label)
        draw_limits(ax)
        ax.set_ylabel(f'T{j + 1} [{unit}]')
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc='upper right', fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time [s]')
    return fig


def plot_thrust(log: RunLog, out: Path, name: str, limits: Limits) -> Path:
    """Figures 59 / 66: the eight thrust commands (N) with the bounds [tmin, tmax]."""

    def bounds(ax: Any) -> None:
        ax.axhline(limits.tmax, **BOUND_STYLE, label=f'bounds [{limits.tmin:g}, {limits.tmax:g}] N')
        ax.axhline(limits.tmin, **BOUND_STYLE)

    fig = _per_thruster(log.t_thrust, log.thrust, 'command', 'N', bounds)
    _title(fig, f'{name}: MPC thrust commands', 'cf. seed figures 59, 66 (exact commands, before PWM)')
    return _save(fig, out / 'thrust.png')


def _heading_arrows(ax: Any, log: RunLog, every_s: float) -> None:
    """Body x axis (heading) of the plant on the top view, every ``every_s`` seconds."""
    if len(log.t_truth) < 2:
        return
    step = max(1, round(every_s / max(float(np.median(np.diff(log.t_truth))), 1e-9)))
    x = log.x_truth[::step]
    qw, qx, qy, qz = x[:, 3], x[:, 4], x[:, 5], x[:, 6]
    hx, hy = 1 - 2 * (qy**2 + qz**2), 2 * (qx * qy + qw * qz)  # first column of R(q), projected on the plane
    # quiver in (east, north) so that north is up on the page
    ax.quiver(x[:, 1], x[:, 0], hy, hx, color='tab:blue', alpha=0.6, width=0.004, scale=25, label='heading (body x)')


def plot_path(log: RunLog, out: Path, name: str, scenario: Any | None = None) -> Path:
    """Figure 61 style: the 3-D path (depth down) of the plant and of the reference, and a top view with the
    heading, the gate (and where it was crossed) and the pole."""
    fig = Figure(figsize=(15, 6.5), layout='constrained')
    ax = fig.add_subplot(1, 2, 1, projection='3d')
    top = fig.add_subplot(1, 2, 2)
    p, r = log.x_truth[:, POSITION], log.x_ref[:, POSITION]
    gate = getattr(scenario, 'gate', None)
    pole = getattr(scenario, 'pole', None)

    ax.plot(p[:, 0], p[:, 1], p[:, 2], color='tab:blue', lw=1.6, label='true path')
    if len(r):
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color='tab:orange', lw=1.2, ls='--', label='reference')
    ax.scatter([p[0, 0]], [p[0, 1]], [p[0, 2]], color='tab:green', s=30, label='start')
    ax.scatter([p[-1, 0]], [p[-1, 1]], [p[-1, 2]], color='black', s=30, label='end')
    zs = np.concatenate([p[:, 2], r[:, 2]]) if len(r) else p[:, 2]
    zlo, zhi = float(np.min(zs)) - 0.3, float(np.max(zs)) + 0.3
    if gate is not None:
        gx, gy, gz = (float(v) for v in gate.position)
        h = gate.height if gate.height is not None else zhi - zlo
        z0, z1 = (gz - h / 2, gz + h / 2) if gate.height is not None else (zlo, zhi)
        w = gate.width / 2
        for y in (gy - w, gy + w):
            ax.plot([gx, gx], [y, y], [z0, z1], color='tab:red', lw=3)
        ax.plot([gx, gx], [gy - w, gy + w], [z0, z0], color='tab:red', lw=2, label=f'gate ({gate.width:g} m)')
    if pole is not None:
        px, py = (float(v) for v in pole.position)
        ax.plot([px, px], [py, py], [zlo, zhi], color='tab:purple', lw=3, label='pole')
    # Each axis spans at least 0.5 m of data, so that centimetres of sway are not blown up to the size of the
    # path, and is drawn at least a third as long as the longest, so that a metre of depth beside 20 m of
    # travel stays visible (hence "stretched").
    pts = np.vstack([p, r]) if len(r) else p
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    lo[2], hi[2] = zlo, zhi
    rng = np.maximum(hi - lo, 0.5)
    mid = (hi + lo) / 2
    ax.set_xlim(mid[0] - rng[0] / 2, mid[0] + rng[0] / 2)
    ax.set_ylim(mid[1] - rng[1] / 2, mid[1] + rng[1] / 2)
    ax.set_zlim(mid[2] + rng[2] / 2, mid[2] - rng[2] / 2)  # depth down
    ax.set_box_aspect(tuple(np.maximum(rng, float(rng.max()) / 3)))
    ax.set_xlabel('x north [m]')
    ax.set_ylabel('y east [m]')
    ax.set_zlabel('z depth [m]')
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title('3-D path (short axes stretched)', fontsize=10)

    # top view: east to the right, north up
    top.plot(p[:, 1], p[:, 0], color='tab:blue', lw=1.6, label='true path')
    if len(r):
        top.plot(r[:, 1], r[:, 0], color='tab:orange', lw=1.2, ls='--', label='reference')
    _heading_arrows(top, log, every_s=2.0)
    if gate is not None:
        gx, gy = float(gate.position[0]), float(gate.position[1])
        w = gate.width / 2
        top.plot([gy - w, gy + w], [gx, gx], color='tab:red', lw=4, solid_capstyle='butt', label='gate opening')
        for c in gate_crossings(log.t_truth, p, gate.position, gate.width, gate.height):
            marker = 'o' if c.inside else 'X'
            top.scatter(
                [gy + c.offset_m],
                [gx],
                marker=marker,
                s=70,
                facecolors='none' if c.inside else 'red',
                edgecolors='black',
                zorder=4,
            )
            top.annotate(
                f'{"→" if c.direction > 0 else "←"} {c.t:.0f} s, {100 * c.offset_m:+.1f} cm',
                (gy + c.offset_m, gx),
                xytext=(12, 8 if c.direction > 0 else -14),
                textcoords='offset points',
                fontsize=8,
            )
    target = align_target(scenario) if scenario is not None else None
    if target is not None:
        top.scatter([target[1]], [target[0]], marker='*', color='tab:red', s=140, zorder=4, label='align target')
    if pole is not None:
        top.scatter([float(pole.position[1])], [float(pole.position[0])], color='tab:purple', s=80, label='pole')
    top.scatter([p[0, 1]], [p[0, 0]], color='tab:green', s=30, zorder=3, label='start')
    top.scatter([p[-1, 1]], [p[-1, 0]], color='black', s=30, zorder=3, label='end')
    top.set_aspect('equal', adjustable='datalim')
    top.set_xlabel('y east [m]')
    top.set_ylabel('x north [m]')
    top.grid(True, alpha=0.3)
    top.legend(loc='best', fontsize=8)
    top.set_title('top view (north up)', fontsize=10)
    _title(fig, f'{name}: path (NED)', 'cf. seed figures 60–61')
    return _save(fig, out / 'path3d.png')


def plot_errors(log: RunLog, out: Path, name: str, lead: float, metrics: dict[str, Any] | None = None) -> Path:
    """Position (m) and attitude (deg) tracking errors over time, as sim.metrics defines them."""
    t, e_pos, e_att = tracking_errors(log, lead)
    fig = Figure(figsize=(10, 6), layout='constrained')
    a1, a2 = fig.subplots(2, 1, sharex=True)
    a1.plot(t, 100 * e_pos, color='tab:blue', lw=1.2, label='‖p_true − p_ref‖')
    a1.set_ylabel('position error [cm]')
    a2.plot(t, e_att, color='tab:blue', lw=1.2, label='angle of q_ref* ⊗ q_true')
    a2.set_ylabel('attitude error [deg]')
    a2.set_xlabel('time [s]')
    if metrics:
        a1.axhline(100 * metrics['rms_position_error_m'], **BOUND_STYLE, label='rms')
        a2.axhline(metrics['rms_attitude_error_deg'], **BOUND_STYLE, label='rms')
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    _title(fig, f'{name}: tracking errors (true state against the reference)', 'definitions in sim/metrics.py')
    return _save(fig, out / 'errors.png')


def euler_deg(x: np.ndarray) -> np.ndarray:
    """(n, 3) roll, pitch, yaw in degrees (ZYX) of the quaternions of states x (n, 13); yaw unwrapped."""
    if len(x) == 0:
        return np.zeros((0, 3))
    rpy = euler_from_quat_batch(x[:, QUATERNION])
    rpy[:, 2] = np.unwrap(rpy[:, 2])
    return np.degrees(rpy)


def world_velocity(x: np.ndarray) -> np.ndarray:
    """(n, 3) NED velocity ṗ = R(q) ν of states x (n, 13) (the derivative the speed profiles bound)."""
    if len(x) == 0:
        return np.zeros((0, 3))
    return np.einsum('nij,nj->ni', rotation_matrix_batch(x[:, QUATERNION]), x[:, LINEAR_VELOCITY])


@dataclass(frozen=True)
class FigureLimits:
    """The bounds the extra figures draw, from the vehicle file: the control period (s), PWM (µs) and the fastest
    speed profile the scenario's waypoints use (per axis: m/s, m/s², rad/s; seed §7, SONIA's planner limits)."""

    ts: float
    pwm_min: float
    pwm_max: float
    pwm_neutral: float
    linear_speed: float
    acceleration: float
    angular_speed: float

    @classmethod
    def from_config(cls, cfg: Any, scenario: Any | None = None) -> FigureLimits:
        profiles = cfg.trajectory.speed_profiles  # index = AddPose.speed
        used = {w.speed for w in getattr(scenario, 'waypoints', ())} or {0}
        chosen = [profiles[k] for k in sorted(used) if 0 <= k < len(profiles)] or [profiles[0]]
        pw = cfg.power
        return cls(
            float(cfg.mpc.ts), float(pw.pwm_min), float(pw.pwm_max), float(pw.pwm_neutral),
            max(p.linear_speed for p in chosen), max(p.acceleration for p in chosen),
            max(p.angular_speed for p in chosen),
        )  # fmt: skip


_XYZ = ('x (north)', 'y (east)', 'z (down)')


def _bounds(ax: Any, value: float, label: str) -> None:
    ax.axhline(value, **BOUND_STYLE, label=label)
    ax.axhline(-value, **BOUND_STYLE)


def trajectory_series(log: RunLog, lead: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What figure trajectory.png draws: (t, position, NED velocity R(q)ν, NED acceleration by central differences
    of that velocity, body rates) of the reference rows, t = stamp + lead."""
    t = _ref_t(log, lead)
    x = log.x_ref
    v = world_velocity(x)
    a = np.gradient(v, t, axis=0) if len(t) > 2 else np.zeros_like(v)
    return t, x[:, POSITION], v, a, x[:, ANGULAR_VELOCITY]


def plot_trajectory(log: RunLog, out: Path, name: str, lead: float, fl: FigureLimits) -> Path:
    """Figures 50–51 / 62–63: the reference alone (what the generator produced and the node sent to the MPC):
    position, NED velocity and acceleration (finite differences of the velocity) per axis against the speed
    profile's limits, and the body angular rates against the angular speed limit."""
    t, p, v, a, w = trajectory_series(log, lead)
    fig = Figure(figsize=(10, 10), layout='constrained')
    axes = fig.subplots(4, 1, sharex=True)
    for i, label in enumerate(_XYZ):
        axes[0].plot(t, p[:, i], lw=1.3, label=label)
        axes[1].plot(t, v[:, i], lw=1.3, label=label)
        axes[2].plot(t, a[:, i], lw=1.0, label=label)
    for i, label in enumerate(('p', 'q', 'r')):
        axes[3].plot(t, w[:, i], lw=1.3, label=label)
    _bounds(axes[1], fl.linear_speed, f'±{fl.linear_speed:g} m/s (profile)')
    _bounds(axes[2], fl.acceleration, f'±{fl.acceleration:g} m/s² (profile)')
    _bounds(axes[3], fl.angular_speed, f'±{fl.angular_speed:g} rad/s (profile)')
    for ax, unit in zip(axes, ('position [m]', 'velocity NED [m/s]', 'acceleration NED [m/s²]', 'body rates [rad/s]'),
                        strict=True):  # fmt: skip
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right', fontsize=8, ncol=4)
    axes[-1].set_xlabel('time [s]')
    _title(fig, f'{name}: generated trajectory (the reference alone)', 'cf. seed figures 50–51, 62–63')
    return _save(fig, out / 'trajectory.png')


def plot_euler(log: RunLog, out: Path, name: str, lead: float) -> Path:
    """Roll, pitch and yaw (deg, ZYX) of the plant against the reference."""
    fig = Figure(figsize=(10, 7.5), layout='constrained')
    axes = fig.subplots(3, 1, sharex=True)
    e_true, e_ref = euler_deg(log.x_truth), euler_deg(log.x_ref)
    if len(e_ref) and len(e_true):  # the same turn as the truth (unwrap may start a turn apart)
        e_ref[:, 2] += 360.0 * np.round((e_true[0, 2] - e_ref[0, 2]) / 360.0)
    for i, (ax, label) in enumerate(zip(axes, ('roll φ', 'pitch θ', 'yaw ψ'), strict=True)):
        ax.plot(log.t_truth, e_true[:, i], **TRUE_STYLE)
        if len(e_ref):
            ax.plot(_ref_t(log, lead), e_ref[:, i], **REF_STYLE)
        ax.set_ylabel(f'{label} [deg]')
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    _title(fig, f'{name}: Euler angles (ZYX, degrees)', 'from the quaternions of the run')
    return _save(fig, out / 'euler.png')


def plot_body_velocity(log: RunLog, out: Path, name: str, lead: float) -> Path:
    """u, v, w (m/s) and p, q, r (rad/s) of the plant against the reference and the estimate."""
    fig = Figure(figsize=(11, 8), layout='constrained')
    axes = fig.subplots(3, 2, sharex=True)
    labels = ('u [m/s]', 'v [m/s]', 'w [m/s]', 'p [rad/s]', 'q [rad/s]', 'r [rad/s]')
    for j, label in enumerate(labels):
        ax = axes[j % 3, j // 3]
        ax.plot(log.t_truth, log.x_truth[:, 7 + j], **TRUE_STYLE)
        if len(log.t_ref):
            ax.plot(_ref_t(log, lead), log.x_ref[:, 7 + j], **REF_STYLE)
        if len(log.t_est):
            ax.plot(log.t_est, log.x_est[:, 7 + j], **EST_STYLE)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc='best', fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time [s]')
    _title(fig, f'{name}: body velocities', 'true (plant), reference and estimate')
    return _save(fig, out / 'velocity.png')


def plot_solve_time(log: RunLog, out: Path, name: str, fl: FigureLimits) -> Path:
    """The MPC step's time (ms, wall clock, topic mpc_solve_time) at every control step, against the period."""
    fig = Figure(figsize=(10, 4.5), layout='constrained')
    ax = fig.subplots(1, 1)
    ax.plot(log.t_solve, log.solve_ms, '.', ms=2.5, color='tab:blue', label='MPC step')
    ax.axhline(1e3 * fl.ts, **BOUND_STYLE, label=f'control period {1e3 * fl.ts:g} ms')
    if len(log.solve_ms):
        ax.axhline(float(np.median(log.solve_ms)), color='tab:green', lw=1.0, label='median')
    ax.set_ylabel('solve time [ms]')
    ax.set_xlabel('time [s]')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right', fontsize=8)
    _title(fig, f'{name}: MPC solve time per step', 'linearisation, QP update and OSQP solve (wall clock)')
    return _save(fig, out / 'solve_time.png')


def plot_pwm(log: RunLog, out: Path, name: str, fl: FigureLimits) -> Path:
    """The PWM (µs) sent to each thruster with [pwm_min, pwm_max] and the neutral."""

    def bounds(ax: Any) -> None:
        ax.axhline(fl.pwm_max, **BOUND_STYLE, label=f'[{fl.pwm_min:g}, {fl.pwm_max:g}] µs')
        ax.axhline(fl.pwm_min, **BOUND_STYLE)
        ax.axhline(fl.pwm_neutral, color='grey', lw=0.8, label=f'neutral {fl.pwm_neutral:g} µs')

    fig = _per_thruster(log.t_pwm, log.pwm, 'PWM', 'µs', bounds)
    _title(fig, f'{name}: thruster PWM', '/provider_thruster/thruster_pwm (after the T-200 table)')
    return _save(fig, out / 'pwm.png')


def plot_disturbance_response(log: RunLog, out: Path, name: str, scenario: Any | None = None) -> Path:
    """Figures 21–22: the open-loop response (no reference) — the true position relative to the start, the Euler
    angles (deg), and the disturbance τ_E (topic sim_disturbance) that drove it; the scenario's scripted twist
    segments shaded."""
    fig = Figure(figsize=(10, 10), layout='constrained')
    axes = fig.subplots(4, 1, sharex=True)
    p = log.x_truth[:, POSITION] - log.x_truth[0, POSITION]
    e = euler_deg(log.x_truth)
    for i, label in enumerate(_XYZ):
        axes[0].plot(log.t_truth, p[:, i], lw=1.3, label=label)
    for i, label in enumerate(('roll φ', 'pitch θ', 'yaw ψ')):
        axes[1].plot(log.t_truth, e[:, i] - e[0, i], lw=1.3, label=label)
    for i, label in enumerate(('X', 'Y', 'Z')):
        axes[2].plot(log.t_disturbance, log.disturbance[:, i] if len(log.disturbance) else [], lw=1.0, label=label)
    for i, label in enumerate(('K', 'M', 'N')):
        axes[3].plot(log.t_disturbance, log.disturbance[:, 3 + i] if len(log.disturbance) else [], lw=1.0, label=label)
    units = ('position − start [m]', 'attitude − start [deg]', 'τ_E force [N]', 'τ_E moment [N·m]')
    for k, seg in enumerate(getattr(scenario, 'twist', ())):
        for ax in axes[:2]:
            span = f'twist {TWIST_AXES[seg.axis]} {seg.shape} {seg.amplitude:g}' if ax is axes[0] else None
            ax.axvspan(seg.start, seg.end, color=f'C{3 + k % 6}', alpha=0.12, label=span)
    for ax, unit in zip(axes, units, strict=True):
        ax.set_ylabel(unit)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper left', fontsize=8, ncol=3)
    axes[-1].set_xlabel('time [s]')
    _title(fig, f'{name}: open-loop response to the disturbances', 'cf. seed figures 21–22 (no controller)')
    return _save(fig, out / 'disturbance_response.png')


#: The closed-loop figures with the reference (in order), without a reference (open loop), and every name.
PLOTS: tuple[str, ...] = (
    'position.png', 'quaternion.png', 'thrust.png', 'path3d.png', 'errors.png',
    'trajectory.png', 'euler.png', 'velocity.png', 'solve_time.png', 'pwm.png',
)  # fmt: skip
OPEN_LOOP_PLOTS: tuple[str, ...] = (
    'position.png', 'quaternion.png', 'thrust.png', 'path3d.png', 'euler.png', 'velocity.png', 'pwm.png',
    'disturbance_response.png',
)  # fmt: skip
ALL_PLOTS: tuple[str, ...] = (*PLOTS, 'disturbance_response.png')
#: The figures that need the vehicle file (FigureLimits): without it they are not drawn.
_NEEDS_LIMITS = ('trajectory.png', 'solve_time.png', 'pwm.png')


class ReportError(ValueError):
    """An unknown figure name was asked for."""


def select_figures(names: Iterable[str]) -> tuple[str, ...]:
    """Figure names (with or without .png) checked against ALL_PLOTS; the order of ALL_PLOTS."""
    wanted = {n if n.endswith('.png') else f'{n}.png' for n in names}
    unknown = sorted(wanted - set(ALL_PLOTS))
    if unknown:
        known = ', '.join(p[:-4] for p in ALL_PLOTS)
        raise ReportError(f'unknown figure {unknown[0][:-4]!r} (known: {known})')
    return tuple(p for p in ALL_PLOTS if p in wanted)


def write_plots(
    log: RunLog,
    out: Path,
    name: str,
    limits: Limits,
    reference_lead_s: float,
    scenario: Any | None = None,
    metrics: dict[str, Any] | None = None,
    figures: Iterable[str] | None = None,
    figure_limits: FigureLimits | None = None,
) -> list[Path]:
    """The run's figures into ``out`` (which must exist); returns their paths. ``figures``: names to draw (default:
    PLOTS, or OPEN_LOOP_PLOTS for a run without a reference); a figure that needs ``figure_limits`` is skipped
    without them, a tracking figure is skipped without a reference."""
    lead = reference_lead_s
    fl = figure_limits
    jobs: dict[str, Callable[[], Path]] = {
        'position.png': lambda: plot_axes(log, out, name, lead),
        'quaternion.png': lambda: plot_quaternion(log, out, name, lead),
        'thrust.png': lambda: plot_thrust(log, out, name, limits),
        'path3d.png': lambda: plot_path(log, out, name, scenario),
        'errors.png': lambda: plot_errors(log, out, name, lead, metrics),
        'trajectory.png': lambda: plot_trajectory(log, out, name, lead, fl),  # type: ignore[arg-type]
        'euler.png': lambda: plot_euler(log, out, name, lead),
        'velocity.png': lambda: plot_body_velocity(log, out, name, lead),
        'solve_time.png': lambda: plot_solve_time(log, out, name, fl),  # type: ignore[arg-type]
        'pwm.png': lambda: plot_pwm(log, out, name, fl),  # type: ignore[arg-type]
        'disturbance_response.png': lambda: plot_disturbance_response(log, out, name, scenario),
    }
    has_ref = len(log.t_ref) > 0
    names = select_figures(figures) if figures is not None else (PLOTS if has_ref else OPEN_LOOP_PLOTS)
    drawn = []
    for fig in names:
        if fig in _NEEDS_LIMITS and fl is None:
            continue
        if fig in ('errors.png', 'trajectory.png') and not has_ref:
            continue
        drawn.append(jobs[fig]())
    return drawn
