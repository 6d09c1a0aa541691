"""Capture on a Dask cluster: the Warp path tracer and Blender, resumable, bit-identical.

    lfplay capture SCENE --rig RIG --out ASSET --workers N          # a local cluster of N processes
    lfplay capture SCENE --rig RIG --out ASSET --scheduler tcp://HOST:8786
    lfplay capture-blender SCENE.blend --rig RIG --out DIR --workers N [script options]

The cluster engine is ``dask.distributed`` (the optional extra ``cluster``: ``pip install
'lfplay[cluster]'``), which runs the same code on a laptop's local cluster and on real ones
(SSH, Kubernetes, HPC schedulers through dask-jobqueue).

- :mod:`lfplay.cluster.capture`: one task renders one view (or a few views of one frame)
  with the path tracer; results stream back to the client, which keeps each view in a
  staging folder beside ``--out`` and hands them to the asset writer in capture order, so
  the asset equals the in-process capture bit for bit.
- :mod:`lfplay.cluster.blender`: one task runs ``blender -b`` on a range of views
  (``rigs/blender_capture.py --views A:B``) into one capture folder.

This module holds what both share: the optional import, the client, the worker count.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os

from ..errors import Error

LOCAL_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.system-monitor.gil.enabled": False}
INSTALL_HINT = "pip install 'lfplay[cluster]' (or: pip install 'dask[distributed]')"


def require_distributed():
    """``distributed``, or an Error that says what to install."""
    try:
        import distributed
    except ImportError as e:
        raise Error(f"--workers/--scheduler need Dask's distributed scheduler, which is not installed ({e}); "
                    f"install it with: {INSTALL_HINT}") from None
    return distributed


def check_workers(workers, scheduler) -> None:
    """Validate ``workers`` (a positive integer) and ``scheduler`` (an address); not both."""
    if workers is not None and scheduler is not None:
        raise Error("--workers and --scheduler: give one or the other (--workers starts a local cluster, "
                    "--scheduler uses a running one)")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 512):
        raise Error(f"--workers: expected an integer from 1 to 512, got {workers!r}")
    if scheduler is not None and (not isinstance(scheduler, str) or not scheduler.strip()):
        raise Error(f"--scheduler: expected an address such as tcp://host:8786, got {scheduler!r}")


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, *, timeout: float = 30.0):
    """A ``distributed.Client``: on a new local cluster of ``workers`` single-threaded worker
    processes, or connected to the scheduler at ``scheduler``. Closed (and the local
    cluster shut down) on exit."""
    check_workers(workers, scheduler)
    distributed = require_distributed()
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise Error(f"--scheduler {scheduler}: cannot connect ({type(e).__name__}: {e})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # one thread per worker, and Warp/NumPy in each keep to it (the band pool of lfplay.parallel too)
    env = {"LFPLAY_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    import dask

    # the workers' statistical profiler samples every thread each 10 ms: about 20 % more CPU
    # per path-traced view on this machine; nothing here reads its profiles
    # dashboard_address ":0": the scheduler's HTTP server on a free port (None still takes 8787,
    # with a warning where another cluster has it)
    with dask.config.set(LOCAL_CONFIG):
        cluster = distributed.LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                           dashboard_address=":0", silence_logs=logging.CRITICAL, env=env)
    try:
        client = distributed.Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def worker_count(client) -> int:
    """Threads the cluster offers now (at least 1)."""
    try:
        return max(1, sum(client.nthreads().values()))
    except Exception:  # noqa: BLE001 - only a hint for the batch size
        return 1


def default_threads_per_task(workers: int | None) -> int:
    """CPU threads one task may use on a local cluster of ``workers`` processes."""
    return max(1, (os.cpu_count() or 1) // max(1, workers or 1))


def split(n: int, size: int) -> list[tuple[int, int]]:
    """[(a, b), ...]: ``range(n)`` in consecutive pieces of at most ``size``."""
    size = max(1, int(size))
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def auto_batch(n: int, workers: int, per_worker: int = 4, cap: int = 32) -> int:
    """Views per task: about ``per_worker`` tasks per worker, at most ``cap`` views each."""
    return max(1, min(cap, math.ceil(n / max(1, workers * per_worker))))
