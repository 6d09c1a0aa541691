"""One place for input checks: numbers, vectors, sizes, JSON fields and JSON files.

Every check raises :class:`lfplay.Error` with a message that names the value (``name``, or
``where.key`` for a field of a JSON object) and says what was expected, for example
``rig (planar).nx: expected a positive integer, got 0``. Rig builders, the asset reader,
the importers, the player and the CLI all check through these functions, so one kind of
mistake reads the same wherever it is made.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from pathlib import Path

import numpy as np

from lfplay import limits
from lfplay.errors import Error

_MISSING = object()
_REALS = (int, float, np.integer, np.floating)


def _is_real(v) -> bool:
    return isinstance(v, _REALS) and not isinstance(v, (bool, np.bool_))


def number(v, name: str, *, lo=None, hi=None, lo_open: bool = False, positive: bool = False) -> float:
    """A finite real number (not a bool, not a string), optionally bounded.

    Args:
        v: the value to check.
        name: what to call it in the message (an argument, a field, a CLI option).
        lo, hi: inclusive bounds (``lo_open``: lo itself excluded); ``positive``: > 0.
    """
    if not _is_real(v):
        raise Error(f"{name}: expected a number, got {v!r}")
    try:
        f = float(v)
    except OverflowError:
        raise Error(f"{name}: expected a finite number, got {v!r}") from None
    if not math.isfinite(f):
        raise Error(f"{name}: expected a finite number, got {v!r}")
    if positive and f <= 0:
        raise Error(f"{name}: expected a positive finite number, got {v!r}")
    if lo is not None and (f < lo or (lo_open and f <= lo)):
        raise Error(f"{name}: expected a value {'>' if lo_open else '>='} {lo}, got {v!r}")
    if hi is not None and f > hi:
        raise Error(f"{name}: expected a value <= {hi}, got {v!r}")
    return f


def integer(v, name: str, *, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (not a bool, not a float), optionally bounded (inclusive)."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise Error(f"{name}: expected an integer, got {v!r}")
    i = int(v)
    if lo is not None and i < lo:
        raise Error(f"{name}: expected {'a positive integer' if lo == 1 else f'an integer >= {lo}'}, got {v!r}")
    if hi is not None and i > hi:
        raise Error(f"{name}: expected an integer <= {hi}, got {v!r}")
    return i


def size(v, name: str, limit: int = 16384) -> int:
    """An image side in pixels: a positive integer up to ``limit``."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not 0 < v <= limit:
        raise Error(f"{name}: expected a positive integer up to {limit}, got {v!r}")
    return int(v)


def vector(v, name: str, n: int) -> np.ndarray:
    """A list of ``n`` finite numbers -> (n,) float64."""
    if not isinstance(v, (list, tuple, np.ndarray)) or len(v) != n or not all(_is_real(x) for x in v):
        raise Error(f"{name}: expected a list of {n} numbers, got {v!r}")
    a = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise Error(f"{name}: expected {n} finite numbers, got {v!r}")
    return a


def pair(v, name: str, *, integer: bool = False) -> tuple:
    """A positive number or a pair of them -> (a, b) (ints when ``integer``)."""
    if _is_real(v):
        v = [v, v]
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise Error(f"{name}: expected a number or a pair of numbers, got {v!r}")
    out = []
    for x in v:
        if not _is_real(x) or not math.isfinite(float(x)) or x <= 0:
            raise Error(f"{name}: expected positive finite numbers, got {v!r}")
        if integer and int(x) != x:
            raise Error(f"{name}: expected integers, got {v!r}")
        out.append(int(x) if integer else float(x))
    return tuple(out)


# ------------------------------------------------------------------------ JSON fields
def obj(d, where: str) -> dict:
    """``d`` itself must be a JSON object."""
    if not isinstance(d, dict):
        raise Error(f"{where}: expected a JSON object, got {type(d).__name__}")
    return d


def get(d: dict, key: str, where: str, default=_MISSING):
    """``d[key]``, or ``default`` when given and the key is absent; else a 'missing field' error."""
    obj(d, where)
    if key not in d:
        if default is _MISSING:
            raise Error(f"{where}: missing field {key!r}")
        return default
    return d[key]


def typed(d: dict, key: str, types, where: str, default=_MISSING):
    """A field of a JSON type (``str``, ``list``, ``dict``, a tuple of them)."""
    v = get(d, key, where, default)
    if v is default and default is not _MISSING:
        return v
    if isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,)) or not isinstance(v, types):
        tn = types.__name__ if isinstance(types, type) else "/".join(t.__name__ for t in types)
        raise Error(f"{where}.{key}: expected {tn}, got {type(v).__name__}")
    return v


def number_field(d: dict, key: str, where: str, default=_MISSING, **bounds):
    """A numeric field (``default``, unchecked, when absent); see :func:`number` for the bounds."""
    if default is not _MISSING and key not in obj(d, where):
        return default
    return number(get(d, key, where), f"{where}.{key}", **bounds)


def int_field(d: dict, key: str, where: str, default=_MISSING, **bounds):
    """An integer field (``default``, unchecked, when absent); see :func:`integer` for the bounds."""
    if default is not _MISSING and key not in obj(d, where):
        return default
    return integer(get(d, key, where), f"{where}.{key}", **bounds)


def vector_field(d: dict, key: str, n: int, where: str, default=_MISSING) -> np.ndarray:
    """A field of ``n`` finite numbers -> (n,) float64 (``default`` converted when absent)."""
    if default is not _MISSING and key not in obj(d, where):
        return np.asarray(default, dtype=np.float64)
    return vector(get(d, key, where), f"{where}.{key}", n)


def pair_field(d: dict, key: str, where: str, default=_MISSING, integer: bool = False) -> tuple:
    """A positive number or a pair of them (``default`` checked the same way when absent)."""
    return pair(get(d, key, where, default), f"{where}.{key}", integer=integer)


def choice(v, name: str, options) -> str:
    """One of ``options``."""
    if v not in tuple(options):
        raise Error(f"{name}: expected one of {list(options)}, got {v!r}")
    return v


# --------------------------------------------------------------------- names from files
def file_name(v, where: str) -> str:
    """A name from a file that will become one path component (a reference view's name, a
    camera's name): a non-empty string without ``/``, ``\\``, NUL or control characters, not
    ``.`` or ``..``, at most 200 characters."""
    if not isinstance(v, str) or not v:
        raise Error(f"{where}: expected a non-empty name, got {v!r}")
    if v in (".", "..") or len(v) > 200 or any(ch in "/\\" or ord(ch) < 32 for ch in v):
        raise Error(f"{where}: {v[:60]!r} is not a plain name (no '/', '\\', '..', control characters; "
                    "at most 200 characters)")
    return v


def relative_path(v, where: str) -> str:
    """A file path from a file that must stay inside its folder: a relative path of plain
    components (no absolute path, no ``..``, no NUL or control characters)."""
    if not isinstance(v, str) or not v:
        raise Error(f"{where}: expected a relative file path, got {v!r}")
    if any(ord(ch) < 32 for ch in v) or "\\" in v:
        raise Error(f"{where}: path {v[:60]!r} holds a control character or a backslash")
    parts = v.split("/")
    if v.startswith("/") or Path(v).is_absolute() or ".." in parts:
        raise Error(f"{where}: path {v!r} escapes its folder (expected a relative path without '..')")
    parts = [q for q in parts if q not in ("", ".")]
    if not parts:
        raise Error(f"{where}: expected a relative file path, got {v!r}")
    return "/".join(parts)


# ------------------------------------------------------------------------- JSON files
def parse_json(text: str, where: str):
    """Parse JSON text; malformed text, or text nested deeper than the ``json_depth`` limit
    (``lfplay.limits``), is an Error naming ``where``."""
    if not text.strip():
        raise Error(f"{where}: empty file, expected JSON")
    count_json_values(text, where)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise Error(f"{where}: invalid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    except RecursionError:
        lim = limits.limit("json_depth")
        raise Error(f"{where}: JSON nested deeper than the limit of {lim} levels (set "
                    f"{limits.env_name('json_depth')} to raise it)") from None
    depth = json_depth(data, limits.limit("json_depth") + 1)
    if depth > limits.limit("json_depth"):
        lim = limits.limit("json_depth")
        raise Error(f"{where}: JSON nested deeper than the limit of {lim} levels (set "
                    f"{limits.env_name('json_depth')} to raise it)")
    return data


def count_json_values(text: str, where: str) -> int:
    """An upper bound on the values (array elements and object members) of JSON ``text``, counted
    from its separators before it is parsed; over the ``json_values`` limit it is an Error (naming
    the array with the most elements where that is quick to find), so no array of millions of
    elements is ever built."""
    n = text.count(",") + 1
    lim = limits.limit("json_values")
    if n > lim:
        field = _largest_array(text)
        hint = f", {field[1]:,} of them in {field[0]}" if field else ""
        raise Error(f"{where}: about {n:,} JSON values{hint}: more than the limit of {lim:,} "
                    f"{limits.DEFAULTS['json_values'][1]} (set {limits.env_name('json_values')} to raise it)")
    return n


_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"(\s*:)?|[\[\]{}]')


def _largest_array(text: str, most_tokens: int = 200_000):
    """(the field path, its element count) of the array with the most direct elements, or None
    when the text has too many strings and brackets to find it quickly."""
    if text.count('"') // 2 + text.count("[") + text.count("{") > most_tokens:
        return None
    stack, key, best = [], "", None  # stack: [path, start, commas in child arrays]
    for m in _TOKENS.finditer(text):
        tok = m.group(0)
        if m.group(1):
            key = tok[1:tok.rindex('"')]
        elif tok in "[{":
            parent = stack[-1][0] if stack else None
            path = (f"{parent}.{key}" if parent else key) if key else (f"{parent}[]" if parent is not None else "")
            stack.append([path, m.end(), 0])
            key = ""
        elif tok in "]}" and stack:
            path, begin, inner = stack.pop()
            total = text.count(",", begin, m.start())
            if tok == "]" and (best is None or total - inner + 1 > best[1]):
                best = (path or "the top-level array", total - inner + 1)
            if stack:
                stack[-1][2] += total + 1
            key = ""
    return best


def json_depth(data, stop: int) -> int:
    """Nesting depth of parsed JSON (0 for a scalar), counted without recursion up to ``stop``."""
    deepest = 0
    todo = [(data, 0)]
    while todo:
        node, d = todo.pop()
        if isinstance(node, (dict, list)):
            d += 1
            if d > deepest:
                deepest = d
                if d >= stop:
                    return d
            todo.extend((v, d) for v in (node.values() if isinstance(node, dict) else node))
    return deepest


def read_text(path, what: str | None = None, *, kind: str = "text") -> str:
    """A UTF-8 text file read whole, once its size is checked against the ``file_bytes`` limit.

    Args:
        path: the file.
        what: how to name it in messages (default: the path).
        kind: what the file should be, for messages ("JSON", "CSV", ...).
    """
    p = Path(path)
    where = what or str(p)
    try:
        with open(p, "rb") as f:
            st = os.fstat(f.fileno())
            if stat.S_ISDIR(st.st_mode):
                raise Error(f"{where}: is a folder, expected a {kind} file")
            if stat.S_ISREG(st.st_mode):
                limits.check("file_bytes", st.st_size, f"{where}: file size")
            data = f.read(limits.limit("file_bytes") + 1)
    except Error:
        raise
    except FileNotFoundError:
        raise Error(f"{where}: not found") from None
    except IsADirectoryError:
        raise Error(f"{where}: is a folder, expected a {kind} file") from None
    except (OSError, ValueError) as e:
        raise Error(f"{where}: cannot read ({e.strerror or e})") from None
    limits.check("file_bytes", len(data), f"{where}: file size")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise Error(f"{where}: not UTF-8 text, expected {kind}") from None


def read_json(path, what: str | None = None):
    """Read and parse a JSON file, with one message per failure (missing, unreadable, malformed).

    Args:
        path: the file.
        what: how to name it in messages (default: the path).
    """
    where = what or str(Path(path))
    return parse_json(read_text(path, where, kind="JSON"), where)


def probes_field(pr, w: str, frames: int) -> None:
    """The manifest's ``probes`` object (``lfplay.probe_format``): its format and layout enums, its
    positions (finite [x, y, z], within the ``cameras`` limit), ``frames`` 1 or the asset's,
    the grid's shape and bounds, and the types of its file entries."""
    obj(pr, w)
    choice(typed(pr, "format", str, w), f"{w}.format", ("lfplay.probes",))
    layout = choice(typed(pr, "layout", str, w), f"{w}.layout", ("grid", "points"))
    pos = typed(pr, "positions", list, w)
    if not pos:
        raise Error(f"{w}.positions: expected at least one [x, y, z] point")
    limits.check("cameras", len(pos), f"{w}.positions: probe count")
    for i, q in enumerate(pos):
        vector(q, f"{w}.positions[{i}]", 3)
    n = int_field(pr, "frames", w, lo=1)
    if n not in (1, frames):
        raise Error(f"{w}.frames: expected 1 or the asset's {frames} frames, got {n}")
    if layout == "grid":
        gr = typed(pr, "grid", dict, w)
        shape = typed(gr, "shape", list, f"{w}.grid")
        if len(shape) != 3 or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in shape) \
                or math.prod(shape) != len(pos):
            raise Error(f"{w}.grid.shape: expected 3 positive integers with product {len(pos)}, got {shape!r}")
        vector_field(gr, "min", 3, f"{w}.grid")
        vector_field(gr, "max", 3, f"{w}.grid")
    typed(typed(pr, "sh", dict, w), "file", str, f"{w}.sh")
    for key in ("valid", "sun", "equirect"):
        if pr.get(key) is not None:
            typed(pr, key, dict, w)
    sun = pr.get("sun")
    if sun is not None:
        vector_field(sun, "direction", 3, f"{w}.sun")
        vector_field(sun, "irradiance", 3, f"{w}.sun")
    if pr.get("spp") is not None:
        int_field(pr, "spp", w, lo=1)


FOCUS_METHODS = ("cross-validation",)
FOCUS_CANDIDATES = 4096  # at most this many [distance, psnr_db] pairs in a manifest's focus record


def focus_field(fr, w: str, focus_distance=None) -> None:
    """The manifest's ``focus`` record (``lfplay.playback.focus``): ``distance`` a positive
    finite number (equal to the top-level ``focus_distance`` where both are given), ``method``
    one of FOCUS_METHODS, ``range`` the distances searched (:func:`distance_range`),
    ``psnr_db`` a finite number in dB, ``cameras`` a list of names, ``candidates`` a list of
    [distance > 0, psnr_db] pairs (optional)."""
    obj(fr, w)
    d = number_field(fr, "distance", w, positive=True)
    choice(typed(fr, "method", str, w), f"{w}.method", FOCUS_METHODS)
    distance_range(get(fr, "range", w), f"{w}.range")
    number_field(fr, "psnr_db", w, lo=-1000.0, hi=1000.0)
    for n in typed(fr, "cameras", list, w, default=[]):
        if not isinstance(n, str):
            raise Error(f"{w}.cameras: expected camera names, got {n!r}")
    cand = typed(fr, "candidates", list, w, default=[])
    if len(cand) > FOCUS_CANDIDATES:
        raise Error(f"{w}.candidates: {len(cand)} entries, more than {FOCUS_CANDIDATES}")
    for i, c in enumerate(cand):
        if not isinstance(c, list) or len(c) != 2:
            raise Error(f"{w}.candidates[{i}]: expected [distance, psnr_db], got {c!r}")
        number(c[0], f"{w}.candidates[{i}][0]", positive=True)
        number(c[1], f"{w}.candidates[{i}][1]", lo=-1000.0, hi=1000.0)
    if focus_distance is not None and abs(float(focus_distance) - d) > 1e-9 * d:
        raise Error(f"{w}.distance: {d!r} differs from focus_distance {focus_distance!r}")


def depth_aperture_field(rec, w: str) -> None:
    """The manifest's ``depth_aperture`` record (``lfplay.playback.crossval``): ``radius`` (in
    camera spacings) a positive finite number, ``exponent`` a finite number >= 0, ``method``
    one of FOCUS_METHODS, ``cameras`` a list of names (optional), ``pixels`` a count >= 0
    (optional), ``scores`` a list of finite numbers >= 0 (optional)."""
    obj(rec, w)
    number_field(rec, "radius", w, positive=True)
    number_field(rec, "exponent", w, lo=0.0, hi=1.0e6)
    choice(typed(rec, "method", str, w), f"{w}.method", FOCUS_METHODS)
    for n in typed(rec, "cameras", list, w, default=[]):
        if not isinstance(n, str):
            raise Error(f"{w}.cameras: expected camera names, got {n!r}")
    px = rec.get("pixels", 0)
    if isinstance(px, bool) or not isinstance(px, int) or px < 0:
        raise Error(f"{w}.pixels: expected a count of pixels (an integer >= 0), got {px!r}")
    for i, v in enumerate(typed(rec, "scores", list, w, default=[])):
        number(v, f"{w}.scores[{i}]", lo=0.0)


def noise_sigma_field(v, w: str) -> float:
    """The manifest's ``noise_sigma`` (``lfplay.playback.noise.estimate_sigma`` of the capture's
    colour, stored by ``lfplay.playback.player.tune_focus``): a finite number in [0, 1]."""
    return number(v, w, lo=0.0, hi=1.0)


def distance_range(r, w: str) -> tuple[float, float]:
    """[near, far]: two positive finite distances, near < far (a manifest's ``focus_range``)."""
    if not isinstance(r, list) or len(r) != 2:
        raise Error(f"{w}: expected [near, far], got {r!r}")
    near = number(r[0], f"{w}[0]", positive=True)
    far = number(r[1], f"{w}[1]", positive=True)
    if not near < far:
        raise Error(f"{w}: expected near < far, got {r!r}")
    return near, far
