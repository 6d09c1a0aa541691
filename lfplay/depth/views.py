"""The inputs of depth estimation: views and cameras as the stages read them.

Beneath every other module of ``lfplay.depth``: grey images and their gradients, the
relative pose of two cameras, the neighbours a camera is matched against, the planes of a
sweep (uniform in inverse depth), bilinear sampling and resizing, and :class:`Pyramid` (each
view downscaled and its gradients computed once, shared by every camera it serves)."""

from __future__ import annotations

import math

import numpy as np

from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics


def grey(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img, np.float32)
    return (a[..., 0] + a[..., 1] + a[..., 2]) * np.float32(1.0 / 3.0)


def gradients(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) central-difference gradients (gx, gy, 0) of the grey image, per pixel."""
    g = grey(img)
    out = np.zeros(g.shape + (3,), np.float32)
    out[:, 1:-1, 0] = 0.5 * (g[:, 2:] - g[:, :-2])
    out[1:-1, :, 1] = 0.5 * (g[2:] - g[:-2])
    return out


def relative(ref: Camera, nb: Camera) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) with p_nb = R p_ref + t for camera-space points (OpenGL axes)."""
    rr, rn = ref.pose.rotation, nb.pose.rotation
    return rn.T @ rr, rn.T @ (ref.pose.position - nb.pose.position)


def neighbours(cameras: list[Camera], i: int, k: int, spread: float = 0.0) -> list[int]:
    """Up to k cameras around camera i that look the same way (forward within 75 degrees).

    ``spread`` 0: the k nearest centres. ``spread`` > 0: among the cameras within ``spread``
    times the nearest one's distance, the farthest in each of k direction sectors around
    camera i (longer baselines in every direction: finer depth, the same cost)."""
    p = np.array([c.pose.position for c in cameras])
    f = np.array([c.pose.forward for c in cameras])
    dist = np.linalg.norm(p - p[i], axis=1)
    ok = (f @ f[i] > math.cos(math.radians(75))) & (np.arange(len(cameras)) != i) & (dist > 0)
    order = [int(j) for j in np.argsort(dist, kind="stable") if ok[j]]
    if spread <= 0 or len(order) <= k:
        return order[:k]
    cand = [j for j in order if dist[j] <= spread * dist[order[0]] * (1 + 1e-9)]
    if len(cand) <= k:
        return order[:k]
    r = cameras[i].pose.rotation
    rel = (p[cand] - p[i]) @ r
    ang = np.arctan2(rel[:, 1], rel[:, 0])
    sector = np.floor(((ang + math.pi / k) % (2 * math.pi)) / (2 * math.pi / k)).astype(int) % k
    out = []
    for sct in range(k):
        m = [n for n in range(len(cand)) if sector[n] == sct]
        if m:
            out.append(cand[max(m, key=lambda n: (dist[cand[n]], -n))])
    for j in order:  # sectors left empty: the nearest unused
        if len(out) >= k:
            break
        if j not in out:
            out.append(j)
    return out


def kvec(k: Intrinsics) -> np.ndarray:
    return np.array([k.fx, k.fy, k.cx, k.cy], np.float64)


def plane_count(ref: Camera, nbs: list[Camera], near: float, far: float, step_px: float = 0.5) -> int:
    """Planes for ``step_px`` pixels per plane at the farthest neighbour (32..128)."""
    k = ref.intrinsics
    base = max((float(np.linalg.norm(relative(ref, n)[1][:2])) for n in nbs), default=0.0)
    span = max(k.fx, k.fy) * base * (1.0 / near - 1.0 / far)
    return int(np.clip(math.ceil(span / step_px) + 1, 32, 128))


def inverse_planes(near: float, far: float, n: int) -> np.ndarray:
    """n inverse depths uniform from 1/far to 1/near."""
    if not (0 < near < far and math.isfinite(far)):
        raise Error(f"depth estimate: expected 0 < near < far (finite), got {near!r}, {far!r}")
    return np.linspace(1.0 / far, 1.0 / near, n)


def bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    h, w = img.shape[:2]
    x = np.clip(u - 0.5, 0, w - 1)
    y = np.clip(v - 0.5, 0, h - 1)
    x0 = np.clip(np.floor(x).astype(np.int64), 0, max(w - 2, 0))
    y0 = np.clip(np.floor(y).astype(np.int64), 0, max(h - 2, 0))
    fx = (x - x0)[..., None]
    fy = (y - y0)[..., None]
    x1 = np.minimum(x0 + 1, w - 1)
    y1 = np.minimum(y0 + 1, h - 1)
    a = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    b = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return (a * (1 - fy) + b * fy).astype(np.float32)


def upsample_inv(inv: np.ndarray, shape) -> np.ndarray:
    """(h, w) -> ``shape``, bilinear (pixel centres aligned)."""
    h, w = inv.shape
    hh, ww = shape
    if (h, w) == (hh, ww):
        return np.asarray(inv, np.float64)
    u = (np.arange(ww) + 0.5) * w / ww
    v = (np.arange(hh) + 0.5) * h / hh
    uu, vv = np.meshgrid(u, v)
    return bilinear(np.asarray(inv, np.float64)[..., None], uu, vv)[..., 0].astype(np.float64)


def downscale(img: np.ndarray, f: int) -> np.ndarray:
    if f <= 1:
        return np.asarray(img, np.float32)
    h, w = img.shape[:2]
    h2, w2 = h // f, w // f
    a = np.asarray(img, np.float32)[: h2 * f, : w2 * f]
    return a.reshape(h2, f, w2, f, -1).mean(axis=(1, 3))


def scale_camera(c: Camera, f: int) -> Camera:
    if f == 1:
        return c
    k = c.intrinsics
    return Camera(c.pose, Intrinsics(k.width // f, k.height // f, k.fx / f, k.fy / f, k.cx / f, k.cy / f), c.name)


def scaled_cameras(cameras, f: int):
    out = []
    for c in cameras:
        k = c.intrinsics
        out.append(Camera(c.pose, k.scaled(k.width // f, k.height // f), c.name))
    return out


def central_camera(cameras: list[Camera]) -> int:
    """The camera nearest the centroid of the camera centres."""
    p = np.array([c.pose.position for c in cameras])
    return int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))


class Pyramid:
    """The views at each level's downscale factor (box filter, intrinsics scaled exactly), with
    their gradients, computed once per view and level and shared by every reference."""

    def __init__(self, cameras: list[Camera], images, factors: list[int]):
        self.cameras, self.images, self.factors = cameras, images, factors
        self._img: dict = {}
        self._grad: dict = {}
        self._cams = {f: [scale_camera(c, f) for c in cameras] for f in factors}

    def cams(self, f: int) -> list[Camera]:
        return self._cams[f]

    def image(self, f: int, i: int) -> np.ndarray:
        key = (f, i)
        if key not in self._img:
            src = np.asarray(self.images[i], np.float32)[..., :3] if f == 1 else None
            if src is None:  # halve the next finer level (the same box filter as one step)
                finer = f // 2
                src = downscale(self.image(finer, i), 2)
            self._img[key] = np.ascontiguousarray(src, np.float32)
        return self._img[key]

    def grad(self, f: int, i: int) -> np.ndarray:
        key = (f, i)
        if key not in self._grad:
            self._grad[key] = gradients(self.image(f, i))
        return self._grad[key]

    def release(self, f: int) -> None:
        """Forget level ``f``'s views (finer levels need their own only)."""
        for d in (self._img, self._grad):
            for key in [k for k in d if k[0] == f]:
                del d[key]
