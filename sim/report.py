"""Plots of a closed-loop run, like the seed's figures 52–66 (§10): each axis against its reference, the quaternion,
the eight thrust commands with their bounds, a 3-D path, and the tracking errors.

Every figure is written to a temporary file in the output folder and renamed, so a failed run never leaves a
half-written PNG. Matplotlib's non-interactive Agg canvas is used directly (no global pyplot state).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from proc_control.model.quaternion import continuous_batch
from proc_control.model.state import POSITION, QUATERNION
from proc_control.output import write_atomic
from sim.metrics import Limits, RunLog, gate_crossings, tracking_errors

TRUE_STYLE = {'color': 'tab:blue', 'lw': 1.6, 'label': 'true state (plant)'}
REF_STYLE = {'color': 'tab:orange', 'lw': 1.4, 'ls': '--', 'label': 'reference'}
EST_STYLE = {'color': 'tab:green', 'lw': 0.9, 'alpha': 0.8, 'label': 'estimate (/proc_nav/auv_states)'}
BOUND_STYLE = {'color': 'tab:red', 'lw': 1.0, 'ls': ':'}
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


def plot_thrust(log: RunLog, out: Path, name: str, limits: Limits) -> Path:
    """Figures 59 / 66: the eight thrust commands (N) with the bounds [tmin, tmax]."""
    n = log.thrust.shape[1] if log.thrust.ndim == 2 and log.thrust.shape[1] else 8
    rows = (n + 1) // 2
    fig = Figure(figsize=(11, 1.9 * rows + 1.2), layout='constrained')
    axes = np.atleast_2d(fig.subplots(rows, 2, sharex=True, sharey=True))
    for j in range(rows * 2):
        ax = axes[j // 2, j % 2]
        if j >= n:
            ax.set_visible(False)
            continue
        if len(log.t_thrust):
            ax.step(log.t_thrust, log.thrust[:, j], where='post', color='tab:blue', lw=1.0, label='command')
        ax.axhline(limits.tmax, **BOUND_STYLE, label=f'bounds [{limits.tmin:g}, {limits.tmax:g}] N')
        ax.axhline(limits.tmin, **BOUND_STYLE)
        ax.set_ylabel(f'T{j + 1} [N]')
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc='upper right', fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel('time [s]')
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


PLOTS: tuple[str, ...] = ('position.png', 'quaternion.png', 'thrust.png', 'path3d.png', 'errors.png')


def write_plots(
    log: RunLog,
    out: Path,
    name: str,
    limits: Limits,
    reference_lead_s: float,
    scenario: Any | None = None,
    metrics: dict[str, Any] | None = None,
) -> list[Path]:
    """All the run's figures into ``out`` (which must exist); returns their paths."""
    jobs: list[Callable[[], Path]] = [
        lambda: plot_axes(log, out, name, reference_lead_s),
        lambda: plot_quaternion(log, out, name, reference_lead_s),
        lambda: plot_thrust(log, out, name, limits),
        lambda: plot_path(log, out, name, scenario),
        lambda: plot_errors(log, out, name, reference_lead_s, metrics),
    ]
    return [job() for job in jobs]
