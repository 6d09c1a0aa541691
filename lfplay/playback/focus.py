"""The default focus plane, chosen by cross-validation on the capture's own cameras.

A single focus plane (Cordingley 2017, section 7.4) is judged by what it shows: a view
between cameras rebuilt from its neighbours through that plane. So the plane is chosen by
exactly that: a few capture cameras are held out (``balanced``: inside the rig, spread over it), each one's own view
is rendered from its neighbours alone (itself left out) through every candidate plane with
the focus-plane defaults of playback (the aperture and exponent the caller passes), and the
candidate whose renders come closest to the held-out photos (lowest mean squared error over
the scored windows) is the choice. Only the capture's own cameras are used, never a reference
view.

The candidates span the scene: distances from the rig surface evenly spaced in the
logarithm of the disparity between neighbouring cameras (disparity d = f b / z for focal
length f in pixels, camera spacing b and distance z), over the data's own range where the
asset has one (its depth range, or the disparity range an importer recorded) and otherwise
over what the baseline allows (``BASELINE_DISPARITY``: from a quarter pixel, nearly
infinity, to a quarter of the image). Logarithmic steps because the error of a focus plane
grows with the disparity error relative to the scene's own disparity, at every scale.
Coarse to fine: ``COARSE`` planes, then ``FINE`` planes between the best one's neighbours,
``LEVELS`` times.

The choice is made at import or pack time and stored in the manifest (``focus``), so that
opening a Player does no search (``lfplay tune ASSET`` repeats it on request).
"""

from __future__ import annotations

import math

import numpy as np

from lfplay.errors import Error
from lfplay.geometry.camera import Intrinsics
from lfplay.playback.crossval import neighbour_state

METHOD = "cross-validation"
HELD_OUT = 6  # cameras held out (``balanced``)
BALANCE = 1.6  # camera spacings: the neighbours whose balance around a camera ``balanced`` judges
COARSE = 24  # planes of the first sweep
FINE = 7  # planes between the best plane's neighbours, at each refinement
LEVELS = 3  # refinements (the last step is 1/(COARSE * 4^LEVELS) of the range's log-disparity span, about)
WINDOWS = 3  # a WINDOWS x WINDOWS grid of windows spread over each held-out view ...
WINDOW = 96  # ... each at most this many pixels square, at the capture's own resolution
INNER = 0.8  # the windows' grid spans the central 80 % of the view (edges: parts no neighbour sees)
BASELINE_DISPARITY = (0.25, 0.25)  # px, and a fraction of the image width: the widest range a baseline allows


def disparity_scale(cameras, spacing: float) -> float:
    """f b: a plane at distance z from the rig has disparity f b / z pixels between neighbouring
    cameras (f: the cameras' median focal length in pixels, b: the rig's camera spacing)."""
    f = float(np.median([max(c.intrinsics.fx, c.intrinsics.fy) for c in cameras]))
    return f * float(spacing)


def plane_range(asset, spacing: float) -> tuple[float, float, str]:
    """(near, far) focus distances the candidates span, and where they come from: the asset's
    depth range (real surfaces), else the disparity range an importer recorded in the manifest
    (``focus_range``: [near, far] distances), else the widest range the baseline allows."""
    m = asset.manifest
    fb = disparity_scale(asset.cameras, spacing)
    w = float(np.median([c.intrinsics.width for c in asset.cameras]))
    if asset.depth_range:
        near, far = (float(v) for v in asset.depth_range)
        return near, far, "the depth range"
    r = m.get("focus_range")
    if isinstance(r, list) and len(r) == 2:
        return float(r[0]), float(r[1]), "the data's disparity range"
    lo_px, hi_frac = BASELINE_DISPARITY
    return fb / (hi_frac * w), fb / lo_px, "the baseline (disparities of 1/4 px to 1/4 of the image)"


def windows(k: Intrinsics, n: int = WINDOWS, size: int = WINDOW) -> list[tuple[Intrinsics, tuple[int, int]]]:
    """``n`` x ``n`` windows of at most ``size`` px spread over the central ``INNER`` of an image
    (one window, that central part, where the image is that small): intrinsics that render exactly each
    window's pixels, and its top-left (row, column)."""
    w, h = min(size, k.width), min(size, k.height)
    if w * n >= k.width * INNER and h * n >= k.height * INNER:  # a small image: its central INNER, once
        n, w, h = 1, max(1, int(round(k.width * INNER))), max(1, int(round(k.height * INNER)))
    out = []
    for a in range(n):
        for b in range(n):
            fy = 0.5 if n == 1 else (1 - INNER) / 2 + INNER * a / (n - 1)
            fx = 0.5 if n == 1 else (1 - INNER) / 2 + INNER * b / (n - 1)
            y0 = int(round(min(max(fy * k.height - h / 2, 0), k.height - h)))
            x0 = int(round(min(max(fx * k.width - w / 2, 0), k.width - w)))
            out.append((Intrinsics(w, h, k.fx, k.fy, k.cx - x0, k.cy - y0), (y0, x0)))
    return out


def balanced(positions: np.ndarray, spacing: float, n: int = HELD_OUT) -> list[int]:
    """Indices of ``n`` cameras to hold out: among those whose neighbours (within ``BALANCE``
    spacings, about the aperture a view blends) lie most evenly around them (the offset of the
    neighbours' centroid from the camera within a quarter spacing of the smallest; the ``n``
    best where fewer), the one nearest the rig's centroid, then each next the farthest from
    those already picked. A camera at the rig's edge is rebuilt from one
    side only, which favours another plane than a view inside the rig would."""
    p = np.asarray(positions, np.float64)
    c = len(p)
    if c < 3:
        return []
    off = np.full(c, np.inf)
    for i in range(c):
        d = np.linalg.norm(p - p[i], axis=1)
        nb = (d < BALANCE * spacing) & (d > 0)
        if nb.sum() >= 2:
            off[i] = float(np.linalg.norm(p[nb].mean(axis=0) - p[i]))
    ok = np.flatnonzero(np.isfinite(off))
    if len(ok) == 0:
        return []
    rank = ok[np.argsort(off[ok], kind="stable")]
    keep = rank[off[rank] <= off[rank[0]] + 0.25 * spacing]
    if len(keep) < n:
        keep = rank[:n]
    d0 = np.linalg.norm(p[keep] - p.mean(axis=0), axis=1)
    picks = [int(keep[int(np.argmin(d0))])]
    while len(picks) < min(n, len(keep)):
        gap = np.min(np.linalg.norm(p[keep][:, None] - p[picks][None], axis=-1), axis=1)
        picks.append(int(keep[int(np.argmax(gap))]))
    return picks


class _Scorer:
    """Held-out views and their neighbours' kernel states; ``mse(distance)`` renders every
    window of every held-out view through the plane and returns the mean squared error."""

    def __init__(self, asset, colour: np.ndarray, spacing: float, device: str, build, alpha: float, s: float):
        cams = asset.cameras
        pos = np.array([c.pose.position for c in cams], np.float64)
        self.alpha, self.s = float(alpha), float(s)
        self.views = []
        for j in balanced(pos, spacing):
            st = neighbour_state(asset, pos, j, spacing, colour, None, device, build)
            if st is None:
                continue
            wins = []
            for k, (y0, x0) in windows(cams[j].intrinsics):
                wins.append((k, np.asarray(colour[j, y0:y0 + k.height, x0:x0 + k.width], np.float64)))
            self.views.append((cams[j], st, wins))
        if not self.views:
            raise Error("focus: no capture camera has two neighbours to be rebuilt from; the default focus "
                        "stays the import's")
        self.cameras = [v[0].name for v in self.views]

    def mse(self, distance: float) -> float:
        sse, n = 0.0, 0
        for cam, st, wins in self.views:
            for k, truth in wins:
                rgb = st.render(cam.pose, k, focus=float(distance), alpha=self.alpha, s=self.s)[0]
                sse += float(((np.asarray(rgb, np.float64) - truth) ** 2).sum())
                n += truth.size
        return sse / max(n, 1)


def default_focus(asset) -> tuple[float, str]:
    """(the asset's default focus distance from the rig surface, where it comes from in words),
    read from the manifest, never searched for: the cross-validated ``focus`` record, else the
    manifest's ``focus_distance`` (an older asset: the importer's own choice), else the
    harmonic mean of the depth range, else 1."""
    m = asset.manifest
    fr = m.get("focus")
    if isinstance(fr, dict):  # checked when the asset was read (lfplay.validate.focus_field)
        return float(fr["distance"]), (f"{fr['method']} on {len(fr.get('cameras', []))} held-out cameras, "
                                       f"{fr['psnr_db']:.2f} dB")
    f = m.get("focus_distance")
    if isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f) and f > 0:
        imp = m.get("import")
        crit = imp.get("focus") if isinstance(imp, dict) else None
        how = crit.get("criterion") if isinstance(crit, dict) else None
        return float(f), "the manifest's focus_distance" + (f", {how}" if isinstance(how, str) else "")
    if asset.depth_range:
        n, fa = asset.depth_range
        return 2 * n * fa / (n + fa), "the harmonic mean of the depth range"
    return 1.0, "no focus recorded: 1 world unit"


def psnr_db(mse: float) -> float:
    """10 log10(1 / mse) (images in [0, 1]); 100 for a perfect match."""
    return 100.0 if mse <= 1e-10 else float(10.0 * math.log10(1.0 / mse))


def choose(asset, colour: np.ndarray, spacing: float, device: str, build, alpha: float, s: float,
           progress=None) -> dict:
    """The cross-validated default focus plane of one frame (see the module's text).

    ``colour`` (C, H, W, 3) the frame's images, ``spacing`` the rig's camera spacing (world
    units), ``build(asset_like, colour, depth, device)`` a kernel state
    (``lfplay.playback.states.STATES`` entry), ``alpha`` / ``s`` the focus-plane aperture radius
    (world units) and exponent to render with, ``progress(distance, psnr_db)`` called for each
    candidate. Returns the manifest's ``focus`` record: {"distance" (from the rig surface),
    "method", "range" ([near, far] distances spanned), "range_from", "cameras" (held out),
    "psnr_db" (of the choice), "candidates" ([[distance, psnr_db], ...] in the order tried)}."""
    near, far, src = plane_range(asset, spacing)
    if not (0 < near < far and math.isfinite(far)):
        raise Error(f"focus: no range of planes to search (near {near!r}, far {far!r})")
    fb = disparity_scale(asset.cameras, spacing)
    scorer = _Scorer(asset, colour, spacing, device, build, alpha, s)
    tried: dict[float, float] = {}

    def score(logd: float) -> float:
        if logd not in tried:
            tried[logd] = scorer.mse(fb / math.exp(logd))
            if progress is not None:
                progress(fb / math.exp(logd), psnr_db(tried[logd]))
        return tried[logd]

    lo, hi = math.log(fb / far), math.log(fb / near)  # log-disparity of the far and near planes
    grid = np.linspace(lo, hi, COARSE)
    step = grid[1] - grid[0]
    best = min(grid, key=score)
    for _ in range(LEVELS):
        grid = np.linspace(best - step, best + step, FINE + 2)
        step = grid[1] - grid[0]
        best = min((g for g in grid if lo - step <= g <= hi + step), key=score)
    order = list(tried)
    return {"distance": float(fb / math.exp(best)), "method": METHOD, "range": [float(near), float(far)],
            "range_from": src, "cameras": scorer.cameras, "psnr_db": round(psnr_db(tried[best]), 4),
            "candidates": [[float(fb / math.exp(g)), round(psnr_db(tried[g]), 4)] for g in order]}
