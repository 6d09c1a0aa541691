"""NumPy reference of the planar kernels (seed 7.4 and 7.6.1 as lfplay extends them).

Written for clarity, not speed: every camera is visited for every pixel. The Warp kernels
in ``lfplay.kernels.planar`` are held to it by the tests.
"""

from __future__ import annotations

import numpy as np

from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.geometry.rig import PlaneSurface
from lfplay.playback.state import SearchSettings, sanitize_depth

FAR = 1.0e30


def _pixel_rays(pose: Pose, k: Intrinsics):
    o, d = Camera(pose, k).rays()
    return o.reshape(-1, 3), d.reshape(-1, 3)


def _project(p, cam: Camera):
    """(N, 3) points -> u, v, z (N,) in camera ``cam``; z <= 0 behind."""
    q = (p - cam.pose.position) @ cam.pose.rotation
    z = -q[:, 2]
    ok = z > 1e-20
    zs = np.where(ok, z, 1.0)
    u = np.where(ok, cam.intrinsics.fx * q[:, 0] / zs + cam.intrinsics.cx, -1e9)
    v = np.where(ok, cam.intrinsics.cy - cam.intrinsics.fy * q[:, 1] / zs, -1e9)
    return u, v, z


def _in_image(u, v, z, w, h):
    return (z > 0) & (u >= 0) & (v >= 0) & (u <= w) & (v <= h)


def _bilinear(img, u, v):
    """img (H, W, 3); u, v (N,) pixel coordinates -> (N, 3), clamped at borders."""
    h, w = img.shape[:2]
    x = u - 0.5
    y = v - 0.5
    x0f = np.floor(x)
    y0f = np.floor(y)
    fx = (x - x0f)[:, None]
    fy = (y - y0f)[:, None]
    x0 = np.clip(x0f.astype(np.int64), 0, w - 1)
    y0 = np.clip(y0f.astype(np.int64), 0, h - 1)
    x1 = np.clip(x0f.astype(np.int64) + 1, 0, w - 1)
    y1 = np.clip(y0f.astype(np.int64) + 1, 0, h - 1)
    a = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    b = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return a * (1 - fy) + b * fy


def _nearest_texel(dep, u, v):
    h, w = dep.shape
    x = np.clip(np.floor(u).astype(np.int64), 0, w - 1)
    y = np.clip(np.floor(v).astype(np.int64), 0, h - 1)
    return dep[y, x]


def aperture_weights(dist: np.ndarray, alpha: float, s: float):
    """Seed 7.4 aperture weights (alpha - |x - c|)^s for distances (N, C), normalised by the
    nearest camera inside the aperture; returns (inside (N, C) bool, weights (N, C))."""
    inside = dist < alpha
    dmin = np.where(inside, dist, alpha).min(axis=1)
    r = np.clip((alpha - dist) / np.maximum(alpha - dmin, 1e-30)[:, None], 0.0, 1.0)
    if s == 0:
        wgt = np.ones_like(r)
    else:
        with np.errstate(divide="ignore"):
            wgt = np.where(r > 0, np.exp(s * np.log(np.maximum(r, 1e-300))), 0.0)
    return inside, np.where(inside, wgt, 0.0)


def _blend(cameras, colour, depth, p, ab, cam_uv, alpha, s, occlusion, tol, valid):
    """Aperture-weighted blend at points p (N, 3); returns rgb (N, 3), coverage (N,)."""
    n = len(p)
    h, w = colour.shape[1:3]
    dist = np.linalg.norm(ab[:, None, :] - cam_uv[None, :, :], axis=-1)  # (N, C)
    inside, wgt = aperture_weights(dist, alpha, s)
    acc = np.zeros((n, 3))
    wsum = np.zeros(n)
    acc_o = np.zeros((n, 3))
    wsum_o = np.zeros(n)
    wall = wgt.sum(axis=1)
    for c, cam in enumerate(cameras):
        u, v, z = _project(p, cam)
        ok = inside[:, c] & (wgt[:, c] > 0) & _in_image(u, v, z, w, h) & valid
        if not ok.any():
            continue
        col = np.zeros((n, 3))
        col[ok] = _bilinear(colour[c], u[ok], v[ok])
        seen = ok.copy()
        if occlusion:
            dc = _nearest_texel(depth[c], u, v)
            seen = ok & (dc >= z * (1 - tol))
        occl = ok & ~seen
        acc[seen] += col[seen] * wgt[seen, c][:, None]
        wsum[seen] += wgt[seen, c]
        acc_o[occl] += col[occl] * wgt[occl, c][:, None]
        wsum_o[occl] += wgt[occl, c]
    rgb = np.zeros((n, 3))
    cov = np.zeros(n)
    m1 = wsum > 0
    rgb[m1] = acc[m1] / wsum[m1, None]
    cov[m1] = np.clip(wsum[m1] / wall[m1], 0, 1)
    m2 = ~m1 & (wsum_o > 0)
    rgb[m2] = acc_o[m2] / wsum_o[m2, None]
    cov[m2] = np.clip(wsum_o[m2] / wall[m2], 0, 1)
    rest = ~m1 & ~m2 & valid
    if rest.any():
        # the nearest camera whose image contains p
        idx = np.flatnonzero(rest)
        dsee = np.full((len(idx), len(cameras)), np.inf)
        for c, cam in enumerate(cameras):
            u, v, z = _project(p[idx], cam)
            dsee[:, c] = np.where(_in_image(u, v, z, w, h), dist[idx, c], np.inf)
        near = np.argmin(dsee, axis=1)
        ok = np.isfinite(dsee[np.arange(len(idx)), near])
        for c in np.unique(near[ok]):
            sel = idx[ok & (near == c)]
            u, v, z = _project(p[sel], cameras[c])
            rgb[sel] = _bilinear(colour[c], u, v)
            cov[sel] = 1.0
    return rgb, cov


def _depth_sign(o, d, t, cidx, cameras, depth):
    """(camera depth - point z-depth, camera depth) per ray for per-ray camera indices."""
    n = len(o)
    p = o + d * t[:, None]
    sgn = np.full(n, FAR)
    dc = np.full(n, FAR)
    h, w = depth.shape[1:3]
    for c in np.unique(cidx):
        sel = cidx == c
        u, v, z = _project(p[sel], cameras[c])
        ok = _in_image(u, v, z, w, h)
        dd = _nearest_texel(depth[c], u, v)
        idx = np.flatnonzero(sel)
        sgn[idx[ok]] = dd[ok] - z[ok]
        dc[idx[ok]] = dd[ok]
    return sgn, dc


def _search(o, d, t_lo, t_hi, cidx, sp: SearchSettings, cameras, depth):
    """Vectorised twin of kernels.planar.search_camera: returns t, found, edge (N,)."""
    n = len(o)
    lo = t_lo.copy()
    hi = t_hi.copy()
    found = np.zeros(n, bool)
    done = np.zeros(n, bool)  # resolved before bisection (hit at t_lo, or no crossing)
    t_out = np.zeros(n)
    if sp.steps > 0:
        s0, _ = _depth_sign(o, d, t_lo, cidx, cameras, depth)
        at_lo = s0 <= 0
        t_out[at_lo] = t_lo[at_lo]
        found[at_lo] = True
        done |= at_lo
        prev = t_lo.copy()
        crossed = np.zeros(n, bool)
        for m in range(1, sp.steps + 1):
            f = m / sp.steps
            t = 1.0 / (1.0 / t_lo + f * (1.0 / t_hi - 1.0 / t_lo))
            sg, _ = _depth_sign(o, d, t, cidx, cameras, depth)
            hit = ~done & ~crossed & (sg <= 0)
            lo[hit] = prev[hit]
            hi[hit] = t[hit]
            crossed |= hit
            prev = np.where(crossed | done, prev, t)
        found |= crossed
        miss = ~done & ~crossed
        t_out[miss] = t_hi[miss]
        done |= miss
    for _ in range(sp.bisect):
        mid = 0.5 * (lo + hi)
        sg, _ = _depth_sign(o, d, mid, cidx, cameras, depth)
        front = sg > 0
        lo = np.where(front, mid, lo)
        hi = np.where(front, hi, mid)
        found |= ~front & ~done
    t = np.where(done, t_out, 0.5 * (lo + hi))
    edge = np.zeros(n, bool)
    if sp.steps > 0:
        _, da = _depth_sign(o, d, lo, cidx, cameras, depth)
        _, db = _depth_sign(o, d, hi, cidx, cameras, depth)
        edge = ~done & (da - db > sp.tol * np.maximum(db, 1e-6) + 1e-6)
    return t, found, edge


def render(surface: PlaneSurface, cameras: list[Camera], colour: np.ndarray, depth, pose: Pose, k: Intrinsics, *,
           focus, alpha: float, s: float, search: SearchSettings | None = None, proxies=(), proxy_depth=None):
    """Reference planar render; same arguments and outputs as ``PlanarGPUState.render``."""
    origin = surface.origin
    cams = [Camera(Pose(c.pose.position - origin, c.pose.orientation), c.intrinsics) for c in cameras]
    cam_uv = np.array([[c.pose.position @ surface.u_axis, c.pose.position @ surface.v_axis] for c in cams])
    o, d = _pixel_rays(Pose(pose.position - origin, pose.orientation), k)
    nrm = surface.normal
    colour = np.asarray(colour, np.float64)
    dep = sanitize_depth(depth).astype(np.float64) if depth is not None else None
    n = len(o)
    dn = d @ nrm
    grazing = np.abs(dn) < 1e-12
    dn_s = np.where(grazing, 1.0, dn)
    t_uv = np.where(grazing, FAR, -(o @ nrm) / dn_s)
    if focus == "depth":
        zo = -(o @ nrm)
        dz = -dn_s
        t1 = (search.near - zo) / dz
        t2 = (search.far - zo) / dz
        t_hi = np.maximum(t1, t2)
        t_lo = np.maximum(np.minimum(t1, t2), t_hi * 1e-6)
        valid = ~grazing & (t_hi > t_lo) & (t_hi > 0)
        t_lo = np.where(valid, t_lo, 1.0)
        t_hi = np.where(valid, t_hi, 2.0)
        x = o + d * (-zo / dz)[:, None]
        ab = np.stack([x @ surface.u_axis, x @ surface.v_axis], axis=-1)
        dist = np.linalg.norm(ab[:, None, :] - cam_uv[None, :, :], axis=-1)
        best = t_hi.copy()
        have = np.zeros(n, bool)
        fallback = t_hi.copy()
        if proxies:
            pc = [Camera(Pose(p.pose.position - origin, p.pose.orientation), p.intrinsics) for p in proxies]
            pd = sanitize_depth(proxy_depth).astype(np.float64)
            for c in range(len(pc)):
                t, found, edge = _search(o, d, t_lo, t_hi, np.full(n, c), search, pc, pd)
                good = found & ~edge & (t < best)
                best = np.where(good, t, best)
                have |= good
                fallback = np.where(found, np.minimum(fallback, t), fallback)
        else:
            kmax = int(np.clip(search.cams, 1, 4))
            order = np.lexsort((np.broadcast_to(np.arange(len(cams)), dist.shape), dist), axis=1)
            for q in range(min(kmax, len(cams))):
                cq = order[:, q]
                t, found, edge = _search(o, d, t_lo, t_hi, cq, search, cams, dep)
                if q == 0:
                    fallback = np.where(found, t, fallback)
                good = found & ~edge & (t < best)
                best = np.where(good, t, best)
                have |= good
        t_f = np.where(have, best, fallback)
        occlusion = bool(search.occlusion and dep is not None)
        tol = search.tol
    else:
        f = float(focus)
        t_f = np.where(grazing, FAR, (-f - (o @ nrm)) / dn_s)
        valid = (t_uv < FAR) & (t_f > 0) & (t_f < FAR)
        x = o + d * np.where(valid, t_uv, 0.0)[:, None]
        ab = np.stack([x @ surface.u_axis, x @ surface.v_axis], axis=-1)
        occlusion = False
        tol = 0.0
    t_f = np.where(valid, t_f, 0.0)
    p = o + d * t_f[:, None]
    rgb, cov = _blend(cams, colour, dep, p, ab, cam_uv, alpha, s, occlusion, tol, valid)
    rgb[~valid] = 0
    cov[~valid] = 0
    depth_out = np.where(cov > 0, t_f, 0.0)
    h, w = k.height, k.width
    return (np.clip(rgb, 0, 1).reshape(h, w, 3).astype(np.float32), depth_out.reshape(h, w).astype(np.float32),
            cov.reshape(h, w).astype(np.float32))
