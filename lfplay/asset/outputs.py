"""Outputs that cannot destroy anything: what ``--out`` may replace.

An output path may be replaced only when what is there is lfplay's own:

- nothing (the path does not exist) or an empty folder;
- an lfplay asset (a folder whose ``lightfield.json`` says ``"format": "lfplay.lightfield"``);
- a folder lfplay made and marked (``play``'s PNG frames folder holds ``MARK``);
- a video ``lfplay play`` wrote (its container metadata says so).

Anything else (a user's folder, a regular file) is refused unless the user forces it
(``--force``: :func:`permit`), and even then never the source of the same command or a
folder that contains it, nor ``/`` or a folder that contains the current folder.

The check runs twice: up front (:func:`check_output`, from the CLI, before any work) and at
the moment of the swap (:func:`guard_replace`, from ``commit_folder``), so library callers
of ``AssetWriter`` get the same protection.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

from lfplay.errors import Error

MARK = ".lfplay-output"  # marker file inside folders lfplay made (not assets)
VIDEO_TAG = "lfplay"  # the "encoder_app" metadata of the videos lfplay play writes
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".webm")  # the containers lfplay play writes
_permitted: list[Path] = []


def _resolve(p) -> Path:
    return Path(os.path.abspath(Path(p).expanduser()))


def what_is_there(path) -> str:
    """'absent', 'empty', 'asset', 'marked', 'video', 'folder' (anything else), 'file' or 'link'."""
    p = Path(path)
    if p.is_symlink():
        return "link"
    if not p.exists():
        return "absent"
    if p.is_dir():
        try:
            names = os.listdir(p)
        except OSError:
            return "folder"
        if not names:
            return "empty"
        if MARK in names:
            return "marked"
        m = p / "lightfield.json"
        if m.is_file() and not m.is_symlink():
            try:
                with open(m, "rb") as f:
                    head = f.read(1 << 20)
                doc = json.loads(head) if len(head) < (1 << 20) else None
            except (OSError, ValueError, RecursionError):
                doc = None
            if isinstance(doc, dict) and doc.get("format") == "lfplay.lightfield":
                return "asset"
            if doc is None and b'"lfplay.lightfield"' in head[:4096]:
                return "asset"  # a very large manifest: its format line comes first
        return "folder"
    if p.is_file() and _is_lfplay_video(p):
        return "video"
    return "file"


def _is_lfplay_video(p: Path) -> bool:
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        return False
    try:
        import av

        with av.open(str(p)) as c:
            return c.metadata.get("comment", "") == VIDEO_TAG or c.metadata.get("COMMENT", "") == VIDEO_TAG
    except (av.FFmpegError, OSError, ValueError):
        return False


REPLACEABLE = ("absent", "empty", "asset", "marked", "video")
_WHAT = {"folder": "a folder that is not an lfplay asset", "file": "a file lfplay did not write",
         "link": "a symbolic link"}


def _refuse_always(out: Path, sources, option: str) -> None:
    cwd = _resolve(os.getcwd())
    if out == Path(out.anchor) or out == cwd or out in cwd.parents:
        raise Error(f"{option} {out}: refusing to replace {'the root folder' if out == Path(out.anchor) else 'a folder that contains the current folder'}; "
                    "give a new folder name")
    for s in sources:
        if s is None:
            continue
        src = _resolve(s)
        real_src, real_out = Path(os.path.realpath(src)), Path(os.path.realpath(out))
        if src == out or out in src.parents or real_src == real_out or real_out in real_src.parents:
            raise Error(f"{option} {out}: refusing to replace {'the source' if src == out or real_src == real_out else 'a folder that contains the source'} "
                        f"{s} of this command; give another output path")


def check_output(out, *, sources=(), force: bool = False, option: str = "--out") -> Path:
    """Refuse (Error) an output path whose replacement could lose something; see the module doc.

    Args:
        out: the output path.
        sources: paths the same command reads (never replaced, nor a folder holding them).
        force: allow replacing what is not lfplay's (still never a source, ``/`` or the cwd).
        option: the option's name for messages.
    """
    if out is None or not str(out).strip():
        raise Error(f"{option}: expected a path, got {out!r}")
    if "\0" in str(out):
        raise Error(f"{option}: path {str(out)!r} holds a NUL byte")
    p = _resolve(out)
    _refuse_always(p, sources, option)
    there = what_is_there(p)
    if there not in REPLACEABLE and not force:
        raise Error(f"{option} {out}: exists and is {_WHAT[there]}; refusing to replace it "
                    "(choose a new path, or add --force to replace it)")
    return p


def guard_replace(out) -> None:
    """At the swap: refuse to replace what is not lfplay's unless :func:`permit` allows it."""
    p = _resolve(out)
    _refuse_always(p, (), "output")
    there = what_is_there(p)
    if there in REPLACEABLE or any(p == q for q in _permitted):
        return
    raise Error(f"{out}: exists and is {_WHAT[there]}; refusing to replace it (choose a new path, or pass "
                "--force / use lfplay.asset.outputs.permit to replace it)")


@contextlib.contextmanager
def permit(out):
    """Within the block, ``guard_replace(out)`` allows replacing whatever is at ``out`` (``--force``)."""
    p = _resolve(out)
    _permitted.append(p)
    try:
        yield p
    finally:
        _permitted.remove(p)


@contextlib.contextmanager
def output(out, *, sources=(), force: bool = False, option: str = "--out"):
    """``check_output`` now, and for the block the permission that ``force`` grants."""
    p = check_output(out, sources=sources, force=force, option=option)
    if force:
        with permit(p):
            yield p
    else:
        yield p
