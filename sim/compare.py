"""Two runs or two campaigns side by side (``python -m sim compare DIR_A DIR_B``).

- A run folder is what ``sim run`` writes (``metrics.json`` and ``<scenario>.bag``) or a campaign's
  ``runs/<id>/`` (``metrics.json`` and ``log.npz``). Compared: every scalar metric (A, B, B − A) and, overlaid,
  the tracking errors over time and x, y, z against time.
- A campaign folder holds ``plan.json`` and ``results.csv``. Compared: p50 / p95 / max of each metric per scenario
  both have, the acceptance of each, and overlaid distributions (box plots of A and B side by side per scenario).
``--out DIR`` writes ``compare.html`` (self-contained, like the campaign report) with those figures.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np
from matplotlib.figure import Figure

from bag_tools.batch import PLAN, RESULTS, write_atomic
from sim.campaign_report import CSS, _fmt, _table, _verdict, png_uri
from sim.campaign_summary import failed, group, load_campaign_dir, summarise
from sim.metrics import RunLog, series_from_messages, tracking_errors

COLORS = ('tab:blue', 'tab:orange')


class CompareError(ValueError):
    """A folder is neither a run nor a campaign, or the two are not of the same kind."""


def kind_of(folder: Path) -> str:
    if (folder / PLAN).exists() and (folder / RESULTS).exists():
        return 'campaign'
    if (folder / 'metrics.json').exists():
        return 'run'
    raise CompareError(f'{folder}: neither a run (metrics.json) nor a campaign folder (plan.json, results.csv)')


def _scalar(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# -- runs ---------------------------------------------------------------------------------------------------
def load_run(folder: Path) -> tuple[dict[str, Any], RunLog | None]:
    """A run folder's metrics and its time series (from log.npz, else from its bag; None when neither is there)."""
    try:
        metrics = json.loads((folder / 'metrics.json').read_text(encoding='utf-8'))
    except ValueError as exc:
        raise CompareError(f'{folder / "metrics.json"}: not valid JSON ({exc})') from None
    if (folder / 'log.npz').exists():
        from sim.campaign import load_log

        return metrics, load_log(folder / 'log.npz')
    bags = sorted(folder.glob('*.bag'))
    if not bags:
        return metrics, None
    from bag_tools.reader import open_reader
    from proc_control.messages import default_types

    types = default_types()
    with open_reader(bags[0]) as reader:
        conns = reader.connections
        messages = [
            (conns[cid].topic, types.deserialize(data, conns[cid].typename), t_ns * 1e-9)
            for t_ns, cid, data in reader.messages()
        ]
    return metrics, series_from_messages(messages)


def compare_runs(a: Path, b: Path) -> dict[str, Any]:
    ma, _ = load_run(a)
    mb, _ = load_run(b)
    keys = [k for k in ma if _scalar(ma[k]) or isinstance(ma[k], bool)]
    keys += [k for k in mb if k not in keys and (_scalar(mb[k]) or isinstance(mb[k], bool))]
    rows = {}
    for k in keys:
        va, vb = ma.get(k), mb.get(k)
        diff = vb - va if _scalar(va) and _scalar(vb) else None
        rows[k] = {'a': va, 'b': vb, 'b_minus_a': None if diff is None else round(float(diff), 6)}
    return {'kind': 'run', 'a': str(a), 'b': str(b), 'scenario': [ma.get('scenario'), mb.get('scenario')],
            'metrics': rows}  # fmt: skip


def run_figures(a: Path, b: Path, lead: float) -> list[Figure]:
    log_a, log_b = load_run(a)[1], load_run(b)[1]
    names = [a.name, b.name] if a.name != b.name else [str(a), str(b)]
    if log_a is None or log_b is None:
        return []
    logs = [log_a, log_b]
    fig = Figure(figsize=(10, 6), layout='constrained')
    e1, e2 = fig.subplots(2, 1, sharex=True)
    for log, name, color in zip(logs, names, COLORS, strict=True):
        t, e_pos, e_att = tracking_errors(log, lead)
        e1.plot(t, 100 * e_pos, color=color, lw=1.2, label=name)
        e2.plot(t, e_att, color=color, lw=1.2, label=name)
    e1.set_ylabel('position error [cm]')
    e2.set_ylabel('attitude error [deg]')
    e2.set_xlabel('time [s]')
    for ax in (e1, e2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle('tracking errors (true state against the reference), A and B overlaid')
    pos = Figure(figsize=(10, 7.5), layout='constrained')
    axes = pos.subplots(3, 1, sharex=True)
    for i, (ax, label) in enumerate(zip(axes, ('x (north)', 'y (east)', 'z (depth)'), strict=True)):
        for log, name, color in zip(logs, names, COLORS, strict=True):
            ax.plot(log.t_truth, log.x_truth[:, i], color=color, lw=1.4, label=f'{name} true')
            ax.plot(log.t_ref + lead, log.x_ref[:, i], color=color, lw=1.0, ls='--', label=f'{name} reference')
        ax.set_ylabel(f'{label} [m]')
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    axes[-1].set_xlabel('time [s]')
    pos.suptitle('position against time, A and B overlaid')
    return [fig, pos]


# -- campaigns ----------------------------------------------------------------------------------------------
def compare_campaigns(a: Path, b: Path) -> dict[str, Any]:
    sa, sb = summarise(a), summarise(b)
    scenarios = [s for s in sa['stats'] if s in sb['stats']]
    stats: dict[str, Any] = {}
    for s in scenarios:
        stats[s] = {}
        for m in sa['stats'][s]:
            if m in sb['stats'][s]:
                stats[s][m] = {'a': sa['stats'][s][m], 'b': sb['stats'][s][m]}
    return {
        'kind': 'campaign', 'a': str(a), 'b': str(b), 'campaigns': [sa['campaign'], sb['campaign']],
        'runs': [sa['finished'], sb['finished']], 'failed': [sa['failed'], sb['failed']],
        'accepted': [sa['accepted'], sb['accepted']], 'stats': stats,
        'acceptance': {s: {'a': sa['acceptance'][s], 'b': sb['acceptance'][s]} for s in scenarios},
    }  # fmt: skip


def campaign_figures(a: Path, b: Path, metrics: list[str]) -> list[Figure]:
    (ma, ra), (_, rb) = load_campaign_dir(a), load_campaign_dir(b)
    ga, gb = group([r for r in ra if not failed(r)], 'scenario'), group([r for r in rb if not failed(r)], 'scenario')
    scenarios = [s for s in ma['scenarios'] if s in gb]
    figs = []
    for metric in metrics:
        fig = Figure(figsize=(max(6.0, 2.4 * len(scenarios)), 4.0), layout='constrained')
        ax = fig.subplots()
        for k, (groups, color, name) in enumerate(((ga, COLORS[0], a.name), (gb, COLORS[1], b.name))):
            data = [[float(r[metric]) for r in groups.get(s, []) if _scalar(r.get(metric))] for s in scenarios]
            pos = np.arange(len(scenarios)) * 3.0 + k
            keep = [i for i, d in enumerate(data) if d]
            if keep:
                parts = ax.boxplot([data[i] for i in keep], positions=pos[keep], widths=0.8, showfliers=False,
                                   patch_artist=True)  # fmt: skip
                for box in parts['boxes']:
                    box.set(facecolor=color, alpha=0.4)
            ax.plot([], [], 's', color=color, alpha=0.6, label=name)
        ax.set_xticks(np.arange(len(scenarios)) * 3.0 + 0.5, scenarios)
        ax.set_ylabel(metric)
        ax.grid(True, axis='y', alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f'{metric}: A and B per scenario')
        figs.append(fig)
    return figs


# -- entry points -------------------------------------------------------------------------------------------
def compare(a: Path, b: Path) -> dict[str, Any]:
    ka, kb = kind_of(a), kind_of(b)
    if ka != kb:
        raise CompareError(f'{a} is a {ka} and {b} a {kb}: compare two runs or two campaigns')
    return compare_runs(a, b) if ka == 'run' else compare_campaigns(a, b)


def render(result: Mapping[str, Any], figures: list[Figure]) -> str:
    a, b = html.escape(result['a']), html.escape(result['b'])
    parts = [
        '<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
        f'<title>compare {html.escape(Path(result["a"]).name)} and {html.escape(Path(result["b"]).name)}</title>',
        f'<style>{CSS}</style></head><body><h1>Comparison</h1><p>A: <code>{a}</code><br>B: <code>{b}</code></p>',
    ]
    if result['kind'] == 'run':
        rows = [
            [html.escape(k), _fmt(v['a']), _fmt(v['b']), _fmt(v['b_minus_a'])] for k, v in result['metrics'].items()
        ]
        parts.append(_table(['metric', 'A', 'B', 'B − A'], rows))
    else:
        parts.append(f'<p>runs {result["runs"][0]} / {result["runs"][1]}, failed {result["failed"][0]} /'
                     f' {result["failed"][1]}, accepted {_verdict(result["accepted"][0])} /'
                     f' {_verdict(result["accepted"][1])}</p>')  # fmt: skip
        rows = []
        for s, metrics in result['stats'].items():
            for m, v in metrics.items():
                rows.append([html.escape(s), html.escape(m), *(_fmt(v[x][st]) for st in ('p50', 'p95', 'max')
                             for x in ('a', 'b'))])  # fmt: skip
        parts.append(_table(['scenario', 'metric', 'p50 A', 'p50 B', 'p95 A', 'p95 B', 'max A', 'max B'], rows, 2))
        acc = []
        for s, both in result['acceptance'].items():
            for item in both['a']:
                if item in both['b']:
                    ia, ib = both['a'][item], both['b'][item]
                    acc.append([html.escape(s), html.escape(item), _fmt(ia['value']), _verdict(ia['passed']),
                                _fmt(ib['value']), _verdict(ib['passed'])])  # fmt: skip
        parts.append(_table(['scenario', 'item', 'A', '', 'B', ''], acc, 2))
    for fig in figures:
        parts.append(f'<p><img alt="comparison figure" src="{png_uri(fig)}"></p>')
    parts.append('</body></html>\n')
    return '\n'.join(parts)


def write_compare(a: Path, b: Path, out: Path, lead: float) -> tuple[dict[str, Any], Path]:
    result = compare(a, b)
    if result['kind'] == 'run':
        figures = run_figures(a, b, lead)
    else:
        metrics = list(next(iter(result['stats'].values()), {}))
        figures = campaign_figures(a, b, metrics)
    out.mkdir(parents=True, exist_ok=True)
    path = out / 'compare.html'
    write_atomic(path, render(result, figures).encode('utf-8'))
    return result, path
