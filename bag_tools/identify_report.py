"""``bag_tools identify --report DIR``: summary.json and the held-out velocity plots (written atomically)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.identify import DOF
from bag_tools.identify_data import Segment
from proc_control.output import jsonable, write_atomic

UNITS = ('m/s', 'm/s', 'm/s', 'rad/s', 'rad/s', 'rad/s')


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=80)
    return write_atomic(path, buf.getvalue())


def write_identify_report(
    directory: Path,
    summary: dict[str, Any],
    held: list[Segment],
    before: dict[str, Any] | None,
    after: dict[str, Any] | None,
) -> list[Path]:
    """DIR/summary.json, DIR/open_loop.png (held-out velocity: recording, vehicle file, identified per DOF) and
    DIR/estimates.png (identified against the vehicle file, with ±3 standard errors); returns the plots."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    plots: list[Path] = []
    if held and before is not None and after is not None:
        fig, axes = plt.subplots(6, 1, figsize=(11, 13), sharex=True)
        for i, ax in enumerate(axes):
            for k, seg in enumerate(held):
                t = seg.t - held[0].t[0]
                ax.plot(t, seg.nu[:, i], color='0.3', lw=0.8, label='recording' if k == 0 else None)
                ax.plot(t, before['open_loop'][k][:, i], color='tab:red', lw=1.0,
                        label='vehicle file' if k == 0 else None)  # fmt: skip
                ax.plot(t, after['open_loop'][k][:, i], color='tab:blue', lw=1.0,
                        label='identified' if k == 0 else None)  # fmt: skip
            b = summary['fit_quality']['vehicle_file']['open_loop_nrmse'][DOF[i]]
            a = summary['fit_quality']['identified']['open_loop_nrmse'][DOF[i]]
            ax.set_ylabel(f'{DOF[i]} ({UNITS[i]})')
            ax.set_title(f'NRMSE vehicle file {_n(b)}, identified {_n(a)}', fontsize=9, loc='right')
        axes[0].legend(loc='upper left', fontsize=8)
        axes[-1].set_xlabel('held-out time (s)')
        fig.suptitle('open-loop velocity prediction on held-out data')
        fig.tight_layout()
        plots.append(_save(fig, directory / 'open_loop.png'))
        plt.close(fig)
    est = [e for e in summary['estimates'] if e['identified'] and e['prior']]
    if est:
        fig, ax = plt.subplots(figsize=(11, 5))
        x = np.arange(len(est))
        ratio = np.array([e['value'] / e['prior'] for e in est])
        err = np.array([3 * e['se'] / abs(e['prior']) for e in est])
        ax.errorbar(x, ratio, yerr=err, fmt='o', capsize=3, label='identified / vehicle file (±3 SE)')
        ax.axhline(1.0, color='0.5', lw=0.8)
        ax.set_xticks(x, [e['name'] for e in est], rotation=60, ha='right', fontsize=8)
        ax.legend(fontsize=8)
        fig.tight_layout()
        plots.append(_save(fig, directory / 'estimates.png'))
        plt.close(fig)
    write_atomic(
        directory / 'summary.json',
        json.dumps({**summary, 'plots': [p.name for p in plots]}, indent=2, allow_nan=False, default=jsonable),
    )
    return plots


def _n(x: float | None) -> str:
    return '-' if x is None else f'{x:.3f}'
