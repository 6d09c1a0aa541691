"""The NumPy twin of ``lfplay.kernels.common``: projection, fetches, the depth search, the
blend and its fallback order, written once for the planar and spherical references.

Written for clarity, not speed: every camera is visited for every pixel, in float64. A rig
kind supplies only its surface: per pixel ray, the crossing x in surface coordinates (where
plain distances to the cameras' ``cam_x`` are aperture distances), the focus parameter or
the search bracket.
"""

from __future__ import annotations

import numpy as np

from lfplay.asset.depth import SKY_DEPTH
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.geometry.pose import Pose
from lfplay.kernels.blend import MIN_WEIGHT_FRACTION
from lfplay.kernels.sampling import CLIP_CONTRAST, CLIPPED
from lfplay.kernels.common import FALLBACK_COVERAGE
from lfplay.kernels.sampling import CUBIC_MIN, OCCLUDER_FLOOR, OCCLUDER_SLACK
from lfplay.kernels.search import CLEAR_SHARE, EXTRA_CLEAR, EXTRA_SEARCH, SEGMENT_MARGIN
from lfplay.playback.search_settings import SearchSettings
from lfplay.reference.fill import extend
from lfplay.reference.reliability import near_weight, reliable

FAR = 1.0e30  # "nothing there" in a depth tile, as the kernels read it


def relative(cameras: list[Camera], origin) -> list[Camera]:
    """Cameras with positions relative to the rig origin (as the host uploads them)."""
    return [Camera(Pose(c.pose.position - origin, c.pose.orientation), c.intrinsics) for c in cameras]


def pixel_rays(pose: Pose, k: Intrinsics, origin):
    o, d = Camera(Pose(pose.position - origin, pose.orientation), k).rays()
    return o.reshape(-1, 3), d.reshape(-1, 3)


def tiles(colour, depth):
    """float64 colour and the depth as the kernels read it (None without depth): float32
    values, FAR where a texel means nothing there (0, negative, NaN, inf, or at least
    ``SKY_DEPTH``, the asset format's background)."""
    colour = np.asarray(colour, np.float64)
    if depth is None:
        return colour, None
    d = np.array(depth, np.float32)
    with np.errstate(invalid="ignore"):
        d[~np.isfinite(d) | (d <= 0) | (d >= SKY_DEPTH)] = FAR
    return colour, d.astype(np.float64)


def aperture_weights(dist: np.ndarray, alpha: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Aperture weights (alpha - |x - c|)^s (Cordingley 2017, section 7.4) for distances
    (..., C) from the pixel's rig crossing to the cameras, divided by the nearest inside
    camera's (alpha - dmin) before the power, as the kernels do; a weight under
    MIN_WEIGHT_FRACTION counts as 0. Returns (inside (..., C), weights (..., C))."""
    dist = np.asarray(dist, np.float64)
    inside = dist < alpha
    nearest = np.min(np.where(inside, dist, alpha), axis=-1, keepdims=True)
    r = np.clip((alpha - dist) / np.maximum(alpha - nearest, 1e-30), 0.0, 1.0)
    if s == 0:
        w = np.ones_like(r)
    else:
        w = np.zeros_like(r)
        w[r > 0] = r[r > 0] ** s
    return inside, np.where(inside & (w >= MIN_WEIGHT_FRACTION), w, 0.0)


def project(p, cam: Camera):
    """(N, 3) points -> u, v, z (N,) in camera ``cam``; z <= 0 behind."""
    q = (p - cam.pose.position) @ cam.pose.rotation
    z = -q[:, 2]
    ok = z > 1e-20
    zs = np.where(ok, z, 1.0)
    u = np.where(ok, cam.intrinsics.fx * q[:, 0] / zs + cam.intrinsics.cx, -1e9)
    v = np.where(ok, cam.intrinsics.cy - cam.intrinsics.fy * q[:, 1] / zs, -1e9)
    return u, v, z


def in_image(u, v, z, w, h):
    return (z > 0) & (u >= 0) & (v >= 0) & (u <= w) & (v <= h)


def bilinear(img, u, v):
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


def _footprint(shape, u, v):
    """Texel rows/columns (clamped) and fractions of the 2x2 footprint at (u, v)."""
    h, w = shape
    x0f = np.floor(u - 0.5)
    y0f = np.floor(v - 0.5)
    fx, fy = u - 0.5 - x0f, v - 0.5 - y0f
    ix, iy = x0f.astype(np.int64), y0f.astype(np.int64)
    return ix, iy, fx, fy, w, h


def consistency(dt, z, tol):
    """Twin of kernels.common.consistency: 1 unless the texel (depth dt) is nearer than the
    point (z-depth z) by more than OCCLUDER_SLACK * tol * z, then 1 / (1 + e^2), floored."""
    band = OCCLUDER_SLACK * tol * z + 1e-6
    e = np.maximum(z - dt - band, 0.0) / band
    return np.maximum(1.0 / (1.0 + e * e), OCCLUDER_FLOOR)


def bicubic(img, u, v):
    """Catmull-Rom colour (N, 3) of img (H, W, 3) at pixel coordinates u, v, clamped at borders."""
    ix, iy, fx, fy, w, h = _footprint(img.shape[:2], u, v)

    def weights(f):
        f2, f3 = f * f, f * f * f
        return [0.5 * (-f3 + 2 * f2 - f), 0.5 * (3 * f3 - 5 * f2 + 2), 0.5 * (-3 * f3 + 4 * f2 + f), 0.5 * (f3 - f2)]

    wx, wy = weights(fx), weights(fy)
    out = np.zeros((len(u), 3))
    for b in range(4):
        yy = np.clip(iy - 1 + b, 0, h - 1)
        for a in range(4):
            out += img[yy, np.clip(ix - 1 + a, 0, w - 1)] * (wx[a] * wy[b])[:, None]
    return out


def bicubic_dering(img, u, v):
    """Twin of kernels.sampling.fetch_bicubic_dering: ``bicubic`` clamped per channel to the
    min and max of the 4x4 texels it weighs (no ring past the texels round a small light), then,
    where those texels hold a clipped one (a channel at CLIPPED or more) and a range over
    CLIP_CONTRAST, each channel's place t in its range steepened to t^2 (3 - 2 t)."""
    ix, iy, _, _, w, h = _footprint(img.shape[:2], u, v)
    lo = np.full((len(u), 3), np.inf)
    hi = np.full((len(u), 3), -np.inf)
    for b in range(4):
        yy = np.clip(iy - 1 + b, 0, h - 1)
        for a in range(4):
            t = img[yy, np.clip(ix - 1 + a, 0, w - 1)]
            lo, hi = np.minimum(lo, t), np.maximum(hi, t)
    col = np.clip(bicubic(img, u, v), lo, hi)
    d = hi - lo
    light = (hi.max(axis=1) >= CLIPPED) & (d.max(axis=1) > CLIP_CONTRAST)
    m = light[:, None] & (d > 0)
    t = np.where(m, (col - lo) / np.where(m, d, 1.0), 0.0)
    return np.where(m, lo + d * (t * t * (3.0 - 2.0 * t)), col)


def blend_sample(img, dep, u, v, z, tol, cubic=1.0):
    """Twin of kernels.common.blend_sample: (weighted colour (N, 3), weight (N,)) of a camera
    that sees the points: its 2x2 footprint weighted by each texel's consistency, or, where no
    texel there is an occluder and cubic > 0, bilinear + cubic x (de-ringed Catmull-Rom -
    bilinear, ``bicubic_dering``) with weight 1."""
    ix, iy, fx, fy, w, h = _footprint(img.shape[:2], u, v)
    x0, x1 = np.clip(ix, 0, w - 1), np.clip(ix + 1, 0, w - 1)
    y0, y1 = np.clip(iy, 0, h - 1), np.clip(iy + 1, 0, h - 1)
    col = np.zeros((len(u), 3))
    wsum = np.zeros(len(u))
    for yy, xx, bw in ((y0, x0, (1 - fx) * (1 - fy)), (y0, x1, fx * (1 - fy)), (y1, x0, (1 - fx) * fy),
                       (y1, x1, fx * fy)):
        wt = bw * consistency(dep[yy, xx], z, tol)
        col += img[yy, xx] * wt[:, None]
        wsum += wt
    clean = (wsum >= CUBIC_MIN) & (cubic > 0)
    lin = col[clean] / wsum[clean, None]
    col[clean] = lin + (bicubic_dering(img, u[clean], v[clean]) - lin) * cubic
    wsum[clean] = 1.0
    return col, wsum


def nearest_texel(dep, u, v):
    h, w = dep.shape
    x = np.clip(np.floor(u).astype(np.int64), 0, w - 1)
    y = np.clip(np.floor(v).astype(np.int64), 0, h - 1)
    return dep[y, x]


def depth_sign(o, d, t, cidx, cameras, depth):
    """(camera depth - point z-depth, camera depth) per ray for per-ray camera indices."""
    n = len(o)
    p = o + d * t[:, None]
    sgn = np.full(n, FAR)
    dc = np.full(n, FAR)
    h, w = depth.shape[1:3]
    for c in np.unique(cidx):
        sel = cidx == c
        u, v, z = project(p[sel], cameras[c])
        ok = in_image(u, v, z, w, h)
        dd = nearest_texel(depth[c], u, v)
        idx = np.flatnonzero(sel)
        sgn[idx[ok]] = dd[ok] - z[ok]
        dc[idx[ok]] = dd[ok]
    return sgn, dc


def search(o, d, t_lo, t_hi, cidx, sp: SearchSettings, cameras, depth, t_stop=None):
    """Vectorised twin of kernels.common.search_camera: returns t, found, edge (N,).
    ``t_stop`` (N,): the surface the caller has (t_hi where none): a crossing in a march step
    that spans it counts (as in the kernel) only where the ray is behind at t_stop."""
    n = len(o)
    lo = t_lo.copy()
    hi = t_hi.copy()
    found = np.zeros(n, bool)
    done = np.zeros(n, bool)  # resolved before bisection (hit at t_lo, or no crossing)
    t_out = np.zeros(n)
    if sp.steps > 0:
        s0, _ = depth_sign(o, d, t_lo, cidx, cameras, depth)
        at_lo = s0 <= 0
        t_out[at_lo] = t_lo[at_lo]
        found[at_lo] = True
        done |= at_lo
        prev = t_lo.copy()
        crossed = np.zeros(n, bool)
        for m in range(1, sp.steps + 1):
            f = m / sp.steps
            t = 1.0 / (1.0 / t_lo + f * (1.0 / t_hi - 1.0 / t_lo))
            sg, _ = depth_sign(o, d, t, cidx, cameras, depth)
            hit = ~done & ~crossed & (sg <= 0)
            lo[hit] = prev[hit]
            hi[hit] = t[hit]
            crossed |= hit
            prev = np.where(crossed | done, prev, t)
        found |= crossed
        miss = ~done & ~crossed
        t_out[miss] = t_hi[miss]
        done |= miss
        if t_stop is not None:
            span = ~done & (hi > t_stop)
            if span.any():
                sg, _ = depth_sign(o, d, t_stop, cidx, cameras, depth)
                beyond = span & ((sg > 0) | (lo >= t_stop))  # the kernel's march stops at t_stop
                found[beyond] = False
                t_out[beyond] = t_hi[beyond]
                done |= beyond
    for _ in range(sp.bisect):
        mid = 0.5 * (lo + hi)
        sg, _ = depth_sign(o, d, mid, cidx, cameras, depth)
        front = sg > 0
        lo = np.where(front, mid, lo)
        hi = np.where(front, hi, mid)
        found |= ~front & ~done
    t = np.where(done, t_out, 0.5 * (lo + hi))
    edge = np.zeros(n, bool)
    if sp.steps > 0:
        _, da = depth_sign(o, d, lo, cidx, cameras, depth)
        _, db = depth_sign(o, d, hi, cidx, cameras, depth)
        edge = ~done & (da - db > sp.tol * np.maximum(db, 1e-6) + 1e-6)
    return t, found, edge


def sees_segment(o, d, t_lo, t_hi, cidx, cameras, w, h):
    """Twin of kernels.common.sees_segment for per-ray camera indices: -1 only where no point of
    the ray between t_lo and t_hi lies in front of the camera and projects into its image
    (SEGMENT_MARGIN of slack), else the share of the projected segment inside the image."""
    out = np.full(len(o), -1.0)
    for c in np.unique(cidx):
        sel = np.flatnonzero(cidx == c)
        cam = cameras[c]
        rot, pos, k = cam.pose.rotation, cam.pose.position, cam.intrinsics
        a = (o[sel] + d[sel] * t_lo[sel, None] - pos) @ rot
        b = (o[sel] + d[sel] * t_hi[sel, None] - pos) @ rot
        za, zb = -a[:, 2], -b[:, 2]
        eps = 1e-6 * (np.abs(za) + np.abs(zb)) + 1e-20
        front = (za > eps) | (zb > eps)
        with np.errstate(divide="ignore", invalid="ignore"):
            sa = np.where(za < eps, (eps - za) / (zb - za), 0.0)
            sb = np.where((za >= eps) & (zb < eps), (eps - zb) / (za - zb), 0.0)
        a2 = a + (b - a) * sa[:, None]
        b2 = b + (a - b) * sb[:, None]
        za, zb = np.maximum(-a2[:, 2], eps), np.maximum(-b2[:, 2], eps)
        ua, va = k.fx * a2[:, 0] / za + k.cx, k.cy - k.fy * a2[:, 1] / za
        ub, vb = k.fx * b2[:, 0] / zb + k.cx, k.cy - k.fy * b2[:, 1] / zb
        m = SEGMENT_MARGIN
        t0, t1 = np.zeros(len(sel)), np.ones(len(sel))
        du, dv = ub - ua, vb - va
        for p, q in ((-du, ua + m), (du, w + m - ua), (-dv, va + m), (dv, h + m - va)):  # Liang-Barsky
            with np.errstate(divide="ignore", invalid="ignore"):
                r = q / p
            t0 = np.where(p < 0, np.maximum(t0, r), t0)
            t1 = np.where(p > 0, np.minimum(t1, r), t1)
            t0 = np.where((p == 0) & (q < 0), 1.0, t0)
            t1 = np.where((p == 0) & (q < 0), 0.0, t1)
        out[sel] = np.where(front & (t0 <= t1), t1 - t0, -1.0)
    return out


def focus_depth(o, d, x, cam_x, t_lo, t_hi, sp: SearchSettings, cams, dep, proxies=(), proxy_dep=None, foot=None,
                across=False, foot_near=None, candidates=None):
    """Twin of the kernels' focus_depth: the nearest edge-free crossing among the ``sp.cams``
    cameras nearest to x (or every proxy); for rays that pass behind an occluder or leave the
    nearest camera's view, the EXTRA_SEARCH cameras nearest to ``foot`` of the bracket's
    middle (a function of points (N, 3)) that have part of the bracket in their image, nearest
    first, until one finds a surface (a crossing at t_lo does not count for them) or
    EXTRA_CLEAR that see CLEAR_SHARE of it found no crossing at all; else t_hi.
    ``across``: those cameras look across at the ray (the kernels' foot_view differs from foot);
    then, where they find none, the same from ``foot_near`` (the kernels' foot).
    ``candidates``: (N, 3) feet -> (N, K) camera indices in the order they are tried, -1 for
    none (the kernels' extra_window); None: the EXTRA_SEARCH nearest to each foot."""
    n = len(o)
    best = t_hi.copy()

    edged = np.zeros(n, bool)

    def step(cs, ds, cidx, active, t_min=-1.0):
        t, found, edge = search(o, d, t_lo, t_hi, cidx, sp, cs, ds, t_stop=best)
        edged[:] |= active & edge
        return np.where(active & found & ~edge & (t < best) & (t > t_min), t, best)

    if proxies:
        for c in range(len(proxies)):
            best = step(proxies, proxy_dep, np.full(n, c), np.ones(n, bool))
        return best
    dist = np.linalg.norm(x[:, None, :] - cam_x[None, :, :], axis=-1)
    order = np.lexsort((np.broadcast_to(np.arange(len(cams)), dist.shape), dist), axis=1)
    kmax = min(int(np.clip(sp.cams, 1, 4)), len(cams))
    for q in range(kmax):
        best = step(cams, dep, order[:, q], np.ones(n, bool))
    h, w = dep.shape[1:3]
    leaves = np.zeros(n, bool)
    for c in np.unique(order[:, 0]):
        m = order[:, 0] == c
        for t in (t_lo, t_hi):
            u, v, z = project(o[m] + d[m] * t[m, None], cams[c])
            leaves[m] |= ~in_image(u, v, z, w, h)
    more = (leaves | edged) & (best >= t_hi)
    pm = o + d * (2.0 / (1.0 / t_lo + 1.0 / t_hi))[:, None]
    clear = np.zeros(n, int)
    for side_foot in [foot] + ([foot_near] if across and foot_near is not None else []):
        xm = side_foot(pm)
        if candidates is not None:
            order = candidates(xm)
        else:
            dist = np.linalg.norm(xm[:, None, :] - cam_x[None, :, :], axis=-1)
            order = np.lexsort((np.broadcast_to(np.arange(len(cams)), dist.shape), dist), axis=1)[:, :EXTRA_SEARCH]
        for q in range(order.shape[1]):
            # (only the rays still searching: the same answers, less work)
            i = np.flatnonzero(more & (best >= t_hi) & (clear < EXTRA_CLEAR) & (order[:, q] >= 0))
            share = sees_segment(o[i], d[i], t_lo[i], t_hi[i], order[i, q], cams, w, h)
            i, share = i[share >= 0], share[share >= 0]
            if not len(i):
                continue
            t, found, edge = search(o[i], d[i], t_lo[i], t_hi[i], order[i, q], sp, cams, dep, t_stop=best[i])
            clear[i] += ~found & (share >= CLEAR_SHARE)
            best[i] = np.where(found & ~edge & (t < best[i]) & (t > t_lo[i]), t, best[i])
    return best


def blend(cams, colour, dep, p, x, cam_x, alpha, s, occlusion, tol, valid, cubic=1.0, reliability=False):
    """Twin of the kernels' blend, in the one fallback order: the aperture's cameras that see
    p (coverage 1), else the nearest camera that sees p (FALLBACK_COVERAGE), with occlusion
    then the aperture's cameras that have p in view, else the nearest such camera
    (FALLBACK_COVERAGE), else nothing (0); with occlusion the cameras that see p give
    ``blend_sample`` (Catmull-Rom by weight cubic). ``reliability`` (the focus-plane blend):
    the aperture's colour goes through ``reliability.reliable`` (towards the nearest cameras'
    sample where the cameras disagree). Returns rgb (N, 3), coverage (N,)."""
    n = len(p)
    h, w = colour.shape[1:3]
    dist = np.linalg.norm(x[:, None, :] - cam_x[None, :, :], axis=-1)  # (N, C)
    inside, wgt = aperture_weights(dist, alpha, s)
    if reliability:  # each camera's sample, weight and near weight (r^NEAR_POWER of the aperture ratio)
        dmin = np.min(np.where(inside, dist, alpha), axis=-1, keepdims=True)
        ratio = np.clip((alpha - dist) / np.maximum(alpha - dmin, 1e-30), 0.0, 1.0)
        r_smp, r_w = np.zeros((n, len(cams), 3)), np.zeros((n, len(cams)))
    acc, wsum = np.zeros((n, 3)), np.zeros(n)
    acc_o, wsum_o = np.zeros((n, 3)), np.zeros(n)  # in view, behind the camera's own depth
    dsee = np.full(dist.shape, np.inf)  # distances of the cameras that see p
    dview = np.full(dist.shape, np.inf)  # ... that have p in view
    for c, cam in enumerate(cams):
        u, v, z = project(p, cam)
        view = in_image(u, v, z, w, h) & valid
        seen = view & (nearest_texel(dep[c], u, v) >= z * (1 - tol)) if occlusion else view
        dsee[:, c] = np.where(seen, dist[:, c], np.inf)
        dview[:, c] = np.where(view, dist[:, c], np.inf)
        ok = view & inside[:, c] & (wgt[:, c] > 0)
        if ok.any():
            col = np.zeros((n, 3))
            col[ok] = bilinear(colour[c], u[ok], v[ok]) * wgt[ok, c][:, None]
            m = ok & seen
            if occlusion:  # the depth-mode blend: occluder texels weigh less, clean footprints Catmull-Rom
                cs, ws = blend_sample(colour[c], dep[c], u[m], v[m], z[m], tol, cubic)
                acc[m] += cs * wgt[m, c][:, None]
                wsum[m] += ws * wgt[m, c]
            else:
                acc[m] += col[m]
                wsum[m] += wgt[m, c]
                if reliability:
                    r_smp[m, c] = col[m] / wgt[m, c][:, None]
                    r_w[m, c] = wgt[m, c]
            m = ok & ~seen
            acc_o[m] += col[m]
            wsum_o[m] += wgt[m, c]
    rgb = np.zeros((n, 3))
    cov = np.zeros(n)
    done = wsum > 0
    rgb[done] = acc[done] / wsum[done, None]
    if reliability:
        rgb[done] = reliable(r_smp[done], r_w[done], near_weight(ratio[done]), dist[done])[0]
    cov[done] = 1.0

    def nearest(sel, d):
        near = np.argmin(d, axis=1)  # ties: the lower index
        sel = sel & np.isfinite(d[np.arange(n), near])
        for c in np.unique(near[sel]):
            m = sel & (near == c)
            u, v, _ = project(p[m], cams[c])
            rgb[m] = bilinear(colour[c], u, v)
            cov[m] = FALLBACK_COVERAGE
        return sel

    done |= nearest(~done, dsee)
    if occlusion:  # nobody sees p: the aperture's cameras that have it in view, else the nearest such
        m = ~done & (wsum_o > 0)
        rgb[m] = acc_o[m] / wsum_o[m, None]
        cov[m] = FALLBACK_COVERAGE
        done |= m
        nearest(~done, dview)
    return rgb, cov


def finish(rgb, cov, t_f, valid, k: Intrinsics):
    """Frame outputs as the host returns them: uncovered pixels extended, rgb clipped."""
    rgb[~valid] = 0
    cov[~valid] = 0
    depth_out = np.where(cov > 0, t_f, 0.0)
    h, w = k.height, k.width
    rgb = extend(rgb.reshape(h, w, 3), depth_out.reshape(h, w), cov.reshape(h, w))
    return (np.clip(rgb, 0, 1).astype(np.float32), depth_out.reshape(h, w).astype(np.float32),
            cov.reshape(h, w).astype(np.float32))
