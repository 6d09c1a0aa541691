"""Outputs that cannot destroy anything: what ``--out`` may replace.

An output path may be replaced only when what is there is lfplay's own:

- nothing (the path does not exist) or an empty folder;
- an lfplay asset (a folder whose ``lightfield.json`` says ``"format": "lfplay.lightfield"``);
- a folder lfplay made and marked (``play``'s PNG frames folder holds ``MARK``);
- a video ``lfplay play`` wrote (its container metadata says so);
- a JSON file ``lfplay eval --json`` wrote (it begins with ``JSON_TAG``).

The path judged is the one the system will write (:func:`real_target`: symbolic links and
``..`` in the folder part resolved first), and the command writes that same path.

A symbolic link is never replaced. Anything else (a user's folder, a regular file) is
refused unless the user forces it
(``--force``: :func:`permit`), and even then never a source of the same command, a folder
that contains one or a path inside one, nor ``/`` or a folder that contains the current
folder, nor anything inside an lfplay asset.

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
JSON_TAG = b'{"format": "lfplay.eval"'  # how the JSON files lfplay writes begin
_permitted: list[Path] = []


def real_target(p) -> Path:
    """The path the system will write for ``p``: the real path (symbolic links and ``..``
    resolved, as the kernel resolves them) of its parent folder, joined with its last name.

    The last name itself is not followed: a symbolic link there is judged as a link. ``~`` is
    not expanded (the CLI expands it where a shell would have)."""
    s = os.fspath(p)
    if not os.path.isabs(s):
        s = os.path.join(os.getcwd(), s)
    s = s.rstrip("/") or "/"
    head, name = os.path.split(s)
    if name in ("", ".", ".."):
        return Path(os.path.realpath(s))
    return Path(os.path.realpath(head)) / name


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
    if p.is_file() and (_is_lfplay_video(p) or _is_lfplay_json(p)):
        return "video" if p.suffix.lower() in VIDEO_SUFFIXES else "marked"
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


def _is_lfplay_json(p: Path) -> bool:
    """A JSON file that lfplay wrote (``lfplay eval --json``): it begins with JSON_TAG."""
    if p.suffix.lower() != ".json":
        return False
    try:
        with open(p, "rb") as f:
            return f.read(len(JSON_TAG)) == JSON_TAG
    except OSError:
        return False


REPLACEABLE = ("absent", "empty", "asset", "marked", "video")
_WHAT = {"folder": "a folder that is not an lfplay asset", "file": "a file lfplay did not write",
         "link": "a symbolic link"}


def _real(p) -> Path:
    return Path(os.path.realpath(os.path.abspath(os.fspath(p))))


def _overlap(out: Path, src: Path) -> str | None:
    """How ``out`` (a real target) and a source ``src`` (a real path) meet, or None."""
    if out == src:
        return "the source"
    if out in src.parents:
        return "a folder that contains the source"
    if src in out.parents:
        return "a path inside the source"
    return None


def _refuse_always(out: Path, sources, option: str) -> None:
    cwd = _real(os.getcwd())
    if out == Path(out.anchor) or out == cwd or out in cwd.parents:
        raise Error(f"{option} {out}: refusing to replace {'the root folder' if out == Path(out.anchor) else 'a folder that contains the current folder'}; "
                    "give a new folder name")
    real_out = _real(out)  # the last name followed too: a link to the source is the source
    for s in sources:
        if s is None:
            continue
        src = _real(s)
        how = _overlap(out, src) or _overlap(real_out, src)
        if how:
            raise Error(f"{option} {out}: refusing to write {how} {s} of this command (nothing may be written "
                        "onto, around or inside what the command reads); give another output path")


def inside_asset(p: Path) -> Path | None:
    """The lfplay asset folder that holds ``p`` (a real path), if any."""
    for q in p.parents:
        if what_is_there(q) == "asset":
            return q
    return None


def check_output(out, *, sources=(), force: bool = False, option: str = "--out") -> Path:
    """Refuse (Error) an output path whose replacement could lose something; see the module doc.

    Args:
        out: the output path.
        sources: paths the same command reads: the output may not be one of them, hold one,
            or lie inside one, with or without ``force``.
        force: allow replacing what is not lfplay's (still never a source, ``/``, the cwd or
            anything inside an lfplay asset).
        option: the option's name for messages.

    Returns:
        The real target (:func:`real_target`): the path to write, judged as the system resolves it.
    """
    if out is None or not str(out).strip():
        raise Error(f"{option}: expected a path, got {out!r}")
    if "\0" in str(out):
        raise Error(f"{option}: path {str(out)!r} holds a NUL byte")
    p = real_target(out)
    _refuse_always(p, sources, option)
    there = what_is_there(p)
    if there == "link":
        raise Error(f"{option} {out}: is a symbolic link; refusing to replace it, even with --force (give the "
                    "path it points to, or a new one)")
    if there not in REPLACEABLE:
        if not force:
            raise Error(f"{option} {out}: exists and is {_WHAT[there]}; refusing to replace it "
                        "(choose a new path, or add --force to replace it)")
        _refuse_inside_asset(p, there, option, out)
    return p


def _refuse_inside_asset(p: Path, there: str, option: str, shown) -> None:
    holder = inside_asset(p)
    if holder is not None:
        raise Error(f"{option} {shown}: exists inside the lfplay asset {holder} and is {_WHAT[there]}; refusing to "
                    "replace a part of an asset, even with --force (choose a path outside it)")


def guard_replace(out) -> Path:
    """At the swap: refuse to replace what is not lfplay's unless :func:`permit` allows it.

    Judges the real target (:func:`real_target`), and removes the leftovers of earlier writers
    of the same output that were killed before they finished (:func:`remove_stale`).
    Returns the real target: the path judged, the one to replace."""
    p = real_target(out)
    _refuse_always(p, (), "output")
    there = what_is_there(p)
    if there == "link":
        raise Error(f"{out}: is a symbolic link; refusing to replace it (give the path it points to, or a new one)")
    if there not in REPLACEABLE:
        if not any(p == q for q in _permitted):
            raise Error(f"{out}: exists and is {_WHAT[there]}; refusing to replace it (choose a new path, or pass "
                        "--force / use lfplay.asset.outputs.permit to replace it)")
        _refuse_inside_asset(p, there, "output", out)
    from lfplay.asset.temps import remove_stale

    remove_stale(p)
    return p


@contextlib.contextmanager
def permit(out):
    """Within the block, ``guard_replace(out)`` allows replacing whatever is at ``out`` (``--force``)."""
    p = real_target(out)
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
