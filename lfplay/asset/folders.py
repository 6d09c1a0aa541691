"""Replace a folder atomically: the finished temporary folder swaps places with the old one."""

from __future__ import annotations

import glob
import os
import re
import shutil
import time
from pathlib import Path


def temp_name(out: Path, tag: str = "writing") -> Path:
    """lfplay's own temporary name beside ``out``: ``.NAME.TAG-PID`` (this process's id).
    Only names of this shape, of processes that are gone, are ever cleaned (:func:`remove_stale`)."""
    out = Path(out)
    return out.with_name(f".{out.name}.{tag}-{os.getpid()}")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


def leftovers(out) -> list[Path]:
    """The temporary files and folders beside ``out`` that writers of ``out`` left when they were
    killed: lfplay's own names (``.NAME.writing-PID``, ``.STEM.writing-PIDSUFFIX``,
    ``.NAME.tmpPID``, ``.NAME.tmp-PID``) whose process is gone."""
    out = Path(out)
    name, stem, suffix = map(re.escape, (out.name, out.stem, out.suffix))
    pat = re.compile(rf"\.(?:{name}\.(?:writing-|tmp-?)(\d+)|{stem}\.writing-(\d+){suffix})")
    found = []
    try:
        names = os.listdir(out.parent)
    except OSError:
        return found
    for n in names:
        m = pat.fullmatch(n)
        if m and not _alive(int(m.group(1) or m.group(2))):
            found.append(out.parent / n)
    return sorted(found)


def remove_stale(out) -> None:
    """Remove :func:`leftovers` of ``out`` (never a symbolic link's target)."""
    for p in leftovers(out):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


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
    from lfplay.asset.outputs import guard_replace, real_target

    guard_replace(out)
    out = real_target(out)  # the path judged is the path replaced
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