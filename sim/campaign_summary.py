"""What a campaign's results say: p50 / p95 / max of each metric per scenario (and per variant), the acceptance
items, the failed runs and the worst ones. Works from the campaign folder alone (plan.json + results.csv), so a
finished, a killed or a resumed campaign is summarised the same way.

Statistics are over the runs whose status is ``ok`` (numpy's linear-interpolation percentiles). An acceptance item
``METRIC: {STAT: threshold}`` passes for a scenario when STAT of METRIC over its runs is <= threshold; no run with a
value fails it. ``failed_runs`` counts runs that raised, were lost by the cluster or produced a non-finite metric:
it must be 0.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bag_tools.batch import OK, PLAN, RESULTS, BatchError, read_results

FAILED_RUNS = 'failed_runs'


def load_campaign_dir(folder: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(plan.json's campaign description, the typed rows of results.csv) of a campaign folder."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / PLAN).read_text(encoding='utf-8'))
    except FileNotFoundError:
        raise BatchError(f'{folder}: not a campaign folder (no {PLAN})') from None
    except ValueError as exc:
        raise BatchError(f'{folder / PLAN}: not valid JSON ({exc})') from None
    return meta, read_results(folder / RESULTS)


def stat(values: Sequence[object], name: str) -> float | None:
    v = np.asarray([x for x in values if isinstance(x, (int, float)) and not isinstance(x, bool)], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    if name == 'max':
        return float(v.max())
    if name == 'mean':
        return float(v.mean())
    return float(np.percentile(v, float(name[1:])))


def failed(row: Mapping[str, Any]) -> bool:
    return row.get('status') != OK or bool(row.get('non_finite'))


def metric_stats(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> dict[str, dict[str, Any]]:
    ok = [r for r in rows if not failed(r)]
    return {
        m: {'p50': stat([r.get(m) for r in ok], 'p50'), 'p95': stat([r.get(m) for r in ok], 'p95'),
            'max': stat([r.get(m) for r in ok], 'max'), 'runs': sum(r.get(m) is not None for r in ok)}
        for m in metrics
    }  # fmt: skip


def group(rows: Sequence[Mapping[str, Any]], key: str) -> dict[str, list[Mapping[str, Any]]]:
    out: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        out.setdefault(str(r.get(key)), []).append(r)
    return out


def acceptance(meta: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Scenario -> item -> {metric, stat, threshold, value, passed}; the item ``failed_runs`` is always there."""
    out: dict[str, dict[str, Any]] = {}
    by_scenario = group(rows, 'scenario')
    for scenario in meta['scenarios']:
        srows = by_scenario.get(scenario, [])
        ok = [r for r in srows if not failed(r)]
        items: dict[str, Any] = {}
        for metric, spec in meta.get('acceptance', {}).items():
            for name, threshold in spec.items():
                value = stat([r.get(metric) for r in ok], name)
                items[f'{name} {metric}'] = {
                    'metric': metric, 'stat': name, 'threshold': threshold, 'value': value,
                    'passed': value is not None and value <= threshold,
                }  # fmt: skip
        n_failed = sum(failed(r) for r in srows)
        items[FAILED_RUNS] = {'metric': FAILED_RUNS, 'stat': 'count', 'threshold': 0, 'value': n_failed,
                              'passed': n_failed == 0}  # fmt: skip
        out[scenario] = items
    return out


def worst_runs(meta: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    by = meta['worst']['by']
    ok = [r for r in rows if not failed(r) and isinstance(r.get(by), (int, float))]
    ok.sort(key=lambda r: (-float(r[by]), str(r['run_id'])))
    return ok[: int(meta['worst']['count'])]


def summarise(folder: Path) -> dict[str, Any]:
    """The campaign's summary (JSON-ready): counts, per-scenario statistics, acceptance, failed and worst runs."""
    meta, rows = load_campaign_dir(folder)
    metrics = meta['stats_metrics']
    by_scenario = group(rows, 'scenario')
    checks = acceptance(meta, rows)
    by = meta['worst']['by']
    total = int(meta['runs'])
    summary = {
        'campaign': meta['name'],
        'out': str(folder),
        'runs': total,
        'finished': len(rows),
        'missing': total - len(rows),
        'ok': sum(not failed(r) for r in rows),
        'failed': sum(failed(r) for r in rows),
        'stats': {s: metric_stats(by_scenario.get(s, []), metrics) for s in meta['scenarios']},
        'acceptance': checks,
        'accepted': len(rows) == total and all(i['passed'] for items in checks.values() for i in items.values()),
        'failed_runs': [
            {'run_id': r['run_id'], 'status': r['status'], 'error': r.get('error'), 'command': r.get('command')}
            for r in rows
            if failed(r)
        ],
        'worst_runs': [{'run_id': r['run_id'], by: r[by], 'command': r['command']} for r in worst_runs(meta, rows)],
    }
    return _clean(summary)


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return None if not math.isfinite(obj) else round(obj, 6)
    if isinstance(obj, Mapping):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj
