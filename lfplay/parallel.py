"""The row-band thread pool that every Warp CPU launch of lfplay shares (playback's kernels,
the path tracer, depth estimation, probe recording, the point queries).

Warp CPU launches run on one thread and release the GIL, so Python threads that launch on
parts of a frame use several cores. One process-wide pool, grown to the largest thread count
asked for; a call made from a pool thread runs its tasks inline (waiting on the pool from
inside it could deadlock). ``LFPLAY_THREADS`` overrides the default thread count.

A caller may ask for its runs to be abandoned: inside ``with cancel_when(check):`` every
``run_rows`` / ``run_bands`` call made on that thread calls ``check()`` before each band and,
once it returns True, starts no further band and raises ``Cancelled`` (bands already running
finish; their output is left half-written, for the caller to throw away). A session uses it
to drop a refinement the moment a newer pose arrives.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
from contextlib import contextmanager

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()  # two callers at once (a stereo pair's eyes) may ask for it
_PREFIX = "lfplay-band"
_EYES: ThreadPoolExecutor | None = None  # a stereo pair's two eye threads (eye_pool)
_EYES_LOCK = threading.Lock()


def _after_fork_in_child() -> None:
    """A forked child has none of the parent's pool threads (and maybe a lock held by one of
    them): it starts with no pools and new locks, and makes its own pools on first use."""
    global _POOL, _POOL_SIZE, _POOL_LOCK, _EYES, _EYES_LOCK
    _POOL, _POOL_SIZE, _POOL_LOCK = None, 0, threading.Lock()
    _EYES, _EYES_LOCK = None, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


class Cancelled(Exception):
    """A run abandoned because its ``cancel_when`` check said so."""


_CANCEL = threading.local()


@contextmanager
def cancel_when(check):
    """On this thread, ``run_rows`` and ``run_bands`` call ``check()`` before each band and
    raise ``Cancelled`` instead of starting one once it is true (nested scopes: the innermost)."""
    prev = getattr(_CANCEL, "check", None)
    _CANCEL.check = check
    try:
        yield
    finally:
        _CANCEL.check = prev


def current_cancel():
    """This thread's ``cancel_when`` check (None outside one), for work handed to other
    threads that should stop with it (``cancel_when(current_cancel())`` there)."""
    return getattr(_CANCEL, "check", None)


def _guarded(fn, check):
    """``fn`` that raises ``Cancelled`` instead of running once ``check()`` is true."""
    if check is None:
        return fn

    def run(*args):
        if check():
            raise Cancelled("abandoned: a newer request came")
        fn(*args)

    return run


def default_threads() -> int:
    """``LFPLAY_THREADS`` when set to an integer, else the CPU count capped at 8 (at least 1)."""
    env = os.environ.get("LFPLAY_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            pass
    return max(1, min(os.cpu_count() or 1, 8))


def _pool(n: int) -> ThreadPoolExecutor:
    with _POOL_LOCK:
        return _pool_locked(n)


def _pool_locked(n: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    if _POOL is None or _POOL_SIZE < n:
        if _POOL is not None:
            _POOL.shutdown(wait=False)
        _POOL = ThreadPoolExecutor(max_workers=n, thread_name_prefix=_PREFIX)
        _POOL_SIZE = n
    return _POOL


def reserve(n: int) -> None:
    """Let the pool hold ``n`` threads: callers that run on several threads at once (a stereo
    pair's eyes, each with n / 2) share it."""
    with _POOL_LOCK:
        _pool_locked(max(1, int(n)))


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
    check = getattr(_CANCEL, "check", None)
    fn = _guarded(fn, check)
    if threads == 1 and check is None:
        fn(0, height)
        return
    bs = bands(height, threads * max(1, int(split)))
    run_tasks(lambda i: fn(*bs[i]), len(bs), threads)


def interleaved(height: int, n: int, block: int) -> list[tuple[int, int, int, int]]:
    """``n`` bands that cover ``height`` rows in blocks of ``block`` rows dealt out in turn (band
    q: blocks q, q + n, q + 2 n, ...): (first row, rows from one block to the next, block,
    rows), bands without rows left out."""
    block = max(1, int(block))
    n = max(1, min(int(n), -(-height // block)))
    out = []
    for q in range(n):
        rows = sum(min(block, height - b0) for b0 in range(q * block, height, n * block))
        if rows:
            out.append((q * block, n * block, block, rows))
    return out


# rows in a block of ``run_rows``
ROW_BLOCK = 8


def run_rows(fn, height: int, threads: int | None = None, split: int = SPLIT, block: int = ROW_BLOCK) -> None:
    """A frame's rows in ``threads * split`` bands, ``threads`` at a time (each thread takes the
    next band as it finishes one): ``fn(first_row, row_step, row_block, rows)``, band q taking
    blocks q, q + n, ... of ``block`` consecutive rows (n bands). A frame's cost varies smoothly
    down its rows (sky at the top, an object in the middle), so bands dealt out in blocks cost
    alike where bands of consecutive rows do not; a block's rows still share their texels, and
    the queue keeps a core that comes back late (a shared machine) from holding the frame up.
    (Single rows dealt out in turn would lose that texel reuse.)"""
    threads = default_threads() if threads is None else max(1, int(threads))
    check = getattr(_CANCEL, "check", None)
    fn = _guarded(fn, check)
    if threads == 1 and check is None:  # with a cancel check, one thread still goes band by band
        fn(0, height, height, height)
        return
    bs = interleaved(height, threads * max(1, int(split)), block)
    run_tasks(lambda i: fn(*bs[i]), len(bs), threads)


def run_tasks(fn, n: int, threads: int | None = None) -> None:
    """Call ``fn(i)`` for i in range(n), ``threads`` (default n) at a time on the pool, inline
    when n is 1; re-raises the first error. A call from a pool thread (a task that splits
    further) runs its tasks inline: waiting on the pool from inside it could deadlock.

    The calling thread only waits, rather than taking tasks too: on a machine with few cores it
    would compete with the pool threads for them."""
    if n <= 1 or threading.current_thread().name.startswith(_PREFIX):
        for i in range(n):
            fn(i)
        return
    with _POOL_LOCK:  # a pool another caller replaces (to grow it) stops taking tasks: submit to the current one
        pool = _pool_locked(min(threads or n, n))
        futures = [pool.submit(fn, i) for i in range(n)]
    try:
        for f in futures:
            f.result()
    except Cancelled:
        wait_futures(futures)  # the rest stop at their own check: none is left writing after the caller moves on
        raise


def eye_pool() -> ThreadPoolExecutor:
    """Two threads that render a stereo pair's eyes at once (``Player.render_eyes``); each
    eye's launches go to the band pool as usual."""
    global _EYES
    with _EYES_LOCK:
        if _EYES is None:
            _EYES = ThreadPoolExecutor(max_workers=2, thread_name_prefix="lfplay-eye")
        return _EYES
