"""Cost volumes: the plane sweep's matching cost of one camera against its neighbours.

For D fronto-parallel planes of the reference camera (``inv_z`` (D,): every pixel on the
same planes; (D, H, W): each pixel its own, a band around a prior), each reference pixel's
point on the plane is projected into each neighbour; the per-neighbour cost is the
truncated colour + gradient difference (Hosni et al. 2011:
``(1 - alpha) min(|dI|, tau_c) + alpha min(|d grad|, tau_g)``), and the neighbours' costs are
combined robustly (the mean of the best ``keep``, so neighbours that see an occluder at that
pixel do not count). Warp kernels ``sweep_cost`` / ``band_cost`` in
``lfplay.kernels.depth_estimate``; :func:`cost_volume_numpy` is their NumPy reference.

Sits between :mod:`lfplay.depth.views` (its inputs) and :mod:`lfplay.depth.match` (which
filters the volume and picks a depth per pixel)."""

from __future__ import annotations

import numpy as np

from lfplay import warp_init
from lfplay.depth.settings import EstimateSettings
from lfplay.depth.views import bilinear, gradients, kvec, relative
from lfplay.device import DEFAULT_DEVICE
from lfplay.errors import Error
from lfplay.geometry.camera import Camera
from lfplay.parallel import run_bands


def cost_volume_numpy(ref_img, ref_cam: Camera, nb_imgs, nb_cams, inv_z, s: EstimateSettings) -> np.ndarray:
    """NumPy reference of ``sweep_cost`` (``inv_z`` (D,): every pixel on the same planes) and
    of ``band_cost`` (``inv_z`` (D, H, W): each pixel's own planes): (D, H, W) float32 cost volume."""
    ref_img = np.asarray(ref_img, np.float32)
    h, w = ref_img.shape[:2]
    rg = gradients(ref_img)
    k = kvec(ref_cam.intrinsics)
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
            kn = kvec(cam.intrinsics)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = kn[0] * q[..., 0] / zq + kn[2]
                v = kn[3] - kn[1] * q[..., 1] / zq
            hn, wn = im.shape[:2]
            ok = (zq > 1e-9) & (u >= 0) & (v >= 0) & (u <= wn) & (v <= hn)
            u = np.where(ok, u, 0.5)
            v = np.where(ok, v, 0.5)
            c1 = bilinear(im, u, v)
            g1 = bilinear(gim, u, v)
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


class WarpSweep:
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
        self.nk = wp.array(f32(np.stack([kvec(c.intrinsics) for c in nb_cams])), dtype=wp.vec4, device=self.dev)
        self.rk = wp.vec4(*[float(v) for v in kvec(ref_cam.intrinsics)])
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
    return WarpSweep(ref_img, ref_cam, nb_imgs, nb_cams, s).run(inv_z, threads)
