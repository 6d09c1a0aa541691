"""The seed's light-field renderer (dissertation sections 7.3-7.6.1), frozen, in NumPy.

A baseline for the benchmark: it must not move when lfplay's kernels do, so it
imports nothing from lfplay (NumPy only) and takes plain arrays. Do not "improve" it: the
point of the row is the seed's algorithm as written.

What it does, per output pixel (seed 7.6.1):

1. Cast the viewer's ray; find where it meets the camera surface (the "UV plane"): ``x``.
2. Take the camera closest to ``x`` (the seed's "closest camera").
3. Bisection on the focus distance between ``near`` and ``far``: start in the middle, put
   the point on the ray at that focus distance, project it into the closest camera, read
   that camera's depth there (nearest texel) and compare it with the point's own depth in
   that camera; deeper surface -> the focus moves away (the lower bound comes up), nearer
   -> it moves towards the rig (the upper bound comes down). ``iterations`` halvings.
   (The text says "halfway between its current position and the maximum/minimum focus
   distance"; with the O(log n) claim that follows, we read it as interval halving.)
4. Every camera within the aperture radius ``alpha`` of ``x`` samples the focused point
   (bilinear; a camera whose image does not contain the point is skipped) with the seed
   7.4 weight ``(alpha - |x - c|)^s``; the weighted mean is the pixel. No occlusion test.
5. Fallback when no camera of the aperture saw the point: the nearest camera to ``x``
   whose image contains it; if none does, the nearest camera's image sampled with clamped
   coordinates (the border texels stretched, as a clamped texture lookup in the seed's
   shader does).

Focus-plane mode (seed 7.4) is step 4 with the point at a fixed focus distance.

Surfaces: the seed describes a plane (focus planes parallel to it, distances along its
normal). For sphere rigs (which the seed only mentions) the same steps run with ``x`` the
ray's crossing of the sphere in the cameras' viewing direction (entering for cameras facing
in, leaving for cameras facing out) and focus distances measured along the ray from ``x``;
a ray that misses the sphere takes the sphere point nearest the line as ``x`` and measures
its focus distances from the line's point nearest the centre.

Pixel conventions match lfplay's (pixel centres at +0.5, camera looks down -z, y up;
z-depth maps; depth that is 0, negative, NaN, inf or >= 1e9 means nothing there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

NO_SURFACE = 1.0e9


@dataclass
class SeedRig:
    """Plain-array light field.

    positions (C, 3), rotations (C, 3, 3) world_from_camera, intrinsics (C, 4) fx fy cx cy,
    colour (C, H, W, 3) float, depth (C, H, W) z-depth or None. surface: {"kind": "plane",
    "origin", "normal" (towards the viewer, cameras look along -normal), "u_axis", "v_axis"}
    or {"kind": "sphere", "center", "radius", "facing"}.
    """

    positions: np.ndarray
    rotations: np.ndarray
    intrinsics: np.ndarray
    colour: np.ndarray
    depth: np.ndarray | None
    surface: dict
    spacing: float

    @classmethod
    def from_arrays(cls, positions, rotations, intrinsics, colour, depth, surface, spacing=None):
        pos = np.asarray(positions, np.float64)
        if spacing is None:
            d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            d[np.arange(len(pos)), np.arange(len(pos))] = np.inf
            spacing = float(np.median(d.min(axis=1))) if len(pos) > 1 else 1.0
        dep = None
        if depth is not None:
            dep = np.asarray(depth, np.float64)
            dep = np.where(np.isfinite(dep) & (dep > 0) & (dep < NO_SURFACE), dep, np.inf)
        return cls(pos, np.asarray(rotations, np.float64), np.asarray(intrinsics, np.float64),
                   np.asarray(colour, np.float32), dep, {k: (np.asarray(v, np.float64) if k not in ("kind", "facing")
                                                             and not np.isscalar(v) else v) for k, v in surface.items()},
                   float(spacing))


def _rays(position, rotation, k, width, height):
    fx, fy, cx, cy = k
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    d = np.stack([(u - cx) / fx, -(v - cy) / fy, -np.ones_like(u)], -1).reshape(-1, 3) @ np.asarray(rotation).T
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(np.asarray(position, np.float64), d.shape), d


def _project(rig: SeedRig, c, p):
    """Points (N, 3) into camera(s) c (scalar or (N,)): u, v, z."""
    q = np.einsum("ni,nij->nj", p - rig.positions[c], rig.rotations[c]) if np.ndim(c) else (p - rig.positions[c]) @ rig.rotations[c]
    k = rig.intrinsics[c]
    z = -q[:, 2]
    zs = np.where(z > 1e-12, z, 1.0)
    fx, fy, cx, cy = (k[..., i] for i in range(4))
    return fx * q[:, 0] / zs + cx, cy - fy * q[:, 1] / zs, z


def _inside(rig, u, v, z):
    h, w = rig.colour.shape[1:3]
    return (z > 1e-12) & (u >= 0) & (v >= 0) & (u <= w) & (v <= h)


def _bilinear(img, c, u, v):
    """Clamped bilinear lookup of image(s) img[c] at (u, v); c scalar or (N,)."""
    h, w = img.shape[1:3]
    x, y = u - 0.5, v - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    xa, xb = np.clip(x0, 0, w - 1), np.clip(x0 + 1, 0, w - 1)
    ya, yb = np.clip(y0, 0, h - 1), np.clip(y0 + 1, 0, h - 1)
    a = img[c, ya, xa] * (1 - fx) + img[c, ya, xb] * fx
    b = img[c, yb, xa] * (1 - fx) + img[c, yb, xb] * fx
    return a * (1 - fy) + b * fy


def _surface_point(rig: SeedRig, o, d):
    """Per ray: x (N, 3), the point of the camera surface that picks the cameras and the
    aperture, and b (N, 3), the point on the ray that sphere focus distances start from
    (the same point, except for a ray that misses the sphere: x is then the sphere point
    nearest the line, b the line's point nearest the centre)."""
    s = rig.surface
    if s["kind"] == "plane":
        n = s["normal"]
        dn = d @ n
        dn = np.where(np.abs(dn) < 1e-12, -1e-12, dn)
        t = -((o - s["origin"]) @ n) / dn
        x = o + d * t[:, None]
        return x, x
    c, r = s["center"], float(s["radius"])
    oc = o - c
    b = np.einsum("ni,ni->n", oc, d)
    cc = np.einsum("ni,ni->n", oc, oc) - r * r
    disc = b * b - cc
    root = np.sqrt(np.maximum(disc, 0.0))
    t = -b - root if s["facing"] == "in" else -b + root  # entering (in) / leaving (out)
    x = o + d * t[:, None]
    base = x.copy()
    miss = disc < 0
    if miss.any():
        base[miss] = o[miss] + d[miss] * (-b[miss])[:, None]
        m = base[miss] - c
        x[miss] = c + m / np.maximum(np.linalg.norm(m, axis=-1, keepdims=True), 1e-12) * r
    return x, base


def _focus_point(rig: SeedRig, o, d, base, f):
    """The point on each ray at focus distance f (N,): the focus plane's crossing (plane),
    or base + d f (sphere). Returns points and a validity mask (in front of the viewer)."""
    s = rig.surface
    if s["kind"] == "plane":
        n = s["normal"]
        dn = d @ n
        dn_s = np.where(np.abs(dn) < 1e-12, -1e-12, dn)
        t = (-f - (o - s["origin"]) @ n) / dn_s
        return o + d * t[:, None], t > 0
    p = base + d * f[:, None]
    t = np.einsum("ni,ni->n", p - o, d)
    return p, t > 0


def render(rig: SeedRig, position, rotation, k, width, height, *, focus="depth", near=None, far=None,
           alpha=None, s=4.0, iterations=16):
    """The seed's render of the view (position, world_from_camera rotation, k = fx fy cx cy).

    focus: "depth" (7.6.1) or a focus distance (7.4). near/far: the focus search range
    (default: the finite depth of the light field). alpha: aperture radius in world units
    (default 1.5 camera spacings). Returns rgb (H, W, 3) float32 and a dict of per-pixel
    masks (H, W): "fallback" (no aperture camera saw the point), "clamped" (not even the
    fallback camera did; border texels stretched).
    """
    o, d = _rays(position, rotation, k, width, height)
    o = np.ascontiguousarray(o)
    n = len(d)
    x, base = _surface_point(rig, o, d)
    dist = np.linalg.norm(x[:, None, :] - rig.positions[None], axis=-1)  # (N, C)
    nearest = np.argmin(dist, axis=1)
    alpha = 1.5 * rig.spacing if alpha is None else float(alpha)
    if focus == "depth":
        if rig.depth is None:
            raise ValueError("seed render: focus='depth' needs depth maps")
        fin = rig.depth[np.isfinite(rig.depth)]
        near = float(fin.min()) if near is None else float(near)
        far = float(fin.max()) if far is None else float(far)
        lo, hi = np.full(n, near), np.full(n, far)
        h, w = rig.depth.shape[1:3]
        for _ in range(int(iterations)):
            f = 0.5 * (lo + hi)
            p, ok = _focus_point(rig, o, d, base, f)
            u, v, z = _project(rig, nearest, p)
            xi = np.clip(np.floor(u).astype(np.int64), 0, w - 1)
            yi = np.clip(np.floor(v).astype(np.int64), 0, h - 1)
            dc = rig.depth[nearest, yi, xi]
            further = ~ok | (dc > z)  # the surface is beyond the point: focus moves away
            lo = np.where(further, f, lo)
            hi = np.where(further, hi, f)
        f = 0.5 * (lo + hi)
    else:
        f = np.full(n, float(focus))
    p, valid = _focus_point(rig, o, d, base, f)
    acc = np.zeros((n, 3))
    wsum = np.zeros(n)
    for c in range(len(rig.positions)):
        wc = np.where(dist[:, c] < alpha, np.maximum(alpha - dist[:, c], 0.0) ** s, 0.0)
        sel = np.flatnonzero(valid & (wc > 0))
        if not len(sel):
            continue
        u, v, z = _project(rig, c, p[sel])
        ok = _inside(rig, u, v, z)
        sel, u, v = sel[ok], u[ok], v[ok]
        acc[sel] += _bilinear(rig.colour, c, u, v) * wc[sel, None]
        wsum[sel] += wc[sel]
    rgb = np.zeros((n, 3))
    have = wsum > 0
    rgb[have] = acc[have] / wsum[have, None]
    fb = valid & ~have
    clamped = np.zeros(n, bool)
    if fb.any():
        idx = np.flatnonzero(fb)
        order = np.argsort(dist[idx], axis=1)
        chosen = np.full(len(idx), -1)
        for j in range(order.shape[1]):  # nearest camera whose image holds the point
            todo = chosen < 0
            if not todo.any():
                break
            c = order[todo, j]
            u, v, z = _project(rig, c, p[idx[todo]])
            ok = _inside(rig, u, v, z)
            chosen[np.flatnonzero(todo)[ok]] = c[ok]
        none = chosen < 0
        chosen[none] = order[none, 0]  # no camera saw it: stretch the nearest camera's border
        clamped[idx[none]] = True
        u, v, z = _project(rig, chosen, p[idx])
        good = z > 1e-12
        rgb[idx[good]] = _bilinear(rig.colour, chosen[good], u[good], v[good])
    rgb = np.clip(rgb, 0.0, 1.0).reshape(height, width, 3).astype(np.float32)
    return rgb, {"fallback": fb.reshape(height, width), "clamped": clamped.reshape(height, width)}


def nearest_camera(rig: SeedRig, position, rotation, k, width, height):
    """The control: the capture image of the camera nearest the viewer, turned to the view's
    orientation and field of view (each view ray's direction looked up in that image, as if
    the scene were at infinity; clamped at the border; black behind it). Nearest among the
    cameras that look within 30 degrees of the view's direction (all of them on a planar
    rig), else the one that looks closest to it. Returns rgb and the camera index."""
    fwd = -np.asarray(rotation, np.float64)[:, 2]
    cam_fwd = -rig.rotations[:, :, 2]
    agree = cam_fwd @ fwd
    dist = np.linalg.norm(rig.positions - np.asarray(position, np.float64), axis=-1)
    ok = agree > np.cos(np.radians(30.0))
    c = int(np.argmin(np.where(ok, dist, np.inf))) if ok.any() else int(np.argmax(agree))
    _, d = _rays(position, rotation, k, width, height)
    p = rig.positions[c] + d
    u, v, z = _project(rig, c, p)
    rgb = np.zeros((len(d), 3), np.float32)
    ok = z > 1e-12
    rgb[ok] = _bilinear(rig.colour, c, u[ok], v[ok])
    return rgb.reshape(height, width, 3), c
