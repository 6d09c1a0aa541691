"""The band thread pool: every task once, errors re-raised, calls from pool threads do not wait
on the pool (that would deadlock a pool whose threads all wait)."""

from __future__ import annotations

import threading
import time

import pytest

from lfplay.parallel import bands, interleaved, run_bands, run_rows, run_tasks


@pytest.mark.parametrize("n,threads", [(1, 2), (2, 2), (8, 2), (13, 3), (5, 1), (3, 8)])
def test_every_task_runs_once(n, threads):
    seen, lock = [], threading.Lock()

    def task(i):
        with lock:
            seen.append(i)

    run_tasks(task, n, threads)
    assert sorted(seen) == list(range(n))


@pytest.mark.parametrize("height,threads,split,block", [(512, 2, 4, 8), (100, 2, 4, 8), (7, 2, 4, 8), (513, 3, 4, 16),
                                                        (30, 2, 4, 1), (1, 4, 4, 8), (64, 1, 4, 8)])
def test_run_rows_renders_every_row_once(height, threads, split, block):
    """A frame's rows in bands dealt out in blocks: each row of the frame exactly once, by at
    most threads * split bands, each band's rows in blocks of ``block`` consecutive rows."""
    rows, lock, calls = [], threading.Lock(), []

    def band(r0, step, blk, n):
        got = [r0 + (i // blk) * step + i % blk for i in range(n)]  # the kernels' ``band_row``
        with lock:
            rows.extend(got)
            calls.append(got)

    run_rows(band, height, threads, split=split, block=block)
    assert sorted(rows) == list(range(height))
    assert len(calls) <= max(1, threads * split)
    if threads > 1 and height >= 2 * threads * split * block:
        assert len(calls) == threads * split
        for got in calls:  # every band reaches down the frame: runs of ``block`` rows, n blocks apart
            runs = _runs(got)
            assert len(runs) >= 2 and all(len(run) == block for run in runs[:-1])
            assert all(b[0] - a[0] == threads * split * block for a, b in zip(runs, runs[1:]))
    assert [b[3] for b in interleaved(height, threads * split, block)] == [len(c) for c in sorted(calls)] or threads == 1


def _runs(rows):
    out = [[rows[0]]]
    for r in rows[1:]:
        if r == out[-1][-1] + 1:
            out[-1].append(r)
        else:
            out.append([r])
    return out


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


def test_cancel_when_stops_a_run_between_bands():
    """Inside ``cancel_when``, no band starts once the check is true and the run raises
    ``Cancelled``; outside it, and with a check that stays false, every band runs."""
    import threading

    from lfplay.parallel import Cancelled, cancel_when, run_bands, run_rows

    for threads in (1, 2):
        done, lock = [], threading.Lock()
        stop = threading.Event()

        def band(r0, *rest):
            with lock:
                done.append(r0)
                if len(done) == 3:
                    stop.set()  # a new request arrives while the third band runs

        with cancel_when(stop.is_set):
            with pytest.raises(Cancelled):
                run_rows(band, 256, threads, split=8, block=4)
        n = len(done)
        assert 3 <= n <= 3 + threads - 1  # bands already running finish, none starts after
        time.sleep(0.05)
        assert len(done) == n  # nothing is left running once the call has raised
        full = []
        with cancel_when(lambda: False):
            run_bands(lambda a, b: full.append((a, b)), 100, threads)
        assert sum(b - a for a, b in full) == 100
        rows = []
        run_rows(lambda r0, step, block, k: rows.append(k), 64, threads)  # no scope: as before
        assert sum(rows) == 64
