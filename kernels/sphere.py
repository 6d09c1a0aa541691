"""Spherical light-field kernels (seed 9.1.4): cameras on a sphere facing in or out.

A view ray is parameterised by the point x where its line crosses the rig sphere: the
entry point for inward rigs (the camera there looks along the ray, into the sphere) and
the exit point for outward rigs (the camera there looks out, along the ray). Cameras
near x are weighted by their chord distance |x - c| on the sphere with the planar
aperture (seed 7.4: (alpha - |x - c|)^s, normalised before the power). They are found
through a cube map over directions (equi-angular cells, CSR lists of the cameras within
each cell's reach), so per-pixel cost depends on the aperture, not on the camera count.

Two focus modes, one kernel each: a concentric focus sphere, and depth-based focusing
(a disparity march plus bisection along the ray against the nearest cameras' depth).
Everything arrives relative to the sphere centre (the host subtracts it in float64).
"""

import warp as wp

from .common import (
    put,
    single_camera,
    visible,
    weighted_mean,
    FAR_DEPTH,
    Search,
    search_camera,
    aperture_weight,
    fetch_bilinear,
    in_image,
    pixel_ray,
    project,
    ray_sphere,
)

# forward passes only: no adjoint code to compile (planar: 10 s instead of 17 s here)
wp.set_module_options({"enable_backward": False})

QUARTER_PI_INV = wp.constant(1.2732395447351628)  # 4 / pi


@wp.struct
class View:
    origin: wp.vec3  # viewer position, relative to the sphere centre
    rot: wp.mat33  # world_from_camera
    k: wp.vec4  # fx, fy, cx, cy
    row0: int  # first row of this band


@wp.struct
class SphereRig:
    radius: float
    facing: float  # +1: inward rig (entry point), -1: outward rig (exit point)
    cam_pos: wp.array(dtype=wp.vec3)  # [C] relative to the centre
    cam_rot: wp.array(dtype=wp.mat33)  # [C] camera_from_world
    cam_k: wp.array(dtype=wp.vec4)  # [C]
    cam_dir: wp.array(dtype=wp.vec3)  # [C] unit direction of each camera from the centre
    grid: int  # cube-map cells per face edge
    cell_start: wp.array(dtype=int)  # [6 * grid * grid + 1]
    cell_items: wp.array(dtype=int)  # CSR camera lists


@wp.func
def face_cell(a: float, g: int) -> int:
    """Equi-angular cube-face coordinate a = tan(angle) in [-1, 1] -> cell column."""
    fa = wp.atan(a) * QUARTER_PI_INV
    return wp.clamp(int(wp.floor((fa + 1.0) * 0.5 * float(g))), 0, g - 1)


@wp.func
def cell_of(u: wp.vec3, g: int) -> int:
    """Cube-map cell of a direction (any length > 0); mirrored by lfplay.playback.sphere.cell_index."""
    ax = wp.abs(u[0])
    ay = wp.abs(u[1])
    az = wp.abs(u[2])
    face = int(0)
    a = float(0.0)
    b = float(0.0)
    if ax >= ay and ax >= az:
        face = wp.where(u[0] > 0.0, 0, 1)
        a = u[1] / ax
        b = u[2] / ax
    elif ay >= az:
        face = wp.where(u[1] > 0.0, 2, 3)
        a = u[2] / ay
        b = u[0] / ay
    else:
        face = wp.where(u[2] > 0.0, 4, 5)
        a = u[0] / az
        b = u[1] / az
    return (face * g + face_cell(b, g)) * g + face_cell(a, g)


@wp.func
def chord(rig: SphereRig, u: wp.vec3, c: int) -> float:
    """Chord distance on the rig sphere between the point at unit direction u and camera c."""
    return rig.radius * wp.length(u - rig.cam_dir[c])


@wp.func
def nearest_two(rig: SphereRig, u: wp.vec3) -> wp.vec2i:
    """The two cameras nearest to direction u (-1 where missing), from u's cell list."""
    cell = cell_of(u, rig.grid)
    b0 = int(-1)
    b1 = int(-1)
    d0 = float(3.0e38)
    d1 = float(3.0e38)
    for e in range(rig.cell_start[cell], rig.cell_start[cell + 1]):
        c = rig.cell_items[e]
        dd = chord(rig, u, c)
        if dd < d0 or (dd == d0 and c < b0):
            b1 = b0
            d1 = d0
            b0 = c
            d0 = dd
        elif dd < d1 or (dd == d1 and c < b1):
            b1 = c
            d1 = dd
    return wp.vec2i(b0, b1)


def _make_blend(occlusion: bool):
    @wp.func
    def blend(
        rig: SphereRig,
        colour: wp.array3d(dtype=wp.vec3),
        dep: wp.array3d(dtype=float),
        p: wp.vec3,
        u: wp.vec3,
        alpha: float,
        s: float,
        tol: float,
    ) -> wp.vec4:
        """Aperture-weighted blend at focus point p for a ray crossing the rig at direction u.

        Returns (r, g, b, coverage). Order of resort: the cameras inside the aperture that
        see p; else the nearest camera within 2 alpha that sees p; else the aperture's
        cameras that have p in their image but occluded; else the nearest camera within
        2 alpha with p in its image; else nothing (coverage 0).
        """
        h = colour.shape[1]
        w = colour.shape[2]
        cell = cell_of(u, rig.grid)
        e0 = rig.cell_start[cell]
        e1 = rig.cell_start[cell + 1]
        dmin = float(alpha)
        for e in range(e0, e1):
            dmin = wp.min(dmin, chord(rig, u, rig.cell_items[e]))
        acc = wp.vec3(0.0)
        wsum = float(0.0)
        wall = float(0.0)
        acc_o = wp.vec3(0.0)
        wsum_o = float(0.0)
        if dmin < alpha:
            for e in range(e0, e1):
                c = rig.cell_items[e]
                dd = chord(rig, u, c)
                if dd < alpha:
                    wt = aperture_weight(dd, dmin, alpha, s)
                    wall += wt
                    uvz = project(p, rig.cam_pos[c], rig.cam_rot[c], rig.cam_k[c])
                    if wt > 0.0 and in_image(uvz, w, h):
                        col = fetch_bilinear(colour, c, uvz[0], uvz[1])
                        seen = bool(True)
                        if wp.static(occlusion):
                            seen = visible(dep, c, uvz, tol)
                        if seen:
                            acc += col * wt
                            wsum += wt
                        else:
                            acc_o += col * wt
                            wsum_o += wt
        if wsum > 0.0:
            return weighted_mean(acc, wsum, wall)
        # fallback: nearest camera within 2 alpha that sees p (or at least has it in view)
        best_s = int(-1)
        best_sd = float(3.0e38)
        best_i = int(-1)
        best_id = float(3.0e38)
        for e in range(e0, e1):
            c = rig.cell_items[e]
            dd = chord(rig, u, c)
            if dd < 2.0 * alpha and (dd < best_sd or dd < best_id):
                uvz = project(p, rig.cam_pos[c], rig.cam_rot[c], rig.cam_k[c])
                if in_image(uvz, w, h):
                    if dd < best_id or (dd == best_id and c < best_i):
                        best_i = c
                        best_id = dd
                    seen = bool(True)
                    if wp.static(occlusion):
                        seen = visible(dep, c, uvz, tol)
                    if seen and (dd < best_sd or (dd == best_sd and c < best_s)):
                        best_s = c
                        best_sd = dd
        if best_s >= 0:
            return single_camera(colour, best_s, p, rig.cam_pos[best_s], rig.cam_rot[best_s], rig.cam_k[best_s])
        if wsum_o > 0.0:
            return weighted_mean(acc_o, wsum_o, wall)
        if best_i >= 0:
            return single_camera(colour, best_i, p, rig.cam_pos[best_i], rig.cam_rot[best_i], rig.cam_k[best_i])
        return wp.vec4(0.0, 0.0, 0.0, 0.0)

    return blend


blend_plain = _make_blend(False)
blend_occlusion = _make_blend(True)


@wp.func
def rig_crossing(o: wp.vec3, d: wp.vec3, rig: SphereRig) -> wp.vec2:
    """(t, hit) of the point where the view line crosses the rig sphere: the entry point
    (smaller root) for inward rigs, the exit point (larger root) for outward rigs."""
    h = ray_sphere(o, d, wp.vec3(0.0), rig.radius)
    if h[2] == 0.0:
        return wp.vec2(FAR_DEPTH, 0.0)
    return wp.vec2(wp.where(rig.facing > 0.0, h[0], h[1]), 1.0)


@wp.kernel
def render_focus_sphere(
    view: View,
    rig: SphereRig,
    colour: wp.array3d(dtype=wp.vec3),
    dep: wp.array3d(dtype=float),
    focus_radius: float,
    alpha: float,
    s: float,
    # outputs
    out_rgb: wp.array2d(dtype=wp.vec3),
    out_depth: wp.array2d(dtype=float),
    out_cov: wp.array2d(dtype=float),
):
    """Focus on a concentric sphere: its near side for inward rigs, its far side for outward
    rigs; a line that misses it is focused at its closest approach to the centre."""
    bi, j = wp.tid()
    i = bi + view.row0
    d = pixel_ray(i, j, view.rot, view.k)
    o = view.origin
    x = rig_crossing(o, d, rig)
    hf = ray_sphere(o, d, wp.vec3(0.0), focus_radius)
    t_f = -wp.dot(o, d)
    if hf[2] > 0.0:
        t_f = wp.where(rig.facing > 0.0, hf[0], hf[1])
    if x[1] == 0.0 or t_f <= 0.0:
        put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
        return
    u = wp.normalize(o + d * x[0])
    r = blend_plain(rig, colour, dep, o + d * t_f, u, alpha, s, 0.0)
    put(out_rgb, out_depth, out_cov, i, j, r, t_f)


def _make_render_depth(occlusion: bool):
    blend = blend_occlusion if occlusion else blend_plain

    @wp.kernel
    def render_depth(
        view: View,
        rig: SphereRig,
        colour: wp.array3d(dtype=wp.vec3),
        dep: wp.array3d(dtype=float),
        sp: Search,
        alpha: float,
        s: float,
        # outputs
        out_rgb: wp.array2d(dtype=wp.vec3),
        out_depth: wp.array2d(dtype=float),
        out_cov: wp.array2d(dtype=float),
    ):
        """Depth-based focusing on a sphere rig: search the focus depth, then blend.

        The bracket along the ray starts at the rig crossing x plus ``near`` and ends at
        x plus ``far`` / cos(incidence) (capture z-depth is the distance from x along the
        camera axis, which the ray meets at the incidence angle), clamped to 20x.
        """
        bi, j = wp.tid()
        i = bi + view.row0
        d = pixel_ray(i, j, view.rot, view.k)
        o = view.origin
        x = rig_crossing(o, d, rig)
        if x[1] == 0.0:
            put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
            return
        xp = o + d * x[0]
        u = wp.normalize(xp)
        cosg = wp.max(wp.abs(wp.dot(d, u)), 0.05)
        t_hi = x[0] + sp.far / cosg
        t_lo = wp.max(x[0] + sp.near, t_hi * 1.0e-6)
        if not (t_hi > t_lo) or t_hi <= 0.0:
            put(out_rgb, out_depth, out_cov, i, j, wp.vec4(0.0), 0.0)
            return
        nn = nearest_two(rig, u)
        best = float(t_hi)
        have = int(0)
        r0 = search_camera(o, d, t_lo, t_hi, t_hi, nn[0], sp, rig.cam_pos, rig.cam_rot, rig.cam_k, dep)
        if r0[1] > 0.0 and r0[2] == 0.0:
            best = r0[0]
            have = 1
        if sp.cams > 1 and nn[1] >= 0 and (have == 0 or sp.steps > 0):
            r1 = search_camera(o, d, t_lo, t_hi, t_hi, nn[1], sp, rig.cam_pos, rig.cam_rot, rig.cam_k, dep)
            if r1[1] > 0.0 and r1[2] == 0.0 and r1[0] < best:
                best = r1[0]
                have = 1
        # no surface crossing (or only depth edges: the ray passes behind what those cameras
        # see): focus at the far end of the bracket
        t = wp.where(have == 1, best, t_hi)
        r = blend(rig, colour, dep, o + d * t, u, alpha, s, sp.tol)
        put(out_rgb, out_depth, out_cov, i, j, r, t)

    return render_depth


render_depth = {occ: _make_render_depth(occ) for occ in (False, True)}


@wp.kernel
def intersect_spheres(
    o: wp.array(dtype=wp.vec3),
    d: wp.array(dtype=wp.vec3),
    c: wp.array(dtype=wp.vec3),
    r: wp.array(dtype=float),
    # outputs
    out: wp.array(dtype=wp.vec3),
):
    """Test hook: ray_sphere for a batch of rays (t0, t1, hit)."""
    i = wp.tid()
    out[i] = ray_sphere(o[i], d[i], c[i], r[i])
