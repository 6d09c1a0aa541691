"""lfplay's own temporary names beside an output, and the leftovers of killed writers.

A writer builds its output beside the target under a name of lfplay's (``.NAME.writing-PID``
and the like, with its process id) and renames it into place when done. A writer that was
killed leaves that name behind; :func:`leftovers` finds those whose process is gone (only
names of lfplay's shapes, never anything else), ``lfplay info`` lists them, and the next write
of the same output removes them (:func:`remove_stale`, from ``outputs.guard_replace``).
"""

from __future__ import annotations

import os
import re
import shutil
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

