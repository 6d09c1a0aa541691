"""Replace a folder atomically: the finished temporary folder swaps places with the old one."""

from __future__ import annotations

import glob
import os
import shutil
import time
from pathlib import Path


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(str(a)), at_fdcwd, os.fsencode(str(b)), rename_exchange) == 0


def commit_folder(tmp: Path, out: Path) -> None:
    """Move a finished folder (or file) into place, replacing ``out``.

    Where the system can swap two paths atomically the previous asset is replaced in one
    step, so a reader (or a kill at any moment) sees either the old asset or the new one.
    Elsewhere the old one is renamed aside first, leaving a gap of one rename.

    Only what is lfplay's own is replaced (``lfplay.asset.outputs.guard_replace``): anything
    else at ``out`` is an Error unless permitted (``--force``).
    """
    from lfplay.asset.outputs import guard_replace

    out = guard_replace(out)  # the real target: the path judged is the path replaced
    if out.exists() and _exchange(tmp, out):
        _discard(tmp, out)
        return
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}-{time.monotonic_ns()}")
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        _discard(old, out)


def _discard(old: Path, out: Path) -> None:
    """Delete the previous version ``old`` of ``out``, unless a reader still has it open
    (``lfplay.asset.files.AssetDir`` holds a shared lock on the folder it reads): then it is
    set aside as ``.NAME.old-*`` beside ``out`` and deleted by a later write once unused."""
    if old.is_symlink() or not old.is_dir():
        old.unlink(missing_ok=True)  # a link (--force) goes, never what it points to
    elif in_use(old):
        os.replace(old, out.with_name(f".{out.name}.old-{os.getpid()}-{time.monotonic_ns()}"))
    else:
        shutil.rmtree(old, ignore_errors=True)
    for p in out.parent.glob(f".{glob.escape(out.name)}.old-*"):
        if p.is_dir() and not p.is_symlink() and not in_use(p):
            shutil.rmtree(p, ignore_errors=True)


def in_use(folder: Path) -> bool:
    """True when a reader holds ``folder`` open (a shared lock on it, see ``AssetDir``)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no reader locks to honour
        return False
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)