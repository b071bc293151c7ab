"""The replay report: DIR/summary.json and PNG plots (matplotlib, Agg backend; nothing opens a window)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.replay import Decimated
from proc_control.model.quaternion import euler_from_quat_batch
from proc_control.model.state import QUATERNION


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.part')
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _save(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=80)
    _write_atomic(path, buf.getvalue())


def write_report(directory: str | Path, summary: dict[str, Any], series: dict[str, Decimated]) -> list[Path]:
    """Write summary.json and the plots into ``directory`` (created); returns the files written."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use('Agg')
    from matplotlib import pyplot as plt

    files: list[Path] = []
    names = summary.get('thrusters') or []
    new, rec = series.get('new_pwm'), series.get('recorded_pwm')
    if new is not None and new.t:
        fig, axes = plt.subplots(4, 2, figsize=(12, 10), sharex=True)
        tn, vn = np.array(new.t), np.array(new.v, dtype=float)
        has_rec = rec is not None and bool(rec.t)
        tr, vr = (np.array(rec.t), np.array(rec.v, dtype=float)) if has_rec else (None, None)
        cmp = summary.get('comparison', {}).get('thruster_pwm', {})
        for i, ax in enumerate(axes.flat[: vn.shape[1]]):
            if has_rec:
                ax.plot(tr - tn[0], vr[:, i], color='0.6', lw=1.5, label='recorded')
            ax.plot(tn - tn[0], vn[:, i], color='C0', lw=0.8, label='replay')
            title = names[i] if i < len(names) else f'T{i + 1}'
            if cmp.get('rms'):
                title += f'  rms {cmp["rms"][i]:.2f} µs, max {cmp["max"][i]:.0f} µs'
            ax.set_title(title, fontsize=9)
            ax.set_ylabel('PWM (µs)')
            ax.grid(alpha=0.3)
        axes.flat[0].legend(fontsize=8)
        for ax in axes[-1]:
            ax.set_xlabel('time from start (s)')
        fig.suptitle('thruster PWM: recorded vs replayed' if has_rec else 'thruster PWM (replay)')
        fig.tight_layout()
        path = out / 'thruster_pwm.png'
        _save(fig, path)
        plt.close(fig)
        files.append(path)
    state = series.get('state')
    if state is not None and state.t:
        t, v = np.array(state.t), np.array(state.v, dtype=float)
        fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        for i, label in enumerate(('x (m)', 'y (m)', 'z (m)')):
            axes[0].plot(t - t[0], v[:, i], label=label)
        axes[0].legend(fontsize=8)
        axes[0].set_title('estimated position (/proc_nav/auv_states)')
        roll, pitch, yaw = np.degrees(euler_from_quat_batch(v[:, QUATERNION])).T
        for series_deg, label in ((roll, 'roll'), (pitch, 'pitch'), (yaw, 'yaw')):
            axes[1].plot(t - t[0], series_deg, label=label)
        axes[1].set_ylabel('deg')
        axes[1].set_xlabel('time from start (s)')
        axes[1].legend(fontsize=8)
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        path = out / 'state.png'
        _save(fig, path)
        plt.close(fig)
        files.append(path)
    summary = {**summary, 'plots': [p.name for p in files]}
    path = out / 'summary.json'
    _write_atomic(path, json.dumps(summary, indent=2, allow_nan=False, default=_jsonable).encode())
    files.append(path)
    return files


def _jsonable(obj: Any) -> Any:
    tolist = getattr(obj, 'tolist', None)
    if tolist is not None:
        return tolist()
    raise TypeError(f'not JSON serialisable: {type(obj).__name__}')
