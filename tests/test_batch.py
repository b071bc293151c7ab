"""bag_tools.batch: the results table (torn lines, resume, plan digest) and the Dask engine (errors, lost runs)."""

from __future__ import annotations

import os
import sys

import pytest

from bag_tools.batch import LOST, OK, BatchError, Job, ResultsTable, read_results, run_batch

pytest.importorskip('distributed')


def _square(payload):
    """Worker function of these tests (pickled by value: the tests folder is not importable on a worker)."""
    value, marker = payload
    if value == 3:
        raise ValueError('three is refused\non purpose')
    if marker is not None and not os.path.exists(marker):
        open(marker, 'w').close()
        os._exit(7)  # the worker process dies (once)
    return {'values': {'square': value * value}, 'artifacts': {'value.txt': str(value).encode()}}


@pytest.fixture(scope='module', autouse=True)
def _by_value():
    import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def _jobs(values, marker=None):
    return [Job(f'r{v}', {'value': v}, (v, marker)) for v in values]


def test_results_table_cuts_a_torn_line_and_keeps_finished_rows(tmp_path):
    path = tmp_path / 'results.csv'
    table = ResultsTable(path, ('run_id', 'status', 'error', 'x'), resume=False)
    table.append({'run_id': 'a', 'status': OK, 'x': 1.5})
    table.append({'run_id': 'b', 'status': LOST, 'error': 'KilledWorker'})
    table.close()
    with open(path, 'a', encoding='utf-8') as fh:
        fh.write('c,ok,,2.')  # killed in the middle of a line
    with pytest.raises(BatchError, match='--resume'):
        ResultsTable(path, ('run_id', 'status', 'error', 'x'), resume=False)
    with pytest.raises(BatchError, match='columns differ'):
        ResultsTable(path, ('run_id', 'status', 'error', 'y'), resume=True)
    table = ResultsTable(path, ('run_id', 'status', 'error', 'x'), resume=True)
    assert table.done() == {'a'}  # the torn line is gone, the lost run will run again
    table.close()
    assert read_results(path) == [{'run_id': 'a', 'status': 'ok', 'error': None, 'x': 1.5}]
    assert path.read_text().endswith('\n')


def test_an_error_is_a_row_and_resume_runs_only_what_is_missing(tmp_path):
    out = tmp_path / 'batch'
    summary = run_batch(_jobs([1, 2, 3, 4]), _square, out, ('square',), workers=2, progress=False)
    assert (summary.ok, summary.errors, summary.lost, summary.skipped) == (3, 1, 0, 0)
    rows = {r['run_id']: r for r in read_results(out / 'results.csv')}
    assert rows['r2']['square'] == 4 and rows['r2']['status'] == 'ok' and rows['r2']['worker'].startswith('tcp://')
    assert rows['r3']['status'] == 'error' and rows['r3']['error'] == 'ValueError: three is refused on purpose'
    assert 'Traceback' in (out / 'runs' / 'r3' / 'error.txt').read_text()
    assert (out / 'runs' / 'r1' / 'value.txt').read_text() == '1'

    with pytest.raises(BatchError, match='--resume'):
        run_batch(_jobs([1, 2, 3, 4]), _square, out, ('square',), workers=1, progress=False)
    with pytest.raises(BatchError, match='different plan'):
        run_batch(_jobs([1, 2, 3, 5]), _square, out, ('square',), workers=1, resume=True, progress=False)
    # A kill between two runs: drop r2's row; resume reruns r2 only, keeps the error r3 (it would raise again).
    lines = (out / 'results.csv').read_text().splitlines(keepends=True)
    (out / 'results.csv').write_text(''.join(line for line in lines if not line.startswith('r2,')))
    summary = run_batch(_jobs([1, 2, 3, 4]), _square, out, ('square',), workers=1, resume=True, progress=False)
    assert (summary.skipped, summary.ok, summary.errors) == (3, 1, 0)
    rows = {r['run_id']: r for r in read_results(out / 'results.csv')}
    assert sorted(rows) == ['r1', 'r2', 'r3', 'r4'] and rows['r2']['square'] == 4


def test_a_run_lost_with_its_worker_is_a_row_and_runs_again_on_resume(tmp_path):
    import dask

    out, marker = tmp_path / 'batch', str(tmp_path / 'died-once')
    with dask.config.set({'distributed.scheduler.allowed-failures': 0}):
        summary = run_batch(_jobs([5], marker), _square, out, ('square',), workers=1, progress=False)
    assert (summary.ok, summary.lost) == (0, 1)
    row = read_results(out / 'results.csv')[0]
    assert row['status'] == 'lost' and 'KilledWorker' in row['error']
    summary = run_batch(_jobs([5], marker), _square, out, ('square',), workers=1, resume=True, progress=False)
    assert (summary.skipped, summary.ok) == (0, 1)
    assert [(r['status'], r['square']) for r in read_results(out / 'results.csv')] == [('ok', 25)]
