"""Per-camera depth estimated from the views themselves (``--depth estimate``).

For each camera (the reference), a plane sweep over its nearest neighbours:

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
from lfplay.parallel import run_bands

MAX_NEIGHBOURS = 16  # the kernel's limit (lfplay.kernels.depth_estimate.MAX_NEIGHBOURS)


@dataclass
class EstimateSettings:
    """Knobs of the estimate (defaults used by ``--depth estimate``).

    Attributes:
        neighbours: cameras matched against each reference (up to 16).
        spread: 0, the nearest centres; > 0, spread over directions within ``spread`` times
            the nearest distance (``neighbours``).
        keep: neighbours' costs averaged per pixel and plane (the smallest); 0: half of them.
        planes: sweep planes (0: from the disparity span, half a pixel per plane at the
            farthest neighbour, 32..128).
        tau_c, tau_g, alpha: truncations of the colour and gradient terms, and their mix.
        radius: guided-filter radius in pixels (0: 9 px at 512 px, scaled with the image).
        eps: guided-filter regulariser.
        max_size: views whose shorter side is larger are estimated downscaled to about this
            size (box filter), and the depth upsampled (bilinear in inverse depth).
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


# ------------------------------------------------------------------------------ inputs
def _grey(img: np.ndarray) -> np.ndarray:
    return np.asarray(img, np.float32)[..., :3].mean(axis=-1)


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
    """NumPy reference of ``sweep_cost``: (D, H, W) float32 cost volume."""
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
    for d, iz in enumerate(inv_z):
        p = ray * (1.0 / iz)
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
    """The Warp launch of ``sweep_cost`` for one reference (inputs uploaded once)."""

    def __init__(self, ref_img, ref_cam: Camera, nb_imgs, nb_cams, s: EstimateSettings):
        wp = warp_init.init()
        from lfplay.kernels import depth_estimate as kd

        if len(nb_cams) > kd.MAX_NEIGHBOURS:
            raise Error(f"depth estimate: at most {kd.MAX_NEIGHBOURS} neighbours, got {len(nb_cams)}")
        self.wp, self.kd, self.dev = wp, kd, DEFAULT_DEVICE
        ref_img = np.asarray(ref_img, np.float32)
        self.h, self.w = ref_img.shape[:2]
        f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731
        self.ref = wp.array(f32(ref_img[None, ..., :3]), dtype=wp.vec3, device=self.dev)
        self.ref_g = wp.array(f32(gradients(ref_img)[None]), dtype=wp.vec3, device=self.dev)
        self.nb = wp.array(f32(np.stack([im[..., :3] for im in nb_imgs])), dtype=wp.vec3, device=self.dev)
        self.nb_g = wp.array(f32(np.stack([gradients(im) for im in nb_imgs])), dtype=wp.vec3, device=self.dev)
        rel = [relative(ref_cam, c) for c in nb_cams]
        self.rot = wp.array(f32(np.stack([r for r, _ in rel])), dtype=wp.mat33, device=self.dev)
        self.t = wp.array(f32(np.stack([t for _, t in rel])), dtype=wp.vec3, device=self.dev)
        self.nk = wp.array(f32(np.stack([_kvec(c.intrinsics) for c in nb_cams])), dtype=wp.vec4, device=self.dev)
        self.rk = wp.vec4(*[float(v) for v in _kvec(ref_cam.intrinsics)])
        self.n = len(nb_cams)
        self.keep = s.keep or max(1, self.n // 2)
        self.s = s

    def run(self, inv_z, threads=None) -> np.ndarray:
        wp, s = self.wp, self.s
        iz = wp.array(np.asarray(inv_z, np.float32), dtype=float, device=self.dev)
        out = wp.zeros((len(inv_z), self.h, self.w), dtype=float, device=self.dev)

        def band(r0, r1):
            wp.launch(self.kd.sweep_cost, dim=(len(inv_z), r1 - r0, self.w), device=self.dev,
                      inputs=[self.ref, self.ref_g, self.nb, self.nb_g, self.rk, self.nk, self.rot, self.t, iz, self.n,
                              self.keep, float(s.tau_c), float(s.tau_g), float(s.alpha), r0, out])
            wp.synchronize_device(self.dev)

        run_bands(band, self.h, threads)
        return out.numpy()


def cost_volume(ref_img, ref_cam, nb_imgs, nb_cams, inv_z, s: EstimateSettings | None = None, *, impl: str = "warp",
                threads=None) -> np.ndarray:
    """(D, H, W) plane-sweep cost of ``ref_cam`` against ``nb_cams`` at inverse depths ``inv_z``."""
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
    if impl == "warp":
        out = np.empty(vol.shape, np.float32)

        def part(d0, d1):  # slices are independent: split them over the thread pool
            out[d0:d1] = _guided_warp(guide, vol[d0:d1], r, eps)

        run_bands(part, vol.shape[0])
        return out
    g = np.asarray(guide, np.float32)
    mg = _box(g, r)
    vg = _box(g * g, r) - mg * mg
    mp = _box(vol, r)
    cov = _box(vol * g[None], r) - mg[None] * mp
    a = cov / (vg[None] + eps)
    b = mp - a * mg[None]
    return _box(a, r) * g[None] + _box(b, r)


def _guided_warp(guide: np.ndarray, vol: np.ndarray, r: int, eps: float) -> np.ndarray:
    wp = warp_init.init()
    from lfplay.kernels import depth_estimate as kd

    dev = DEFAULT_DEVICE
    g = np.ascontiguousarray(guide, np.float32)
    mg = _box(g, r)
    vg = _box(g * g, r) - mg * mg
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
    return p.numpy()


def _median3(a: np.ndarray) -> np.ndarray:
    p = np.pad(a, 1, mode="edge")
    h, w = a.shape
    st = np.stack([p[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    return np.median(st, axis=0)


def winner(vol: np.ndarray, inv_z: np.ndarray) -> np.ndarray:
    """Per-pixel inverse depth of the least cost, refined by a parabola through its neighbours."""
    d = np.argmin(vol, axis=0)
    n = len(inv_z)
    dc = np.clip(d, 1, n - 2)
    c0 = np.take_along_axis(vol, dc[None], 0)[0]
    cm = np.take_along_axis(vol, (dc - 1)[None], 0)[0]
    cp = np.take_along_axis(vol, (dc + 1)[None], 0)[0]
    den = cm - 2 * c0 + cp
    off = np.where(den > 1e-12, 0.5 * (cm - cp) / np.maximum(den, 1e-12), 0.0)
    off = np.where((d == dc) & (n >= 3), np.clip(off, -0.5, 0.5), 0.0)
    idx = d + off
    step = (inv_z[-1] - inv_z[0]) / max(n - 1, 1)
    return (inv_z[0] + idx * step).astype(np.float64)


# ------------------------------------------------------------------------------ the estimate
def inverse_planes(near: float, far: float, n: int) -> np.ndarray:
    """n inverse depths uniform from 1/far to 1/near."""
    if not (0 < near < far and math.isfinite(far)):
        raise Error(f"depth estimate: expected 0 < near < far (finite), got {near!r}, {far!r}")
    return np.linspace(1.0 / far, 1.0 / near, n)


def estimate_camera(i: int, cameras: list[Camera], images, near: float, far: float,
                    s: EstimateSettings | None = None, *, impl: str = "warp", threads=None) -> np.ndarray:
    """(H, W) float32 z-depth of camera i from its neighbours (module docstring)."""
    s = s or EstimateSettings()
    nbs = neighbours(cameras, i, min(s.neighbours, MAX_NEIGHBOURS), s.spread)
    img = np.asarray(images[i], np.float32)
    h, w = img.shape[:2]
    if not nbs:
        raise Error(f"depth estimate: camera {cameras[i].name!r} has no neighbour looking the same way")
    n = s.planes or plane_count(cameras[i], [cameras[j] for j in nbs], near, far)
    iz = inverse_planes(near, far, n)
    vol = cost_volume(img, cameras[i], [images[j] for j in nbs], [cameras[j] for j in nbs], iz, s, impl=impl,
                      threads=threads)
    r = s.radius or max(2, round(9 * min(h, w) / 512))
    vol = guided_filter(_grey(img), vol, r, s.eps)
    inv = _median3(winner(vol, iz))
    inv = np.clip(inv, 1.0 / far, 1.0 / near)
    return (1.0 / inv).astype(np.float32)


def estimate_depth(cameras: list[Camera], images, near: float, far: float, s: EstimateSettings | None = None, *,
                   which=None, impl: str = "warp", progress: bool = False) -> dict[int, np.ndarray]:
    """{camera index: (H, W) z-depth} for the cameras in ``which`` (default all), each from its
    neighbours among ``cameras`` (pass only the cameras that may be used: never a hold-out)."""
    which = range(len(cameras)) if which is None else which
    s = s or EstimateSettings()
    k0 = cameras[0].intrinsics
    f = max(1, min(k0.width, k0.height) // max(int(s.max_size), 1))
    full = (k0.height, k0.width)
    if f > 1:
        images = [_downscale(im, f) for im in images]
        cameras = _scaled_cameras(cameras, f)
    out = {}
    t0 = time.perf_counter()
    for n, i in enumerate(which):
        z = estimate_camera(i, cameras, images, near, far, s, impl=impl)
        out[i] = z if f == 1 else _upsample_depth(z, full)
        if progress:
            import sys

            print(f"\rdepth estimate: {n + 1}/{len(which)} cameras, {time.perf_counter() - t0:.0f} s", end="",
                  file=sys.stderr, flush=True)
    if progress:
        import sys

        print(file=sys.stderr)
    return out


def _upsample_depth(z: np.ndarray, shape) -> np.ndarray:
    """(h, w) z-depth -> ``shape`` (H, W), bilinear in inverse depth (pixel centres aligned)."""
    h, w = z.shape
    hh, ww = shape
    inv = 1.0 / z.astype(np.float64)
    u = (np.arange(ww) + 0.5) * w / ww
    v = (np.arange(hh) + 0.5) * h / hh
    uu, vv = np.meshgrid(u, v)
    out = _bilinear(inv[..., None], uu, vv)[..., 0]
    return (1.0 / out).astype(np.float32)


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
