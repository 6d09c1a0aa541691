"""One camera at one level: planes, sweep, filter, pick.

:func:`camera_level` is the step every path of the estimate takes per camera: the full
sweep (no prior), or a band of ``band`` planes per pixel around a prior (:func:`band_planes`:
split at the prior's depth edges, so an edge pixel may take either side), the cost volume
(:mod:`lfplay.depth.sweep`), the guided filter, the winner and the median
(:mod:`lfplay.depth.filter`). Above it: :mod:`lfplay.depth.propagate` (priors from estimated
neighbours) and :mod:`lfplay.depth.estimate` (the order and the pyramid)."""

from __future__ import annotations

import math

import numpy as np

from lfplay.depth.filter import box_mean, guided_filter, pick, stack3
from lfplay.depth.settings import MAX_NEIGHBOURS, EstimateSettings
from lfplay.depth.sweep import WarpSweep, cost_volume_numpy
from lfplay.depth.views import Pyramid, grey, inverse_planes, neighbours, plane_count, relative, upsample_inv
from lfplay.errors import Error


def pyramid_factors(height: int, width: int, coarse_size: int) -> list[int]:
    """Downscale factors of the levels, coarsest first: halvings while the shorter side stays
    at least ``coarse_size`` (``[1]``: one level, the full sweep at full resolution)."""
    f = 1
    while coarse_size > 0 and min(height, width) // (2 * f) >= coarse_size:
        f *= 2
    out = []
    while f >= 1:
        out.append(f)
        f //= 2
    return out


def band_planes(coarse: np.ndarray, shape, step: float, n: int, lo_lim: float, hi_lim: float,
                smooth: int = 0, edges: bool = True) -> np.ndarray:
    """(n, H, W) ascending inverse depths per pixel of ``shape`` around the coarser level's
    inverse depth ``coarse`` (h, w), upsampled: n planes ``step`` apart centred on it; where
    the coarse 3x3 neighbourhood spans more than the band (a depth edge, blurred by the coarse
    level) and ``edges`` holds, (n - 1) / 2 planes around its least and its greatest inverse depth each and one at
    the centre, so that the pixel can take either side of the edge. Clipped to [lo_lim, hi_lim].

    NumPy reference and implementation (a few operations per pixel and plane)."""
    if n < 3 or n % 2 == 0:
        raise Error(f"depth estimate: band planes must be odd and at least 3, got {n}")
    st = stack3(coarse)
    c = upsample_inv(coarse, shape)
    if smooth > 0:
        c = box_mean(c, smooth).astype(np.float64)
    lo = upsample_inv(st.min(axis=0), shape)
    hi = upsample_inv(st.max(axis=0), shape)
    half = (n - 1) // 2
    out = c[None] + ((np.arange(n) - half) * step)[:, None, None]
    edge = (hi - lo) > half * step
    if edges and edge.any():
        side = (np.arange(half) - (half - 1) / 2) * step
        split = np.concatenate([lo[edge][None] + side[:, None], c[edge][None], hi[edge][None] + side[:, None]])
        out[:, edge] = np.sort(split, axis=0)
    return np.clip(out, lo_lim, hi_lim)


def filter_radius(s: EstimateSettings, h: int, w: int, f: int) -> int:
    """Guided-filter radius at a level downscaled ``f`` times from (h, w) (the full-resolution
    radius scaled with the image, at least 2)."""
    r = s.radius or 9 * min(h, w) / 512
    return max(2, round(r / f))


def level_neighbours(cameras, i: int, s: EstimateSettings, coarse: bool) -> list[int]:
    nbs = neighbours(cameras, i, min(s.neighbours, MAX_NEIGHBOURS), s.spread)
    if coarse or not s.refine_neighbours or s.refine_neighbours >= len(nbs):
        return nbs
    p = np.array([cameras[j].pose.position for j in nbs])
    order = np.argsort(np.linalg.norm(p - cameras[i].pose.position, axis=1), kind="stable")
    return [nbs[int(j)] for j in order[: max(1, s.refine_neighbours)]]


def camera_level(pyr: Pyramid, f: int, i: int, nbs: list[int], prev, near: float, far: float,
                  s: EstimateSettings, impl: str, threads, coarser: bool = True) -> np.ndarray:
    """Camera i's inverse depth at the level of factor ``f``: the full sweep (``prev`` None) or
    the band around ``prev`` (split at its edges, :func:`band_planes`): the coarser level's
    inverse depth (``coarser``: smoothed first), else a seed at this level's size (the
    neighbours' depth warped here); guided filter, winner, median."""
    cams = pyr.cams(f)
    img = pyr.image(f, i)
    h, w = img.shape[:2]
    lo, hi = 1.0 / far, 1.0 / near
    if prev is None:
        n = s.planes or plane_count(cams[i], [cams[j] for j in nbs], near, far)
        planes = inverse_planes(near, far, n)
    else:
        k = cams[i].intrinsics
        base = max((float(np.linalg.norm(relative(cams[i], cams[j])[1][:2])) for j in nbs), default=0.0)
        step = s.band_step / (max(k.fx, k.fy) * base) if base > 0 else 0.0
        if not (math.isfinite(step) and 0 < step < hi - lo):
            step = (hi - lo) / (4 * max(s.band, 3))
        k0 = pyr.cams(1)[i].intrinsics
        full_step = (hi - lo) / max(plane_count(cams[i], [cams[j] for j in nbs], near, far) - 1, 1)
        step = min(step, full_step)
        planes = band_planes(prev, (h, w), step, s.band, lo, hi, filter_radius(s, k0.height, k0.width, f) if coarser else 0,
                             edges=True)
    nb_imgs = [pyr.image(f, j) for j in nbs]
    nb_cams = [cams[j] for j in nbs]
    if impl == "numpy":
        vol = cost_volume_numpy(img, cams[i], nb_imgs, nb_cams, planes, s)
    elif impl == "warp":
        vol = WarpSweep(img, cams[i], nb_imgs, nb_cams, s, pyr.grad(f, i), [pyr.grad(f, j) for j in nbs]).run(
            planes, threads)
    else:
        raise Error(f"depth estimate impl: expected 'warp' or 'numpy', got {impl!r}")
    k0 = pyr.cams(1)[i].intrinsics
    vol = guided_filter(grey(img), vol, filter_radius(s, k0.height, k0.width, f), s.eps,
                        impl="warp" if impl == "warp" else "numpy")
    return pick(vol, planes, lo, hi, impl="warp" if impl == "warp" else "numpy")
