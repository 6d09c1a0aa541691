"""NumPy twins of kernels/raycast.py (what ``lfplay.playback.geometry_query`` launches), in
float64, for tests: the same cameras, the same steps.

``cams`` is (pos (C, 3) relative to the state's origin, camera_from_world (C, 3, 3),
k (C, 4) = (fx, fy, cx, cy), depth (C, H, W) with 1e30 for nothing there).
"""

from __future__ import annotations

import numpy as np

FAR = 1.0e30


def state_cameras(state):
    """The arrays a frame state uploaded for the kernels, back on the host (float64): the
    colour cameras' with depth, else the depth proxies'."""
    if getattr(state, "has_depth", False):
        pos, rot, k, dep = state.cam_pos, state.cam_rot, state.cam_k, state.depth
    elif getattr(state, "proxies", None):
        pos, rot, k, dep = state.p_pos, state.p_rot, state.p_k, state.p_dep
    else:
        raise ValueError("the state has no depth to query")
    return (pos.numpy().astype(np.float64), rot.numpy().astype(np.float64), k.numpy().astype(np.float64),
            dep.numpy().astype(np.float64))


def _sign(q0, q1, t, k, d):
    """(camera depth - point z, camera depth) per ray at parameter t (FAR outside the image)."""
    q = q0 + q1 * t[:, None]
    z = -q[:, 2]
    h, w = d.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k[0] * q[:, 0] / z + k[2]
        v = k[3] - k[1] * q[:, 1] / z
    ok = (z > 1e-20) & (u >= 0) & (v >= 0) & (u <= w) & (v <= h)
    x = np.clip(np.floor(np.where(ok, u, 0)).astype(int), 0, w - 1)
    y = np.clip(np.floor(np.where(ok, v, 0)).astype(int), 0, h - 1)
    dc = d[y, x]
    return np.where(ok, dc - z, FAR), np.where(ok, dc, FAR)


def _unproject(pos, rot, k, x, y, z):
    q = np.stack([(x + 0.5 - k[2]) / k[0] * z, -(y + 0.5 - k[3]) / k[1] * z, -z], -1)
    return pos + q @ rot  # rot is camera_from_world: world = pos + rot^T q


def depth_normal(cams, c, x, y):
    """(normal (3,), spacing) at texel (x, y) of camera c (the kernel's depth_normal)."""
    pos, rot, ks, dep = cams
    d = dep[c]
    h, w = d.shape
    z0 = d[y, x]
    if z0 >= FAR:
        return np.zeros(3), 0.0
    p0 = _unproject(pos[c], rot[c], ks[c], x, y, z0)
    tx = ty = np.zeros(3)
    for axis in (0, 1):
        best = 1e30
        for s in (0, 1):
            xn, yn = (x - 1 + 2 * s, y) if axis == 0 else (x, y - 1 + 2 * s)
            if 0 <= xn < w and 0 <= yn < h:
                zn = d[yn, xn]
                if zn < FAR and abs(zn - z0) < best:
                    best = abs(zn - z0)
                    t = (_unproject(pos[c], rot[c], ks[c], xn, yn, zn) - p0) * (2 * s - 1)
                    if axis == 0:
                        tx = t
                    else:
                        ty = t
    n = np.cross(tx, ty)
    ln = np.linalg.norm(n)
    if ln < 1e-20:
        return np.zeros(3), 0.0
    n = n / ln
    if n @ (pos[c] - p0) < 0:
        n = -n
    return n, max(np.linalg.norm(tx), np.linalg.norm(ty))


def raycast(cams, origins, dirs, max_dist, steps: int = 64, bisect: int = 12, tol: float = 0.03):
    """(distance (N,), FAR on a miss; normal (N, 3)) as kernels/raycast.raycast computes them."""
    pos, rot, ks, dep = cams
    o = np.asarray(origins, np.float64)
    d = np.asarray(dirs, np.float64)
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = len(o)
    t_hi = np.broadcast_to(np.asarray(max_dist, np.float64), (n,))
    best = np.full(n, FAR)
    best_c = np.full(n, -1)
    for c in range(len(pos)):
        q0 = (o - pos[c]) @ rot[c].T
        q1 = d @ rot[c].T
        k, dc = ks[c], dep[c]
        s0, _ = _sign(q0, q1, np.zeros(n), k, dc)
        active = s0 > 0
        lo, hi = np.zeros(n), t_hi.copy()
        found = np.zeros(n, bool)
        prev = np.zeros(n)
        for m in range(1, steps + 1):
            t = t_hi * m / steps
            s, _ = _sign(q0, q1, t, k, dc)
            new = active & ~found & (s <= 0)
            lo = np.where(new, prev, lo)
            hi = np.where(new, t, hi)
            found |= new
            prev = np.where(found, prev, t)
        for _ in range(bisect):
            mid = 0.5 * (lo + hi)
            s, _ = _sign(q0, q1, mid, k, dc)
            lo = np.where(s > 0, mid, lo)
            hi = np.where(s > 0, hi, mid)
        t = 0.5 * (lo + hi)
        _, a = _sign(q0, q1, lo, k, dc)
        _, b = _sign(q0, q1, hi, k, dc)
        edge = a - b > tol * np.maximum(b, 1e-6) + 1e-6
        win = active & found & ~edge & (t < best)
        best = np.where(win, t, best)
        best_c = np.where(win, c, best_c)
    normals = np.zeros((n, 3))
    for i in np.flatnonzero(best_c >= 0):
        c = best_c[i]
        p = o[i] + d[i] * best[i]
        q = rot[c] @ (p - pos[c])
        z = -q[2]
        h, w = dep[c].shape
        u = ks[c][0] * q[0] / z + ks[c][2] if z > 1e-20 else -1e9
        v = ks[c][3] - ks[c][1] * q[1] / z if z > 1e-20 else -1e9
        nv, _ = depth_normal(cams, c, int(np.clip(np.floor(u), 0, w - 1)), int(np.clip(np.floor(v), 0, h - 1)))
        if nv @ d[i] > 0:
            nv = -nv
        normals[i] = nv if np.linalg.norm(nv) > 0 else -d[i]
    return best, normals


def collide_sphere(cams, centres, radii, max_side: int = 24):
    """(distance (N,), FAR where no surface; normal (N, 3); contact point (N, 3)) as
    kernels/raycast.collide_sphere computes them."""
    pos, rot, ks, dep = cams
    cs = np.atleast_2d(np.asarray(centres, np.float64))
    rs = np.broadcast_to(np.asarray(radii, np.float64), (len(cs),))
    out_d = np.full(len(cs), FAR)
    out_n = np.zeros((len(cs), 3))
    out_p = cs.copy()
    h, w = dep.shape[1:]
    for i, (ctr, r) in enumerate(zip(cs, rs)):
        best, bc, bx, by, bs = FAR, -1, 0, 0, 1
        for c in range(len(pos)):
            k = ks[c]
            q = rot[c] @ (ctr - pos[c])
            z = -q[2]
            if z - r <= 1e-6:
                continue
            u, v = k[0] * q[0] / z + k[2], k[3] - k[1] * q[1] / z
            pr = r * max(k[0], k[1]) / (z - r)
            x0, x1 = max(int(np.floor(u - pr)), 0), min(int(np.floor(u + pr)), w - 1)
            y0, y1 = max(int(np.floor(v - pr)), 0), min(int(np.floor(v + pr)), h - 1)
            if x0 > x1 or y0 > y1:
                continue
            stride = max(1, (max(x1 - x0, y1 - y0) + max_side) // max_side)
            ys, xs = np.meshgrid(np.arange(y0, y1 + 1, stride), np.arange(x0, x1 + 1, stride), indexing="ij")
            zt = dep[c][ys, xs]
            ok = zt < FAR
            if not ok.any():
                continue
            p = _unproject(pos[c], rot[c], k, xs[ok], ys[ok], zt[ok])
            dd = np.linalg.norm(p - ctr, axis=1)
            j = int(np.argmin(dd))
            if dd[j] < best:
                best, bc, bx, by, bs = dd[j], c, int(xs[ok][j]), int(ys[ok][j]), stride
        if bc < 0 or best >= 4 * r:
            continue
        p = _unproject(pos[bc], rot[bc], ks[bc], bx, by, dep[bc][by, bx])
        ns, spacing = depth_normal(cams, bc, bx, by)
        dist, n, cp = best, (ctr - p) / max(best, 1e-20), p
        if np.linalg.norm(ns) > 0:
            sd = (ctr - p) @ ns
            lat = np.linalg.norm(ctr - p - ns * sd)
            if lat <= 1.5 * spacing * bs or (sd < 0 and lat < 0.5 * r):
                dist, n, cp = sd, ns, ctr - ns * sd
        out_d[i], out_n[i], out_p[i] = dist, n, cp
    return out_d, out_n, out_p
