"""Speed floors for the planar focus-plane render, as Warp kernels on the same uploaded state.

* ``record_texels``: replays the geometry of ``kernels/planar.py``'s ``render_focus_plane``
  (same rays, same aperture cameras through the same grid of cells, same projection, same
  bilinear footprint) and writes, per output pixel, the flat indices of the colour texels
  that the render reads (4 per camera that contributes; the nearest seeing camera when
  none does).
* ``gather_floor``: reads exactly those texels and adds them (one add per texel, so the
  loads stay live), nothing else. The render's time over this kernel's time is how much
  arithmetic and bookkeeping the render spends beyond its memory gathers.
* ``texture_control``: the seed's control (section 8.2): one textured plane, i.e. one
  bilinear fetch per pixel from one camera's image, at the focus plane; a kernel per texel
  type, a thread per row, in a Warp module of its own compiled as its C twin
  (``benchmarks/c_twin/texture_control.c``) is, so that the two can be timed against each other.

These run in row bands on the same thread pool as the render (``lfplay.parallel``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import warp as wp
from lfplay.kernels.blend import aperture_weight
from lfplay.kernels.common import FAR_DEPTH
from lfplay.kernels.intersect import ray_plane
from lfplay.kernels.lookup import distance, run_of
from lfplay.kernels.planar import PlanarRig, nearest, window
from lfplay.kernels.rays import View, band_row, block_row, in_image, pixel_ray, project
from lfplay.kernels.sampling import INV_255, Tiles, bilinear_footprint

from lfplay.playback.aperture import aperture_weights
from lfplay.parallel import run_bands, run_rows
from lfplay.playback.state import EVEN_SPLIT


@wp.func
def texel_flat(c: int, u: float, v: float, h: int, w: int, k: int) -> int:
    """Flat index (tile-major) of corner k (0..3) of the bilinear footprint at (u, v) of tile c,
    clamped at the borders exactly as ``fetch_bilinear`` clamps."""
    x0f = wp.floor(u - 0.5)
    y0f = wp.floor(v - 0.5)
    x = wp.clamp(int(x0f) + (k % 2), 0, w - 1)
    y = wp.clamp(int(y0f) + (k / 2), 0, h - 1)
    return (c * h + y) * w + x


@wp.kernel
def record_texels(
    view: View,
    rig: PlanarRig,
    dep: wp.array3d(dtype=float),
    h: int,
    w: int,
    focus: float,
    alpha: float,
    s: float,
    maxk: int,
    # outputs
    count: wp.array2d(dtype=int),
    texels: wp.array3d(dtype=int),
):
    """Texels read by render_focus_plane at each pixel: count[i, j] cameras, 4 texels each."""
    bi, j = wp.tid()
    i = band_row(view, bi)
    d = pixel_ray(i, j, view.rot, view.k)
    o = view.origin
    t_uv = ray_plane(o, d, wp.vec3(0.0), rig.n)
    t_f = ray_plane(o, d, -rig.n * focus, rig.n)
    n = int(0)
    if t_uv >= FAR_DEPTH or t_f <= 0.0 or t_f >= FAR_DEPTH:
        count[i, j] = 0
        return
    xr = o + d * t_uv
    x = wp.vec3(wp.dot(xr, rig.u_axis), wp.dot(xr, rig.v_axis), 0.0)
    p = o + d * t_f
    cams = rig.cams
    win = window(rig, x, alpha)
    # the nearest aperture camera normalises the weights (the render leaves out those below
    # MIN_WEIGHT of its weight)
    dmin = float(alpha)
    for r in range(win[3]):
        run = run_of(cams, win, r)
        for e in range(run[0], run[1]):
            dmin = wp.min(dmin, distance(cams, cams.cell_items[e], x))
    for r in range(win[3]):
        run = run_of(cams, win, r)
        for e in range(run[0], run[1]):
            c = cams.cell_items[e]
            dd = distance(cams, c, x)
            if dd < alpha:
                wt = aperture_weight(dd, dmin, alpha, s)
                uvz = project(p, cams.pos[c], cams.rot[c], cams.k[c])
                if wt > 0.0 and in_image(uvz, w, h) and n < maxk:
                    for q in range(4):
                        texels[i, j, n * 4 + q] = texel_flat(c, uvz[0], uvz[1], h, w, q)
                    n += 1
    if n == 0:
        c = nearest(rig, x, p, alpha, 1, w, h, dep, 0.0)
        if c >= 0:
            uvz = project(p, cams.pos[c], cams.rot[c], cams.k[c])
            for q in range(4):
                texels[i, j, q] = texel_flat(c, uvz[0], uvz[1], h, w, q)
            n = 1
    count[i, j] = n


@wp.kernel
def gather_floor(
    row0: int,
    row_step: int,
    row_block: int,
    colour: wp.array(dtype=wp.vec3),
    count: wp.array2d(dtype=int),
    texels: wp.array3d(dtype=int),
    # outputs
    out: wp.array2d(dtype=wp.vec3),
):
    """Read the recorded texels and add them: the memory traffic of the render, no arithmetic."""
    bi, j = wp.tid()
    i = block_row(row0, row_step, row_block, bi)
    acc = wp.vec3(0.0)
    for e in range(count[i, j] * 4):
        acc += colour[texels[i, j, e]]
    out[i, j] = acc


@wp.func
def texel_at(tile: wp.array2d(dtype=wp.vec3), y: int, x: int) -> wp.vec3:
    """Texel (y, x) of a float32 tile."""
    return tile[y, x]


@wp.func
def texel_at(tile: wp.array2d(dtype=wp.vec3ub), y: int, x: int) -> wp.vec3:
    """Texel (y, x) of an 8-bit atlas, in [0, 1] (``texel``'s)."""
    q = tile[y, x]
    return wp.vec3(float(q[0]), float(q[1]), float(q[2])) * INV_255


@wp.func
def bilinear_at(tile: Any, y0t: int, x0t: int, h: int, w: int, u: float, v: float) -> wp.vec3:
    """``fetch_bilinear``'s footprint and weights at (u, v) of the h x w tile whose texel (0, 0)
    is ``tile``'s (y0t, x0t) (a float32 tile, or an 8-bit atlas: ``texel_at``)."""
    q, f = bilinear_footprint(u, v, h, w)
    x0 = q[0] + x0t
    x1 = q[1] + x0t
    y0 = q[2] + y0t
    y1 = q[3] + y0t
    a = texel_at(tile, y0, x0) * (1.0 - f[0]) + texel_at(tile, y0, x1) * f[0]
    b = texel_at(tile, y1, x0) * (1.0 - f[0]) + texel_at(tile, y1, x1) * f[0]
    return a * (1.0 - f[1]) + b * f[1]


@wp.func
def control_row(view: View, rig: PlanarRig, tile: Any, y0t: int, x0t: int, h: int, w: int, cam: int, focus: float,
                i: int, out: wp.array2d(dtype=wp.vec3)):
    """Row i of the control: each pixel's ray (``pixel_ray``'s) to the focus plane, projected
    into camera cam, a bilinear fetch of its tile (``bilinear_at``); the camera, the plane and
    the ray's row term found once a row."""
    o = view.origin
    p0 = -rig.n * focus
    cpos = rig.cams.pos[cam]
    crot = rig.cams.rot[cam]
    ck = rig.cams.k[cam]
    rot = view.rot
    k = view.k
    vy = -(float(i) + 0.5 - k[3]) / k[1]  # ``pixel_ray``'s, once a row
    for j in range(out.shape[1]):
        d = wp.normalize(rot * wp.vec3((float(j) + 0.5 - k[2]) / k[0], vy, -1.0))
        t_f = ray_plane(o, d, p0, rig.n)
        p = o + d * t_f
        uvz = project(p, cpos, crot, ck)
        out[i, j] = bilinear_at(tile, y0t, x0t, h, w, uvz[0], uvz[1])


# The control's own Warp module, compiled as its C twin is (benchmarks/c_twin): multiply-adds
# fused across statements (-ffp-contract=fast; Warp's default contracts none, each operation
# being a statement of its own), so the two do the same arithmetic; the other kernels here keep
# the render's rounding (``record_texels`` must pick the render's texels).
CONTROL_MODULE = __name__ + "_control"
wp.set_module_options({"cpu_compiler_flags": "-march=native -ffp-contract=fast"}, module=CONTROL_MODULE)


def _make_texture_control(is8: bool):
    @wp.kernel(enable_backward=False, module=CONTROL_MODULE)
    def texture_control(
        view: View,
        rig: PlanarRig,
        colour: Tiles,  # the render's tiles (the same fetch as the kernels)
        cam: int,
        focus: float,
        # outputs
        out: wp.array2d(dtype=wp.vec3),
    ):
        """Seed 8.2 control: the focus plane textured with one camera's image (one bilinear
        fetch a pixel, as ``fetch_bilinear``). A thread per row, its pixels in a loop: a 1-D
        launch splits no thread index into row and column (two 64-bit divisions a pixel on the
        CPU), and the camera, the plane and the tile (a 2-D view, or its place in an atlas) are
        found once a row; one kernel per texel type, so the fetch has no branch on it."""
        bi = wp.tid()
        i = band_row(view, bi)
        if wp.static(is8):
            r = cam / colour.cols
            control_row(view, rig, colour.b, r * colour.h, (cam - r * colour.cols) * colour.w, colour.h, colour.w, cam,
                        focus, i, out)
        else:
            control_row(view, rig, colour.f[cam], 0, 0, colour.h, colour.w, cam, focus, i, out)

    return texture_control


# [is8]: the control of float32 tiles and of an 8-bit atlas
texture_control = {is8: _make_texture_control(is8) for is8 in (False, True)}


class Floor:
    """The gather floor of one focus-plane view of a ``PlanarState``.

    Args:
        state: the uploaded frame (``lfplay.playback.state.PlanarState``).
        pose, k: the view (``Pose``, ``Intrinsics``).
        focus, alpha, s: the focus-plane render's arguments.
        maxk: most cameras recorded per pixel (grown automatically when too small).
    """

    def __init__(self, state, pose, k, *, focus: float, alpha: float, s: float, maxk: int = 16, threads=None):
        self.state, self.pose, self.k = state, pose, k
        self.h, self.w = k.height, k.width
        _, th, tw = state.colour.f.shape
        self.tile = (th, tw)
        self.flat = state.colour.f.flatten()
        while True:
            self.count = wp.zeros((self.h, self.w), dtype=int)
            self.texels = wp.zeros((self.h, self.w, 4 * maxk), dtype=int)

            def band(r0, r1):
                wp.launch(record_texels, dim=(r1 - r0, self.w),
                          inputs=[state._view(pose, k, r0), state.rig, state.depth, th, tw, float(focus), float(alpha), float(s), int(maxk)],
                          outputs=[self.count, self.texels], device="cpu")

            run_bands(band, self.h, threads)
            cnt = self.count.numpy()
            if cnt.max() < maxk:
                break
            maxk *= 2
        self.maxk = maxk
        self.out = wp.zeros((self.h, self.w), dtype=wp.vec3)

    @property
    def texel_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """(count (H, W), texels (H, W, 4 maxk)) flat tile-major texel indices (valid up to 4 count)."""
        return self.count.numpy(), self.texels.numpy()

    @property
    def texels_read(self) -> int:
        return int(self.count.numpy().sum()) * 4

    def run(self, threads=None) -> np.ndarray:
        """One gather pass; returns the (H, W, 3) sums of the texels."""

        def band(r0, step, block, n):
            wp.launch(gather_floor, dim=(n, self.w), inputs=[int(r0), int(step), int(block), self.flat, self.count,
                                                             self.texels], outputs=[self.out], device="cpu")

        run_rows(band, self.h, threads, split=EVEN_SPLIT)
        return self.out


def run_texture_control(state, pose, k, *, focus: float, cam: int, out=None, threads=None):
    """One render of the seed's control; returns the Warp (H, W) vec3 output array."""
    h, w = k.height, k.width
    out = wp.empty((h, w), dtype=wp.vec3) if out is None else out

    kernel = texture_control[bool(state.colour.is8)]

    def band(r0, step, block, n):  # the rows as the kernels' launches take them (``run_rows``): a thread a row
        wp.launch(kernel, dim=n, inputs=[state._view(pose, k, r0, step, block), state.rig, state.colour,
                                         int(cam), float(focus)], outputs=[out], device="cpu")

    run_rows(band, h, threads, split=EVEN_SPLIT)
    return out


def reference_texels(state, pose, k, *, focus: float, alpha: float, s: float = 1.0) -> list[set]:
    """NumPy twin of ``record_texels`` for tests: per pixel, the set of flat texel indices read
    (cameras inside the aperture, weighted at least MIN_WEIGHT of the nearest one's with
    exponent s, whose image contains the focus point)."""
    from lfplay.geometry.camera import Camera
    from lfplay.geometry.pose import Pose

    _, th, tw = state.colour.f.shape
    org = state.origin
    o, d = Camera(Pose(pose.position - org, pose.orientation), k).rays()
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    n = state.surface.normal
    t_uv = -(o @ n) / (d @ n)
    t_f = (-focus - (o @ n)) / (d @ n)
    x = o + d * t_uv[:, None]
    ab = np.stack([x @ state.surface.u_axis, x @ state.surface.v_axis], -1)
    p = o + d * t_f[:, None]
    out = [set() for _ in range(len(o))]
    dists = np.linalg.norm(ab[:, None, :] - state.cam_uv[None, :, :], axis=-1)
    wgt = aperture_weights(dists, alpha, s)[1]  # 0 outside the aperture and below MIN_WEIGHT
    for c, cam in enumerate(state.cameras):
        dist = dists[:, c]
        q = (p - (cam.pose.position - org)) @ cam.pose.rotation
        z = -q[:, 2]
        kk = cam.intrinsics
        u = kk.fx * q[:, 0] / z + kk.cx
        v = kk.cy - kk.fy * q[:, 1] / z
        ok = (dist < alpha) & (wgt[:, c] > 0) & (z > 0) & (u >= 0) & (v >= 0) & (u <= tw) & (v <= th)
        for idx in np.flatnonzero(ok):
            x0, y0 = int(np.floor(u[idx] - 0.5)), int(np.floor(v[idx] - 0.5))
            for dy in (0, 1):
                for dx in (0, 1):
                    xx = min(max(x0 + dx, 0), tw - 1)
                    yy = min(max(y0 + dy, 0), th - 1)
                    out[idx].add((c * th + yy) * tw + xx)
    return out
