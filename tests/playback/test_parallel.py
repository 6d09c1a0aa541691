"""The band thread pool: every task once, errors re-raised, calls from pool threads do not wait
on the pool (that would deadlock a pool whose threads all wait)."""

from __future__ import annotations

import threading

import pytest

from lfplay.playback.parallel import bands, run_bands, run_tasks


@pytest.mark.parametrize("n,threads", [(1, 2), (2, 2), (8, 2), (13, 3), (5, 1), (3, 8)])
def test_every_task_runs_once(n, threads):
    seen, lock = [], threading.Lock()

    def task(i):
        with lock:
            seen.append(i)

    run_tasks(task, n, threads)
    assert sorted(seen) == list(range(n))


def test_the_first_error_is_raised():
    def task(i):
        if i == 3:
            raise ValueError("band 3 failed")

    with pytest.raises(ValueError, match="band 3 failed"):
        run_tasks(task, 8, 2)


def test_nested_calls_from_pool_threads_finish():
    """Every pool thread runs an outer task that itself splits into bands: a helper it asked
    for cannot start (the pool is busy) and must not be waited for."""
    out = [[] for _ in range(6)]
    done = threading.Event()

    def outer(i):
        run_bands(lambda r0, r1: out[i].append((r0, r1)), 40, 2)

    def main():
        run_tasks(outer, 6, 2)
        done.set()

    t = threading.Thread(target=main, daemon=True)
    t.start()
    assert done.wait(20.0), "nested run_tasks deadlocked"
    for rows in out:
        assert sorted(rows) == bands(40, 8)  # 2 threads x 4 bands each, all rows once
