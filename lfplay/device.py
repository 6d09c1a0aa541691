"""Which Warp device runs the kernels: ``"cpu"`` (the default), ``"cuda"`` / ``"cuda:N"``,
or ``"auto"`` (the first CUDA device Warp finds, else the CPU).

Capture (the path tracer) and playback (the light-field kernels) both take a ``device``
argument and resolve it here, so a bad name fails before any work with one message.
"""

from __future__ import annotations

import re

from lfplay.errors import Error

DEFAULT_DEVICE = "cpu"
CHOICES = ("cpu", "cuda", "cuda:N", "auto")

_WP = None


def _warp():
    """Warp, initialised once and quietly (``lfplay.warp_init``)."""
    global _WP
    if _WP is None:
        from lfplay import warp_init

        _WP = warp_init.init()
    return _WP


def cuda_count() -> int:
    """CUDA devices Warp can use on this machine (0 without a GPU or a CUDA driver)."""
    wp = _warp()
    try:
        return int(wp.get_cuda_device_count()) if wp.is_cuda_available() else 0
    except Exception:  # noqa: BLE001 - a driver that fails to answer is no GPU
        return 0


def resolve(device=None, what: str = "device") -> str:
    """A Warp device name for a user's choice; raises :class:`lfplay.Error` naming the value.

    ``None`` and ``"cpu"`` give ``"cpu"``; ``"cuda"`` the first GPU; ``"cuda:N"`` GPU N;
    ``"auto"`` the first GPU where Warp finds one, else ``"cpu"``.
    """
    if device is None:
        return DEFAULT_DEVICE
    if not isinstance(device, str):
        raise Error(f"{what}: expected one of {', '.join(CHOICES)}, got {device!r}")
    name = device.strip().lower()
    if name == "cpu":
        return "cpu"
    if name == "auto":
        return "cuda:0" if cuda_count() > 0 else "cpu"
    m = re.fullmatch(r"cuda(?::(\d+))?", name)
    if not m:
        raise Error(f"{what}: expected one of {', '.join(CHOICES)}, got {device!r}")
    n = cuda_count()
    idx = int(m.group(1) or 0)
    if n == 0:
        raise Error(f"{what} {device!r}: Warp finds no CUDA device on this machine (no GPU or no CUDA driver); "
                    f"use 'cpu' or 'auto'")
    if idx >= n:
        raise Error(f"{what} {device!r}: this machine has {n} CUDA device{'s' if n != 1 else ''} (cuda:0"
                    f"{f' to cuda:{n - 1}' if n > 1 else ''})")
    return f"cuda:{idx}"


def is_cpu(device: str) -> bool:
    return str(device) == "cpu"
