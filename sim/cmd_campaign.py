"""``python -m sim campaign CAMPAIGN.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--resume] [--json]``

Scenarios × plant variants × seeds (sim.campaign) on Dask distributed: a local cluster of N single-threaded
processes by default, or an existing cluster (``dask scheduler`` on one machine, ``dask worker ADDRESS`` on each
of the others; ``--scheduler tcp://HOST:8786``). DIR receives:
  plan.json      the campaign and its plan's digest (--resume refuses a different plan)
  results.csv    one row per finished run, written as runs finish: scenario, variant, parameters, seed, status,
                 error, metrics, and the ``python -m sim run ... --set KEY=VALUE`` command that reruns it alone
  runs/<id>/     metrics.json and log.npz of each run (error.txt when it raised), figures of the worst runs
  summary.json   p50 / p95 / max per scenario, the acceptance items, failed and worst runs
  report.html    one self-contained page (images embedded, opens offline)
--resume skips the runs already in results.csv (runs lost by the cluster run again). Exit 0 when every run
finished (acceptance or not; --check: exit 1 when an item fails), 2 on a bad campaign, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from bag_tools.batch import add_engine_arguments
from proc_control.cli_support import CommandError, print_json

if TYPE_CHECKING:
    from sim.campaign import Campaign


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_engine_arguments(parser)
    parser.add_argument('campaign', help='campaign YAML (e.g. sim/campaigns/robustness.yaml)')
    parser.add_argument('--out', required=True, type=Path, help='campaign folder (created if missing)')
    parser.add_argument('--check', action='store_true', help='exit 1 when an acceptance item fails')
    parser.add_argument('--no-report', action='store_true', help='skip report.html (summary.json is still written)')


def run(args: argparse.Namespace) -> int:
    from bag_tools.batch import BatchError, run_batch
    from sim.campaign import METRIC_COLUMNS, TIMING_COLUMNS, CampaignError, execute_run, load_campaign, plan

    try:
        campaign = load_campaign(args.campaign)
    except CampaignError as exc:
        raise CommandError(str(exc)) from None
    out: Path = args.out
    if out.exists() and not out.is_dir():
        raise CommandError(f'--out {out}: exists and is not a folder')
    jobs = plan(campaign, out)
    meta = campaign_meta(campaign)
    try:
        result = run_batch(
            jobs,
            execute_run,
            out,
            (*METRIC_COLUMNS, *TIMING_COLUMNS),
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=not args.json,
            desc=campaign.name,
            meta=meta,
        )
    except BatchError as exc:
        raise CommandError(str(exc)) from None
    if result.interrupted:
        print(f'sim campaign: interrupted; {result.ran} runs recorded in {result.results}; --resume continues',
              file=sys.stderr)  # fmt: skip
        return 130
    return finish(args, out, campaign.name)


def finish(args: argparse.Namespace, out: Path, name: str) -> int:
    from sim.campaign_summary import summarise

    summary = summarise(out)
    if not args.no_report:
        from sim.campaign_report import write_report

        summary['report'] = str(write_report(out))
    from bag_tools.batch import write_atomic

    write_atomic(out / 'summary.json', (json.dumps(summary, indent=2, allow_nan=False) + '\n').encode('utf-8'))
    if args.json:
        print_json(summary)
    else:
        print_summary(summary)
    if args.check and not summary['accepted']:
        return 1
    return 0


def campaign_meta(campaign: Campaign) -> dict[str, object]:
    from sim.campaign import scenario_label

    return {
        'kind': 'campaign',
        'name': campaign.name,
        'description': campaign.description,
        'source': campaign.source,
        'vehicle': campaign.vehicle,
        'profile': campaign.profile,
        'scenarios': [scenario_label(s) for s in campaign.scenarios],
        'seeds': list(campaign.seeds),
        'seeds_per_variant': campaign.seeds_per_variant,
        'variant_kind': campaign.variant_kind,
        'variants': [v.name for v in campaign.variants],
        'parameters': list(campaign.parameters),
        'common': dict(campaign.common),
        'acceptance': {k: dict(v) for k, v in campaign.acceptance.items()},
        'worst': {'by': campaign.worst_by, 'count': campaign.worst_count},
        'stats_metrics': list(campaign.stats_metrics),
    }


def print_summary(s: dict) -> None:
    w = sys.stdout.write
    w(f'{s["campaign"]}: {s["finished"]}/{s["runs"]} runs, {s["ok"]} ok, {s["failed"]} failed\n')
    for scenario, metrics in s['stats'].items():
        w(f'  {scenario}\n')
        for m, v in metrics.items():
            w(f'    {m:26s} p50 {_g(v["p50"])}  p95 {_g(v["p95"])}  max {_g(v["max"])}  ({v["runs"]} runs)\n')
        for name, item in s['acceptance'][scenario].items():
            verdict = 'pass' if item['passed'] else 'FAIL'
            w(f'    [{verdict}] {name} = {_g(item["value"])} (limit {item["threshold"]})\n')
    for r in s['failed_runs'][:10]:
        w(f'  {r["status"]} {r["run_id"]}: {r["error"]}\n')
    if 'report' in s:
        w(f'  report: {s["report"]}\n')
    w(f'  accepted: {s["accepted"]}\n')


def _g(v: object) -> str:
    return 'n/a' if v is None else f'{v:.4g}' if isinstance(v, float) else str(v)
