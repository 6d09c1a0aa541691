"""Split a frame into row bands and launch one Warp kernel per band on a small thread pool.

Warp CPU launches run on one thread and release the GIL, so two Python threads launching
on two halves of a frame use both cores.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0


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
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix="lfplay-band")
        _POOL_SIZE = n
    return _POOL


def bands(height: int, threads: int) -> list[tuple[int, int]]:
    """Row ranges [(start, stop), ...] that cover ``height`` rows in ``threads`` near-equal bands."""
    n = max(1, min(threads, height))
    edges = [round(i * height / n) for i in range(n + 1)]
    return [(edges[i], edges[i + 1]) for i in range(n) if edges[i + 1] > edges[i]]


def run_bands(fn, height: int, threads: int | None = None) -> None:
    """Call ``fn(row_start, row_stop)`` for each band, concurrently; re-raises the first error."""
    threads = default_threads() if threads is None else max(1, int(threads))
    bs = bands(height, threads)
    if len(bs) == 1:
        fn(*bs[0])
        return
    futures = [_pool(len(bs)).submit(fn, a, b) for a, b in bs]
    for f in futures:
        f.result()
