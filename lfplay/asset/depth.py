"""The one "no surface" rule for z-depth, used by every importer, ``lfplay pack``, the asset
writer and reader and the kernels' upload.

A depth texel means "nothing there" (sky, background, missing data) when it is 0, negative,
NaN, +-Inf, or at least :data:`SKY_DEPTH` (Cycles writes 1e10 where a ray hits the world
background). Such texels become +inf in lfplay's arrays, and never count towards a depth
range or a search bracket: those come from real surfaces only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lfplay.errors import Error

SKY_DEPTH = 1.0e9  # at or beyond this a depth is the background (Cycles' 1e10), not a surface
DEPTH_MODES = ("auto", "estimate", "none")


def no_surface(depth) -> np.ndarray:
    """Boolean mask of the texels that mean "nothing there" (the module's rule)."""
    d = np.asarray(depth)
    with np.errstate(invalid="ignore"):
        return ~np.isfinite(d) | (d <= 0) | (d >= SKY_DEPTH)


def clean_depth(depth) -> np.ndarray:
    """float32 copy of ``depth`` with every "nothing there" texel set to +inf."""
    d = np.array(depth, dtype=np.float64, copy=True)
    d[no_surface(d)] = np.inf
    return d.astype(np.float32)


@dataclass
class DepthStats:
    """What the rule found in some depth maps.

    Attributes:
        texels: texels looked at.
        sky: texels at or beyond SKY_DEPTH, or +inf (background).
        invalid: texels that are 0, negative, NaN or -inf (missing data).
    """

    texels: int = 0
    sky: int = 0
    invalid: int = 0

    @property
    def surface(self) -> int:
        return self.texels - self.sky - self.invalid

    def add(self, depth) -> "DepthStats":
        d = np.asarray(depth, np.float64)
        with np.errstate(invalid="ignore"):
            sky = int(np.count_nonzero((d >= SKY_DEPTH) | (d == np.inf)))
            bad = int(np.count_nonzero(np.isnan(d) | (d <= 0)))
        self.texels += int(d.size)
        self.sky += sky
        self.invalid += bad
        return self

    def require_surface(self, files, where: str) -> "DepthStats":
        """Raise :class:`lfplay.Error` naming the first of ``files`` when texels were seen and
        none is a surface (depth that is entirely invalid); else return self."""
        if self.texels and self.surface == 0:
            files = [str(f) for f in files]
            first = files[0] if files else where
            more = f" (and the other {len(files) - 1} depth files)" if len(files) > 1 else ""
            raise Error(f"{first}{more}: no valid depth anywhere ({self.sky} sky, {self.invalid} invalid of "
                        f"{self.texels} texels); fix the depth or leave it out (--depth none)")
        return self

    def to_json(self) -> dict:
        n = max(self.texels, 1)
        return {"texels": self.texels, "sky": self.sky, "invalid": self.invalid, "surface": self.surface,
                "sky_fraction": self.sky / n, "invalid_fraction": self.invalid / n}

    def summary(self) -> str:
        n = max(self.texels, 1)
        return (f"{self.sky} of {self.texels} depth texels sky ({100 * self.sky / n:.3g} %), "
                f"{self.invalid} invalid ({100 * self.invalid / n:.3g} %): nothing there")


def surface_range(depth, margin: float = 0.02) -> tuple[float, float] | None:
    """(near, far) of the real surfaces in ``depth`` widened by ``margin``, or None when there are none."""
    d = np.asarray(depth)
    fin = d[~no_surface(d)]
    if not fin.size:
        return None
    lo, hi = float(fin.min()), float(fin.max())
    return (lo * (1 - margin), max(hi * (1 + margin), lo * (1 + margin) + 1e-6))


def check_depth(maps, files, where: str) -> DepthStats:
    """Apply the rule to a sequence of depth maps read from ``files`` (same order).

    Returns the counts; raises :class:`lfplay.Error` naming the first file when no texel of
    any map is a surface (an import whose depth is entirely invalid is refused: pass
    ``--depth none`` to import the colour alone).
    """
    st = DepthStats()
    for m in maps:
        st.add(m)
    return st.require_surface(files, where)


def depth_mode(v) -> str:
    """Check a ``--depth`` value."""
    if v is None:
        return "auto"
    if v not in DEPTH_MODES:
        raise Error(f"--depth: expected one of {', '.join(DEPTH_MODES)}, got {v!r}")
    return str(v)


class KernelDepth:
    """Depth tiles as the playback kernels read them: (C, H, W) float32 z-depth with "nothing
    there" as 1e30 (``lfplay.playback.state.sanitize_depth``'s form), made in one pass from a
    decoded depth video frame (``Asset.depth_from_codes(..., kernels=True)``); the kernels take them without a
    copy. ``clean()`` (and ``np.asarray``) give the +inf form (``clean_depth``'s)."""

    FAR = np.float32(1.0e30)

    def __init__(self, tiles: np.ndarray):
        t = np.asarray(tiles)
        if t.dtype != np.float32 or t.ndim != 3:
            raise Error(f"kernel depth: expected (C, H, W) float32 tiles, got {t.dtype} {t.shape}")
        self.tiles = np.ascontiguousarray(t)

    @property
    def shape(self) -> tuple:
        return self.tiles.shape

    def __len__(self) -> int:
        return self.tiles.shape[0]

    def clean(self) -> np.ndarray:
        return np.where(self.tiles >= self.FAR, np.float32(np.inf), self.tiles)

    def __getitem__(self, idx):
        t = self.tiles[idx]
        return np.where(t >= self.FAR, np.float32(np.inf), t)

    def __array__(self, dtype=None, copy=None):
        d = self.clean()
        return d if dtype is None else d.astype(dtype, copy=False)
