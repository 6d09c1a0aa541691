"""Start-up: what a command costs before its work, and that nothing compiles after ``lfplay warmup``.

Each command runs as a user starts it, a new ``python -m lfplay.cli`` process, timed from
launch to exit (wall clock). One untimed run of each first (Python's bytecode cache written,
the OS file cache warm), then ``rounds`` rounds that run every command once in turn; a ratio is
the median of its per-round ratios (the machine's load moves all arms of a round alike).

- ``startup_play_vs_info``: a one-frame ``lfplay play`` of the demo's animated asset (depth
  focus, its default fast path) at 512x512 to PNG, over ``lfplay info`` of the same asset;
  ``startup_play_full_vs_info`` the same with ``--full-search``;
- ``startup_eval_overhead_vs_info``: ``lfplay eval --focus depth`` of the benchmark's static
  asset less the renders it times (eval renders each reference view once to warm up and then
  ``repeats`` times, which is its job: each render's own time is in its JSON), over ``lfplay
  info`` of that asset; ``eval_vs_info`` its whole wall time over info's;
- ``startup_help_vs_numpy``, ``startup_play_help_vs_numpy``: ``lfplay --help`` and
  ``lfplay play --help`` over ``python -c "import numpy"``;
- ``startup_compiles_after_warmup``: kernel modules that appeared in Warp's kernel cache
  after ``lfplay warmup`` while every command above ran (0: none compiled again). The
  default set warms a new, empty cache (``warmup_cold_s``: that compile); ``--quick`` warms
  the cache the suite already uses (mostly a no-op).

The children run without ``PYTHONDONTWRITEBYTECODE`` (their bytecode kept under the bench
cache, ``PYTHONPYCACHEPREFIX``): a user's Python caches it, and without that cache each start
would recompile every imported module, a cost of the machine's setting, not of lfplay.
``ms`` holds each command's median wall time; ``warp_init_vs_info`` is ``python -c "import
warp; warp.init()"`` over ``lfplay info``: the floor under any command that renders.
"""

from __future__ import annotations

import inspect
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

# the first frame's pose of a one-frame play (inside the demo rig, looking at its scene)
_ONE_POSE = {"keyframes": [{"t": 0.0, "position": [0.0, 0.0, 1.5], "orientation": [1.0, 0.0, 0.0, 0.0]}]}


def _env(warp_cache: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    env["PYTHONPYCACHEPREFIX"] = str(cache / "pycache")
    env["WARP_CACHE_PATH"] = str(warp_cache)
    return env


def _entries(warp_cache: Path) -> set:
    """The compiled kernel modules in a Warp cache folder (one folder per module and hash, under
    a folder per Warp version where WARP_CACHE_PATH names the root)."""
    if not warp_cache.is_dir():
        return set()
    return {str(p.relative_to(warp_cache)) for p in warp_cache.rglob("*") if p.is_dir() and p.name.startswith("wp_")}


def _run(args: list, env: dict, what: str) -> float:
    """Wall seconds of one child process; raises with its stderr where it fails."""
    t0 = time.perf_counter()
    r = subprocess.run(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{what} exited {r.returncode}: {r.stderr.strip()[-400:]}")
    return dt


def commands(anim: Path, static: Path, work: Path) -> dict:
    """{name: argv} of the timed commands."""
    work.mkdir(parents=True, exist_ok=True)
    path = work / "one_pose.json"
    path.write_text(json.dumps(_ONE_POSE))
    cli = [sys.executable, "-m", "lfplay.cli"]
    play = [*cli, "play", str(anim), "--path", str(path), "--size", "512x512", "--force"]
    return {
        "numpy": [sys.executable, "-c", "import numpy"],
        # the floor under a render command: Python, NumPy and Warp imported, Warp's CPU runtime loaded
        "warp": [sys.executable, "-c", "import warp; warp.init()"],
        "help": [*cli, "--help"],
        "play_help": [*cli, "play", "--help"],
        "info": [*cli, "info", str(anim)],
        "info_static": [*cli, "info", str(static)],
        "play": [*play, "--out", str(work / "play")],
        "play_full": [*play, "--full-search", "--out", str(work / "play_full")],
        "eval": [*cli, "eval", str(static), "--focus", "depth", "--json", str(work / "eval.json"), "--force"],
    }


def run(anim: Path, static: Path, work: Path, cache: Path, cold: bool, rounds: int = 5, log=print) -> dict:
    """The section's figures (module docstring). ``cold``: warm a new, empty kernel cache first."""
    if cold:
        warp_cache = work / "warp-cache"
        if warp_cache.exists():
            import shutil

            shutil.rmtree(warp_cache)
    else:
        from lfplay import kernel_cache

        warp_cache = Path(kernel_cache.cache_dir())
    env = _env(warp_cache, cache)
    out: dict = {"kernel_cache": "new" if cold else "the suite's", "rounds": rounds}
    log(f"  lfplay warmup ({out['kernel_cache']} kernel cache)")
    out["warmup_cold_s" if cold else "warmup_s"] = round(
        _run([sys.executable, "-m", "lfplay.cli", "warmup"], env, "lfplay warmup"), 1)
    before = _entries(warp_cache)
    cmds = commands(anim, static, work)
    for name, argv in cmds.items():  # bytecode written, files cached
        _run(argv, env, name)
    times: dict = {name: [] for name in cmds}
    for _ in range(rounds):
        for name, argv in cmds.items():
            times[name].append(_run(argv, env, name))
    new = sorted(_entries(warp_cache) - before)
    ev = json.loads((work / "eval.json").read_text())
    # eval renders a view once to warm up, then its default repeats, each timed (the median in its JSON)
    from lfplay.eval.evaluate import evaluate

    repeats = inspect.signature(evaluate).parameters["repeats"].default
    render_s = sum(r["ms"] for r in ev["rows"]) * (repeats + 1) / 1e3
    eval_overhead = [max(0.0, t - render_s) for t in times["eval"]]
    out["ms"] = {k: round(1e3 * statistics.median(v), 1) for k, v in times.items()}

    def ratio(a: str, b: str) -> float:
        return round(statistics.median(x / y for x, y in zip(times[a], times[b])), 2)

    out.update({
        "startup_play_vs_info": ratio("play", "info"),
        "startup_play_full_vs_info": ratio("play_full", "info"),
        "startup_eval_overhead_vs_info": round(statistics.median(
            x / y for x, y in zip(eval_overhead, times["info_static"])), 2),
        "eval_vs_info": ratio("eval", "info_static"),
        "eval_views": len(ev["rows"]),
        "startup_help_vs_numpy": ratio("help", "numpy"),
        "startup_play_help_vs_numpy": ratio("play_help", "numpy"),
        "warp_init_vs_info": ratio("warp", "info"),
        "startup_compiles_after_warmup": len(new),
        "compiled_after_warmup": new,
    })
    return out


def section(ctx) -> dict:
    """The suite's start-up section (benchmarks/run.py)."""
    from . import realtime as RT
    from .viewer_bench import animated_asset

    static, _ = RT.rig_asset(ctx)
    anim = animated_asset(ctx.cache, ctx.log)
    return run(anim, static, ctx.out / "startup-work", ctx.cache, cold=not ctx.quick, rounds=3 if ctx.quick else 5,
               log=ctx.log)
