"""Capture on a Dask cluster: throughput of 2 single-threaded workers against 1, and the cost
of a task against the same view rendered in-process.

``run(ctx)`` returns a dict for the suite (section ``cluster``); run alone::

    python benchmarks/bench_cluster.py [--quick] [--out DIR]

What it measures (every time in one run, so the ratios compare like with like):

- ``throughput_2_vs_1_workers``: wall time of one capture (``views`` path-traced views, no
  references) on a local cluster of 1 single-threaded worker process divided by that on 2
  (goal: >= 1.8 for at least 50 views on a 2-core machine). Each round starts
  one cluster at a time, warms it up (Warp loaded in every worker, a first tiny capture)
  outside the timings and closes it after its cases; each time is the median over the
  rounds of captures into a fresh asset folder (so nothing is resumed).
- ``overhead_per_task_ms``: (capture on 1 worker - the same capture in-process with
  ``threads=1``) / tasks, on tiny views (8x8 px, 1 spp) where the render costs next to
  nothing: what a task costs the scheduler, the transfer, the staging file and the
  ordering. ``overhead_ratio_heavy`` is the same comparison on the throughput capture.
- ``cpu_seconds``, ``cpu_overhead_ratio_heavy``, ``cpu_overhead_per_task_ms``: the same
  comparisons in CPU seconds (the client process, which also runs the local schedulers,
  plus the workers), which other users of a shared machine do not inflate as they do wall
  time. ``throughput_2_vs_1_workers_best_of_rounds``: the ratio of the fastest rounds.
- full run only: ``speedup_2_workers_vs_inprocess_2_threads`` (today's capture, 2 row
  bands, against 2 workers) and ``overhead_ratio_heavy_batch5`` (5 views a task).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _rig(n: int, res: int) -> dict:
    return {"kind": "planar", "nx": n, "ny": n, "spacing": [0.1, 0.1], "resolution": [res, res], "fov_y_deg": 40.0,
            "position": [0, 0, 3], "look_at": [0, 0, 0]}


def _warm():
    import lfplay.capture.cluster as cc
    from lfplay.capture import scenes

    cc.renderer_fingerprint()
    scenes._ensure_loaded()
    for f in range(4):  # the animated scene's meshes, built once per worker as in a long capture
        scenes.get("animated").geometry(f)


def _cpu() -> float:
    """CPU seconds of this process (all threads), user + system."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def run(ctx=None, quick: bool | None = None, log=print) -> dict:
    import dask
    import distributed

    from lfplay.capture.rig_capture import capture
    from lfplay.capture.cluster import LOCAL_CONFIG

    quick = getattr(ctx, "quick", False) if quick is None else quick
    log = getattr(ctx, "log", log)
    # the machine's two cores are shared with other tenants: what 2 threads of the same process
    # deliver moved from 1.44x to 1.91x between rounds a minute apart, so the full run takes the
    # median of 5 interleaved rounds (quick: 3)
    repeats = 3 if quick else 5
    # 5x5 cameras x 2 frames = 50 views (quick: 48 px, 24 spp, about 60 ms a view; full: 128 px,
    # 40 spp, about 0.5 s a view: still far lighter than a production view, seconds to minutes.
    # The client's own CPU (scheduler, transfers, staging, atlas) lands on the workers' two cores
    # here, a fixed ~7 ms a view: the lighter the view, the more of the 2-worker time it takes)
    heavy = dict(scene="animated", rig=_rig(5, 48 if quick else 128), frames=2, spp=24 if quick else 40)
    tiny = dict(scene="animated", rig=_rig(5, 8), frames=2, spp=1)
    n_views = 25 * 2
    tmp = Path(tempfile.mkdtemp(prefix="lfplay-bench-cluster-"))
    count = [0]
    _warm()  # the client's own Warp and geometry, for the in-process cases

    def cap(spec, **kw):
        count[0] += 1
        out = tmp / f"a{count[0]}.lf"
        capture(spec["scene"], spec["rig"], out, spp=spec["spp"], frames=spec["frames"], references=False,
                progress=False, **kw)
        shutil.rmtree(out)

    res = {"views": n_views, "heavy": {"res": heavy["rig"]["resolution"][0], "spp": heavy["spp"], "frames": 2},
           "tiny": {"res": 8, "spp": 1}, "repeats": repeats, "nproc": os.cpu_count(),
           "loadavg_at_start": [round(x, 2) for x in os.getloadavg()]}
    env = {"LFPLAY_THREADS": "1", "OMP_NUM_THREADS": "1"}
    runs, cpu = {}, {}

    @contextlib.contextmanager
    def cluster(n):
        """A local cluster of ``n`` single-threaded workers, up and warm (Warp loaded, a first
        tiny capture done) before anything is timed; closed after its cases, so that no idle
        cluster's workers and scheduler share the cores with the one being timed (a user's
        ``--workers N`` starts exactly one)."""
        t0 = time.perf_counter()
        with dask.config.set(LOCAL_CONFIG), distributed.LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.CRITICAL, env=env) as cl, distributed.Client(cl) as c:
            c.run(_warm)
            cap(tiny, scheduler=cl.scheduler_address)
            res.setdefault(f"cluster_start_{n}_s", round(time.perf_counter() - t0, 2))
            yield cl.scheduler_address, c

    def timed(name, fn, client=None):
        wcpu = (lambda: sum(client.run(_cpu).values())) if client is not None else (lambda: 0.0)
        w0, c0, t0 = wcpu(), _cpu(), time.perf_counter()
        fn()
        runs.setdefault(name, []).append(time.perf_counter() - t0)
        # CPU of the client (writer, scheduler, staging) and of the workers: what a task costs,
        # whatever else the machine runs
        cpu.setdefault(name, []).append(_cpu() - c0 + wcpu() - w0)

    try:
        # interleaved rounds: the machine's other load hits every case alike
        for r in range(repeats):
            timed("inprocess_1_thread", lambda: cap(heavy, threads=1))
            timed("tiny_inprocess_1_thread", lambda: cap(tiny, threads=1))
            with cluster(1) as (addr, c):
                timed("workers_1", lambda: cap(heavy, scheduler=addr), c)
                timed("tiny_workers_1", lambda: cap(tiny, scheduler=addr), c)
                timed("tiny_workers_1_batch10", lambda: cap(tiny, scheduler=addr, batch=10), c)
                if not quick and r == repeats - 1:  # once: not a goal, and the rounds stay short
                    timed("workers_1_batch5", lambda: cap(heavy, scheduler=addr, batch=5), c)
            with cluster(2) as (addr, c):
                timed("workers_2", lambda: cap(heavy, scheduler=addr), c)
            if not quick:
                timed("inprocess_2_threads", lambda: cap(heavy, threads=2))
            log(f"  round {r + 1}/{repeats}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in runs.items()
                                                         if not k.startswith("tiny") and len(v) == r + 1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    s = {k: statistics.median(v) for k, v in runs.items()}
    res["seconds"] = {k: round(v, 3) for k, v in s.items()}
    res["runs"] = {k: [round(x, 3) for x in v] for k, v in runs.items()}
    if "inprocess_2_threads" in runs:  # what the machine's two cores gave one process, round by round
        res["inprocess_2_vs_1_threads_per_round"] = [round(a / b, 3) for a, b in zip(runs["inprocess_1_thread"],
                                                                                     runs["inprocess_2_threads"])]
    c = {k: statistics.median(v) for k, v in cpu.items()}
    res["cpu_seconds"] = {k: round(v, 3) for k, v in c.items()}
    res["throughput_2_vs_1_workers"] = round(s["workers_1"] / s["workers_2"], 3)
    res["throughput_2_vs_1_workers_best_of_rounds"] = round(min(runs["workers_1"]) / min(runs["workers_2"]), 3)
    res["cpu_overhead_ratio_heavy"] = round(c["workers_1"] / c["inprocess_1_thread"], 3)
    res["cpu_overhead_per_task_ms"] = round(1e3 * (c["tiny_workers_1"] - c["tiny_inprocess_1_thread"]) / n_views, 2)
    res["throughput_2_vs_1_workers_per_round"] = [round(a / b, 3) for a, b in zip(runs["workers_1"], runs["workers_2"])]
    res["overhead_ratio_heavy"] = round(s["workers_1"] / s["inprocess_1_thread"], 3)
    if "workers_1_batch5" in s:
        res["overhead_ratio_heavy_batch5"] = round(s["workers_1_batch5"] / s["inprocess_1_thread"], 3)
        res["speedup_2_workers_vs_inprocess_2_threads"] = round(s["inprocess_2_threads"] / s["workers_2"], 3)
    res["overhead_per_task_ms"] = round(1e3 * (s["tiny_workers_1"] - s["tiny_inprocess_1_thread"]) / n_views, 2)
    res["overhead_per_task_ms_batch10"] = round(
        1e3 * (s["tiny_workers_1_batch10"] - s["tiny_inprocess_1_thread"]) / (n_views / 10), 2)
    res["view_ms_inprocess_1_thread"] = round(1e3 * s["inprocess_1_thread"] / n_views, 1)
    res["goal_throughput_2_vs_1"] = ">= 1.8"
    res["loadavg_at_end"] = [round(x, 2) for x in os.getloadavg()]
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller views (48 px, 24 spp), 3 rounds (full: 128 px, 40 spp, 5 rounds)")
    ap.add_argument("--out", default=None, help="folder for cluster.json")
    a = ap.parse_args(argv)
    res = run(quick=a.quick)
    text = json.dumps(res, indent=1)
    print(text)
    if a.out:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        (Path(a.out) / "cluster.json").write_text(text)
    return 0


if __name__ == "__main__":
    if __package__ in (None, ""):
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    sys.exit(main())
