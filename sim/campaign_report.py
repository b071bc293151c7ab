"""One self-contained HTML page per campaign: ``DIR/report.html``.

Everything is inside the page (PNG figures as ``data:`` URIs, inline CSS, no script, no link to anything outside),
so it opens offline and can be mailed. It shows: the counts, the acceptance of each item per scenario, p50 / p95 /
max of each metric per scenario, the distribution of each metric per variant (box plots with every run as a dot,
the acceptance threshold as a dashed line), for random plants each metric against each drawn parameter, the
failed runs with their errors, and the worst runs with their figures (sim.report, from runs/<id>/log.npz) and the
command that reruns each alone.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from bag_tools.batch import RUNS, write_atomic
from sim.campaign_summary import failed, group, load_campaign_dir, summarise, worst_runs

MAX_BOXES = 40  # more (scenario, variant) groups than this: one box per scenario (random plants)
CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1200px;color:#222}
h1{margin-bottom:.2em} h2{border-bottom:2px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}
td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f2f2f2} td.l,th.l{text-align:left}
.pass{color:#0a7a0a;font-weight:bold} .fail{color:#c00;font-weight:bold}
code{background:#f5f5f5;padding:.15em .3em;font-size:.85em;word-break:break-all}
img{max-width:100%;border:1px solid #ddd} .small{color:#666;font-size:.9em}
"""


def png_uri(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=90)
    return 'data:image/png;base64,' + base64.b64encode(buf.getvalue()).decode('ascii')


def file_uri(path: Path) -> str:
    return 'data:image/png;base64,' + base64.b64encode(path.read_bytes()).decode('ascii')


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)


def _fmt(v: Any) -> str:
    if v is None:
        return 'n/a'
    if isinstance(v, float):
        return f'{v:.4g}'
    return html.escape(str(v))


def distribution_figure(
    metric: str, rows: Sequence[Mapping[str, Any]], scenarios: Sequence[str], variants: Sequence[str],
    thresholds: Mapping[str, float],
) -> Figure:  # fmt: skip
    """Box plot of ``metric`` per (scenario, variant) — or per scenario when there are too many variants."""
    per_variant = len(scenarios) * len(variants) <= MAX_BOXES and len(variants) > 1
    labels, data = [], []
    by_s = group([r for r in rows if not failed(r)], 'scenario')
    for s in scenarios:
        srows = by_s.get(s, [])
        if per_variant:
            by_v = group(srows, 'variant')
            for v in variants:
                labels.append(f'{s}\n{v}')
                data.append([float(r[metric]) for r in by_v.get(v, []) if _num(r.get(metric))])
        else:
            labels.append(s)
            data.append([float(r[metric]) for r in srows if _num(r.get(metric))])
    width = max(6.0, min(18.0, 1.0 + 0.9 * len(labels)))
    fig = Figure(figsize=(width, 4.2), layout='constrained')
    ax = fig.subplots()
    positions = np.arange(1, len(labels) + 1)
    filled = [i for i, d in enumerate(data) if d]
    if filled:
        ax.boxplot([data[i] for i in filled], positions=positions[filled], widths=0.6, showfliers=False)
    rng = np.random.default_rng(0)  # jitter only
    for i, d in enumerate(data):
        if d:
            ax.plot(positions[i] + rng.uniform(-0.18, 0.18, len(d)), d, '.', color='tab:blue', alpha=0.5, ms=4)
    for name, threshold in thresholds.items():
        ax.axhline(threshold, color='tab:red', ls='--', lw=1, label=f'{name} limit {threshold:g}')
    if thresholds:
        ax.legend(loc='upper right', fontsize=8)
    ax.set_xticks(positions, labels, fontsize=8, rotation=0 if len(labels) <= 8 else 60)
    ax.set_xlim(0.4, len(labels) + 0.6)
    ax.set_ylabel(metric)
    ax.grid(True, axis='y', alpha=0.3)
    ax.set_title(f'{metric}: distribution over the runs' + (' per variant' if per_variant else ' per scenario'))
    return fig


def sensitivity_figure(metric: str, rows: Sequence[Mapping[str, Any]], parameters: Sequence[str]) -> Figure | None:
    """``metric`` against each scalar drawn parameter, one colour per scenario."""
    ok = [r for r in rows if not failed(r) and _num(r.get(metric))]
    params = [p for p in parameters if any(_num(r.get(f'param:{p}')) for r in ok)]
    if not params:
        return None
    cols = min(3, len(params))
    nrows = -(-len(params) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.1 * nrows), layout='constrained')
    axes = np.atleast_1d(fig.subplots(nrows, cols, squeeze=False)).ravel()
    by_s = group(ok, 'scenario')
    for ax, p in zip(axes, params, strict=False):
        for s, srows in by_s.items():
            pts = [(float(r[f'param:{p}']), float(r[metric])) for r in srows if _num(r.get(f'param:{p}'))]
            if pts:
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, '.', ms=5, alpha=0.7, label=s)
        ax.set_xlabel(p, fontsize=8)
        ax.set_ylabel(metric, fontsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[len(params) :]:
        ax.set_visible(False)
    axes[0].legend(fontsize=7)
    fig.suptitle(f'{metric} against the drawn plant parameters')
    return fig


def _run_figures(folder: Path, row: Mapping[str, Any], meta: Mapping[str, Any]) -> list[str]:
    """The worst run's error and position figures (sim.report), from its log.npz; written next to it."""
    from proc_control.config import load_vehicle
    from sim.campaign import load_log
    from sim.metrics import Limits
    from sim.report import plot_axes, plot_errors, plot_thrust

    run_dir = folder / RUNS / str(row['run_id'])
    log_path = run_dir / 'log.npz'
    if not log_path.exists():
        return []
    log = load_log(log_path)
    cfg = load_vehicle(meta['vehicle'], profile=meta.get('profile'))
    lead = cfg.mpc.ts
    name = str(row['run_id'])
    paths = [
        plot_errors(log, run_dir, name, lead, dict(row)),
        plot_axes(log, run_dir, name, lead),
        plot_thrust(log, run_dir, name, Limits.from_mpc(cfg.mpc)),
    ]
    return [file_uri(p) for p in paths]


def _verdict(passed: bool) -> str:
    return '<span class="pass">pass</span>' if passed else '<span class="fail">FAIL</span>'


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1) -> str:
    th = ''.join(f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header))
    body = ''.join(
        '<tr>' + ''.join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r)) + '</tr>'
        for r in rows
    )
    return f'<table><tr>{th}</tr>{body}</table>'


def render(folder: Path) -> str:
    meta, rows = load_campaign_dir(folder)
    summary = summarise(folder)
    scenarios, variants = meta['scenarios'], meta['variants']
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f'<title>campaign {html.escape(meta["name"])}</title><style>{CSS}</style></head><body>',
        f'<h1>Campaign {html.escape(meta["name"])}</h1>',
        f'<p>{html.escape(meta.get("description") or "")}</p>',
        f'<p class="small">{html.escape(str(meta["source"]))} — vehicle {html.escape(str(meta["vehicle"]))}'
        f'{" + " + html.escape(str(meta["profile"])) if meta.get("profile") else ""} — {len(scenarios)} scenarios ×'
        f' {len(variants)} variants ({html.escape(meta["variant_kind"])}) × {len(meta["seeds"])} seeds ='
        f' {summary["runs"]} runs; finished {summary["finished"]}, ok {summary["ok"]}, failed {summary["failed"]}</p>',
        '<h2>Acceptance</h2>',
        f'<p>Campaign accepted: <span class="{"pass" if summary["accepted"] else "fail"}">'
        f'{"yes" if summary["accepted"] else "no"}</span>'
        + ('' if summary['missing'] == 0 else f' ({summary["missing"]} runs not finished)')
        + '</p>',
    ]
    acc_rows = []
    for s, items in summary['acceptance'].items():
        for name, item in items.items():
            verdict = _verdict(item['passed'])
            acc_rows.append([html.escape(s), html.escape(name), _fmt(item['value']), _fmt(item['threshold']), verdict])
    parts.append(_table(['scenario', 'item', 'value', 'limit', ''], acc_rows, left=2))

    parts.append('<h2>Statistics per scenario</h2>')
    stat_rows = []
    for s, metrics in summary['stats'].items():
        for m, v in metrics.items():
            stat_rows.append([html.escape(s), html.escape(m), _fmt(v['p50']), _fmt(v['p95']), _fmt(v['max']),
                              str(v['runs'])])  # fmt: skip
    parts.append(_table(['scenario', 'metric', 'p50', 'p95', 'max', 'runs'], stat_rows, left=2))

    parts.append('<h2>Distributions</h2>')
    for metric in meta['stats_metrics']:
        thresholds = {k: v for k, v in meta.get('acceptance', {}).get(metric, {}).items()}
        fig = distribution_figure(metric, rows, scenarios, variants, thresholds)
        parts.append(f'<p><img alt="distribution of {html.escape(metric)}" src="{png_uri(fig)}"></p>')
    if meta['variant_kind'] == 'random' and meta['parameters']:
        parts.append('<h2>Sensitivity to the plant parameters</h2>')
        for metric in (meta['worst']['by'], 'rms_position_error_m'):
            sens = sensitivity_figure(metric, rows, meta['parameters'])
            if sens is not None:
                parts.append(f'<p><img alt="{html.escape(metric)} against the parameters" src="{png_uri(sens)}"></p>')
            if metric == 'rms_position_error_m':
                break

    failed_rows: list[Mapping[str, Any]] = [r for r in rows if failed(r)]
    parts.append(f'<h2>Failed runs ({len(failed_rows)})</h2>')
    if failed_rows:
        table = []
        for r in failed_rows:
            error = r.get('error') or ('non-finite metric' if r.get('non_finite') else '')
            table.append([html.escape(str(r['run_id'])), html.escape(str(r['status'])), html.escape(str(error)),
                          f'<code>{html.escape(str(r.get("command")))}</code>'])  # fmt: skip
        parts.append(_table(['run', 'status', 'error', 'rerun'], table, left=4))
    else:
        parts.append('<p>None.</p>')

    by = meta['worst']['by']
    worst = worst_runs(meta, rows)
    parts.append(f'<h2>Worst runs by {html.escape(by)} ({len(worst)})</h2>')
    for r in worst:
        params = ', '.join(f'{html.escape(k[6:])} = {_fmt(v)}' for k, v in r.items() if k.startswith('param:'))
        parts.append(
            f'<h3>{html.escape(str(r["run_id"]))}: {html.escape(by)} = {_fmt(r[by])}</h3>'
            f'<p class="small">scenario {html.escape(str(r["scenario"]))}, variant {html.escape(str(r["variant"]))},'
            f' seed {r["seed"]}{"; " + params if params else ""}</p>'
            f'<p>Rerun alone: <code>{html.escape(str(r["command"]))}</code></p>'
        )
        for uri in _run_figures(folder, r, meta):
            parts.append(f'<p><img alt="figure of {html.escape(str(r["run_id"]))}" src="{uri}"></p>')
    parts.append('</body></html>\n')
    return '\n'.join(parts)


def write_report(folder: Path) -> Path:
    """Write ``folder/report.html`` atomically; returns its path."""
    folder = Path(folder)
    path = folder / 'report.html'
    write_atomic(path, render(folder).encode('utf-8'))
    return path
