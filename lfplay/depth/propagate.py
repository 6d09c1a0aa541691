"""Neighbour priors: a camera's depth started from its already-estimated neighbours'.

:func:`propagation_order` orders the cameras so that each after the first has estimated
cameras near it; :func:`warp_inverse_depth` carries one camera's inverse depth into another
(a forward splat with a z-buffer, Warp kernel ``splat_inverse_depth``), and
:func:`fill_background` fills the holes an occluder uncovers with background.
:func:`from_sources` matches the camera on a band of planes around that prior
(:func:`lfplay.depth.match.camera_level`). The prior is within a plane or two of the answer
almost everywhere, so the band finds what the whole sweep would, for a fraction of the
planes. :mod:`lfplay.depth.estimate` drives it over a capture."""

from __future__ import annotations

import math

import numpy as np

from lfplay import warp_init
from lfplay.depth.match import camera_level, level_neighbours
from lfplay.depth.settings import EstimateSettings
from lfplay.depth.views import Pyramid, kvec, relative
from lfplay.device import DEFAULT_DEVICE
from lfplay.errors import Error
from lfplay.geometry.camera import Camera


def propagation_order(cameras: list[Camera], which, reach: float, lanes: int = 1) -> list[tuple[int, list[int]]]:
    """[(camera, sources), ...]: the order in which :func:`estimate_depth` takes the cameras and,
    for each, the cameras already estimated whose depth it starts from (empty: a full sweep).

    The first is the camera of ``which`` nearest their centroid; then always the camera nearest
    one already taken, with its two nearest estimated cameras as sources (their views of
    the scene overlap most), unless the nearest of them is farther than ``reach`` times the
    camera's distance to its own nearest neighbour in ``which``: then it starts afresh.

    ``lanes`` > 1: the cameras with sources come in waves of up to ``lanes`` consecutive ones
    (:func:`waves`) that may be matched at once, so a camera's sources are never in its own
    wave (the wave in progress is not yet estimated). Fresh cameras are estimated before every
    wave, so they are always sources."""
    which = list(which)
    lanes = max(1, int(lanes))
    p = np.array([cameras[i].pose.position for i in which], np.float64)
    dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(dd, np.inf)
    own = dd.min(axis=1)
    done = [int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))]  # estimated: may be sources
    wave: list[int] = []  # taken, in the current wave: not yet
    out = [(which[done[0]], [])]
    left = set(range(len(which))) - set(done)
    best = dd[done[0]].copy()

    def sources(j):
        near_done = sorted(done, key=lambda n: (dd[j, n], n))[:2]
        return near_done, math.isfinite(own[j]) and dd[j, near_done[0]] <= reach * own[j] * (1 + 1e-9)

    while left:
        j = min(left, key=lambda n: (best[n], n))
        if len(wave) >= lanes:
            done, wave = done + wave, []
        near_done, ok = sources(j)
        if not ok and wave:  # too far from the estimated cameras: end the wave, then look again
            done, wave = done + wave, []
            near_done, ok = sources(j)
        out.append((which[j], [which[n] for n in near_done] if ok else []))
        (wave if ok else done).append(j)
        left.discard(j)
        best = np.minimum(best, dd[j])
    return out


def waves(order: list[tuple[int, list[int]]], lanes: int) -> list[list[tuple[int, list[int]]]]:
    """The cameras with sources of :func:`propagation_order`'s ``order`` in waves: runs of up to
    ``lanes`` consecutive ones, none a source of another in its run (a fresh camera between
    two ends a run)."""
    out: list = []
    cur: list = []
    for i, src in order:
        if not src or len(cur) >= max(1, int(lanes)) or any(j in src for j, _ in cur):
            if cur:
                out.append(cur)
            cur = []
        if src:
            cur.append((i, src))
    if cur:
        out.append(cur)
    return out


def warp_inverse_depth(src: Camera, inv: np.ndarray, dst: Camera, *, impl: str = "warp") -> np.ndarray:
    """``src``'s per-pixel inverse depth seen from ``dst``: each pixel's point forward-projected
    into ``dst`` (the nearest in each pixel: a z-buffer), NaN where no point lands. Warp kernel
    ``splat_inverse_depth``; ``impl="numpy"``: its NumPy reference."""
    if impl == "warp":
        wp = warp_init.init()
        from lfplay.kernels import depth_estimate as kd

        r, t = relative(src, dst)
        kd_ = dst.intrinsics
        out = wp.zeros((kd_.height, kd_.width), dtype=float, device=DEFAULT_DEVICE)
        wp.launch(kd.splat_inverse_depth, dim=inv.shape, device=DEFAULT_DEVICE,
                  inputs=[wp.array(np.ascontiguousarray(inv, np.float32), dtype=float, device=DEFAULT_DEVICE),
                          wp.vec4(*[float(x) for x in kvec(src.intrinsics)]),
                          wp.vec4(*[float(x) for x in kvec(kd_)]), wp.mat33(*r.astype(np.float32).ravel()),
                          wp.vec3(*[float(x) for x in t]), out])
        a = out.numpy().astype(np.float64)
        a[a <= 0] = np.nan
        return a
    if impl != "numpy":
        raise Error(f"depth estimate impl: expected 'warp' or 'numpy', got {impl!r}")
    k = src.intrinsics
    h, w = inv.shape
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = 1.0 / np.asarray(inv, np.float64)
    pts = np.stack([(jj - k.cx) / k.fx * z, -(ii - k.cy) / k.fy * z, -z], -1).reshape(-1, 3)
    r, t = relative(src, dst)
    q = pts @ r.T + t
    kd = dst.intrinsics
    zq = -q[:, 2]
    ok = zq > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.floor(kd.fx * q[:, 0] / zq + kd.cx)
        v = np.floor(kd.cy - kd.fy * q[:, 1] / zq)
    ok &= (u >= 0) & (v >= 0) & (u < kd.width) & (v < kd.height)
    idx = (v[ok] * kd.width + u[ok]).astype(np.int64)
    zq = zq[ok]
    # the nearest point per pixel: one sort by pixel, then depth (zq / zmax < 1 orders within a pixel)
    o = np.argsort(idx + zq / (1.0001 * zq.max()) if zq.size else idx, kind="stable")
    idx, zq = idx[o], zq[o]
    first = np.ones(idx.size, bool)
    first[1:] = idx[1:] != idx[:-1]
    out = np.full(kd.height * kd.width, np.nan)
    out[idx[first]] = 1.0 / zq[first]
    return out.reshape(kd.height, kd.width)


def fill_background(inv: np.ndarray) -> np.ndarray:
    """NaN pixels of an inverse-depth map filled with the farther (smaller) of the nearest valid
    values to their left and right in the row (a hole that a forward warp leaves is what an
    occluder uncovered: background); rows without any valid value from the columns, then the
    map's least value."""
    def along_rows(a):
        h, w = a.shape
        valid = np.isfinite(a)
        idx = np.where(valid, np.arange(w)[None], -1)
        left = np.maximum.accumulate(idx, axis=1)
        ridx = np.where(valid, np.arange(w)[None], w)
        right = np.minimum.accumulate(ridx[:, ::-1], axis=1)[:, ::-1]
        rows = np.arange(h)[:, None]
        lv = np.where(left >= 0, a[rows, np.clip(left, 0, w - 1)], np.inf)
        rv = np.where(right < w, a[rows, np.clip(right, 0, w - 1)], np.inf)
        fill = np.minimum(lv, rv)
        return np.where(valid, a, np.where(np.isfinite(fill), fill, np.nan))

    out = along_rows(np.asarray(inv, np.float64))
    if np.isnan(out).any():
        out = along_rows(out.T).T
    if np.isnan(out).any():
        out[np.isnan(out)] = np.nanmin(out) if np.isfinite(out).any() else 0.0
    return out


def from_sources(pyr: Pyramid, i: int, src: dict, nbs: list[int], near, far, s: EstimateSettings, impl, threads):
    """Camera i's inverse depth: the band around the sources' inverse depths {j: (H, W)} warped into it."""
    cams = pyr.cams(1)
    warped = [warp_inverse_depth(cams[j], d, cams[i], impl="warp" if impl == "warp" else "numpy")
              for j, d in src.items()]
    with np.errstate(invalid="ignore"):
        seed = np.fmax.reduce(np.stack(warped)) if len(warped) > 1 else warped[0]
    seed = np.clip(fill_background(seed), 1.0 / far, 1.0 / near)
    return camera_level(pyr, 1, i, nbs, seed, near, far, s, impl, threads, coarser=False)


def estimate_from_neighbours(i: int, cameras: list[Camera], images, depths: dict, near: float, far: float,
                             s: EstimateSettings | None = None, *, impl: str = "warp") -> np.ndarray:
    """(H, W) float32 z-depth of camera i by the band around ``depths`` ({camera index: (H, W)
    z-depth} of other cameras, at the views' size) warped into it: what :func:`estimate_depth`
    does for every camera after the first."""
    s = s or EstimateSettings()
    pyr = Pyramid(cameras, images, [1])
    inv = from_sources(pyr, i, {j: 1.0 / np.asarray(z, np.float64) for j, z in depths.items()},
                        level_neighbours(cameras, i, s, False), near, far, s, impl, None)
    return (1.0 / inv).astype(np.float32)
