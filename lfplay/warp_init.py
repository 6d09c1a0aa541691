"""Initialise NVIDIA Warp once, without its "CUDA driver not found" notice on machines
that have no GPU driver, unless a GPU device was asked for.

Warp's native library prints that notice straight to the process's stderr (file descriptor
2) while it initialises, on every machine without ``libcuda``; lfplay runs on the CPU there,
so the notice is noise on every command. When no CUDA driver can be loaded and no CUDA
device was asked for (``device`` or the ``LFPLAY_DEVICE`` environment variable naming
``cuda...``), descriptor 2 is pointed at ``/dev/null`` for the duration of ``wp.init()``.
"""

from __future__ import annotations

import ctypes
import os
import sys
import threading

_LOCK = threading.Lock()


def gpu_requested(device: str | None = None) -> bool:
    """True when ``device`` or ``LFPLAY_DEVICE`` names a CUDA device."""
    d = device if device is not None else os.environ.get("LFPLAY_DEVICE", "")
    return str(d).strip().lower().startswith("cuda")


def cuda_driver_present() -> bool:
    """True when the CUDA driver library can be loaded (what Warp itself tries)."""
    if not sys.platform.startswith("linux"):
        return True  # Warp's notice differs elsewhere; leave it alone
    for name in ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def init(device: str | None = None):
    """``import warp; wp.init()`` once, quietly where there is no GPU and none was asked for."""
    import warp as wp

    with _LOCK:
        if getattr(wp, "_lfplay_initialised", False):
            return wp
        # lfplay prints its own progress: Warp's banner and module-load lines are noise (errors
        # still show). lfplay.kernels sets the same level on import, for code that imports it first.
        wp.config.log_level = wp.LOG_ERROR
        if gpu_requested(device) or cuda_driver_present():
            wp.init()
        else:
            sys.stderr.flush()
            saved = os.dup(2)
            try:
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, 2)
                os.close(null)
                wp.init()
            finally:
                os.dup2(saved, 2)
                os.close(saved)
        wp._lfplay_initialised = True
    return wp
