"""Per-camera depth estimated from the views themselves (``--depth estimate``).

For one camera (the reference), a plane sweep over its nearest neighbours:

1. cost volume: for D fronto-parallel planes of the reference, uniform in inverse depth
   between ``near`` and ``far``, each reference pixel's point on the plane is projected into
   each neighbour; the per-neighbour cost is the truncated colour + gradient difference
   (Hosni et al. 2011: ``(1 - alpha) min(|dI|, tau_c) + alpha min(|d grad|, tau_g)``), and
   the neighbours' costs are combined robustly (the mean of the best half, so neighbours
   that see an occluder at that pixel do not count). Warp kernel
   ``lfplay.kernels.depth_estimate.sweep_cost``; :func:`cost_volume_numpy` is its NumPy
   reference (the tests compare them);
2. edge-aware filtering: every cost slice is smoothed by a guided filter with the
   reference's grey image as the guide (cost-volume filtering, Hosni et al.), so the
   support follows colour edges instead of blurring depth across them;
3. winner takes all per pixel, with a parabola through the neighbouring planes' costs for
   sub-plane precision, then a 3x3 median.

For all the cameras of a capture (:func:`estimate_depth`), only the first camera (the one
nearest the centroid, and any camera far from every camera estimated before it) pays for
the whole sweep: the others are taken in :func:`propagation_order`, each seeded with its two
nearest estimated cameras' depth forward-warped into it (:func:`warp_inverse_depth`, the
holes an occluder uncovers filled with background, :func:`fill_background`), and matched on
only ``band`` planes per pixel around that seed (``band_cost``: each pixel its own planes),
then filtered and refined as above. The seed is within a plane or two of the answer almost
everywhere, so the band finds what the whole sweep would, for a fraction of the planes.
The band's planes are relative to each pixel's seed; the guided filter then averages a
correction over its window, so a seed's own noise at the scale of that window passes
through: a warped full-resolution depth has little, an upsampled coarse one much (which is
why the pyramid below smooths its seed first).

``coarse_size`` > 0 adds a resolution pyramid to the full sweep (for large views): the sweep
on views halved while their shorter side stays at least ``coarse_size``, then at each finer
level a band around the coarser estimate, smoothed and split at its edges
(:func:`band_planes`).

The bracket ``(near, far)`` is the importer's where the data states one (the HCI
benchmark's disparity range), else :func:`auto_bracket` finds it with a coarse sweep over a
wide range on downscaled views. :func:`photo_consistent_focus` uses the same machinery for
the default focus distance of depthless imports.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from lfplay import warp_init
from lfplay.device import DEFAULT_DEVICE
from lfplay.errors import Error
from lfplay.geometry.camera import Camera, Intrinsics
from lfplay.parallel import default_threads, run_bands

MAX_NEIGHBOURS = 16  # the kernel's limit (lfplay.kernels.depth_estimate.MAX_NEIGHBOURS)


@dataclass
class EstimateSettings:
    """Knobs of the estimate (defaults used by ``--depth estimate``).

    Attributes:
        neighbours: cameras matched against each reference (up to 16).
        spread: 0, the nearest centres; > 0, spread over directions within ``spread`` times
            the nearest distance (``neighbours``).
        keep: neighbours' costs averaged per pixel and plane (the smallest); 0: half of them.
        planes: planes of the full sweep at the coarsest level (0: from the disparity span,
            half a pixel per plane at the farthest neighbour, 32..128).
        tau_c, tau_g, alpha: truncations of the colour and gradient terms, and their mix.
        radius: guided-filter radius in pixels at full resolution (0: 9 px at 512 px, scaled
            with the image); each level scales it with its size.
        eps: guided-filter regulariser.
        max_size: views whose shorter side is larger are estimated downscaled to about this
            size (box filter), and the depth upsampled (bilinear in inverse depth).
        coarse_size: the full sweep runs on views halved while their shorter side stays at
            least this (a pyramid of box-filtered halvings); each finer level then matches only
            ``band`` planes per pixel around the coarser estimate. 0: one full sweep at full
            resolution (no pyramid).
        band: planes per pixel at each finer level (odd, at least 3).
        band_step: their spacing, in pixels of that level at the farthest neighbour.
        refine_neighbours: neighbours in the band (0: ``neighbours``): the nearest of the full
            sweep's.
        propagate: :func:`estimate_depth` seeds each camera with its estimated neighbours'
            depth and matches only the band (module docstring); False: the full sweep for every
            camera.
        reach: a camera whose nearest estimated camera is farther than ``reach`` times its own
            nearest-neighbour distance gets the full sweep instead.
    """

    neighbours: int = 8
    spread: float = 2.9
    keep: int = 0
    planes: int = 0
    tau_c: float = 7.0 / 255.0
    tau_g: float = 2.0 / 255.0
    alpha: float = 0.9
    radius: int = 0
    eps: float = 1e-4
    max_size: int = 1024
    coarse_size: int = 0
    band: int = 7
    band_step: float = 0.5
    refine_neighbours: int = 0
    propagate: bool = True
    reach: float = 1.5


# ------------------------------------------------------------------------------ inputs
def _grey(img: np.ndarray) -> np.ndarray:
    a = np.asarray(img, np.float32)
    return (a[..., 0] + a[..., 1] + a[..., 2]) * np.float32(1.0 / 3.0)


def gradients(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) central-difference gradients (gx, gy, 0) of the grey image, per pixel."""
    g = _grey(img)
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


def _kvec(k: Intrinsics) -> np.ndarray:
    return np.array([k.fx, k.fy, k.cx, k.cy], np.float64)


def plane_count(ref: Camera, nbs: list[Camera], near: float, far: float, step_px: float = 0.5) -> int:
    """Planes for ``step_px`` pixels per plane at the farthest neighbour (32..128)."""
    k = ref.intrinsics
    base = max((float(np.linalg.norm(relative(ref, n)[1][:2])) for n in nbs), default=0.0)
    span = max(k.fx, k.fy) * base * (1.0 / near - 1.0 / far)
    return int(np.clip(math.ceil(span / step_px) + 1, 32, 128))


# --------------------------------------------------------------------------- cost volume
def cost_volume_numpy(ref_img, ref_cam: Camera, nb_imgs, nb_cams, inv_z, s: EstimateSettings) -> np.ndarray:
    """NumPy reference of ``sweep_cost`` (``inv_z`` (D,): every pixel on the same planes) and
    of ``band_cost`` (``inv_z`` (D, H, W): each pixel's own planes): (D, H, W) float32 cost volume."""
    ref_img = np.asarray(ref_img, np.float32)
    h, w = ref_img.shape[:2]
    rg = gradients(ref_img)
    k = _kvec(ref_cam.intrinsics)
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ray = np.stack([(jj - k[2]) / k[0], -(ii - k[3]) / k[1], -np.ones_like(jj)], axis=-1)
    keep = s.keep or max(1, len(nb_cams) // 2)
    worst = (1 - s.alpha) * s.tau_c + s.alpha * s.tau_g
    out = np.empty((len(inv_z), h, w), np.float32)
    nbg = [gradients(im) for im in nb_imgs]
    for d, iz in enumerate(np.asarray(inv_z, np.float64)):
        p = ray * (1.0 / iz)[..., None]
        costs = []
        for im, gim, cam in zip(nb_imgs, nbg, nb_cams):
            r, t = relative(ref_cam, cam)
            q = p @ r.T + t
            zq = -q[..., 2]
            kn = _kvec(cam.intrinsics)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = kn[0] * q[..., 0] / zq + kn[2]
                v = kn[3] - kn[1] * q[..., 1] / zq
            hn, wn = im.shape[:2]
            ok = (zq > 1e-9) & (u >= 0) & (v >= 0) & (u <= wn) & (v <= hn)
            u = np.where(ok, u, 0.5)
            v = np.where(ok, v, 0.5)
            c1 = _bilinear(im, u, v)
            g1 = _bilinear(gim, u, v)
            dc = np.abs(c1 - ref_img).sum(-1) / 3.0
            dg = np.abs(g1[..., 0] - rg[..., 0]) + np.abs(g1[..., 1] - rg[..., 1])
            c = (1 - s.alpha) * np.minimum(dc, s.tau_c) + s.alpha * np.minimum(dg, s.tau_g)
            costs.append(np.where(ok, c, np.inf))
        cs = np.sort(np.stack(costs), axis=0)
        nv = np.isfinite(cs).sum(axis=0)
        m = np.minimum(keep, nv)
        csum = np.cumsum(np.where(np.isfinite(cs), cs, 0.0), axis=0)
        tot = np.take_along_axis(csum, np.maximum(m - 1, 0)[None], axis=0)[0]
        out[d] = np.where(nv > 0, tot / np.maximum(m, 1), worst)
    return out


def _bilinear(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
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


class _WarpSweep:
    """The Warp launches of ``sweep_cost`` / ``band_cost`` for one reference (inputs uploaded once).

    ``ref_grad`` / ``nb_grads``: the images' :func:`gradients` where the caller holds them
    already (a pyramid computes each image's once for all the references it serves)."""

    def __init__(self, ref_img, ref_cam: Camera, nb_imgs, nb_cams, s: EstimateSettings, ref_grad=None,
                 nb_grads=None):
        wp = warp_init.init()
        from lfplay.kernels import depth_estimate as kd

        if len(nb_cams) > kd.MAX_NEIGHBOURS:
            raise Error(f"depth estimate: at most {kd.MAX_NEIGHBOURS} neighbours, got {len(nb_cams)}")
        self.wp, self.kd, self.dev = wp, kd, DEFAULT_DEVICE
        ref_img = np.asarray(ref_img, np.float32)
        self.h, self.w = ref_img.shape[:2]
        f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
        ref_grad = gradients(ref_img) if ref_grad is None else ref_grad
        nb_grads = [gradients(im) for im in nb_imgs] if nb_grads is None else nb_grads
        self.ref = wp.array(f32(ref_img[None, ..., :3]), dtype=wp.vec3, device=self.dev)
        self.ref_g = wp.array(f32(ref_grad[None]), dtype=wp.vec3, device=self.dev)
        self.nb = wp.array(f32(np.stack([np.asarray(im)[..., :3] for im in nb_imgs])), dtype=wp.vec3, device=self.dev)
        self.nb_g = wp.array(f32(np.stack(nb_grads)), dtype=wp.vec3, device=self.dev)
        rel = [relative(ref_cam, c) for c in nb_cams]
        self.rot = wp.array(f32(np.stack([r for r, _ in rel])), dtype=wp.mat33, device=self.dev)
        self.t = wp.array(f32(np.stack([t for _, t in rel])), dtype=wp.vec3, device=self.dev)
        self.nk = wp.array(f32(np.stack([_kvec(c.intrinsics) for c in nb_cams])), dtype=wp.vec4, device=self.dev)
        self.rk = wp.vec4(*[float(v) for v in _kvec(ref_cam.intrinsics)])
        self.n = len(nb_cams)
        self.keep = s.keep or max(1, self.n // 2)
        self.s = s

    def run(self, inv_z, threads=None) -> np.ndarray:
        """(D, H, W) cost at ``inv_z``: (D,) planes for every pixel, or (D, H, W) per pixel."""
        wp, s = self.wp, self.s
        inv_z = np.asarray(inv_z, np.float32)
        if inv_z.ndim == 1:
            kernel, iz = self.kd.sweep_cost, wp.array(inv_z, dtype=float, device=self.dev)
        elif inv_z.shape[1:] == (self.h, self.w):
            kernel, iz = self.kd.band_cost, wp.array(np.ascontiguousarray(inv_z), dtype=float, device=self.dev)
        else:
            raise Error(f"depth estimate: planes of shape {inv_z.shape}, expected (D,) or (D, {self.h}, {self.w})")
        out = wp.empty((len(inv_z), self.h, self.w), dtype=float, device=self.dev)

        def band(r0, r1):
            wp.launch(kernel, dim=(len(inv_z), r1 - r0, self.w), device=self.dev,
                      inputs=[self.ref, self.ref_g, self.nb, self.nb_g, self.rk, self.nk, self.rot, self.t, iz, self.n,
                              self.keep, float(s.tau_c), float(s.tau_g), float(s.alpha), r0, out])
            wp.synchronize_device(self.dev)

        run_bands(band, self.h, threads)
        return out.numpy()


def cost_volume(ref_img, ref_cam, nb_imgs, nb_cams, inv_z, s: EstimateSettings | None = None, *, impl: str = "warp",
                threads=None) -> np.ndarray:
    """(D, H, W) plane-sweep cost of ``ref_cam`` against ``nb_cams`` at inverse depths ``inv_z``
    ((D,) for every pixel, or (D, H, W): each pixel's own)."""
    s = s or EstimateSettings()
    if impl == "numpy":
        return cost_volume_numpy(ref_img, ref_cam, nb_imgs, nb_cams, inv_z, s)
    if impl != "warp":
        raise Error(f"depth estimate impl: expected 'warp' or 'numpy', got {impl!r}")
    return _WarpSweep(ref_img, ref_cam, nb_imgs, nb_cams, s).run(inv_z, threads)


# ------------------------------------------------------------------------------ filtering
def _box(a: np.ndarray, r: int) -> np.ndarray:
    """Mean over a (2r+1)^2 window of the last two axes (windows clipped at the borders)."""
    def along(x, axis):
        n = x.shape[axis]
        c = np.cumsum(x, axis=axis, dtype=np.float64)
        pad = [(0, 0)] * x.ndim
        pad[axis] = (1, 0)
        c = np.pad(c, pad)
        idx = np.arange(n)
        hi = np.minimum(idx + r + 1, n)
        lo = np.maximum(idx - r, 0)
        return (np.take(c, hi, axis=axis) - np.take(c, lo, axis=axis)) / (hi - lo).reshape(
            [-1 if i == axis % x.ndim else 1 for i in range(x.ndim)])
    return along(along(a, -1), -2).astype(np.float32)


def guided_filter(guide: np.ndarray, vol: np.ndarray, r: int, eps: float, *, impl: str = "warp") -> np.ndarray:
    """Guided filter (He et al.) of each slice of ``vol`` (D, H, W) with the grey ``guide`` (H, W)
    (Warp kernels; ``impl="numpy"``: the NumPy reference)."""
    g = np.ascontiguousarray(guide, np.float32)
    mg = _box(g, r)
    vg = _box(g * g, r) - mg * mg
    if impl == "warp":
        out = np.empty(vol.shape, np.float32)
        parts = min(default_threads(), vol.shape[0])

        def part(d0, d1):  # slices are independent: split them over the thread pool
            out[d0:d1] = _guided_warp(g, mg, vg, vol[d0:d1], r, eps)

        run_bands(part, vol.shape[0], parts, split=1)
        return out
    mp = _box(vol, r)
    cov = _box(vol * g[None], r) - mg[None] * mp
    a = cov / (vg[None] + eps)
    b = mp - a * mg[None]
    return _box(a, r) * g[None] + _box(b, r)


def _guided_warp(g: np.ndarray, mg: np.ndarray, vg: np.ndarray, vol: np.ndarray, r: int, eps: float) -> np.ndarray:
    """The guided filter's Warp launches for slices ``vol`` given the guide's window mean and variance."""
    wp = warp_init.init()
    from lfplay.kernels import depth_estimate as kd

    dev = DEFAULT_DEVICE
    dn, h, w = vol.shape
    gw, mgw, vgw = (wp.array(x, dtype=float, device=dev) for x in (g, mg, vg))
    p = wp.array(np.ascontiguousarray(vol, np.float32), dtype=float, device=dev)
    tmp = wp.empty((dn, h, w), dtype=float, device=dev)

    def box(src, dst):
        wp.launch(kd.box_rows, dim=(dn, h), inputs=[src, int(r), tmp], device=dev)
        wp.launch(kd.box_cols, dim=(dn, w), inputs=[tmp, int(r), dst], device=dev)

    mp, mpg, a, b = (wp.empty((dn, h, w), dtype=float, device=dev) for _ in range(4))
    box(p, mp)
    wp.launch(kd.times_guide, dim=(dn, h, w), inputs=[p, gw, a], device=dev)
    box(a, mpg)
    wp.launch(kd.guided_ab, dim=(dn, h, w), inputs=[mp, mpg, mgw, vgw, float(eps), a, b], device=dev)
    box(a, mp)
    box(b, mpg)
    wp.launch(kd.guided_out, dim=(dn, h, w), inputs=[mp, mpg, gw, p], device=dev)
    wp.synchronize_device(dev)
    return p.numpy()


def _stack3(a: np.ndarray) -> np.ndarray:
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    return np.stack([p[i:i + h, j:j + w] for i in range(3) for j in range(3)])


def _median3(a: np.ndarray) -> np.ndarray:
    return np.median(_stack3(a), axis=0)


def winner(vol: np.ndarray, inv_z: np.ndarray) -> np.ndarray:
    """Per-pixel inverse depth of the least cost, refined by a parabola through its neighbours.

    ``inv_z`` (D,): the planes of every pixel, uniform; (D, H, W): each pixel's own, ascending,
    where the parabola is fitted only between planes evenly spaced about the winner (a band's
    planes; not across the gap between two bands of an edge pixel)."""
    d = np.argmin(vol, axis=0)
    n = len(inv_z)
    dc = np.clip(d, 1, n - 2)
    c0 = np.take_along_axis(vol, dc[None], 0)[0]
    cm = np.take_along_axis(vol, (dc - 1)[None], 0)[0]
    cp = np.take_along_axis(vol, (dc + 1)[None], 0)[0]
    den = cm - 2 * c0 + cp
    off = np.where(den > 1e-12, 0.5 * (cm - cp) / np.maximum(den, 1e-12), 0.0)
    off = np.where((d == dc) & (n >= 3), np.clip(off, -0.5, 0.5), 0.0)
    inv_z = np.asarray(inv_z, np.float64)
    if inv_z.ndim == 1:
        idx = d + off
        step = (inv_z[-1] - inv_z[0]) / max(n - 1, 1)
        return (inv_z[0] + idx * step).astype(np.float64)
    z0 = np.take_along_axis(inv_z, d[None], 0)[0]
    if n < 3:
        return z0
    zm = np.take_along_axis(inv_z, (dc - 1)[None], 0)[0]
    zp = np.take_along_axis(inv_z, (dc + 1)[None], 0)[0]
    sm, sp = np.take_along_axis(inv_z, dc[None], 0)[0] - zm, zp - np.take_along_axis(inv_z, dc[None], 0)[0]
    even = (sp > 0) & (np.abs(sp - sm) <= 1e-3 * sp)
    return z0 + np.where(even, off, 0.0) * sp


# ------------------------------------------------------------------------------ the estimate
def inverse_planes(near: float, far: float, n: int) -> np.ndarray:
    """n inverse depths uniform from 1/far to 1/near."""
    if not (0 < near < far and math.isfinite(far)):
        raise Error(f"depth estimate: expected 0 < near < far (finite), got {near!r}, {far!r}")
    return np.linspace(1.0 / far, 1.0 / near, n)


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
    st = _stack3(coarse)
    c = _upsample_inv(coarse, shape)
    if smooth > 0:
        c = _box(c, smooth).astype(np.float64)
    lo = _upsample_inv(st.min(axis=0), shape)
    hi = _upsample_inv(st.max(axis=0), shape)
    half = (n - 1) // 2
    out = c[None] + ((np.arange(n) - half) * step)[:, None, None]
    edge = (hi - lo) > half * step
    if edges and edge.any():
        side = (np.arange(half) - (half - 1) / 2) * step
        split = np.concatenate([lo[edge][None] + side[:, None], c[edge][None], hi[edge][None] + side[:, None]])
        out[:, edge] = np.sort(split, axis=0)
    return np.clip(out, lo_lim, hi_lim)


def _upsample_inv(inv: np.ndarray, shape) -> np.ndarray:
    """(h, w) -> ``shape``, bilinear (pixel centres aligned)."""
    h, w = inv.shape
    hh, ww = shape
    if (h, w) == (hh, ww):
        return np.asarray(inv, np.float64)
    u = (np.arange(ww) + 0.5) * w / ww
    v = (np.arange(hh) + 0.5) * h / hh
    uu, vv = np.meshgrid(u, v)
    return _bilinear(np.asarray(inv, np.float64)[..., None], uu, vv)[..., 0].astype(np.float64)


class _Pyramid:
    """The views at each level's downscale factor (box filter, intrinsics scaled exactly), with
    their gradients, computed once per view and level and shared by every reference."""

    def __init__(self, cameras: list[Camera], images, factors: list[int]):
        self.cameras, self.images, self.factors = cameras, images, factors
        self._img: dict = {}
        self._grad: dict = {}
        self._cams = {f: [_scale_camera(c, f) for c in cameras] for f in factors}

    def cams(self, f: int) -> list[Camera]:
        return self._cams[f]

    def image(self, f: int, i: int) -> np.ndarray:
        key = (f, i)
        if key not in self._img:
            src = np.asarray(self.images[i], np.float32)[..., :3] if f == 1 else None
            if src is None:  # halve the next finer level (the same box filter as one step)
                finer = f // 2
                src = _downscale(self.image(finer, i), 2)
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


def _scale_camera(c: Camera, f: int) -> Camera:
    if f == 1:
        return c
    k = c.intrinsics
    return Camera(c.pose, Intrinsics(k.width // f, k.height // f, k.fx / f, k.fy / f, k.cx / f, k.cy / f), c.name)


class StageProgress:
    """A progress line per stage of the estimate on stderr: on a terminal one line that counts
    the cameras as they finish, elsewhere (a log, a pipe) one plain line per finished stage,
    ``depth estimate: stage N/M NAME ... S s``. Stages are added as a caller plans them
    (:func:`estimate_depth` adds its own to those its caller added)."""

    def __init__(self, enabled: bool = True, stream=None):
        import sys

        self.enabled = bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        self.total = 0
        self.done = 0
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self._name, self._t0 = "", 0.0

    def plan(self, n: int) -> None:
        self.total += int(n)

    def start(self, name: str) -> None:
        self._name, self._t0 = name, time.perf_counter()
        self.tick(0, 0)

    def tick(self, k: int, n: int) -> None:
        if self.enabled and self.tty:
            count = f", {k}/{n} cameras" if n else ""
            print(f"\r\x1b[Kdepth estimate: stage {self.done + 1}/{self.total} {self._name}{count}, "
                  f"{time.perf_counter() - self._t0:.1f} s", end="", file=self.stream, flush=True)

    def finish(self) -> None:
        self.done += 1
        if self.enabled:
            line = (f"depth estimate: stage {self.done}/{self.total} {self._name} ... "
                    f"{time.perf_counter() - self._t0:.1f} s")
            print(("\r\x1b[K" if self.tty else "") + line, file=self.stream, flush=True)


def _level_name(f: int, first: bool) -> str:
    res = "full resolution" if f == 1 else f"1/{f} resolution"
    return f"{'sweep' if first else 'refine'} at {res}"


def _radius(s: EstimateSettings, h: int, w: int, f: int) -> int:
    """Guided-filter radius at a level downscaled ``f`` times from (h, w) (the full-resolution
    radius scaled with the image, at least 2)."""
    r = s.radius or 9 * min(h, w) / 512
    return max(2, round(r / f))


def _camera_level(pyr: _Pyramid, f: int, i: int, nbs: list[int], prev, near: float, far: float,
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
        planes = band_planes(prev, (h, w), step, s.band, lo, hi, _radius(s, k0.height, k0.width, f) if coarser else 0,
                             edges=True)
    nb_imgs = [pyr.image(f, j) for j in nbs]
    nb_cams = [cams[j] for j in nbs]
    if impl == "numpy":
        vol = cost_volume_numpy(img, cams[i], nb_imgs, nb_cams, planes, s)
    elif impl == "warp":
        vol = _WarpSweep(img, cams[i], nb_imgs, nb_cams, s, pyr.grad(f, i), [pyr.grad(f, j) for j in nbs]).run(
            planes, threads)
    else:
        raise Error(f"depth estimate impl: expected 'warp' or 'numpy', got {impl!r}")
    k0 = pyr.cams(1)[i].intrinsics
    vol = guided_filter(_grey(img), vol, _radius(s, k0.height, k0.width, f), s.eps,
                        impl="warp" if impl == "warp" else "numpy")
    return np.clip(_median3(winner(vol, planes)), lo, hi)


def _level_neighbours(cameras, i: int, s: EstimateSettings, coarse: bool) -> list[int]:
    nbs = neighbours(cameras, i, min(s.neighbours, MAX_NEIGHBOURS), s.spread)
    if coarse or not s.refine_neighbours or s.refine_neighbours >= len(nbs):
        return nbs
    p = np.array([cameras[j].pose.position for j in nbs])
    order = np.argsort(np.linalg.norm(p - cameras[i].pose.position, axis=1), kind="stable")
    return [nbs[int(j)] for j in order[: max(1, s.refine_neighbours)]]


def _estimate(cameras: list[Camera], images, which, near: float, far: float, s: EstimateSettings, impl: str,
              threads, prog: StageProgress | None) -> dict[int, np.ndarray]:
    """{i: (H, W) inverse depth} at the views' own size, level by level over all of ``which``."""
    which = list(which)
    k = cameras[0].intrinsics
    factors = pyramid_factors(k.height, k.width, s.coarse_size)
    pyr = _Pyramid(cameras, images, factors)
    for i in which:
        if not neighbours(cameras, i, 1, 0.0):
            raise Error(f"depth estimate: camera {cameras[i].name!r} has no neighbour looking the same way")
    nbs = {i: (_level_neighbours(cameras, i, s, True), _level_neighbours(cameras, i, s, False)) for i in which}
    if s.propagate and len(which) > 1:
        return _propagate(cameras, pyr, factors, which, nbs, near, far, s, impl, threads, prog)
    if prog is not None:
        prog.plan(len(factors))
    inv: dict = {}
    for L, f in enumerate(factors):
        if prog is not None:
            prog.start(_level_name(f, L == 0))
        for n, i in enumerate(which):
            inv[i] = _camera_level(pyr, f, i, nbs[i][0 if L == 0 else 1], inv.get(i), near, far, s, impl, threads)
            if prog is not None:
                prog.tick(n + 1, len(which))
        pyr.release(f)
        if prog is not None:
            prog.finish()
    return inv


def propagation_order(cameras: list[Camera], which, reach: float) -> list[tuple[int, list[int]]]:
    """[(camera, sources), ...]: the order in which :func:`estimate_depth` takes the cameras and,
    for each, the cameras already estimated whose depth it starts from (empty: a full sweep).

    The first is the camera of ``which`` nearest their centroid; then always the camera nearest
    one already estimated, with its two nearest estimated cameras as sources (their views of
    the scene overlap most), unless the nearest of them is farther than ``reach`` times the
    camera's distance to its own nearest neighbour in ``which``: then it starts afresh."""
    which = list(which)
    p = np.array([cameras[i].pose.position for i in which], np.float64)
    dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(dd, np.inf)
    own = dd.min(axis=1)
    done = [int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))]
    out = [(which[done[0]], [])]
    left = set(range(len(which))) - set(done)
    best = dd[done[0]].copy()
    while left:
        j = min(left, key=lambda n: (best[n], n))
        near_done = sorted(done, key=lambda n: (dd[j, n], n))[:2]
        ok = math.isfinite(own[j]) and dd[j, near_done[0]] <= reach * own[j] * (1 + 1e-9)
        out.append((which[j], [which[n] for n in near_done] if ok else []))
        done.append(j)
        left.discard(j)
        best = np.minimum(best, dd[j])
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
                          wp.vec4(*[float(x) for x in _kvec(src.intrinsics)]),
                          wp.vec4(*[float(x) for x in _kvec(kd_)]), wp.mat33(*r.astype(np.float32).ravel()),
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


def _propagate(cameras, pyr: _Pyramid, factors, which, nbs, near, far, s: EstimateSettings, impl, threads,
               prog: StageProgress | None) -> dict:
    """Every camera of ``which``: a full estimate where :func:`propagation_order` starts afresh,
    else the band of ``s.band`` planes at full resolution around its sources' depth warped into
    it (:func:`warp_inverse_depth`, holes :func:`fill_background`), matched against its own
    neighbours. A camera whose neighbours have been estimated already knows its depth within a
    pixel or two nearly everywhere, so a narrow band finds it; only the first cameras pay for
    the whole sweep."""
    order = propagation_order(cameras, which, s.reach)
    fresh = [i for i, src in order if not src]
    if prog is not None:
        prog.plan(2)
        prog.start(f"full sweep ({len(fresh)} camera{'s' if len(fresh) != 1 else ''})")
    inv: dict = {}
    for n, i in enumerate(fresh):
        prev = None
        for L, f in enumerate(factors):
            prev = _camera_level(pyr, f, i, nbs[i][0 if L == 0 else 1], prev, near, far, s, impl, threads)
        inv[i] = prev
        if prog is not None:
            prog.tick(n + 1, len(fresh))
    for f in factors[:-1]:
        pyr.release(f)
    if prog is not None:
        prog.finish()
        prog.start(f"band around the neighbours' depth ({len(order) - len(fresh)} cameras)")
    cams = pyr.cams(1)
    n = 0
    for i, src in order:
        if not src:
            continue
        inv[i] = _from_sources(pyr, i, {j: inv[j] for j in src}, nbs[i][1], near, far, s, impl, threads)
        n += 1
        if prog is not None:
            prog.tick(n, len(order) - len(fresh))
    if prog is not None:
        prog.finish()
    return inv


def _from_sources(pyr: _Pyramid, i: int, src: dict, nbs: list[int], near, far, s: EstimateSettings, impl, threads):
    """Camera i's inverse depth: the band around the sources' inverse depths {j: (H, W)} warped into it."""
    cams = pyr.cams(1)
    warped = [warp_inverse_depth(cams[j], d, cams[i], impl="warp" if impl == "warp" else "numpy")
              for j, d in src.items()]
    with np.errstate(invalid="ignore"):
        seed = np.fmax.reduce(np.stack(warped)) if len(warped) > 1 else warped[0]
    seed = np.clip(fill_background(seed), 1.0 / far, 1.0 / near)
    return _camera_level(pyr, 1, i, nbs, seed, near, far, s, impl, threads, coarser=False)


def estimate_from_neighbours(i: int, cameras: list[Camera], images, depths: dict, near: float, far: float,
                             s: EstimateSettings | None = None, *, impl: str = "warp") -> np.ndarray:
    """(H, W) float32 z-depth of camera i by the band around ``depths`` ({camera index: (H, W)
    z-depth} of other cameras, at the views' size) warped into it: what :func:`estimate_depth`
    does for every camera after the first."""
    s = s or EstimateSettings()
    pyr = _Pyramid(cameras, images, [1])
    inv = _from_sources(pyr, i, {j: 1.0 / np.asarray(z, np.float64) for j, z in depths.items()},
                        _level_neighbours(cameras, i, s, False), near, far, s, impl, None)
    return (1.0 / inv).astype(np.float32)


def estimate_camera(i: int, cameras: list[Camera], images, near: float, far: float,
                    s: EstimateSettings | None = None, *, impl: str = "warp", threads=None) -> np.ndarray:
    """(H, W) float32 z-depth of camera i from its neighbours (module docstring), at the views'
    own size (no ``max_size`` downscale: :func:`estimate_depth` applies that)."""
    s = s or EstimateSettings()
    inv = _estimate(cameras, images, [i], near, far, s, impl, threads, None)[i]
    return (1.0 / inv).astype(np.float32)


def estimate_depth(cameras: list[Camera], images, near: float, far: float, s: EstimateSettings | None = None, *,
                   which=None, impl: str = "warp", progress=False) -> dict[int, np.ndarray]:
    """{camera index: (H, W) z-depth} for the cameras in ``which`` (default all), each from its
    neighbours among ``cameras`` (pass only the cameras that may be used: never a hold-out).

    ``progress``: True for a line per stage on stderr, or a :class:`StageProgress` that the
    caller has planned its own stages on."""
    which = list(range(len(cameras))) if which is None else list(which)
    s = s or EstimateSettings()
    prog = progress if isinstance(progress, StageProgress) else (StageProgress() if progress else None)
    k0 = cameras[0].intrinsics
    f = max(1, min(k0.width, k0.height) // max(int(s.max_size), 1))
    full = (k0.height, k0.width)
    if f > 1:
        images = [_downscale(im, f) for im in images]
        cameras = _scaled_cameras(cameras, f)
    inv = _estimate(cameras, images, which, near, far, s, impl, None, prog)
    out = {}
    for i in which:
        z = (1.0 / inv[i]).astype(np.float32)
        out[i] = z if f == 1 else _upsample_depth(z, full)
    return out


def _upsample_depth(z: np.ndarray, shape) -> np.ndarray:
    """(h, w) z-depth -> ``shape`` (H, W), bilinear in inverse depth (pixel centres aligned)."""
    inv = _upsample_inv(1.0 / z.astype(np.float64), shape)
    return (1.0 / inv).astype(np.float32)


# ---------------------------------------------------------------------- bracket and focus
def _downscale(img: np.ndarray, f: int) -> np.ndarray:
    if f <= 1:
        return np.asarray(img, np.float32)
    h, w = img.shape[:2]
    h2, w2 = h // f, w // f
    a = np.asarray(img, np.float32)[: h2 * f, : w2 * f]
    return a.reshape(h2, f, w2, f, -1).mean(axis=(1, 3))


def _scaled_cameras(cameras, f: int):
    out = []
    for c in cameras:
        k = c.intrinsics
        out.append(Camera(c.pose, k.scaled(k.width // f, k.height // f), c.name))
    return out


def central_camera(cameras: list[Camera]) -> int:
    """The camera nearest the centroid of the camera centres."""
    p = np.array([c.pose.position for c in cameras])
    return int(np.argmin(np.linalg.norm(p - p.mean(axis=0), axis=1)))


def coarse_inverse_depth(cameras, images, near: float, far: float, refs=None, size: int = 128,
                         s: EstimateSettings | None = None) -> np.ndarray:
    """Per-pixel inverse depths (flattened, all ``refs``) of a coarse sweep on views downscaled to ~``size`` px."""
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // size)
    small = [_downscale(im, f) for im in images]
    cams = _scaled_cameras(cameras, f)
    s = s or EstimateSettings(neighbours=4, planes=48)
    refs = [central_camera(cameras)] if refs is None else refs
    vals = []
    for i in refs:
        z = estimate_camera(i, cams, small, near, far, s)
        b = max(1, min(z.shape) // 16)
        vals.append((1.0 / z[b:-b, b:-b]).ravel())
    return np.concatenate(vals)


def default_bracket(cameras: list[Camera]) -> tuple[float, float]:
    """A wide bracket from the rig alone: disparities of W/4 .. 0.25 px at the typical neighbour spacing."""
    p = np.array([c.pose.position for c in cameras])
    dd = np.linalg.norm(p[:, None] - p[None], axis=-1)
    dd[dd == 0] = np.inf
    b = float(np.median(dd.min(axis=1)))
    if not math.isfinite(b) or b <= 0:
        raise Error("depth estimate: the cameras share one centre; no baseline to match over")
    k = cameras[0].intrinsics
    fb = max(k.fx, k.fy) * b
    return fb / (0.25 * k.width), fb / 0.25


def auto_bracket(cameras: list[Camera], images) -> tuple[float, float]:
    """(near, far) of the scene from a coarse sweep over :func:`default_bracket` (2nd..98th
    percentile of the central camera's inverse depth, widened)."""
    near, far = default_bracket(cameras)
    inv = coarse_inverse_depth(cameras, images, near, far)
    lo, hi = np.percentile(inv, [2, 98])
    span = max(hi - lo, 0.05 * hi)
    lo, hi = max(lo - 0.25 * span, 1.0 / far), min(hi + 0.25 * span, 1.0 / near)
    return 1.0 / hi, 1.0 / lo


def _predict_errors(cams, imgs, c: int, nbs, inv_z, border: int) -> np.ndarray:
    """Mean squared error, per plane, of camera c's image predicted as the mean of its
    neighbours warped through that plane (what focus-plane playback of c would show)."""
    ref = np.asarray(imgs[c], np.float32)
    cam = cams[c]
    k = _kvec(cam.intrinsics)
    h, w = ref.shape[:2]
    jj, ii = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ray = np.stack([(jj - k[2]) / k[0], -(ii - k[3]) / k[1], -np.ones_like(jj)], -1)
    inner = (slice(border, h - border), slice(border, w - border))
    out = []
    for iz in inv_z:
        p = ray / iz
        acc = np.zeros_like(ref)
        for j in nbs:
            r, t = relative(cam, cams[j])
            q = p @ r.T + t
            kn = _kvec(cams[j].intrinsics)
            with np.errstate(divide="ignore", invalid="ignore"):
                zq = np.where(-q[..., 2] > 1e-9, -q[..., 2], 1e-9)
            acc += _bilinear(imgs[j], kn[0] * q[..., 0] / zq + kn[2], kn[3] - kn[1] * q[..., 1] / zq)
        out.append(float(np.mean(((acc / len(nbs) - ref) ** 2)[inner])))
    return np.array(out)


def photo_consistent_focus(cameras: list[Camera], images, near: float, far: float, *, coarse: int = 256,
                           planes: int = 48) -> tuple[float, dict]:
    """Default focus for a depthless import: the plane through which the central camera's
    nearest neighbours, averaged, best predict its own image (leave-one-out, inputs only),
    as a z-depth from that camera.

    That is what a single focus plane is judged by in playback, so the plane is chosen by it
    (not by the variance across views, which a textured background can win while most of the
    view is blurred). Coarse to fine: ``planes`` planes over [near, far] on views downscaled
    to ~``coarse`` px, then 17 planes around the best at full resolution, then a parabola."""
    c = central_camera(cameras)
    nbs = neighbours(cameras, c, 4, 0.0)
    if not nbs:
        raise Error(f"focus: camera {cameras[c].name!r} has no neighbour looking the same way")
    k = cameras[0].intrinsics
    f = max(1, min(k.width, k.height) // coarse)
    use = [c] + nbs
    small = {i: _downscale(images[i], f) for i in use}
    scams = _scaled_cameras(cameras, f)
    iz = inverse_planes(near, far, planes)
    b = max(1, min(k.width, k.height) // (16 * f))
    e = _predict_errors(scams, small, c, nbs, iz, b)
    m = int(np.argmin(e))
    step = iz[1] - iz[0]
    lo, hi = max(iz[0], iz[m] - 2 * step), min(iz[-1], iz[m] + 2 * step)
    fine = np.linspace(lo, hi, 17)
    f2 = max(1, min(k.width, k.height) // 1024)  # "full resolution", up to about 1024 px
    fimg = {i: _downscale(images[i], f2) for i in use}
    fcams = _scaled_cameras(cameras, f2) if f2 > 1 else cameras
    ef = _predict_errors(fcams, fimg, c, nbs, fine, max(1, min(k.width, k.height) // (16 * f2)))
    j = int(np.argmin(ef))
    best = fine[j]
    if 0 < j < len(fine) - 1:
        den = ef[j - 1] - 2 * ef[j] + ef[j + 1]
        if den > 0:
            best = fine[j] + 0.5 * (ef[j - 1] - ef[j + 1]) / den * (fine[1] - fine[0])
    return 1.0 / float(best), {"camera": cameras[c].name, "neighbours": [cameras[n].name for n in nbs],
                               "prediction_mse": float(ef[j]),
                               "criterion": f"leave-one-out: the plane through which {cameras[c].name}'s 4 nearest "
                                            "neighbours best predict its image"}
