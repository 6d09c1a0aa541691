"""Split a frame into row bands and launch one Warp kernel per band on a small thread pool.

Warp CPU launches run on one thread and release the GIL, so two Python threads launching
on two halves of a frame use both cores.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_PREFIX = "lfplay-band"


def default_threads() -> int:
    env = os.environ.get("LFPLAY_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    return max(1, min(os.cpu_count() or 1, 8))


def _pool(n: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    if _POOL is None or _POOL_SIZE < n:
        if _POOL is not None:
            _POOL.shutdown(wait=False)
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix=_PREFIX)
        _POOL_SIZE = n
    return _POOL


def bands(height: int, threads: int) -> list[tuple[int, int]]:
    """Row ranges [(start, stop), ...] that cover ``height`` rows in ``threads`` near-equal bands."""
    n = max(1, min(threads, height))
    edges = [round(i * height / n) for i in range(n + 1)]
    return [(edges[i], edges[i + 1]) for i in range(n) if edges[i + 1] > edges[i]]


# bands per thread: a frame's rows cost unevenly (sky, edges, a thread descheduled on a shared
# machine), so each thread takes the next of several smaller bands as it finishes one
SPLIT = 4


def run_bands(fn, height: int, threads: int | None = None, split: int = SPLIT) -> None:
    """Call ``fn(row_start, row_stop)`` for each of ``threads * split`` bands, ``threads`` at a
    time; re-raises the first error."""
    threads = default_threads() if threads is None else max(1, int(threads))
    if threads == 1:
        fn(0, height)
        return
    bs = bands(height, threads * max(1, int(split)))
    run_tasks(lambda i: fn(*bs[i]), len(bs), threads)


def run_tasks(fn, n: int, threads: int | None = None) -> None:
    """Call ``fn(i)`` for i in range(n), ``threads`` (default n) at a time on the pool, inline
    when n is 1; re-raises the first error. A call from a pool thread (a task that splits
    further) runs its tasks inline: waiting on the pool from inside it could deadlock.

    The calling thread only waits: letting it take tasks too made the texture control 10 % and
    the focus plane 6 % slower on the 2-core benchmark machine (alternating rounds in one
    process; depth and session equal)."""
    if n <= 1 or threading.current_thread().name.startswith(_PREFIX):
        for i in range(n):
            fn(i)
        return
    futures = [_pool(min(threads or n, n)).submit(fn, i) for i in range(n)]
    for f in futures:
        f.result()
