"""``lfplay warmup``: compile every lfplay Warp kernel module ahead of use, on all cores.

Imports every module that defines kernels (each ``lfplay.kernels`` module, and the playback
states that build their kernel families at import), then compiles those not yet in Warp's
kernel cache (``lfplay.kernel_cache``), so that no later command stalls on a compile.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import time

from lfplay import kernel_cache

# modules whose import defines kernels outside lfplay.kernels' own modules
_OWNERS = ("lfplay.playback.planar", "lfplay.playback.sphere", "lfplay.playback.temporal")


def modules() -> list:
    """Every lfplay Warp module that holds kernels, all of them imported first."""
    from lfplay import warp_init

    warp_init.init()
    import lfplay.kernels

    for info in pkgutil.iter_modules(lfplay.kernels.__path__):
        importlib.import_module(f"lfplay.kernels.{info.name}")
    for name in _OWNERS:
        importlib.import_module(name)
    return kernel_cache.loaded_modules()


def warmup(device: str = "cpu", *, progress=None) -> dict:
    """Compile every lfplay kernel module for ``device`` that is not yet in the cache.

    ``progress``: called with one line of text per step. Returns {"compiled": [names],
    "cached": count, "seconds": wall time, "cache": the cache folder}."""
    say = progress or (lambda _line: None)
    mods = modules()  # initialises Warp quietly first
    import warp as wp

    d = wp.get_device(device)
    todo = [m for m in mods if not kernel_cache.is_cached(m, d)]
    cores = max(1, os.cpu_count() or 1)
    say(f"{len(mods)} kernel modules, {len(mods) - len(todo)} already compiled, cache {kernel_cache.cache_dir()}")
    t0 = time.perf_counter()
    if todo:
        say(f"compiling {len(todo)} modules on {cores} cores, about "
            f"{kernel_cache.SECONDS_PER_MODULE * len(todo) / cores:.0f} s")
        wp.force_load(device=d, modules=todo, max_workers=cores)
    return {"compiled": [m.name for m in todo], "cached": len(mods) - len(todo),
            "seconds": time.perf_counter() - t0, "cache": kernel_cache.cache_dir()}
