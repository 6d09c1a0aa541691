"""What every ``lfplay`` command shares: errors, the argparse classes, option parsers, the
lazy loader of a command's library module and the checked call into it."""

from __future__ import annotations

import argparse
import importlib
import inspect
import math
import os
import sys

import lfplay.validate as V
from lfplay.errors import Error

PROG = "lfplay"
# optional packages -> the extra that installs them (pyproject.toml [project.optional-dependencies])
EXTRAS = {"viser": "viewer", "dask": "cluster", "distributed": "cluster"}
PATH_OPTIONS = ("out", "json", "save", "record_dir", "asset", "images", "src", "path", "rig", "probes", "blend")
DEVICE_HELP = "where the kernels run: cpu, cuda, cuda:N, or auto (a GPU where Warp finds one, else cpu)"
MAX_PIXELS_HELP = ("the most output pixels per frame (per eye with --stereo) --size may ask for "
                   "(default: $LFPLAY_MAX_OUTPUT_PIXELS, else 16,777,216)")


class UsageError(Exception):
    """Bad command-line usage (exit 2)."""


class Unavailable(Exception):
    """A command whose optional extra is not installed (exit 1); the message names the extra."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (``lfplay: error: ...``) instead of usage + exit."""

    def error(self, message):  # noqa: D401 - argparse API
        raise UsageError(f"{message} (see '{self.prog} --help')")


class Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default, except where there is none to show (None, False)."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


def lazy(module: str, name: str):
    """``module.name``, imported only when the command runs.

    ``module`` is lfplay's own: an ImportError inside it is a bug and propagates as it is (a
    missing optional extra is reported by :func:`extra_missing` where the CLI catches it)."""
    return getattr(importlib.import_module(module), name)


def extra_missing(e: ImportError) -> Unavailable | None:
    """For an ImportError of an optional extra's package (``EXTRAS``): the message that names the
    extra and its pip command; None for any other ImportError (a bug, to surface as one)."""
    top = (getattr(e, "name", None) or "").split(".")[0]
    if not isinstance(e, ModuleNotFoundError) or top not in EXTRAS:
        return None
    extra = EXTRAS[top]
    return Unavailable(f"this command needs the optional package {top!r}, which is not installed; install it "
                       f"with: pip install 'lfplay[{extra}]'")


def call(fn, *args, **kw):
    """``fn(*args, **kw)`` with the options left at None (not given) left out, so ``fn``'s own
    defaults apply. An option ``fn`` does not take is a TypeError (a bug in the CLI), never dropped."""
    kw = {k: v for k, v in kw.items() if v is not None}
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return fn(*args, **kw)
    params = sig.parameters.values()
    if not any(p.kind == p.VAR_KEYWORD for p in params):
        names = {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        unknown = sorted(set(kw) - names)
        if unknown:
            raise TypeError(f"{getattr(fn, '__qualname__', fn)}() takes no option {', '.join(map(repr, unknown))}")
    return fn(*args, **kw)


def expand_paths(a) -> None:
    """A path option that begins with ``~`` gets the home folder, as a shell would have given
    it had the word not been quoted (``--out '~'``, ``--out=~/x``)."""
    for name in PATH_OPTIONS:
        v = getattr(a, name, None)
        if isinstance(v, str) and v.startswith("~"):
            setattr(a, name, os.path.expanduser(v))


def parse_size(text: str, max_pixels=None, option: str = "--size") -> tuple[int, int]:
    """``"WxH"`` -> (width, height), each 1..16384, and ``W * H`` within ``max_pixels`` (default:
    the ``output_pixels`` limit of ``lfplay.limits``)."""
    from lfplay import limits

    s = str(text).lower().replace("*", "x")
    parts = s.split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise Error(f"{option}: expected WIDTHxHEIGHT such as 640x480, got {text!r}")
    w, h = (int(p) for p in parts)
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise Error(f"{option}: width and height must be 1..16384, got {text!r}")
    lim = limits.limit("output_pixels") if max_pixels is None else max_pixels
    if w * h > lim:
        raise Error(f"{option} {text}: {w * h:,} pixels per frame exceeds the limit of {lim:,} output pixels "
                    f"(raise it with --max-pixels N or {limits.env_name('output_pixels')})")
    return w, h


def max_pixels(a):
    """The ``--max-pixels`` of a command (a positive integer), or None for the default limit."""
    v = getattr(a, "max_pixels", None)
    return None if v is None else V.integer(v, "--max-pixels", lo=1)


def parse_focus(text: str, allow_all: bool = False):
    """``depth`` | ``plane`` | a positive distance (| ``all`` for eval)."""
    s = str(text).strip().lower()
    if s in ("depth", "plane") or (allow_all and s == "all"):
        return s
    try:
        f = float(s)
    except ValueError:
        f = math.nan
    if not (math.isfinite(f) and f > 0):
        extra = ", 'all'" if allow_all else ""
        raise Error(f"--focus: expected 'depth', 'plane'{extra} or a positive distance, got {text!r}")
    return f


def parse_device(text):
    """--device: 'cpu', 'cuda', 'cuda:N' or 'auto' -> a Warp device name (lfplay.Error: exit 2)."""
    from lfplay.device import resolve

    return resolve(text, "--device")


def positive(name: str, v):
    """None, or a positive finite number (a CLI option; argparse already made it int or float)."""
    return None if v is None else V.number(v, name, positive=True)


def output(a, sources=(), option="--out", value=None):
    """The output of a command (``--out`` unless named), checked before any work
    (``lfplay.asset.outputs``): a context manager yielding the real path to write. It may
    replace only lfplay's own output unless ``--force``, and never lie on, around or inside a
    source of the command."""
    from lfplay.asset.outputs import output as checked

    return checked(a.out if value is None else value, sources=[s for s in sources if s], option=option,
                   force=bool(getattr(a, "force", False)))


def err(msg: str) -> None:
    print(f"{PROG}: error: {msg}".replace("\n", " "), file=sys.stderr)
