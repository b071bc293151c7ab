"""Many independent runs on Dask distributed, one CSV row per run as it finishes: ``sim campaign`` and
``bag_tools sweep`` both run on this.

- A job is a run id, the columns known before it runs (what it is, how to rerun it) and a payload handed to a
  module-level function on a worker. The function returns ``{'values': {column: value}, 'artifacts': {name:
  bytes}}``; artifacts are written by the client under ``DIR/runs/<run id>/`` (workers need no shared disk).
- Where: a local cluster of processes (``LocalCluster``, one thread each, loopback only) or an existing cluster
  given by address (``dask scheduler`` on one machine, ``dask worker ADDRESS`` on the others).
- ``DIR/results.csv``: the header is written atomically, then one line per finished run, flushed and fsynced, so
  a killed campaign loses only the runs in flight. ``--resume`` keeps the finished rows (a torn last line is cut
  off), refuses a different plan (``DIR/plan.json`` holds its digest) and runs only what is missing.
- Status: ``ok``; ``error`` when the run itself raised (the message is in the row, the traceback in
  ``runs/<id>/error.txt``; it is deterministic, so --resume keeps it); ``lost`` when the cluster lost it (a worker
  died): --resume runs it again. A failing run never stops the others.

Dask is imported here only when a batch runs (the control process never depends on it).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import hashlib
import io
import json
import logging
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from proc_control.output import write_atomic

RESULTS = 'results.csv'
PLAN = 'plan.json'
RUNS = 'runs'
BASE_COLUMNS = ('run_id', 'status', 'error')
OK, ERROR, LOST = 'ok', 'error', 'lost'
KEPT_ON_RESUME = (OK, ERROR)


class BatchError(Exception):
    """A batch cannot start or continue (folder, plan or cluster problem); the message says what to do."""


@dataclass(frozen=True)
class Job:
    """One run of a batch: its id, the columns known before it runs and the worker's argument."""

    run_id: str
    fields: Mapping[str, Any]  # columns known before the run (JSON-able)
    payload: Any  # picklable argument of the worker function


@dataclass(frozen=True)
class BatchSummary:
    """Outcome of a batch: runs done, skipped (resumed), failed or lost, wall time (s) and the results file."""

    total: int
    skipped: int  # already in results.csv (--resume)
    ok: int
    errors: int
    lost: int
    wall_s: float
    results: Path
    interrupted: bool = False

    @property
    def ran(self) -> int:
        return self.ok + self.errors + self.lost


# -- what runs on a worker ----------------------------------------------------------------------------------
def guarded(func: Callable[[Any], Mapping[str, Any]], payload: Any) -> dict[str, Any]:
    """Call ``func(payload)`` on the worker; an exception becomes an ``error`` outcome instead of a lost batch."""
    start = time.perf_counter()
    try:
        out = dict(func(payload))
        out['status'] = OK
    except Exception as exc:
        out = {
            'status': ERROR,
            'error': one_line(f'{type(exc).__name__}: {exc}'),
            'artifacts': {'error.txt': traceback.format_exc().encode('utf-8')},
        }
    out['run_wall_s'] = time.perf_counter() - start
    out['worker'] = _current_worker()
    return out


def _current_worker() -> str | None:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return None


def one_line(text: str, limit: int = 500) -> str:
    text = ' '.join(str(text).split())
    return text if len(text) <= limit else text[: limit - 1] + '…'


# -- the results table --------------------------------------------------------------------------------------
def format_cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, separators=(',', ':'))
    return str(value)


def parse_cell(text: str) -> Any:
    """The inverse of :func:`format_cell` for reading results back (numbers, booleans, JSON lists, text)."""
    if text == '':
        return None
    if text in ('true', 'false'):
        return text == 'true'
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        pass
    if text[:1] in '[{':
        with contextlib.suppress(ValueError):
            return json.loads(text)
    return text


def read_results(path: Path) -> list[dict[str, Any]]:
    """The rows of a results.csv, typed (complete lines only)."""
    text = _complete_text(Path(path))
    return [{k: parse_cell(v) for k, v in row.items()} for row in csv.DictReader(io.StringIO(text))]


def _complete_text(path: Path) -> str:
    try:
        text = path.read_text(encoding='utf-8')
    except FileNotFoundError:
        raise BatchError(f'{path}: no such file') from None
    if text and not text.endswith('\n'):
        text = text[: text.rfind('\n') + 1]  # a line torn by a kill is not a result
    return text


class ResultsTable:
    """results.csv: fixed columns, one flushed + fsynced line per finished run."""

    def __init__(self, path: Path, columns: Sequence[str], resume: bool) -> None:
        self.path = path
        self.columns = tuple(columns)
        self.rows: dict[str, dict[str, str]] = {}
        if path.exists():
            if not resume:
                raise BatchError(f'{path} exists: add --resume to continue that batch, or choose another --out')
            text = _complete_text(path)
            reader = csv.reader(io.StringIO(text))
            header = tuple(next(reader, ()))
            if header != self.columns:
                raise BatchError(f"{path}: its columns differ from this plan's; the plan changed, use another --out")
            for values in reader:
                if len(values) == len(self.columns):
                    row = dict(zip(self.columns, values, strict=True))
                    self.rows[row['run_id']] = row
            # Rewrite without the torn line or the lost runs (they run again), atomically.
            kept = [r for r in self.rows.values() if r['status'] in KEPT_ON_RESUME]
            self.rows = {r['run_id']: r for r in kept}
            write_atomic(path, self._lines([self.columns, *([r[c] for c in self.columns] for r in kept)]))
        else:
            write_atomic(path, self._lines([self.columns]))
        self._fh = open(path, 'a', encoding='utf-8', newline='')  # noqa: SIM115 (kept open until close())

    @staticmethod
    def _lines(rows: Sequence[Sequence[str]]) -> bytes:
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator='\n')
        writer.writerows(rows)
        return buf.getvalue().encode('utf-8')

    def done(self) -> set[str]:
        return set(self.rows)

    def append(self, row: Mapping[str, Any]) -> None:
        values = [format_cell(row.get(c)) for c in self.columns]
        # One write of one whole line: a kill leaves at worst a torn last line, cut off on --resume.
        self._fh.write(self._lines([values]).decode('utf-8'))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.rows[str(row['run_id'])] = dict(zip(self.columns, values, strict=True))

    def close(self) -> None:
        self._fh.close()


# -- the cluster --------------------------------------------------------------------------------------------
@contextlib.contextmanager
def dask_client(workers: int = 1, scheduler: str | None = None) -> Iterator[Any]:
    """A Dask client: on an existing scheduler (``tcp://host:port``) or on a local cluster of ``workers``
    single-threaded processes bound to 127.0.0.1 (HTTP on a free loopback port)."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise BatchError(
            "campaigns need Dask distributed: pip install 'sonia-control[campaign]' (dask, distributed)"
        ) from None
    if scheduler:
        try:
            client = Client(scheduler, timeout='20s')
        except (OSError, TimeoutError) as exc:
            raise BatchError(f'--scheduler {scheduler}: cannot connect ({exc})') from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise BatchError(f'--workers must be >= 1, got {workers}')
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host='127.0.0.1',
        # the scheduler's HTTP server always starts (default port 8787, shared by every user of the machine):
        # a free loopback port instead
        dashboard_address='127.0.0.1:0',
        silence_logs=logging.ERROR,
    )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


# -- the batch ----------------------------------------------------------------------------------------------
def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``sim campaign`` and ``bag_tools sweep``: where the runs go, --resume, --json."""
    parser.add_argument('--workers', type=int, default=2, help='local cluster: worker processes (default 2)')
    parser.add_argument(
        '--scheduler', metavar='ADDRESS', help='an existing Dask scheduler (tcp://HOST:PORT) instead of a local cluster'
    )
    parser.add_argument('--resume', action='store_true', help='continue the batch already in --out')
    parser.add_argument('--json', action='store_true', help='print the summary as one JSON object')


def plan_digest(jobs: Sequence[Job]) -> str:
    """What the jobs run (ids and payloads), not where the folder is: a moved campaign folder still resumes."""
    text = json.dumps([[j.run_id, j.payload] for j in jobs], sort_keys=True, default=str)
    return hashlib.sha256(text.encode('utf-8')).hexdigest()


def check_plan(out: Path, jobs: Sequence[Job], meta: Mapping[str, Any], resume: bool) -> None:
    """Write DIR/plan.json, or on --resume check that the plan is the one already there."""
    digest = plan_digest(jobs)
    path = out / PLAN
    if resume and path.exists():
        try:
            old = json.loads(path.read_text(encoding='utf-8'))
        except (OSError, ValueError) as exc:
            raise BatchError(f'{path}: unreadable ({exc})') from None
        if old.get('digest') != digest:
            raise BatchError(f'{out}: --resume of a different plan (the campaign changed); use another --out')
        return
    ids = [j.run_id for j in jobs]
    if len(set(ids)) != len(ids):
        raise BatchError('two runs of the plan have the same id')
    body = {**meta, 'digest': digest, 'runs': len(jobs)}
    write_atomic(path, (json.dumps(body, indent=2, default=str) + '\n').encode('utf-8'))


def run_batch(
    jobs: Sequence[Job],
    func: Callable[[Any], Mapping[str, Any]],
    out: Path,
    value_columns: Sequence[str],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    desc: str = 'runs',
    meta: Mapping[str, Any] | None = None,
    client: Any = None,
) -> BatchSummary:
    """Run every job not already in ``out/results.csv``; returns counts. ``client``: an existing Dask client
    (then ``workers`` and ``scheduler`` are not used)."""
    out.mkdir(parents=True, exist_ok=True)
    field_columns: list[str] = []
    for job in jobs:
        field_columns += [k for k in job.fields if k not in field_columns]
    columns = [*BASE_COLUMNS, *field_columns, *(c for c in value_columns if c not in field_columns), 'worker',
               'run_wall_s']  # fmt: skip
    if not resume and (out / RESULTS).exists():
        raise BatchError(f'{out / RESULTS} exists: add --resume to continue that batch, or choose another --out')
    check_plan(out, jobs, meta or {}, resume)
    table = ResultsTable(out / RESULTS, columns, resume)
    done = table.done()
    todo = [j for j in jobs if j.run_id not in done]
    counts = {OK: 0, ERROR: 0, LOST: 0}
    start = time.perf_counter()
    interrupted = False
    try:
        if todo:
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(dask_client(workers, scheduler))
                interrupted = _run(client, todo, func, out, table, counts, progress, desc)
    finally:
        table.close()
    return BatchSummary(
        total=len(jobs),
        skipped=len(jobs) - len(todo),
        ok=counts[OK],
        errors=counts[ERROR],
        lost=counts[LOST],
        wall_s=time.perf_counter() - start,
        results=out / RESULTS,
        interrupted=interrupted,
    )


@dataclass
class _Bar:
    bar: Any = None
    failed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def update(self, status: str) -> None:
        if status != OK:
            self.failed += 1
        if self.bar is not None:
            self.bar.set_postfix(failed=self.failed, refresh=False)
            self.bar.update(1)


def _run(
    client: Any,
    todo: Sequence[Job],
    func: Callable[[Any], Mapping[str, Any]],
    out: Path,
    table: ResultsTable,
    counts: dict[str, int],
    progress: bool,
    desc: str,
) -> bool:
    from dask.distributed import as_completed
    from tqdm import tqdm

    by_key: dict[str, Job] = {}
    futures = []
    salt = hashlib.sha256(str(out.resolve()).encode()).hexdigest()[:8]  # two batches on one cluster never share keys
    for job in todo:
        fut = client.submit(guarded, func, job.payload, key=f'{desc}-{salt}-{job.run_id}', pure=False)
        by_key[fut.key] = job
        futures.append(fut)
    show = progress and sys.stderr.isatty()
    bar = _Bar(tqdm(total=len(todo), desc=desc, unit='run', file=sys.stderr, dynamic_ncols=True) if show else None)
    try:
        for fut in as_completed(futures):
            job = by_key[fut.key]
            try:
                outcome = fut.result()
            except Exception as exc:  # the cluster lost it (worker died): --resume runs it again
                outcome = {'status': LOST, 'error': one_line(f'{type(exc).__name__}: {exc}')}
            _record(job, outcome, out, table)
            counts[outcome['status']] += 1
            bar.update(outcome['status'])
            fut.release()
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        return True
    finally:
        if bar.bar is not None:
            bar.bar.close()
    return False


def _record(job: Job, outcome: Mapping[str, Any], out: Path, table: ResultsTable) -> None:
    artifacts = outcome.get('artifacts') or {}
    if artifacts:
        folder = out / RUNS / job.run_id
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in artifacts.items():
            write_atomic(folder / name, data)
    values = dict(outcome.get('values') or {})
    row = {
        **values,
        **dict(job.fields),
        'run_id': job.run_id,
        'status': outcome['status'],
        'error': outcome.get('error'),
        'worker': outcome.get('worker'),
        'run_wall_s': round(float(outcome.get('run_wall_s', math.nan)), 3) if 'run_wall_s' in outcome else None,
    }
    table.append(row)
