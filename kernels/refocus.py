"""The refocus fast path, a planar blend (ray setup -> intersection -> camera lookup -> depth
search -> sampling/weights -> blend -> fill) for one case: the viewer sits on the rig plane with
the cameras' own orientation and intrinsics, and every camera is parallel to the plane (the
"ratios" simplification of Cordingley 2017, section 7.4, taken to its end). Each camera's image
is then only shifted by a constant for the whole frame and its aperture weight is a constant
too: the frame is a weighted sum of shifted images, streamed one camera at a time (no geometry
per pixel). The host (``lfplay.playback.planar``) computes the shifts and weights.
"""

import warp as wp

from .common import FALLBACK_COV
from .blend import unit_rgb
from .intersect import ray_plane
from .rays import View, band_row, pixel_ray
from .reliability import reliable, spread_exceeds
from .sampling import Tiles, fetch_bilinear, texel


@wp.func
def clamped_tap(
    colour: Tiles, c: int, y0: int, y1: int, x: int,
    w00: float, w01: float, w10: float, w11: float, wt: float,
) -> wp.vec4:
    """A weighted 2x2 footprint at column x whose columns are clamped to the image."""
    w = colour.w
    x0 = wp.clamp(x, 0, w - 1)
    x1 = wp.clamp(x + 1, 0, w - 1)
    col = (texel(colour, c, y0, x0) * w00 + texel(colour, c, y0, x1) * w01 + texel(colour, c, y1, x0) * w10
           + texel(colour, c, y1, x1) * w11)
    return wp.vec4(col[0], col[1], col[2], wt)


@wp.func
def refocus_accumulate(
    colour: Tiles,
    cams: wp.array(dtype=int),
    shifts: wp.array(dtype=wp.vec3),
    i: int,
    j0: int,
    j1: int,
    acc: wp.array2d(dtype=wp.vec4),
    acc2: wp.array2d(dtype=float),
):
    """acc[i, j0:j1] += w_c * (bilinear colour of camera c at the pixel shifted by (du_c, dv_c), 1)
    for every camera c of ``cams`` (shifts[q] = (du, dv, w)), where the shifted pixel is in image;
    acc2[i, j0:j1] += w_c |colour|^2 (the reliability rule's spread, ``reliability.reliable``).

    Each camera's shift is the same for every pixel, so are its bilinear weights: the row's
    pixels are walked for one camera after another, the accumulators staying in cache.
    """
    h = colour.h
    w = colour.w
    for q in range(cams.shape[0]):
        c = cams[q]
        sh = shifts[q]
        v = float(i) + 0.5 + sh[1]
        if v >= 0.0 and v <= float(h):
            y = v - 0.5
            y0f = wp.floor(y)
            fy = y - y0f
            y0 = wp.clamp(int(y0f), 0, h - 1)
            y1 = wp.clamp(int(y0f) + 1, 0, h - 1)
            x0f = wp.floor(sh[0])
            fx = sh[0] - x0f
            ix = int(x0f)
            wt = sh[2]
            inv_wt = 1.0 / wt  # (col below is the colour times wt)
            w00 = (1.0 - fx) * (1.0 - fy) * wt
            w01 = fx * (1.0 - fy) * wt
            w10 = (1.0 - fx) * fy * wt
            w11 = fx * fy * wt
            # pixels whose shifted centre is in the image: 0 <= j + 0.5 + du <= w
            jlo = wp.max(j0, int(wp.ceil(-0.5 - sh[0])))
            jhi = wp.min(j1, int(wp.floor(float(w) - 0.5 - sh[0])) + 1)
            # inside them, those whose 2x2 footprint needs no clamping
            ja = wp.min(wp.max(jlo, -ix), jhi)
            jb2 = wp.max(wp.min(jhi, w - 1 - ix), ja)
            if jb2 > ja:
                # the right texels of one pixel are the left texels of the next: 2 loads a pixel
                a0 = texel(colour, c, y0, ja + ix)
                b0 = texel(colour, c, y1, ja + ix)
                for j in range(ja, jb2):
                    a1 = texel(colour, c, y0, j + ix + 1)
                    b1 = texel(colour, c, y1, j + ix + 1)
                    col = a0 * w00 + a1 * w01 + b0 * w10 + b1 * w11
                    acc[i, j] = acc[i, j] + wp.vec4(col[0], col[1], col[2], wt)
                    acc2[i, j] = acc2[i, j] + wp.dot(col, col) * inv_wt
                    a0 = a1
                    b0 = b1
            for j in range(jlo, ja):
                tap = clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)
                acc[i, j] = acc[i, j] + tap
                acc2[i, j] = acc2[i, j] + (tap[0] * tap[0] + tap[1] * tap[1] + tap[2] * tap[2]) * inv_wt
            for j in range(jb2, jhi):
                tap = clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)
                acc[i, j] = acc[i, j] + tap
                acc2[i, j] = acc2[i, j] + (tap[0] * tap[0] + tap[1] * tap[1] + tap[2] * tap[2]) * inv_wt



def make_refocus_rows(module: str):
    """The refocus kernel, built into Warp module ``module`` (the planar kind's)."""

    @wp.kernel(enable_backward=False, module=module)
    def refocus_rows(
        view: View,
        colour: Tiles,
        cams: wp.array(dtype=int),
        shifts: wp.array(dtype=wp.vec3),
        near_w: wp.array(dtype=wp.vec2),
        order: wp.array(dtype=int),
        order_shifts: wp.array(dtype=wp.vec2),
        n: wp.vec3,
        focus: float,
        acc: wp.array2d(dtype=wp.vec4),
        acc2: wp.array2d(dtype=float),
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """The refocus fast path, a thread per row (long runs amortise the per-thread cost best
        here): the aperture cameras ``cams`` accumulated (``refocus_accumulate``), then each
        pixel: rgb = acc.rgb / acc.w through the reliability rule (``reliability.reliable``: the
        near cameras' sample and the rule's mean distances, near_w[q] = (near weight, aperture
        distance) of cams[q], gathered only where the cameras' spread calls for it;
        coverage 1); where no aperture camera saw it, the first
        camera of ``order`` (every camera, nearest first; order_shifts[q] its (du, dv)) that has
        the shifted pixel in its image, as the general kernel's fallback (in focus-plane mode,
        'sees' is 'has it in view'; coverage FALLBACK_COVERAGE); nothing (coverage 0) where none
        has. rgb clamped to [0, 1] as ``put`` does; depth along the ray to the focus plane."""
        bi, _ = wp.tid()
        i = band_row(view, bi)
        wd = out_rgb.shape[1]
        for j in range(wd):
            acc[i, j] = wp.vec4(0.0)
            acc2[i, j] = 0.0
        refocus_accumulate(colour, cams, shifts, i, 0, wd, acc, acc2)
        for j in range(wd):
            a = acc[i, j]
            if a[3] > 0.0:
                mean = wp.vec3(a[0], a[1], a[2]) / a[3]
                sq = acc2[i, j] / a[3]
                if spread_exceeds(mean, sq):
                    # the near cameras' sample: the aperture cameras that have the shifted pixel in view
                    n_acc = wp.vec3(0.0)
                    n_sum = float(0.0)
                    e_mean = float(0.0)
                    e_near = float(0.0)
                    for q in range(cams.shape[0]):
                        u = float(j) + 0.5 + shifts[q][0]
                        v = float(i) + 0.5 + shifts[q][1]
                        if u >= 0.0 and v >= 0.0 and u <= float(colour.w) and v <= float(colour.h):
                            nw = near_w[q][0]
                            e_mean += shifts[q][2] * near_w[q][1]
                            e_near += nw * near_w[q][1]
                            if nw > 0.0:
                                n_acc += fetch_bilinear(colour, cams[q], u, v) * nw
                                n_sum += nw
                    e_mean = e_mean / a[3]
                    e_near = e_near / wp.max(n_sum, 1.0e-30)
                    mean = reliable(mean, sq, n_acc, n_sum, e_mean * e_mean, e_near * e_near)
                out_rgb[i, j] = unit_rgb(mean)
                out_cov[i, j] = 1.0
            else:
                out_rgb[i, j] = wp.vec3(0.0)
                out_cov[i, j] = 0.0
                for q in range(order.shape[0]):
                    u = float(j) + 0.5 + order_shifts[q][0]
                    v = float(i) + 0.5 + order_shifts[q][1]
                    if u >= 0.0 and v >= 0.0 and u <= float(colour.w) and v <= float(colour.h):
                        out_rgb[i, j] = unit_rgb(fetch_bilinear(colour, order[q], u, v))
                        out_cov[i, j] = FALLBACK_COV
                        break
            if out_cov[i, j] > 0.0:
                out_depth[i, j] = ray_plane(view.origin, pixel_ray(i, j, view.rot, view.k), -n * focus, n)
            else:
                out_depth[i, j] = 0.0


    return refocus_rows
