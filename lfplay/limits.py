"""Every size limit of lfplay, in one place, checked before anything is allocated.

A file from elsewhere (a manifest, a rig, a camera path, an image header, a video header,
``parameters.cfg``) can ask for any amount of work; each such number is checked here first,
and a number over its limit is an :class:`lfplay.Error` that names the value, the limit and
how to raise it::

    lightfield.json: atlas 13000x13000 px (169,000,000 pixels) exceeds the limit of
    100,000,000 pixels per image (set LFPLAY_MAX_IMAGE_PIXELS to raise it)

Each limit is read from its environment variable when it is checked (so a test or a shell
can raise one for one run), else its default below.
"""

from __future__ import annotations

import os

from lfplay.errors import Error

# name -> (default, what it counts: the unit used in messages)
DEFAULTS: dict[str, tuple[int, str]] = {
    "image_pixels": (100_000_000, "pixels per image"),  # one decoded image or atlas (header checked first)
    "cameras": (20_000, "cameras"),  # cameras of a rig, an asset or an import
    "frames": (100_000, "frames"),  # frames of an asset, or frames rendered by one `lfplay play`
    "file_bytes": (64 * 1024 * 1024, "bytes per text file"),  # JSON, CSV and .cfg files read whole
    "json_depth": (64, "levels of JSON nesting"),
    "trace_samples": (500_000, "head-trace samples"),
    "keyframes": (50_000, "camera-path keyframes"),  # each becomes a Pose (tens of microseconds)
    "output_pixels": (4096 * 4096, "output pixels per frame"),  # --size of play, eval and view (per eye)
    "json_values": (4_000_000, "JSON values per file"),  # counted from the text before it is parsed
    "video_packets": (1_000_000, "video packets"),  # a video stream's packet index (also bounded by its frames)
}


def env_name(name: str) -> str:
    """The environment variable that raises limit ``name`` (``LFPLAY_MAX_IMAGE_PIXELS``, ...)."""
    return f"LFPLAY_MAX_{name.upper()}"


def limit(name: str) -> int:
    """The current value of limit ``name``: its environment variable, else the default."""
    default, _ = DEFAULTS[name]
    var = env_name(name)
    raw = os.environ.get(var)
    if raw is None or not raw.strip():
        return default
    try:
        v = int(raw.strip().replace("_", ""))
    except ValueError:
        raise Error(f"{var}: expected a positive integer, got {raw!r}") from None
    if v <= 0:
        raise Error(f"{var}: expected a positive integer, got {raw!r}")
    return v


def check(name: str, value, what: str) -> int:
    """``value`` (a count) if it is within limit ``name``, else an Error naming ``what``.

    Args:
        name: a key of ``DEFAULTS``.
        value: the count asked for (int or float; floats such as duration x fps are fine).
        what: the file, field or option the count comes from, and what it is.
    """
    lim = limit(name)
    if not value <= lim:  # also catches NaN
        unit = DEFAULTS[name][1]
        shown = f"{value:,.0f}" if isinstance(value, (int, float)) and abs(value) < 1e30 else f"{value:g}"
        raise Error(f"{what}: {shown} exceeds the limit of {lim:,} {unit} (set {env_name(name)} to raise it)")
    return int(value)


def check_pixels(width, height, what: str) -> int:
    """An image of ``width`` x ``height`` within the ``image_pixels`` limit."""
    n = int(width) * int(height)
    lim = limit("image_pixels")
    if n > lim:
        raise Error(f"{what}: {int(width)}x{int(height)} px ({n:,} pixels) exceeds the limit of {lim:,} pixels per "
                    f"image (set {env_name('image_pixels')} to raise it)")
    return n
