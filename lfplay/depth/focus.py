"""The default focus of a depthless import (:func:`photo_consistent_focus`): the focus plane
chosen by the same leave-one-out prediction that judges a focus plane in playback, on the
views and cameras of :mod:`lfplay.depth.views`. Used by ``lfplay.importers.common``."""

from __future__ import annotations

import numpy as np

from lfplay.depth.views import bilinear, central_camera, downscale, inverse_planes, kvec, neighbours, relative, scaled_cameras
from lfplay.errors import Error
from lfplay.geometry.camera import Camera


def _predict_errors(cams, imgs, c: int, nbs, inv_z, border: int) -> np.ndarray:
    """Mean squared error, per plane, of camera c's image predicted as the mean of its
    neighbours warped through that plane (what focus-plane playback of c would show)."""
    ref = np.asarray(imgs[c], np.float32)
    cam = cams[c]
    k = kvec(cam.intrinsics)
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
            kn = kvec(cams[j].intrinsics)
            with np.errstate(divide="ignore", invalid="ignore"):
                zq = np.where(-q[..., 2] > 1e-9, -q[..., 2], 1e-9)
            acc += bilinear(imgs[j], kn[0] * q[..., 0] / zq + kn[2], kn[3] - kn[1] * q[..., 1] / zq)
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
    small = {i: downscale(images[i], f) for i in use}
    scams = scaled_cameras(cameras, f)
    iz = inverse_planes(near, far, planes)
    b = max(1, min(k.width, k.height) // (16 * f))
    e = _predict_errors(scams, small, c, nbs, iz, b)
    m = int(np.argmin(e))
    step = iz[1] - iz[0]
    lo, hi = max(iz[0], iz[m] - 2 * step), min(iz[-1], iz[m] + 2 * step)
    fine = np.linspace(lo, hi, 17)
    f2 = max(1, min(k.width, k.height) // 1024)  # "full resolution", up to about 1024 px
    fimg = {i: downscale(images[i], f2) for i in use}
    fcams = scaled_cameras(cameras, f2) if f2 > 1 else cameras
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
