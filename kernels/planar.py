"""Planar light-field kernels (seed 7.3-7.6): focus-plane and depth-based focusing.

What is planar here is only the surface (the rig plane, a focus plane parallel to it, the
near/far bracket as plane depths) and the camera lookup (a uniform grid of cells over the
plane, CSR lists, so per-pixel cost depends on the aperture, not the camera count); the
blend, the depth search and the fallback order are ``common.Family``'s. One kernel per
focus mode, so the focus-plane path never pays for the depth search. Plus the refocus
fast path (a viewer on the plane of a parallel rig).
"""

import warp as wp

from .common import (
    FALLBACK_COV,
    FAR_DEPTH,
    Family,
    RigCameras,
    Search,  # noqa: F401  (the host builds it from this module)
    View,
    fetch_bilinear,
    pixel_ray,
    ray_plane,
)

# forward passes only: no adjoint code to compile (planar: 10 s instead of 17 s here)
wp.set_module_options({"enable_backward": False})


@wp.struct
class PlanarRig:
    n: wp.vec3  # rig plane normal (towards the viewer side); plane passes through 0
    u_axis: wp.vec3
    v_axis: wp.vec3
    cams: RigCameras  # x = (u, v, 0): camera centres in plane coordinates; near = cell
    grid_origin: wp.vec2
    cell: float
    gnx: int
    gny: int
    # a parallel rig's joint field of view (``in_view``; view_ok = 0: not parallel, no test):
    # camera axes, the range of the centres along them (a_min, a_max, b_min, b_max) and the
    # widening of the image edges per unit depth (left, right, bottom, top)
    view_ok: int
    view_x: wp.vec3
    view_y: wp.vec3
    view_ab: wp.vec4
    view_slope: wp.vec4


@wp.func
def cell_of(rig: PlanarRig, a: float, gx0: float, gn: int) -> int:
    """Grid column (or row) of plane coordinate a, clamped to the grid (in float: no int overflow)."""
    return int(wp.clamp(wp.floor((a - gx0) / rig.cell), 0.0, float(gn - 1)))


@wp.func
def window(rig: PlanarRig, x: wp.vec3, r: float) -> wp.vec4i:
    """The rectangle of grid cells that overlaps the square of half-side r around x: its
    rows are runs of consecutive cells (cells are numbered row by row)."""
    i0 = cell_of(rig, x[0] - r, rig.grid_origin[0], rig.gnx)
    i1 = cell_of(rig, x[0] + r, rig.grid_origin[0], rig.gnx)
    j0 = cell_of(rig, x[1] - r, rig.grid_origin[1], rig.gny)
    j1 = cell_of(rig, x[1] + r, rig.grid_origin[1], rig.gny)
    return wp.vec4i(j0 * rig.gnx + i0, i1 - i0 + 1, rig.gnx, j1 - j0 + 1)


@wp.func
def surface(rig: PlanarRig, o: wp.vec3, d: wp.vec3) -> wp.vec4:
    """(u, v, 0, t): where the view line crosses the rig plane (t may be negative: a viewer
    in front of the rig); t = FAR_DEPTH for a ray parallel to the plane."""
    t = ray_plane(o, d, wp.vec3(0.0), rig.n)
    if t >= FAR_DEPTH:
        return wp.vec4(0.0, 0.0, 0.0, FAR_DEPTH)
    x = o + d * t
    return wp.vec4(wp.dot(x, rig.u_axis), wp.dot(x, rig.v_axis), 0.0, t)


@wp.func
def bracket(rig: PlanarRig, o: wp.vec3, d: wp.vec3, t_x: float, sp: Search) -> wp.vec2:
    """Ray parameters of the scene's near and far planes (plane depths from the rig plane)."""
    zo = -wp.dot(o, rig.n)
    dz = -wp.dot(d, rig.n)
    t1 = (sp.near - zo) / dz
    t2 = (sp.far - zo) / dz
    t_hi = wp.max(t1, t2)
    return wp.vec2(wp.max(wp.min(t1, t2), t_hi * 1.0e-6), t_hi)


@wp.func
def focus_t(rig: PlanarRig, o: wp.vec3, d: wp.vec3, focus: float) -> float:
    """Ray parameter of the focus plane, ``focus`` behind the rig plane (seed 7.4)."""
    return ray_plane(o, d, -rig.n * focus, rig.n)


@wp.func
def foot(rig: PlanarRig, p: wp.vec3) -> wp.vec3:
    """Plane coordinates of p's orthogonal projection on the rig plane."""
    return wp.vec3(wp.dot(p, rig.u_axis), wp.dot(p, rig.v_axis), 0.0)


@wp.func
def in_view(rig: PlanarRig, p: wp.vec3) -> bool:
    """False only where no camera of a parallel rig has p in its image: camera c (centre a_c,
    b_c along the camera axes, principal point cx_c, cy_c) has it where p's coordinates (X, Y)
    at depth z behind the plane lie in [a_c - cx_c z / fx, a_c + (w - cx_c) z / fx] and
    [b_c - (h - cy_c) z / fy, b_c + cy_c z / fy]; the union lies in the bounds of those over
    the rig (widened by 1e-4 of their size against rounding)."""
    if rig.view_ok == 0:
        return True
    z = -wp.dot(p, rig.n)
    if z <= 0.0:
        return False
    px = wp.dot(p, rig.view_x)
    py = wp.dot(p, rig.view_y)
    ab = rig.view_ab
    sl = rig.view_slope
    x0 = ab[0] - sl[0] * z
    x1 = ab[1] + sl[1] * z
    y0 = ab[2] - sl[2] * z
    y1 = ab[3] + sl[3] * z
    ex = 1.0e-4 * (x1 - x0) + 1.0e-6
    ey = 1.0e-4 * (y1 - y0) + 1.0e-6
    return px >= x0 - ex and px <= x1 + ex and py >= y0 - ey and py <= y1 + ey


_family = Family(PlanarRig, window, surface, bracket, focus_t, foot, __name__, in_view=in_view)
render_focus = _family.render_focus  # (view, rig, colour, dep, focus, alpha, s) -> rgb, depth, coverage
render_depth = _family.render_depth  # [(occlusion, proxy)] (view, rig, colour, dep, search cameras, sp, alpha, s)
nearest = _family.nearest


# ----------------------------------------------------------------------------------------
# Refocus fast path (seed 7.4's "ratios" simplification taken to its end): when the viewer
# sits on the rig plane with the cameras' own orientation and intrinsics, and every camera
# is parallel to the plane, each camera's image is only shifted by a constant for the whole
# frame and its aperture weight is a constant too. The frame is then a weighted sum of
# shifted images, streamed one camera at a time (no geometry per pixel).
@wp.func
def clamped_tap(
    colour: wp.array3d(dtype=wp.vec3), c: int, y0: int, y1: int, x: int,
    w00: float, w01: float, w10: float, w11: float, wt: float,
) -> wp.vec4:
    """A weighted 2x2 footprint at column x whose columns are clamped to the image."""
    w = colour.shape[2]
    x0 = wp.clamp(x, 0, w - 1)
    x1 = wp.clamp(x + 1, 0, w - 1)
    col = colour[c, y0, x0] * w00 + colour[c, y0, x1] * w01 + colour[c, y1, x0] * w10 + colour[c, y1, x1] * w11
    return wp.vec4(col[0], col[1], col[2], wt)


@wp.kernel
def refocus_accumulate(
    colour: wp.array3d(dtype=wp.vec3),
    cams: wp.array(dtype=int),
    shifts: wp.array(dtype=wp.vec3),
    row0: int,
    span: int,
    # outputs
    acc: wp.array2d(dtype=wp.vec4),
):
    """acc += w_c * (bilinear colour of camera c at the pixel shifted by (du_c, dv_c), 1) for
    every camera c of ``cams`` (shifts[q] = (du, dv, w)), where the shifted pixel is in image.

    Each camera's shift is the same for every pixel, so are its bilinear weights: a thread
    walks ``span`` pixels of a row for one camera after another, its accumulators staying
    in cache (a thread per pixel costs more than the work here).
    """
    bi, jb = wp.tid()
    i = bi + row0
    h = colour.shape[1]
    w = colour.shape[2]
    j0 = jb * span
    j1 = wp.min(j0 + span, acc.shape[1])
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
                a0 = colour[c, y0, ja + ix]
                b0 = colour[c, y1, ja + ix]
                for j in range(ja, jb2):
                    a1 = colour[c, y0, j + ix + 1]
                    b1 = colour[c, y1, j + ix + 1]
                    col = a0 * w00 + a1 * w01 + b0 * w10 + b1 * w11
                    acc[i, j] = acc[i, j] + wp.vec4(col[0], col[1], col[2], wt)
                    a0 = a1
                    b0 = b1
            for j in range(jlo, ja):
                acc[i, j] = acc[i, j] + clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)
            for j in range(jb2, jhi):
                acc[i, j] = acc[i, j] + clamped_tap(colour, c, y0, y1, j + ix, w00, w01, w10, w11, wt)


@wp.kernel
def refocus_fallback(
    colour: wp.array3d(dtype=wp.vec3),
    c: int,
    du: float,
    dv: float,
    row0: int,
    # outputs
    acc: wp.array2d(dtype=wp.vec4),
):
    """For pixels no aperture camera saw (acc.w == 0): this camera's sample, marked by w = -1
    (the nearest camera first, as the general kernel's fallback)."""
    bi, j = wp.tid()
    i = bi + row0
    if acc[i, j][3] == 0.0:
        u = float(j) + 0.5 + du
        v = float(i) + 0.5 + dv
        if u >= 0.0 and v >= 0.0 and u <= float(colour.shape[2]) and v <= float(colour.shape[1]):
            col = fetch_bilinear(colour, c, u, v)
            acc[i, j] = wp.vec4(col[0], col[1], col[2], -1.0)


@wp.kernel
def refocus_finalize(
    acc: wp.array2d(dtype=wp.vec4),
    view: View,
    n: wp.vec3,
    focus: float,
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """rgb = acc.rgb / acc.w (coverage 1), or a fallback camera's sample (w = -1: coverage
    FALLBACK_COVERAGE), depth along the ray; nothing (coverage 0) where no camera saw it."""
    bi, j = wp.tid()
    i = bi + view.row0
    a = acc[i, j]
    d = pixel_ray(i, j, view.rot, view.k)
    t_f = ray_plane(view.origin, d, -n * focus, n)
    if a[3] > 0.0:
        out_rgb[i, j] = wp.vec3(a[0], a[1], a[2]) / a[3]
        out_cov[i, j] = 1.0
        out_depth[i, j] = t_f
    elif a[3] < 0.0:
        out_rgb[i, j] = wp.vec3(a[0], a[1], a[2])
        out_cov[i, j] = FALLBACK_COV
        out_depth[i, j] = t_f
    else:
        out_rgb[i, j] = wp.vec3(0.0)
        out_cov[i, j] = 0.0
        out_depth[i, j] = 0.0
