"""Render settings: what a view is focused by and how it blends, as one checked value.

``RenderSettings`` is what ``Player.render``, ``Player.render_eyes``, ``Session`` and the
viewer pass along together: the focus (depth-based, the default focus plane, or a plane
distance), the virtual aperture (radius and exponent of the weight (alpha - |x - c|)^s,
Cordingley 2017, section 7.4), the depth search (iterations, march or the seed's bisection,
occlusion handling; section 7.6) and the depth-mode resampling filter. The output size,
field of view and time belong to the request, not here.

A value is checked when it is made, so a bad setting raises ``lfplay.Error`` naming the
field before any decode or kernel; ``None`` for the aperture means "the default for this
capture" (``Player.render`` documents which).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

import lfplay.validate as V
from lfplay.errors import Error

# default aperture radius in camera spacings, and exponent (the weight (alpha - |x - c|)^s of
# Cordingley 2017, section 7.4)
DEFAULT_APERTURE = 1.5  # camera spacings: focus-plane modes, and depth mode's first candidate
DEFAULT_EXPONENT = 4.0

FOCUS_MODES = ("depth", "plane")
SEARCHES = ("march", "bisect")
RESAMPLE = ("auto", "bilinear", "bicubic")
# depth-search iterations: half a disparity march, half bisection. 16 march steps keep the march
# from stepping over thin surfaces across depth ranges of 1:50 to 1:200 (near : far), where 8
# steps do; benchmarks/README.md, "Depth-search steps", compares them
DEFAULT_ITERATIONS = 32
MAX_ITERATIONS = 64


def check_iterations(it) -> int:
    """A depth-search iteration budget: an integer from 1 to ``MAX_ITERATIONS``."""
    if isinstance(it, (bool, np.bool_)) or not isinstance(it, (int, np.integer)) or not 1 <= it <= MAX_ITERATIONS:
        raise Error(f"iterations: expected an integer from 1 to {MAX_ITERATIONS}, got {it!r}")
    return int(it)


def check_search(method) -> str:
    """A depth-search method: one of ``SEARCHES``."""
    if method not in SEARCHES:
        raise Error(f"search: expected 'march' or 'bisect', got {method!r}")
    return method


class _Default:
    """The value of a keyword that was not given (``RenderSettings.of`` keeps that field)."""

    def __repr__(self) -> str:
        return "DEFAULT"


DEFAULT = _Default()


@dataclass(frozen=True)
class RenderSettings:
    """How a view is focused and blended.

    Attributes:
        focus: "depth" (depth-based focusing), "plane" (the asset's default focus distance)
            or a focus-plane distance in world units from the rig surface (> 0).
        aperture_radius: virtual aperture radius in world units on the rig surface (> 0), or
            None for the capture's default.
        aperture_exponent: exponent s of the aperture weight (0 to 1e4), or None for the default.
        iterations: depth-search iterations (1 to 64).
        search: "march" (first surface crossing, then bisection) or "bisect" (the seed's).
        occlusion: leave out cameras whose own depth shows an occluder.
        resample: the depth-mode filter where a camera's footprint is clean: "bicubic"
            (Catmull-Rom), "bilinear", or "auto" (a weight between them from the capture's noise).
        coarse: on planar rigs, a depth-focused frame with no last frame to seed it searches in
            full only a quarter of its pixels and seeds the rest from them where they agree
            (``lfplay.playback.temporal.render_single``); False: every pixel in full.
    """

    focus: str | float = "depth"
    aperture_radius: float | None = None
    aperture_exponent: float | None = None
    iterations: int = DEFAULT_ITERATIONS
    search: str = "march"
    occlusion: bool = True
    resample: str = "auto"
    coarse: bool = True

    def __post_init__(self):
        f = self.focus
        if isinstance(f, str):
            if f not in FOCUS_MODES:
                raise Error(f"focus: expected 'depth', 'plane' or a distance, got {f!r}")
        else:
            f = V.number(f, "focus", lo=0.0, hi=1e12, lo_open=True)
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 - frozen dataclass
        set_("focus", f)
        if self.aperture_radius is not None:
            set_("aperture_radius", V.number(self.aperture_radius, "aperture_radius", lo=0.0, lo_open=True))
        if self.aperture_exponent is not None:
            set_("aperture_exponent", V.number(self.aperture_exponent, "aperture_exponent", lo=0.0, hi=1.0e4))
        set_("iterations", check_iterations(self.iterations))
        check_search(self.search)
        if not isinstance(self.occlusion, (bool, np.bool_, int, np.integer)):
            raise Error(f"occlusion: expected true or false, got {self.occlusion!r}")
        set_("occlusion", bool(self.occlusion))
        set_("resample", V.choice(self.resample, "resample", RESAMPLE))
        if not isinstance(self.coarse, (bool, np.bool_)):
            raise Error(f"coarse: expected true or false, got {self.coarse!r}")
        set_("coarse", bool(self.coarse))

    @property
    def depth(self) -> bool:
        """True for depth-based focusing."""
        return self.focus == "depth"

    def replace(self, **changes) -> "RenderSettings":
        """A copy with ``changes`` (checked as at construction); an unknown name is an error."""
        unknown = sorted(set(changes) - set(FIELDS))
        if unknown:
            raise Error(f"render settings: unknown setting {unknown[0]!r} (expected one of {', '.join(FIELDS)})")
        return dataclasses.replace(self, **changes)

    @classmethod
    def of(cls, settings: "RenderSettings | None" = None, **changes) -> "RenderSettings":
        """``settings`` (default: the defaults) with the ``changes`` that are given (not
        ``DEFAULT``); a change to None is checked like any other value (None is an aperture's
        "the capture's default" and an error elsewhere)."""
        if settings is not None and not isinstance(settings, cls):
            raise Error(f"settings: expected lfplay.RenderSettings, got {type(settings).__name__}")
        base = settings if settings is not None else cls()
        given = {k: v for k, v in changes.items() if v is not DEFAULT}
        return base.replace(**given) if given else base


FIELDS = tuple(f.name for f in dataclasses.fields(RenderSettings))
