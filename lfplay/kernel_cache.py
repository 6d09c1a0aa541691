"""Warp's kernel cache: where compiled kernels are kept, which modules would compile on their
first launch, and the one line that tells the user so.

Warp compiles a kernel module on its first launch in a process and keeps the binary in its
kernel cache (``warp.config.kernel_cache_dir``: ``WARP_CACHE_PATH`` where set, else a folder
under the user's cache directory), keyed by a hash of the module's source and options, so a
module compiles once per lfplay version and machine. ``notice`` runs before a command's first
launch: where a module it has imported must compile, it says so on stderr, once per process
and stage, instead of leaving a silent stall. ``lfplay.warmup`` compiles everything ahead.
"""

from __future__ import annotations

import os
import sys
import threading

# seconds to compile one kernel module on one core, for the notice's estimate
SECONDS_PER_MODULE = 12.0

_LOCK = threading.Lock()
_NOTICED: set[str] = set()


def cache_dir() -> str:
    """Where Warp keeps compiled kernels (``WARP_CACHE_PATH`` is honoured)."""
    from lfplay import warp_init

    wp = warp_init.init()
    return str(wp.config.kernel_cache_dir)


def loaded_modules(names: tuple[str, ...] | None = None) -> list:
    """lfplay's Warp modules imported so far that hold kernels (``names``: keep those whose
    module name holds one of these words)."""
    from lfplay import warp_init

    warp_init.init()
    from warp._src.context import user_modules

    out = [m for name, m in sorted(user_modules.items()) if name.startswith("lfplay") and m.kernels]
    if names is not None:
        out = [m for m in out if any(n in m.name for n in names)]
    return out


def is_cached(module, device) -> bool:
    """True when ``module``'s binary for ``device`` (a Warp Device) is loaded or in the cache."""
    import warp as wp
    from warp._src.context import _resolve_launch_block_dim

    dim = _resolve_launch_block_dim(device, None if device.is_cpu else module.options["block_dim"])
    if (device.context, dim) in module.execs:
        return True
    folder = os.path.join(wp.config.kernel_cache_dir, module.get_module_identifier(dim))
    return os.path.exists(os.path.join(folder, module._get_compile_output_name(device, block_dim=dim)))


def pending(device: str = "cpu", names: tuple[str, ...] | None = None, exclude: tuple[str, ...] = ()) -> list[str]:
    """Names of the imported lfplay modules that would compile on their first launch on ``device``."""
    mods = loaded_modules(names)  # initialises Warp quietly first
    import warp as wp

    d = wp.get_device(device)
    return [m.name for m in mods if not any(x in m.name for x in exclude) and not is_cached(m, d)]


def notice(device: str = "cpu", what: str = "playback", names: tuple[str, ...] | None = None,
           exclude: tuple[str, ...] = ()) -> list[str]:
    """Print one line to stderr when imported modules must compile before this stage can run
    (once per process and ``what``); returns the names of those modules. Never raises: a
    cache it cannot read only costs the notice."""
    with _LOCK:
        if what in _NOTICED:
            return []
        _NOTICED.add(what)
    try:
        todo = pending(device, names, exclude)
    except Exception:  # noqa: BLE001 - the notice is advice; Warp's own launch reports real errors
        return []
    if todo:
        est = SECONDS_PER_MODULE * len(todo)
        print(f"lfplay: compiling {what} kernels ({len(todo)} modules), first run only, about {est:.0f} s "
              f"(kept in {cache_dir()}; 'lfplay warmup' compiles everything ahead)", file=sys.stderr, flush=True)
    return todo
