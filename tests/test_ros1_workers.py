"""BoundedWorkers: bounded threads, a bounded first-in-first-out waiting line, refusal beyond it, drops on close."""

from __future__ import annotations

import threading

import pytest

from conftest import wait_for
from proc_control.ros1.workers import BoundedWorkers


def test_jobs_beyond_the_threads_wait_their_turn_in_order_and_beyond_the_line_are_refused() -> None:
    pool = BoundedWorkers(2, 3, 'test-pool')
    gate = threading.Event()
    order: list[int] = []
    peak = [0]

    def job(i: int) -> None:
        peak[0] = max(peak[0], pool.running)
        gate.wait(5.0)
        order.append(i)

    baseline = threading.active_count()
    dropped: list[int] = []
    accepted = [pool.submit(lambda i=i: job(i), lambda i=i: dropped.append(i), ('peer', i)) for i in range(7)]
    assert accepted == [True] * 5 + [False] * 2  # 2 running, 3 waiting, the rest refused: dropped at once, counted
    assert dropped == [5, 6] and pool.refused == 2
    assert (pool.running, pool.queued) == (2, 3)
    assert threading.active_count() == baseline + 2  # no thread for a waiting job
    gate.set()
    assert wait_for(lambda: len(order) == 5 and pool.running == 0)
    assert sorted(order) == [0, 1, 2, 3, 4] and peak[0] <= 2 and pool.queued == 0
    assert wait_for(lambda: threading.active_count() == baseline)  # no thread idles once nothing waits
    assert pool.submit(lambda: None, lambda: None)  # and the pool takes jobs again


def test_the_waiting_jobs_run_in_their_order() -> None:
    pool = BoundedWorkers(1, 10, 'test-pool')
    gate, order = threading.Event(), []
    assert pool.submit(lambda: gate.wait(5.0), lambda: None)
    for i in range(10):
        assert pool.submit(lambda i=i: order.append(i), lambda: None)
    gate.set()
    assert wait_for(lambda: len(order) == 10) and order == list(range(10))


def test_a_failing_job_does_not_stop_the_waiting_ones() -> None:
    pool = BoundedWorkers(1, 2, 'test-pool')
    gate, done = threading.Event(), []

    def boom() -> None:
        gate.wait(5.0)
        raise RuntimeError('job failed')

    assert pool.submit(boom, lambda: None)
    assert pool.submit(lambda: done.append('a'), lambda: None) and pool.submit(lambda: done.append('b'), lambda: None)
    gate.set()
    assert wait_for(lambda: done == ['a', 'b'] and pool.running == 0)


def test_close_drops_the_waiting_jobs_and_refuses_new_ones() -> None:
    pool = BoundedWorkers(1, 4, 'test-pool')
    gate, ran, dropped = threading.Event(), [], []
    assert pool.submit(lambda: (gate.wait(5.0), ran.append(0)), lambda: dropped.append(0))
    for i in (1, 2):
        assert pool.submit(lambda i=i: ran.append(i), lambda i=i: dropped.append(i))
    pool.close()
    assert dropped == [1, 2] and pool.queued == 0
    assert not pool.submit(lambda: ran.append(3), lambda: dropped.append(3))
    assert dropped == [1, 2, 3] and pool.refused == 1
    gate.set()
    assert wait_for(lambda: ran == [0] and pool.running == 0)  # the running job finished, nothing else ran


def test_bad_sizes_are_refused() -> None:
    with pytest.raises(ValueError, match='workers ≥ 1'):
        BoundedWorkers(0, 1, 'x')
    with pytest.raises(ValueError, match='waiting ≥ 0'):
        BoundedWorkers(1, -1, 'x')
