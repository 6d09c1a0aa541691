"""Planar light-field kernels (seed 7.3-7.6): focus-plane and depth-based focusing.

One kernel per focus mode, so the focus-plane path never pays for the depth search.
Cameras inside the virtual aperture are found through a uniform grid of cells over the
rig plane (CSR lists), so per-pixel cost depends on the aperture, not the camera count.
"""

import warp as wp

from .common import (
    put,
    single_camera,
    visible,
    weighted_mean,
    Search,
    search_camera,
    FAR_DEPTH,
    aperture_weight,
    fetch_bilinear,
    in_image,
    pixel_ray,
    project,
    ray_plane,
)

# forward passes only: no adjoint code to compile (planar: 10 s instead of 17 s here)
wp.set_module_options({"enable_backward": False})


@wp.struct
class View:
    origin: wp.vec3  # viewer position, relative to the rig origin
    rot: wp.mat33  # world_from_camera
    k: wp.vec4  # fx, fy, cx, cy
    row0: int  # first row of this band


@wp.struct
class PlanarRig:
    n: wp.vec3  # rig plane normal (towards the viewer side); plane passes through 0
    u_axis: wp.vec3
    v_axis: wp.vec3
    cam_pos: wp.array(dtype=wp.vec3)  # [C]
    cam_rot: wp.array(dtype=wp.mat33)  # [C] camera_from_world
    cam_k: wp.array(dtype=wp.vec4)  # [C]
    cam_uv: wp.array(dtype=wp.vec2)  # [C] camera centre in plane coordinates
    grid_origin: wp.vec2
    cell: float
    gnx: int
    gny: int
    cell_start: wp.array(dtype=int)  # [gnx * gny + 1]
    cell_items: wp.array(dtype=int)  # [C]


@wp.func
def cell_of(rig: PlanarRig, a: float, gx0: float, gn: int) -> int:
    c = int(wp.floor((a - gx0) / rig.cell))
    return wp.clamp(c, 0, gn - 1)


@wp.func
def nearest_camera(rig: PlanarRig, a: float, b: float, p: wp.vec3, w: int, h: int, seeing: int) -> int:
    """Nearest camera centre to plane point (a, b), by a ring search over grid cells; with
    ``seeing`` set, the nearest whose image contains the point p (the blend's fallback when
    no camera inside the aperture sees p). Ties go to the lower camera index; -1 if none."""
    ci = cell_of(rig, a, rig.grid_origin[0], rig.gnx)
    cj = cell_of(rig, b, rig.grid_origin[1], rig.gny)
    best = int(-1)
    best_d = float(3.0e38)
    found_ring = int(-1)
    rmax = wp.max(rig.gnx, rig.gny)
    r = int(0)
    while r <= rmax:
        for gj in range(cj - r, cj + r + 1):
            for gi in range(ci - r, ci + r + 1):
                if gi >= 0 and gj >= 0 and gi < rig.gnx and gj < rig.gny:
                    if wp.max(wp.abs(gi - ci), wp.abs(gj - cj)) == r:
                        cidx = gj * rig.gnx + gi
                        for e in range(rig.cell_start[cidx], rig.cell_start[cidx + 1]):
                            c = rig.cell_items[e]
                            dd = wp.length(rig.cam_uv[c] - wp.vec2(a, b))
                            if dd < best_d or (dd == best_d and c < best):
                                ok = True
                                if seeing != 0:
                                    ok = in_image(project(p, rig.cam_pos[c], rig.cam_rot[c], rig.cam_k[c]), w, h)
                                if ok:
                                    best_d = dd
                                    best = c
        if best >= 0 and found_ring < 0:
            found_ring = r
        if found_ring >= 0 and r >= found_ring + 1:
            break
        r += 1
    return best


def _make_blend(occlusion: bool):
    @wp.func
    def blend(
        rig: PlanarRig,
        colour: wp.array3d(dtype=wp.vec3),
        dep: wp.array3d(dtype=float),
        p: wp.vec3,
        a: float,
        b: float,
        alpha: float,
        s: float,
        tol: float,
    ) -> wp.vec4:
        """Aperture-weighted blend at focus point p (seed 7.4); returns (r, g, b, coverage).

        Cameras inside the aperture disc around (a, b) are weighted by
        (alpha - |x - c|)^s. In the occlusion-aware variant, cameras whose own depth
        shows an occluder in front of p are left out (unless no camera sees p). When no
        camera inside the aperture sees p, the nearest camera is used.
        """
        h = colour.shape[1]
        w = colour.shape[2]
        acc = wp.vec3(0.0)
        wsum = float(0.0)
        wall = float(0.0)
        acc_o = wp.vec3(0.0)  # occluded but in image: used only when nobody sees p
        wsum_o = float(0.0)
        i0 = cell_of(rig, a - alpha, rig.grid_origin[0], rig.gnx)
        i1 = cell_of(rig, a + alpha, rig.grid_origin[0], rig.gnx)
        j0 = cell_of(rig, b - alpha, rig.grid_origin[1], rig.gny)
        j1 = cell_of(rig, b + alpha, rig.grid_origin[1], rig.gny)
        # One pass with weights normalised by alpha (the ratio is unchanged); only when every
        # weight underflows (huge exponents) a second pass normalises by the nearest camera.
        norm_d = float(0.0)
        passes = int(0)
        while passes < 2:
            acc = wp.vec3(0.0)
            wsum = float(0.0)
            wall = float(0.0)
            acc_o = wp.vec3(0.0)
            wsum_o = float(0.0)
            dmin = float(alpha)
            for gj in range(j0, j1 + 1):
                for gi in range(i0, i1 + 1):
                    cidx = gj * rig.gnx + gi
                    for e in range(rig.cell_start[cidx], rig.cell_start[cidx + 1]):
                        c = rig.cell_items[e]
                        dd = wp.length(rig.cam_uv[c] - wp.vec2(a, b))
                        if dd < alpha:
                            dmin = wp.min(dmin, dd)
                            wt = aperture_weight(dd, norm_d, alpha, s)
                            wall += wt
                            if wt > 0.0:
                                uvz = project(p, rig.cam_pos[c], rig.cam_rot[c], rig.cam_k[c])
                                if in_image(uvz, w, h):
                                    col = fetch_bilinear(colour, c, uvz[0], uvz[1])
                                    seen = True
                                    if wp.static(occlusion):
                                        seen = visible(dep, c, uvz, tol)
                                    if seen:
                                        acc += col * wt
                                        wsum += wt
                                    else:
                                        acc_o += col * wt
                                        wsum_o += wt
            passes += 1
            if passes == 1 and dmin < alpha and wall < 1.0e-30:
                norm_d = dmin
            else:
                passes = 2
        if wsum > 0.0:
            return weighted_mean(acc, wsum, wall)
        if wsum_o > 0.0:
            return weighted_mean(acc_o, wsum_o, wall)
        c = nearest_camera(rig, a, b, p, w, h, 1)
        if c >= 0:
            return single_camera(colour, c, p, rig.cam_pos[c], rig.cam_rot[c], rig.cam_k[c])
        return wp.vec4(0.0, 0.0, 0.0, 0.0)

    return blend


blend_plain = _make_blend(False)
blend_occlusion = _make_blend(True)


@wp.kernel
def render_focus_plane(
    view: View,
    rig: PlanarRig,
    colour: wp.array3d(dtype=wp.vec3),
    dep: wp.array3d(dtype=float),
    focus: float,
    alpha: float,
    s: float,
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """Seed 7.4: intersect the rig plane and the focus plane, blend the aperture's cameras."""
    bi, j = wp.tid()
    i = bi + view.row0
    d = pixel_ray(i, j, view.rot, view.k)
    o = view.origin
    t_uv = ray_plane(o, d, wp.vec3(0.0), rig.n)
    t_f = ray_plane(o, d, -rig.n * focus, rig.n)
    if t_uv >= FAR_DEPTH or t_f <= 0.0 or t_f >= FAR_DEPTH:
        put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
        return
    x = o + d * t_uv
    a = wp.dot(x, rig.u_axis)
    b = wp.dot(x, rig.v_axis)
    r = blend_plain(rig, colour, dep, o + d * t_f, a, b, alpha, s, 0.0)
    put(out_rgb, out_depth, out_cov, i, j, r, t_f)


def _make_render_depth(occlusion: bool, proxy: bool):
    blend = blend_occlusion if occlusion else blend_plain

    @wp.kernel
    def render_depth(
        view: View,
        rig: PlanarRig,
        colour: wp.array3d(dtype=wp.vec3),
        dep: wp.array3d(dtype=float),
        s_pos: wp.array(dtype=wp.vec3),
        s_rot: wp.array(dtype=wp.mat33),
        s_k: wp.array(dtype=wp.vec4),
        s_dep: wp.array3d(dtype=float),
        sp: Search,
        alpha: float,
        s: float,
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """Seed 7.6.1 depth-based focusing: search the focus depth per pixel, then blend.

        The search marches the ray in disparity steps between the scene's near and far
        planes against the nearest camera's depth (or the depth proxies), takes the first
        crossing, refines it by bisection, and skips crossings that are depth edges seen
        from that camera in favour of a second camera's surface crossing.
        """
        bi, j = wp.tid()
        i = bi + view.row0
        d = pixel_ray(i, j, view.rot, view.k)
        o = view.origin
        zo = -wp.dot(o, rig.n)
        dz = -wp.dot(d, rig.n)
        if wp.abs(dz) < 1.0e-12:
            put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
            return
        t1 = (sp.near - zo) / dz
        t2 = (sp.far - zo) / dz
        t_hi = wp.max(t1, t2)
        t_lo = wp.max(wp.min(t1, t2), t_hi * 1.0e-6)
        if not (t_hi > t_lo) or t_hi <= 0.0:
            put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
            return
        x = o + d * (-zo / dz)
        a = wp.dot(x, rig.u_axis)
        b = wp.dot(x, rig.v_axis)
        best = float(t_hi)
        have = int(0)
        fallback = float(t_hi)
        if wp.static(proxy):
            for c in range(s_pos.shape[0]):
                rp = search_camera(o, d, t_lo, t_hi, best, c, sp, s_pos, s_rot, s_k, s_dep)
                if rp[1] > 0.0:
                    if rp[2] == 0.0 and rp[0] < best:
                        best = rp[0]
                        have = 1
                    fallback = wp.min(fallback, rp[0])
        else:
            # the K nearest cameras (K = sp.cams <= 4) from the 3x3 cells around (a, b)
            kc = wp.vector(-1, -1, -1, -1, dtype=int)
            kd = wp.vector(3.0e38, 3.0e38, 3.0e38, 3.0e38, dtype=float)
            kmax = wp.clamp(sp.cams, 1, 4)
            ci = cell_of(rig, a, rig.grid_origin[0], rig.gnx)
            cj = cell_of(rig, b, rig.grid_origin[1], rig.gny)
            for gj in range(wp.max(cj - 1, 0), wp.min(cj + 2, rig.gny)):
                for gi in range(wp.max(ci - 1, 0), wp.min(ci + 2, rig.gnx)):
                    cidx = gj * rig.gnx + gi
                    for e in range(rig.cell_start[cidx], rig.cell_start[cidx + 1]):
                        c = rig.cell_items[e]
                        dd = wp.length(rig.cam_uv[c] - wp.vec2(a, b))
                        # insertion into the sorted list of the kmax nearest (ties: lower index)
                        pos = int(kmax)
                        for q in range(kmax):
                            if pos == kmax and (dd < kd[q] or (dd == kd[q] and c < kc[q])):
                                pos = q
                        if pos < kmax:
                            q = kmax - 1
                            while q > pos:
                                kd[q] = kd[q - 1]
                                kc[q] = kc[q - 1]
                                q -= 1
                            kd[pos] = dd
                            kc[pos] = c
            if kc[0] < 0:
                kc[0] = nearest_camera(rig, a, b, wp.vec3(0.0), 0, 0, 0)
            for q in range(kmax):
                c = kc[q]
                if c >= 0:
                    rq = search_camera(o, d, t_lo, t_hi, best, c, sp, s_pos, s_rot, s_k, s_dep)
                    if rq[1] > 0.0:
                        if q == 0:
                            fallback = rq[0]
                        if rq[2] == 0.0 and rq[0] < best:
                            best = rq[0]
                            have = 1
        t = wp.where(have == 1, best, fallback)
        r = blend(rig, colour, dep, o + d * t, a, b, alpha, s, sp.tol)
        put(out_rgb, out_depth, out_cov, i, j, r, t)

    return render_depth


render_depth = {
    (occ, proxy): _make_render_depth(occ, proxy) for occ in (False, True) for proxy in (False, True)
}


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
    """For pixels no aperture camera saw (acc.w == 0): this camera's sample, marked by w = -1."""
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
    wall: float,
    view: View,
    n: wp.vec3,
    focus: float,
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """rgb = acc.rgb / acc.w, coverage = acc.w / (all aperture weight), depth along the ray."""
    bi, j = wp.tid()
    i = bi + view.row0
    a = acc[i, j]
    d = pixel_ray(i, j, view.rot, view.k)
    t_f = ray_plane(view.origin, d, -n * focus, n)
    if a[3] > 0.0:
        out_rgb[i, j] = wp.vec3(a[0], a[1], a[2]) / a[3]
        out_cov[i, j] = wp.clamp(a[3] / wall, 0.0, 1.0)
        out_depth[i, j] = t_f
    elif a[3] < 0.0:
        out_rgb[i, j] = wp.vec3(a[0], a[1], a[2])
        out_cov[i, j] = 1.0
        out_depth[i, j] = t_f
    else:
        out_rgb[i, j] = wp.vec3(0.0)
        out_cov[i, j] = 0.0
        out_depth[i, j] = 0.0
