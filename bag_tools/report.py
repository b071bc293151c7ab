"""The replay report: DIR/report.txt, DIR/summary.json and PNG figures (matplotlib, Agg backend; no window).

Written for a control engineer: the first line says what the recording could and could not show (no recorded
commands: nothing to compare; no recorded set_mode: the reference is the replay's own hold), then the vehicle
assumed and why, the tracking error per axis (x, y, z in m; roll, pitch, yaw in degrees), and how long each
thruster sat at its thrust and PWM limits. Figures: pose.png (each axis: estimate with reference, and the error,
each on its own scale), thrust.png and thruster_pwm.png (with the limits, recorded commands when there are any).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.replay import Decimated
from proc_control.model.quaternion import euler_from_quat_batch
from proc_control.output import jsonable, write_atomic

AXES = (('x', 'm'), ('y', 'm'), ('z', 'm'), ('roll', 'deg'), ('pitch', 'deg'), ('yaw', 'deg'))


def _save(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=80)
    write_atomic(path, buf.getvalue())


# -- numbers -----------------------------------------------------------------------------------------------
def pose_axes(series: Decimated | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, [x, y, z, roll, pitch, yaw]) with angles in degrees, yaw unwrapped; None when empty."""
    if series is None or not series.t:
        return None
    v = np.array(series.v, dtype=float)
    euler = np.degrees(np.unwrap(euler_from_quat_batch(v[:, 3:7]), axis=0))
    return np.array(series.t), np.column_stack([v[:, :3], euler])


def tracking(state: Decimated | None, reference: Decimated | None) -> dict[str, Any]:
    """Reference minus estimate per axis at the reference's times (estimate interpolated; angles wrapped to
    ±180°): {'t': times, 'error': (n, 6), 'axes': {name: {unit, rms, max_abs}}}; {} without both series."""
    est, ref = pose_axes(state), pose_axes(reference)
    if est is None or ref is None:
        return {}
    (ts, vs), (tr, vr) = est, ref
    inside = (tr >= ts[0]) & (tr <= ts[-1])
    if not inside.any():
        return {}
    tr, vr = tr[inside], vr[inside]
    error = np.column_stack([vr[:, i] - np.interp(tr, ts, vs[:, i]) for i in range(6)])
    error[:, 3:] = (error[:, 3:] + 180.0) % 360.0 - 180.0
    stats = {
        name: {
            'unit': unit,
            'rms': float(np.sqrt(np.mean(error[:, i] ** 2))),
            'max_abs': float(np.abs(error[:, i]).max()),
        }
        for i, (name, unit) in enumerate(AXES)
    }
    return {'t': tr, 'error': error, 'axes': stats}


def findings(summary: dict[str, Any], track: dict[str, Any] | None = None) -> list[str]:
    """The report's lines; the first says what the recording could and could not show."""
    ref = summary.get('reference', {})
    choice = summary.get('vehicle_choice') or {'vehicle': summary.get('vehicle'), 'why': 'given'}
    compared = {k: c for k, c in summary.get('comparison', {}).items() if c.get('samples')}
    state = summary.get('state_from')
    if summary.get('adapter'):
        state = f'{state} (legacy encoding read through {summary["adapter"]})'
    duration = summary.get('duration_s', 0.0)
    could = f'how this controller ({choice["vehicle"]}) acts on {duration:.1f} s of recorded {state}'
    # open loop: the new commands move nothing, the state stays the recorded one
    could_not = ['how the vehicle would have moved under these commands (the state is the recorded one)']
    if compared:
        could += ', compared with the recorded ' + ' and '.join(sorted(compared))
    else:
        could_not.append('no recorded thruster commands: nothing to compare the new commands with')
    if ref.get('kind') == 'hold':
        could_not.append(
            "no recorded set_mode or waypoints: the reference is the replay's own hold of the first pose, not the "
            'mission the vehicle flew'
        )
    elif ref.get('kind') == 'file':
        could_not.append(f'the reference is the waypoints file {ref.get("source")}, not a recorded one')
    elif ref.get('modes_sent'):
        could_not.append(f'no recorded set_mode: the mode is inferred from {ref.get("mode_from")}')
    lines = [f'Could show: {could}. Could not show: ' + ('; '.join(could_not) or 'nothing missing') + '.']
    lines.append(f'vehicle: {choice["vehicle"]} ({choice["why"]})')
    for note in summary.get('adapter_notes', []):
        lines.append(f'adapter {summary["adapter"]}: {note}')
    if ref.get('kind') == 'hold':
        lines.append(
            f'reference: hold of the pose in mode {ref.get("mode")} from '
            f't={(ref.get("sent_at") or summary["clock_start"]) - summary["clock_start"]:.2f} s'
        )
    if track:
        lines.append('tracking error (reference - estimate):')
        for name, a in track['axes'].items():
            lines.append(f'  {name:<5} rms {a["rms"]:.3f} {a["unit"]}, max {a["max_abs"]:.3f} {a["unit"]}')
    else:
        lines.append('tracking error: not available (the node published no reference)')
    names = summary.get('thrusters') or []
    for key, label in (('thrust_command', 'thrust'), ('thruster_pwm', 'PWM')):
        sat = summary.get('saturation', {}).get(key)
        if not sat or not sat['samples']:
            continue
        low, high = sat['limits']
        unit = 'µs' if sat['unit'] == 'us' else sat['unit']
        per = ', '.join(f'{n} {s:.1f} s' for n, s in zip(names, sat['at_limit_s'], strict=False))
        lines.append(
            f'{label} at its limits [{low:g}, {high:g}] {unit} over {sat["samples"]} commands: {per}; '
            f'any thruster at a limit {sat["any_at_limit_s"]:.1f} s'
        )
    for key, c in compared.items():
        unit = 'µs' if c['unit'] == 'us' else c['unit']
        lines.append(
            f'{key} vs recorded: {c["samples"]} samples, rms {c["rms_all"]:.3f} {unit}, max {c["max_all"]:.3f} {unit}'
        )
    for warning in summary.get('warnings', []):
        lines.append(f'warning: {warning}')
    return lines


# -- figures -----------------------------------------------------------------------------------------------
def _pose_figure(plt: Any, summary: dict[str, Any], series: dict[str, Decimated], track: dict[str, Any]) -> Any:
    est, ref = pose_axes(series.get('state')), pose_axes(series.get('reference'))
    t0 = summary.get('clock_start', 0.0)
    fig, axes = plt.subplots(6, 2, figsize=(13, 15), sharex=True)
    for i, (name, unit) in enumerate(AXES):
        left, right = axes[i]
        if est is not None:
            left.plot(est[0] - t0, est[1][:, i], color='C0', lw=1.2, label='estimate')
        if ref is not None:
            left.plot(ref[0] - t0, ref[1][:, i], color='C1', lw=1.2, ls='--', label='reference')
        left.set_ylabel(f'{name} ({unit})')
        left.set_title(f'{name}: estimate and reference', fontsize=10)
        if track:
            a = track['axes'][name]
            right.plot(track['t'] - t0, track['error'][:, i], color='C3', lw=1.0)
            right.axhline(0.0, color='0.5', lw=0.6)
            right.set_title(f'{name} error: rms {a["rms"]:.3g} {unit}, max {a["max_abs"]:.3g} {unit}', fontsize=10)
        else:
            right.text(0.5, 0.5, 'no reference published', ha='center', va='center', transform=right.transAxes)
            right.set_title(f'{name} error', fontsize=10)
        right.set_ylabel(f'error ({unit})')
        for ax in (left, right):
            ax.grid(alpha=0.3)
            ax.ticklabel_format(axis='y', useOffset=False, style='plain')
    axes[0][0].legend(fontsize=9, loc='best')
    for ax in axes[-1]:
        ax.set_xlabel('time from start (s)')
    choice = summary.get('vehicle_choice') or {'vehicle': summary.get('vehicle')}
    fig.suptitle(f'pose: estimate (/proc_nav/auv_states), reference and error ({choice["vehicle"]})', fontsize=12)
    fig.tight_layout()
    return fig


def _command_figure(
    plt: Any, summary: dict[str, Any], new: Decimated, recorded: Decimated | None, key: str, unit: str, title: str
) -> Any:
    names = summary.get('thrusters') or []
    sat = summary.get('saturation', {}).get(key)
    cmp = summary.get('comparison', {}).get(key, {})
    t0 = summary.get('clock_start', 0.0)
    tn, vn = np.array(new.t), np.array(new.v, dtype=float)
    rec = recorded if recorded is not None and recorded.t else None  # no recorded commands: replay alone
    n = vn.shape[1]
    rows = (n + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(13, 2.6 * rows + 1), sharex=True, squeeze=False)
    for i, ax in enumerate(axes.flat[:n]):
        if rec is not None:
            tr, vr = np.array(rec.t), np.array(rec.v, dtype=float)
            ax.plot(tr - t0, vr[:, i], color='0.55', lw=1.6, label='recorded')
        ax.plot(tn - t0, vn[:, i], color='C0', lw=0.9, label='replay')
        if sat:
            low, high = sat['limits']
            for bound in (low, high):
                ax.axhline(bound, color='C3', ls='--', lw=0.9)
            span = high - low
            ax.set_ylim(low - 0.08 * span, high + 0.08 * span)  # the limits always in view: headroom at a glance
        if key == 'thruster_pwm':
            ax.axhline(1500, color='0.6', ls=':', lw=0.8)
        label = names[i] if i < len(names) else f'T{i + 1}'
        if sat and sat['samples']:
            label += f': {sat["at_limit_s"][i]:.1f} s at a limit ({100 * sat["fraction"][i]:.0f} %)'
        if cmp.get('rms'):
            label += f', rms vs recorded {cmp["rms"][i]:.2f}'
        ax.set_title(label, fontsize=10)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=9, loc='best')
    for ax in axes[-1]:
        ax.set_xlabel('time from start (s)')
    limits = f' (limits dashed: {sat["limits"][0]:g} / {sat["limits"][1]:g} {unit})' if sat else ''
    fig.suptitle(
        title + (': recorded vs replayed' if rec is not None else ' (replay; none recorded)') + limits, fontsize=12
    )
    fig.tight_layout()
    return fig


def write_report(directory: str | Path, summary: dict[str, Any], series: dict[str, Decimated]) -> list[Path]:
    """Write the figures, report.txt and summary.json into ``directory`` (created); returns the files written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    files: list[Path] = []
    track = tracking(series.get('state'), series.get('reference'))

    def save(fig: Any, name: str) -> None:
        path = out / name
        _save(fig, path)
        plt.close(fig)
        files.append(path)

    if pose_axes(series.get('state')) is not None:
        save(_pose_figure(plt, summary, series, track), 'pose.png')
    thrust = series.get('new_thrust')
    if thrust is not None and thrust.t:
        fig = _command_figure(plt, summary, thrust, series.get('recorded_thrust'), 'thrust_command', 'N', 'thrust')
        save(fig, 'thrust.png')
    pwm = series.get('new_pwm')
    if pwm is not None and pwm.t:
        fig = _command_figure(plt, summary, pwm, series.get('recorded_pwm'), 'thruster_pwm', 'µs', 'thruster PWM')
        save(fig, 'thruster_pwm.png')
    lines = findings(summary, track)
    plots = [p.name for p in files]
    lines.append('figures: ' + (', '.join(plots) or 'none'))
    report_txt = out / 'report.txt'
    write_atomic(report_txt, ('\n'.join(lines) + '\n').encode())
    tracking_json = track.get('axes', {}) if track else {}
    summary = {**summary, 'headline': lines[0], 'tracking': tracking_json, 'plots': plots}
    path = out / 'summary.json'
    write_atomic(path, json.dumps(summary, indent=2, allow_nan=False, default=jsonable).encode())
    return [*files, report_txt, path]
